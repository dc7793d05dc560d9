"""``groundstation status``: the robot's mode, pitch, position, loop timing and link."""

from __future__ import annotations

import json
import time
from typing import TYPE_CHECKING, Annotated

import typer

from groundstation.cli.context import Options
from groundstation.cli.values import finite
from groundstation.errors import EXIT_CODES_HELP, NoAnswer, report_errors
from groundstation.notice import Notice
from protocol.shutdown import stop_on_signals

if TYPE_CHECKING:
    from groundstation.telemetry import LineUse, Snapshot

app = typer.Typer()

#: How long a one-shot status listens (s): message rates need a window, and
#: BALANCE_LOOP and HEARTBEAT come once a second.
LISTEN_S = 1.2


@app.command(epilog=EXIT_CODES_HELP)
@report_errors
def status(
    ctx: typer.Context,
    as_json: Annotated[
        bool, typer.Option("--json", help="One JSON object (one per line with --watch).")
    ] = False,
    watch: Annotated[
        bool,
        typer.Option(
            "--watch",
            help="Keep printing until Ctrl-C; a link lost (and back) is said on stderr at"
            " once, and a watch that ends with the link lost exits 3.",
        ),
    ] = False,
    interval: Annotated[
        float,
        typer.Option(
            "--interval", min=0.05, callback=finite, help="Seconds between updates with --watch."
        ),
    ] = 1.0,
    count: Annotated[
        int | None, typer.Option("--count", min=1, help="With --watch: stop after N updates.")
    ] = None,
) -> None:
    """The robot's mode, pitch, position, torques, loop timing and link quality.

    Mode and armed, raw and filtered pitch, position and its reference, yaw, torques,
    loop timing (BALANCE_LOOP), link quality (loss, message rates, heartbeat age,
    signing rejects) and the robot's latest messages.
    """
    from groundstation.session import open_session
    from groundstation.telemetry import TelemetryModel

    options: Options = ctx.obj
    with stop_on_signals() as stop, open_session(options.connect, options.key, "status") as session:
        model = TelemetryModel(session.target)
        sub = session.subscribe()
        lost = False

        def update(wait: float) -> None:
            nonlocal lost
            end = time.monotonic() + wait
            while not stop.is_set():
                for item in sub.drain():
                    model.feed(item.time, item.msg)
                # Said at once, between the updates, on stderr (stdout may be JSON).
                silent = model.link_lost(time.time())
                if (silent is not None) != lost:
                    lost = silent is not None
                    typer.echo(
                        Notice(link_news(silent, session.describe()), err=True).line, err=True
                    )
                left = end - time.monotonic()
                if left <= 0:
                    return
                stop.wait(min(left, 0.05))

        def finish() -> None:
            silent = model.link_lost(time.time())
            if silent is not None:
                raise NoAnswer(
                    f"the link is lost: nothing from the robot on {session.describe()}"
                    f" for {silent:.1f} s"
                )

        session.wait_robot()  # the subscription has that message too
        update(LISTEN_S)
        shown = 0
        while True:
            snap = model.snapshot(time.time(), session.robot_stats())
            if as_json:
                typer.echo(json.dumps({"url": session.describe(), **snap.to_json()}))
            else:
                typer.echo(render(snap, session.describe()))
            shown += 1
            if not watch or stop.is_set() or (count is not None and shown >= count):
                finish()
                return
            if not as_json:
                typer.echo("")
            update(interval)
            if stop.is_set():
                finish()
                return


_SOURCES = {"BAUD": "the serial baud", "PARAM": "TEL_LINE_RATE", "NONE": "not known"}


def line_lines(s: Snapshot) -> list[str]:
    """The robot's line and what each stream gets on it (from BALANCE_LINK)."""
    line = s.line
    if line is None:
        return ["line      - (no BALANCE_LINK yet)"]
    if line.rate_bps is None:
        head = f"line      rate not known to the robot; it sends {line.used_bps:.0f} B/s"
    else:
        source = _SOURCES.get(line.source, line.source)
        head = (
            f"line      {line.rate_bps:.0f} B/s each way ({source});"
            f" the robot sends {line.used_bps:.0f} B/s ({line.use_percent:.0f} % of it),"
            f" telemetry {line.telemetry_bps:.0f} of {line.budget_bps or 0:.0f} B/s"
        )
    extra = []
    if line.radio_txbuf is not None:
        extra.append(f"radio buffer {line.radio_txbuf} % free")
    if line.slowdown_ms:
        extra.append(f"streams slowed {line.slowdown_ms} ms (RADIO_STATUS)")
    if line.held_back:
        extra.append(f"{line.held_back} held back")
    out = [head + ("; " + ", ".join(extra) if extra else "")]
    shown = [
        f"{st.name} {st.granted_hz:.3g} of {st.asked_hz:.3g} Hz (gets {st.received_hz:.3g})"
        if st.granted_hz < st.asked_hz - 1e-6
        else f"{st.name} {st.granted_hz:.3g} Hz (gets {st.received_hz:.3g})"
        for st in line.streams
    ]
    out.append(f"streams   {', '.join(shown) or '-'} (granted of asked)")
    if line.log_data_bps > 0:
        out.append(download_line(line))
    return out


def download_line(line: LineUse) -> str:
    """What ``status`` says while a log download runs (BALANCE_LINK.log_data > 0)."""
    head = f"download  a log download runs: {line.log_data_bps:.0f} B/s of LOG_DATA"
    if line.rate_bps is None or line.budget_bps is None:
        return f"{head}; the line's rate is not known to the robot, so telemetry is as asked"
    share = 100.0 * line.budget_bps / line.rate_bps
    return (
        f"{head}; telemetry reduced to {line.budget_bps:.0f} B/s ({share:.0f} % of the line)"
        " until it ends"
    )


def link_news(silent: float | None, url: str) -> str:
    """The line ``status --watch`` says when the link is lost (``silent`` s without a
    word from the robot) or back (None)."""
    if silent is None:
        return f"link back: the robot is heard again on {url}"
    return (
        f"link lost: nothing from the robot on {url} for {silent:.1f} s;"
        " watching for it to come back"
    )


def _num(value: float | None, fmt: str, unit: str = "") -> str:
    return "-" if value is None else f"{value:{fmt}}{unit}"


def render(s: Snapshot, url: str) -> str:
    """The snapshot as the lines ``status`` prints."""
    link = s.link
    if link.heartbeat_age_s is None:
        beat = "no heartbeat yet"
    else:
        beat = f"{'up' if link.up else 'DOWN'}, heartbeat {link.heartbeat_age_s:.1f} s ago"
    armed = {None: "armed ?", True: "armed", False: "disarmed"}[s.armed]
    lines = [
        f"robot     {url}: {beat}",
        f"mode      {s.mode or '?'}, {armed}" + (f" ({', '.join(s.flags)})" if s.flags else ""),
        f"pitch     {_num(s.pitch_deg, '+.2f')} deg filtered, {_num(s.accel_pitch_deg, '+.2f')}"
        f" deg raw (accelerometer), reference {_num(s.pitch_ref_deg, '+.2f')} deg"
        + (f", true {s.truth_pitch_deg:+.2f} deg" if s.truth_pitch_deg is not None else ""),
        f"position  x {_num(s.x_m, '+.3f')} m, reference {_num(s.x_ref_m, '+.3f')} m,"
        f" velocity {_num(s.velocity_m_s, '+.2f')} m/s",
        f"yaw       {_num(s.yaw_deg, '+.1f')} deg, reference {_num(s.yaw_ref_deg, '+.1f')} deg",
        f"torque    left {_num(s.torque_left_nm, '+.2f')} N m,"
        f" right {_num(s.torque_right_nm, '+.2f')} N m",
    ]
    if s.loop is not None:
        lp = s.loop
        lines.append(
            f"loop      {lp.rate_hz:.0f} Hz, period {lp.period_mean_us:.0f} us, error p99"
            f" {lp.period_err_p99_us:.0f} us, max {lp.period_err_max_us:.0f} us,"
            f" load {lp.load_percent:.0f} %, {lp.overruns} overruns"
        )
    else:
        lines.append("loop      - (no BALANCE_LOOP yet)")
    if s.battery_v is not None:
        lines.append(f"battery   {s.battery_v:.1f} V")
    robot_side = (
        f", the robot loses {link.robot_rx_loss_percent:.1f} % of ours"
        if link.robot_rx_loss_percent is not None
        else ""
    )
    lines.append(
        f"link      loss {link.loss_percent:.1f} % ({link.lost} of {link.frames + link.lost}"
        f" frames){robot_side}; signing rejects {link.signing_rejects}"
        + (
            f" ({link.unsigned_rejects} unsigned, {link.bad_signatures} bad signature,"
            f" {link.replays} replayed)"
            if link.signing_rejects
            else ""
        )
        + (f"; {link.bad_crc} corrupt" if link.bad_crc else "")
    )
    rates = ", ".join(f"{name} {hz:.3g}" for name, hz in link.rates_hz.items())
    lines.append(f"rates     {rates or '-'} (messages/s)")
    lines += line_lines(s)
    if s.restarts:
        lines.append(f"restarts  {s.restarts} (the robot's clock went back)")
    for text in s.texts[-5:]:
        stamp = time.strftime("%H:%M:%S", time.localtime(text.time))
        lines.append(f"message   {stamp} {text.severity}: {text.text}")
    return "\n".join(lines)
