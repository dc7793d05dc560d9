"""``make look``: the Rerun viewer on a recorded session, as a person would see it.

1. A real run: the real-time robot on loopback UDP, driven by a ground-station
   Connection (balance, turn left 30 deg, go to 1 m, a push), its telemetry recorded to MCAP
   with receive times, as the ground station records.
2. ``log view`` of that recording into an .rrd (the project's blueprint in it).
3. The native viewer, headless on the Vulkan software driver (lavapipe): the recording
   opened, the time cursor put where the robot leans most, a screenshot saved to
   ``docs/rerun.png``.
4. Checks: every view of the blueprint is present by name in the viewer's state, none
   reports an error, and each visible view's own screenshot is not blank.

Everything runs under a private home folder, removed at the end (rerun writes its
analytics settings there).
Exit status 0 when every check passes; each failure is one line on stderr.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "out" / "look"
SCREENSHOT = ROOT / "docs" / "rerun.png"


def private_home() -> Path:
    home = Path(tempfile.mkdtemp(prefix="balancebot-look-home-"))
    for var, sub in (
        ("HOME", ""),
        ("XDG_CONFIG_HOME", ".config"),
        ("XDG_DATA_HOME", ".local/share"),
        ("XDG_CACHE_HOME", ".cache"),
        ("XDG_STATE_HOME", ".local/state"),
        ("XDG_RUNTIME_DIR", "run"),
    ):
        (home / sub).mkdir(parents=True, exist_ok=True)
        os.environ[var] = str(home / sub)
    (home / "run").chmod(0o700)
    return home


def record_session(path: Path) -> None:
    """A real run of the real-time robot, recorded from the ground station's side."""
    from protocol import messages as m
    from protocol.client import Connection
    from protocol.log import LogWriter
    from sim_robot.realtime import running_robot

    with running_robot(seed=1) as (_server, url), Connection(url) as gcs:
        sub = gcs.subscribe()
        gcs.wait_heartbeat(10)
        params = gcs.param_list()
        with LogWriter(path, source="make look", clock="unix", params=params) as rec:

            def record_for(seconds: float) -> None:
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    for item in sub.drain():
                        raw = bytes(item.msg.get_msgbuf())
                        rec.write(item.msg, int(item.time * 1e9), raw=raw, peer=str(item.peer))
                    time.sleep(0.05)

            record_for(0.5)
            for command, params_, seconds in (
                (m.Cmd.BALANCE, (), 2.5),
                (m.Cmd.TURN, (30.0, 45.0), 1.5),
                (m.Cmd.GOTO, (1.0, 0.5), 4.5),
                (m.Cmd.PUSH, (60.0, 0.1), 2.5),
            ):
                outcome = gcs.command(command, *params_)
                print(f"   {outcome.describe()}")
                record_for(seconds)


def view_log(log: Path, rrd: Path) -> float:
    """``log view`` of the recording into ``rrd``; the robot time (s) of the largest lean."""
    from groundstation.rerun.mode import RerunMode, SinkKind
    from groundstation.rerun.offline import load_log, send_log, view_blueprint
    from groundstation.rerun.sink import open_sink

    view = load_log(log)
    sink = open_sink(
        RerunMode(SinkKind.SAVE, path=rrd),
        blueprint=view_blueprint(view),
        fallback=rrd,
        recording_name=log.name,
    )
    send_log(sink, view)
    if not sink.close(30.0):
        raise SystemExit(f"look: {rrd} was not written completely")
    state = view.tables["BALANCE_STATE"]
    assert state.robot_ns is not None
    t = state.robot_ns / 1e9
    after_start = t > t[0] + 4.0  # past the start-up hold and the stand-up
    lean = np.where(after_start, np.abs(state.columns["pitch"]), -1.0)
    return float(t[int(np.argmax(lean))])


def saturated_share(png: Path) -> float:
    """The share of a screenshot's pixels in a saturated colour (series, robot, lanes)."""
    import matplotlib.image as mpimg

    rgb = mpimg.imread(str(png))[..., :3]
    chroma = rgb.max(axis=2) - rgb.min(axis=2)
    return float((chroma > 0.25).mean())


def inked_share(png: Path) -> float:
    """The share of a screenshot's pixels brighter than the dark background (text)."""
    import matplotlib.image as mpimg

    rgb = mpimg.imread(str(png))[..., :3]
    return float((rgb.max(axis=2) > 0.45).mean())


def look(rrd: Path, at_s: float, shots: Path) -> list[str]:
    """Screenshot the recording in a headless viewer; the failed checks."""
    from rerun.experimental import ViewerClient

    from groundstation.rerun import blueprint as bp
    from groundstation.rerun.sink import free_port, viewer_executable
    from groundstation.rerun.timebase import ROBOT_TIME

    os.environ["WGPU_BACKEND"] = "vulkan"  # lavapipe; the GL backend fails headless
    failures: list[str] = []
    viewer = ViewerClient.spawn(
        headless=True,
        port=free_port(),
        hide_welcome_screen=True,
        executable_path=viewer_executable(),
    )
    try:
        viewer.open(str(rrd))
        deadline = time.monotonic() + 30.0
        while viewer.get_state().loading and time.monotonic() < deadline:
            time.sleep(0.2)
        viewer.set_time(ROBOT_TIME, duration=at_s, play_state="paused")
        time.sleep(2.0)  # let the software renderer paint a few frames
        viewer.save_screenshot(str(SCREENSHOT))
        views = {v.name: v for v in viewer.get_state().views}
        for name in bp.ALL_VIEWS:
            view = views.get(name)
            if view is None:
                failures.append(f"view {name!r} is not in the viewer's state")
                continue
            for report in view.reports:
                failures.append(f"view {name!r} reports {report.severity}: {report.summary}")
        for name in bp.VISIBLE_VIEWS:
            if name not in views:
                continue
            png = shots / f"{name.split(' [')[0].lower().replace(' ', '_')}.png"
            viewer.save_screenshot(str(png), view_id=views[name].view_id)
            text_view = views[name].view_class == "TextLog"
            share = inked_share(png) if text_view else saturated_share(png)
            least = 0.01 if text_view else 0.002
            print(f"   view {name!r}: {share:.2%} {'text' if text_view else 'colour'} pixels")
            if share < least:
                failures.append(f"view {name!r} looks blank ({share:.2%} < {least:.1%}): {png}")
    finally:
        viewer.quit()
    return failures


def main() -> int:
    home = private_home()
    try:
        return _main()
    finally:
        shutil.rmtree(home, ignore_errors=True)


def _main() -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    log, rrd = OUT / "session.mcap", OUT / "session.rrd"
    print(f"1. a real run of the real-time robot, recorded -> {log}")
    record_session(log)
    print(f"2. log view -> {rrd}")
    at_s = view_log(log, rrd)
    print(f"3. headless viewer at robot time {at_s:.2f} s -> {SCREENSHOT}")
    failures = look(rrd, at_s, OUT)
    for failure in failures:
        print(f"look: {failure}", file=sys.stderr)
    if not failures:
        print("4. every view present and drawn")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
