"""The writer's lock (analysis.outputs.writing) and the stream reader
(analysis.inputs.read_whole), in-process: flock locks belong to an open file, so a
second open in this process stands for a second writer."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from analysis.errors import InputPathError, OutputPathError
from analysis.inputs import read_whole
from analysis.outputs import check_writable, writer_of, writing


def test_a_second_writer_is_refused_naming_the_first(tmp_path: Path) -> None:
    path = tmp_path / "rec.mcap"
    with writing(path):
        path.write_bytes(b"the first's")
        holder = writer_of(path)
        assert holder is not None and holder.startswith(f"pid {os.getpid()} (")
        with (
            pytest.raises(OutputPathError, match=f"pid {os.getpid()} .* is writing it"),
            writing(path),
        ):
            pass
        with pytest.raises(OutputPathError, match="is writing it"):
            check_writable(path)
        assert path.read_bytes() == b"the first's"
    assert writer_of(path) is None
    check_writable(path)  # free again


def test_a_lock_that_wrote_nothing_leaves_no_file_and_a_device_is_not_locked(
    tmp_path: Path,
) -> None:
    path = tmp_path / "never.mcap"
    with writing(path):
        assert path.exists()
    assert not path.exists()
    with writing("/dev/null"), writing("/dev/null"):
        pass


def test_a_stream_is_read_whole_and_a_silent_one_given_up(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(InputPathError, match=r"nothing written within 0\.05 s"):
        read_whole(fifo, limit_bytes=100, wait_s=0.05)
    data = bytes(range(256)) * 1000

    def write() -> None:
        with open(fifo, "wb") as f:
            f.write(data)

    writer = threading.Thread(target=write)
    writer.start()
    assert read_whole(fifo, limit_bytes=1 << 20) == data
    writer.join()
    with pytest.raises(InputPathError, match="more than 1,000 bytes"):
        read_whole("/dev/zero", limit_bytes=1000)
