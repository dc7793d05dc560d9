"""Actuators: ideal torque sources, or DC motors behind a current-limited driver.

The DC-motor model (MOT_MODEL 1, design notes section 3): the driver turns the torque
demand into a current command, limited to MOT_IMAX; the armature current is further
limited by what the supply voltage can push against the back-EMF,
``i in [(-V - k_e G w)/R_a, (V - k_e G w)/R_a]``, where ``w`` is the wheel's speed
relative to the body (the motor sits in the body). Wheel torque is ``eff G k_t i``
(the same efficiency both ways; no inductance, no thermal limit). With the defaults this
gives 9.2 N m peak total wheel torque, full torque up to 0.66 m/s and 1.32 m/s top speed.

A motor deadband (SIM_MOT_DB, both models): a demand within it gives no torque, a larger
one loses it, ``sign(d) max(|d| - db, 0)`` (the driver's and the brushes' static loss).

All functions are compiled; ``p`` is a parameter record (:data:`sim_robot.layout.PARAM_DTYPE`).
"""

from __future__ import annotations

from typing import Any

from sim_robot._jit import njit


@njit
def _dc_torque_window(p: Any, w_rel: float) -> tuple[float, float]:
    # The current window of the module docstring times eff G k_t, with the constants
    # folded (the physics' hot path).
    emf = p.ke_gear * w_rel
    lo = max((-p.vsup - emf) * p.tq_per_volt, -p.tq_max)
    hi = min((p.vsup - emf) * p.tq_per_volt, p.tq_max)
    if lo > hi:
        # Beyond the top speed the back-EMF alone drives the current.
        lo = hi
    return lo, hi


@njit
def torque_window(p: Any, w_rel: float) -> tuple[float, float]:
    """Wheel torque range (N m) one motor can deliver at ``w_rel`` (rad/s); ideal: +-inf."""
    if p.mot_model < 0.5:
        return -1e300, 1e300
    return _dc_torque_window(p, w_rel)


@njit
def deadband(demand: float, db: float) -> float:
    """``demand`` (N m) through a deadband of ``db`` (N m): 0 within it, else less ``db``."""
    if demand > db:
        return demand - db
    if demand < -db:
        return demand + db
    return 0.0


@njit
def wheel_torque(p: Any, demand: float, w_rel: float, enabled: float) -> float:
    """Torque (N m) one wheel receives for a ``demand`` (N m) at speed ``w_rel`` (rad/s):
    the driver's current command, clipped to what the current limit and the supply allow."""
    if enabled < 0.5:
        return 0.0
    if p.mot_db > 0.0:
        demand = deadband(demand, p.mot_db)
    if p.mot_model < 0.5:
        return demand
    lo, hi = _dc_torque_window(p, w_rel)
    torque: float = min(max(demand, lo), hi)
    return torque


def motor_figures(params: Any) -> dict[str, float]:
    """Headline figures of the DC-motor model of ``params`` (a RobotParams).

    Returns total continuous and peak wheel torque (N m; continuous = the rated current
    of a 30 W motor at 3000 rpm, for reference), the speed up to which full torque is
    available and the top speed (m/s).
    """
    kt, ra, imax = params.mot_kt, params.mot_ra_ohm, params.mot_imax_a
    gear, eff, v, r = params.mot_gear, params.mot_eff, params.mot_vsup_v, params.sim_r_m
    rated_current = 30.0 / (3000.0 * 2.0 * 3.141592653589793 / 60.0) / kt
    per_amp = eff * gear * kt
    return {
        "continuous_torque_nm": 2.0 * per_amp * rated_current,
        "peak_torque_nm": 2.0 * per_amp * imax,
        "full_torque_speed_m_s": (v - ra * imax) / (kt * gear) * r,
        "top_speed_m_s": v / (kt * gear) * r,
    }
