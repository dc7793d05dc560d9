"""Fuzzing runs: garbage into a balancing robot and into the ground station, and what
survived. ``tests/end_to_end/test_fuzz.py`` runs the same functions, smaller, and
asserts their bounds; this prints the full runs' figures.

Run ``python bench/fuzz.py``. Each run uses :class:`protocol.fuzz.Garbage`, seeded:

1. `sim serve --key` over UDP: 100,000 datagrams of anything (random bytes, frames of
   every message damaged every way, unsigned or signed with another key).
2. `sim serve` without a key over UDP: 100,000 datagrams whose valid frames are never
   ones the robot acts on (commands, sticks, parameter sets), each closed by a frame it
   ignores.
3. `sim serve --pty --key`: 2 MB of the same as serial bytes, written on the line while
   a ground station uses it.
4. The ground station's Connection, signed and not: 100,000 datagrams from the robot's
   address (through :class:`protocol.netem.NetemProxy`) while it lists, sets and commands.
5. The MCAP readers' fuzz test (damaged files of every kind, decompression bombs
   among them).
6. Bad paths into every command that writes or reads a file (:mod:`bench.fuzz_files`):
   an output that is an input, a second writer, special files (FIFOs, /dev/full,
   /dev/null, /dev/zero, sockets), two outputs of one command that are one file (and
   the .rrd ``--rerun spawn`` saves without a display), streams read whole.
7. Numbers beyond float32 on the command line, for every value that travels in MAVLink:
   each a usage error, nothing sent.

For each: datagrams or bytes sent; what the receiver counted (its endpoint's counters:
junk bytes, corrupt regions, unknown message ids, frames refused by signing, frames
accepted); whether it survived (still running and answering, nothing changed: the
parameters, mode and references; the worst |pitch| of the plant while fuzzed).
"""

from __future__ import annotations

import argparse
import os
import random
import re
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

_ROOT = Path(__file__).resolve().parent.parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _ROOT / "bench"]
sys.path.insert(0, str(_ROOT))

from protocol import messages as m  # noqa: E402
from protocol.client import Connection  # noqa: E402
from protocol.endpoint import (  # noqa: E402
    EndpointCore,
    PeerStats,
    allow_heartbeats_and_radios,
)
from protocol.fuzz import Garbage  # noqa: E402
from protocol.links import Peer, reaching_url  # noqa: E402
from protocol.netem import Impairments, NetemProxy  # noqa: E402
from protocol.services import float32  # noqa: E402
from protocol.signing import load_key, write_key  # noqa: E402

DEG = 3.141592653589793 / 180.0
ATTACKER_KEY = bytes(range(100, 132))  # not the robot's
BATCH = 64  # datagrams between checks that the robot has read them
MAX_PITCH_DEG = 2.0
#: The messages a robot acts on, and those a ground station takes from its robot.
ROBOT_ACTS = (m.CommandLong, m.ManualControl, m.ParamSet)
COUNTED = ("bytes_in", "frames_ok", "junk_bytes", "bad_crc", "unknown_ids", "signing_rejects")


@dataclass
class Run:
    """What one fuzzing run sent, what the receiver counted, and what survived."""

    what: str
    sent: int
    """Datagrams (or bytes, for a serial line)."""
    unit: str
    bytes_sent: int
    counted: dict[str, int]
    expected: dict[str, int] | None
    """The same counters from a second parser fed the same datagrams (None: mixed with
    the ground station's own traffic, which only the receiver saw in full)."""
    alive: bool
    changed: list[str] = field(default_factory=list)
    worst_pitch_deg: float = 0.0
    other_bytes: int = 0
    """Bytes the receiver got from others meanwhile (a ground station on the line)."""
    work_done: int = 0
    """Operations the fuzzed ground station completed meanwhile."""
    notes: str = ""

    @property
    def survived(self) -> bool:
        return self.alive and not self.changed and self.worst_pitch_deg < MAX_PITCH_DEG

    def line(self) -> str:
        c = self.counted
        rejects = c.get("signing_rejects", 0)
        return (
            f"  {self.what:<38} {self.sent:>9,} {self.unit:<9} counted: {c.get('junk_bytes', 0):,}"
            f" junk bytes, {c.get('bad_crc', 0):,} corrupt, {c.get('unknown_ids', 0):,} unknown"
            f" ids, {rejects:,} refused by signing, {c.get('frames_ok', 0):,} accepted;"
            f" {'survived' if self.survived else 'FAILED: ' + ', '.join(self.changed or ['died'])}"
            + (f", worst pitch {self.worst_pitch_deg:.2f} deg" if self.worst_pitch_deg else "")
            + (f"; {self.notes}" if self.notes else "")
        )


def counts(stats: PeerStats | dict[str, int]) -> dict[str, int]:
    """The counters that say what was done with the garbage."""
    if isinstance(stats, dict):
        return {name: stats.get(name, 0) for name in COUNTED}
    return {name: int(getattr(stats, name)) for name in COUNTED}


class Robot:
    """`sim serve` in its own process; its closing per-peer counters on :meth:`stop`."""

    def __init__(self, *args: str):
        cmd = [sys.executable, "-m", "groundstation.cli", "sim", "serve", *args]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], 120)
        line = self.proc.stdout.readline() if ready else ""
        found = re.search(r"serving on (\S+)", line)
        if not found:
            self.stop()
            raise RuntimeError(f"sim serve did not start: {line!r}")
        self.where = found.group(1)
        self.url = self.where if self.where.startswith("/") else reaching_url(self.where)

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> dict[str, dict[str, int]]:
        """Stop it; its counters by peer, from the lines it prints at the end."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            out, _ = self.proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate(timeout=5)
        peers: dict[str, dict[str, int]] = {}
        for found in re.finditer(r"^link (\S+): (.*)$", out, re.M):
            pairs = (item.rsplit(" ", 1) for item in found.group(2).split(", "))
            peers[found.group(1)] = {k: int(v) for k, v in pairs}
        return peers


class Watch:
    """A ground station's view while the fuzz runs: the worst pitch, and a snapshot of
    what must not change."""

    def __init__(self, conn: Connection):
        self.conn = conn
        self.truth = conn.subscribe(m.BalanceTruth)
        self.worst = 0.0

    def look(self) -> None:
        for item in self.truth.drain():
            self.worst = max(self.worst, abs(item.msg.theta) / DEG)

    def snapshot(self) -> dict[str, Any]:
        sub = self.conn.subscribe(m.BalanceState)
        try:
            state = sub.get(10.0).msg
        finally:
            self.conn.unsubscribe(sub)
        params = self.conn.param_list()
        return {"mode": state.mode, "yaw_ref": state.yaw_ref, "x_ref": state.x_ref, **params}


def differences(before: dict[str, Any], after: dict[str, Any]) -> list[str]:
    return [f"{k} {before[k]} -> {after.get(k)}" for k in before if before[k] != after.get(k)]


def balanced(conn: Connection) -> None:
    conn.wait_heartbeat(30)
    assert conn.command(m.Cmd.BALANCE).accepted
    end = time.monotonic() + 30
    sub = conn.subscribe(m.BalanceState)
    try:
        while sub.get(10.0).msg.mode != m.BalanceMode.BALANCE:
            if time.monotonic() > end:
                raise RuntimeError("the robot never balanced")
    finally:
        conn.unsubscribe(sub)


def _wait_read(sock: socket.socket, robot: Robot) -> bool:
    """Until two datagrams came from the robot after this point (so it has polled its
    link since our last batch); False if it died or went silent."""
    got = 0
    end = time.monotonic() + 5.0
    while got < 2:
        if not robot.alive or time.monotonic() > end:
            return False
        ready, _, _ = select.select([sock], [], [], 0.1)
        if ready:
            while True:
                try:
                    sock.recv(65536)
                    got += 1
                except BlockingIOError:
                    break
    return True


def _wait_taken(conn: Connection, junk_bytes: int, timeout_s: float = 5.0) -> None:
    """Until the Connection has counted ``junk_bytes`` of junk from the robot's address
    (what a second parser counted in the garbage sent so far; the robot's own frames
    have none), or ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        stats = conn.stats()
        if stats and next(iter(stats.values())).junk_bytes >= junk_bytes:
            return
        time.sleep(0.001)


def robot_udp(count: int, seed: int, *, signed: bool) -> Run:
    """Runs 1 and 2: ``count`` datagrams into `sim serve` over UDP."""
    with tempfile.TemporaryDirectory() as tmp:
        key_file = Path(tmp) / "robot.key"
        write_key(key_file)
        key = load_key(key_file) if signed else None
        robot = Robot(
            "--listen", "udpin:127.0.0.1:0", *(["--key", str(key_file)] if signed else [])
        )
        rng = random.Random(seed)
        garbage = Garbage(rng, key=ATTACKER_KEY)
        # The robot's own rule: HEARTBEATs of others and a radio's RADIO_STATUS unsigned.
        replica = EndpointCore(
            1, 1, key, accept_unsigned=allow_heartbeats_and_radios(1), wall=time.time()
        )
        here = Peer("udp", "fuzz")
        accepts = allow_heartbeats_and_radios(1) if signed else None

        def parse(data: bytes) -> list[Any] | None:
            receiver = EndpointCore(1, 1, key, accept_unsigned=accepts, wall=time.time())
            msgs = receiver.receive(here, data, time.monotonic())
            return None if receiver.pending(here) else msgs

        def refuse(msg: Any) -> bool:
            return isinstance(msg, ROBOT_ACTS)

        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        port = int(robot.url.rpartition(":")[2])
        sock.connect(("127.0.0.1", port))
        sock.setblocking(False)
        bytes_sent, changed, alive = 0, [], True
        try:
            with Connection(robot.url, key=key) as conn:
                balanced(conn)
                watch = Watch(conn)
                before = watch.snapshot()
                for k in range(count):
                    data = garbage.datagram() if signed else garbage.datagram(refuse, parse)
                    replica.receive(here, data, time.monotonic())
                    sock.send(data)
                    bytes_sent += len(data)
                    if k % BATCH == BATCH - 1:
                        watch.look()
                        if not _wait_read(sock, robot):
                            alive = False
                            break
                _wait_read(sock, robot)
                watch.look()
                if alive and robot.alive:
                    changed = differences(before, watch.snapshot())
        finally:
            sock_name = f"udp:127.0.0.1:{sock.getsockname()[1]}"
            sock.close()
            alive = alive and robot.alive
            peers = robot.stop()
    return Run(
        f"sim serve{' --key' if signed else ''}, UDP",
        count,
        "datagrams",
        bytes_sent,
        counts(peers.get(sock_name, {})),
        counts(replica.stats()[here]),
        alive,
        changed,
        watch.worst,
        notes="" if signed else "valid frames: none the robot acts on",
    )


def robot_serial(size: int, seed: int) -> Run:
    """Run 3: ``size`` bytes of garbage on the robot's serial line (a pty) while a
    ground station uses it."""
    with tempfile.TemporaryDirectory() as tmp:
        key_file = Path(tmp) / "robot.key"
        write_key(key_file)
        key = load_key(key_file)
        robot = Robot("--pty", "--key", str(key_file))
        path = robot.where
        garbage = Garbage(random.Random(seed), key=ATTACKER_KEY)
        changed, alive, written = [], True, 0
        gcs_out = 0
        try:
            with Connection(f"{path},115200", key=key) as conn:
                balanced(conn)
                watch = Watch(conn)
                before = watch.snapshot()
                fd = os.open(path, os.O_WRONLY | os.O_NOCTTY)
                try:
                    while written < size and robot.alive:
                        chunk = garbage.stream(min(2048, size - written))
                        os.write(fd, chunk)
                        written += len(chunk)
                        watch.look()
                        time.sleep(0.001)  # about a 2 MB/s line: the robot reads each tick
                finally:
                    os.close(fd)
                time.sleep(0.5)
                watch.look()
                alive = robot.alive
                if alive:
                    changed = differences(before, watch.snapshot())
                gcs_out = sum(s.bytes_out for s in conn.stats().values())
        finally:
            alive = alive and robot.alive
            peers = robot.stop()
    counted = counts(next(iter(peers.values()), {}))
    return Run(
        "sim serve --pty --key, serial",
        written,
        "bytes",
        written,
        counted,
        None,
        alive,
        changed,
        watch.worst,
        other_bytes=gcs_out,
        notes=f"the ground station sent {gcs_out:,} bytes on the line meanwhile",
    )


def ground_station(count: int, seed: int, *, signed: bool) -> Run:
    """Run 4: ``count`` datagrams from the robot's address into a Connection while it
    lists parameters, sets one and sends commands."""
    with tempfile.TemporaryDirectory() as tmp:
        key_file = Path(tmp) / "robot.key"
        write_key(key_file)
        key = load_key(key_file) if signed else None
        robot = Robot(
            "--listen", "udpin:127.0.0.1:0", *(["--key", str(key_file)] if signed else [])
        )
        port = int(robot.url.rpartition(":")[2])
        proxy = NetemProxy(("127.0.0.1", port), Impairments())
        rng = random.Random(seed)
        garbage = Garbage(rng, key=ATTACKER_KEY)
        here = Peer("udp", "fuzz")

        def parse(data: bytes) -> list[Any] | None:
            receiver = EndpointCore(255, 190, key, wall=time.time())
            msgs = receiver.receive(here, data, time.monotonic())
            return None if receiver.pending(here) else msgs

        def refuse(msg: Any) -> bool:
            # Signed, the ground station refuses the garbage's frames itself; each
            # datagram must still parse on its own, the robot's frames coming between.
            return not signed and bool(msg.get_srcSystem() == m.ROBOT_SYSID)

        replica = EndpointCore(255, 190, key, wall=time.time())
        changed: list[str] = []
        bytes_sent, done = 0, 0
        try:
            with Connection(proxy.url, key=key) as conn:
                balanced(conn)
                for k in range(count):
                    data = garbage.datagram(refuse, parse)
                    replica.receive(here, data, time.monotonic())
                    proxy.send_to_clients(data)
                    bytes_sent += len(data)
                    if k % 1000 == 500:  # the ground station's work goes on meanwhile
                        value = 0.3 + 0.001 * (done % 100)
                        if conn.param_set("DRV_SPEED", value) != float32(value):
                            changed.append("a set was not verified")
                        if not conn.command(m.Cmd.TURN, 1.0, 90.0).accepted:
                            changed.append("a command was refused")
                        done += 1
                    if k % BATCH == BATCH - 1:
                        # The receive thread has taken the batch in before the next goes:
                        # a loaded machine that leaves it unscheduled would otherwise let
                        # the socket's buffer overflow and drop garbage uncounted.
                        _wait_taken(conn, replica.stats()[here].junk_bytes)
                values = conn.param_list()
                if len(values) < 50:
                    changed.append("the parameter list came back short")
                alive = conn._thread.is_alive()
                stats = next(iter(conn.stats().values()))
        finally:
            proxy.stop()
            robot.stop()
    return Run(
        f"ground station Connection{', signed' if signed else ''}",
        count,
        "datagrams",
        bytes_sent,
        counts(stats),
        counts(replica.stats()[here]),
        alive,
        changed,
        work_done=2 * done + 1,
        notes=f"{done} sets and {done} commands done meanwhile, and a full list",
    )


def mcap(per_kind: int, seed: int) -> list[str]:
    """Run 5: the MCAP readers' fuzz test, ``per_kind`` damaged files per original and
    kind; its outcome lines."""
    env = dict(os.environ, FUZZ_MCAP=str(per_kind), PROTOCOL_SEED=str(seed))
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-s",
            "-p",
            "no:cacheprovider",
            str(_ROOT / "tests" / "protocol" / "test_fuzz_mcap.py"),
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=_ROOT,
    )
    lines = [
        ln for ln in out.stdout.splitlines() if ": {" in ln or "passed" in ln or "failed" in ln
    ]
    return lines


def float32_values(per_value: int, seed: int) -> tuple[int, list[str]]:
    """Run 7: numbers beyond float32 (and NaN, infinities) given on the command line to
    every value that travels in MAVLink (those checked by ``groundstation.cli.values``'s
    ``float32``), ``per_value`` each; every one must be refused as a usage error (exit
    status 2) before anything is sent, never a traceback. (tries, failures)"""
    import typer.main
    from typer.testing import CliRunner

    from groundstation.cli.main import app

    rng = random.Random(seed)
    runner = CliRunner()
    placeholders = {"side": "left", "name": "KF_R", "x": "0", "deg": "0", "value": "1"}
    targets: list[tuple[list[str], Any, Any]] = []

    def walk(command: Any, path: list[str]) -> None:
        if hasattr(command, "commands"):
            for name, sub in command.commands.items():
                walk(sub, [*path, name])
            return
        for p in command.params:
            if getattr(p.callback, "__name__", "") == "float32":
                targets.append((path, command, p))

    walk(typer.main.get_command(app), [])
    tries, failures = 0, []
    for path, command, target in targets:
        for _ in range(per_value):
            text = rng.choice(
                [
                    f"{rng.choice('+-')}{10 ** rng.uniform(38.54, 308):.6g}",
                    f"{rng.choice(['', '-'])}3.40282{rng.randint(36, 99)}e38",
                    f"1e{rng.randint(39, 400)}",
                    rng.choice(["nan", "inf", "-inf", "NaN", "Infinity"]),
                ]
            )
            argv = ["--connect", "udpout:127.0.0.1:9", *path]
            for p in command.params:
                is_option = bool(p.opts and p.opts[0].startswith("-"))
                if p is target:
                    argv += [p.opts[0], text] if is_option else [text]
                elif p.required and not is_option:
                    argv.append(placeholders[p.name])
            result = runner.invoke(app, argv)
            tries += 1
            if result.exit_code != 2 or not isinstance(result.exception, SystemExit | None):
                failures.append(f"{' '.join(argv)}: exit {result.exit_code} {result.exception!r}")
    return tries, failures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datagrams", type=int, default=100_000)
    parser.add_argument("--serial-bytes", type=int, default=2_000_000)
    parser.add_argument("--mcap-files", type=int, default=1000, help="per original and kind")
    parser.add_argument("--file-cases", type=int, default=200, help="run 6's cases")
    parser.add_argument("--float32-values", type=int, default=50, help="run 7's, per value")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    print(f"fuzzing (protocol.fuzz.Garbage, seed {args.seed})")
    runs: list[Callable[[], Run]] = [
        lambda: robot_udp(args.datagrams, args.seed, signed=True),
        lambda: robot_udp(args.datagrams, args.seed, signed=False),
        lambda: robot_serial(args.serial_bytes, args.seed),
        lambda: ground_station(args.datagrams, args.seed, signed=True),
        lambda: ground_station(args.datagrams, args.seed, signed=False),
    ]
    ok = True
    for make in runs:
        run = make()
        print(run.line())
        if run.expected is not None and run.expected != run.counted and "UDP" in run.what:
            print(f"    a second parser counted {run.expected}")
        ok &= run.survived
    for line in mcap(args.mcap_files, args.seed):
        print("  mcap " + line.strip())
        ok &= "failed" not in line
    from bench.fuzz_files import files, scenario_log

    with tempfile.TemporaryDirectory() as tmp:
        outcome = files(args.file_cases, args.seed, scenario_log(Path(tmp)))
    print(outcome.line())
    for failure in outcome.failures:
        print(f"    {failure}")
    ok &= not outcome.failures
    tries, failures = float32_values(args.float32_values, args.seed)
    print(f"  float32: {tries} values beyond float32 on the command line, {len(failures)} not"
          " refused as a usage error")  # fmt: skip
    for line in failures[:5]:
        print(f"    {line}")
    ok &= not failures
    print(
        f"goal (no crash, no hang, nothing changed, |pitch| < 2 deg): {'met' if ok else 'NOT met'}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
