"""Log readers against damaged MCAP files: truncated, bit-flipped, zero-filled, and
a chunk made a decompression bomb (1 GiB of zeros in 32 KB, declared as such or not).

Every reader in :data:`READERS` gets each damaged file and must, within a time bound,
either raise its own clear error or return messages of which none is altered: all of the
original's, with the same metadata, if it reports nothing wrong; a part of them if it
reports the damage (metadata records, which MCAP keeps outside the chunks with no CRC of
their own, may then be among the damage: the data section's CRC says that something
outside the chunks changed, not what). Never another exception, never a hang. The originals are a
recording (raw frames, segments, unix clock), an on-board log (the bulk column path),
and a recording whose writer was killed.

Another reader is fuzzed by adding one line to :data:`READERS`. ``FUZZ_MCAP`` sets the
number of damaged files per original and kind, a tenth of it bombs (``make test``: a few
hundred in all; ``bench/fuzz.py`` runs thousands).
"""

from __future__ import annotations

import io
import json
import os
import random
import signal
import struct
from collections import Counter
from collections.abc import Callable, Hashable, Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np
import pytest

from protocol import messages as m
from protocol.errors import LogError
from protocol.log import Log, LogStream, LogWriter, Table, read_log
from protocol.log.layout import MAX_CHUNK_BYTES

Rows = tuple[list[Hashable], list[Hashable], bool]
"""What a reader gives back: its messages and its metadata as comparable rows, and
whether it reported damage (a truncated or corrupt file)."""


@dataclass(frozen=True)
class Reader:
    """A log reader under fuzz: ``read(path)`` -> (messages, metadata, damage reported),
    or one of ``errors`` (its clear error) for a file it cannot read."""

    name: str
    read: Callable[[Path], Rows]
    errors: tuple[type[BaseException], ...]


def _cell(v: Any) -> Any:
    """A column value as JSON can hold it (numpy scalars, arrays, NaN kept as text)."""
    if isinstance(v, np.ndarray):
        return [_cell(x) for x in v.tolist()]
    if isinstance(v, list | tuple):
        return [_cell(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float):
        return repr(v)  # NaN == NaN as text, and no rounding
    if isinstance(v, bytes | bytearray):
        return v.decode("latin-1")
    return v


def log_rows(path: Path) -> Rows:
    """The one reader (every consumer of a log goes through it): a row per message of
    each table, its columns read across."""
    log = read_log(path)
    rows = _table_rows(log.tables)
    return rows, _meta(log), log.truncated or log.corrupt


def streamed_rows(path: Path) -> Rows:
    """The one reader chunk by chunk, as the long-log commands read."""
    stream = LogStream(path)
    rows: list[Hashable] = []
    for tables in stream:
        rows += _table_rows(tables)
    assert stream.log is not None
    return rows, _meta(stream.log), stream.log.truncated or stream.log.corrupt


def _table_rows(tables: dict[str, Table]) -> list[Hashable]:
    rows: list[Hashable] = []
    for name, table in sorted(tables.items()):
        cols = sorted(table.columns)
        for k in range(len(table)):
            fields = {c: _cell(table.columns[c][k]) for c in cols}
            rows.append(
                (
                    name,
                    int(table.log_time_ns[k]),
                    int(table.sequence[k]),
                    json.dumps(fields, sort_keys=True),
                )
            )
    return rows


def _meta(log: Log) -> list[Hashable]:
    meta: list[Hashable] = [
        ("log", json.dumps(log.info, sort_keys=True)),
        ("params", json.dumps(log.params, sort_keys=True)),
        ("raw_frames", log.raw_frames),
    ]
    meta += [(name, json.dumps(data, sort_keys=True)) for name, data in log.metadata]
    return meta


READERS = [
    Reader("protocol.log.read_log", log_rows, (LogError,)),
    Reader("protocol.log.stream_log", streamed_rows, (LogError,)),
]

PER_KIND = int(os.environ.get("FUZZ_MCAP", "40"))
KINDS = ("truncate", "flip", "zero", "bomb")
BOMBS = max(1, PER_KIND // 10)
TIME_LIMIT_S = 20  # a read of these files takes milliseconds: this is a hang


def recording(path: Path) -> None:
    """A ground-station recording: decoded messages with their raw frames, segments."""
    mav = m.MAVLink(None, 1, 1)
    with LogWriter(
        path,
        source="recorder",
        clock="unix",
        params={"BAL_K1": 110.5, "KF_R": 0.15},
        flush_interval_ns=100_000_000,
    ) as log:
        for k in range(800):
            t = 1_700_000_000_000_000_000 + k * 5_000_000
            msg: Any = (
                m.Attitude(k, 0.001 * k, -0.002 * k, 0.3, 0.4, 0.5, 0.6)
                if k % 4
                else m.Heartbeat(10, 8, 1, 2, 4, 3)
            )
            log.write(msg, t, raw=msg.pack(mav), peer="udp:127.0.0.1:14550")
            mav.seq = (mav.seq + 1) & 0xFF
            if k % 200 == 0:
                log.add_metadata("segment", {"index": str(k // 200), "boot_s": "0.0"})


def onboard(path: Path) -> None:
    """A robot's on-board log, written by whole columns as the simulator writes it."""
    n = 2000
    t = np.arange(n, dtype=np.int64) * 5000
    cls = m.BalanceState
    state = {
        name: (t if name == "time_usec" else np.sin(t * 1e-6 + k)).astype(
            np.float64 if ftype.startswith("float") else np.int64
        )
        for k, (name, ftype) in enumerate(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    }
    with LogWriter(path, source="sim_robot", params={"LOOP_RATE": 200.0}) as log:
        log.write_columns({"BALANCE_STATE": state})


def killed(path: Path) -> None:
    """A recording whose writer was killed: no summary, no footer."""
    buf = io.BytesIO()
    log = LogWriter(buf, source="recorder", clock="unix", flush_interval_ns=100_000_000)
    for k in range(600):
        log.write(m.Attitude(k, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6), k * 5_000_000)
    log.flush()
    path.write_bytes(buf.getvalue())


ORIGINALS = {"recording": recording, "onboard": onboard, "killed": killed}


@cache
def gib_of_zeros() -> bytes:
    """zstd of 1 GiB of zeros (about 32 KB), compressed a MiB at a time."""
    import zstandard

    out = io.BytesIO()
    with zstandard.ZstdCompressor(level=3).stream_writer(out, size=1 << 30, closefd=False) as w:
        block = bytes(1 << 20)
        for _ in range(1 << 10):
            w.write(block)
    return out.getvalue()


def chunk_spans(data: bytes) -> list[tuple[int, int]]:
    """(start, end) of every whole chunk record of an MCAP file, walking its records."""
    spans, at = [], 8
    while at + 9 <= len(data) and data[at] not in (0x02, 0x0F):  # footer, data end
        (ln,) = struct.unpack_from("<Q", data, at + 1)
        if at + 9 + ln > len(data):
            break
        if data[at] == 0x06:
            spans.append((at, at + 9 + ln))
        at += 9 + ln
    return spans


def damage(data: bytes, kind: str, rng: random.Random) -> tuple[bytes, str]:
    """``data`` damaged one way, and how (for the failure message)."""
    buf = bytearray(data)
    if kind == "bomb":
        start, end = rng.choice(chunk_spans(data))
        declared = rng.choice((1 << 30, MAX_CHUNK_BYTES, rng.randrange(1 << 20)))
        bomb = gib_of_zeros()
        body = data[start + 9 : start + 25] + struct.pack("<QI", declared, 0)
        body += struct.pack("<I", 4) + b"zstd" + struct.pack("<Q", len(bomb)) + bomb
        chunk = struct.pack("<BQ", 0x06, len(body)) + body
        return data[:start] + chunk + data[end:], f"chunk at {start} a bomb declaring {declared}"
    if kind == "truncate":
        at = rng.randrange(len(buf))
        return bytes(buf[:at]), f"cut at {at}"
    if kind == "flip":
        bits = [rng.randrange(8 * len(buf)) for _ in range(rng.choice((1, 1, 2, 8)))]
        for bit in bits:
            buf[bit >> 3] ^= 1 << (bit & 7)
        return bytes(buf), f"bits {bits} flipped"
    at, size = rng.randrange(len(buf)), rng.choice((1, 8, 64, 512, 4096))
    buf[at : at + size] = bytes(len(buf[at : at + size]))
    return bytes(buf), f"{size} bytes zeroed at {at}"


class Hang(Exception):
    pass


@pytest.fixture
def time_limit() -> Iterator[Callable[[], None]]:
    """``arm()`` starts a TIME_LIMIT_S alarm that raises Hang; disarmed after each call."""

    def on_alarm(signum: int, frame: FrameType | None) -> None:
        raise Hang

    previous = signal.signal(signal.SIGALRM, on_alarm)

    def arm() -> None:
        signal.setitimer(signal.ITIMER_REAL, TIME_LIMIT_S)

    yield arm
    signal.setitimer(signal.ITIMER_REAL, 0)
    signal.signal(signal.SIGALRM, previous)


@pytest.mark.parametrize("reader", READERS, ids=lambda r: r.name)
@pytest.mark.parametrize("original", list(ORIGINALS))
def test_damaged_logs_give_a_clear_error_or_unaltered_records(
    tmp_path: Path,
    seed: int,
    reader: Reader,
    original: str,
    time_limit: Callable[[], None],
) -> None:
    source = tmp_path / f"{original}.mcap"
    ORIGINALS[original](source)
    data = source.read_bytes()
    whole, whole_meta, flagged = reader.read(source)
    assert flagged == (original == "killed")
    expected = Counter(whole)
    rng = random.Random(seed)
    outcomes: Counter[str] = Counter()
    target = tmp_path / "damaged.mcap"
    for kind in KINDS:
        for _ in range(BOMBS if kind == "bomb" else PER_KIND):
            damaged, how = damage(data, kind, rng)
            target.write_bytes(damaged)
            what = f"{reader.name} on {original} with {how}"
            time_limit()
            try:
                rows, meta, reported = reader.read(target)
            except reader.errors as exc:
                assert str(exc).strip(), what
                outcomes[f"{kind}: clear error"] += 1
                continue
            except Hang:
                pytest.fail(f"{what}: no answer within {TIME_LIMIT_S} s")
            except Exception as exc:
                pytest.fail(f"{what}: {type(exc).__name__}: {exc}")
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            got = Counter(rows)
            altered = got - expected
            assert not altered, f"{what}: altered records {list(altered)[:2]}"
            if reported:
                outcomes[f"{kind}: part, damage reported"] += 1
            else:
                assert got == expected, f"{what}: messages lost without a word"
                assert meta == whole_meta, f"{what}: metadata changed without a word"
                outcomes[f"{kind}: whole"] += 1
    print(f"{reader.name}, {original}: {dict(sorted(outcomes.items()))}")
    assert sum(outcomes.values()) == PER_KIND * (len(KINDS) - 1) + BOMBS
