"""`log identify` on seeded plants of known truth (sensor noise on): the estimates and
their intervals against the plant the log was run on, what a quiet log cannot pin
down, and the bad input each way in must refuse with one line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from analysis.errors import MissingDataError
from analysis.identify import identify
from analysis.identify.report import read_box
from groundstation.cli.main import app
from protocol.log import LogWriter
from protocol.messages import BalanceMode
from sim_robot.onboard_log import write_scenario_log
from sim_robot.scenarios import run_scenario

runner = CliRunner()
#: A plant of its own (none of the scenarios' defaults): the truth of the round trips.
TRUTH = {
    "SIM_MB": 8.0,
    "SIM_L": 0.33,
    "SIM_MW": 0.55,
    "SIM_JB": 0.2,
    "SIM_FRIC_V": 0.015,
    "SIM_FRIC_C": 0.03,
    "SIM_IMU_PITCH": 1.0,
}
#: A short chirp (the default sweeps for 40 s): 0.2 to 8 Hz in 12 s.
CHIRP = {"SID_T_REC": 12.0, "SID_T_FADE_IN": 1.0, "SID_T_FADE_OUT": 1.0}


@pytest.fixture(scope="module")
def sysid_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`sim scenario sysid` on the plant of TRUTH (DC motors, sensor noise), seeded."""
    path = tmp_path_factory.mktemp("ident") / "sysid.mcap"
    write_scenario_log(path, run_scenario("sysid", overrides={**TRUTH, **CHIRP}, seed=5))
    return path


@pytest.fixture(scope="module")
def moving_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A shaped 0.8 m move on the DC motors with sensor noise, 12 s, seeded."""
    path = tmp_path_factory.mktemp("ident") / "move.mcap"
    write_scenario_log(path, run_scenario("fig17", overrides=TRUTH, duration=12.0, seed=5))
    return path


@pytest.fixture(scope="module")
def quiet_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A quiet hold (fig15), 12 s: balancing, nothing commanded."""
    path = tmp_path_factory.mktemp("ident") / "quiet.mcap"
    write_scenario_log(path, run_scenario("fig15", overrides=TRUTH, duration=12.0, seed=6))
    return path


def _refused(args: list[str], match: str, code: int) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == code, (result.exit_code, result.output)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and match in lines[0], result.stderr
    assert "Traceback" not in result.output


def _within(value: float, truth: float, rel: float, floor: float = 0.0) -> bool:
    return abs(value - truth) <= max(rel * abs(truth), floor)


def test_a_chirp_with_the_masses_given_pins_the_rest(sysid_log: Path) -> None:
    masses = {"SIM_MB": TRUTH["SIM_MB"], "SIM_MW": TRUTH["SIM_MW"]}
    r = identify([sysid_log], fixed=masses)
    truth = {**TRUTH, "SIM_R": 0.07}
    for e in r.estimates:
        # The interval is the fit's own claim: it holds the truth, and the parameter is
        # pinned down within 5 % of it (friction and the IMU's pitch to their resolution).
        assert e.logged == pytest.approx(truth[e.name])
        assert e.pinned, e
        assert _within(e.value, truth[e.name], 0.05, floor=0.002), e
        assert e.lo - 0.002 <= truth[e.name] <= e.hi + 0.002, e
    # The channels' noise seen in the residuals is the simulator's own (SIM_GYR_NOISE,
    # SIM_ACC_NOISE): the model explains everything else.
    assert r.fit.sigma[0] == pytest.approx(0.003, rel=0.2)
    assert r.fit.sigma[2] == pytest.approx(0.066, rel=0.1)
    assert r.validation is not None
    assert r.validation.rms_pitch_deg["identified"] < 0.3
    assert r.validation.rms_position_m["identified"] < 0.02
    assert r.validation.rms_pitch_deg["identified"] < r.validation.rms_pitch_deg["model"]
    assert r.validation.start_s > 0.7 * r.fit.problem.data[0].time_s[-1]


def test_nothing_given_determines_the_combinations(sysid_log: Path) -> None:
    r = identify([sysid_log], validate=False)
    for e in r.estimates:
        # Pinned down: within 5 % (friction and the IMU's pitch to their resolution);
        # flagged: an interval that holds the truth, and no value invented for it.
        if e.pinned:
            assert _within(e.value, float(e.logged or 0.0), 0.05, floor=0.002), e
        else:
            assert e.lo <= float(e.logged or 0.0) <= e.hi, e
            assert e.name not in r.values()
    # What a balancing body's motion determines, it determines within 5 %.
    combos = {d.name: d for d in r.physical}
    assert {"M_b L [kg m]", "J_B + M_b L^2 [kg m^2]", "M_b + 3 M_w [kg]"} <= set(combos)
    for d in combos.values():
        assert d.logged is not None and _within(d.value, d.logged, 0.05), d
        assert d.half_width_rel < 0.05, d


def test_the_motors_constants_where_the_demand_was_clipped(tmp_path: Path) -> None:
    motor = {"MOT_KT": 0.07, "MOT_RA": 2.4, "MOT_IMAX": 4.0}
    path = tmp_path / "hard.mcap"
    big = {**TRUTH, **motor, **CHIRP, "SID_MAGNITUDE": 12.0}
    write_scenario_log(path, run_scenario("sysid", overrides=big, seed=2))
    masses = {"SIM_MB": TRUTH["SIM_MB"], "SIM_MW": TRUTH["SIM_MW"]}
    r = identify([path], fixed=masses, validate=False)
    got = {e.name: e for e in r.estimates}
    assert r.excitation["motor_clipped_ticks"] >= 20
    for name, truth in motor.items():
        assert got[name].logged == truth and _within(got[name].value, truth, 0.05), got[name]
    # A log whose demand never reached a limit says so and leaves them out.
    quiet = identify([sysid_log_path(tmp_path)], fixed=masses, validate=False)
    assert not any(e.name.startswith("MOT_") for e in quiet.estimates)
    assert any("never drove the motors" in why for why in quiet.reasons)


def sysid_log_path(folder: Path) -> Path:
    path = folder / "gentle.mcap"
    write_scenario_log(path, run_scenario("sysid", overrides={**TRUTH, **CHIRP}, seed=7))
    return path


def test_a_move_on_the_rod_plant_pins_mass_and_height(tmp_path: Path) -> None:
    """With the body a rod (SIM_JB 0, not fitted) the inertia ties mass to height: a
    plain move then separates them."""
    plant = {"SIM_MB": 8.0, "SIM_L": 0.33, "SIM_MW": 0.55}
    path = tmp_path / "rod.mcap"
    write_scenario_log(path, run_scenario("fig17", overrides=plant, duration=12.0, seed=5))
    r = identify([path], fit=("SIM_MB", "SIM_L", "SIM_MW", "SIM_R"), validate=False)
    for e in r.estimates:
        assert e.lo <= {**plant, "SIM_R": 0.07}[e.name] <= e.hi, e
    assert {"SIM_L", "SIM_R"} <= {e.name for e in r.estimates if e.pinned}


def test_the_mass_given_pins_the_height_closer(moving_log: Path) -> None:
    # Parameters not fitted are as the log has them (a simulator's log: the truth), so
    # the wheels' mass is fitted too, or it would give the body's away.
    fit = ("SIM_MB", "SIM_L", "SIM_MW", "SIM_JB")
    free = identify([moving_log], fit=fit, validate=False)
    given = identify([moving_log], fit=fit, fixed={"SIM_MB": 8.0}, validate=False)
    l_given = next(e for e in given.estimates if e.name == "SIM_L")
    l_free = next(e for e in free.estimates if e.name == "SIM_L")
    assert not l_free.pinned and l_given.pinned and l_given.sd < l_free.sd
    assert _within(l_given.value, TRUTH["SIM_L"], 0.02)
    assert given.values()["SIM_MB"] == 8.0
    assert given.values()["MDL_L"] == given.values()["SIM_L"]


def test_a_quiet_hold_says_what_it_cannot_pin_down(quiet_log: Path, tmp_path: Path) -> None:
    r = identify([quiet_log], validate=False)
    flagged = r.flagged
    assert any("motors' constants" in why for why in r.reasons)
    assert flagged, "a quiet hold pins every parameter down?"
    for e in flagged:
        assert e.lo <= float(e.logged or 0.0) <= e.hi, e
        assert e.name not in r.values()  # not invented
    assert r.reasons and all(e.name in " ".join(r.reasons) for e in flagged)
    parm = tmp_path / "quiet.parm"
    result = runner.invoke(app, ["log", "identify", str(quiet_log), "--parm", str(parm)])
    assert result.exit_code == 0, result.output
    assert "not pinned down" in result.stdout
    # A free parameter's correlations are shown as "-", never as "+nan".
    assert "nan" not in result.stdout.lower()
    rows = result.stdout.split("correlations")[1].splitlines()[2:]
    assert any(row.split()[0] == flagged[0].name and "-" in row.split()[1:] for row in rows)
    box = read_box(parm.read_text())
    assert set(box.unpinned) == {e.name for e in flagged}
    values = [ln.split()[0] for ln in parm.read_text().splitlines() if not ln.startswith("#")]
    assert not set(values) & set(box.unpinned)


def test_cli_report_card_json_figure_and_parm(moving_log: Path, tmp_path: Path) -> None:
    png, parm = tmp_path / "v.png", tmp_path / "p.parm"
    args = ["log", "identify", str(moving_log), "--fix", "SIM_MB=8", "--fit", "SIM_L,SIM_MW"]
    args += ["--fix", "SIM_JB=0.2"]
    result = runner.invoke(app, [*args, "--plot", str(png), "--parm", str(parm), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert set(data["estimates"]) == {"SIM_L", "SIM_MW"}
    assert data["fixed"] == {"SIM_MB": 8.0, "SIM_JB": 0.2}
    assert data["estimates"]["SIM_L"]["model_name"] == "MDL_L"
    assert data["correlation"]["SIM_L"]["SIM_L"] == 1.0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = parm.read_text()
    assert "SIM_MB           8" in text and "# box SIM_MB 8 8" in text
    assert read_box(text).ranges["SIM_L"][0] < data["values"]["SIM_L"]


def test_a_robot_on_its_stand_is_refused(tmp_path: Path) -> None:
    from sim_robot.lockstep import Robot
    from sim_robot.onboard_log import open_onboard_log
    from sim_robot.params import RobotParams

    params = RobotParams()
    robot = Robot(params, 0)  # idle on its stand: the motors never engage
    path = tmp_path / "stand.mcap"
    with open_onboard_log(path, params, {}) as log:
        log.write_columns(robot.run(1200))
    with pytest.raises(MissingDataError, match="robot balancing"):
        identify([path])
    _refused(["log", "identify", str(path)], "robot balancing", 1)


def test_a_log_without_the_sensors_says_which_and_how(moving_log: Path, tmp_path: Path) -> None:
    from analysis.load import load_log

    log = load_log(moving_log)
    path = tmp_path / "state-only.mcap"
    with LogWriter(path, source="sim_robot", clock="boot", params=log.params) as w:
        w.write_columns({"BALANCE_STATE": log.table("BALANCE_STATE").columns})
    _refused(["log", "identify", str(path)], "no BALANCE_SENSORS", 1)
    result = runner.invoke(app, ["log", "identify", str(path)])
    assert "log download" in result.stderr and "loop rate" in result.stderr


def test_a_robot_that_falls_mid_run_is_used_up_to_its_fall(tmp_path: Path) -> None:
    from sim_robot.layout import concat_telemetry
    from sim_robot.lockstep import Robot
    from sim_robot.onboard_log import open_onboard_log
    from sim_robot.scenarios import SCENARIOS, scenario_params

    params = scenario_params(SCENARIOS["fig17"].settings, TRUTH)
    robot = Robot(params, 4, start="balance")
    parts = [robot.run(round(params.kf_hold_s * params.loop_rate_hz))]
    robot.goto(0.8)
    parts.append(robot.run(6 * 200))
    robot.push(600.0, 0.05)  # too strong to catch: it falls
    parts.append(robot.run(3 * 200))
    tel = concat_telemetry(parts)
    assert np.any(tel["BALANCE_STATE"]["mode"] == int(BalanceMode.FALLEN))
    path = tmp_path / "fell.mcap"
    with open_onboard_log(path, params, {}) as log:
        log.write_columns(tel)
    r = identify([path], fit=("SIM_L",), fixed={"SIM_MB": 8.0, "SIM_JB": 0.2}, validate=False)
    (e,) = r.estimates
    assert abs(e.value / TRUTH["SIM_L"] - 1.0) < 0.03
    result = runner.invoke(app, ["log", "identify", str(path), "--fit", "SIM_L"])
    assert result.exit_code == 0 and "the robot fell at" in result.stdout


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--fit", "SIM_XX"], "--fit SIM_XX: not a plant parameter"),
        (["--fix", "SIM_MB"], "--fix"),
        (["--fix", "NOPE=1"], "--fix NOPE: no such parameter"),
        (["--fix", "SIM_MB=-3"], "--fix SIM_MB=-3: outside"),
        (["--fit", "SIM_MB", "--fix", "SIM_MB=7"], "nothing to fit"),
    ],
)
def test_bad_options_are_usage_errors(moving_log: Path, args: list[str], match: str) -> None:
    _refused(["log", "identify", str(moving_log), *args], match, 2)


def test_missing_and_foreign_files_are_usage_errors(tmp_path: Path) -> None:
    _refused(["log", "identify", str(tmp_path / "none.mcap")], "none.mcap", 2)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a log")
    _refused(["log", "identify", str(junk)], "junk.mcap", 2)


#: Plants the fit was never tuned on, one per seed (drawn once, written out): each its
#: own mass, height, inertia, friction and IMU pitch.
UNSEEN = {
    21: {"SIM_MB": 6.3, "SIM_L": 0.27, "SIM_MW": 0.45, "SIM_JB": 0.15, "SIM_FRIC_V": 0.01,
         "SIM_FRIC_C": 0.04, "SIM_IMU_PITCH": -0.8},
    22: {"SIM_MB": 9.2, "SIM_L": 0.36, "SIM_MW": 0.6, "SIM_JB": 0.3, "SIM_FRIC_V": 0.025,
         "SIM_FRIC_C": 0.02, "SIM_IMU_PITCH": 2.0},
    23: {"SIM_MB": 7.6, "SIM_L": 0.31, "SIM_MW": 0.52, "SIM_JB": 0.22, "SIM_FRIC_V": 0.005,
         "SIM_FRIC_C": 0.06, "SIM_IMU_PITCH": 0.4},
}  # fmt: skip


def test_the_intervals_hold_the_truth_on_plants_never_seen(tmp_path: Path) -> None:
    """95 % intervals over several seeded plants: the truth inside nearly all of them
    (a few misses of many are what 95 % means; more say the intervals are too narrow),
    and none far outside (more than 1.5 half-widths off)."""
    rows, misses, far = [], 0, []
    for seed, plant in UNSEEN.items():
        path = tmp_path / f"unseen{seed}.mcap"
        write_scenario_log(path, run_scenario("sysid", overrides={**plant, **CHIRP}, seed=seed))
        masses = {"SIM_MB": plant["SIM_MB"], "SIM_MW": plant["SIM_MW"]}
        r = identify([path], fixed=masses, validate=False)
        for e in r.estimates:
            truth = float(e.logged or 0.0)
            held = e.lo <= truth <= e.hi
            off = abs(e.value - truth) / max(e.half_width, 1e-12)
            rows.append(f"seed {seed} {e.name}: {e.value:.5g} truth {truth:.5g}"
                        f" [{e.lo:.5g}, {e.hi:.5g}] {'ok' if held else 'MISS'}")  # fmt: skip
            misses += not held
            if off > 1.5:
                far.append(rows[-1])
    table = "\n".join(rows)
    assert misses <= max(1, len(rows) // 6), table
    assert not far, table


def test_motor_constants_from_a_chirp_that_reaches_the_limits(tmp_path: Path) -> None:
    """The default sweep (0.2 to 8 Hz over 40 s) at 8 deg drives the motors into their
    limits at its fast end: their constants within 5 %, and the plant's still pinned."""
    motor = {"MOT_KT": 0.068, "MOT_RA": 2.5, "MOT_IMAX": 4.2}
    plant = UNSEEN[23]
    path = tmp_path / "limits.mcap"
    write_scenario_log(
        path, run_scenario("sysid", overrides={**plant, **motor, "SID_MAGNITUDE": 8.0}, seed=9)
    )
    masses = {"SIM_MB": plant["SIM_MB"], "SIM_MW": plant["SIM_MW"]}
    r = identify([path], fixed=masses, validate=False)
    got = {e.name: e for e in r.estimates}
    assert r.excitation["motor_clipped_ticks"] >= 20
    for name, truth in motor.items():
        assert _within(got[name].value, truth, 0.05), got[name]
        # The interval holds the truth (to a part in 1e3: the fit's own resolution).
        assert got[name].lo * 0.999 <= truth <= got[name].hi * 1.001, got[name]
    for name in ("SIM_L", "SIM_JB", "SIM_R"):
        assert got[name].pinned and _within(got[name].value, plant.get(name, 0.07), 0.02), got[name]
