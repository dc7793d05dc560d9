"""Writing outputs: the one check of an output path, the lock of a file being written,
and writing so that a failure leaves nothing half-written behind.

- :func:`check_writable` (:func:`check_figure`, :func:`check_writable_folder`) is the
  check every command that writes makes before it starts any work (the ground station's
  CLI calls it through ``groundstation.cli.paths``). It refuses an output whose folder
  is missing or not writable, one that is one of the command's inputs (by file identity:
  the same file through a symlink or a hard link too, or a file in an input folder that
  would be read as an input), a FIFO or a socket, and a file another command is writing
  (it holds :func:`writing`'s lock; the refusal says which process); and
  :func:`check_distinct` two outputs of one command that are the same file. Their
  :class:`~analysis.errors.OutputPathError` is a usage error (exit status 2).
- :func:`writing` is the lock a command holds on the file it streams to (a recording,
  an on-board log) while it writes, so that a second writer is refused, not mixed in.
- :func:`atomic_output` writes a file whole or not at all (beside it, then renamed); a
  device (``/dev/null``, ``/dev/full``) is written through as it is, never replaced.
"""

from analysis.outputs.atomic import atomic_output
from analysis.outputs.check import (
    FIGURE_FORMATS,
    InputFolder,
    check_distinct,
    check_figure,
    check_writable,
    check_writable_folder,
)
from analysis.outputs.lock import writer_of, writing

__all__ = [
    "FIGURE_FORMATS",
    "InputFolder",
    "atomic_output",
    "check_distinct",
    "check_figure",
    "check_writable",
    "check_writable_folder",
    "writer_of",
    "writing",
]
