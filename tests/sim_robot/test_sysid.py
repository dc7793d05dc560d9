"""The SYSID mode's chirp and the ``sysid`` scenario, in lockstep.

Checked against: the chirp's closed form (its frequency, and its phase against a second
implementation, the numerical integral of that frequency), what the robot logs it
injected against the chirp itself, and seeded closed-loop runs with asserted bounds (the
chirp on each axis, its aborts and refusals).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.messages import BalanceMode, SysidAxis
from protocol.params import from_values
from sim_robot.chirp import chirp, chirp_window
from sim_robot.lockstep import Robot
from sim_robot.params import RobotParams
from sim_robot.scenarios import run_scenario

F0, F1, T_IN, T_REC, T_OUT = 0.2, 8.0, 2.0, 40.0, 2.0


def test_the_frequency_sweeps_logarithmically_between_the_fades() -> None:
    for t in (0.0, 1.0, T_IN - 1e-9):
        assert chirp(t, F0, F1, T_IN, T_REC, T_OUT)[1] == F0
    for u in (0.0, 0.25, 0.5, 0.9, 1.0):
        f = chirp(T_IN + u * T_REC, F0, F1, T_IN, T_REC, T_OUT)[1]
        assert f == pytest.approx(F0 * (F1 / F0) ** u, rel=1e-12)  # equal time per octave
    assert chirp(T_IN + T_REC + 1.0, F0, F1, T_IN, T_REC, T_OUT)[1] == F1


def test_the_phase_is_the_integral_of_the_frequency() -> None:
    # Second implementation: integrate the closed-form frequency on a fine grid
    # (trapezoids), from where the phase is 0 (the sweep's start), and compare the sines.
    t = np.linspace(0.0, T_IN + T_REC + T_OUT, 400_001)
    out = np.array([chirp(v, F0, F1, T_IN, T_REC, T_OUT) for v in t])
    value, freq, env = out[:, 0], out[:, 1], out[:, 2]
    cycles = np.concatenate([[0.0], np.cumsum(0.5 * (freq[1:] + freq[:-1]) * np.diff(t))])
    cycles -= F0 * T_IN  # the phase is 0 at the sweep's start
    np.testing.assert_allclose(value, env * np.sin(2 * np.pi * cycles), atol=2e-5)
    # The sweep turns F0 T_REC (k - 1) / ln k cycles (about 56 here).
    at = np.searchsorted(t, T_IN + T_REC)
    swept = cycles[at] - cycles[np.searchsorted(t, T_IN)]
    # (to within the grid's step at either end: 1e-4 s at 8 Hz)
    assert swept == pytest.approx(F0 * T_REC * (F1 / F0 - 1) / math.log(F1 / F0), abs=2e-3)


def test_the_envelope_fades_in_and_out_with_raised_cosines() -> None:
    assert chirp_window(0.0, T_IN, T_REC, T_OUT) == 0.0
    assert chirp_window(T_IN / 2, T_IN, T_REC, T_OUT) == pytest.approx(0.5)
    assert chirp_window(T_IN, T_IN, T_REC, T_OUT) == 1.0
    assert chirp_window(T_IN + T_REC + T_OUT / 2, T_IN, T_REC, T_OUT) == pytest.approx(0.5)
    assert chirp_window(T_IN + T_REC + T_OUT, T_IN, T_REC, T_OUT) == 0.0
    # No fades: full amplitude from the first instant to the last.
    assert chirp_window(1e-6, 0.0, T_REC, 0.0) == 1.0
    assert chirp(T_REC + 1.0, F0, F0, 0.0, T_REC, 0.0)[0] == 0.0


@pytest.mark.parametrize(
    ("axis", "magnitude", "reference"),
    [(SysidAxis.PITCH, 2.0, "pitch_ref"), (SysidAxis.POSITION, 0.05, "x_ref"),
     (SysidAxis.YAW, 10.0, "yaw_ref")],
)
def test_the_sysid_scenario_logs_what_it_injected_and_when(
    axis: SysidAxis, magnitude: float, reference: str
) -> None:
    run = run_scenario(
        "sysid", overrides={"SID_AXIS": int(axis), "SID_MAGNITUDE": magnitude, "SID_T_REC": 10}
    )
    assert run.settings.duration_s == 15.0  # the chirp's 14 s and a second after
    sid = run.telemetry["BALANCE_SYSID"]
    state = run.telemetry["BALANCE_STATE"]
    rate = run.params.loop_rate_hz
    # One row a tick from the release to the chirp's end, the ticks in SYSID mode.
    assert len(sid["time_usec"]) == 14 * rate
    in_sysid = state["mode"] == int(BalanceMode.SYSID)
    np.testing.assert_array_equal(sid["time_usec"], state["time_usec"][in_sysid])
    t0 = run.release_time_s + 1.0 / rate  # the command follows the release's tick
    np.testing.assert_allclose(sid["time_usec"] * 1e-6 - t0, sid["elapsed"], atol=1e-9)
    unit = 1.0 if axis == SysidAxis.POSITION else math.radians(1.0)
    expected = np.array([magnitude * unit * chirp(t, F0, F1, T_IN, 10.0, T_OUT)[0]
                         for t in sid["elapsed"]])
    np.testing.assert_allclose(sid["injected"], expected, rtol=1e-12, atol=1e-15)
    assert set(sid["axis"]) == {int(axis)}
    # The injection is on the chosen reference: with it taken off, the hold remains.
    ref = state[reference][in_sysid]
    if axis != SysidAxis.PITCH:
        np.testing.assert_allclose(ref - sid["injected"], ref[0], atol=1e-12)
    else:
        # Added to the position loop's own pitch reference, which answers the motion the
        # chirp causes: the reference follows the chirp.
        assert np.corrcoef(ref, sid["injected"])[0, 1] > 0.8
    texts = [text for _, _, text in run.events]
    assert any(t.startswith(f"sysid: {axis.name.lower()} chirp") for t in texts)
    assert "sysid: done after 14.0 s, holding balance" in texts
    assert int(state["mode"][-1]) == int(BalanceMode.BALANCE)
    assert not np.any(state["mode"] == int(BalanceMode.FALLEN))


def _balancing(**values: float) -> Robot:
    params = from_values(RobotParams, {"SIM_NOISE": 0, **values})
    robot = Robot(params, 0, start="balance")
    robot.advance(round(params.kf_hold_s * params.loop_rate_hz) + 20)
    assert robot.mode == BalanceMode.BALANCE
    return robot


def test_any_command_aborts_the_chirp_and_runs() -> None:
    robot = _balancing()
    assert robot.sysid(axis=2, magnitude=0.05, rec_s=5.0) == (True, "")
    robot.advance(400)
    assert robot.mode == BalanceMode.SYSID
    x0 = robot.state()["sid_x0"]
    ok, _ = robot.goto(0.3)
    assert ok and robot.mode == BalanceMode.GOTO
    texts = [text for _, text in robot.pop_events()]
    assert "sysid: aborted by goto after 2.0 s" in texts
    # Back on the hold it excited around, the chirp gone: the goto starts from there.
    assert robot.state()["x_ref"] == x0
    # Centred sticks (a joystick streams them) do not abort; off-centre ones do.
    robot.balance()
    robot.advance(2000)
    robot.sysid()
    robot.manual(0.0, 0.0)
    assert robot.mode == BalanceMode.SYSID
    robot.manual(0.5, 0.0)
    assert robot.mode == BalanceMode.MANUAL


def test_the_tilt_margin_aborts_the_chirp() -> None:
    robot = _balancing(SID_TILT_MAX=3.0)
    assert robot.sysid(axis=2, magnitude=0.3, f_start_hz=1.0, f_stop_hz=1.0, fade_in_s=0.0)[0]
    robot.advance(2000)
    assert robot.mode == BalanceMode.BALANCE
    texts = [text for _, text in robot.pop_events()]
    assert any(t.startswith("sysid: aborted: tilt 3 deg > SID_TILT_MAX 3") for t in texts)
    assert abs(robot.state()["x_ref"] - robot.state()["sid_x0"]) == 0.0


def test_sysid_is_refused_unless_the_robot_holds_balance() -> None:
    idle = Robot(from_values(RobotParams, {"SIM_NOISE": 0}), 0)
    assert idle.sysid() == (False, "not balancing (mode IDLE): send balance first")
    robot = _balancing()
    robot.drive(0.3)
    robot.advance(10)
    ok, why = robot.sysid()
    assert not ok and why == "busy (DRIVE): sysid starts from a hold; send balance first"
    robot.balance()
    ok, why = robot.sysid()
    assert not ok and why == "still coming to a stop: sysid starts from a hold"
    robot.advance(1000)
    assert robot.sysid(f_stop_hz=60.0)[1].startswith("SID_F_STOP_HZ")
    assert robot.sysid(magnitude=20.0) == (
        False, "magnitude 20 deg reaches SID_TILT_MAX 15 deg"
    )
    assert robot.mode == BalanceMode.BALANCE
