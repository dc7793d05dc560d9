"""The live Rerun feed: a real-time robot over loopback UDP, and a viewer that is not there.

- Saved live: ``sim_robot.realtime.running_robot`` streams to a ground-station
  ``Connection``; its subscription feeds ``LiveRerun`` with the save sink; rerun's own
  reader finds one row per message fed, both timelines and the blueprint.
- The drop counter: with the worker held, a full queue drops its oldest batches, and the
  file holds exactly what was not counted as dropped.
- No viewer: a feed connected to a closed port, driven far faster than real time past
  rerun-sdk's own buffer (after which rerun blocks ``send_columns`` forever), in a
  process of its own: the producer keeps going, memory stays flat, closing is bounded.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from groundstation.rerun import blueprint as bp
from groundstation.rerun import entities as e
from groundstation.rerun.blueprint import default_blueprint
from groundstation.rerun.feed import LiveRerun, RerunFeed
from groundstation.rerun.mapping import EntityMapper
from groundstation.rerun.mode import RerunMode, SinkKind
from groundstation.rerun.readback import summarize, visual_bounds_2d
from groundstation.rerun.sink import Sink, free_port, open_sink
from groundstation.rerun.timebase import RECEIVE_TIME, ROBOT_TIME
from groundstation.rerun.worker import RerunWorker
from protocol import messages as m
from protocol.client import Connection, Received
from protocol.links import Peer
from protocol.log import timed_table
from sim_robot.realtime import message_from_columns, running_robot
from sim_robot.scenarios import run_scenario

PEER = Peer("udp", "127.0.0.1:14550")


def test_a_live_stream_saved_and_read_back(tmp_path: Path) -> None:
    rrd = tmp_path / "live.rrd"
    with running_robot(seed=0) as (_server, url), Connection(url) as gcs:
        gcs.wait_heartbeat(10)
        sub = gcs.subscribe()
        live = LiveRerun(
            RerunMode(SinkKind.SAVE, path=rrd), fallback=rrd, recording_name="live test"
        )
        live.follow(sub)
        try:
            sink = live.wait_open(10)
            assert sink is not None and sink.where == str(rrd)
            assert gcs.command(m.Cmd.BALANCE).result == m.Result.ACCEPTED
            # Two seconds of the robot's own time (400 states at 200 Hz), however fast
            # this machine runs.
            watch = gcs.subscribe(m.BalanceState)
            t0 = watch.get(10).msg.time_usec
            end = time.monotonic() + 60
            while watch.get(10).msg.time_usec < t0 + 2_000_000:
                assert time.monotonic() < end, "the robot's clock did not run 2 s"
            gcs.unsubscribe(watch)
        finally:
            live.close()
            gcs.unsubscribe(sub)
    stats = live.stats()
    fed = live.rows.fed
    assert stats.dropped == 0 and stats.queued == 0 and stats.in_flight == 0
    assert stats.delivered is True
    assert stats.sent == stats.submitted == sum(fed.values())
    assert fed["BALANCE_STATE"] > 200  # 2 s at 200 Hz, whatever the link lost (none here)
    got = summarize(rrd)
    for entity in (e.PITCH.path, e.POSITION.path, e.TORQUE_LEFT.path, "/world/robot"):
        assert got.rows[entity] == fed["BALANCE_STATE"], entity
        assert got.timelines[entity] == {ROBOT_TIME, RECEIVE_TIME}, entity
    assert got.rows[e.PITCH_TRUE.path] == fed["BALANCE_TRUTH"]
    assert got.rows[e.EVENTS_COMMANDS] == fed["COMMAND_ACK"]
    assert got.rows[e.MODE] >= 2  # idle, then the start-up hold (then balance)
    assert bp.ROBOT_VIEW in {name for _cls, name in got.views}
    # Live, where the robot will go is not known yet: the view from above shows a room
    # about the start, north up (Rerun alone would frame the robot's marker).
    half = bp.PLANE_HALF_M * (1 + 2 * bp.PLANE_MARGIN)
    [(x, y)] = visual_bounds_2d(rrd)
    assert x == pytest.approx((-half, half)) and y == pytest.approx((-half, half))


def _state_rows() -> dict[str, np.ndarray]:
    return run_scenario("fig11", duration=0.5, seed=0).telemetry["BALANCE_STATE"]


def test_a_full_queue_drops_its_oldest_batches_and_counts_them(tmp_path: Path) -> None:
    rrd = tmp_path / "drops.rrd"
    gate = threading.Event()

    def held_open() -> Sink:  # the worker waits here, as behind a slow viewer
        gate.wait(30)
        return open_sink(
            RerunMode(SinkKind.SAVE, path=rrd),
            blueprint=default_blueprint(live=True),
            fallback=rrd,
            recording_name="drops",
        )

    state = _state_rows()
    worker = RerunWorker(held_open, EntityMapper(), max_batches=3)
    sizes = [5, 7, 11, 13, 17, 19, 23]
    start = 0
    try:
        for size in sizes:
            rows = {k: v[start : start + size] for k, v in state.items()}
            table = timed_table(rows, np.asarray(rows["time_usec"]) * 1000, None)
            worker.submit([("BALANCE_STATE", table)])
            start += size
        held = worker.stats()
        assert held.submitted == sum(sizes)
        assert held.dropped == sum(sizes[:-3])  # the four oldest batches
        assert held.queued == sum(sizes[-3:])
    finally:
        gate.set()
        stats = worker.close(10.0)
    assert stats.sent == sum(sizes[-3:]) and stats.dropped == sum(sizes[:-3])
    assert stats.delivered is True
    assert summarize(rrd).rows[e.PITCH.path] == stats.sent


# -- a viewer that is not there -----------------------------------------------------------

FLOOD_AFTER_STALL = 200_000  # messages fed once rerun blocks: 1000 s of 200 Hz telemetry
FLOOD_CAP = 4_000_000


def flood() -> dict[str, Any]:
    """Feed BALANCE_STATE faster than real time to a closed port; report what happened."""
    import psutil

    port = free_port()
    mode = RerunMode(SinkKind.CONNECT, url=f"rerun+http://127.0.0.1:{port}/proxy")

    def opener() -> Sink:
        return open_sink(
            mode,
            blueprint=default_blueprint(live=True),
            fallback=Path(os.devnull),
            recording_name="flood",
            check=False,  # as if the viewer went away after the check
        )

    worker = RerunWorker(opener, EntityMapper())
    feed = RerunFeed(worker.submit)
    state = run_scenario("fig15", duration=10.0, seed=0).telemetry["BALANCE_STATE"]
    msgs = [message_from_columns(m.BalanceState, state, i) for i in range(len(state["x"]))]
    proc = psutil.Process()
    fed = 0
    worst_call_s = 0.0

    def feed_one() -> None:
        nonlocal fed, worst_call_s
        msg = msgs[fed % len(msgs)]
        msg.time_usec = 5000 * fed  # robot time runs on, 5 ms a message
        started = time.perf_counter()
        feed.on_message(Received(1.7e9 + fed * 0.005, PEER, msg))
        if fed % 10 == 0:
            feed.tick(fed * 0.005)
        worst_call_s = max(worst_call_s, time.perf_counter() - started)
        fed += 1

    t0 = time.monotonic()
    stall = None
    while fed < FLOOD_CAP:
        # 100 times real time, leaving the worker the time to fill rerun's buffer fast.
        for _ in range(200):
            feed_one()
        time.sleep(0.01)
        stats = worker.stats()
        if stats.stalled_s > 3.0:  # one send_columns call blocked for 3 s: rerun is full
            stall = stats
            break
    rss_at_stall = proc.memory_info().rss
    fed_at_stall = fed
    stall_after_s = time.monotonic() - t0
    worst_before = worst_call_s
    worst_call_s = 0.0
    for _ in range(FLOOD_AFTER_STALL):
        feed_one()
    feed.flush()
    end = worker.stats()
    rss_end = proc.memory_info().rss
    t1 = time.monotonic()
    closed = worker.close(1.0)
    return {
        "stalled": stall is not None,
        "stall_after_s": stall_after_s,
        "fed_at_stall": fed_at_stall,
        "sent_at_stall": stall.sent if stall else None,
        "fed": fed,
        "end": end.__dict__,
        "rss_at_stall": rss_at_stall,
        "rss_end": rss_end,
        "worst_call_before_stall_s": worst_before,
        "worst_call_after_stall_s": worst_call_s,
        "close_s": time.monotonic() - t1,
        "closed": closed.__dict__,
    }


@pytest.mark.slow
def test_a_viewer_that_is_not_there_costs_the_feeder_nothing() -> None:
    proc = subprocess.run(
        [sys.executable, __file__, "flood"], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    print(json.dumps(report, indent=1))
    # rerun-sdk took data until its own buffer was full, then blocked for good ...
    assert report["stalled"], report
    assert report["sent_at_stall"] > 0
    end = report["end"]
    assert end["sent"] == report["sent_at_stall"]
    assert end["stalled_s"] > 3.0
    # ... while the producer fed every message it had (it never waited: rerun never
    # returned), each counted exactly once, ...
    assert report["fed"] == report["fed_at_stall"] + FLOOD_AFTER_STALL
    assert end["submitted"] == report["fed"]
    assert end["submitted"] == end["sent"] + end["dropped"] + end["queued"] + end["in_flight"]
    assert end["dropped"] >= FLOOD_AFTER_STALL - end["queued"] - end["in_flight"]
    # ... with memory bounded by the queue, not by the messages dropped ...
    assert report["rss_end"] - report["rss_at_stall"] < 64 * 2**20, report
    # ... and closing gave up on what the viewer never took.
    assert report["closed"]["delivered"] is False


if __name__ == "__main__" and sys.argv[1:] == ["flood"]:
    print(json.dumps(flood()))
