"""The telemetry model, fed by hand: rates against the count fed, units against a
closed-form conversion, restarts, texts and the JSON form."""

from __future__ import annotations

import json
import math

import pytest

from groundstation.telemetry import LINK_LOST_S, RATE_WINDOW_S, BootClock, TelemetryModel
from protocol import messages as m
from protocol.endpoint import PeerStats
from protocol.services import float32, statustext_messages

T0 = 1_800_000_000.0


def state(t_usec: int, **fields: float) -> m.Message:
    values = {name: 0.0 for name in m.BalanceState.fieldnames}
    values.update(time_usec=t_usec, mode=int(m.BalanceMode.BALANCE), flags=1)
    values.update(fields)
    msg = m.BalanceState(*(values[n] for n in m.BalanceState.fieldnames))
    msg.pack(m.MAVLink(None, m.ROBOT_SYSID, m.ROBOT_COMPID))  # sets its source
    return msg


def from_robot(msg: m.Message, system: int = m.ROBOT_SYSID) -> m.Message:
    msg.pack(m.MAVLink(None, system, 1))
    return msg


def test_rates_and_values_from_a_200_hz_stream() -> None:
    model = TelemetryModel()
    n = 600  # 3 s at 200 Hz
    for k in range(n):
        model.feed(T0 + k / 200.0, state(k * 5000, pitch=0.05, x=0.25, yaw=-0.5, torque_left=1.5))
        if k % 200 == 0:
            beat = m.Heartbeat(m.MAV_TYPE_GROUND_ROVER, 8, m.MAV_MODE_FLAG_SAFETY_ARMED, 2, 4, 3)
            model.feed(T0 + k / 200.0, from_robot(beat))
    now = T0 + (n - 1) / 200.0
    snap = model.snapshot(now, PeerStats(frames_ok=590, seq_lost=10))
    # The window holds RATE_WINDOW_S s of samples: 200 Hz exactly, give or take one.
    assert snap.link.rates_hz["BALANCE_STATE"] == pytest.approx(200.0, abs=1.0 / RATE_WINDOW_S)
    assert snap.link.rates_hz["HEARTBEAT"] == pytest.approx(1.0, abs=0.5)
    assert snap.link.loss_percent == pytest.approx(100 * 10 / 600)
    assert snap.link.up and snap.link.heartbeat_age_s == pytest.approx(now - (T0 + 2.0))
    assert snap.armed is True and snap.mode == "BALANCE" and snap.flags == ["MOTORS_ON"]
    assert snap.pitch_deg == pytest.approx(math.degrees(float32(0.05)))
    assert snap.yaw_deg == pytest.approx(math.degrees(float32(-0.5)))
    assert snap.x_m == pytest.approx(float32(0.25)) and snap.torque_left_nm == 1.5
    assert snap.boot_s == pytest.approx((n - 1) * 5000e-6)
    # Heartbeat older than 3.5 s: the link is down.
    assert not model.snapshot(now + 5.0).link.up


def test_the_link_is_lost_after_the_robot_falls_silent_not_after_missed_heartbeats() -> None:
    """Three heartbeats in a row lost on a lossy link beside the 200 Hz stream leave the
    link up; nothing at all from the robot for LINK_LOST_S s is a lost link."""
    model = TelemetryModel()
    assert model.link_lost(T0 + 100.0) is None  # nothing heard yet: nothing to lose
    model.feed(T0, from_robot(m.Heartbeat(m.MAV_TYPE_GROUND_ROVER, 8, 0, 2, 4, 3)))
    for k in range(1, 1000):  # 5 s of states, no heartbeat after the first
        model.feed(T0 + k / 200.0, state(k * 5000))
    last = T0 + 999 / 200.0
    assert not model.snapshot(last).link.up  # the heartbeat's age says DOWN ...
    assert model.link_lost(last) is None  # ... but the robot is heard
    # Another system's frames are not the robot's.
    model.feed(last + 3.0, from_robot(m.Heartbeat(6, 8, 0, 0, 4, 3), system=255))
    assert model.link_lost(last + LINK_LOST_S - 0.01) is None
    assert model.link_lost(last + LINK_LOST_S) == pytest.approx(LINK_LOST_S)


def test_other_systems_are_not_the_robot() -> None:
    model = TelemetryModel()
    model.feed(T0, from_robot(m.Heartbeat(6, 8, 0, 0, 4, 3), system=255))
    snap = model.snapshot(T0)
    assert snap.mode is None and snap.link.heartbeat_age_s is None and not snap.link.rates_hz


def test_restarts_texts_and_json() -> None:
    model = TelemetryModel(texts_kept=3)
    model.feed(T0, state(30_000_000))
    model.feed(T0 + 1, state(30_005_000))
    model.feed(T0 + 2, state(5_000))  # the boot clock went back: a restart
    long_text = "fallen: tilt 46 deg > FS_TILT 45, and a long tail to need two chunks"
    for msg in statustext_messages(long_text, m.Severity.CRITICAL, text_id=7):
        model.feed(T0 + 3, from_robot(msg))
    for k in range(4):
        model.feed(T0 + 4, from_robot(statustext_messages(f"note {k}", m.Severity.INFO)[0]))
    snap = model.snapshot(T0 + 4, PeerStats())
    assert snap.restarts == 1
    assert [t.text for t in snap.texts] == ["note 1", "note 2", "note 3"]
    data = json.loads(json.dumps(snap.to_json()))
    assert data["restarts"] == 1 and data["texts"][-1]["severity"] == "INFO"
    assert data["loop"] is None and data["link"]["rates_hz"]["BALANCE_STATE"] > 0

    model = TelemetryModel()
    for msg in statustext_messages(long_text, m.Severity.CRITICAL, text_id=7):
        model.feed(T0, from_robot(msg))
    assert [t.text for t in model.snapshot(T0).texts] == [long_text]
    # NaN (an unused field) comes out as null.
    model.feed(T0, state(1, pitch=float("nan")))
    assert model.snapshot(T0).to_json()["pitch_deg"] is None


def test_boot_clock_ignores_small_steps_back() -> None:
    clock = BootClock()
    assert not clock.observe(10.0)
    assert not clock.observe(9.8)  # frames out of order, not a restart
    assert clock.observe(0.2) and clock.restarts == 1 and clock.latest == 0.2


def test_the_robots_line_report_with_what_each_stream_gets() -> None:
    from groundstation.cli.status import line_lines

    model = TelemetryModel()
    ids = [m.BalanceState.id, m.Attitude.id] + [0] * 8
    asked = [200.0, 10.0] + [0.0] * 8
    granted = [33.0, 1.5] + [0.0] * 8
    link = m.BalanceLink(
        5_000_000, 5760.0, 4032.0, 4320.0, 4000.0, ids, asked, granted, 7, 40, 1, 60
    )
    model.feed(T0, from_robot(link))
    for k in range(100):  # 33 Hz of BALANCE_STATE arriving over 3 s
        model.feed(T0 + k / 33.0, state(k * 30303))
    snap = model.snapshot(T0 + 99 / 33.0)
    line = snap.line
    assert line is not None
    assert (line.rate_bps, line.source, line.budget_bps) == (5760.0, "BAUD", 4032.0)
    assert line.use_percent == pytest.approx(75.0)  # 4320 of 5760 B/s
    assert (line.slowdown_ms, line.radio_txbuf, line.held_back) == (40, 60, 7)
    names = [s.name for s in line.streams]
    assert names == ["BALANCE_STATE", "ATTITUDE"]
    assert line.streams[0].received_hz == pytest.approx(33.0, abs=0.5)
    assert line.streams[1].received_hz == 0.0  # granted, but none came
    text = line_lines(snap)
    assert text[0].startswith("line      5760 B/s each way (the serial baud)")
    assert "radio buffer 60 % free, streams slowed 40 ms (RADIO_STATUS)" in text[0]
    assert "BALANCE_STATE 33 of 200 Hz (gets 33" in text[1]
    assert json.loads(json.dumps(snap.to_json()))["line"]["streams"][1]["asked_hz"] == 10.0


def test_status_says_telemetry_is_reduced_while_a_log_download_runs() -> None:
    from groundstation.cli.status import line_lines

    ids = [m.BalanceState.id] + [0] * 9
    asked, granted = [200.0] + [0.0] * 9, [5.1] + [0.0] * 9

    def report(rate: float, budget: float, log_data: float) -> list[str]:
        model = TelemetryModel()
        args = (rate, budget, 11000.0, 500.0, ids, asked, granted, 0, 0, 1, 255, log_data)
        model.feed(T0, from_robot(m.BalanceLink(5_000_000, *args)))
        snap = model.snapshot(T0)
        assert snap.line is not None and snap.line.log_data_bps == log_data
        return line_lines(snap)

    # 115,200 baud: the streams' budget reduced to 5 % of the line (576 of 11,520 B/s).
    text = report(11520.0, 576.0, 10200.0)
    assert text[-1] == (
        "download  a log download runs: 10200 B/s of LOG_DATA; telemetry reduced to"
        " 576 B/s (5 % of the line) until it ends"
    )
    assert not any("download" in line for line in report(11520.0, 8064.0, 0.0))
    # A line whose rate the robot does not know (UDP) is not budgeted: said so.
    text = report(0.0, 0.0, 1.2e6)
    assert text[-1].endswith("the line's rate is not known to the robot, so telemetry is as asked")


def test_the_dashboard_shows_the_line_and_the_streams_it_slows() -> None:
    from groundstation.dashboard.widgets import robot_lines

    model = TelemetryModel()
    ids = [m.BalanceState.id, m.Attitude.id, m.SysStatus.id] + [0] * 7
    asked = [200.0, 10.0, 10.0] + [0.0] * 7
    granted = [33.0, 1.5, 10.0] + [0.0] * 7
    link = m.BalanceLink(
        1_000_000, 5760.0, 4032.0, 4320.0, 4000.0, ids, asked, granted, 0, 0, 1, 255
    )
    model.feed(T0, from_robot(link))
    model.feed(T0, state(1_000_000))
    shown = [line.plain for line in robot_lines(model.snapshot(T0))]
    row = next(text for text in shown if "5760 B/s" in text)
    assert "used 75 %" in row and "2 streams slowed" in row
    assert any("BALANCE_STATE 33 of 200 Hz" in text for text in shown)
    assert any("ATTITUDE 1.5 of 10 Hz" in text for text in shown)
    # A network link with no rate known shows no line row.
    plain = TelemetryModel()
    plain.feed(T0, state(1_000_000))
    assert not any("B/s" in line.plain for line in robot_lines(plain.snapshot(T0)))
