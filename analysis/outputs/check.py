"""The one check of an output path, made before any work starts.

An output is refused (:class:`~analysis.errors.OutputPathError`, a usage error) when:

- its folder is missing or not writable, or it is a folder (for a file) or a file (for a
  folder), or a file that cannot be written;
- it is one of the command's inputs, by file identity (``st_dev``, ``st_ino``, symlinks
  followed): through a hard link or a symlink too; or, for an input folder, it is a file
  in that folder that the command would read as an input (``log summary DIR --out
  DIR/new.mcap``);
- it is a FIFO or a socket (a device is written through, see
  :func:`analysis.outputs.atomic_output`);
- another command is writing it (it holds :func:`analysis.outputs.writing`'s lock);
- it is another output of the same command (:func:`check_distinct`): by file identity
  for a file that exists, by path (symlinks followed) for one that does not yet.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from analysis.errors import OutputPathError
from analysis.outputs.lock import writer_of

#: The figure formats matplotlib writes here, by suffix.
FIGURE_FORMATS: Final = (".png", ".pdf", ".svg")


@dataclass(frozen=True)
class InputFolder:
    """A folder a command reads its inputs from: every file under it (recursively) whose
    name ends in ``suffix``, names starting with a dot excepted."""

    path: Path
    suffix: str

    def reads(self, path: Path) -> bool:
        """Whether ``path`` (existing or not) would be read as one of its inputs."""
        name = path.name
        if name.startswith(".") or not name.lower().endswith(self.suffix.lower()):
            return False
        return path.resolve().is_relative_to(self.path.resolve())

    def files(self) -> list[Path]:
        return [p for p in self.path.rglob(f"*{self.suffix}") if not p.name.startswith(".")]


Input = str | Path | InputFolder


def _identity(path: str | Path) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino


def _refuse_an_input(p: Path, inputs: Iterable[Input]) -> None:
    """OutputPathError if ``p`` is one of ``inputs`` or would be read as one."""
    mine = _identity(p)
    for given in inputs:
        if isinstance(given, InputFolder):
            if given.reads(p):
                raise OutputPathError(
                    f"cannot write {p}: it is in {given.path}, whose *{given.suffix} files"
                    " are this command's input"
                )
            candidates: list[Path] = given.files() if mine is not None else []
        else:
            candidates = [Path(given)]
        for c in candidates:
            if mine is not None and _identity(c) == mine:
                named = os.path.abspath(c) == os.path.abspath(p)
                same = "" if named else f" (the same file as {c})"
                raise OutputPathError(f"cannot write {p}: it is an input of this command{same}")


def check_writable(path: str | Path, *, inputs: Iterable[Input] = ()) -> Path:
    """``path`` as a Path, refused (OutputPathError) when its folder is missing or not
    writable, when it is a folder, a FIFO, a socket or a file that cannot be written,
    when it is one of ``inputs`` (or would be read as one), or when another command is
    writing it."""
    p = Path(path)
    folder = p.resolve().parent
    if not folder.is_dir():
        raise OutputPathError(f"cannot write {p}: no folder {p.parent}")
    if p.is_dir():
        raise OutputPathError(f"cannot write {p}: is a folder")
    _refuse_an_input(p, inputs)
    try:
        mode = os.stat(p).st_mode
    except OSError:
        mode = None
    if mode is not None and (stat.S_ISFIFO(mode) or stat.S_ISSOCK(mode)):
        kind = "a FIFO" if stat.S_ISFIFO(mode) else "a socket"
        raise OutputPathError(f"cannot write {p}: it is {kind}, not a file or a device")
    if mode is not None and not os.access(p, os.W_OK):
        raise OutputPathError(f"cannot write {p}: permission denied")
    if mode is None and not os.access(folder, os.W_OK):
        raise OutputPathError(f"cannot write {p}: permission denied on {p.parent}")
    if mode is not None and stat.S_ISREG(mode):
        holder = writer_of(p)
        if holder is not None:
            raise OutputPathError(f"cannot write {p}: {holder} is writing it")
    return p


def check_figure(path: str | Path, *, inputs: Iterable[Input] = ()) -> Path:
    """:func:`check_writable`, and refuse (OutputPathError) a figure that is not PNG, PDF
    or SVG."""
    p = check_writable(path, inputs=inputs)
    if p.suffix.lower() not in FIGURE_FORMATS:
        raise OutputPathError(f"cannot write figure {p}: use one of {', '.join(FIGURE_FORMATS)}")
    return p


def check_writable_folder(
    path: str | Path, *, inputs: Iterable[Input] = (), suffix: str | None = None
) -> Path:
    """``path`` as a Path, for a folder that a command fills (and creates if missing):
    refused (OutputPathError) when it is a file, or when it does not exist and its
    parent folder is missing or not writable; and, with ``suffix`` (of the files it
    writes), when a file in it with that suffix is one of ``inputs``."""
    p = Path(path)
    if p.is_dir():
        if not os.access(p, os.W_OK):
            raise OutputPathError(f"cannot write into {p}: permission denied")
        if suffix is not None:
            for existing in p.glob(f"*{suffix}"):
                _refuse_an_input(existing, inputs)
        return p
    if p.exists():
        raise OutputPathError(f"cannot write into {p}: it is a file, not a folder")
    check_writable(p)
    return p


def check_distinct(outputs: Iterable[tuple[str, str | Path | None]]) -> None:
    """Refuse (OutputPathError) two of a command's outputs that are the same file.

    ``outputs``: (the option that names it, the path; None: not given). Files that exist
    are compared by identity (a hard link or a symlink to the other is the same file);
    those that do not yet by path, symlinks in it followed."""
    seen: list[tuple[str, Path, object]] = []
    for option, given in outputs:
        if given is None:
            continue
        p = Path(given)
        key: object = _identity(p) or os.path.realpath(p)
        for other_option, other, other_key in seen:
            if key == other_key:
                named = os.path.abspath(other) == os.path.abspath(p)
                also = "" if named else f" {other}"
                raise OutputPathError(
                    f"cannot write {p} as {option}: it is also the {other_option} output{also}"
                )
        seen.append((option, p, key))
