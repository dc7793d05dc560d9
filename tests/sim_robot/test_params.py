"""The simulated robot's parameter table: the contract extended with the simulator's own.

Checked against the contract's declaration (tests/protocol/robot/test_params.py checks
it against the paper), the spec's names and values, protocol.params' validation, and
the closed-form motor figures of design notes section 3.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from protocol.errors import ParamError
from protocol.params import MAX_NAME_LEN, from_values, to_values
from protocol.robot.params import CONTRACT_RESTART_PARAMS, CONTRACT_SPECS, ContractParams
from sim_robot.layout import PARAM_DTYPE, pack_params, substeps
from sim_robot.motors import motor_figures
from sim_robot.params import PARAM_SPECS, RESTART_PARAMS, SIM_SPECS, RobotParams, listing


def test_every_parameter_is_declared_once_with_unit_range_and_description() -> None:
    names = [s.name for s in PARAM_SPECS]
    assert len(names) == len(set(names)) == len(dataclasses.fields(RobotParams))
    for spec in PARAM_SPECS:
        assert 0 < len(spec.name) <= MAX_NAME_LEN
        assert spec.unit and spec.description, spec.name
        assert spec.minimum <= spec.default <= spec.maximum, spec.name
        assert spec.minimum < spec.maximum, spec.name
    assert set(names) >= RESTART_PARAMS >= CONTRACT_RESTART_PARAMS


def test_the_simulator_adds_its_plant_sensors_ideal_actuators_and_truth() -> None:
    assert issubclass(RobotParams, ContractParams)
    own = [s.name for s in SIM_SPECS]
    assert {n for n in own if not n.startswith("SIM_")} == {"MOT_MODEL", "TEL_TRUTH_HZ"}
    # The contract's declarations themselves, not copies; nothing declared twice.
    listed = {s.name: s for s in PARAM_SPECS}
    assert all(listed[s.name] is s for s in CONTRACT_SPECS)
    assert len(listed) == len(CONTRACT_SPECS) + len(own)
    assert set(listed) == {s.name for s in CONTRACT_SPECS} | set(own)


def test_the_listing_keeps_the_contracts_order_with_the_simulators_in_their_places() -> None:
    names = [s.name for s in PARAM_SPECS]
    contract = [s.name for s in CONTRACT_SPECS]
    assert [n for n in names if n in set(contract)] == contract
    # The plant, its sensors and the ideal actuators beside the controller's model of the
    # robot, before the motors; the truth's rate beside the state's.
    plant = [s.name for s in SIM_SPECS if s.name != "TEL_TRUTH_HZ"]
    at = names.index("MDL_PRINTED") + 1
    assert names[at : at + len(plant) + 1] == [*plant, "MOT_KT"]
    assert names[names.index("TEL_STATE_HZ") + 1] == "TEL_TRUTH_HZ"
    assert listing(CONTRACT_SPECS, []) == CONTRACT_SPECS


def test_defaults_are_the_contracts_and_the_plant_is_the_controllers_model() -> None:
    values = to_values(RobotParams())
    contract = to_values(ContractParams())
    assert {n: values[n] for n in contract} == contract
    expected = {
        "SIM_MW": 0.5,
        "SIM_MB": 7,
        "SIM_R": 0.07,
        "SIM_L": 0.3,
        "SIM_D": 0.41,
        "SIM_G": 9.8,
        "SIM_JYAW": 0.0846,
        "SIM_IMU_H": 0.15,
        "MOT_MODEL": 1,
        "TEL_TRUTH_HZ": 50,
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


def test_the_extension_is_checked_as_the_contract_is() -> None:
    with pytest.raises(ParamError, match=r"unknown parameter 'SIM_MBB'.*SIM_MB"):
        from_values(RobotParams, {"SIM_MBB": 1.0})
    with pytest.raises(ParamError, match=r"SIM_PHYS_HZ: 500 is outside the range 1000 \.\. "):
        from_values(RobotParams, {"SIM_PHYS_HZ": 500})
    # The contract's checks hold in the extension, the relations between parameters too.
    with pytest.raises(ParamError, match="FS_UPRIGHT 30 deg must not exceed FS_TILT 20 deg"):
        from_values(RobotParams, {"FS_TILT": 20, "FS_UPRIGHT": 30})
    with pytest.raises(ParamError, match=r"^BAL_K1: -5 is outside the range"):
        RobotParams(bal_k1=-5)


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


_OWN = [f for f in dataclasses.fields(RobotParams) if f.metadata["param"] in SIM_SPECS]


@pytest.mark.parametrize("field", _OWN, ids=[f.metadata["param"].name for f in _OWN])
def test_every_field_is_checked_however_the_table_is_built(field: dataclasses.Field) -> None:
    # The constructor and dataclasses.replace, not only from_values, check each of the
    # simulator's fields against its declaration (the contract's: in its own tests).
    spec = field.metadata["param"]
    too_big = spec.maximum + max(1.0, abs(spec.maximum))
    with pytest.raises(ParamError, match=rf"^{spec.name}: .* is outside the range"):
        RobotParams(**{field.name: too_big})
    with pytest.raises(ParamError, match=rf"^{spec.name}: nan is not a finite number"):
        dataclasses.replace(RobotParams(), **{field.name: math.nan})
    p = RobotParams(**{field.name: spec.maximum})
    assert type(getattr(p, field.name)) is (int if spec.kind == "int" else float)
