"""``groundstation check``: the link and the robot examined, in at most :data:`BUDGET_S`.

What it looks at, in order:

- the link: whether anything answers (nothing at all: exit 3), signing (a wrong key, a
  robot that requires one), the line's rate when known (the robot's BALANCE_LINK, or the
  serial URL's baud), loss, duplicates and the command round trip;
- what the robot sends, and at what rate, against what each feature needs
  (:data:`NEEDS`): the dashboard and ``status``, standard ground stations, and exact
  replay and tuning (every control-loop tick: a line that cannot carry it is said, with
  what to do instead, not counted as a fault);
- which standard requests it answers and how it answers the dialect's commands, probed so
  that nothing moves: AUTOPILOT_VERSION and HOME_POSITION by MAV_CMD_REQUEST_MESSAGE, a
  parameter read, MAV_CMD_GET_MESSAGE_INTERVAL, and each motion command with a NaN
  argument, which the robot must refuse. BALANCE is probed only while the robot already
  balances (it then holds where it is), STOP only while its motors are off. The
  simulator's PUSH and RESET may be UNSUPPORTED (a real robot has neither): correct.

Each finding is ok, a note, or wrong; :attr:`CheckReport.exit_code` is 0 when nothing is
wrong, 1 when something is, 3 when nothing answered. :func:`run_check` is the library
function; the CLI command prints its report.
"""

from __future__ import annotations

import math
import queue
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Final, Literal

from groundstation.errors import EXIT_NO_ANSWER, EXIT_REFUSED
from groundstation.session import Session, _signed
from protocol import messages as m
from protocol.client import Connection, Received, Subscription
from protocol.errors import CommandError, LinkError, ParamError
from protocol.links import parse_url
from protocol.robot import modes
from protocol.robot.params import CONTRACT_SPECS
from protocol.services import CommandOutcome

#: The whole check, from the link opened to the report (s).
BUDGET_S: Final = 12.0
#: How long the first word from the robot may take (s).
FIRST_WORD_S: Final = 4.0
#: The least time rates are measured over (s): 1 Hz messages seen at least twice.
LISTEN_S: Final = 3.0
#: Per probe: the longest wait for its answer (s); resent every RESEND_S.
PROBE_S: Final = 1.5
RESEND_S: Final = 0.25
#: How long a requested message may take after its ACK before the request is resent (s).
REPLY_S: Final = 0.4
#: Probes unanswered in a row, none answered before, after which the rest are not sent.
IGNORED_AFTER: Final = 2
#: Loss above this is heavy (%): commands need resends, plots have holes.
HEAVY_LOSS_PERCENT: Final = 5.0
SOME_LOSS_PERCENT: Final = 0.5

Verdict = Literal["ok", "note", "wrong"]


@dataclass(frozen=True)
class Need:
    """What a feature needs of a stream (Hz, at least)."""

    feature: str
    message: str
    hz: float
    fix: str


#: What each feature needs. Exact replay and tuning need every loop tick (judged against
#: BALANCE_LOOP's rate), which a modest line cannot carry: that is a note, not a fault.
NEEDS: Final = (
    Need("the link", "HEARTBEAT", 0.5, "the robot must send HEARTBEAT at 1 Hz"),
    Need(
        "the dashboard and status",
        "BALANCE_STATE",
        10.0,
        "raise TEL_STATE_HZ or its SET_MESSAGE_INTERVAL, or give the line a higher rate",
    ),
    Need(
        "standard ground stations (QGroundControl, MAVProxy, MAVSDK)",
        "ATTITUDE",
        1.0,
        "send ATTITUDE (TEL_ATT_HZ, or its SET_MESSAGE_INTERVAL)",
    ),
    Need(
        "standard ground stations (QGroundControl, MAVProxy, MAVSDK)",
        "SYS_STATUS",
        0.5,
        "send SYS_STATUS (TEL_ATT_HZ, or its SET_MESSAGE_INTERVAL)",
    ),
)


@dataclass(frozen=True)
class Finding:
    """One thing the check found: its area (link, stream, feature, request), a name, the
    verdict, what was seen and, unless all is well, what to change."""

    area: str
    name: str
    verdict: Verdict
    detail: str
    fix: str = ""


@dataclass
class CheckReport:
    """Everything ``check`` found on ``url`` in ``seconds``."""

    url: str
    answered: bool
    findings: list[Finding] = field(default_factory=list)
    rates_hz: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def wrong(self) -> list[Finding]:
        return [f for f in self.findings if f.verdict == "wrong"]

    @property
    def exit_code(self) -> int:
        if not self.answered:
            return EXIT_NO_ANSWER
        return EXIT_REFUSED if self.wrong else 0

    def add(self, area: str, name: str, verdict: Verdict, detail: str, fix: str = "") -> None:
        self.findings.append(Finding(area, name, verdict, detail, fix))

    def to_json(self) -> dict[str, Any]:
        return {
            "url": self.url,
            "answered": self.answered,
            "exit_code": self.exit_code,
            "seconds": self.seconds,
            "rates_hz": self.rates_hz,
            "findings": [asdict(f) for f in self.findings],
        }


@dataclass
class _Heard:
    """What came from the robot during the check."""

    times: dict[str, list[float]] = field(default_factory=dict)
    latest: dict[str, m.Message] = field(default_factory=dict)
    stamps: dict[str, list[int]] = field(default_factory=dict)
    """The robot's time_usec of each message that has one."""
    signed: int = 0
    frames: int = 0

    def take(self, items: list[Received], robot: int) -> None:
        for item in items:
            msg = item.msg
            if msg.get_srcSystem() != robot:
                continue
            name = msg.get_type()
            self.times.setdefault(name, []).append(item.time)
            self.latest[name] = msg
            if name in ("BALANCE_STATE", "BALANCE_FILTER_INPUTS"):
                self.stamps.setdefault(name, []).append(int(msg.time_usec))
            self.frames += 1
            self.signed += _signed(msg)

    def robot_rate(self, name: str) -> float:
        """Messages ``name`` received per second of the robot's clock (their
        ``time_usec``), lost ones missing; 0 with fewer than two."""
        stamps = self.stamps.get(name, [])
        if len(stamps) < 2 or stamps[-1] <= stamps[0]:
            return 0.0
        return (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-6)

    def rates(self, since: float, until: float) -> dict[str, float]:
        span = max(until - since, 1e-3)
        out = {}
        for name, times in self.times.items():
            if len(times) >= 2 and times[-1] > times[0]:
                out[name] = (len(times) - 1) / max(times[-1] - times[0], span * 0.5)
            else:
                out[name] = len(times) / span
        return dict(sorted(out.items()))


def run_check(session: Session, *, clock: Callable[[], float] = time.monotonic) -> CheckReport:
    """Examine the link and the robot behind ``session`` (module docstring)."""
    start = clock()
    deadline = start + BUDGET_S
    report = CheckReport(session.describe(), answered=False)
    sub = session.subscribe()
    heard = _Heard()
    try:
        first = _first_word(session, sub, heard, clock() + FIRST_WORD_S)
        if first is None:
            _silent(session, report)
            report.seconds = clock() - start
            return report
        report.answered = True
        listen_from = first.time
        latencies: list[float] = []
        commands_answered = _probe_requests(session, sub, heard, report, latencies, deadline)
        # Rates over at least LISTEN_S.
        while clock() < min(start + FIRST_WORD_S + LISTEN_S, deadline) and (
            time.time() - listen_from < LISTEN_S
        ):
            heard.take(_drain(sub, 0.1), session.target)
        heard.take(sub.drain(), session.target)
        report.rates_hz = heard.rates(listen_from, time.time())
        _link(session, report, heard, latencies, commands_answered)
        loss = session.robot_stats().loss_percent / 100.0
        _streams(report, heard, loss)
        if loss * 100.0 > HEAVY_LOSS_PERCENT:
            _blame_the_loss(report, loss)
    finally:
        session.unsubscribe(sub)
    report.seconds = clock() - start
    return report


def _drain(sub: Subscription, wait: float) -> list[Received]:
    try:
        items: list[Received] = [sub.get(wait)]
    except queue.Empty:
        return []
    rest: list[Received] = sub.drain()
    return items + rest


def _first_word(session: Session, sub: Any, heard: _Heard, until: float) -> Received | None:
    while time.monotonic() < until:
        try:
            items = _drain(sub, 0.1)
        except LinkError:
            return None
        for item in items:
            if item.msg.get_srcSystem() == session.target:
                heard.take(items, session.target)
                return item
    return None


def _silent(session: Session, report: CheckReport) -> None:
    """Nothing decoded from the robot: a wrong key is something wrong, silence is none."""
    stats = session.robot_stats()
    if stats.bad_signatures:
        report.answered = True
        report.add(
            "link",
            "signing",
            "wrong",
            f"{stats.bad_signatures} frames came signed with another key: nothing could be checked",
            "use the robot's key file with --key",
        )
    elif stats.unsigned_rejects:
        report.answered = True
        report.add(
            "link",
            "signing",
            "wrong",
            f"{stats.unsigned_rejects} unsigned frames were refused: the robot runs without a key",
            "drop --key, or start the robot with the same key",
        )
    elif stats.bytes_in and not stats.frames_ok:
        report.answered = True
        report.add(
            "link",
            "framing",
            "wrong",
            f"{stats.bytes_in} bytes but no MAVLink frame came",
            "check the baud rate and that the device is the robot's",
        )
    else:
        report.add("link", "answer", "wrong", session.why_silent("nothing"))


# -- probes ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Probe:
    """A command that moves nothing, and the answers that are right for it."""

    name: str
    command: int
    params: tuple[float, ...]
    right: tuple[int, ...]
    reply: type[m.Message] | None = None
    optional: bool = False  # UNSUPPORTED is right too (a simulator extension)
    #: The reply's field that must echo ``params[0]`` (the robot also sends MESSAGE_INTERVAL
    #: unasked, for any stream whose grant moved: only the one asked about answers).
    echo: str | None = None


_NAN: Final = math.nan
_DENIED: Final = (int(m.Result.DENIED),)


def _probes(mode: int | None) -> list[_Probe]:
    probes = [
        _Probe(
            "AUTOPILOT_VERSION",
            m.Cmd.REQUEST_MESSAGE,
            (m.AutopilotVersion.id,),
            (int(m.Result.ACCEPTED),),
            m.AutopilotVersion,
        ),
        _Probe(
            "HOME_POSITION",
            m.Cmd.REQUEST_MESSAGE,
            (m.HomePosition.id,),
            (int(m.Result.ACCEPTED),),
            m.HomePosition,
        ),
        _Probe(
            "MESSAGE_INTERVAL",
            m.Cmd.GET_MESSAGE_INTERVAL,
            (m.BalanceState.id,),
            (int(m.Result.ACCEPTED),),
            m.MessageInterval,
            optional=True,
            echo="message_id",
        ),
        _Probe("BALANCE_DRIVE (NaN speed)", m.Cmd.DRIVE, (_NAN, 0.0), _DENIED),
        _Probe("BALANCE_TURN (NaN angle)", m.Cmd.TURN, (_NAN, 0.0), _DENIED),
        _Probe("BALANCE_GOTO (NaN position)", m.Cmd.GOTO, (_NAN, 0.0), _DENIED),
        _Probe("BALANCE_PITCH (NaN pitch)", m.Cmd.PITCH, (_NAN,), _DENIED),
        _Probe("DO_SET_MODE (NaN mode)", m.Cmd.DO_SET_MODE, (1.0, _NAN, 0.0), _DENIED),
        _Probe("BALANCE_PUSH (NaN force)", m.Cmd.PUSH, (_NAN, 1.0), _DENIED, optional=True),
        _Probe("BALANCE_RESET (1000 deg)", m.Cmd.RESET, (1000.0,), _DENIED, optional=True),
    ]
    if mode == m.BalanceMode.BALANCE:
        probes.append(_Probe("BALANCE (holds)", m.Cmd.BALANCE, (), (int(m.Result.ACCEPTED),)))
    elif mode in (m.BalanceMode.IDLE, m.BalanceMode.FALLEN):
        probes.append(_Probe("STOP (motors off)", m.Cmd.STOP, (), (int(m.Result.ACCEPTED),)))
    return probes


def _robot_mode(heard: _Heard) -> int | None:
    state = heard.latest.get("BALANCE_STATE")
    if state is not None:
        return int(state.mode)
    beat = heard.latest.get("HEARTBEAT")
    return modes.balance_mode_of(int(beat.custom_mode)) if beat is not None else None


def _probe_requests(
    session: Session,
    sub: Any,
    heard: _Heard,
    report: CheckReport,
    latencies: list[float],
    deadline: float,
) -> int:
    """Run the probes; the number of commands answered at all."""
    conn = session.connection
    answered = unanswered = 0
    mode = _robot_mode(heard)
    for probe in _probes(mode):
        left = deadline - time.monotonic() - LISTEN_S * 0.3
        if left <= 0.2:
            report.add("request", probe.name, "note", "not probed: the check's time ran out")
            continue
        if unanswered >= IGNORED_AFTER and not answered:
            # A robot that ignores us (a key it requires, another system id) would only
            # spend the check's time on each probe: the first ones say it.
            report.add("request", probe.name, "note", "not probed: the robot ignores our commands")
            continue
        replies = conn.subscribe(probe.reply) if probe.reply is not None else None
        try:
            outcome, got = _ask(conn, probe, replies, left)
        except CommandError:
            unanswered += 1
            report.add("request", probe.name, "wrong", "no COMMAND_ACK", _no_ack_fix(heard))
            continue
        except LinkError as exc:
            report.add("request", probe.name, "wrong", f"the link failed: {exc}")
            break
        finally:
            if replies is not None:
                conn.unsubscribe(replies)
            heard.take(sub.drain(), session.target)
        answered += 1
        if outcome.attempts == 1:
            latencies.append(outcome.elapsed)
        result = int(outcome.result or 0)
        verdict_name = _result_name(result)
        reason = f" ({outcome.reason})" if outcome.reason else ""
        if result == m.Result.UNSUPPORTED and probe.optional:
            report.add("request", probe.name, "ok", "UNSUPPORTED (a simulator extension)")
        elif result not in probe.right:
            wanted = " or ".join(_result_name(r) for r in probe.right)
            report.add(
                "request",
                probe.name,
                "wrong",
                f"answered {verdict_name}{reason}, where {wanted} is right",
                _probe_fix(probe),
            )
        elif probe.reply is not None and not got:
            report.add(
                "request",
                probe.name,
                "wrong",
                f"{verdict_name} but never sent",
                f"send {probe.reply.msgname} after the ACK",
            )
        else:
            sent = ", and sent" if probe.reply is not None else ""
            report.add("request", probe.name, "ok", f"{verdict_name}{reason}{sent}")
    if answered or unanswered < IGNORED_AFTER:
        _param_probe(session, report, deadline)
    else:
        report.add("request", "parameters", "note", "not probed: the robot ignores our commands")
    return answered


def _ask(
    conn: Connection, probe: _Probe, replies: Subscription | None, left: float
) -> tuple[CommandOutcome, bool]:
    """Send the probe until it is acknowledged and, if it asks for a message, until that
    comes (on a lossy link the reply may be lost after its ACK): the last outcome, and
    whether the reply came."""
    end = time.monotonic() + min(PROBE_S, left)
    while True:
        outcome = conn.command(
            probe.command,
            *probe.params,
            timeout=RESEND_S,
            deadline=max(end - time.monotonic(), RESEND_S),
        )
        if replies is None or outcome.result != m.Result.ACCEPTED:
            return outcome, False
        wait_end = time.monotonic() + min(REPLY_S, max(end - time.monotonic(), 0.05))
        while (left_s := wait_end - time.monotonic()) > 0:
            try:
                reply = replies.get(left_s)
            except queue.Empty:
                break
            if probe.echo is None or getattr(reply.msg, probe.echo, None) == int(probe.params[0]):
                return outcome, True
        if time.monotonic() >= end:
            return outcome, False


def _param_probe(session: Session, report: CheckReport, deadline: float) -> None:
    name = CONTRACT_SPECS[0].name
    if deadline - time.monotonic() < 0.5:
        report.add("request", "parameters", "note", "not probed: the check's time ran out")
        return
    try:
        value = session.connection.param_get(
            name, timeout=RESEND_S, deadline=min(PROBE_S * 2, deadline - time.monotonic())
        )
    except ParamError as exc:
        report.add(
            "request",
            "parameters",
            "wrong",
            f"PARAM_REQUEST_READ {name}: {exc}",
            "serve the parameter protocol (PARAM_REQUEST_READ/LIST, PARAM_SET, PARAM_VALUE)",
        )
        return
    except LinkError as exc:
        report.add("request", "parameters", "wrong", f"the link failed: {exc}")
        return
    report.add("request", "parameters", "ok", f"{name} reads {value:g}")


def _result_name(result: int) -> str:
    try:
        return m.Result(result).name
    except ValueError:
        return f"result {result}"


def _probe_fix(probe: _Probe) -> str:
    if probe.right == _DENIED:
        return "refuse a command whose argument is not a finite number (it would move)"
    return f"answer {probe.name} as MAVLink's common set says"


def _no_ack_fix(heard: _Heard) -> str:
    if heard.frames and heard.signed == heard.frames:
        return "the robot signs its frames and ignores ours: pass its key file with --key"
    return "answer every COMMAND_LONG to this system with a COMMAND_ACK"


# -- the link and the streams ---------------------------------------------------------------


def _link(
    session: Session,
    report: CheckReport,
    heard: _Heard,
    latencies: list[float],
    answered: int,
) -> None:
    stats = session.robot_stats()
    line = heard.latest.get("BALANCE_LINK")
    rate = float(line.line_rate) if line is not None and line.line_rate > 0 else None
    spec = parse_url(session.requested_url)
    if rate is not None:
        source = m.LineSource(int(line.source)).name if line is not None else ""
        used = 100.0 * float(line.used) / rate if line is not None else 0.0
        report.add(
            "link",
            "line rate",
            "ok",
            f"{rate:.0f} B/s each way (the robot knows it from {source}); it sends"
            f" {float(line.used) if line else 0:.0f} B/s ({used:.0f} %)",
        )
    elif spec.kind == "serial":
        report.add(
            "link",
            "line rate",
            "note",
            f"{spec.baud / 10:.0f} B/s each way (the URL's baud); the robot does not say what"
            " it keeps to",
            "report BALANCE_LINK so that status shows what each stream gets",
        )
    else:
        report.add(
            "link",
            "line rate",
            "ok" if line is not None else "note",
            "not known: a network link"
            + ("" if line is not None else "; the robot does not report its line"),
            "" if line is not None else "report BALANCE_LINK (the dialect's line report)",
        )
    loss = stats.loss_percent
    lost = f"{loss:.1f} % of the robot's frames lost ({stats.seq_lost} of"
    lost += f" {stats.frames_ok + stats.seq_lost})"
    if loss > HEAVY_LOSS_PERCENT:
        report.add(
            "link",
            "loss",
            "wrong",
            f"heavy loss: {lost}",
            "move closer or change the radio's channel, lower its air rate, or use another link",
        )
    elif loss > SOME_LOSS_PERCENT:
        report.add("link", "loss", "note", lost, "plots will have holes; commands are resent")
    else:
        report.add("link", "loss", "ok", lost)
    if stats.duplicates:
        report.add(
            "link",
            "duplicates",
            "note",
            f"{stats.duplicates} frames came twice (dropped)",
            "two routes to the robot (a router and a direct link?)",
        )
    if latencies:
        med = statistics.median(latencies) * 1000
        worst = max(latencies) * 1000
        verdict: Verdict = "ok" if med < 500 else "note"
        report.add(
            "link",
            "latency",
            verdict,
            f"command round trip median {med:.0f} ms, max {worst:.0f} ms ({len(latencies)})",
            "" if verdict == "ok" else "a slow or busy line: commands take long",
        )
    _signing(session, report, heard, stats.bad_signatures, answered)


def _signing(session: Session, report: CheckReport, heard: _Heard, bad: int, answered: int) -> None:
    signs = heard.frames > 0 and heard.signed == heard.frames
    if session.key is None and signs and not answered:
        report.add(
            "link",
            "signing",
            "wrong",
            "the robot signs its frames and answered none of our commands: it requires signing",
            "pass its key file with --key",
        )
    elif bad:
        report.add(
            "link",
            "signing",
            "wrong",
            f"{bad} frames came signed with another key",
            "use the robot's key file with --key (another ground station may use another)",
        )
    elif session.key is not None:
        report.add("link", "signing", "ok", "signed both ways with the same key")
    elif signs:
        report.add("link", "signing", "note", "the robot signs; we do not verify (no --key)")
    else:
        report.add(
            "link",
            "signing",
            "note",
            "not signed: anyone on the link can command the robot",
            "for a radio, give both sides a key (keygen, --key)",
        )


def _blame_the_loss(report: CheckReport, loss: float) -> None:
    """On a link with heavy loss (itself wrong), a reply that never came is the loss's:
    those findings become notes."""
    lost = f" (the link loses {100 * loss:.0f} %)"
    for k, f in enumerate(report.findings):
        unanswered = "never sent" in f.detail or "no COMMAND_ACK" in f.detail
        if f.area == "request" and f.verdict == "wrong" and unanswered:
            report.findings[k] = Finding(f.area, f.name, "note", f.detail + lost, f.fix)


def _streams(report: CheckReport, heard: _Heard, loss: float = 0.0) -> None:
    rates = report.rates_hz
    for need in NEEDS:
        hz = rates.get(need.message, 0.0)
        name = f"{need.message} for {need.feature}"
        heavy = loss * 100.0 > HEAVY_LOSS_PERCENT
        if hz + 1e-9 < need.hz and (heavy or hz / max(1.0 - loss, 0.05) >= need.hz):
            # What the loss leaves is the loss's finding (a wrong one when heavy).
            report.add(
                "stream",
                name,
                "note",
                f"{hz:.3g} Hz arrive, the link losing {100 * loss:.0f} %",
                "check again on a better link" if heavy else "",
            )
        elif hz + 1e-9 < need.hz:
            seen = "not sent" if hz == 0 else f"{hz:.3g} Hz"
            report.add("stream", name, "wrong", f"{seen}; at least {need.hz:g} Hz needed", need.fix)
        else:
            report.add("stream", name, "ok", f"{hz:.3g} Hz")
    loop = heard.latest.get("BALANCE_LOOP")
    loop_hz = float(loop.rate) if loop is not None else None
    # On the robot's own clock (BALANCE_STATE.time_usec), so that a robot or a ground
    # station running late on a loaded machine does not read as a decimated stream.
    state_hz = heard.robot_rate("BALANCE_STATE")
    feature = "exact replay and tuning (log refilter, log tune)"
    if loop_hz is None:
        report.add(
            "feature",
            feature,
            "note",
            "the loop rate is not known (no BALANCE_LOOP)",
            "send BALANCE_LOOP once a second",
        )
    elif state_hz >= 0.97 * loop_hz:
        report.add("feature", feature, "ok", f"BALANCE_STATE at {state_hz:.0f} Hz: every loop tick")
    elif state_hz + m.FILTER_BATCH * heard.robot_rate("BALANCE_FILTER_INPUTS") >= 0.97 * loop_hz:
        # The batches carry the filter's inputs of the ticks BALANCE_STATE leaves out.
        report.add(
            "feature",
            feature,
            "ok",
            f"BALANCE_STATE at {state_hz:.3g} Hz with BALANCE_FILTER_INPUTS: every loop tick",
        )
    else:
        report.add(
            "feature",
            feature,
            "note",
            f"BALANCE_STATE at {state_hz:.3g} Hz of the {loop_hz:.0f} Hz loop, and"
            " BALANCE_FILTER_INPUTS does not fill the rest in: a recording cannot be"
            " replayed exactly",
            "fetch the robot's on-board log (log download), or give the line a higher rate",
        )


def render(report: CheckReport) -> list[str]:
    """The report as the lines ``check`` prints."""
    marks = {"ok": "ok   ", "note": "note ", "wrong": "WRONG"}
    lines = [f"check {report.url} ({report.seconds:.1f} s)"]
    for area in ("link", "stream", "feature", "request"):
        for f in (f for f in report.findings if f.area == area):
            lines.append(f"  {marks[f.verdict]} {area:<8} {f.name}: {f.detail}")
    if report.rates_hz:
        rates = ", ".join(f"{k} {v:.3g}" for k, v in report.rates_hz.items())
        lines.append(f"  rates    {rates} (messages/s)")
    fixes = [f for f in report.findings if f.fix and f.verdict != "ok"]
    if fixes:
        lines.append("what to change:")
        for f in fixes:
            lines.append(f"  - {f.name}: {f.fix}")
    if not report.answered:
        verdict = "nothing answered"
    elif report.wrong:
        verdict = f"{len(report.wrong)} wrong: " + ", ".join(f.name for f in report.wrong)
    else:
        verdict = "all is well"
    lines.append(f"check: {verdict}")
    return lines
