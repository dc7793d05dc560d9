"""Opening a Rerun recording stream for a ``--rerun`` mode, and closing it in bounded time.

- ``spawn``: starts the viewer (rerun's own ``spawn``, detached, so it outlives the
  command) and streams to it. Without a display (no DISPLAY or WAYLAND_DISPLAY on Linux)
  it saves to the command's fallback file instead and says so in :attr:`Sink.note`.
- ``connect``: checks that something answers at the viewer's address (rerun-sdk would
  otherwise wait 5 s and then buffer for a viewer that is not there), then streams to it.
- ``save``: writes an .rrd file with the default blueprint in it.
- ``serve``: starts rerun's own server on loopback (``rerun --serve-web --bind
  127.0.0.1``: the SDK's ``serve_web_viewer`` binds every interface) with a gRPC proxy on
  a free port and the web viewer on the mode's port, and streams to the proxy; the proxy
  keeps at most :data:`SERVER_MEMORY_LIMIT` for late viewers.

Closing (:meth:`Sink.close`) flushes within a timeout. Data a viewer never took is given
up: rerun-sdk would wait 5 s for it when the stream is dropped and again at exit, so the
stream is left to a daemon thread and rerun's exit hook, which would wait on it, is removed.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import IO, Any, Final
from urllib.parse import quote

import rerun as rr
import rerun.blueprint as rrb

from groundstation.rerun.errors import RerunError, RerunUsageError, ViewerNotAnswering
from groundstation.rerun.mapping import Batch
from groundstation.rerun.mode import (
    DEFAULT_VIEWER_PORT,
    RerunMode,
    SinkKind,
    has_display,
    viewer_address,
)

APPLICATION_ID: Final = "balancebot"
SERVER_MEMORY_LIMIT: Final = "1GiB"
#: How long a reachability check or the server's start-up may take (s).
CONNECT_TIMEOUT_S: Final = 1.0
SERVER_START_S: Final = 15.0
_STOP_WAIT_S: Final = 3.0


def viewer_executable() -> str | None:
    """The native ``rerun`` viewer binary of the installed rerun-sdk, else one on PATH.

    The ``rerun`` in a virtual environment's bin is a Python wrapper that starts the
    native binary as a child; starting the binary itself leaves one process to stop.
    """
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        native = Path(spec.origin).parent / ("rerun.exe" if os.name == "nt" else "rerun")
        if native.is_file():
            return str(native)
    return shutil.which("rerun")


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port nothing listens on right now (the system's pick)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def check_viewer(url: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Raise ViewerNotAnswering unless something accepts connections at the URL's address."""
    host, port = viewer_address(url)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        why = exc.strerror or str(exc) or type(exc).__name__
        raise ViewerNotAnswering(
            f"no Rerun viewer answers at {url} ({why}): start one with `rerun`,"
            " or use --rerun spawn or --rerun save=FILE.rrd"
        ) from None


def bounded(fn: Callable[[], object], timeout_s: float, name: str) -> bool:
    """Run ``fn`` on a daemon thread; whether it returned, without raising, in time."""
    outcome: list[bool] = []

    def run() -> None:
        try:
            fn()
            outcome.append(True)
        except Exception:
            outcome.append(False)

    thread = threading.Thread(target=run, name=name, daemon=True)
    thread.start()
    thread.join(timeout_s)
    return bool(outcome and outcome[0])


class Sink:
    """A recording stream connected to where a mode sends it.

    ``where`` says where the data goes (a file, a viewer URL, the web viewer's URL to
    open); ``note`` is set when the mode could not be followed as given (spawn without a
    display). Use :meth:`log_static` and :meth:`send`, then :meth:`close`.
    """

    def __init__(
        self,
        rec: rr.RecordingStream,
        kind: SinkKind,
        where: str,
        *,
        note: str | None = None,
        path: Path | None = None,
        server: _Server | None = None,
    ):
        self.rec = rec
        self.kind = kind
        self.where = where
        self.note = note
        #: The .rrd file written, for save (and spawn without a display).
        self.path = path
        self._server = server
        self._closed = False
        #: Whether everything sent reached the sink (known once closed).
        self.delivered: bool | None = None

    def log_static(self, parts: Iterable[tuple[str, Any]]) -> None:
        for path, archetype in parts:
            self.rec.log(path, archetype, static=True)

    def send(self, batches: Iterable[Batch]) -> int:
        """Send each batch with one ``send_columns`` call; the rows sent."""
        rows = 0
        for b in batches:
            self.rec.send_columns(b.entity, indexes=b.indexes, columns=b.columns)
            rows += b.rows
        return rows

    def close(self, timeout_s: float = 2.0) -> bool:
        """Flush within ``timeout_s`` (s) and close; whether everything was delivered.

        Bounded whatever the viewer does: a flush that does not finish in ``timeout_s``
        gives up on what was not taken, disconnecting takes at most a few seconds more,
        and a served viewer's process is stopped (SIGTERM, then SIGKILL).
        """
        if self._closed:
            return bool(self.delivered)
        self._closed = True
        rec = self.rec
        flushed = bounded(lambda: rec.flush(timeout_sec=timeout_s), timeout_s + 1.0, "rerun-flush")
        if flushed:
            closed = bounded(rec.disconnect, _STOP_WAIT_S, "rerun-disconnect")
        else:  # undeliverable: rerun would wait 5 s to give it up; let a daemon thread wait
            threading.Thread(target=rec.disconnect, name="rerun-abandon", daemon=True).start()
            closed = False
        if not closed:
            # rerun's exit hook flushes every stream and would wait for this one again.
            rr.unregister_shutdown()
        if self._server is not None:
            self._server.stop()
        self.delivered = flushed
        return flushed


class _Server:
    """rerun's own gRPC proxy and web viewer, as a child process bound to loopback."""

    def __init__(self, web_port: int, grpc_port: int):
        exe = viewer_executable()
        if exe is None:
            raise RerunError(
                "cannot serve: no rerun viewer executable found (is rerun-sdk installed?)"
            )
        self.web_port = web_port
        self.grpc_port = grpc_port
        self._log: IO[bytes] = tempfile.TemporaryFile()  # noqa: SIM115 - closed in stop()
        env = dict(os.environ)
        env["RERUN_APP_ONLY"] = "true"  # as rerun's own spawn: no analytics prompt
        env["RUST_LOG"] = "warn"  # its reason, should it fail to start
        self.process = subprocess.Popen(
            [
                exe,
                "--serve-web",
                "--bind",
                "127.0.0.1",
                "--port",
                str(grpc_port),
                "--web-viewer-port",
                str(web_port),
                "--server-memory-limit",
                SERVER_MEMORY_LIMIT,
            ],
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=self._log,
            env=env,
            start_new_session=True,  # one process group to stop
        )

    @property
    def grpc_url(self) -> str:
        return f"rerun+http://127.0.0.1:{self.grpc_port}/proxy"

    @property
    def web_url(self) -> str:
        return f"http://127.0.0.1:{self.web_port}/?url={quote(self.grpc_url, safe='')}"

    def wait_ready(self, timeout_s: float = SERVER_START_S) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                self.stop()
                raise ViewerNotAnswering(
                    f"cannot serve the web viewer on port {self.web_port}: {self._why()}"
                )
            if _listening(self.grpc_port) and _listening(self.web_port):
                return
            time.sleep(0.05)
        self.stop()
        raise ViewerNotAnswering(f"the Rerun server did not start within {timeout_s:g} s")

    def _why(self) -> str:
        self._log.seek(0)
        lines = [ln.strip() for ln in self._log.read().decode(errors="replace").splitlines()]
        lines = [ln for ln in lines if ln]
        return lines[-1][-200:] if lines else f"exit status {self.process.returncode}"

    def stop(self) -> None:
        if self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(_STOP_WAIT_S)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(_STOP_WAIT_S)
        self._log.close()


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


def open_sink(
    mode: RerunMode,
    *,
    blueprint: rrb.Blueprint,
    fallback: Path,
    recording_name: str,
    env: Mapping[str, str] | None = None,
    check: bool = True,
    spawn_port: int = DEFAULT_VIEWER_PORT,
) -> Sink:
    """A recording stream sending to ``mode``, with ``blueprint`` as its default layout.

    ``fallback`` is where ``spawn`` saves without a display. ``check=False`` skips the
    reachability check of ``connect`` (the stream then buffers for a viewer to come).
    Raises a RerunError (one line, with the exit status it means) when the mode cannot be
    followed: ViewerNotAnswering, RerunUsageError (a file it cannot write), RerunError.
    """
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
    rec.send_recording_name(recording_name)
    kind = mode.kind
    if kind is SinkKind.SPAWN and not has_display(env):
        if not fallback.resolve().parent.is_dir():
            raise RerunUsageError(
                f"no display to spawn a viewer, and no folder {fallback.parent} to save in"
            )
        rec.save(fallback, default_blueprint=blueprint)
        return Sink(
            rec,
            SinkKind.SAVE,
            str(fallback),
            note=f"no display for a viewer: saving to {fallback} instead"
            f" (open it with `rerun {fallback}`)",
            path=fallback,
        )
    if kind is SinkKind.SPAWN:
        exe = viewer_executable()
        try:
            rr.spawn(
                port=spawn_port,
                connect=True,
                hide_welcome_screen=True,
                executable_path=exe,
                default_blueprint=blueprint,
                recording=rec,
            )
        except Exception as exc:  # the native side reports failures as RuntimeError
            raise RerunError(f"cannot start the Rerun viewer: {exc}") from None
        return Sink(rec, kind, f"rerun+http://127.0.0.1:{spawn_port}/proxy")
    if kind is SinkKind.SAVE:
        assert mode.path is not None
        try:
            rec.save(mode.path, default_blueprint=blueprint)
        except Exception as exc:
            raise RerunUsageError(f"cannot write {mode.path}: {exc}") from None
        return Sink(rec, kind, str(mode.path), path=mode.path)
    if kind is SinkKind.CONNECT:
        if check:
            check_viewer(mode.url)
        rec.connect_grpc(mode.url, default_blueprint=blueprint)
        return Sink(rec, kind, mode.url)
    web_port = mode.web_port or free_port()
    if _listening(web_port):
        raise ViewerNotAnswering(
            f"cannot serve the web viewer on port {web_port}: it is in use (try serve=0)"
        )
    server = _Server(web_port, free_port())
    server.wait_ready()
    rec.connect_grpc(server.grpc_url, default_blueprint=blueprint)
    return Sink(rec, kind, server.web_url, server=server)
