"""The README's pictures of the dashboard, from a real run: ``make screenshots``
(``--scene drive``, the default; ``--scene mission`` for the view from above while a
mission runs, ``docs/mission.svg`` and ``.png``).

Starts ``sim serve`` on loopback (on a port the system picks), stands the robot up, and
runs ``drive``'s dashboard against it headless, the keys pressed by Textual's pilot as a
person holds them (a press, then the terminal's repeats): forward, then an arc to the
left. While the robot drives, the frame on screen is saved twice: as Textual's SVG
screenshot (``docs/drive.svg``) and as a PNG drawn cell by cell from the same frame with
the DejaVu fonts matplotlib ships (``docs/drive.png``), so that the picture does not
depend on the fonts of whoever converts the SVG (Braille dots come from a proportional
font on most systems, which SVG converters then draw wider than a cell).
"""

from __future__ import annotations

import argparse
import asyncio
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

from textual import events

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from groundstation.cli.live import open_dashboard  # noqa: E402
from groundstation.dashboard.app import Dashboard  # noqa: E402
from groundstation.session import Session  # noqa: E402
from protocol import messages as m  # noqa: E402
from protocol.client import Subscription  # noqa: E402
from protocol.links import reaching_url  # noqa: E402

SIZE = (118, 34)
#: How often a held key repeats in a terminal (s): about 30 a second.
REPEAT_S = 0.033


def start_robot() -> tuple[subprocess.Popen[str], str]:
    cmd = [sys.executable, "-m", "groundstation.cli", "sim", "serve"]
    proc = subprocess.Popen(
        [*cmd, "--listen", "udpin:127.0.0.1:0"], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], 120)
    line = proc.stdout.readline() if ready else ""
    where = re.search(r"serving on (\S+)", line)
    if where is None:
        proc.kill()
        raise SystemExit(f"sim serve did not start: {line!r}")
    return proc, reaching_url(where.group(1))


def stand_up(session: Session) -> None:
    session.command(m.Cmd.BALANCE)
    sub = session.subscribe(m.BalanceState)
    try:
        end = time.monotonic() + 30
        while time.monotonic() < end:
            if sub.get(5).msg.mode == m.BalanceMode.BALANCE:
                return
    finally:
        session.unsubscribe(sub)
    raise SystemExit("the robot did not start balancing")


async def hold(dash: Dashboard, key: str, seconds: float) -> None:
    """Hold ``key`` (a Textual key name) for ``seconds``: its press and the terminal's
    repeats, posted to the app as its driver does (the pilot's press waits for the
    whole process to go idle, which a streaming session never does)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        dash.post_message(events.Key(key, key if len(key) == 1 else None))
        await asyncio.sleep(REPEAT_S)


def render_png(dash: Dashboard, path: Path) -> None:
    """The frame on ``dash``'s screen as a PNG: each cell's character in its colours."""
    import matplotlib
    from PIL import Image, ImageDraw, ImageFont

    fonts = Path(matplotlib.get_data_path()) / "fonts" / "ttf"
    size, cw, ch = 15, 9, 18
    mono = ImageFont.truetype(str(fonts / "DejaVuSansMono.ttf"), size)
    bold = ImageFont.truetype(str(fonts / "DejaVuSansMono-Bold.ttf"), size)
    # Braille Patterns are in DejaVu Sans only; drawn 2 px narrower to sit in a cell.
    braille = ImageFont.truetype(str(fonts / "DejaVuSans.ttf"), size + 2)
    strips = dash.screen._compositor.render_strips()
    width, height = dash.size
    margin = 12
    img = Image.new("RGB", (width * cw + 2 * margin, height * ch + 2 * margin), (13, 17, 23))
    draw = ImageDraw.Draw(img)
    for row, strip in enumerate(strips):
        col = 0
        for seg in strip:
            st = seg.style
            fg = (201, 209, 217)
            bg = None
            if st is not None:
                if st.color is not None:
                    fg = tuple(st.color.get_truecolor())
                if st.bgcolor is not None:
                    bg = tuple(st.bgcolor.get_truecolor())
                if st.reverse:
                    fg, bg = bg or (13, 17, 23), fg
            for char in seg.text:
                x, y = margin + col * cw, margin + row * ch
                if bg is not None:
                    draw.rectangle([x, y, x + cw - 1, y + ch - 1], fill=bg)
                if char.strip() and char != "\u2800":
                    if "\u2800" <= char <= "\u28ff":
                        draw.text((x - 1, y - 1), char, font=braille, fill=fg)
                    else:
                        font = bold if st is not None and st.bold else mono
                        draw.text((x, y), char, font=font, fill=fg)
                col += 1
    img.save(path)


async def shoot(session: Session, sub: Subscription, out: Path) -> None:
    dash = open_dashboard(session, sub, drive=True, handle_signals=False)
    transmitter = dash.transmitter
    assert transmitter is not None
    try:
        async with dash.run_test(size=SIZE) as pilot:
            # A goto first, as a session would have one, then the remote.
            await asyncio.to_thread(session.command, m.Cmd.GOTO, 0.5, 0.0)
            await asyncio.sleep(3.5)
            for _ in range(3):
                await pilot.press("+")  # 0.8 of full stick: a brisk walk
            await hold(dash, "up", 4.0)
            await hold(dash, "left", 2.5)
            await hold(dash, "up", 1.0)
            # Mid-drive, a key just pressed: the frame as a person sees it.
            dash.post_message(events.Key("up", None))
            await asyncio.sleep(0.1)
            dash.save_screenshot(out.name, str(out.parent))
            render_png(dash, out.with_suffix(".png"))
            await pilot.press("space")
            await pilot.press("q")
    finally:
        transmitter.close()
    session.command(m.Cmd.BALANCE)


def upload_square(session: Session) -> None:
    """A 1.2 m square at 0.5 m/s inside a fence of 2 m about the start."""
    from protocol.services import MissionItem
    from protocol.services.mission_items import (
        MAV_FRAME_LOCAL_NED,
        MAV_FRAME_MISSION,
        MAV_MISSION_TYPE_FENCE,
        MAV_MISSION_TYPE_MISSION,
    )

    circle = m.dialect.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
    fence = [MissionItem(circle, MAV_FRAME_LOCAL_NED, param1=2.0)]
    session.mission_upload(fence, MAV_MISSION_TYPE_FENCE)
    speed = MissionItem(m.dialect.MAV_CMD_DO_CHANGE_SPEED, MAV_FRAME_MISSION, param1=1, param2=0.5)
    corners = ((1.2, 0.0), (1.2, 1.2), (0.0, 1.2), (0.0, 0.0))
    wp = m.dialect.MAV_CMD_NAV_WAYPOINT
    points = [
        MissionItem(wp, MAV_FRAME_LOCAL_NED, x=round(n * 1e4), y=round(e * 1e4)) for n, e in corners
    ]
    session.mission_upload([speed, *points], MAV_MISSION_TYPE_MISSION)


async def shoot_mission(session: Session, sub: Subscription, out: Path) -> None:
    """``monitor`` while the robot runs a square mission: the view from above with the
    path, the fence, the trail and the robot, three legs in."""
    dash = open_dashboard(session, sub, drive=False, handle_signals=False)
    async with dash.run_test(size=SIZE) as pilot:
        end = time.monotonic() + 30
        while dash.plane.plan.items == 0 and time.monotonic() < end:
            await asyncio.sleep(0.1)
        await asyncio.to_thread(session.command, m.Cmd.MISSION_START, 0)
        while (dash.plane.view().current or 0) < 3 and time.monotonic() < end + 60:
            await asyncio.sleep(0.1)
        await asyncio.sleep(2.0)
        dash.save_screenshot(out.name, str(out.parent))
        render_png(dash, out.with_suffix(".png"))
        await pilot.press("q")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scene", choices=("drive", "mission"), default="drive")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    out = args.out or ROOT / "docs" / f"{args.scene}.svg"
    robot, url = start_robot()
    try:
        with Session(url, command="screenshots") as session:
            session.wait_robot(30)
            sub = session.subscribe()  # the robot's messages from here on are shown
            stand_up(session)
            if args.scene == "mission":
                upload_square(session)
                asyncio.run(shoot_mission(session, sub, out))
            else:
                asyncio.run(shoot(session, sub, out))
    finally:
        robot.send_signal(signal.SIGTERM)
        robot.wait(20)
    print(f"wrote {out} and {out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
