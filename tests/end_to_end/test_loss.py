"""The ground station's commands through a lossy link: `sim serve` behind `python -m
protocol.netem` (20 % and 40 % loss each way, 50 ms of jitter, 5 % duplicates), each
command a `groundstation` process, as a user on a bad radio link runs them.

A passive observer on a clean link (bench/loss.py's Watcher: it sends no heartbeat, so
it cannot keep the robot's link-loss failsafe quiet) is the check: the robot's own
telemetry and texts. Each turn is by 10 deg at 360 deg/s, relative to the reference: a
turn run twice shows as 10 deg too many or as a yaw that is no multiple of 10. The netem
seed is printed.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from bench import loss as bench_loss
from protocol import messages as m
from protocol.endpoint import Endpoint
from protocol.links import open_link
from protocol.services import float32
from sim_robot.params import PARAM_SPECS

Fixture = Callable[..., Any]
DEG = math.pi / 180.0
#: Commands run through the lossy link, each a process, and how long status watches it.
TURNS, SETS, STATUS_S = 6, 5, 12.0


# bench/loss.py's Watcher: the robot seen on a clean, heartbeat-free link.
Watcher = bench_loss.Watcher


@pytest.fixture
def passive() -> Iterator[Callable[[str], Any]]:
    made: list[Any] = []

    def make(url: str) -> Any:
        o = Watcher(url)
        made.append(o)
        return o

    yield make
    for o in made:
        o.stop()


@pytest.mark.slow
@pytest.mark.parametrize("loss", [20, 40])
def test_commands_params_and_status_through_a_lossy_link(
    robot: Fixture,
    gs: Fixture,
    spawn: Fixture,
    netem: Callable[..., Any],
    passive: Fixture,
    seed: int,
    loss: int,
) -> None:
    r = robot()
    watch = passive(r.url)
    impairments = ("--loss", str(loss), "--jitter", "50", "--duplicate", "5")
    link = netem(r.url, *impairments, "--seed", str(seed))
    url = link.url

    # The whole parameter list.
    ran = gs(url, "param", "list", "--json")
    listed = json.loads(ran.ok())
    assert sorted(row["name"] for row in listed) == sorted(s.name for s in PARAM_SPECS)
    print(f"loss {loss} %: param list in {ran.seconds:.1f} s (process start included)")

    # Status watches from another terminal while the commands run.
    status = spawn(url, "status", "--json", "--watch", "--interval", "1")
    status_from = time.monotonic()
    kernel_from = _kernel_udp_drops()

    # Commands: each acknowledged, each run exactly once.
    gs(url, "balance", "--wait").ok()
    for k in range(TURNS):
        ran = gs(url, "turn", "left", "--angle", "10", "--rate", "360")
        assert ran.ok().strip() == "turn: accepted", k
    end = time.monotonic() + 10
    while len(watch.turns_done()) < TURNS and time.monotonic() < end:
        time.sleep(0.05)
    time.sleep(0.5)  # a turn run twice would show by now
    assert watch.turns_done() == [f"turn: done, yaw {10 * (k + 1)} deg" for k in range(TURNS)]
    assert watch.latest().yaw_ref == pytest.approx(10 * TURNS * DEG, abs=1e-3)

    # Sets: each verified; a refused one says why and changes nothing.
    values = [0.2 + 0.01 * k for k in range(SETS)]
    for value in values:
        out = gs(url, "param", "set", "DRV_SPEED", f"{value:g}").ok()
        assert out.startswith(f"DRV_SPEED {value:g} "), out
    refused = gs(url, "param", "set", "DRV_SPEED", "9")
    assert refused.code == 1 and "outside the range" in refused.one_error()
    assert watch.param("DRV_SPEED") == float32(values[-1])
    assert float(gs(url, "param", "get", "DRV_SPEED").ok().split()[1]) == pytest.approx(
        float32(values[-1]), rel=1e-6
    )

    # Status reports the loss the link has, within 3.5 standard deviations of a binomial
    # draw at that rate over the frames it saw (about 3,400 in 12 s on an idle machine;
    # the bound follows however many a loaded one carried).
    time.sleep(max(0.0, status_from + STATUS_S - time.monotonic()))
    assert status.finish() == 0
    last = json.loads(status.text().splitlines()[-1])["link"]
    seen = last["frames"] + last["lost"]
    print(f"loss {loss} %: status reports {last['loss_percent']:.1f} % of {seen} frames")
    assert seen > 0
    # Beyond the link's draw, a loaded machine's kernel may drop datagrams whose socket
    # buffer was full (counted machine-wide, so an upper bound of what this test lost so).
    kernel = 100 * (_kernel_udp_drops() - kernel_from) / seen
    assert -_sigmas(loss, seen) <= last["loss_percent"] - loss <= _sigmas(loss, seen) + kernel

    assert not watch.fell
    assert watch.worst_pitch_deg < 3.0
    print(f"loss {loss} %: worst pitch {watch.worst_pitch_deg:.2f} deg")
    summary = link.stop()
    print(summary)
    # Towards the clients: tens of thousands of datagrams, dropped at the rate asked.
    down = re.search(
        r"down \(to the clients\): (\d+) received, \d+ dropped \(([0-9.]+) %\)", summary
    )
    assert down and int(down.group(1)) > 0
    assert abs(float(down.group(2)) - loss) <= _sigmas(loss, int(down.group(1)))


def _kernel_udp_drops() -> int:
    """The datagrams this machine's kernel dropped for full receive buffers so far (0
    where the kernel does not say)."""
    snmp = Path("/proc/net/snmp")
    if not snmp.exists():
        return 0
    rows = [ln.split() for ln in snmp.read_text().splitlines()]
    names, values = [r for r in rows if r[0] == "Udp:"][:2]
    return int(values[names.index("RcvbufErrors")])


def _sigmas(loss_percent: float, n: int) -> float:
    """3.5 standard deviations, in percentage points, of the loss drawn over ``n``
    frames at ``loss_percent``: how far a correct count can stray by chance."""
    p = loss_percent / 100
    return 3.5 * 100 * math.sqrt(p * (1 - p) / n)


def test_a_command_is_a_sign_of_life_for_the_link_loss_failsafe(
    robot: Fixture, gs: Fixture
) -> None:
    """A ground station whose heartbeats were lost for longer than FS_GCS_TIMEOUT, and
    whose command gets through, is there: the command runs (ArduPilot counts its ground
    station's traffic the same way)."""
    r = robot("--set", "FS_GCS_TIMEOUT=1.5")
    gs(r.url, "balance", "--wait").ok()  # its heartbeats armed the failsafe; now silence
    time.sleep(2.5)
    sender = Endpoint(open_link(r.url), 255, 190)  # sends no heartbeat, only the command
    try:
        sender.send(m.CommandLong(1, 1, m.Cmd.TURN, 0, 10, 360, 0, 0, 0, 0, 0))
        end = time.monotonic() + 10
        acks: list[Any] = []
        while not acks and time.monotonic() < end:
            acks = [x for _, x in sender.poll(0.1) if isinstance(x, m.CommandAck)]
    finally:
        sender.link.close()
    assert acks and acks[0].result == m.Result.ACCEPTED
