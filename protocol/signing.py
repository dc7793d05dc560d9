"""MAVLink 2 signing keys: a 32-byte secret shared by the robot and the ground station.

A key file holds the 32 bytes either raw or as 64 hexadecimal characters (surrounding
whitespace allowed). :func:`write_key` writes the hex form, readable only by its owner.
"""

from __future__ import annotations

import os
import secrets
import string
from pathlib import Path
from typing import Final

from protocol.errors import KeyFileError

KEY_BYTES: Final = 32
_HEX: Final = frozenset(string.hexdigits.encode())


def load_key(path: str | os.PathLike[str]) -> bytes:
    """Read a 32-byte signing key from ``path``; raise KeyFileError saying what is wrong."""
    where = os.fspath(path)
    try:
        data = Path(where).read_bytes()
    except FileNotFoundError:
        raise KeyFileError(f"signing key file {where}: no such file") from None
    except IsADirectoryError:
        raise KeyFileError(f"signing key file {where}: is a directory") from None
    except PermissionError:
        raise KeyFileError(f"signing key file {where}: permission denied") from None
    except OSError as exc:
        raise KeyFileError(f"signing key file {where}: cannot read it ({exc.strerror})") from None
    if len(data) == KEY_BYTES:
        return data
    text = data.strip()
    if len(text) == 2 * KEY_BYTES and all(c in _HEX for c in text):
        return bytes.fromhex(text.decode("ascii"))
    raise KeyFileError(
        f"signing key file {where}: expected {KEY_BYTES} raw bytes or {2 * KEY_BYTES} hex"
        f" characters, found {len(data)} bytes"
        + (" that are not hex" if len(text) == 2 * KEY_BYTES else "")
    )


def write_key(path: str | os.PathLike[str]) -> None:
    """Write a new random key to ``path`` (hex, mode 0600); never overwrite a file."""
    where = os.fspath(path)
    key = secrets.token_bytes(KEY_BYTES)
    try:
        # O_EXCL: refuse an existing file atomically; the mode applies at creation.
        fd = os.open(where, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise KeyFileError(f"signing key file {where}: already exists, not overwritten") from None
    except OSError as exc:
        raise KeyFileError(f"signing key file {where}: cannot create it ({exc.strerror})") from None
    os.fchmod(fd, 0o600)  # exactly 0600, whatever the umask
    with os.fdopen(fd, "w") as out:
        out.write(key.hex() + "\n")
