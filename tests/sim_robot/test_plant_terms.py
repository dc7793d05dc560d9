"""The plant's terms beyond the paper: body inertia, drivetrain friction, motor deadband,
IMU mounting pitch, and the controller's demand logged beside the torque applied.

Checked against: the scenarios' metrics before these terms existed (a golden file: the
defaults are today's plant), the linearised pendulum's pole in closed form, the energy
the friction takes (the Lagrangian's energy against the friction's power), the deadband's
closed form, and the accelerometer's angle of a pitched IMU.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from analysis.metrics import control_metrics
from protocol.messages import StateFlags
from protocol.params import from_values
from sim_robot.layout import new_state, pack_params
from sim_robot.model import (
    FRICTION_W0,
    advance_plant,
    derivative,
    inertia_terms,
    model_terms,
    plant_accel,
)
from sim_robot.motors import wheel_torque
from sim_robot.params import RobotParams
from sim_robot.scenarios import SCENARIOS, run_scenario
from sim_robot.sensors import sample_sensors

GOLDEN = Path(__file__).parent / "golden" / "scenario_metrics.json"
TABLE_III = (0.5, 7.0, 0.07, 0.3, 9.8)  # M_w, M_b, R, L, g


# The paper's figures (the scenarios beyond them came after the golden file).
@pytest.mark.parametrize("name", [n for n in SCENARIOS if n in json.loads(GOLDEN.read_text())])
def test_the_defaults_keep_every_scenarios_metrics(name: str) -> None:
    # Written by the plant before SIM_JB, SIM_FRIC_*, SIM_MOT_DB and SIM_IMU_PITCH existed.
    golden = json.loads(GOLDEN.read_text())[name]
    run = run_scenario(name, seed=0)
    got = dataclasses.asdict(control_metrics(run.telemetry, run.params))
    assert {k: repr(v) if isinstance(v, float) else v for k, v in got.items()} == golden


def test_inertia_terms_of_a_rod_are_the_papers_and_solve_the_mass_matrix() -> None:
    _, mb, _, lc, _ = TABLE_III
    for th, thd in ((0.1, 0.5), (-0.4, -1.5)):
        rod = inertia_terms(th, thd, *TABLE_III, mb * lc * lc / 3.0)
        np.testing.assert_allclose(rod, model_terms(th, thd, *TABLE_III), rtol=1e-12)
        assert inertia_terms(th, thd, *TABLE_III, 0.0) == model_terms(th, thd, *TABLE_III)
    # The plant's mass-matrix solve with SIM_JB agrees with the f, g form of that inertia.
    p = from_values(RobotParams, {"SIM_JB": 0.4})
    rec = pack_params(p)[0]
    thdd, xdd, _ = plant_accel(rec, 0.2, 0.7, 3.0, 0.0, 0.0)
    f1, f2, g1, f3, f4, g2 = inertia_terms(0.2, 0.7, *TABLE_III, 0.4)
    assert thdd == pytest.approx(f1 + f2 + g1 * 3.0, rel=1e-12)
    assert xdd == pytest.approx(f3 + f4 + g2 * 3.0, rel=1e-12)


@pytest.mark.parametrize("jb", [0.05, 0.21, 1.0])
def test_body_inertia_sets_the_pendulums_pole(jb: float) -> None:
    # Closed form: with the torque off, th'' = (M_b + 3 M_w) M_b g L th / det at upright,
    # det = (J_B + M_b L^2)(M_b + 3 M_w) - (M_b L)^2; the unstable pole is its root.
    mw, mb, _, lc, g = TABLE_III
    det = (jb + mb * lc**2) * (mb + 3 * mw) - (mb * lc) ** 2
    pole = math.sqrt((mb + 3 * mw) * mb * g * lc / det)
    rec = pack_params(from_values(RobotParams, {"SIM_JB": jb}))[0]
    eps = 1e-6
    slope = plant_accel(rec, eps, 0.0, 0.0, 0.0, 0.0)[0] / eps
    a = np.array([[0.0, 1.0], [slope, 0.0]])
    assert max(np.linalg.eigvals(a).real) == pytest.approx(pole, rel=1e-6)
    # The rod's inertia gives the paper's sqrt(64.08) rad/s.
    rod = pack_params(RobotParams())[0]
    assert plant_accel(rod, eps, 0.0, 0.0, 0.0, 0.0)[0] / eps == pytest.approx(64.08, abs=1e-2)


def test_drivetrain_friction_takes_the_energy_its_power_says() -> None:
    # Second implementation: the Lagrangian's energy T + V falls by the integral of the
    # friction's power, sum over wheels of tau(w) w, w the wheel's speed to the body.
    p = from_values(
        RobotParams, {"MOT_MODEL": 0, "SIM_FRIC_V": 0.04, "SIM_FRIC_C": 0.03, "SIM_JB": 0.3}
    )
    rec = pack_params(p)[0]
    st = new_state(p, 0.05, 0.0, held=False)
    st["xd"] = 0.6
    st["yawd"] = 0.8
    st["mot_en"] = 1.0  # motors on, demanding nothing: only friction acts
    mb, lc, mw, g, r, d = p.sim_mb_kg, p.sim_l_m, p.sim_mw_kg, p.sim_g_m_s2, p.sim_r_m, p.sim_d_m
    m11, m22 = p.sim_jb_kgm2 + mb * lc**2, mb + 3 * mw
    j_yaw = (4 * p.sim_jyaw_kgm2 + 3 * d**2 * mw) / 4  # from yaw'' = 2 D C / (R (4J + 3D^2 M_w))

    def energy() -> float:
        th, thd, xd, yawd = (float(st[k][0]) for k in ("th", "thd", "xd", "yawd"))
        m12 = mb * lc * math.cos(th)
        kinetic = 0.5 * (m11 * thd**2 + 2 * m12 * thd * xd + m22 * xd**2)
        return kinetic + 0.5 * j_yaw * yawd**2 + mb * g * lc * math.cos(th)

    def power() -> float:
        thd, xd, yawd = (float(st[k][0]) for k in ("thd", "xd", "yawd"))
        total = 0.0
        for w in (xd / r - thd - 0.5 * d / r * yawd, xd / r - thd + 0.5 * d / r * yawd):
            tau = p.sim_fric_v * w + p.sim_fric_c_nm * min(max(w / FRICTION_W0, -1.0), 1.0)
            total += tau * w
        return total

    e0 = energy()
    lost = 0.0
    dt = rec["h"]
    for _ in range(400):  # 0.4 s, one physics step at a time (n_sub 1 below)
        p0 = power()
        one = rec.copy()
        one["n_sub"] = 1.0
        one["h"] = dt
        advance_plant(st[0], one)
        lost += 0.5 * dt * (p0 + power())
    assert lost > 0.01  # friction did take a visible share
    assert e0 - energy() == pytest.approx(lost, rel=2e-3)
    # The torque reported as applied is the motors' (none here), not the friction's.
    assert float(st["tq_l"][0]) == 0.0


def test_friction_slows_the_wheels_against_the_body() -> None:
    p = from_values(RobotParams, {"MOT_MODEL": 0, "SIM_FRIC_V": 0.1})
    rec = pack_params(p)[0]
    free = pack_params(from_values(RobotParams, {"MOT_MODEL": 0}))[0]
    # Rolling forward upright: friction drags the wheels back and the body forward.
    a_f = derivative(rec, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0, 0.0)
    a_0 = derivative(free, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0, 0.0)
    assert a_0[:3] == (0.0, 0.0, 0.0)
    assert a_f[1] < 0.0 < a_f[0]


def test_motor_deadband_is_lost_from_every_demand() -> None:
    for model in (0, 1):
        rec = pack_params(from_values(RobotParams, {"MOT_MODEL": model, "SIM_MOT_DB": 0.2}))[0]
        assert wheel_torque(rec, 0.15, 0.0, 1.0) == 0.0
        assert wheel_torque(rec, -0.2, 0.0, 1.0) == 0.0
        assert wheel_torque(rec, 1.0, 0.0, 1.0) == pytest.approx(0.8)
        assert wheel_torque(rec, -1.5, 0.0, 1.0) == pytest.approx(-1.3)


def test_a_pitched_imu_reads_the_body_angle_plus_its_mounting() -> None:
    alpha = 3.0
    p = from_values(RobotParams, {"SIM_IMU_PITCH": alpha, "SIM_NOISE": 0})
    st = new_state(p, 0.1, 0.0, held=True)
    sample_sensors(st[0], pack_params(p)[0], np.zeros(5))
    angle = math.atan2(-float(st["acc_x"][0]), float(st["acc_z"][0]))
    assert angle == pytest.approx(0.1 + math.radians(alpha), abs=1e-12)


@pytest.mark.parametrize(("model_deg", "error_deg"), [(0.0, 1.5), (1.5, 0.0)])
def test_the_estimate_carries_the_mounting_unless_the_model_knows_it(
    model_deg: float, error_deg: float
) -> None:
    run = run_scenario(
        "fig15",
        overrides={"SIM_IMU_PITCH": 1.5, "MDL_IMU_PITCH": model_deg, "SIM_NOISE": 0},
        duration=10.0,
    )
    est = run.telemetry["BALANCE_STATE"]["pitch"][-1000:]
    true = run.telemetry["BALANCE_TRUTH"]["theta"][-1000:]
    assert math.degrees(float(np.mean(est - true))) == pytest.approx(error_deg, abs=0.05)
    # Upright either way (a static body balances with its centre of mass over the axle).
    assert abs(math.degrees(float(np.mean(true)))) < 0.05


def test_the_demand_is_logged_beside_the_torque_applied() -> None:
    ideal = run_scenario("fig11", duration=2.0)
    state = ideal.telemetry["BALANCE_STATE"]
    # Ideal actuators deliver the demand (the applied torque is its mean over the substeps).
    np.testing.assert_allclose(state["torque_demand_left"], state["torque_left"], atol=1e-12)
    # On the DC motors from 25 deg the demand is clipped: the log shows by how much.
    clipped = run_scenario("fig12", actuators="realistic", duration=2.0)
    state = clipped.telemetry["BALANCE_STATE"]
    over = np.abs(state["torque_demand_left"]) > np.abs(state["torque_left"]) + 1.0
    assert over.sum() > 10
    assert np.all(state["flags"][over] & int(StateFlags.SATURATED))
    assert np.all(np.abs(state["torque_left"]) <= 4.6)
