"""The tilt Kalman filter.

Checked against the steady gains of design notes section 4 (closed form), filterpy's
KalmanFilter (a second implementation), and the robot's own on-board estimate in a
seeded lockstep run (the step over the logged inputs must reproduce it exactly). The
replay of a log, which folds this step, is tested in tests/analysis/test_replay.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from protocol.params import from_values
from protocol.robot.filter import Q_ANGLE, Q_BIAS, R
from sim_robot.estimator import DEG2, initial_covariance, kf_noise_si, kf_step
from sim_robot.layout import M_BALANCE, concat_telemetry
from sim_robot.lockstep import Robot
from sim_robot.params import RobotParams

_KEYS = ("pitch", "bias", "P00", "P01", "P11", "innovation", "S", "K0", "K1")


def _steps(
    u: np.ndarray,
    z: np.ndarray,
    dt: float,
    kf: tuple[float, float, float] = (Q_ANGLE, Q_BIAS, R),
    x0: tuple[float, float] = (0.0, 0.0),
    p0: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """kf_step, called once per sample from Python (KF_ units ``kf``): what it returns."""
    qa, qb, r = kf_noise_si(*kf)
    p = initial_covariance() if p0 is None else p0
    state = (x0[0], x0[1], float(p[0, 0]), float(p[0, 1]), float(p[1, 1]))
    rows = []
    for uk, zk in zip(u, z, strict=True):
        out = kf_step(*state, float(uk), float(zk), dt, qa, qb, r)
        state = out[:5]
        rows.append(out)
    cols = np.array(rows, dtype=np.float64).reshape(-1, len(_KEYS)).T
    return dict(zip(_KEYS, cols, strict=True))


@pytest.mark.parametrize(("rate", "gains"), [(100, (0.0196, -0.0162)), (200, (0.0121, -0.0115))])
def test_steady_state_gains_match_the_design_notes(rate: int, gains: tuple[float, float]) -> None:
    n = 30 * rate
    out = _steps(np.zeros(n), np.zeros(n), 1.0 / rate, p0=initial_covariance(1.0))
    assert out["K0"][-1] == pytest.approx(gains[0], abs=1e-3)
    assert out["K1"][-1] == pytest.approx(gains[1], abs=1e-3)


def _filterpy(dt: float, deg: bool) -> KalmanFilter:
    scale = 1.0 if deg else DEG2
    kf = KalmanFilter(dim_x=2, dim_z=1, dim_u=1)
    kf.F = np.array([[1.0, -dt], [0.0, 1.0]])
    kf.B = np.array([[dt], [0.0]])
    kf.H = np.array([[1.0, 0.0]])
    kf.Q = np.diag([0.001, 0.004]) * dt * scale
    kf.R = np.array([[0.15 * scale]])
    kf.P = np.eye(2) * scale
    kf.x = np.zeros((2, 1))
    return kf


@pytest.mark.parametrize("seed", [0, 1])
def test_filter_equals_filterpy_in_radians_and_in_the_papers_degrees(seed: int) -> None:
    rng = np.random.default_rng(seed)
    dt, n = 0.005, 2000
    truth = 0.2 * np.sin(np.arange(n) * dt * 3.0)
    u = np.gradient(truth, dt) + 0.01 + 0.003 * rng.standard_normal(n)
    z = truth + 0.007 * rng.standard_normal(n)
    ours = _steps(u, z, dt)
    for deg in (False, True):
        kf = _filterpy(dt, deg)
        k = 1.0 / math.radians(1.0) if deg else 1.0
        for i in range(n):
            kf.predict(u=np.array([[u[i] * k]]))
            kf.update(np.array([[z[i] * k]]))
            got = (ours["pitch"][i] * k, ours["bias"][i] * k, ours["P00"][i] * k * k)
            want = (kf.x[0, 0], kf.x[1, 0], kf.P[0, 0])
            np.testing.assert_allclose(
                got, want, rtol=1e-9, atol=1e-12, err_msg=f"seed {seed} i {i}"
            )
            np.testing.assert_allclose(
                (ours["P01"][i] * k * k, ours["P11"][i] * k * k, ours["innovation"][i] * k),
                (kf.P[0, 1], kf.P[1, 1], kf.y[0, 0]),
                rtol=1e-9,
                atol=1e-12,
                err_msg=f"seed {seed} i {i}",
            )
            assert ours["S"][i] * k * k == pytest.approx(kf.S[0, 0], rel=1e-9)


@pytest.fixture(scope="module")
def noisy_run() -> tuple[RobotParams, dict[str, dict[str, np.ndarray]]]:
    params = from_values(RobotParams, {"KF_R": 0.2, "KF_Q_BIAS": 0.003})
    robot = Robot(params, 11, theta0_rad=math.radians(3.0), start="balance")
    parts = [robot.run(400)]
    robot.goto(0.5)
    parts.append(robot.run(1200))
    return params, concat_telemetry(parts)


def test_the_step_reproduces_the_onboard_estimate_exactly(noisy_run: tuple) -> None:
    params, tel = noisy_run
    st = tel["BALANCE_STATE"]
    dt = 1.0 / params.loop_rate_hz
    kf = (params.kf_q_angle, params.kf_q_bias, params.kf_r)
    release = int(np.flatnonzero(st["mode"] == M_BALANCE)[0])
    # From boot up to the start-up hold's end (where the bias is reset to its average).
    boot = _steps(
        st["gyro_rate"][:release],
        st["accel_pitch"][:release],
        dt,
        kf,
        p0=initial_covariance(params.kf_p0),
    )
    assert np.array_equal(boot["pitch"], st["pitch"][:release])
    assert np.array_equal(boot["P00"], st["cov_angle"][:release])
    # From a logged row on, as a replay after a gap would.
    k = release
    p0 = np.array(
        [
            [st["cov_angle"][k], st["cov_angle_bias"][k]],
            [st["cov_angle_bias"][k], st["cov_bias"][k]],
        ]
    )
    out = _steps(
        st["gyro_rate"][k + 1 :],
        st["accel_pitch"][k + 1 :],
        dt,
        kf,
        x0=(float(st["pitch"][k]), float(st["gyro_bias"][k])),
        p0=p0,
    )
    for ours, logged in [
        ("pitch", "pitch"),
        ("bias", "gyro_bias"),
        ("P00", "cov_angle"),
        ("P01", "cov_angle_bias"),
        ("P11", "cov_bias"),
        ("innovation", "innovation"),
        ("S", "innovation_var"),
    ]:
        assert np.array_equal(out[ours], st[logged][k + 1 :]), ours


def test_compensation_removes_the_robots_own_acceleration(noisy_run: tuple) -> None:
    _, tel = noisy_run
    st, truth, sens = tel["BALANCE_STATE"], tel["BALANCE_TRUTH"], tel["BALANCE_SENSORS"]
    moving = np.flatnonzero(st["flags"] & 1)[10:]
    raw = np.arctan2(-sens["accel_x"], sens["accel_z"])
    err_raw = raw[moving] - truth["theta"][moving]
    # The compensated measurement is centred one tick back (see estimator.estimate).
    err_comp = st["accel_pitch"][moving] - truth["theta"][moving - 1]
    rms_raw = float(np.sqrt(np.mean(err_raw**2)))
    rms_comp = float(np.sqrt(np.mean(err_comp**2)))
    assert rms_comp < rms_raw / 3, (rms_comp, rms_raw)
    # The estimate itself: better than either measurement.
    err_est = st["pitch"][moving] - truth["theta"][moving]
    assert float(np.sqrt(np.mean(err_est**2))) < math.radians(0.3)
