"""The contract's parameter table: declaration, defaults, validation, and its isolation.

Checked against the spec's names and the paper's values, protocol.params' validation,
and a fresh interpreter (the contract stands without the simulator).
"""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys

import pytest

from protocol.errors import ParamError
from protocol.params import MAX_NAME_LEN, from_values, to_values
from protocol.robot.params import CONTRACT_RESTART_PARAMS, CONTRACT_SPECS, ContractParams


def test_every_parameter_is_declared_once_with_unit_range_and_description() -> None:
    names = [s.name for s in CONTRACT_SPECS]
    assert len(names) == len(set(names)) == len(dataclasses.fields(ContractParams))
    for spec in CONTRACT_SPECS:
        assert 0 < len(spec.name) <= MAX_NAME_LEN
        assert spec.unit and spec.description, spec.name
        assert spec.minimum <= spec.default <= spec.maximum, spec.name
        assert spec.minimum < spec.maximum, spec.name
    assert set(names) >= CONTRACT_RESTART_PARAMS


def test_the_contract_is_what_a_real_robot_has_and_nothing_of_the_simulator() -> None:
    names = {s.name for s in CONTRACT_SPECS}
    groups = {n.split("_")[0] for n in names}
    assert groups == {
        "BAL", "POS", "ROT", "KF", "MDL", "MOT", "DRV", "TRN", "FS", "SID", "LOOP", "TEL", "MIS",
        "FENCE",
    }
    # The simulator's own: its plant and sensors, the ideal actuators, the truth's rate.
    assert not names & {"MOT_MODEL", "TEL_TRUTH_HZ"}
    assert {"MOT_KT", "MOT_RA", "MOT_IMAX", "MOT_GEAR", "MOT_EFF", "MOT_VSUP"} <= names
    assert {"TEL_STATE_HZ", "TEL_SENS_HZ", "TEL_ATT_HZ", "LOOP_RATE"} <= names


def test_defaults_are_the_papers_and_the_design_notes() -> None:
    values = to_values(ContractParams())
    expected = {
        "BAL_K1": 110.5,
        "BAL_K2": 21.4,
        "BAL_C1": 3,
        "POS_KP": 60,
        "POS_KD": 7.5,
        "ROT_KP": 47.5,
        "ROT_KI": 5,
        "KF_Q_ANGLE": 0.001,
        "KF_Q_BIAS": 0.004,
        "KF_R": 0.15,
        "KF_P0": 1,
        "MDL_MW": 0.5,
        "MDL_MB": 7,
        "MDL_R": 0.07,
        "MDL_L": 0.3,
        "MDL_D": 0.41,
        "MOT_IMAX": 4.5,
        "MOT_GEAR": 20,
        "MOT_EFF": 0.8,
        "MOT_VSUP": 24,
        "KF_COMP": 1,
        "KF_HOLD": 1,
        # The speed-aware loop is the default; its gains are derived (0) from the robot's
        # numbers (tests/sim_robot/test_position_design.py).
        "POS_MODE": 2,
        "POS_MAX_PITCH": 10,
        "POS_SPD_FRAC": 0.65,
        "POS_SPD_KP": 0,
        "POS_X_KP": 0,
        "POS_BRAKE": 0,
        "POS_LIM_THR": 0.6,
        "POS_REF_TC": 0,
        "LOOP_RATE": 200,
        "TEL_STATE_HZ": 0,
        "TEL_SENS_HZ": 0,
        "TEL_ATT_HZ": 10,
    }
    for name, value in expected.items():
        assert values[name] == pytest.approx(value), name


def test_unknown_name_is_refused_with_the_closest_names() -> None:
    with pytest.raises(ParamError, match=r"unknown parameter 'BAL_K3'.*BAL_K1"):
        from_values(ContractParams, {"BAL_K3": 1.0})
    # A simulator's parameter is not the contract's.
    with pytest.raises(ParamError, match=r"unknown parameter 'SIM_MB'.*MDL_MB"):
        from_values(ContractParams, {"SIM_MB": 7.0})


@pytest.mark.parametrize(
    ("name", "value", "text"),
    [
        ("LOOP_RATE", 50, r"LOOP_RATE: 50 is outside the range 100 \.\. 1000 Hz"),
        ("FS_TILT", 95, r"FS_TILT: 95 is outside the range 5 \.\. 89 deg"),
        ("BAL_K1", math.nan, "not a finite number"),
        ("LOOP_RATE", 200.5, "not a whole number"),
    ],
)
def test_out_of_range_values_are_refused_with_the_range(name: str, value: float, text: str) -> None:
    with pytest.raises(ParamError, match=text):
        from_values(ContractParams, {name: value})


def test_related_limits_are_checked_together() -> None:
    with pytest.raises(ParamError, match="FS_UPRIGHT 30 deg must not exceed FS_TILT 20 deg"):
        from_values(ContractParams, {"FS_TILT": 20, "FS_UPRIGHT": 30})
    with pytest.raises(ParamError, match=r"DRV_SPEED 0\.9 m/s must not exceed DRV_SPEED_MAX"):
        from_values(ContractParams, {"DRV_SPEED": 0.9})


_FIELDS = [f for f in dataclasses.fields(ContractParams) if "param" in f.metadata]


@pytest.mark.parametrize("field", _FIELDS, ids=[f.metadata["param"].name for f in _FIELDS])
def test_every_field_is_checked_however_the_table_is_built(field: dataclasses.Field) -> None:
    # The constructor and dataclasses.replace, not only from_values, check each field
    # against its declaration.
    spec = field.metadata["param"]
    too_big = spec.maximum + max(1.0, abs(spec.maximum))
    with pytest.raises(ParamError, match=rf"^{spec.name}: .* is outside the range"):
        ContractParams(**{field.name: too_big})
    with pytest.raises(ParamError, match=rf"^{spec.name}: nan is not a finite number"):
        dataclasses.replace(ContractParams(), **{field.name: math.nan})


def test_constructor_refuses_what_from_values_refuses() -> None:
    with pytest.raises(ParamError, match=r"^BAL_K1: -5 is outside the range 0\.01 \.\. 1000 1/s"):
        ContractParams(bal_k1=-5)
    with pytest.raises(ParamError, match=r"^FS_TILT: inf is not a finite number"):
        ContractParams(fs_tilt_deg=math.inf)
    with pytest.raises(ParamError, match=r"^LOOP_RATE: 0 is outside the range 100 \.\. 1000 Hz"):
        ContractParams(loop_rate_hz=0)
    with pytest.raises(ParamError, match=r"^POS_MODE: 0\.5 is not a whole number"):
        ContractParams(pos_mode=0.5)  # type: ignore[arg-type]
    with pytest.raises(ParamError, match=r"^BAL_K1: '5' is not a number"):
        ContractParams(bal_k1="5")  # type: ignore[arg-type]
    # What is accepted is stored in the declared kind.
    p = ContractParams(pos_mode=1.0, bal_k1=100)  # type: ignore[arg-type]
    assert type(p.pos_mode) is int and type(p.bal_k1) is float
    assert p == from_values(ContractParams, {"POS_MODE": 1, "BAL_K1": 100})


def test_the_contract_imports_nothing_of_the_simulator_or_the_analysis() -> None:
    # A fresh interpreter: what this process imported already would hide an import.
    code = (
        "import sys\n"
        "import protocol.robot, protocol.robot.params, protocol.robot.modes, "
        "protocol.robot.filter\n"
        "print(' '.join(sorted({m.split('.')[0] for m in sys.modules})))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        env=dict(os.environ),
    ).stdout.split()
    assert "protocol" in out
    for package in ("sim_robot", "analysis", "groundstation", "numba"):
        assert package not in out, package
