"""MAVLink 2 signing keys: a 32-byte secret shared by the robot and the ground station.

A key file holds the 32 bytes either raw or as 64 hexadecimal characters (surrounding
whitespace allowed). :func:`write_key` writes the hex form, readable only by its owner;
:func:`load_key` refuses a key that others could read or change, as ssh refuses such a
private key: a secret others can read is no longer one.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import stat
import string
import tempfile
from typing import Final

from protocol.errors import KeyFileError

KEY_BYTES: Final = 32
#: Group and other permission bits: any of them makes a key file refused.
_OTHERS: Final = stat.S_IRWXG | stat.S_IRWXO
_HEX: Final = frozenset(string.hexdigits.encode())


def load_key(path: str | os.PathLike[str]) -> bytes:
    """Read a 32-byte signing key from ``path``; raise KeyFileError saying what is wrong."""
    where = os.fspath(path)
    try:
        # Opened without waiting: a FIFO with no writer must not hang the command.
        fd = os.open(where, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
        with open(fd, "rb") as f:
            mode = os.fstat(f.fileno()).st_mode  # of the file read, not of a later one
            if stat.S_ISDIR(mode):
                raise IsADirectoryError
            if not stat.S_ISREG(mode):
                raise KeyFileError(f"signing key file {where}: not a regular file")
            os.set_blocking(fd, True)
            data = f.read()
    except FileNotFoundError:
        raise KeyFileError(f"signing key file {where}: no such file") from None
    except IsADirectoryError:
        raise KeyFileError(f"signing key file {where}: is a directory") from None
    except PermissionError:
        raise KeyFileError(f"signing key file {where}: permission denied") from None
    except OSError as exc:
        raise KeyFileError(f"signing key file {where}: cannot read it ({exc.strerror})") from None
    text = data.strip()
    if len(data) == KEY_BYTES:
        key = data
    elif len(text) == 2 * KEY_BYTES and all(c in _HEX for c in text):
        key = bytes.fromhex(text.decode("ascii"))
    else:
        raise _size_error(where, data, text)
    if mode & _OTHERS:
        raise KeyFileError(
            f"signing key file {where}: permissions {stat.S_IMODE(mode):04o} are too open:"
            f" a signing key must be accessible by its owner only (chmod 600 {where})"
        )
    return key


def _size_error(where: str, data: bytes, text: bytes) -> KeyFileError:
    return KeyFileError(
        f"signing key file {where}: expected {KEY_BYTES} raw bytes or {2 * KEY_BYTES} hex"
        f" characters, found {len(data)} bytes"
        + (" that are not hex" if len(text) == 2 * KEY_BYTES else "")
    )


def write_key(path: str | os.PathLike[str]) -> None:
    """Write a new random key to ``path`` (hex, mode 0600); never overwrite a file.

    Whole or not at all: the key is written beside ``path`` under a hidden name, then
    linked to ``path`` (which refuses an existing file atomically), so that a failed
    write (a full disk) leaves no empty key behind to make a retry say "already exists".
    """
    where = os.fspath(path)
    if os.path.lexists(where):
        raise KeyFileError(f"signing key file {where}: already exists, not overwritten")
    key = secrets.token_bytes(KEY_BYTES)
    folder = os.path.dirname(os.path.abspath(where))
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(where)}.", dir=folder)
    except OSError as exc:
        raise KeyFileError(f"signing key file {where}: cannot create it ({exc.strerror})") from None
    try:
        os.fchmod(fd, 0o600)  # exactly 0600, whatever the umask
        with os.fdopen(fd, "w") as out:
            out.write(key.hex() + "\n")
            out.flush()
            os.fsync(out.fileno())
        _link_new(tmp, where)
    except FileExistsError:
        raise KeyFileError(f"signing key file {where}: already exists, not overwritten") from None
    except OSError as exc:  # a full disk: the key's name, not the hidden file's
        raise OSError(exc.errno, exc.strerror, where) from None
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def _link_new(tmp: str, where: str) -> None:
    """``tmp`` under the new name ``where``; FileExistsError if ``where`` exists."""
    try:
        os.link(tmp, where)
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EMLINK):
            raise
        # A file system without hard links: a rename, refusing what exists just before.
        if os.path.lexists(where):
            raise FileExistsError(errno.EEXIST, "File exists", where) from None
        os.rename(tmp, where)
