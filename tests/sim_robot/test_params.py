"""The parameter table: declaration, validation, and the motor figures it implies.

Checked against the spec's names and the paper's values, protocol.params' validation,
and the closed-form motor figures of design notes section 3.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from protocol.errors import ParamError
from protocol.params import MAX_NAME_LEN, from_values, to_values
from sim_robot.layout import PARAM_DTYPE, pack_params, substeps
from sim_robot.motors import motor_figures
from sim_robot.params import PARAM_SPECS, RESTART_PARAMS, RobotParams


def test_every_parameter_is_declared_once_with_unit_range_and_description() -> None:
    names = [s.name for s in PARAM_SPECS]
    assert len(names) == len(set(names)) == len(dataclasses.fields(RobotParams))
    for spec in PARAM_SPECS:
        assert 0 < len(spec.name) <= MAX_NAME_LEN
        assert spec.unit and spec.description, spec.name
        assert spec.minimum <= spec.default <= spec.maximum, spec.name
        assert spec.minimum < spec.maximum, spec.name
    assert set(names) >= RESTART_PARAMS


def test_defaults_are_the_papers_and_the_design_notes() -> None:
    values = to_values(RobotParams())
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
        "SIM_MW": 0.5,
        "SIM_MB": 7,
        "SIM_R": 0.07,
        "SIM_L": 0.3,
        "SIM_D": 0.41,
        "SIM_G": 9.8,
        "SIM_JYAW": 0.0846,
        "SIM_IMU_H": 0.15,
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
        "TEL_TRUTH_HZ": 50,
        "TEL_SENS_HZ": 0,
        "TEL_ATT_HZ": 10,
    }
    for name, value in expected.items():
        assert values[name] == pytest.approx(value), name
    assert values["SIM_PHYS_HZ"] >= 1000


def test_motor_model_gives_the_design_notes_figures() -> None:
    fig = motor_figures(RobotParams())
    assert fig["continuous_torque_nm"] == pytest.approx(3.1, abs=0.05)
    assert fig["peak_torque_nm"] == pytest.approx(9.2, abs=0.05)
    assert fig["full_torque_speed_m_s"] == pytest.approx(0.66, abs=0.005)
    assert fig["top_speed_m_s"] == pytest.approx(1.32, abs=0.005)


def test_unknown_name_is_refused_with_the_closest_names() -> None:
    with pytest.raises(ParamError, match=r"unknown parameter 'BAL_K3'.*BAL_K1"):
        from_values(RobotParams, {"BAL_K3": 1.0})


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
        from_values(RobotParams, {name: value})


def test_related_limits_are_checked_together() -> None:
    with pytest.raises(ParamError, match="FS_UPRIGHT 30 deg must not exceed FS_TILT 20 deg"):
        from_values(RobotParams, {"FS_TILT": 20, "FS_UPRIGHT": 30})


def test_packed_record_is_in_si_units() -> None:
    p = from_values(RobotParams, {"LOOP_RATE": 300, "SIM_PHYS_HZ": 1000})
    rec = pack_params(p)[0]
    assert rec.dtype == PARAM_DTYPE
    assert substeps(p) == 4 and rec["n_sub"] == 4
    assert rec["h"] * rec["n_sub"] == pytest.approx(rec["dt"]) and rec["dt"] == 1 / 300
    assert rec["fs_tilt"] == pytest.approx(math.radians(45))
    assert rec["q_angle"] == pytest.approx(0.001 * (math.pi / 180) ** 2)
    # Yaw gain of design notes section 1: delta'' = 19.8 (C_L - C_R).
    assert rec["yaw_gain"] == pytest.approx(19.8, abs=0.05)


_FIELDS = [f for f in dataclasses.fields(RobotParams) if "param" in f.metadata]


@pytest.mark.parametrize("field", _FIELDS, ids=[f.metadata["param"].name for f in _FIELDS])
def test_every_field_is_checked_however_the_table_is_built(field: dataclasses.Field) -> None:
    # The constructor and dataclasses.replace, not only from_values, check each field
    # against its declaration.
    spec = field.metadata["param"]
    too_big = spec.maximum + max(1.0, abs(spec.maximum))
    with pytest.raises(ParamError, match=rf"^{spec.name}: .* is outside the range"):
        RobotParams(**{field.name: too_big})
    with pytest.raises(ParamError, match=rf"^{spec.name}: nan is not a finite number"):
        dataclasses.replace(RobotParams(), **{field.name: math.nan})


def test_constructor_refuses_what_from_values_refuses() -> None:
    with pytest.raises(ParamError, match=r"^BAL_K1: -5 is outside the range 0\.01 \.\. 1000 1/s"):
        RobotParams(bal_k1=-5)
    with pytest.raises(ParamError, match=r"^FS_TILT: inf is not a finite number"):
        RobotParams(fs_tilt_deg=math.inf)
    with pytest.raises(ParamError, match=r"^LOOP_RATE: 0 is outside the range 100 \.\. 1000 Hz"):
        RobotParams(loop_rate_hz=0)
    with pytest.raises(ParamError, match=r"^POS_MODE: 0\.5 is not a whole number"):
        RobotParams(pos_mode=0.5)  # type: ignore[arg-type]
    with pytest.raises(ParamError, match=r"^BAL_K1: '5' is not a number"):
        RobotParams(bal_k1="5")  # type: ignore[arg-type]
    # What is accepted is stored in the declared kind.
    p = RobotParams(pos_mode=1.0, bal_k1=100)  # type: ignore[arg-type]
    assert type(p.pos_mode) is int and type(p.bal_k1) is float
    assert p == from_values(RobotParams, {"POS_MODE": 1, "BAL_K1": 100})
