"""The lockstep shell: telemetry layout, reproducibility, the batch path, commands.

Checked against the dialect's own message definitions, a second run (same seed, other
chunking), the single-robot path (for the batch), and the modes' documented behaviour.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.log.table import Telemetry
from protocol.messages import BalanceMode, BalanceSensors, BalanceState, BalanceTruth, StateFlags
from protocol.params import from_values, to_values
from protocol.robot.filter import DEG2, boot_state
from sim_robot import modes
from sim_robot.errors import SettingError, SimError
from sim_robot.layout import TEL_FIELDS, concat_telemetry
from sim_robot.lockstep import Batch, Robot, run_batch
from sim_robot.params import RobotParams

_NUMPY_OF = {"uint64_t": np.uint64, "float": np.float64, "uint8_t": np.uint8, "int32_t": np.int32}


def test_telemetry_columns_are_the_dialects_fields() -> None:
    tel = Robot(RobotParams(), 0).run(3)
    for cls in (BalanceState, BalanceTruth, BalanceSensors):
        cols = tel[cls.msgname]
        assert list(cols) == list(cls.fieldnames) == [f for f, _, _ in TEL_FIELDS[cls.msgname]]
        for name, ctype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
            assert cols[name].dtype == _NUMPY_OF[ctype], (cls.msgname, name)
            assert cols[name].shape == (3,)
    assert list(tel["BALANCE_STATE"]["time_usec"]) == [0, 5000, 10000]


def _equal(a: dict, b: dict) -> bool:
    return all(np.array_equal(a[m][f], b[m][f]) for m in a for f in a[m])


def test_seeded_runs_repeat_bit_for_bit_however_they_are_cut() -> None:
    params = RobotParams()
    one = Robot(params, 5, theta0_rad=0.05, start="balance")
    whole = one.run(600)
    two = Robot(params, 5, theta0_rad=0.05, start="balance")
    pieces = concat_telemetry([two.run(1) for _ in range(250)] + [two.run(350)])
    assert _equal(whole, pieces)
    other = Robot(params, 6, theta0_rad=0.05, start="balance").run(600)
    assert not np.array_equal(other["BALANCE_STATE"]["pitch"], whole["BALANCE_STATE"]["pitch"])


def test_a_batch_robot_follows_the_lone_robot_with_its_seed() -> None:
    params = RobotParams()
    seeds, tilts = [3, 9], [0.05, -0.2]
    batch = run_batch(params, duration_s=3.0, seeds=seeds, theta0_rad=tilts)
    assert batch.robot_steps == 2 * 600
    for i, (seed, th0) in enumerate(zip(seeds, tilts, strict=True)):
        robot = Robot(params, seed, theta0_rad=th0, start="balance")
        robot.advance(600)
        state = robot.state()
        assert batch.theta_rad[i] == state["th"] and batch.x_m[i] == state["x"]
        assert batch.x_dot_m_s[i] == state["xd"]
        assert batch.max_abs_theta_rad[i] == state["max_abs_th"]
    assert not batch.fell.any()


def test_robots_with_their_own_parameters_follow_their_lone_paths() -> None:
    # Plant, controller, loop rate and noise differ robot by robot in one batch.
    tables = [
        from_values(RobotParams, values)
        for values in (
            {"SIM_L": 0.36},
            {"LOOP_RATE": 300, "SIM_NOISE": 0},
            {"MDL_MB": 9.0, "POS_MODE": 1},
            {"KF_HOLD": 0.5, "MOT_MODEL": 0},
        )
    ]
    seeds, tilts = [4, 5, 6, 7], [0.1, -0.05, 0.0, 0.2]
    batch = run_batch(tables, duration_s=2.5, seeds=seeds, theta0_rad=tilts)
    rates = [p.loop_rate_hz for p in tables]
    assert batch.robot_steps == sum(round(2.5 * r) for r in rates)
    for i, params in enumerate(tables):
        robot = Robot(params, seeds[i], theta0_rad=tilts[i], start="balance")
        robot.advance(round(2.5 * rates[i]))
        state = robot.state()
        assert batch.theta_rad[i] == state["th"] and batch.x_m[i] == state["x"], i
        assert batch.max_abs_theta_rad[i] == state["max_abs_th"], i


def test_a_batch_keeps_each_robots_trace_and_takes_commands() -> None:
    params = RobotParams()
    batch = Batch(params, [1, 2], theta0_rad=[0.0, 0.1], trace_ticks=500)
    batch.advance([200, 200])
    assert modes.cmd_goto(batch.state(0), params, 0.5, 0.0, False) == (True, "")
    batch.advance([300, 0])  # the second robot stays at tick 200
    lone = Robot(params, 1, start="balance")
    tel = [lone.run(200)]
    assert lone.goto(0.5) == (True, "")
    tel.append(lone.run(300))
    truth = concat_telemetry(tel)["BALANCE_TRUTH"]
    state = concat_telemetry(tel)["BALANCE_STATE"]
    assert np.array_equal(batch.trace[0, 0], truth["theta"])
    assert np.array_equal(batch.trace[0, 1], truth["x"])
    assert np.array_equal(batch.trace[0, 2], state["x_ref"])
    assert int(batch.st["tick"][1]) == 200 and np.all(batch.trace[1, :, 200:] == 0.0)


def test_batch_flags_the_robots_that_fall() -> None:
    params = from_values(RobotParams, {"SIM_NOISE": 0})
    tilts = np.radians([5.0, 20.0, 40.0])
    batch = run_batch(params, duration_s=4.0, theta0_rad=tilts)
    assert list(batch.fell) == [False, False, True]  # 40 deg is beyond what the motors can catch
    assert math.isnan(batch.fell_time_s[0]) and batch.fell_time_s[2] > 1.0
    assert batch.mode[2] == int(BalanceMode.FALLEN)


def test_idle_robot_stays_on_its_stand_and_refuses_motion() -> None:
    robot = Robot(RobotParams(), 0, theta0_rad=math.radians(5.0))
    tel = robot.run(400)
    assert np.all(tel["BALANCE_TRUTH"]["theta"] == math.radians(5.0))
    assert np.all((tel["BALANCE_STATE"]["flags"] & int(StateFlags.MOTORS_ON)) == 0)
    assert robot.mode == BalanceMode.IDLE
    replies = (
        robot.drive(0.2),
        robot.goto(1.0),
        robot.pitch(2.0),
        robot.turn(90),
        robot.manual(0.5, 0),
    )
    for reply in replies:
        assert reply == (False, "not balancing (mode IDLE): send balance first")
    assert robot.balance() == (True, "")
    assert robot.mode == BalanceMode.STARTUP
    ok, why = robot.drive(0.2)
    assert not ok and why.startswith("starting up")


def test_the_filter_boots_and_restarts_in_the_contracts_boot_state() -> None:
    params = from_values(RobotParams, {"KF_P0": 4.0})
    booted = boot_state(params.kf_p0 * DEG2)
    filter_fields = ("kf_th", "kf_b", "p00", "p01", "p11")
    robot = Robot(params, 0, theta0_rad=math.radians(3.0))
    assert tuple(robot.state()[f] for f in filter_fields) == booted
    robot.advance(400)  # on the stand, the filter converges towards the 3 deg tilt
    assert robot.state()["kf_th"] == pytest.approx(math.radians(3.0), abs=math.radians(0.5))
    # Balance from the stand restarts it as at boot, before the start-up hold.
    assert robot.balance() == (True, "")
    assert robot.mode == BalanceMode.STARTUP
    assert tuple(robot.state()[f] for f in filter_fields) == booted


def test_bad_command_values_are_refused_with_the_reason() -> None:
    robot = Robot(RobotParams(), 0, start="balance")
    robot.advance(200)
    assert robot.mode == BalanceMode.BALANCE
    assert robot.drive(1.5) == (False, "speed 1.5 m/s > DRV_SPEED_MAX 0.8")
    assert robot.drive(0.2, -1.0)[0] is False
    assert robot.goto(math.inf)[0] is False
    assert robot.pitch(40.0) == (False, "pitch 40 deg outside -30 .. 30")
    assert robot.manual(1.5, 0.0) == (False, "sticks (1.5, 0) outside -1 .. 1")
    assert robot.push(10.0, 0.0)[0] is False
    assert robot.turn(90.0, -5.0)[0] is False
    with pytest.raises(SettingError, match="start must be 'idle' or 'balance'"):
        Robot(RobotParams(), 0, start="run")  # type: ignore[arg-type]
    with pytest.raises(SimError, match="initial tilt"):
        Robot(RobotParams(), 0, theta0_rad=math.nan)


def test_stopped_robot_falls_over_and_stays_down() -> None:
    params = RobotParams()
    robot = Robot(params, 0, start="balance")
    robot.advance(300)
    assert robot.stop() == (True, "")
    tel = robot.run(400)
    assert robot.mode == BalanceMode.IDLE
    assert abs(tel["BALANCE_TRUTH"]["theta"][-1]) == pytest.approx(math.radians(75.0))
    ok, why = robot.balance()
    assert not ok and "FS_TILT" in why


def test_drive_a_distance_then_hold() -> None:
    params = RobotParams()
    robot = Robot(params, 1, start="balance")
    robot.advance(200)
    start = robot.state()["x_ref"]
    assert robot.drive(-0.3, 0.6) == (True, "")
    tel = robot.run(8 * 200)
    st = tel["BALANCE_STATE"]
    x_ref = st["x_ref"]
    v_ref = np.diff(x_ref) * params.loop_rate_hz
    assert np.max(np.abs(v_ref)) <= 0.3 + 1e-9
    accel = np.abs(np.diff(v_ref)) * params.loop_rate_hz
    # Within DRV_ACCEL, but for the last tick, which lands on the target from 2.5 mm/s.
    last = int(np.flatnonzero(v_ref)[-1])
    assert np.max(np.delete(accel, last)) <= params.drv_accel_m_s2 + 1e-6
    assert abs(v_ref[last]) < 0.003
    assert x_ref[-1] == pytest.approx(start - 0.6, abs=1e-12)
    assert robot.mode == BalanceMode.BALANCE
    assert tel["BALANCE_TRUTH"]["x"][-1] == pytest.approx(x_ref[-1], abs=0.02)
    assert any(text.startswith("drive: distance covered") for _, text in robot.pop_events())


def test_turn_on_the_spot_and_while_driving() -> None:
    params = RobotParams()
    robot = Robot(params, 2, start="balance")
    robot.advance(200)
    assert robot.turn(90.0) == (True, "")
    tel = robot.run(4 * 200)
    turning = (tel["BALANCE_STATE"]["flags"] & int(StateFlags.TURNING)) != 0
    assert 1.9 < turning.sum() / params.loop_rate_hz < 2.1  # 90 deg at TRN_RATE 45 deg/s
    assert math.degrees(tel["BALANCE_TRUTH"]["yaw"][-1]) == pytest.approx(90.0, abs=0.5)
    assert abs(tel["BALANCE_TRUTH"]["x"][-1]) < 0.02
    robot.drive(0.3)
    robot.turn(-45.0, 30.0)
    tel = robot.run(8 * 200)
    yaw = np.degrees(tel["BALANCE_TRUTH"]["yaw"])
    assert yaw[-1] == pytest.approx(45.0, abs=0.5)
    assert np.median(tel["BALANCE_TRUTH"]["x_dot"][-400:]) == pytest.approx(0.3, abs=0.02)


def _remote(robot: Robot, x: float, r: float, seconds: float, hz: float = 20.0) -> Telemetry:
    """Stream the sticks as a remote does (MANUAL_CONTROL at ``hz``) for ``seconds``."""
    ticks = round(200 / hz)
    parts = []
    for _ in range(round(seconds * hz)):
        assert robot.manual(x, r) == (True, "")
        parts.append(robot.run(ticks))
    return concat_telemetry(parts)


def test_manual_sticks_set_speed_and_yaw_rate() -> None:
    params = RobotParams()
    robot = Robot(params, 3, start="balance")
    robot.advance(200)
    tel = _remote(robot, 1.0, 0.5, 4.0)
    assert robot.mode == BalanceMode.MANUAL
    truth = tel["BALANCE_TRUTH"]
    assert truth["x_dot"][-1] == pytest.approx(params.drv_speed_m_s, abs=0.03)
    yaw_rate = math.degrees(truth["yaw_rate"][-1])
    assert yaw_rate == pytest.approx(0.5 * params.trn_rate_deg_s, abs=2.0)
    tel = _remote(robot, 0.0, 0.0, 6.0)
    assert abs(tel["BALANCE_TRUTH"]["x_dot"][-1]) < 0.03
    assert robot.mode == BalanceMode.MANUAL


def test_a_remote_that_goes_silent_stops_the_robot_after_fs_man_timeout() -> None:
    # The remote drives, then stops sending (killed) while the ground station's link
    # stays alive: within FS_MAN_TIMEOUT the robot brakes to a stop and holds balance.
    params = RobotParams()
    robot = Robot(params, 3, start="balance")
    robot.advance(200)
    robot.set_gcs_alive(True)
    _remote(robot, 1.0, 0.5, 3.0)
    robot.pop_events()
    assert robot.manual(1.0, 0.5) == (True, "")  # the remote's last frame
    last = robot.time_usec
    tel = robot.run(4 * 200)
    state = tel["BALANCE_STATE"]
    t = (state["time_usec"].astype(np.int64) - last) * 1e-6
    manual = t[state["mode"] == int(BalanceMode.MANUAL)]
    # In MANUAL until the timeout, then BALANCE: the reference brakes at DRV_ACCEL.
    assert manual.max() == pytest.approx(params.fs_man_timeout_s, abs=0.011)
    assert robot.mode == BalanceMode.BALANCE
    brake = params.drv_speed_m_s / params.drv_accel_m_s2
    after = t > params.fs_man_timeout_s + brake + 1.0
    assert np.all(np.abs(tel["BALANCE_TRUTH"]["x_dot"][after]) < 0.03)
    yaw_rate = np.degrees(tel["BALANCE_TRUTH"]["yaw_rate"][after])
    assert np.all(np.abs(yaw_rate) < 2.0)
    texts = [text for _sev, text in robot.pop_events()]
    assert any(
        text.startswith("manual: no MANUAL_CONTROL for") and "FS_MAN_TIMEOUT 1 s" in text
        for text in texts
    ), texts


def test_live_parameter_change_and_restart_only_ones() -> None:
    params = RobotParams()
    robot = Robot(params, 0, start="balance")
    robot.advance(300)
    new = from_values(RobotParams, {"POS_KP": 30.0, "LOOP_RATE": 400}, base=params)
    assert robot.set_params(new) == (True, "LOOP_RATE: takes effect at restart")
    assert robot.params == new
    assert robot.active_params.pos_kp == 30.0 and robot.active_params.loop_rate_hz == 200
    tel = robot.run(2)
    assert np.diff(tel["BALANCE_STATE"]["time_usec"])[0] == 5000
    assert robot.set_params(from_values(RobotParams, {"KF_COMP": 0}, base=new))[0]
    tel = robot.run(2)
    assert np.all((tel["BALANCE_STATE"]["flags"] & int(StateFlags.ACCEL_COMPENSATED)) == 0)


def test_events_are_popped_once() -> None:
    robot = Robot(RobotParams(), 0, start="balance")
    robot.advance(250)
    events = robot.pop_events()
    assert len(events) == 1 and events[0][1].startswith("balancing: gyro bias")
    assert robot.pop_events() == []
    assert robot.release_time_s == pytest.approx(0.995)
    assert robot.time_usec == 250 * 5000 and robot.ticks == 250


def test_a_joystick_streaming_centred_sticks_leaves_goto_and_turn_alone() -> None:
    params = RobotParams()
    robot = Robot(params, 4, start="balance")
    robot.advance(200)
    assert robot.goto(0.5) == (True, "")
    assert robot.turn(45.0) == (True, "")
    for _ in range(60):  # 6 s of MANUAL_CONTROL at 10 Hz, sticks at rest (a little off)
        assert robot.manual(0.01, -0.015) == (True, "")
        assert robot.mode != BalanceMode.MANUAL
        robot.advance(20)
    assert robot.mode == BalanceMode.BALANCE
    state = robot.state()
    assert state["x_ref"] == 0.5
    assert math.degrees(state["yaw_ref"]) == pytest.approx(45.0, abs=1e-9)
    texts = [text for _, text in robot.pop_events()]
    assert any(t.startswith("goto: arrived") for t in texts), texts
    assert any(t.startswith("turn: done") for t in texts), texts
    assert robot.manual(0.0, 0.0) == (True, "")
    assert robot.turn(-45.0) == (True, "")  # not refused as "manual control owns the yaw"
    # Sticks off centre take over; centred again, MANUAL stands still.
    assert robot.manual(0.5, 0.0) == (True, "")
    assert robot.mode == BalanceMode.MANUAL
    _remote(robot, 0.5, 0.0, 2.0, hz=10.0)
    tel = _remote(robot, 0.01, 0.0, 6.0, hz=10.0)
    assert robot.mode == BalanceMode.MANUAL
    assert robot.state()["man_x"] == 0.0 and robot.state()["man_r"] == 0.0
    assert abs(tel["BALANCE_TRUTH"]["x_dot"][-1]) < 0.03


def test_centred_sticks_are_ignored_by_a_robot_that_is_not_balancing() -> None:
    robot = Robot(RobotParams(), 0)
    assert robot.manual(0.0, 0.0) == (True, "")
    assert robot.mode == BalanceMode.IDLE
    assert robot.manual(0.3, 0.0) == (False, "not balancing (mode IDLE): send balance first")


_SCALES = [
    ("SIM_ENC_CPR", 44_000),
    ("SIM_R", 0.077),
    ("SIM_D", 0.45),
    ("MDL_R", 0.077),
    ("MDL_D", 0.45),
]


@pytest.mark.parametrize(("name", "value"), _SCALES)
def test_a_live_change_of_an_encoder_or_odometry_scale_waits_for_a_restart(
    name: str, value: float
) -> None:
    # Applied live, each would meet state kept on the old scale (the previous counts,
    # the position and yaw references): a jump of 10 cm, 9 deg or 26 m/s in the estimate.
    params = RobotParams()
    robot = Robot(params, 0, start="balance")
    robot.advance(200)
    robot.turn(90.0)
    robot.advance(600)
    robot.drive(0.4)
    robot.advance(600)
    before = robot.run(1)["BALANCE_STATE"]
    reply = robot.set_params(from_values(RobotParams, {name: value}, base=params))
    after = robot.run(20)["BALANCE_STATE"]
    x = np.concatenate([before["x"], after["x"]])
    yaw = np.concatenate([before["yaw"], after["yaw"]])
    dt = 1.0 / params.loop_rate_hz
    assert np.max(np.abs(np.diff(x))) < 0.5 * dt * 1.5
    assert np.max(np.abs(after["velocity"] - 0.4)) < 0.1
    assert np.max(np.abs(np.diff(yaw))) < 1e-3
    assert np.max(np.abs(after["torque_left"] + after["torque_right"])) < 1.0
    assert np.max(np.abs(after["torque_right"] - after["torque_left"])) < 1.0
    assert reply == (True, f"{name}: takes effect at restart")
    assert to_values(robot.params)[name] == value
    assert to_values(robot.active_params)[name] == to_values(params)[name]


def test_lowering_drv_speed_max_slows_a_drive_under_way() -> None:
    params = RobotParams()
    robot = Robot(params, 5, start="balance")
    robot.advance(200)
    assert robot.drive(0.6) == (True, "")
    robot.advance(3 * 200)
    lower = from_values(RobotParams, {"DRV_SPEED_MAX": 0.4}, base=params)
    assert robot.set_params(lower) == (True, "")
    tel = robot.run(4 * 200)
    v_ref = np.diff(tel["BALANCE_STATE"]["x_ref"]) * params.loop_rate_hz
    assert abs(v_ref[-1]) == pytest.approx(0.4, abs=1e-9)
    assert float(np.median(tel["BALANCE_TRUTH"]["x_dot"][-200:])) == pytest.approx(0.4, abs=0.03)
