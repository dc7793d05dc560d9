"""Receive-path benchmark: the endpoint against pymavlink's bare ``parse_buffer``.

Run ``python bench/protocol.py``. Builds a buffer of realistic telemetry frames (mostly
BALANCE_STATE, with ATTITUDE, SYS_STATUS and HEARTBEAT), then times, in the same
process and interleaved, pymavlink's ``MAVLink.parse_buffer`` (robust parsing, as the
endpoint uses) and ``EndpointCore.receive`` (what ``Endpoint.poll`` does with each chunk
it reads: framing, decoding, signature checks, de-duplication, counters), on the same
bytes, cut the same way:

- stream: 4 KiB chunks, as a TCP or serial read returns them;
- datagram: one frame per chunk, as UDP delivers them.

For each, unsigned and signed, it prints both rates (frames/s, best of several runs) and
their ratio; the goal is a ratio of at least 0.8. The socket is left out on purpose: it
costs both the same.
"""

from __future__ import annotations

import random
import sys
import time
from collections.abc import Callable
from pathlib import Path

# Run as a script, this file's folder comes first on sys.path, and this file is named
# like the package it measures: put the repository root first instead.
_ROOT = Path(__file__).resolve().parent.parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _ROOT / "bench"]
sys.path.insert(0, str(_ROOT))

from protocol.endpoint import EndpointCore  # noqa: E402
from protocol.links import Peer  # noqa: E402
from protocol.messages import (  # noqa: E402
    Attitude,
    BalanceState,
    Heartbeat,
    MAVLink,
    SysStatus,
)

FRAMES = 30_000
REPEATS = 5
CHUNK = 4096
KEY = bytes(range(32))
EPOCH_2015 = 1420070400


def build_frames(signed: bool, rng: random.Random) -> list[bytes]:
    """Telemetry as the robot sends it: 200 Hz state, 50 Hz attitude, 1 Hz status."""
    mav = MAVLink(None, 1, 1)
    if signed:
        mav.signing.secret_key = KEY
        mav.signing.sign_outgoing = True
        # Stamped an hour ahead: each run's Endpoint, made later, refuses frames stamped
        # before it started (what was sent before a restart).
        mav.signing.timestamp = int((time.time() + 3600 - EPOCH_2015) * 100_000)
    frames = []
    for k in range(FRAMES):
        u = rng.uniform
        if k % 200 == 0:
            msg = Heartbeat(10, 8, 1, 2, 4, 3)
        elif k % 200 == 100:
            msg = SysStatus(0, 0, 0, 250, 24000, 800, 80, 0, 0, 0, 0, 0, 0)
        elif k % 4 == 3:
            msg = Attitude(k * 5, u(-0.1, 0.1), u(-0.3, 0.3), u(-3, 3), 0.01, u(-1, 1), 0.02)
        else:
            msg = BalanceState(
                k * 5000, *[u(-1, 1) for _ in range(10)], *[u(-2, 2) for _ in range(8)], 2, 1
            )
        frames.append(msg.pack(mav))
        mav.seq = (mav.seq + 1) & 0xFF
    return frames


def bare_run(chunks: list[bytes], signed: bool) -> tuple[float, int]:
    parser = MAVLink(None, 255, 190)
    parser.robust_parsing = True
    if signed:
        parser.signing.secret_key = KEY
    count = 0
    start = time.perf_counter()
    for chunk in chunks:
        got = parser.parse_buffer(chunk)
        if got:
            count += len(got)
    return time.perf_counter() - start, count


def endpoint_run(chunks: list[bytes], signed: bool) -> tuple[float, int]:
    endpoint = EndpointCore(255, 190, KEY if signed else None, wall=time.time())
    peer = Peer("udp", "127.0.0.1:14550")
    receive = endpoint.receive
    count = 0
    start = time.perf_counter()
    for chunk in chunks:
        count += len(receive(peer, chunk, time.monotonic()))  # the time, as poll gives it
    elapsed = time.perf_counter() - start
    stats = endpoint.stats()[peer]
    if stats.frames_ok != count or stats.bad_crc or stats.signing_rejects:
        raise RuntimeError(f"endpoint refused good frames: {stats}")
    return elapsed, count


def timed(
    run: Callable[[list[bytes], bool], tuple[float, int]],
    chunks: list[bytes],
    signed: bool,
    expected: int,
    times: list[float],
) -> None:
    elapsed, count = run(chunks, signed)
    if count != expected:
        raise RuntimeError(f"{run.__name__} decoded {count} of {expected} frames")
    times.append(elapsed)


def main() -> int:
    rng = random.Random(2026)
    print(f"receive path, {FRAMES} frames, best of {REPEATS} runs (frames/s)")
    print(f"{'case':<18}{'pymavlink':>12}{'endpoint':>12}{'ratio':>8}")
    worst = float("inf")
    for signed in (False, True):
        frames = build_frames(signed, rng)
        data = b"".join(frames)
        cases = {
            "stream": [data[i : i + CHUNK] for i in range(0, len(data), CHUNK)],
            "datagram": frames,
        }
        for name, chunks in cases.items():
            bare: list[float] = []
            ours: list[float] = []
            for _ in range(REPEATS):  # interleaved, so that drifts hit both alike
                timed(bare_run, chunks, signed, FRAMES, bare)
                timed(endpoint_run, chunks, signed, FRAMES, ours)
            bare_rate, our_rate = FRAMES / min(bare), FRAMES / min(ours)
            ratio = our_rate / bare_rate
            worst = min(worst, ratio)
            label = f"{name}, {'signed' if signed else 'unsigned'}"
            print(f"{label:<18}{bare_rate:>12,.0f}{our_rate:>12,.0f}{ratio:>8.2f}")
    print(f"lowest ratio {worst:.2f} (goal >= 0.80: {'met' if worst >= 0.8 else 'NOT met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
