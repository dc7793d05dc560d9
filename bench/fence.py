"""The fence in lockstep: the stopping distance it plans with, and 100 seeded runs
towards a 3 m fence judged on the plant's truth.

Run: ``.venv/bin/python bench/fence.py [--runs N]``. It measures, on the DC motors with
sensor noise:

- the stopping distance: the robot drives at each speed, then brakes (``balance``, the
  reference braking at the fence's deceleration); how far the truth goes from the
  command to its farthest point, against :func:`sim_robot.fence.stopping_distance`
  (v POS_REF_TC + v^2 / 2a) and its overshoot beyond where the reference stopped;
- ``--runs`` seeded trials (:mod:`sim_robot.fence_trials`: a mission, the sticks, a
  drive or a goto, at a random bearing and speed up to DRV_SPEED_MAX) towards a circle
  of 3 m about the start, holding at the edge (FENCE_ACTION 1), and a tenth as many
  returning to the start (FENCE_ACTION 2): the worst distance of the truth past the
  fence, per kind (goal: never beyond it; a negative figure is how far inside the
  closest run stayed).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from sim_robot.fence import stopping_distance  # noqa: E402
from sim_robot.fence_trials import describe_trials, fence_trial, trial_params  # noqa: E402
from sim_robot.lockstep import Robot  # noqa: E402

SPEEDS = (0.2, 0.4, 0.6, 0.8)


def measured_stop(speed: float, seed: int = 0) -> tuple[float, float, float]:
    """(truth's travel from the brake command to its farthest point, the reference's
    travel, the model's stopping distance), m, from ``speed`` m/s."""
    params = trial_params(speed, 1, {"DRV_SPEED_MAX": max(0.8, speed)})
    robot = Robot(params, seed, start="balance")
    rate = params.loop_rate_hz
    robot.advance(round(params.kf_hold_s * rate) + 1)
    robot.drive(speed)
    robot.advance(round((speed / params.drv_accel_m_s2 + 4.0) * rate))
    x0 = robot.state()["x"]
    robot.balance()
    tel = robot.run(6 * rate)
    truth = tel["BALANCE_TRUTH"]["x"]
    ref = tel["BALANCE_STATE"]["x_ref"]
    return float(truth.max() - x0), float(ref[-1] - x0), stopping_distance(params, speed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    args = ap.parse_args()
    print("stopping distance (DC motors, noise; brake command at speed):")
    print("  speed m/s   truth m   reference m   model m   truth past reference m")
    for v in SPEEDS:
        truth, ref, model = measured_stop(v)
        print(f"  {v:9.2f} {truth:9.3f} {ref:13.3f} {model:9.3f} {truth - ref:24.3f}")
    t0 = time.perf_counter()
    held = [fence_trial(seed, action=1) for seed in range(args.runs)]
    back = [fence_trial(seed, action=2) for seed in range(max(1, args.runs // 10))]
    wall = time.perf_counter() - t0
    print(f"\n{len(held) + len(back)} trials towards a 3 m fence in {wall:.1f} s")
    for name, trials in (("hold at the edge (FENCE_ACTION 1)", held), ("return (2)", back)):
        figures = describe_trials(trials)
        print(f"{name}:")
        for kind, f in figures.items():
            if kind == "runs":
                continue
            past = f["worst_past_fence_m"]
            where = f"{past:.3f} m past the fence" if past > 0 else f"{-past:.3f} m inside it"
            print(
                f"  {kind:8} {f['runs']:4} runs: worst {where} (seed {f['worst_seed']}),"
                f" {f['falls']} falls, {f['without_event']} never reached the edge"
            )
        worst = max(t.past_fence_m for t in trials)
        print("  " + json.dumps({"worst_past_fence_m": round(worst, 4)}))
        if worst > 0.0 or not math.isfinite(worst):
            print("  GOAL MISSED: the truth went beyond the fence")


if __name__ == "__main__":
    main()
