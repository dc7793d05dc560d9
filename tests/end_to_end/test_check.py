"""`groundstation check` against `sim serve`: a healthy robot (exit 0), a robot with a
stream switched off, the wrong signing key (or none for a robot that requires one) and a
lossy link (exit 1, each named), and nothing answering (exit 3).

One robot serves the module; the wrong key needs a signing robot of its own. The exit
statuses as a user sees them come from the command as a process; the findings from
:func:`groundstation.check.run_check`, the function the command prints.
"""

from __future__ import annotations

import json
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from bench.harness import Serve
from groundstation.check import CheckReport, run_check
from groundstation.session import Session
from protocol import messages as m
from protocol.client import Connection
from protocol.netem import Impairments, NetemProxy
from protocol.signing import write_key
from tests.end_to_end.conftest import run_gs


@pytest.fixture(scope="module")
def robot(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Serve]:
    served = Serve(errors=tmp_path_factory.mktemp("check") / "serve.stderr")
    yield served
    served.stop()


def _check(url: str, key: Path | None = None) -> CheckReport:
    with Session(url, key, command="check test") as session:
        return run_check(session)


def _wrong(report: CheckReport) -> list[str]:
    return [f"{f.area} {f.name}: {f.detail}" for f in report.wrong]


def test_a_healthy_robot_checks_out(robot: Serve) -> None:
    ran = run_gs(robot.url, "check", "--json")
    assert ran.code == 0, ran.out + ran.err
    report = json.loads(ran.out)
    assert report["exit_code"] == 0 and report["answered"]
    verdicts = {f["name"]: f["verdict"] for f in report["findings"]}
    # Every standard request answered, every motion probe refused, nothing moved.
    for name in ("AUTOPILOT_VERSION", "HOME_POSITION", "parameters", "BALANCE_GOTO (NaN position)"):
        assert verdicts[name] == "ok", report
    assert verdicts["exact replay and tuning (log refilter, log tune)"] == "ok"
    with Connection(robot.url) as conn:
        conn.wait_heartbeat(30)
        state = conn.subscribe(m.BalanceState).get(5.0).msg
    # It stood still: motors off, on its stand (the encoders' noise aside).
    assert state.mode == m.BalanceMode.IDLE and abs(state.x) < 1e-3


def test_a_stream_switched_off_is_named(robot: Serve) -> None:
    with Connection(robot.url) as conn:
        conn.wait_heartbeat(30)
        assert conn.command(m.Cmd.SET_MESSAGE_INTERVAL, m.Attitude.id, -1.0).accepted
        try:
            report = _check(robot.url)
        finally:
            assert conn.command(m.Cmd.SET_MESSAGE_INTERVAL, m.Attitude.id, 0.0).accepted
    assert report.exit_code == 1
    wrong = _wrong(report)
    assert len(wrong) == 1 and "ATTITUDE" in wrong[0] and "not sent" in wrong[0], wrong


def test_a_lossy_link_is_named(robot: Serve) -> None:
    host, port = robot.url.split(":")[1:]
    with NetemProxy((host, int(port)), Impairments(loss=0.3), seed=16) as proxy:
        report = _check(proxy.url)
    assert report.exit_code == 1
    wrong = _wrong(report)
    # The loss is what is wrong: replies it took are notes, and nothing else is wrong.
    assert len(wrong) == 1 and wrong[0].startswith("link loss: heavy loss"), wrong


def test_the_wrong_key_is_named(tmp_path: Path) -> None:
    robot_key, other_key = tmp_path / "robot.key", tmp_path / "other.key"
    write_key(robot_key)
    write_key(other_key)
    signed = Serve("--key", str(robot_key), errors=tmp_path / "serve.stderr")
    try:
        report = _check(signed.url, other_key)
        keyless = _check(signed.url)
    finally:
        signed.stop()
    assert report.exit_code == 1
    wrong = _wrong(report)
    assert wrong and wrong[0].startswith("link signing: ") and "another key" in wrong[0], wrong
    # Without a key the robot is heard but ignores every command: it requires signing.
    assert keyless.exit_code == 1
    wrong = _wrong(keyless)
    assert any(w.startswith("link signing: ") and "requires signing" in w for w in wrong), wrong


def test_nothing_answering_is_exit_3() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nothing listens there once closed
    ran = run_gs(f"udpout:127.0.0.1:{port}", "check")
    assert ran.code == 3, ran.out + ran.err
    assert "check: nothing answered" in ran.out
