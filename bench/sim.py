"""Simulator speed: lockstep real-time factor and the many-robots rate.

Run: ``.venv/bin/python bench/sim.py [--quick]``. Prints plain figures. Each measurement
is one function returning a dict; the goals of the spec are printed beside them, and the
speeds are given as ratios to references measured in this same run:

- the lockstep real-time factor of the full loop (1 kHz physics, 200 Hz sensors, filter
  and controller; default parameters: DC motors, sensor noise), telemetry kept in memory,
  no log written. Goal: >= 500x;
- the many-robots rate in robot-steps/s (one robot-step = one control tick with its
  physics substeps), against the single-robot compiled path. Goal: >= 1M/s;
- ``sim sweep``: a 20 x 20 grid of 20 s runs (fig15 over SIM_L and SIM_MB, a parameter
  table per robot, each robot's trace and figures), in cells/s, and its robot-steps/s as
  a ratio to the many-robots path. Goal: the whole grid in under a minute;
- the same tick interpreted by plain Python (numba disabled, in a subprocess), the
  reference the compiled paths are measured against;
- the lockstep real-time factor with the on-board MCAP log written (goal >= 100x), as a
  ratio to the same run without the log;
- the real-time robot's loop period error at 200 Hz while it streams its telemetry to a
  ground station over loopback UDP, read from its own BALANCE_LOOP reports (goal: p99
  <= 1 ms), beside the error of a bare loop that only sleeps to each deadline.

The first call of each compiled entry point loads it from numba's cache (or compiles it);
every measurement warms up first, so compile time is not in the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from sim_robot.lockstep import Robot, run_batch  # noqa: E402
from sim_robot.params import RobotParams  # noqa: E402


def lockstep_realtime_factor(sim_seconds: float = 120.0) -> dict[str, float]:
    """Real-time factor of one lockstep robot, with and without the telemetry columns."""
    params = RobotParams()
    rate = params.loop_rate_hz
    robot = Robot(params, 0, start="balance")
    robot.run(rate)  # warm-up: load the compiled loop, pass the start-up hold
    ticks = round(sim_seconds * rate)
    t0 = time.perf_counter()
    robot.run(ticks)
    with_tel = time.perf_counter() - t0
    t0 = time.perf_counter()
    robot.advance(ticks)
    bare = time.perf_counter() - t0
    return {
        "sim_seconds": sim_seconds,
        "realtime_factor_with_telemetry": sim_seconds / with_tel,
        "realtime_factor_bare": sim_seconds / bare,
        "single_robot_steps_per_s": ticks / bare,
    }


def batch_rate(n_robots: int = 2000, sim_seconds: float = 10.0) -> dict[str, float]:
    """Robot-steps per second of :func:`run_batch` (all cores, sensor noise on)."""
    params = RobotParams()
    run_batch(params, duration_s=0.05, seeds=range(4))  # warm-up
    t0 = time.perf_counter()
    res = run_batch(params, duration_s=sim_seconds, seeds=range(n_robots))
    wall = time.perf_counter() - t0
    return {
        "robots": n_robots,
        "sim_seconds": sim_seconds,
        "robot_steps_per_s": res.robot_steps / wall,
        "fell": int(res.fell.sum()),
        "threads": _threads(),
    }


def sweep_rate(n_side: int = 20, sim_seconds: float = 20.0) -> dict[str, float]:
    """Cells per second of ``sim sweep fig15`` over an n_side x n_side grid (one seed)."""
    from sim_robot.sweep import parse_axis, plan_sweep, run_sweep

    def plan(n: int, seconds: float):  # type: ignore[no-untyped-def]
        axes = [parse_axis(f"SIM_L=0.24:0.36:{n}"), parse_axis(f"SIM_MB=4.9:9.1:{n}")]
        return plan_sweep("fig15", axes, duration=seconds)

    run_sweep(plan(2, 0.1))  # warm-up
    t0 = time.perf_counter()
    p = plan(n_side, sim_seconds)
    result = run_sweep(p)
    wall = time.perf_counter() - t0
    cells = n_side * n_side
    return {
        "cells": cells,
        "sim_seconds": sim_seconds,
        "wall_s": wall,
        "cells_per_s": cells / wall,
        "robot_steps_per_s": result.robot_steps / wall,
        "fell": int(result.fell.sum()),
    }


def _threads() -> int:
    import numba

    return int(numba.get_num_threads())


_INTERPRETED = """
import json, sys, time
import numpy as np
sys.path.insert(0, {root!r})
from sim_robot import modes
from sim_robot.layout import TEL_DTYPE, new_state, pack_params
from sim_robot.lockstep import _run_ticks
from sim_robot.params import RobotParams
p = RobotParams()
st = new_state(p, 0.05, 0.0).view(np.recarray)
modes.cmd_balance(st[0], p)
prm = pack_params(p).view(np.recarray)
n = {ticks}
noise = np.random.default_rng(0).standard_normal((n, 5))
ev = np.zeros((16, 4))
tel = np.zeros(n, TEL_DTYPE).view(np.recarray)
t0 = time.perf_counter()
_run_ticks(st, prm, noise, ev, tel, n)
print(json.dumps({{"ticks_per_s": n / (time.perf_counter() - t0)}}))
"""


def interpreted_tick_rate(ticks: int = 400) -> dict[str, float]:
    """Ticks per second of the very same tick code run by the Python interpreter."""
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    code = _INTERPRETED.format(root=str(ROOT), ticks=ticks)
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    result: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def lockstep_with_log(sim_seconds: float = 60.0) -> dict[str, float]:
    """Real-time factor of ``sim scenario fig15 --out``: the run, then its on-board log."""
    import tempfile

    from sim_robot.onboard_log import write_scenario_log
    from sim_robot.scenarios import run_scenario

    run_scenario("fig15", duration=1.0)  # warm-up
    t0 = time.perf_counter()
    run = run_scenario("fig15", duration=sim_seconds)
    sim_only = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.mcap"
        t0 = time.perf_counter()
        write_scenario_log(out, run)
        with_log = sim_only + time.perf_counter() - t0
        size = out.stat().st_size
    total = len(run.telemetry["BALANCE_STATE"]["time_usec"]) / run.params.loop_rate_hz
    return {
        "sim_seconds": total,
        "realtime_factor_with_log": total / with_log,
        "realtime_factor_without_log": total / sim_only,
        "log_bytes_per_sim_s": size / total,
    }


def realtime_loop_error(seconds: float = 6.0) -> dict[str, float]:
    """Loop period error of the real-time robot writing its on-board log and streaming to
    a ground station, from its own BALANCE_LOOP reports (one per second)."""
    import contextlib
    import queue
    import tempfile

    import numpy as np

    from protocol import messages as m
    from protocol.client import Connection
    from sim_robot.onboard_log import open_onboard_log
    from sim_robot.realtime import running_robot

    params = RobotParams()
    reports = []
    frames = 0
    with (
        tempfile.TemporaryDirectory() as tmp,
        open_onboard_log(Path(tmp) / "rt.mcap", params, {"mode": "bench"}) as log,
        running_robot(params, start="balance", log=log) as (_server, url),
        Connection(url) as gcs,
    ):
        gcs.wait_heartbeat(10)
        every = gcs.subscribe()
        loop = gcs.subscribe(m.BalanceLoop)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            with contextlib.suppress(queue.Empty):
                reports.append(loop.get(0.5).msg)
            frames += len(every.drain())
    reports = reports[1:]  # the first window holds the connection's start
    p99s = [r.period_err_p99 for r in reports]
    # Reference: a bare loop on the same clock that only sleeps to each deadline.
    period = 1.0 / params.loop_rate_hz
    errs = []
    deadline = time.monotonic()
    last = None
    for _ in range(round(seconds * params.loop_rate_hz)):
        now = time.monotonic()
        if now < deadline:
            time.sleep(deadline - now)
            now = time.monotonic()
        if last is not None:
            errs.append(abs((now - last) - period))
        last = now
        deadline += period
    return {
        "windows": len(reports),
        "p99_us_median_window": float(np.median(p99s)) if p99s else float("nan"),
        "p99_us_worst_window": max(p99s) if p99s else float("nan"),
        "max_us": max((r.period_err_max for r in reports), default=float("nan")),
        "overruns": reports[-1].overruns if reports else -1,
        "bare_timer_p99_us": float(np.percentile(errs, 99)) * 1e6,
        "frames_per_s_to_gcs": frames / seconds,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs")
    args = parser.parse_args(argv)
    scale = 0.25 if args.quick else 1.0

    single = lockstep_realtime_factor(120.0 * scale)
    print("lockstep, one robot (1 kHz physics, 200 Hz sensors/filter/controller, no log):")
    print(
        f"  real-time factor, telemetry kept : {single['realtime_factor_with_telemetry']:9.0f}x"
        "   (goal >= 500x)"
    )
    print(f"  real-time factor, no telemetry   : {single['realtime_factor_bare']:9.0f}x")
    print(f"  robot-steps/s, one robot         : {single['single_robot_steps_per_s']:12,.0f}")

    batch = batch_rate(round(2000 * scale) or 1, 10.0)
    ratio = batch["robot_steps_per_s"] / single["single_robot_steps_per_s"]
    print(
        f"many robots ({batch['robots']} robots x {batch['sim_seconds']:g} s,"
        f" {batch['threads']} threads):"
    )
    print(
        f"  robot-steps/s                    : {batch['robot_steps_per_s']:12,.0f}"
        "   (goal >= 1,000,000)"
    )
    print(f"  ratio to the one-robot path      : {ratio:9.2f}")

    sweep = sweep_rate(20, 20.0 * scale)
    print(
        f"sim sweep fig15, {sweep['cells']} cells x {sweep['sim_seconds']:g} s"
        " (a parameter table per robot, traces, figures):"
    )
    print(
        f"  whole grid                       : {sweep['wall_s']:9.1f} s"
        "   (goal < 60 s for 20 s runs)"
    )
    print(f"  cells/s                          : {sweep['cells_per_s']:9.0f}")
    print(
        f"  ratio to the many-robots path    : "
        f"{sweep['robot_steps_per_s'] / batch['robot_steps_per_s']:9.2f}"
    )

    interp = interpreted_tick_rate(round(400 * scale) or 1)
    print("reference: the same tick interpreted (numba disabled):")
    print(f"  ticks/s                          : {interp['ticks_per_s']:12,.0f}")
    base = interp["ticks_per_s"]
    print(f"  one-robot compiled path          : {single['single_robot_steps_per_s'] / base:9.0f}x")
    print(f"  many-robots path                 : {batch['robot_steps_per_s'] / base:9.0f}x")

    logged = lockstep_with_log(60.0 * scale)
    print("lockstep fig15 (DC motors, noise), then its on-board MCAP log (sim scenario --out):")
    print(
        f"  real-time factor, with log       : {logged['realtime_factor_with_log']:9.0f}x"
        "   (goal >= 100x)"
    )
    print(
        f"  ratio to the same run, no log    : "
        f"{logged['realtime_factor_with_log'] / logged['realtime_factor_without_log']:9.2f}"
    )
    print(f"  log size                         : {logged['log_bytes_per_sim_s'] / 1024:9.1f} KiB/s")

    rt = realtime_loop_error(max(3.0, 6.0 * scale))
    print("real-time robot at 200 Hz, logging, streaming to a ground station over UDP:")
    print(
        f"  period error p99, median window  : {rt['p99_us_median_window']:9.0f} us"
        "   (goal <= 1000 us)"
    )
    print(f"  period error p99, worst window   : {rt['p99_us_worst_window']:9.0f} us")
    print(f"  period error max                 : {rt['max_us']:9.0f} us")
    print(f"  overruns                         : {rt['overruns']:9.0f}")
    print(f"  bare timer loop p99 (reference)  : {rt['bare_timer_p99_us']:9.0f} us")
    print(f"  frames/s received by the GCS     : {rt['frames_per_s_to_gcs']:9.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
