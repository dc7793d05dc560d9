"""The robot's telemetry fitted to its line, in closed form: grants, ArduPilot's
RADIO_STATUS back-off, and a byte budget on the robot's clock that nothing oversubscribes.
"""

from __future__ import annotations

import random

import pytest

from protocol import messages as m
from protocol.endpoint import allow_heartbeats_and_radios
from protocol.services.line_share import (
    PARAM_SHARE,
    TELEMETRY_SHARE,
    TelemetryLine,
    changed_grants,
    frame_bytes,
    slowdown_after,
)

STATE, TRUTH, ATT = m.BalanceState.id, m.BalanceTruth.id, m.Attitude.id


def _frame(cls: type[m.Message]) -> int:
    # MAVLink 2: ten bytes of header, the payload, two of checksum.
    return 10 + int(cls.unpacker.size) + 2


def test_a_frame_is_its_payload_and_twelve_bytes_and_a_signature_more() -> None:
    assert frame_bytes(STATE, signed=False) == _frame(m.BalanceState)
    assert frame_bytes(STATE, signed=True) == _frame(m.BalanceState) + 13
    assert frame_bytes(m.Heartbeat.id, signed=False) == 21  # 9 bytes of payload


def test_the_line_rate_is_the_baud_or_the_parameter_whichever_is_lower() -> None:
    line = TelemetryLine(baud=None, signed=False, now=0.0)
    assert line.rate is None and line.source == m.LineSource.NONE
    assert line.plan({STATE: 0.005}) == {STATE: 0.005}  # no rate known: as asked
    line.set_param_rate(5760.0)
    assert line.rate == 5760.0 and line.source == m.LineSource.PARAM
    serial = TelemetryLine(baud=115200, signed=False, now=0.0)
    assert serial.rate == 11520.0 and serial.source == m.LineSource.BAUD
    serial.set_param_rate(5760.0)  # a slower radio behind the serial port
    assert serial.rate == 5760.0 and serial.source == m.LineSource.PARAM
    serial.set_param_rate(20000.0)
    assert serial.rate == 11520.0 and serial.source == m.LineSource.BAUD


def test_streams_are_slowed_alike_to_their_share_of_the_line() -> None:
    line = TelemetryLine(baud=57600, signed=False, now=0.0)
    asked = {STATE: 1 / 200, TRUTH: 1 / 50, ATT: 1 / 10, m.BalanceSensors.id: 0.0}
    plan = line.plan(asked)
    # By hand: each frame's bytes at its rate, against 70 % of 5,760 B/s.
    asked_bps = 200 * _frame(m.BalanceState) + 50 * _frame(m.BalanceTruth) + 10 * 40
    scale = asked_bps / (TELEMETRY_SHARE * 5760)
    for k in (STATE, TRUTH, ATT):
        assert plan[k] == pytest.approx(asked[k] * scale)
    assert plan[m.BalanceSensors.id] == 0.0  # off stays off
    load = sum(frame_bytes(k, False) / dt for k, dt in plan.items() if dt > 0)
    assert load == pytest.approx(TELEMETRY_SHARE * 5760)
    # What fits is granted as asked.
    assert line.plan({ATT: 0.1}) == {ATT: 0.1}


def test_a_frame_that_rides_on_a_stream_is_planned_with_it() -> None:
    # BALANCE_SYSID with each BALANCE_STATE: the two frames' bytes at the state's rate.
    line = TelemetryLine(baud=57600, signed=False, now=0.0)
    riders = {STATE: (m.BalanceSysid.id,)}
    plan = line.plan({STATE: 1 / 200}, riders)
    per = _frame(m.BalanceState) + _frame(m.BalanceSysid)
    assert 1 / plan[STATE] == pytest.approx(TELEMETRY_SHARE * 5760 / per)
    assert 1 / line.plan({STATE: 1 / 200})[STATE] > 1 / plan[STATE]  # alone it goes faster


def test_the_line_plan_counts_every_message_and_leaves_the_rest_to_the_answers() -> None:
    line = TelemetryLine(baud=57600, signed=False, now=0.0)
    riders = {STATE: (m.BalanceSysid.id,)}
    streams = line.plan({STATE: 1 / 200, ATT: 0.0}, riders)
    param_bps = PARAM_SHARE * 5760
    plan = line.line_plan(
        streams,
        riders=riders,
        reports={m.Heartbeat.id: 1.0},
        paced={m.ParamValue.id: param_bps},
        answers=(m.CommandAck.id, STATE),
    )
    # By hand: the state and its rider at the state's grant, the heartbeat once a second.
    hz = 1 / streams[STATE]
    assert plan.streams[STATE] == pytest.approx(hz * _frame(m.BalanceState))
    assert plan.streams[m.BalanceSysid.id] == pytest.approx(hz * _frame(m.BalanceSysid))
    assert plan.streams[ATT] == 0.0
    assert plan.reports == {m.Heartbeat.id: 21.0}
    assert sum(plan.streams.values()) == pytest.approx(TELEMETRY_SHARE * 5760)
    assert plan.answers_bps == pytest.approx(5760 * (1 - TELEMETRY_SHARE) - 21 - param_bps)
    # A stream's own id is its grant, not an answer; what is in no part is not covered.
    assert plan.answers == frozenset({m.CommandAck.id})
    assert plan.allotment(m.CommandAck.id) is None and plan.covers(m.CommandAck.id)
    assert plan.allotment(m.ParamValue.id) == pytest.approx(param_bps)
    assert not plan.covers(m.LogData.id)


def test_the_grants_that_moved_are_those_announced() -> None:
    before = {STATE: 0.005, ATT: 0.1, TRUTH: 0.0}
    assert changed_grants(before, dict(before)) == []
    after = {STATE: 0.025, ATT: 0.1 * (1 + 1e-9), TRUTH: 0.0, m.Heartbeat.id: 1.0}
    assert changed_grants(before, after) == [STATE, m.Heartbeat.id]


@pytest.mark.parametrize(
    ("before", "txbuf", "after"),
    [
        (0, 10, 60),
        (0, 19, 60),
        (0, 20, 20),
        (0, 49, 20),
        (100, 50, 100),
        (100, 90, 100),
        (100, 91, 80),
        (100, 96, 60),
        (20, 96, 0),
        (0, 100, 0),
        (1980, 10, 2000),
        (2000, 30, 2000),
    ],
)
def test_radio_status_backs_off_as_ardupilot_does(before: int, txbuf: int, after: int) -> None:
    # GCS_MAVLINK::handle_radio_status: +60 ms below 20 %, +20 ms below 50 % (to 2 s),
    # -40 ms above 95 %, -20 ms above 90 % (to none).
    assert slowdown_after(before, txbuf) == after


def test_a_filling_radio_buffer_slows_every_stream_even_on_an_unknown_line() -> None:
    line = TelemetryLine(baud=None, signed=False, now=0.0)
    for _ in range(3):
        assert line.on_message(m.RadioStatus(200, 200, 10, 40, 40, 0, 0))
    assert line.slowdown_ms == 180 and line.txbuf == 10
    plan = line.plan({STATE: 0.005, ATT: 0.1, TRUTH: 0.0})
    assert plan == {STATE: pytest.approx(0.185), ATT: pytest.approx(0.28), TRUTH: 0.0}
    assert not line.on_message(m.Heartbeat(6, 8, 0, 0, 4, 3))


def test_a_radio_status_passes_a_signing_robot_unsigned() -> None:
    allow = allow_heartbeats_and_radios(1)
    radio = m.RadioStatus(200, 200, 50, 40, 40, 0, 0)
    radio._header = m.dialect.MAVLink_header(radio.id, srcSystem=51, srcComponent=68)
    assert allow(radio)
    command = m.CommandLong(1, 1, m.Cmd.BALANCE, 0, 0, 0, 0, 0, 0, 0, 0)
    command._header = m.dialect.MAVLink_header(command.id, srcSystem=255, srcComponent=190)
    assert not allow(command)


def test_nothing_sent_oversubscribes_the_line_on_the_robots_clock(rng: random.Random) -> None:
    # What goes first (heartbeats, ACKs, replies, texts) at random, the streams every
    # tick: over every window of robot time the bytes stay within the line and its burst,
    # and what goes first is never held back.
    rate = 5760.0
    line = TelemetryLine(baud=57600, signed=True, now=0.0)
    sent: list[tuple[float, int]] = []
    held = 0
    for k in range(4000):  # 20 s at 200 Hz
        t = k * 0.005
        if rng.random() < 0.05:
            n = rng.choice((21, 22, 37, 66))
            line.spend(n, t)
            sent.append((t, n))
        n = frame_bytes(STATE, True)
        if line.may_send_stream(n, t):
            sent.append((t, n))
        else:
            held += 1
    assert line.held_back == held > 0
    burst = max(280, int(rate * 0.05))
    cum = [0]
    for _, n in sent:
        cum.append(cum[-1] + n)
    for i in range(0, len(sent), 7):
        for j in range(i, len(sent), 13):
            window = sent[j][0] - sent[i][0]
            assert cum[j + 1] - cum[i] <= rate * window + burst + 66
    # And the line is used: no more than the burst short of its rate over the run.
    assert cum[-1] >= rate * 19.99 - burst
