"""Exact replay of the robot's filter on real logs, and re-filtering against filterpy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.errors import BadValueError, MissingDataError
from analysis.load import load_log
from analysis.refilter import refilter
from analysis.replay import (
    REPLAY_TOLERANCE_RAD,
    check_replay,
    filter_inputs,
    filter_log,
    fold,
    negative_log_likelihood,
)
from protocol.log import LogWriter
from sim_robot.estimator import initial_covariance, kf_noise_si, kf_step


def test_replay_reproduces_a_scenario_log(scenario_log) -> None:
    fl = filter_log(load_log(scenario_log))
    check = check_replay(fl)
    assert len(check.segments) == 1 and check.unexplained_restarts == 0
    assert check.releases == 1  # the start-up hold's end: the bias calibration is followed
    assert check.max_pitch_diff_rad <= REPLAY_TOLERANCE_RAD
    assert all(s.max_bias_diff_rad_s <= 1e-6 for s in check.segments)


def test_replay_reproduces_a_lossy_recording_across_a_robot_restart(recording) -> None:
    log = load_log(recording.path)
    assert log.clock == "unix" and recording.dropped > 0
    fl = filter_log(log)
    check = check_replay(fl)
    kinds = [s.segment.begins_with for s in check.segments]
    assert kinds.count("restart") == 1, kinds
    assert kinds.count("gap") >= 10  # 3 % of 200 Hz telemetry lost over ~7 s
    for s in check.segments:
        assert s.max_pitch_diff_rad <= REPLAY_TOLERANCE_RAD, s.segment
    assert check.unexplained_restarts == 0
    # The second robot started up too: its filter restart and release are followed.
    assert check.startup_resets >= 1 and check.releases >= 1
    # KF_R changed mid-run, the replay used it from the row the robot did.
    assert set(np.round(fl.r, 6)) == {0.15, round(recording.kf_r_set, 6)}


def test_refiltering_equals_filterpy_on_the_same_inputs(scenario_log) -> None:
    from filterpy.kalman import KalmanFilter

    log = load_log(scenario_log)
    fl = filter_log(log)
    qa, qb, r = 0.0005, 0.0002, 0.3
    ours = fold(fl, qa, qb, r)
    deg2 = (math.pi / 180) ** 2
    dt = fl.dt_s
    # One segment from the logged start; after the release the bias is reset, so run
    # filterpy up to the release row.
    release = int(np.flatnonzero(fl.action & 4)[0])
    kf = KalmanFilter(dim_x=2, dim_z=1, dim_u=1)
    kf.F = np.array([[1.0, -dt], [0.0, 1.0]])
    kf.B = np.array([[dt], [0.0]])
    kf.H = np.array([[1.0, 0.0]])
    kf.Q = np.diag([qa, qb]) * deg2 * dt
    kf.R = np.array([[r * deg2]])
    kf.x = fl.seed[:2, 0].reshape(2, 1).copy()
    kf.P = np.array([[fl.seed[2, 0], fl.seed[3, 0]], [fl.seed[3, 0], fl.seed[4, 0]]])
    theirs = []
    for k in range(1, release):
        kf.predict(u=np.array([[fl.u[k]]]))
        kf.update(np.array([[fl.z[k]]]))
        theirs.append(kf.x[0, 0])
    assert np.max(np.abs(np.array(theirs) - ours["pitch"][1:release])) <= 1e-9


def test_the_replay_of_bare_inputs_is_the_robots_step_from_boot() -> None:
    rng = np.random.default_rng(4)
    n, dt, kf = 500, 0.005, (0.002, 0.001, 0.2)
    u = 0.01 + 0.05 * rng.standard_normal(n)
    z = 0.02 * rng.standard_normal(n)
    ours = fold(filter_inputs(u, z, dt, *kf, p0=2.0))
    # The step called from Python, sample by sample, from the boot state.
    p = initial_covariance(2.0)
    state = (0.0, 0.0, float(p[0, 0]), float(p[0, 1]), float(p[1, 1]))
    for k in range(n):
        out = kf_step(*state, float(u[k]), float(z[k]), dt, *kf_noise_si(*kf))
        state = out[:5]
        got = [ours[key][k] for key in ("pitch", "bias", "P00", "P01", "P11", "innovation", "S")]
        assert got == list(out[:7]), k


@pytest.mark.parametrize("which", ["scenario_log", "recording"])
def test_the_likelihood_is_that_of_the_replays_innovations(request, which: str) -> None:
    fixture = request.getfixturevalue(which)
    fl = filter_log(load_log(getattr(fixture, "path", fixture)))
    use = np.ones(len(fl), dtype=np.bool_)
    use[::7] = False
    sets = np.array([[0.001, 0.004, 0.15], [0.0005, 0.0002, 0.3], [0.01, 0.02, 0.05]])
    nll = negative_log_likelihood(fl, use, sets[:, 0], sets[:, 1], sets[:, 2])
    for (qa, qb, r), got in zip(sets, nll, strict=True):
        est = fold(fl, qa, qb, r)
        rows = use & np.isfinite(est["innovation"])
        y, s = est["innovation"][rows], est["S"][rows]
        want = 0.5 * float(np.sum(np.log(2 * math.pi * s) + y * y / s))
        assert got == pytest.approx(want, rel=1e-12, abs=1e-9)


def test_refilter_with_new_noise_changes_the_estimate_and_measures_it(scenario_log) -> None:
    same = refilter(scenario_log)
    assert np.max(np.abs(same.estimate["pitch"] - same.logged_pitch)) <= REPLAY_TOLERANCE_RAD
    assert same.rmse_deg["refiltered"] == pytest.approx(same.rmse_deg["logged"], rel=1e-4)
    other = refilter(scenario_log, q_bias=0.0003, r=0.25)
    assert other.new.q_bias == 0.0003 and other.new.q_angle == other.logged.q_angle
    assert np.max(np.abs(other.estimate["pitch"] - other.logged_pitch)) > 1e-4
    assert other.rmse_deg["refiltered"] != other.rmse_deg["logged"]


def test_kf_comp_switch_runs_the_robot_estimator_on_the_sensors(scenario_log) -> None:
    from analysis.estimator import refilter_from_sensors

    log = load_log(scenario_log)
    fl = filter_log(log)
    # With the logged KF_COMP the robot's estimator on the logged sensors gives back the
    # logged measurement and estimate: a second path to the replay identity.
    again = refilter_from_sensors(log, fl, kf_comp=1)
    assert np.max(np.abs(again["z"] - fl.z)) <= 1e-7
    assert np.max(np.abs(again["pitch"] - fl.seed[0])) <= REPLAY_TOLERANCE_RAD
    off = refilter(log, kf_comp=0)
    assert off.new.kf_comp == 0
    # Without compensation the robot's own acceleration corrupts the angle (design notes 4).
    assert off.rmse_deg["refiltered"] > 1.5 * off.rmse_deg["logged"]


@pytest.mark.parametrize("bad", [-0.1, 0.0, float("nan"), float("inf")])
def test_negative_or_nan_noise_is_refused(scenario_log, bad: float) -> None:
    with pytest.raises(BadValueError, match="finite number > 0"):
        refilter(scenario_log, r=bad)


def test_logs_without_what_the_filter_needs_are_refused(tmp_path) -> None:
    no_state = tmp_path / "no_state.mcap"
    with LogWriter(no_state, source="test") as w:
        w.write_fields("BALANCE_TRUTH", {"time_usec": 0, "theta": 0.0}, 0)
    with pytest.raises(MissingDataError, match="no BALANCE_STATE messages"):
        refilter(no_state)
    no_inputs = tmp_path / "no_inputs.mcap"
    with LogWriter(no_inputs, source="test") as w:
        for k in range(5):
            w.write_fields(
                "BALANCE_STATE", {"time_usec": 5000 * k, "pitch": 0.0, "mode": 2}, 5000 * k * 1000
            )
    with pytest.raises(MissingDataError, match="filter's inputs"):
        refilter(no_inputs)
