"""Rerun path benchmark: scalar samples/s into an .rrd, against rerun-sdk's per-sample logging.

Run ``python bench/rerun.py``. The telemetry is a lockstep run of fig15 (DC motors,
sensor noise): BALANCE_STATE and BALANCE_TRUTH at 200 Hz as MAVLink message objects, as
a ground station receives them. Three ways into a save sink (a temporary .rrd), timed in
the same process:

- live: ``RerunFeed`` (fed ``Received`` items as fast as they come, ticked on the wall
  clock: a batch every 50 ms, as for a viewer) handing batches to a ``RerunWorker`` that
  maps them and calls ``send_columns``; timed from the first message to the file closed;
- log: the same rows as whole columns (``log view``'s path), one ``send_columns`` per
  entity;
- reference: rerun-sdk's own way for one sample at a time, ``set_time`` and ``log`` of
  ``rr.Scalars`` per scalar, on a slice of the rows (it is slow).

A scalar sample is one plotted value (a BALANCE_STATE row is 16 of them, a BALANCE_TRUTH
row 4). It prints samples/s for each, the ratios to the reference and the goal (>= 50k
samples/s). Then the live path at a robot's own pace (ticks on robot time, so batches of
10 rows every 50 ms of a 200 Hz stream): its CPU as a share of one core, and the file's
size per second of telemetry with 50 ms batches (a viewer's) and 1 s batches (``save``'s).
The files' rows are read back with rerun's reader to check that nothing was lost.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

# Run as a script, this file's folder comes first on sys.path: put the repository first.
_ROOT = Path(__file__).resolve().parent.parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _ROOT / "bench"]
sys.path.insert(0, str(_ROOT))

import numpy as np  # noqa: E402
import rerun as rr  # noqa: E402

from groundstation.rerun import entities as e  # noqa: E402
from groundstation.rerun.blueprint import default_blueprint  # noqa: E402
from groundstation.rerun.feed import FILE_INTERVAL_S, INTERVAL_S, RerunFeed  # noqa: E402
from groundstation.rerun.mapping import EntityMapper  # noqa: E402
from groundstation.rerun.mode import RerunMode, SinkKind  # noqa: E402
from groundstation.rerun.readback import summarize  # noqa: E402
from groundstation.rerun.sink import Sink, open_sink  # noqa: E402
from groundstation.rerun.worker import RerunWorker  # noqa: E402
from protocol import messages as m  # noqa: E402
from protocol.client import Received  # noqa: E402
from protocol.links import Peer  # noqa: E402
from protocol.log import timed_table  # noqa: E402
from sim_robot.realtime import message_from_columns  # noqa: E402
from sim_robot.scenarios import run_scenario  # noqa: E402

SECONDS = 60.0  # of robot time
REFERENCE_ROWS = 1500
GOAL = 50_000
STATE_SAMPLES = 16  # 15 scalar entities per BALANCE_STATE row, the bound counting twice
TRUTH_SAMPLES = 4
PEER = Peer("udp", "127.0.0.1:14550")


def telemetry() -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    tel = run_scenario("fig15", duration=SECONDS, seed=0).telemetry
    return tel["BALANCE_STATE"], tel["BALANCE_TRUTH"]


def save_sink(path: Path) -> Sink:
    return open_sink(
        RerunMode(SinkKind.SAVE, path=path),
        blueprint=default_blueprint(live=True),
        fallback=path,
        recording_name=path.stem,
    )


def messages(state: dict[str, np.ndarray], truth: dict[str, np.ndarray]) -> list[m.Message]:
    msgs = []
    for i in range(len(state["time_usec"])):
        msgs.append(message_from_columns(m.BalanceState, state, i))
        if i % 4 == 0:  # BALANCE_TRUTH at 50 Hz, as TEL_TRUTH_HZ sends it
            msgs.append(message_from_columns(m.BalanceTruth, truth, i))
    return msgs


def live(
    msgs: list[m.Message], path: Path, *, paced: bool, interval_s: float = INTERVAL_S
) -> tuple[float, float]:
    """Wall and CPU seconds for the live path, first message to file closed.

    ``paced``: ticks on robot time (batches as a 200 Hz robot makes them); otherwise on
    the wall clock, with the messages coming as fast as the feed takes them.
    """
    worker = RerunWorker(lambda: save_sink(path), EntityMapper(), max_batches=1_000_000)
    feed = RerunFeed(worker.submit, interval_s=interval_s)
    worker.wait_open(10)
    wall, cpu = time.perf_counter(), time.process_time()
    for msg in msgs:
        t = msg.time_usec / 1e6
        feed.on_message(Received(1.7e9 + t, PEER, msg))
        feed.tick(t if paced else time.monotonic())
    feed.flush()
    stats = worker.close(60.0)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    assert stats.dropped == 0 and stats.delivered, stats
    return wall, cpu


def from_log(state: dict[str, np.ndarray], truth: dict[str, np.ndarray], path: Path) -> float:
    sink = save_sink(path)
    mapper = EntityMapper()
    sink.log_static(mapper.static())
    start = time.perf_counter()
    truth = {k: v[::4] for k, v in truth.items()}
    for name, cols in (("BALANCE_STATE", state), ("BALANCE_TRUTH", truth)):
        table = timed_table(cols, np.asarray(cols["time_usec"], dtype=np.int64) * 1000, None)
        sink.send(mapper.map(name, table))
    assert sink.close(60.0)
    return time.perf_counter() - start


def reference(state: dict[str, np.ndarray], path: Path) -> tuple[float, int]:
    """rerun-sdk's per-sample logging of the same values: seconds, samples."""
    rec = rr.RecordingStream("balancebot-bench")
    rec.save(path)
    deg = e.RAD_TO_DEG
    series = [
        (e.PITCH_ACCEL.path, state["accel_pitch"] * deg),
        (e.PITCH.path, state["pitch"] * deg),
        (e.PITCH_REF.path, state["pitch_ref"] * deg),
        (e.POSITION.path, state["x"]),
        (e.POSITION_REF.path, state["x_ref"]),
        (e.YAW.path, state["yaw"] * deg),
        (e.YAW_REF.path, state["yaw_ref"] * deg),
        (e.TORQUE_LEFT.path, state["torque_left"]),
        (e.TORQUE_RIGHT.path, state["torque_right"]),
        (e.INNOVATION.path, state["innovation"] * deg),
        (e.COV_ANGLE.path, state["cov_angle"] * deg**2),
        (e.COV_ANGLE_BIAS.path, state["cov_angle_bias"] * deg**2),
        (e.COV_BIAS.path, state["cov_bias"] * deg**2),
        (e.GYRO_BIAS.path, state["gyro_bias"] * deg),
    ]
    bound = 2 * np.sqrt(state["innovation_var"]) * deg
    start = time.perf_counter()
    samples = 0
    for i in range(REFERENCE_ROWS):
        rec.set_time("robot_time", duration=np.timedelta64(int(state["time_usec"][i]) * 1000, "ns"))
        for path, values in series:
            rec.log(path, rr.Scalars(float(values[i])))
        rec.log(e.INNOVATION_BOUND, rr.Scalars([float(bound[i]), -float(bound[i])]))
        samples += STATE_SAMPLES
    rec.flush(timeout_sec=60.0)
    rec.disconnect()
    return time.perf_counter() - start, samples


def main() -> None:
    state, truth = telemetry()
    rows = len(state["time_usec"])
    truth_rows = len(range(0, rows, 4))
    samples = rows * STATE_SAMPLES + truth_rows * TRUTH_SAMPLES
    msgs = messages(state, truth)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        ref_s, ref_samples = reference(state, folder / "reference.rrd")
        live_s, _cpu = live(msgs, folder / "live.rrd", paced=False)
        log_s = from_log(state, truth, folder / "log.rrd")
        _wall, paced_cpu = live(msgs, folder / "paced.rrd", paced=True)
        live(msgs, folder / "paced_file.rrd", paced=True, interval_s=FILE_INTERVAL_S)
        for name in ("live", "log", "paced", "paced_file"):
            got = summarize(folder / f"{name}.rrd").rows
            assert got[e.PITCH.path] == rows and got[e.PITCH_TRUE.path] == truth_rows, name
        sizes = {p.stem: os.path.getsize(p) for p in folder.glob("*.rrd")}
    ref_rate = ref_samples / ref_s
    live_rate, log_rate = samples / live_s, samples / log_s
    print(
        f"Rerun path, {SECONDS:g} s of 200 Hz telemetry ({rows:,} BALANCE_STATE,"
        f" {truth_rows:,} BALANCE_TRUTH: {samples:,} scalar samples) into an .rrd"
    )
    print(f"  reference, rerun-sdk per sample: {ref_rate:>12,.0f} samples/s")
    print(
        f"  live feed + worker:              {live_rate:>12,.0f} samples/s"
        f"  ({live_rate / ref_rate:.0f}x the reference; goal >= {GOAL:,}:"
        f" {'met' if live_rate >= GOAL else 'NOT met'})"
    )
    print(
        f"  log view (whole columns):        {log_rate:>12,.0f} samples/s"
        f"  ({log_rate / ref_rate:.0f}x the reference)"
    )
    print(
        f"  at a 200 Hz robot's pace: {100.0 * paced_cpu / SECONDS:.1f} % of one core"
        f" ({paced_cpu:.2f} s CPU for {SECONDS:g} s); the file takes"
        f" {sizes['paced'] / SECONDS / 1024:.0f} KiB/s in {INTERVAL_S * 1000:.0f} ms batches,"
        f" {sizes['paced_file'] / SECONDS / 1024:.0f} KiB/s in {FILE_INTERVAL_S:g} s batches"
    )


if __name__ == "__main__":
    main()
