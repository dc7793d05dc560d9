"""Identification and retuning: time and accuracy against the truth, simulations per
second of `sim tune-controller`.

Run: ``.venv/bin/python bench/identify.py [--quick]``. It measures, on plants the tests
do not know (seeded, with sensor noise):

- `log identify` of 60 s at 200 Hz of ``sim scenario sysid`` (the pitch chirp, DC
  motors, sensor noise) on a plant with its own inertia, drivetrain friction and IMU
  pitch: the wall time (goal <= 10 s), each estimate's error against the plant it was
  run on, with the masses given (goal: centre-of-mass height, body inertia and friction
  within 5 %) and with nothing given (goal: every parameter pinned down within 5 % of
  the truth, each one flagged with an interval that holds it, and the combinations the
  log determines within 5 %);
- `log whatif` with the logged gains against the log (goal: 0.3 deg RMS pitch, 2 cm RMS
  position);
- `sim tune-controller` on a plant with mass and centre-of-mass height 25 % above the
  paper's, the controller's model left at the paper's (goal: the retuned gains settle
  fig17 faster than the paper's on the same plant, no fall at any corner), and its
  simulations per second here (the batch runner on every core) and on a Dask
  LocalCluster of two worker processes (a ratio to the local figure).

``--quick`` uses 20 s logs and a smaller search (a smoke run).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Final

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from analysis.identify import identify  # noqa: E402
from analysis.identify.report import Box  # noqa: E402
from analysis.retune import tune_controller  # noqa: E402
from analysis.whatif import whatif  # noqa: E402
from protocol.params import from_values  # noqa: E402
from sim_robot.lockstep import Robot  # noqa: E402
from sim_robot.onboard_log import open_onboard_log, write_events  # noqa: E402
from sim_robot.params import RobotParams  # noqa: E402

TIME_GOAL_S: Final = 10.0
ACCURACY_GOAL: Final = 0.05
PITCH_GOAL_DEG: Final = 0.3
POSITION_GOAL_M: Final = 0.02
#: The plant the identification is measured on (the tests use others).
TRUTH: Final = {
    "SIM_MB": 8.1,
    "SIM_L": 0.34,
    "SIM_MW": 0.55,
    "SIM_JB": 0.25,
    "SIM_FRIC_V": 0.02,
    "SIM_FRIC_C": 0.05,
    "SIM_IMU_PITCH": 1.5,
}
#: A 60 s session: the chirp sweeps 0.2 .. 8 Hz in 56 s.
CHIRP: Final = {"SID_T_REC": 56.0, "SID_T_FADE_IN": 1.0, "SID_T_FADE_OUT": 1.0}


def steps_session(out: Path, plant: dict[str, float], seconds: float, seed: int) -> Path:
    """A lockstep session that excites the plant: balance, then position steps of
    +-0.5 m every 4 s along the shaped reference (DC motors, sensor noise), written as
    the on-board log at ``out``."""
    from sim_robot.layout import concat_telemetry

    params = from_values(RobotParams, {**plant, "MOT_MODEL": 1.0, "SIM_NOISE": 1.0})
    robot = Robot(params, seed, start="balance")
    rate = params.loop_rate_hz
    parts = [robot.run(round(params.kf_hold_s * rate))]
    t, target = 0.0, 0.5
    while t < seconds:
        robot.goto(target)
        parts.append(robot.run(round(4.0 * rate)))
        t += 4.0
        target = -target
    meta = {"scenario": "steps", "seed": str(seed), "mode": "lockstep"}
    with open_onboard_log(out, params, meta) as log:
        log.write_columns(concat_telemetry(parts))
        write_events(log, robot.pop_timed_events())
    return out


def sysid_session(out: Path, seconds: float, seed: int) -> Path:
    """`sim scenario sysid` of ``seconds`` on the plant of :data:`TRUTH`."""
    from sim_robot.onboard_log import write_scenario_log
    from sim_robot.scenarios import run_scenario

    chirp = {**CHIRP, "SID_T_REC": max(1.0, seconds - 4.0)}
    run = run_scenario("sysid", overrides={**TRUTH, **chirp}, duration=seconds, seed=seed)
    write_scenario_log(out, run)
    return out


def identification(folder: Path, seconds: float) -> dict[str, object]:
    log = sysid_session(folder / "sysid.mcap", seconds, seed=11)
    identify([log], validate=False)  # compile and warm the caches once
    out: dict[str, object] = {}
    for label, fixed in (
        ("masses given", {"SIM_MB": TRUTH["SIM_MB"], "SIM_MW": TRUTH["SIM_MW"]}),
        ("nothing given", {}),
    ):
        started, cpu = time.perf_counter(), time.process_time()
        r = identify([log], fixed=fixed, validate=False)
        wall = time.perf_counter() - started
        cpu = time.process_time() - cpu
        rows = {}
        for e in r.estimates:
            truth = float(e.logged) if e.logged is not None else math.nan
            rows[e.name] = {
                "estimate": e.value,
                "truth": truth,
                "error": e.value / truth - 1.0,
                "pinned": e.pinned,
                "holds_truth": e.lo <= truth <= e.hi,
            }
        combos = {
            d.name: {"value": d.value, "truth": d.logged, "half_width": d.half_width_rel}
            for d in r.physical
        }
        out[label] = {"seconds": wall, "cpu_seconds": cpu, "rows": rows, "combos": combos}
    return {"log": log, **out}


#: The motors of the limits run: their own constants (the plant's are TRUTH's).
MOTORS: Final = {"MOT_KT": 0.07, "MOT_RA": 2.4, "MOT_IMAX": 4.0}


def motor_limits(folder: Path, seconds: float) -> dict[str, object]:
    """`sim scenario sysid` at 8 deg (the default sweep otherwise), which drives the motors
    into their limits at its fast end: the motors' constants and the plant's, masses
    given, against the truth."""
    from sim_robot.onboard_log import write_scenario_log
    from sim_robot.scenarios import run_scenario

    chirp = {**CHIRP, "SID_T_REC": max(1.0, seconds - 4.0), "SID_MAGNITUDE": 8.0}
    over = {**TRUTH, **MOTORS, **chirp}
    path = folder / "limits.mcap"
    write_scenario_log(path, run_scenario("sysid", overrides=over, duration=seconds, seed=3))
    masses = {"SIM_MB": TRUTH["SIM_MB"], "SIM_MW": TRUTH["SIM_MW"]}
    started = time.perf_counter()
    r = identify([path], fixed=masses, validate=False)
    rows = {}
    for e in r.estimates:
        truth = float(e.logged) if e.logged is not None else math.nan
        rows[e.name] = {"estimate": e.value, "error": e.value / truth - 1.0,
                        "holds_truth": e.lo <= truth <= e.hi}  # fmt: skip
    return {"seconds": time.perf_counter() - started, "clipped": r.excitation[
        "motor_clipped_ticks"], "rows": rows}  # fmt: skip


def reproduction(folder: Path, log: Path) -> dict[str, float]:
    r = identify(
        [log], fixed={"SIM_MB": TRUTH["SIM_MB"], "SIM_MW": TRUTH["SIM_MW"]}, validate=False
    )
    w = whatif(log, r.values(), {"BAL_K1": 80.0}, out_dir=folder)
    # A real log's noise is not the replay's: the same session with another noise seed.
    o = whatif(log, r.values(), {"BAL_K1": 80.0}, out_dir=folder, seed=12345)
    return {
        "rms_pitch_deg": w.rms_pitch_deg,
        "rms_position_m": w.rms_position_m,
        "other_seed_rms_pitch_deg": o.rms_pitch_deg,
        "other_seed_rms_position_m": o.rms_position_m,
    }


def mid_session(folder: Path) -> dict[str, float]:
    """`log whatif` (logged gains) of fig17 on the plant of :data:`TRUTH`, joined 2 s in
    (mid-move: the log starts there), against the log."""
    from analysis.load import load_log
    from protocol.log import LogWriter
    from sim_robot.onboard_log import write_scenario_log
    from sim_robot.scenarios import run_scenario

    full = folder / "fig17.mcap"
    write_scenario_log(full, run_scenario("fig17", overrides=TRUTH, seed=13))
    log = load_log(full)
    late = folder / "fig17-late.mcap"
    with LogWriter(late, source="sim_robot", clock="boot", params=log.params) as w:
        w.write_columns(
            {
                m: {k: v[400:] for k, v in log.table(m).columns.items()}
                for m in ("BALANCE_STATE", "BALANCE_SENSORS")
            }
        )
    w_full = whatif(full, {}, {}, out_dir=folder)
    w_late = whatif(late, {}, {}, out_dir=folder)
    return {
        "from_s": w_late.from_s,
        "rms_pitch_deg": w_late.rms_pitch_deg,
        "rms_position_m": w_late.rms_position_m,
        "boot_rms_pitch_deg": w_full.rms_pitch_deg,
        "boot_rms_position_m": w_full.rms_position_m,
    }


def retuning(quick: bool) -> dict[str, object]:
    heavy = {"SIM_MB": 7.0 * 1.25, "SIM_L": 0.3 * 1.25}
    box = Box({k: (0.98 * v, 1.02 * v) for k, v in heavy.items()}, {})
    gens, pop = (2, 8) if quick else (6, 24)
    t = tune_controller(heavy, box, generations=gens, population=pop)
    local_rate = t.simulations / t.seconds
    # The same search on a Dask LocalCluster of two worker processes.
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        tuned_there = tune_controller(
            heavy, box, generations=gens, population=pop, scheduler=cluster.scheduler_address
        )
    cluster_rate = tuned_there.simulations / tuned_there.seconds
    # The same cells on a Dask LocalCluster of two worker processes, timed once the
    # cluster is up and its workers have compiled the tick (a first batch).
    from analysis.simulations import CellRunner
    from sim_robot.scenario_batch import Cell
    from sim_robot.scenarios import get_scenario, scenario_params

    settings = get_scenario("fig17").settings
    cells = [Cell(scenario_params(settings, heavy), settings, seed) for seed in range(4 * pop)]
    with CellRunner(workers=2) as runner:
        runner.run(cells[:32])  # two tasks: each worker loads the compiled tick
        started = time.perf_counter()
        runner.run(cells)
        dask_rate = len(cells) / (time.perf_counter() - started)
    from sim_robot.scenario_batch import run_cells

    started = time.perf_counter()
    run_cells(cells)
    here_rate = len(cells) / (time.perf_counter() - started)
    return {
        "current_settling_s": t.current.settling_s,
        "tuned_settling_s": t.tuned.settling_s,
        "tuned_fell_corners": t.tuned.fell_corners,
        "corners": len(t.corners),
        "search_sims_per_s": local_rate,
        "search_cluster_sims_per_s": cluster_rate,
        "same_gains_on_cluster": tuned_there.tuned.gains == t.tuned.gains,
        "local_sims_per_s": here_rate,
        "dask_sims_per_s": dask_rate,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    seconds = 20.0 if args.quick else 60.0
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        ident = identification(folder, seconds)
        print(f"log identify of {seconds:g} s at 200 Hz (sim scenario sysid, DC motors, noise):")
        for label in ("masses given", "nothing given"):
            part = ident[label]
            assert isinstance(part, dict)
            ok = part["seconds"] <= TIME_GOAL_S
            print(
                f"  {label}: {part['seconds']:.1f} s wall, {part['cpu_seconds']:.1f} s CPU"
                f" (goal <= {TIME_GOAL_S:g} s)"
                f" {'ok' if ok else 'MISSED'}"
            )
            for name, row in part["rows"].items():
                good = abs(row["error"]) <= ACCURACY_GOAL
                verdict = "ok" if (good if row["pinned"] else row["holds_truth"]) else "MISSED"
                print(
                    f"    {name:<13} {row['estimate']:.4g} (truth {row['truth']:.4g},"
                    f" {row['error']:+.1%}) {'pinned' if row['pinned'] else 'flagged'},"
                    f" interval {'holds' if row['holds_truth'] else 'MISSES'} the truth  {verdict}"
                )
            for name, c in part["combos"].items():
                err = c["value"] / c["truth"] - 1.0 if c["truth"] else math.nan
                print(
                    f"    {name}: {c['value']:.4g} (truth {c['truth']:.4g}, {err:+.1%},"
                    f" +-{c['half_width']:.1%}) {'ok' if abs(err) <= ACCURACY_GOAL else 'MISSED'}"
                )
        lim = motor_limits(folder, seconds)
        print(
            f"  motors into their limits (8 deg chirp, {lim['clipped']:.0f} clipped ticks),"
            f" masses given: {lim['seconds']:.1f} s wall"
        )
        rows = lim["rows"]
        assert isinstance(rows, dict)
        for name, row in rows.items():
            ok = abs(row["error"]) <= ACCURACY_GOAL
            print(
                f"    {name:<13} {row['estimate']:.5g} ({row['error']:+.2%}), interval"
                f" {'holds' if row['holds_truth'] else 'MISSES'} the truth"
                f" {'ok' if ok else 'MISSED'}"
            )
        log = ident["log"]
        assert isinstance(log, Path)
        rep = reproduction(folder, log)
        ok = rep["rms_pitch_deg"] <= PITCH_GOAL_DEG and rep["rms_position_m"] <= POSITION_GOAL_M
        print(
            f"log whatif, logged gains against the log: pitch {rep['rms_pitch_deg']:.3f} deg RMS,"
            f" position {rep['rms_position_m'] * 100:.2f} cm RMS"
            f" (goal {PITCH_GOAL_DEG:g} deg, {POSITION_GOAL_M * 100:g} cm)"
            f" {'ok' if ok else 'MISSED'}"
        )
        ok = (
            rep["other_seed_rms_pitch_deg"] <= PITCH_GOAL_DEG
            and rep["other_seed_rms_position_m"] <= POSITION_GOAL_M
        )
        print(
            f"  with noise other than the log's: pitch {rep['other_seed_rms_pitch_deg']:.3f} deg"
            f" RMS, position {rep['other_seed_rms_position_m'] * 100:.2f} cm RMS"
            f" {'ok' if ok else 'MISSED'}"
        )
        mid = mid_session(folder)
        ok = mid["rms_pitch_deg"] <= PITCH_GOAL_DEG and mid["rms_position_m"] <= POSITION_GOAL_M
        print(
            f"  from a log that starts mid-session (fig17 joined at {mid['from_s']:.1f} s,"
            f" mid-move): pitch {mid['rms_pitch_deg']:.3f} deg RMS, position"
            f" {mid['rms_position_m'] * 100:.2f} cm RMS (the same log from boot:"
            f" {mid['boot_rms_pitch_deg']:.3f} deg, {mid['boot_rms_position_m'] * 100:.2f} cm)"
            f" {'ok' if ok else 'MISSED'}"
        )
    tune = retuning(args.quick)
    better = (
        tune["tuned_settling_s"] < tune["current_settling_s"] and tune["tuned_fell_corners"] == 0
    )
    print(
        f"sim tune-controller, plant 25 % heavier and taller, MDL_* the paper's: fig17 settles in"
        f" {tune['tuned_settling_s']:.2f} s at the worst of {tune['corners']} corners and the"
        f" centre (the paper's gains {tune['current_settling_s']:.2f} s), "
        f"{tune['tuned_fell_corners']} fell {'ok' if better else 'MISSED'}"
    )
    ratio = float(tune["dask_sims_per_s"]) / float(tune["local_sims_per_s"])
    print(
        f"  tune-controller simulations/s (fig17, 15 s each): {tune['search_sims_per_s']:.0f}"
        f" here, {tune['search_cluster_sims_per_s']:.0f} on a Dask LocalCluster of 2 workers"
        f" (same gains: {tune['same_gains_on_cluster']})"
    )
    print(
        f"  one batch of cells:"
        f" {tune['local_sims_per_s']:.0f} for one batch here (batch runner on every core),"
        f" {tune['dask_sims_per_s']:.0f} on a Dask LocalCluster of 2 workers ({ratio:.2f}x)"
    )
    _ = np  # numpy is what the figures are made of


if __name__ == "__main__":
    main()
