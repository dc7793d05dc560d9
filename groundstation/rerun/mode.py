"""The ``--rerun MODE`` value: where a command sends its Rerun stream.

    spawn            start the Rerun viewer and stream to it (no display: save instead)
    connect[=URL]    stream to a running viewer (default rerun+http://127.0.0.1:9876/proxy,
                     as rerun's own); URL may also be HOST:PORT or PORT
    save=FILE.rrd    write a recording file, with the default blueprint in it
    serve[=PORT]     host a web viewer on loopback (port 9090 unless given; 0: any free)

:func:`parse_rerun_mode` turns the text into a :class:`RerunMode` or raises
RerunUsageError with one line saying what is wrong; :data:`RerunOption` is the Typer
option every command that streams to Rerun declares.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Final
from urllib.parse import urlsplit

import typer

from groundstation.rerun.errors import RerunUsageError

#: Where rerun's own SDK and viewer meet by default.
DEFAULT_VIEWER_PORT: Final = 9876
DEFAULT_VIEWER_URL: Final = f"rerun+http://127.0.0.1:{DEFAULT_VIEWER_PORT}/proxy"
#: rerun's default web viewer port (``rerun --serve-web``).
DEFAULT_WEB_PORT: Final = 9090
URL_SCHEMES: Final = ("rerun", "rerun+http", "rerun+https")
MODES_HELP: Final = "spawn, connect[=URL], save=FILE.rrd or serve[=PORT]"


class SinkKind(StrEnum):
    SPAWN = "spawn"
    CONNECT = "connect"
    SAVE = "save"
    SERVE = "serve"


@dataclass(frozen=True)
class RerunMode:
    """A parsed ``--rerun`` value.

    ``url`` is the viewer of ``connect``; ``path`` the file of ``save``; ``web_port`` the
    HTTP port of ``serve`` (0: the system picks one).
    """

    kind: SinkKind
    url: str = DEFAULT_VIEWER_URL
    path: Path | None = None
    web_port: int = DEFAULT_WEB_PORT

    def __str__(self) -> str:
        if self.kind is SinkKind.CONNECT:
            return f"connect={self.url}"
        if self.kind is SinkKind.SAVE:
            return f"save={self.path}"
        if self.kind is SinkKind.SERVE:
            return f"serve={self.web_port}"
        return self.kind.value

    def file(self, fallback: Path, env: Mapping[str, str] | None = None) -> Path | None:
        """The .rrd file this mode writes: save's, or ``fallback`` for spawn without a
        display; None when it writes no file. A command checks it as any output of its
        own, before any work."""
        if self.kind is SinkKind.SAVE:
            return self.path
        if self.kind is SinkKind.SPAWN and not has_display(env):
            return fallback
        return None


def has_display(env: Mapping[str, str] | None = None) -> bool:
    """Whether a native viewer window can open (always on macOS and Windows)."""
    env = os.environ if env is None else env
    if not sys.platform.startswith("linux"):
        return True
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


SPAWN: Final = RerunMode(SinkKind.SPAWN)


def parse_rerun_mode(text: str) -> RerunMode:
    """The mode ``text`` names. Raises RerunUsageError (one line, naming the valid forms)."""
    if isinstance(text, RerunMode):  # Typer passes defaults through the parser too
        return text
    word, has_value, value = text.strip().partition("=")
    try:
        kind = SinkKind(word.lower())
    except ValueError:
        raise RerunUsageError(f"unknown Rerun mode {text!r}: use {MODES_HELP}") from None
    if kind is SinkKind.SPAWN:
        if has_value:
            raise RerunUsageError(f"spawn takes no value (got {text!r})")
        return SPAWN
    if kind is SinkKind.CONNECT:
        return RerunMode(kind, url=viewer_url(value) if has_value else DEFAULT_VIEWER_URL)
    if kind is SinkKind.SAVE:
        return RerunMode(kind, path=_rrd_path(value if has_value else ""))
    return RerunMode(kind, web_port=_port(value, "serve") if has_value else DEFAULT_WEB_PORT)


def viewer_url(text: str) -> str:
    """A viewer's gRPC URL from ``rerun+http://HOST:PORT/proxy``, ``HOST:PORT`` or ``PORT``."""
    text = text.strip()
    if not text:
        raise RerunUsageError(f"connect= needs a viewer URL, such as {DEFAULT_VIEWER_URL}")
    if text.isdigit():
        return f"rerun+http://127.0.0.1:{_port(text, 'connect', low=1)}/proxy"
    if "://" not in text:
        host, sep, port = text.rpartition(":")
        if not sep or not host:
            raise RerunUsageError(
                f"bad viewer address {text!r}: use HOST:PORT or {DEFAULT_VIEWER_URL}"
            )
        return f"rerun+http://{host}:{_port(port, 'connect', low=1)}/proxy"
    parts = urlsplit(text)
    if parts.scheme not in URL_SCHEMES:
        raise RerunUsageError(
            f"bad viewer URL {text!r}: the scheme must be one of"
            f" {', '.join(s + '://' for s in URL_SCHEMES)}"
        )
    try:
        url_port = parts.port
    except ValueError:
        raise RerunUsageError(
            f"bad viewer URL {text!r}: the port is not a number in 1..65535"
        ) from None
    if not parts.hostname or url_port == 0:
        raise RerunUsageError(f"bad viewer URL {text!r}: it needs a host and a port")
    if parts.path != "/proxy":
        raise RerunUsageError(f"bad viewer URL {text!r}: its path must be /proxy, as rerun's are")
    return text


def viewer_address(url: str) -> tuple[str, int]:
    """The (host, port) a viewer URL reaches, for a reachability check."""
    parts = urlsplit(url)
    default = 443 if parts.scheme == "rerun+https" else DEFAULT_VIEWER_PORT
    return parts.hostname or "127.0.0.1", parts.port or default


def _port(text: str, mode: str, low: int = 0) -> int:
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not low <= port <= 65535:
        raise RerunUsageError(f"{mode}: port must be a number in {low}..65535 (got {text!r})")
    return port


def _rrd_path(text: str) -> Path:
    if not text.strip():
        raise RerunUsageError("save needs a file: save=FILE.rrd")
    path = Path(text).expanduser()
    if path.suffix.lower() != ".rrd":
        raise RerunUsageError(f"save={text}: a Rerun recording is a .rrd file")
    from analysis.errors import OutputPathError
    from analysis.outputs import check_writable

    try:
        return check_writable(path)
    except OutputPathError as exc:
        raise RerunUsageError(str(exc)) from None


def _typer_parse(text: str) -> RerunMode:
    try:
        return parse_rerun_mode(text)
    except RerunUsageError as exc:
        raise typer.BadParameter(str(exc)) from None


RerunOption = Annotated[
    RerunMode,
    typer.Option(
        "--rerun",
        metavar="MODE",
        parser=_typer_parse,
        help=f"Stream to Rerun: {MODES_HELP}. Without a display, spawn saves a .rrd instead.",
    ),
]
"""The option of every command that streams to Rerun: ``rerun: RerunOption = SPAWN``."""

OptionalRerunOption = Annotated[
    RerunMode | None,
    typer.Option(
        "--rerun",
        metavar="MODE",
        parser=_typer_parse,
        help=f"Also stream to Rerun: {MODES_HELP}. Without a display, spawn saves a .rrd"
        " instead. A viewer that is slow or gone costs the rest nothing: what it cannot take"
        " is dropped and counted.",
    ),
]
"""The same option for commands that stream to Rerun only when asked (``= None``)."""
