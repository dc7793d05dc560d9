"""Tuning on a log whose right Q and R are known, and the report card's statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.errors import BadValueError
from analysis.load import load_log
from analysis.replay import filter_log, fold
from analysis.tune import tune
from analysis.tune.report import nis, parm_text, whiteness
from analysis.tune.tuner import tuning_rows


@pytest.fixture(scope="module")
def tuned(idle_log):
    return tune(idle_log.path, "ml")


def test_ml_recovers_q_bias_and_r_and_beats_the_paper_on_truth(idle_log, tuned) -> None:
    _qa, qb, r = tuned.params
    assert qb == pytest.approx(idle_log.q_bias, rel=0.10)
    assert r == pytest.approx(idle_log.r, rel=0.10)
    assert tuned.rmse_deg["tuned"] < tuned.rmse_deg["paper_defaults"]
    assert tuned.nis.consistent
    # The held robot's angle barely moves: q_angle is the parameter the log cannot pin.
    names = {i.name: i for i in tuned.intervals}
    assert names["KF_Q_BIAS"].identifiable and names["KF_R"].identifiable
    assert tuned.unidentifiable() == ["KF_Q_ANGLE"]
    assert names["KF_Q_BIAS"].lo < idle_log.q_bias < names["KF_Q_BIAS"].hi


def test_als_cross_checks_ml(tuned) -> None:
    assert tuned.als.params[2] == pytest.approx(tuned.params[2], rel=0.03)
    assert tuned.als.params[1] == pytest.approx(tuned.params[1], rel=0.3)


def test_mean_nis_is_within_its_band_for_the_true_parameters(idle_log) -> None:
    fl = filter_log(load_log(idle_log.path))
    use = tuning_rows(fl)
    est = fold(fl, idle_log.q_angle, idle_log.q_bias, idle_log.r)
    card = nis(est["innovation"], est["S"], use)
    assert card.lo <= card.mean <= card.hi and card.lo < 1.0 < card.hi
    run = np.cumsum((fl.action & 3) != 0)
    w = whiteness(est["innovation"], est["S"], use, run)
    assert w.white and all(abs(a) < 3 * w.band for a in w.autocorrelation)
    # Ten times too little measurement noise: NIS far above its band.
    wrong = fold(fl, idle_log.q_angle, idle_log.q_bias, idle_log.r / 10)
    assert nis(wrong["innovation"], wrong["S"], use).mean > 5.0


def test_nis_and_whiteness_against_hand_computed_values() -> None:
    rng = np.random.default_rng(0)
    y = rng.standard_normal(20000) * 2.0
    s = np.full(20000, 4.0)
    use = np.ones(20000, dtype=bool)
    card = nis(y, s, use)
    assert card.mean == pytest.approx(np.mean(y**2) / 4.0)
    assert card.lo == pytest.approx(1 - 1.96 * math.sqrt(2 / 20000), abs=1e-3)
    assert whiteness(y, s, use, np.zeros(20000, dtype=np.int64)).white
    ar = np.empty(20000)
    ar[0] = 0.0
    e = rng.standard_normal(20000)
    for k in range(1, 20000):
        ar[k] = 0.5 * ar[k - 1] + e[k]
    w = whiteness(ar, np.ones(20000), use, np.zeros(20000, dtype=np.int64))
    assert w.autocorrelation[0] == pytest.approx(0.5, abs=0.03) and not w.white


def test_grid_and_als_methods_and_the_parm_file(idle_log, tuned) -> None:
    grid = tune(idle_log.path, "grid", with_surface=False)
    # The grid's best point lies within one of its steps (10^0.25) of the optimum.
    assert grid.params[2] == pytest.approx(tuned.params[2], rel=0.8)
    assert grid.nll >= tuned.nll - 1e-6
    als = tune(idle_log.path, "als", with_surface=False)
    assert als.params == pytest.approx(tuned.als.params, rel=1e-9) or als.params[
        2
    ] == pytest.approx(tuned.als.params[2])
    text = tuned.parm()
    values = {}
    for line in text.splitlines():
        if line and not line.startswith("#"):
            name, value = line.split()
            values[name] = float(value)
    assert values == pytest.approx(tuned.values, rel=1e-5)
    assert parm_text({"KF_R": 0.25}) == "KF_R             0.25\n"
    with pytest.raises(BadValueError, match="unknown tuning method"):
        tune(idle_log.path, "magic")
