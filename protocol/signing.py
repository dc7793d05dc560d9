"""MAVLink 2 signing keys: a 32-byte secret shared by the robot and the ground station.

A key file holds the 32 bytes either raw or as 64 hexadecimal characters (surrounding
whitespace allowed). :func:`write_key` writes the hex form, readable only by its owner;
:func:`load_key` refuses a key that others could read or change, as ssh refuses such a
private key: a secret others can read is no longer one.
"""

from __future__ import annotations

import os
import secrets
import stat
import string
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
        with open(where, "rb") as f:
            mode = os.fstat(f.fileno()).st_mode  # of the file read, not of a later one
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
