"""The filter's part of the contract: its defaults are the paper's, its boot state the
paper's P0 (checked against the paper's values and the parameter declaration)."""

from __future__ import annotations

import math

import pytest

from protocol.params import from_values
from protocol.robot.filter import DEG2, FILTER_DEFAULTS, FILTER_PARAMS, P0, boot_state
from protocol.robot.params import CONTRACT_SPECS, ContractParams


def test_the_defaults_are_the_papers_q_r_and_p0_in_degrees() -> None:
    assert FILTER_DEFAULTS == {"KF_Q_ANGLE": 0.001, "KF_Q_BIAS": 0.004, "KF_R": 0.15, "KF_P0": 1.0}
    assert set(FILTER_PARAMS) <= {s.name for s in CONTRACT_SPECS}
    assert math.radians(1.0) ** 2 == pytest.approx(DEG2, rel=1e-15)


def test_the_boot_state_is_zero_angle_and_bias_and_kf_p0_times_the_identity() -> None:
    params = from_values(ContractParams, {"KF_P0": 4.0})
    th, b, p00, p01, p11 = boot_state(params.kf_p0 * DEG2)
    assert (th, b, p01) == (0.0, 0.0, 0.0)
    assert p00 == p11 == pytest.approx(math.radians(2.0) ** 2)  # 4 deg^2: 2 deg std
    assert boot_state(P0 * DEG2)[2] == DEG2
