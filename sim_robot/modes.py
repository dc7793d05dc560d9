"""Mode machine, reference shaping and failsafes.

Modes (:class:`protocol.messages.BalanceMode`):

- IDLE: motors off. A robot built with ``start="idle"`` sits on its stand (held) until
  ``balance``; one stopped while balancing falls over.
- STARTUP: motors off and the robot held still for KF_HOLD s while the filter converges
  (restarted as at boot: angle 0, bias 0, covariance KF_P0) and the gyro bias is
  averaged; then the bias estimate is set to that average and the robot is released
  into BALANCE at the position where it stands, or, if the estimate is beyond FS_TILT
  then, let go into FALLEN without the motors ever engaging.
- BALANCE: hold position (a moving reference brakes to a stop at DRV_ACCEL first).
- DRIVE: the position reference moves at the commanded speed, reached at DRV_ACCEL;
  with a distance it stops there (trapezoidal profile), then BALANCE.
- GOTO: the same shaped profile to a set position, then BALANCE. With the speed-aware
  position loop (POS_MODE 2) a shaped reference moves no faster than that loop's speed
  limit.
- PITCH: the paper's theta_ref mode, position loop off. On the DC motors a speed guard
  (DRV_SPEED_MAX) brakes to a stop, since the motors would otherwise run out of torque.
- MANUAL: the RF remote: stick x -> speed x DRV_SPEED, stick r -> yaw rate r TRN_RATE.
  Sticks within MANUAL_DEADBAND of centre count as centred. A joystick streams
  MANUAL_CONTROL all the time, so centred sticks do not take over from another mode;
  in MANUAL they mean stand still. The sticks are a stream: with no MANUAL_CONTROL for
  FS_MAN_TIMEOUT the robot brakes to a stop and holds balance (the remote is gone).
- FALLEN: tilt beyond FS_TILT; motors cut at once. Balance needs |pitch| < FS_UPRIGHT.
- SYSID: balancing where it holds, with a logarithmic chirp (:mod:`sim_robot.chirp`)
  added to the pitch, position or yaw reference; entered from a hold (BALANCE at rest)
  only. It ends in BALANCE at the hold it started from when the chirp is over, or
  aborted: by any other command or off-centre sticks (:func:`leave_sysid`, from the
  command), by the estimate's tilt beyond SID_TILT_MAX, or by losing the ground station.

The fence (:mod:`sim_robot.fence`), in every motor mode: the position reference's speed
towards the fence's edge is what still stops it there, a reference beyond the edge is
put back at it, and PITCH brakes once its stopping distance is the room left. A motion
cut short at the edge, or a robot found outside the fence, raises a fence event and
brakes to a hold (FENCE_ACTION 1; with 2 the mission follower then returns to the
start); the next event comes once the robot has been REARM_M back inside the edge.

Turning (a yaw reference moving at TRN_RATE or the commanded rate) combines with every
motor mode. Losing the ground station (armed by a first heartbeat, then silence longer
than FS_GCS_TIMEOUT) stops DRIVE, GOTO, PITCH, MANUAL and any turn and holds balance; for
as long as it stays lost, motion commands (drive, goto, pitch, turn, manual with sticks
off centre) are refused. The next heartbeat ends the loss.

The per-tick machine (:func:`update_modes`) is compiled; the commands are plain Python
functions on a state record (they run once per command, not per tick). Events are
(tick, code, a, b) rows; :func:`event_text` turns them into STATUSTEXT.
"""

from __future__ import annotations

import math
from typing import Any, Final

from protocol.errors import ParamError
from protocol.messages import BalanceMode, Severity, SysidAxis
from protocol.params import from_values
from protocol.robot.mission import FENCE_TEXT
from protocol.robot.modes import MOTOR_MODES
from sim_robot._jit import njit
from sim_robot.chirp import chirp
from sim_robot.controller import is_motor_mode
from sim_robot.fence import REARM_M, fenced, stop_distance, stop_speed, update_fence
from sim_robot.layout import (
    DEG,
    M_BALANCE,
    M_DRIVE,
    M_FALLEN,
    M_GOTO,
    M_IDLE,
    M_MANUAL,
    M_PITCH,
    M_STARTUP,
    M_SYSID,
    REF_POSITION,
    REF_VELOCITY,
    SID_POSITION,
    SID_YAW,
    YAW_ANGLE,
    YAW_HOLD,
    YAW_RATE,
    boot_filter,
)
from sim_robot.params import RobotParams

EV_FALLEN: Final = 1
EV_RELEASED: Final = 2
EV_GCS_LOST: Final = 3
EV_GCS_BACK: Final = 4
EV_ARRIVED: Final = 5
EV_SPEED_GUARD: Final = 6
EV_DRIVE_DONE: Final = 7
EV_TURN_DONE: Final = 8
EV_MANUAL_LOST: Final = 9
EV_SYSID_DONE: Final = 10
EV_SYSID_TILT: Final = 11
EV_SYSID_GCS: Final = 12
# The fence (sim_robot.fence): held at its edge, found outside it; holding or returning.
EV_FENCE_EDGE_HOLD: Final = 13
EV_FENCE_EDGE_RETURN: Final = 14
EV_FENCE_OUT_HOLD: Final = 15
EV_FENCE_OUT_RETURN: Final = 16
#: FENCE_ACTION's values: hold balance where the fence stopped the robot, or go back to
#: the start.
FENCE_HOLD: Final = 1
FENCE_RETURN: Final = 2

#: The motor modes that follow a position reference (PITCH has none).
_POSITION_MODES: Final = (M_BALANCE, M_DRIVE, M_GOTO, M_MANUAL, M_SYSID)


@njit
def emit(s: Any, ev: Any, code: int, a: float, b: float) -> None:
    """Record event ``code`` with values ``a``, ``b`` in ``ev`` (shape (cap, 4)) if room."""
    n = s.n_ev
    if n < ev.shape[0]:
        ev[n, 0] = s.tick
        ev[n, 1] = code
        ev[n, 2] = a
        ev[n, 3] = b
    s.n_ev = n + 1


@njit
def _holds_position(mode: int) -> bool:
    return mode in _POSITION_MODES


@njit
def brake_to_hold(s: Any) -> None:
    """Switch to BALANCE, braking the position reference to a stop where it is.

    From a mode without a position reference (pitch) the reference starts at the robot's
    own position and speed, so the switch is smooth."""
    if not _holds_position(s.mode):
        s.x_ref = s.x_h
        s.v_ref = s.v_h
    s.ref_kind = REF_VELOCITY
    s.ref_v_tgt = 0.0
    s.mode = M_BALANCE


@njit
def fall(s: Any, p: Any, ev: Any) -> None:
    """Tilt failsafe: FALLEN, motors cut from this tick on."""
    s.mode = M_FALLEN
    if s.fell_tick < 0:
        s.fell_tick = s.tick
    emit(s, ev, EV_FALLEN, abs(s.kf_th) / DEG, p.fs_tilt / DEG)


@njit
def release(s: Any, ev: Any) -> None:
    """End of the start-up hold: calibrated bias in, robot let go, BALANCE where it stands."""
    s.held = 0.0
    if s.cal_n > 0.0:
        s.kf_b = s.cal_sum / s.cal_n
    s.mode = M_BALANCE
    s.x_ref = s.x_h
    s.v_ref = 0.0
    s.ref_kind = REF_VELOCITY
    s.ref_v_tgt = 0.0
    s.yaw_ref = s.yaw_h
    s.yaw_v = 0.0
    s.yaw_kind = YAW_HOLD
    s.z1 = 0.0
    s.rot_i = 0.0
    s.release_tick = s.tick
    emit(s, ev, EV_RELEASED, s.kf_b / DEG, s.cal_n)


@njit
def shape_position(s: Any, p: Any) -> bool:
    """Advance the position reference (x_ref, v_ref) by one tick; True on arrival.

    Velocity target: v_ref moves toward it at DRV_ACCEL. Position target: the speed that
    can still stop in time, capped at the commanded speed (a trapezoid). The stopping
    speed is the discrete one (steps of a dt down to zero cover a dt^2 n (n + 1) / 2),
    not sqrt(2 a d), so the profile lands on the target without a late speed jump."""
    dt = p.dt
    a = p.drv_accel
    dv_max = a * dt
    if s.ref_kind == REF_POSITION:
        d = s.ref_x_tgt - s.x_ref
        v_stop = 0.5 * (math.sqrt(dv_max * dv_max + 8.0 * a * abs(d)) - dv_max)
        v_des = math.copysign(min(s.ref_vmax, v_stop), d)
    else:
        d = 0.0
        v_des = s.ref_v_tgt
    if p.pos_mode > 1.5:
        # The speed-aware loop cannot follow a reference faster than its speed limit.
        v_des = min(max(v_des, -p.pos_vmax), p.pos_vmax)
    s.fn_press = 0.0
    fence = fenced(s)
    lim_f = math.inf
    lim_b = -math.inf
    if fence:
        # The fence's edge along the heading, ahead and behind, on the track's axis: the
        # reference's speed towards it is what still stops the reference there.
        lim_f = s.x_h + s.fn_ahead
        lim_b = s.x_h - s.fn_behind
        # A reference behind the robot has no more room than the robot itself, else it
        # would creep on at the speed that stops it in what it trails by.
        cap_f = stop_speed(min(lim_f - s.x_ref, s.fn_ahead), p.fence_brake, dt)
        cap_b = stop_speed(min(s.x_ref - lim_b, s.fn_behind), p.fence_brake, dt)
        if (v_des > 0.0 and cap_f < min(v_des, dv_max)) or (
            v_des < 0.0 and cap_b < min(-v_des, dv_max)
        ):
            s.fn_press = 1.0  # the motion asked for goes on beyond the edge
        v_des = min(max(v_des, -cap_b), cap_f)
    s.v_ref += min(max(v_des - s.v_ref, -dv_max), dv_max)
    step = s.v_ref * dt
    landing = step * d >= 0.0 and abs(step) >= abs(d)
    if s.ref_kind == REF_POSITION and (landing or (abs(d) < 1e-9 and abs(s.v_ref) <= dv_max)):
        # The last step lands on the target (or it is already there, to a nanometre).
        s.x_ref = s.ref_x_tgt
        s.v_ref = 0.0
        s.ref_kind = REF_VELOCITY
        s.ref_v_tgt = 0.0
        return True
    s.x_ref += step
    if fence:
        # Faster than the edge allows (the room shrank in a turn, the fence came while it
        # moved): the reference stops at the edge, and the loop brakes as it can.
        # More than a centimetre is a motion cut short (a step goto beyond the edge), not
        # the reference following a robot that settles at the edge.
        if s.x_ref > lim_f:
            s.fn_press = 1.0 if s.x_ref - lim_f > 0.01 else s.fn_press
            s.x_ref = lim_f
            s.v_ref = min(s.v_ref, 0.0)
        elif s.x_ref < lim_b:
            s.fn_press = 1.0 if lim_b - s.x_ref > 0.01 else s.fn_press
            s.x_ref = lim_b
            s.v_ref = max(s.v_ref, 0.0)
    return False


@njit
def end_sysid(s: Any) -> None:
    """Leave SYSID for BALANCE at the hold it excited around (the chirp removed)."""
    if s.sid_axis == SID_POSITION:
        s.x_ref = s.sid_x0
    elif s.sid_axis == SID_YAW:
        s.yaw_ref = s.sid_yaw0
    s.sid_val = 0.0
    s.v_ref = 0.0
    s.ref_kind = REF_VELOCITY
    s.ref_v_tgt = 0.0
    s.yaw_kind = YAW_HOLD
    s.mode = M_BALANCE


@njit
def sysid_step(s: Any, p: Any, ev: Any) -> None:
    """One tick of SYSID: the tilt margin, the chirp's value at this tick on its
    reference, the end when it is over."""
    if abs(s.kf_th) > s.sid_tilt:
        emit(s, ev, EV_SYSID_TILT, abs(s.kf_th) / DEG, s.sid_tilt / DEG)
        end_sysid(s)
        return
    t = s.sid_t
    value, freq, env = chirp(t, s.sid_f0, s.sid_f1, s.sid_tin, s.sid_trec, s.sid_tout)
    s.sid_el = t
    s.sid_freq = freq
    s.sid_env = env
    s.sid_val = s.sid_a * value
    if s.sid_axis == SID_POSITION:
        s.x_ref = s.sid_x0 + s.sid_val
        s.v_ref = 0.0
    elif s.sid_axis == SID_YAW:
        s.yaw_ref = s.sid_yaw0 + s.sid_val
    s.sid_t = t + p.dt
    if t >= s.sid_tin + s.sid_trec + s.sid_tout - 1e-9:
        emit(s, ev, EV_SYSID_DONE, t, 0.0)
        end_sysid(s)


@njit
def shape_yaw(s: Any, p: Any) -> bool:
    """Advance the yaw reference by one tick; True when a turn by an angle completes."""
    dt = p.dt
    if s.yaw_kind == YAW_ANGLE:
        d = s.yaw_tgt - s.yaw_ref
        step = s.yaw_rmax * dt
        if abs(d) <= step:
            s.yaw_ref = s.yaw_tgt
            s.yaw_v = 0.0
            s.yaw_kind = YAW_HOLD
            return True
        s.yaw_ref += math.copysign(step, d)
        s.yaw_v = math.copysign(s.yaw_rmax, d)
    elif s.yaw_kind == YAW_RATE:
        s.yaw_v = s.yaw_rmax
        s.yaw_ref += s.yaw_v * dt
    else:
        s.yaw_v = 0.0
    return False


@njit
def fence_event(s: Any, p: Any, ev: Any, outside: bool) -> None:
    """The fence stopped the robot at its edge (or found it outside the fence): the
    event, and FENCE_ACTION's first step, a hold where it is (a return to the start,
    FENCE_ACTION 2, is the mission follower's, told by ``fn_returns``)."""
    back = p.fence_action == FENCE_RETURN
    if outside:
        code = EV_FENCE_OUT_RETURN if back else EV_FENCE_OUT_HOLD
    else:
        code = EV_FENCE_EDGE_RETURN if back else EV_FENCE_EDGE_HOLD
    emit(s, ev, code, s.pn_h, s.pe_h)
    s.fn_events += 1
    if back:
        s.fn_returns += 1
    if s.mode == M_SYSID:
        end_sysid(s)
    elif s.mode != M_BALANCE:
        brake_to_hold(s)
    s.yaw_kind = YAW_HOLD


@njit
def watch_fence(s: Any, p: Any, ev: Any) -> None:
    """This tick's fence (:func:`sim_robot.fence.update_fence`), its latches re-armed
    once the robot is back inside, and the event of a robot found outside it."""
    update_fence(s, p)
    if not fenced(s):
        return
    if s.fn_clear > REARM_M:
        s.fn_held = 0.0
    if s.fn_out < 0.5 and s.fn_clear + p.fence_margin > REARM_M:
        s.fn_breach = 0.0
    if s.fn_out > 0.5 and s.fn_breach < 0.5:
        s.fn_breach = 1.0
        s.fn_held = 1.0
        fence_event(s, p, ev, True)


@njit
def update_modes(s: Any, p: Any, ev: Any) -> None:
    """One tick of the mode machine: GCS watchdog, tilt failsafe, start-up hold and
    calibration, reference shaping. Runs after the estimator, before the controller."""
    dt = p.dt
    # Ground-station watchdog.
    if s.gcs_cont > 0.5:
        s.gcs_age = 0.0
    else:
        s.gcs_age += dt
    lost = s.gcs_armed > 0.5 and s.gcs_age > p.fs_gcs_timeout
    if lost and s.gcs_lost < 0.5:
        s.gcs_lost = 1.0
        emit(s, ev, EV_GCS_LOST, s.gcs_age, 0.0)
    elif not lost and s.gcs_lost > 0.5:
        s.gcs_lost = 0.0
        emit(s, ev, EV_GCS_BACK, 0.0, 0.0)
    if lost:
        # Every tick while lost, not only the tick the loss is noticed: nothing may set
        # the robot moving again until the ground station is back.
        if s.mode == M_SYSID:
            emit(s, ev, EV_SYSID_GCS, s.gcs_age, 0.0)
            end_sysid(s)
        if s.mode == M_DRIVE or s.mode == M_GOTO or s.mode == M_MANUAL or s.mode == M_PITCH:
            brake_to_hold(s)
        s.yaw_kind = YAW_HOLD

    # Remote failsafe: MANUAL_CONTROL is a stream (a remote sends its sticks all the
    # time); when it stops, a remote is gone (a ground station killed mid-drive), and
    # the robot must not drive on while other ground stations' heartbeats keep the link
    # failsafe quiet.
    if s.mode == M_MANUAL:
        s.man_age += dt
        if s.man_age > p.fs_man_timeout:
            brake_to_hold(s)
            s.yaw_kind = YAW_HOLD
            emit(s, ev, EV_MANUAL_LOST, s.man_age, p.fs_man_timeout)

    # Tilt failsafe: cut the motors this very tick.
    if is_motor_mode(s.mode) and abs(s.kf_th) > p.fs_tilt:
        fall(s, p, ev)

    if is_motor_mode(s.mode):
        watch_fence(s, p, ev)

    if s.mode == M_STARTUP:
        s.cal_sum += s.gyr_p
        s.cal_n += 1.0
        s.hold_left -= 1
        if s.hold_left <= 0:
            if abs(s.kf_th) > p.fs_tilt:
                # Released beyond FS_TILT the balance law would ask for full torque at
                # once: let go with the motors off instead.
                s.held = 0.0
                fall(s, p, ev)
            else:
                release(s, ev)
        return

    mode = s.mode
    if mode == M_SYSID:
        sysid_step(s, p, ev)
    elif _holds_position(mode):
        if mode == M_MANUAL:
            s.ref_kind = REF_VELOCITY
            s.ref_v_tgt = s.man_x * p.drv_speed
            s.yaw_kind = YAW_RATE
            s.yaw_rmax = s.man_r * p.trn_rate
        arrived = shape_position(s, p)
        if s.fn_press > 0.5 and s.fn_held < 0.5:
            s.fn_held = 1.0
            fence_event(s, p, ev, False)
        elif arrived and mode == M_GOTO:
            s.mode = M_BALANCE
            emit(s, ev, EV_ARRIVED, s.x_ref, 0.0)
        elif arrived and mode == M_DRIVE:
            s.mode = M_BALANCE
            emit(s, ev, EV_DRIVE_DONE, s.x_ref, 0.0)
        elif (
            mode == M_DRIVE and s.ref_kind == REF_VELOCITY and s.ref_v_tgt == 0.0 and s.v_ref == 0.0
        ):
            s.mode = M_BALANCE
    elif mode == M_PITCH:
        # No position loop: the reference follows the robot, ready for a smooth switch.
        s.x_ref = s.x_h
        s.v_ref = s.v_h
        if p.mot_model > 0.5 and abs(s.v_h) > p.drv_speed_max:
            emit(s, ev, EV_SPEED_GUARD, s.v_h, p.drv_speed_max)
            brake_to_hold(s)
        elif fenced(s):
            # No reference to limit: the robot brakes once its stopping distance is the
            # room it has left along its motion.
            room = s.fn_ahead if s.v_h >= 0.0 else s.fn_behind
            if stop_distance(s.v_h, p) >= room:
                if s.fn_held < 0.5:
                    s.fn_held = 1.0
                    fence_event(s, p, ev, False)
                else:
                    brake_to_hold(s)

    if is_motor_mode(s.mode):
        if shape_yaw(s, p):
            emit(s, ev, EV_TURN_DONE, s.yaw_ref / DEG, 0.0)
    else:
        s.yaw_ref = s.yaw_h
        s.yaw_v = 0.0
        s.yaw_kind = YAW_HOLD
        s.x_ref = s.x_h
        s.v_ref = 0.0


# ---------------------------------------------------------------- commands (Python)
Reply = tuple[bool, str]

#: Stick deflection (of full scale) below which a MANUAL_CONTROL axis counts as centred.
MANUAL_DEADBAND: Final = 0.02


def _mode_name(mode: int) -> str:
    return BalanceMode(int(mode)).name


def _tilt_deg(s: Any) -> float:
    return abs(float(s["kf_th"])) / DEG


def _need_motor_mode(s: Any) -> str:
    """'' when the robot is balancing, else why a motion command is refused."""
    mode = int(s["mode"])
    if mode in MOTOR_MODES:
        return ""
    if mode == M_STARTUP:
        return f"starting up: balancing in {int(s['hold_left'])} ticks"
    return f"not balancing (mode {_mode_name(mode)}): send balance first"


def _gcs_lost(s: Any, params: RobotParams) -> str:
    """'' unless the ground station is lost, else why a motion command is refused.

    The watchdog's own condition, not the flag of the last tick, so a heartbeat lets
    the next command through at once."""
    age = float(s["gcs_age"])
    if float(s["gcs_armed"]) > 0.5 and age > params.fs_gcs_timeout_s:
        return (
            f"ground station lost: no heartbeat for {age:.1f} s"
            f" (FS_GCS_TIMEOUT {params.fs_gcs_timeout_s:g} s); holding balance"
        )
    return ""


def _may_move(s: Any, params: RobotParams) -> str:
    """'' if a motion command may start now, else why not."""
    return _need_motor_mode(s) or _gcs_lost(s, params)


def _continue_reference(s: Any) -> None:
    """Start a shaped motion from the current reference, or from the robot if none."""
    if int(s["mode"]) not in _POSITION_MODES:
        s["x_ref"] = s["x_h"]
        s["v_ref"] = s["v_h"]


def cmd_balance(s: Any, params: RobotParams) -> Reply:
    """Stand up and hold balance (from idle/fallen), or brake and hold (while moving)."""
    mode = int(s["mode"])
    tilt = _tilt_deg(s)
    if mode == M_STARTUP:
        return True, ""
    if mode in MOTOR_MODES:
        # Brake to a stop and hold there; a turn stops where the yaw reference is.
        _continue_reference(s)
        s["ref_kind"] = REF_VELOCITY
        s["ref_v_tgt"] = 0.0
        s["mode"] = M_BALANCE
        s["yaw_kind"] = YAW_HOLD
        return True, ""
    if mode == M_FALLEN and tilt >= params.fs_upright_deg:
        return False, (
            f"fallen: tilt {tilt:.0f} deg; stand it up within FS_UPRIGHT"
            f" {params.fs_upright_deg:g} deg first"
        )
    if tilt >= params.fs_tilt_deg:
        return False, (
            f"tilt {tilt:.0f} deg beyond FS_TILT {params.fs_tilt_deg:g}: stand it up first"
        )
    s["cal_sum"] = 0.0
    s["cal_n"] = 0.0
    s["z1"] = 0.0
    s["rot_i"] = 0.0
    if float(s["held"]) > 0.5:
        # On the stand: hold while the filter converges and the gyro is calibrated. The
        # filter restarts as at boot (a fall may have left it far off).
        s["mode"] = M_STARTUP
        s["hold_left"] = round(params.kf_hold_s * params.loop_rate_hz)
        boot_filter(s, params)
    else:
        # Already free (caught while tipping over): no hold is possible, engage now.
        s["mode"] = M_BALANCE
        s["x_ref"] = s["x_h"]
        s["v_ref"] = 0.0
        s["ref_kind"] = REF_VELOCITY
        s["ref_v_tgt"] = 0.0
        s["yaw_ref"] = s["yaw_h"]
        s["yaw_kind"] = YAW_HOLD
        s["release_tick"] = s["tick"]
    return True, ""


def cmd_stop(s: Any) -> Reply:
    """Motors off. A fallen robot stays FALLEN; a start-up is abandoned."""
    if int(s["mode"]) != M_FALLEN:
        s["mode"] = M_IDLE
    s["mot_en"] = 0.0
    return True, ""


def _speed_check(speed: float, params: RobotParams) -> str:
    if not math.isfinite(speed):
        return f"speed {speed} is not a finite number"
    if abs(speed) > params.drv_speed_max_m_s:
        return f"speed {abs(speed):g} m/s > DRV_SPEED_MAX {params.drv_speed_max_m_s:g}"
    return ""


def cmd_drive(s: Any, params: RobotParams, speed_m_s: float, distance_m: float) -> Reply:
    """Drive at ``speed_m_s`` (signed); with ``distance_m`` > 0 stop after that distance."""
    why = _may_move(s, params) or _speed_check(speed_m_s, params)
    if not why and not (math.isfinite(distance_m) and distance_m >= 0.0):
        why = f"distance {distance_m} must be a finite number >= 0"
    if why:
        return False, why
    _continue_reference(s)
    if distance_m > 0.0 and speed_m_s != 0.0:
        s["ref_kind"] = REF_POSITION
        s["ref_x_tgt"] = float(s["x_ref"]) + math.copysign(distance_m, speed_m_s)
        s["ref_vmax"] = abs(speed_m_s)
    else:
        s["ref_kind"] = REF_VELOCITY
        s["ref_v_tgt"] = speed_m_s
    s["mode"] = M_DRIVE
    return True, ""


def cmd_goto(s: Any, params: RobotParams, x_m: float, speed_m_s: float, step: bool) -> Reply:
    """Go to ``x_m`` along the shaped profile (``step``: jump the reference, as in the
    paper's simulation)."""
    speed = params.drv_speed_m_s if speed_m_s == 0.0 else abs(speed_m_s)
    why = _may_move(s, params) or _speed_check(speed, params)
    if not why and not math.isfinite(x_m):
        why = f"position {x_m} is not a finite number"
    if why:
        return False, why
    _continue_reference(s)
    if step:
        s["x_ref"] = x_m
        s["v_ref"] = 0.0
        s["ref_kind"] = REF_VELOCITY
        s["ref_v_tgt"] = 0.0
        s["mode"] = M_BALANCE
    else:
        s["ref_kind"] = REF_POSITION
        s["ref_x_tgt"] = x_m
        s["ref_vmax"] = speed
        s["mode"] = M_GOTO
    return True, ""


def cmd_turn(s: Any, params: RobotParams, angle_deg: float, rate_deg_s: float) -> Reply:
    """Turn by ``angle_deg`` (positive left) at ``rate_deg_s`` (0: TRN_RATE)."""
    why = _may_move(s, params)
    if not why and not (math.isfinite(angle_deg) and math.isfinite(rate_deg_s)):
        why = "angle and rate must be finite numbers"
    if not why and not 0.0 <= rate_deg_s <= 720.0:
        why = f"rate {rate_deg_s:g} deg/s outside 0 .. 720"
    if not why and int(s["mode"]) == M_MANUAL:
        why = "manual control owns the yaw: leave manual first"
    if why:
        return False, why
    rate = params.trn_rate_deg_s if rate_deg_s == 0.0 else rate_deg_s
    s["yaw_kind"] = YAW_ANGLE
    s["yaw_tgt"] = float(s["yaw_ref"]) + angle_deg * DEG
    s["yaw_rmax"] = rate * DEG
    return True, ""


def cmd_steer(s: Any, params: RobotParams, rate_rad_s: float) -> Reply:
    """Steer a drive under way: the yaw reference moves at ``rate_rad_s`` (left positive,
    within TRN_RATE), 0 holds it. The mission follower's line tracker calls it every
    tick; outside DRIVE and GOTO it is refused (holding, in BALANCE, is not)."""
    why = _may_move(s, params)
    mode = int(s["mode"])
    if not why and mode not in (M_DRIVE, M_GOTO) and not (mode == M_BALANCE and rate_rad_s == 0):
        why = f"steering is for a drive under way, not {_mode_name(mode)}"
    if not why and not math.isfinite(rate_rad_s):
        why = "rate must be a finite number"
    if why:
        return False, why
    limit = params.trn_rate_deg_s * DEG
    rate = min(max(rate_rad_s, -limit), limit)
    if rate == 0.0:
        s["yaw_kind"] = YAW_HOLD
        s["yaw_v"] = 0.0
    else:
        s["yaw_kind"] = YAW_RATE
        s["yaw_rmax"] = rate
    return True, ""


def cmd_pitch(s: Any, params: RobotParams, pitch_deg: float) -> Reply:
    """Track ``pitch_deg`` with the position loop off (the paper's theta_ref mode)."""
    why = _may_move(s, params)
    limit = min(30.0, params.fs_tilt_deg)
    if not why and not (math.isfinite(pitch_deg) and abs(pitch_deg) < limit):
        why = f"pitch {pitch_deg:g} deg outside -{limit:g} .. {limit:g}"
    if why:
        return False, why
    s["pitch_cmd"] = pitch_deg * DEG
    s["mode"] = M_PITCH
    return True, ""


def cmd_manual(s: Any, params: RobotParams, x: float, r: float) -> Reply:
    """RF remote sticks: ``x`` forward, ``r`` yaw (left positive), each -1 .. 1.

    Each stick within MANUAL_DEADBAND of centre counts as centred. Centred sticks are
    accepted in every mode but change only MANUAL (to standing still): a joystick
    streams them all the time, and they must not override a goto, a drive or a turn."""
    if not (math.isfinite(x) and math.isfinite(r) and abs(x) <= 1.0 and abs(r) <= 1.0):
        return False, f"sticks ({x:g}, {r:g}) outside -1 .. 1"
    s["man_age"] = 0.0  # the remote is there (FS_MAN_TIMEOUT)
    x = 0.0 if abs(x) < MANUAL_DEADBAND else x
    r = 0.0 if abs(r) < MANUAL_DEADBAND else r
    centred = x == 0.0 and r == 0.0
    if centred and int(s["mode"]) != M_MANUAL:
        return True, ""
    why = "" if centred else _may_move(s, params)
    if why:
        return False, why
    _continue_reference(s)
    s["man_x"] = x
    s["man_r"] = r
    s["mode"] = M_MANUAL
    return True, ""


#: SYSID command argument -> its parameter (the default when the argument is None).
SYSID_PARAMS: Final = {
    "axis": "SID_AXIS",
    "magnitude": "SID_MAGNITUDE",
    "f_start_hz": "SID_F_START_HZ",
    "f_stop_hz": "SID_F_STOP_HZ",
    "rec_s": "SID_T_REC",
    "fade_in_s": "SID_T_FADE_IN",
    "fade_out_s": "SID_T_FADE_OUT",
}


def sysid_settings(params: RobotParams, given: dict[str, float | None]) -> RobotParams:
    """``params`` with the SYSID command's arguments ``given`` (keys of
    :data:`SYSID_PARAMS`; None keeps the parameter) as their SID_ values: each checked
    against the parameter's range (ParamError)."""
    values = {SYSID_PARAMS[k]: float(v) for k, v in given.items() if v is not None}
    return from_values(RobotParams, values, base=params)


def describe_sysid(p: RobotParams) -> str:
    """One line for the chirp of the SID_ values of ``p``."""
    axis = SysidAxis(p.sid_axis)
    unit = "m" if axis == SysidAxis.POSITION else "deg"
    return (
        f"sysid: {axis.name.lower()} chirp {p.sid_magnitude:g} {unit}, {p.sid_f_start_hz:g}"
        f" .. {p.sid_f_stop_hz:g} Hz over {p.sid_t_rec_s:g} s (fade in {p.sid_t_fade_in_s:g} s,"
        f" out {p.sid_t_fade_out_s:g} s)"
    )


def cmd_sysid(s: Any, params: RobotParams, given: dict[str, float | None]) -> Reply:
    """Start the SYSID chirp from a hold: ``given`` as for :func:`sysid_settings`.

    Refused, with the reason, unless the robot balances at rest in BALANCE with the
    ground station there, and for settings out of range or beyond what the loop can
    carry (a stop frequency above a quarter of the loop rate) or the tilt margin."""
    why = _may_move(s, params)
    mode = int(s["mode"])
    if not why and mode != M_BALANCE:
        why = f"busy ({_mode_name(mode)}): sysid starts from a hold; send balance first"
    if not why and (float(s["v_ref"]) != 0.0 or int(s["ref_kind"]) != REF_VELOCITY):
        why = "still coming to a stop: sysid starts from a hold"
    if why:
        return False, why
    try:
        p = sysid_settings(params, given)
    except ParamError as exc:
        return False, str(exc)
    top = params.loop_rate_hz / 4.0
    if max(p.sid_f_start_hz, p.sid_f_stop_hz) > top:
        return False, f"frequency above {top:g} Hz (a quarter of LOOP_RATE)"
    if p.sid_magnitude <= 0.0:
        return False, "magnitude must be > 0"
    axis = SysidAxis(p.sid_axis)
    if axis == SysidAxis.PITCH and p.sid_magnitude >= p.sid_tilt_max_deg:
        return False, (
            f"magnitude {p.sid_magnitude:g} deg reaches SID_TILT_MAX {p.sid_tilt_max_deg:g} deg"
        )
    s["sid_axis"] = int(axis)
    s["sid_a"] = p.sid_magnitude * (1.0 if axis == SysidAxis.POSITION else DEG)
    s["sid_f0"] = p.sid_f_start_hz
    s["sid_f1"] = p.sid_f_stop_hz
    s["sid_tin"] = p.sid_t_fade_in_s
    s["sid_trec"] = p.sid_t_rec_s
    s["sid_tout"] = p.sid_t_fade_out_s
    s["sid_tilt"] = p.sid_tilt_max_deg * DEG
    s["sid_x0"] = s["x_ref"]
    s["sid_yaw0"] = s["yaw_ref"]
    s["sid_t"] = 0.0
    s["sid_val"] = 0.0
    s["yaw_kind"] = YAW_HOLD
    s["mode"] = M_SYSID
    return True, ""


def leave_sysid(s: Any) -> float:
    """End a running SYSID at once (a command aborts it), as :func:`end_sysid` does in
    the loop; returns how long it ran (s), or -1 if it was not running."""
    if int(s["mode"]) != M_SYSID:
        return -1.0
    axis = int(s["sid_axis"])
    if axis == SID_POSITION:
        s["x_ref"] = s["sid_x0"]
    elif axis == SID_YAW:
        s["yaw_ref"] = s["sid_yaw0"]
    s["sid_val"] = 0.0
    s["v_ref"] = 0.0
    s["ref_kind"] = REF_VELOCITY
    s["ref_v_tgt"] = 0.0
    s["yaw_kind"] = YAW_HOLD
    s["mode"] = M_BALANCE
    return float(s["sid_t"])


def cmd_push(s: Any, force_n: float, duration_s: float) -> Reply:
    """Simulator only: push the body's centre of mass with ``force_n`` for ``duration_s``."""
    if not (math.isfinite(force_n) and abs(force_n) <= 10_000.0):
        return False, f"force {force_n:g} N outside -10000 .. 10000"
    if not (math.isfinite(duration_s) and 0.0 < duration_s <= 60.0):
        return False, f"duration {duration_s:g} s outside 0 .. 60 (exclusive of 0)"
    s["push_f"] = force_n
    s["push_t"] = duration_s
    return True, ""


# ---------------------------------------------------------------- events
def _deg_text(a: float) -> str:
    """Whole degrees, or tenths when a whole number would hide the difference (45.3)."""
    return f"{a:.0f}" if abs(a - round(a)) < 0.05 else f"{a:.1f}"


def event_text(code: int, a: float, b: float) -> tuple[int, str]:
    """(MAV_SEVERITY, STATUSTEXT) of an event row's code and values."""
    if code == EV_FALLEN:
        return int(Severity.CRITICAL), f"fallen: tilt {_deg_text(a)} deg > FS_TILT {b:g}"
    if code == EV_RELEASED:
        return int(Severity.INFO), f"balancing: gyro bias {a:.3f} deg/s from {b:.0f} samples"
    if code == EV_GCS_LOST:
        return int(Severity.WARNING), (
            f"GCS lost: no ground station heartbeat for {a:.1f} s, holding balance"
        )
    if code == EV_GCS_BACK:
        return int(Severity.INFO), "GCS link regained: ground station heartbeat back"
    if code == EV_ARRIVED:
        return int(Severity.INFO), f"goto: arrived at x {a:.2f} m"
    if code == EV_SPEED_GUARD:
        return int(Severity.WARNING), (
            f"pitch: speed {abs(a):.2f} m/s > DRV_SPEED_MAX {b:g}, braking"
        )
    if code == EV_DRIVE_DONE:
        return int(Severity.INFO), f"drive: distance covered, holding at x {a:.2f} m"
    if code == EV_TURN_DONE:
        return int(Severity.INFO), f"turn: done, yaw {a:.0f} deg"
    if code == EV_MANUAL_LOST:
        return int(Severity.WARNING), (
            f"manual: no MANUAL_CONTROL for {a:.1f} s (FS_MAN_TIMEOUT {b:g} s), holding balance"
        )
    if code == EV_SYSID_DONE:
        return int(Severity.INFO), f"sysid: done after {a:.1f} s, holding balance"
    if code == EV_SYSID_TILT:
        return int(Severity.WARNING), (
            f"sysid: aborted: tilt {_deg_text(a)} deg > SID_TILT_MAX {b:g}"
        )
    if code == EV_SYSID_GCS:
        return int(Severity.WARNING), (
            f"sysid: aborted: no GCS heartbeat for {a:.1f} s"
        )
    if code in (EV_FENCE_EDGE_HOLD, EV_FENCE_EDGE_RETURN, EV_FENCE_OUT_HOLD, EV_FENCE_OUT_RETURN):
        where = "outside at" if code in (EV_FENCE_OUT_HOLD, EV_FENCE_OUT_RETURN) else "edge at"
        then = "return" if code in (EV_FENCE_EDGE_RETURN, EV_FENCE_OUT_RETURN) else "hold"
        # Within one STATUSTEXT (50 characters): "fence: edge at N -12.34 E -12.34 m, return".
        return int(Severity.WARNING), f"{FENCE_TEXT}{where} N {a:.2f} E {b:.2f} m, {then}"
    return int(Severity.DEBUG), f"event {code} ({a:g}, {b:g})"
