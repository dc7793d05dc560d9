"""Path figures against closed forms: a trace along a known offset of the path, a waypoint
passed at a known distance, a return to the start judged on the return."""

from __future__ import annotations

import numpy as np
import pytest

from sim_robot.errors import SettingError
from sim_robot.path_figures import path_metrics, segment_distance


def test_a_trace_beside_the_path_has_that_cross_track_error() -> None:
    # Along the first leg 3 cm to its side, then along the second 1 cm off.
    n1 = np.linspace(0.0, 2.0, 201)
    e1 = np.full_like(n1, 0.03)
    e2 = np.linspace(0.03, 2.0, 198)
    n2 = np.full_like(e2, 2.01)
    m = path_metrics(np.r_[n1, n2], np.r_[e1, e2], [(2.0, 0.0), (2.0, 2.0)])
    assert m.cross_track_max_m == pytest.approx(0.03)
    rms = np.sqrt((201 * 0.03**2 + 198 * 0.01**2) / 399)
    assert m.cross_track_rms_m == pytest.approx(rms, rel=0.05)
    assert m.waypoint_miss_m[0] == pytest.approx(0.03, abs=1e-9)  # the first leg ends 3 cm off
    assert m.waypoint_miss_m[1] == pytest.approx(0.01, abs=1e-9)


def test_a_return_to_the_start_is_judged_on_the_return() -> None:
    north = np.array([0.0, 1.0, 1.0, 0.1])
    east = np.array([0.0, 0.0, 1.0, 0.0])
    m = path_metrics(north, east, [(1.0, 0.0), (1.0, 1.0), (0.0, 0.0)])
    assert m.waypoint_miss_m == (0.0, 0.0, pytest.approx(0.1))
    assert m.max_waypoint_miss_m == pytest.approx(0.1)


def test_segment_distance_is_to_the_ends_beyond_them() -> None:
    d = segment_distance(np.array([-1.0, 0.5, 2.0]), np.array([0.0, 0.3, 0.0]), (0, 0), (1, 0))
    np.testing.assert_allclose(d, [1.0, 0.3, 1.0])


def test_bad_traces_are_told() -> None:
    with pytest.raises(SettingError, match="one non-empty shape"):
        path_metrics([0.0, 1.0], [0.0], [(1.0, 0.0)])
    with pytest.raises(SettingError, match="at least one waypoint"):
        path_metrics([0.0], [0.0], [])
