"""The dashboard and the remote against `sim serve` over UDP, run headless by Textual's
test pilot: what the dashboard shows is checked against a second ground station (the
test's observer, reading the robot's own BALANCE_STATE and the simulator's truth), and
what the keys do is checked on the robot.

A held key is posted to the app as a terminal sends it (a press, then repeats 30 times
a second), the way the pilot's driver posts a key; the pilot's own ``press`` waits for
the whole process to go idle, which a streaming session never does, so it is used for
single keys only.
"""

from __future__ import annotations

import asyncio
import math
import re
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from textual import events

from groundstation.cli.live import open_dashboard, stop_driving
from groundstation.consumers import Consumers
from groundstation.dashboard.app import Dashboard
from groundstation.dashboard.remote import HOLD_S
from groundstation.session import Session
from protocol import messages as m

Fixture = Callable[..., Any]
REPEAT_S = 1 / 30
FULL = (120, 36)


def screen_text(dash: Dashboard) -> str:
    """The characters on the dashboard's screen, row by row."""
    return "\n".join(strip.text for strip in dash.screen._compositor.render_strips())


async def hold(dash: Dashboard, key: str, seconds: float) -> None:
    """Hold ``key`` for ``seconds``: its press, then a terminal's repeats."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        dash.post_message(events.Key(key, key if len(key) == 1 else None))
        await asyncio.sleep(REPEAT_S)


async def hold_until(
    dash: Dashboard, key: str, done: Callable[[], bool], timeout: float = 60.0
) -> None:
    """Hold ``key`` until ``done()``, as a driver holds it until the robot is where they
    want it (whatever the machine's speed); bounded: fails after ``timeout`` s."""
    end = time.monotonic() + timeout
    while not done():
        assert time.monotonic() < end, f"{key!r} held {timeout} s to no effect"
        dash.post_message(events.Key(key, key if len(key) == 1 else None))
        await asyncio.sleep(REPEAT_S)


async def until(done: Callable[[], bool], what: str, timeout: float = 60.0) -> None:
    """Wait until ``done()``; bounded: fails after ``timeout`` s, saying ``what``."""
    end = time.monotonic() + timeout
    while not done():
        assert time.monotonic() < end, f"never {what}"
        await asyncio.sleep(0.02)


async def shown(dash: Dashboard, *texts: str, timeout: float = 10.0, gone: bool = False) -> None:
    """Wait until every one of ``texts`` is on the dashboard's screen at once (or, with
    ``gone``, none is); bounded: fails after ``timeout`` s."""
    end = time.monotonic() + timeout
    while True:
        screen = screen_text(dash)
        if all((text in screen) != gone for text in texts):
            return
        where = "still on" if gone else "not on"
        assert time.monotonic() < end, f"{texts!r} {where} the screen:\n{screen}"
        await asyncio.sleep(0.05)


def balance(obs: Any) -> None:
    obs.session.command(m.Cmd.BALANCE)
    assert obs.wait_state(lambda s: s.mode == m.BalanceMode.BALANCE, 30.0) is not None


async def frame(dash: Dashboard, watch: Any, timeout: float = 10.0) -> tuple[str, Any]:
    """The screen, and the observer's copy of the BALANCE_STATE it shows (the same frame
    from the robot, received by the second ground station): waited for, bounded, until
    the dashboard shows a frame the observer has seen since ``watch`` began."""
    seen: dict[int, Any] = {}
    end = time.monotonic() + timeout
    while True:
        seen.update((item.msg.time_usec, item.msg) for item in watch.drain())
        text = screen_text(dash)
        shown = dash.model.state
        if shown is not None and shown.time_usec in seen:
            return text, seen[shown.time_usec]
        assert time.monotonic() < end, "the observer never got the state the screen shows"
        await asyncio.sleep(0.05)


def shows(label: str, value: str, text: str) -> bool:
    """Whether ``label``, then ``value`` (after spaces), is on the screen."""
    return re.search(re.escape(label) + r"\s+" + re.escape(value), text) is not None


def number(pattern: str, text: str) -> float:
    found = re.search(pattern, text)
    assert found, f"{pattern!r} not on the screen:\n{text}"
    return float(found.group(1))


class Counting:
    """A consumer beside the dashboard (where the Rerun feed goes): counts what it gets."""

    def __init__(self) -> None:
        self.fed = 0
        self.closed = 0

    def feed(self, item: Any) -> None:
        self.fed += 1

    def tick(self, now: float) -> None:
        pass

    def close(self) -> None:
        self.closed += 1


def test_monitor_shows_what_the_robot_sends(robot: Fixture, observe: Fixture) -> None:
    r = robot()
    obs = observe(r.url)
    balance(obs)
    with Session(r.url, command="test monitor") as session:
        sub = session.subscribe()
        extra = Counting()
        consumers = Consumers(session)
        consumers.attach(extra, "extra", sub=session.subscribe())
        session.wait_robot()
        dash = open_dashboard(session, sub, drive=False, handle_signals=False)

        async def run() -> None:
            # Started in a terminal too small for the plots, then made large enough.
            async with dash.run_test(size=(70, 20)) as pilot:
                await shown(dash, "too small for the plots")
                await pilot.resize_terminal(*FULL)
                await shown(dash, "too small", gone=True)
                # Commands from another ground station, as from another terminal.
                await asyncio.to_thread(obs.session.command, m.Cmd.GOTO, 0.3, 0.0)
                await asyncio.to_thread(obs.session.command, m.Cmd.TURN, 30.0, 0.0)
                done = await asyncio.to_thread(
                    obs.wait_state,
                    lambda s: (
                        s.mode == m.BalanceMode.BALANCE
                        and abs(s.x_ref - 0.3) < 1e-4
                        and abs(math.degrees(s.yaw_ref) - 30.0) < 1e-3
                        and abs(s.velocity) < 0.02
                    ),
                    40.0,
                )
                assert done is not None, "the robot did not get there"
                watch = obs.conn.subscribe(m.BalanceState)
                text, state = await frame(dash, watch)
                assert "BALANCE" in text and "motors on" in text and "link up" in text
                # The numbers shown are those of the robot's frame, as formatted.
                assert "ref +0.300 m" in text and "ref +30.0°" in text
                assert shows("position", f"{state.x:+.3f} m", text)
                assert shows("yaw", f"{math.degrees(state.yaw):+.1f}°", text)
                assert shows("pitch", f"{math.degrees(state.pitch):+.2f}°  filtered", text)
                assert shows("", f"{math.degrees(state.accel_pitch):+.2f}°  raw", text)
                assert shows("L", f"{state.torque_left:+.2f}", text)
                assert shows("R", f"{state.torque_right:+.2f}", text)
                # A rate measured from what arrived (how much, depends on the load).
                assert number(r"state (\d+) Hz", text) > 0
                assert "goto: arrived at x 0.30 m" in text and "turn: done, yaw 30 deg" in text
                # The plots: the last 10 s of the robot's position, the goto in view.
                win = dash.history.window()
                assert win.x_m[-1] == pytest.approx(state.x, abs=0.02)
                assert win.x_m.min() < 0.05 and win.x_m.max() > 0.28
                lo, hi = dash.query_one("#position").y_range
                assert lo <= win.x_m.min() and win.x_m.max() <= hi
                assert "pitch deg" in text and "position m" in text

                # Too small for the plots: it says so and shows the values.
                await pilot.resize_terminal(60, 18)
                await shown(dash, "terminal 60x18 is too small for the plots", "ref +0.300 m")
                text = screen_text(dash)
                assert "terminal 60x18 is too small for the plots (need 80x24)" in text
                assert "pitch deg" not in text and "ref +0.300 m" in text
                # Too small for the panels: a summary of what matters most.
                await pilot.resize_terminal(34, 8)
                await shown(dash, "terminal 34x8 too small", "BALANCE")
                text = screen_text(dash)
                assert "terminal 34x8 too small" in text and "BALANCE" in text
                text, state = await frame(dash, watch)
                assert shows("x", f"{state.x:+.3f} m", text)
                assert shows("pitch", f"{math.degrees(state.pitch):+.2f}°", text)
                await pilot.resize_terminal(*FULL)
                await shown(dash, "pitch deg")
                obs.conn.unsubscribe(watch)
                await pilot.press("q")
            assert dash.return_code == 0 and dash.outcome.failure is None

        asyncio.run(run())
        # The consumer beside it got the same stream, and is closed once.
        assert consumers.close() == [] and extra.closed == 1
        # (The counts are of what arrived, however many this machine's speed allowed.)
        assert extra.fed >= dash.model.messages > 0


def test_drive_keys_move_turn_and_stop_the_robot(robot: Fixture, observe: Fixture) -> None:
    r = robot()
    obs = observe(r.url)
    balance(obs)
    with Session(r.url, command="test drive") as session:
        sub = session.subscribe()
        session.wait_robot()
        dash = open_dashboard(session, sub, drive=True, handle_signals=False)
        tx = dash.transmitter
        assert tx is not None
        remote = tx.remote

        async def run() -> None:
            async with dash.run_test(size=FULL) as pilot:
                # Each key held until the robot has done what it asks (the test's loop
                # and the robot share a loaded machine: no window of wall-clock time).
                before = obs.truth()
                # Forward at 0.5 of DRV_SPEED (0.15 m/s), straight.
                await hold_until(
                    dash,
                    "up",
                    lambda: obs.truth().x - before.x > 0.2 and "DRIVING" in screen_text(dash),
                )
                moved = obs.truth()
                assert abs(math.degrees(moved.yaw - before.yaw)) < 3.0

                # Left, forward kept: an arc (22.5 deg/s, left positive). A motion lapses
                # HOLD_S after its last key: should a loaded machine's test loop stall that
                # long between the keys, forward is pressed again, as a driver would.
                def arc_done() -> bool:
                    if tx.log and tx.log[-1][1].x == 0.0:
                        dash.post_message(events.Key("up", None))
                    return (
                        math.degrees(obs.truth().yaw - moved.yaw) > 20.0
                        and obs.truth().x - moved.x > 0.1
                    )

                await hold_until(dash, "a", arc_done)
                arc = obs.truth()
                # Right: the yaw turns back.
                await hold_until(dash, "d", lambda: math.degrees(obs.truth().yaw - arc.yaw) < -5.0)
                await pilot.press("space")  # stop: the sticks centre now, not HOLD_S later
                assert tx.log[-1][1].centred
                await shown(dash, "HOLDING")
                still = await asyncio.to_thread(
                    obs.wait_state, lambda s: abs(s.velocity) < 0.03, 60.0
                )
                assert still is not None and still.mode == m.BalanceMode.MANUAL

                # Speed keys: two steps up, shown in m/s from the robot's DRV_SPEED.
                await pilot.press("+", "+")
                assert remote.speed_m_s == pytest.approx(0.7 * 0.3)
                await shown(dash, "speed 0.21 m/s")
                await pilot.press("-")
                await pilot.press("]")
                assert remote.speed_fraction == pytest.approx(0.6)
                assert remote.turn_fraction == pytest.approx(0.6)

                # The dead-man: a held key, then none; no space, no q.
                states: list[Any] = []
                watch = obs.conn.subscribe(m.BalanceState)
                start = time.monotonic()

                def speed() -> float:
                    """The robot's reference speed over its last two states (m/s)."""
                    states.extend(item.msg for item in watch.drain())
                    if len(states) < 2 or states[-1].time_usec == states[-2].time_usec:
                        return 0.0
                    dt = (states[-1].time_usec - states[-2].time_usec) * 1e-6
                    return float(states[-1].x_ref - states[-2].x_ref) / dt

                def braked_and_still() -> bool:
                    """A send after the dead-man's time, and the reference, moved, then
                    still for the last second of the robot's clock."""
                    states.extend(item.msg for item in watch.drain())
                    if tx.last_key is None or tx.log[-1][0] < tx.last_key + HOLD_S:
                        return False
                    if len(states) < 2:
                        return False
                    end_s = states[-1].time_usec * 1e-6
                    if end_s - states[0].time_usec * 1e-6 < 1.5:
                        return False
                    last = {s.x_ref for s in states if s.time_usec * 1e-6 > end_s - 1.0}
                    return len(last) == 1 and states[0].x_ref not in last

                # Held until the reference has run at the remote's speed for 20 states.
                at_speed: list[bool] = []

                def ran_at_speed() -> bool:
                    at_speed.append(speed() >= remote.speed_m_s * 0.98)
                    return len(at_speed) >= 20 and all(at_speed[-20:])

                await hold_until(dash, "w", ran_at_speed)
                await until(braked_and_still, "braked to a stop and held still")
                obs.conn.unsubscribe(watch)
                sent = [(t, s) for t, s in tx.log if t >= start]
                assert tx.last_key is not None
                assert any(not s.centred for _t, s in sent)
                centred = next(t for t, s in sent if t > tx.last_key and s.centred)
                # Off centre up to HOLD_S after the last key, centred from the first send
                # after it on (judged on what was sent, however late the loop ran).
                due = tx.last_key + HOLD_S
                assert centred >= due
                assert centred == min(t for t, s in sent if t >= due)
                assert all(s.centred for t, s in sent if t >= due)
                # On the robot, in its own clock: the reference sped up to the remote's
                # speed, held it, then braked at DRV_ACCEL (0.5 m/s^2) to a stop.
                t = np.array([s.time_usec for s in states]) * 1e-6
                v = np.diff(np.array([s.x_ref for s in states], dtype=np.float64)) / np.diff(t)
                assert v.max() == pytest.approx(remote.speed_m_s, rel=0.02)
                last_full = int(np.flatnonzero(v >= v.max() * 0.999)[-1])
                stopped = last_full + int(np.flatnonzero(v[last_full:] == 0.0)[0])
                braking_s = t[stopped] - t[last_full + 1]
                assert braking_s == pytest.approx(v.max() / 0.5, abs=0.05)
                # And it holds there: the reference still for the last second, the robot
                # settling onto it, still in MANUAL with its sticks centred.
                end_s = states[-1].time_usec * 1e-6
                last = [s for s in states if s.time_usec * 1e-6 > end_s - 1.0]
                assert len({s.x_ref for s in last}) == 1
                assert states[-1].mode == m.BalanceMode.MANUAL
                assert abs(states[-1].x - states[-1].x_ref) < 0.1

                # b: the balance command, its outcome shown in the remote panel.
                await pilot.press("b")
                await shown(dash, "balance: accepted")
                assert obs.state().mode == m.BalanceMode.BALANCE
                await hold(dash, "up", 1.0)  # back into MANUAL, driving

                # The display crashes mid-drive (q and the signals are tested on a pty).
                def crash() -> None:
                    raise RuntimeError("the display crashed")

                # No key since: the dead-man centres the sticks HOLD_S after the last.
                await until(lambda: tx.log[-1][1].centred, "centred by the dead-man")
                dash.call_later(crash)
                await asyncio.sleep(1.0)

        with pytest.raises(RuntimeError, match="the display crashed"):
            asyncio.run(run())
        assert dash.return_code == 1
        # No key since: the dead-man has centred the sticks already ...
        assert tx.log[-1][1].centred
        # ... and what drive does when it ends, however: the sticks centred again, and
        # MANUAL left for BALANCE, with where the robot was left.
        said = stop_driving(session, tx, dash)
        assert said is not None and said.endswith("BALANCE")
    state = obs.wait_state(lambda s: s.mode == m.BalanceMode.BALANCE, 5.0)
    assert state is not None
    # Braked to a stand: the reference still for a second of the robot's time.
    still = obs.wait_still(10.0)
    assert still is not None and still.mode == m.BalanceMode.BALANCE
