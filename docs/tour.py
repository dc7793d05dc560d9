"""``make figures``: the README's five-minute tour, run as a user runs it.

Every step is the ``groundstation`` command the README shows, run as its own process:

1. ``sim scenario fig14 --plot``: the paper's 2 m step in lockstep;
2. ``sim sweep``: the robustness map over body height and mass;
3. ``sim serve`` on loopback UDP, ``record`` in another process, and a session of
   commands (balance, forward, turn, goto, status);
4. ``log summary`` and ``log plot`` of that recording;
5. ``sim scenario fig15 --out``: two minutes of holding still, logged on board at the loop
   rate; ``log tune --plot --parm`` of it and ``log refilter --plot`` with the tuned values.

The figures go to ``docs/tour/``, with each command's output as ``docs/tour/NAME.txt`` (what
the README quotes); the logs to ``out/tour/``. Exit status 0 when every command succeeded,
else the failing command and its stderr on one line.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

from groundstation.errors import GroundstationError

ROOT = Path(__file__).resolve().parent.parent
FIGURES = Path("docs") / "tour"
OUT = Path("out") / "tour"
COMMAND_S = 120.0


class TourError(Exception):
    pass


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "groundstation.cli", *args]


def run(*args: str, url: str | None = None, keep: str | None = None) -> str:
    """Run ``groundstation ARGS`` (through ``--connect url``), echo it and its output; with
    ``keep``, also save ``$ command`` and the output to ``docs/tour/KEEP.txt``."""
    shown = "groundstation " + " ".join(shlex.quote(a) for a in args)
    print(f"$ {shown}", flush=True)
    argv = _cli("--connect", url, *args) if url else _cli(*args)
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=COMMAND_S)
    out = proc.stdout
    print(out, end="", flush=True)
    if proc.returncode != 0:
        raise TourError(f"`{shown}` exited {proc.returncode}: {proc.stderr.strip()}")
    if keep:
        (ROOT / FIGURES / f"{keep}.txt").write_text(f"$ {shown}\n{out}")
    return proc.stdout


def lockstep() -> None:
    run("sim", "scenario", "fig14", "--plot", str(FIGURES / "fig14.png"), keep="fig14")
    run(
        "sim", "sweep", "fig15",
        "--grid", "SIM_L=0.1:0.9:9", "--grid", "SIM_MB=3:15:5", "--seeds", "5",
        "--plot", str(FIGURES / "sweep.png"),
        keep="sweep",
    )  # fmt: skip


def session(recording: Path) -> None:
    from groundstation.demo import Demo
    from protocol.links import reaching_url

    demo = Demo(ROOT / OUT)  # its way of starting and stopping long-running commands
    try:
        banner = demo.start(
            "sim-serve", _cli("sim", "serve", "--listen", "udpin:127.0.0.1:0"), "serving on"
        )
        where = re.search(r"serving on (\S+)", banner)
        assert where is not None
        url = reaching_url(where.group(1))
        demo.start("record", _cli("--connect", url, "record", str(recording)), "recording")
        run("balance", "--wait", url=url, keep="balance")
        run("forward", "--distance", "0.5", "--wait", url=url)
        run("turn", "left", "--angle", "90", "--wait", url=url)
        run("back", "--distance", "0.3", "--wait", url=url)
        run("turn", "right", "--angle", "45", "--rate", "90", "--wait", url=url)
        run("goto", "0.8", "--wait", url=url, keep="goto")
        run("goto", "-0.4", "--speed", "0.6", "--wait", url=url)
        run("goto", "0", "--wait", url=url)
        run("status", url=url, keep="status")
        demo.stop("record")
    finally:
        demo.stop_all()


def analyse(recording: Path) -> None:
    run("log", "summary", str(recording), keep="summary")
    run("log", "plot", str(recording), "--out", str(FIGURES / "session.png"))


def retune() -> None:
    """Two minutes of holding still on the DC motors with sensor noise, the on-board log
    at the loop rate: tuned, then re-filtered with what the tuning found."""
    log, parm, refit = OUT / "hold.mcap", OUT / "kf.parm", OUT / "refit.mcap"
    run("sim", "scenario", "fig15", "--duration", "120", "--out", str(log))
    run("log", "tune", str(log), "--plot", str(FIGURES / "tune.png"), "--parm", str(parm),
        keep="tune")  # fmt: skip
    tuned = dict(
        line.split()[:2]
        for line in (ROOT / parm).read_text().splitlines()
        if line.strip() and not line.startswith("#")
    )
    run(
        "log", "refilter", str(log),
        "--q-angle", tuned["KF_Q_ANGLE"], "--q-bias", tuned["KF_Q_BIAS"], "--r", tuned["KF_R"],
        "--out", str(refit), "--plot", str(FIGURES / "refilter.png"),
        keep="refilter",
    )  # fmt: skip


def main() -> int:
    os.chdir(ROOT)  # the paths shown are the repository's
    (ROOT / FIGURES).mkdir(parents=True, exist_ok=True)
    (ROOT / OUT).mkdir(parents=True, exist_ok=True)
    try:
        lockstep()
        recording = OUT / "session.mcap"
        session(recording)
        analyse(recording)
        retune()
    except (TourError, GroundstationError) as exc:
        print(f"tour: {exc}", file=sys.stderr)
        return 1
    print(f"figures and outputs in {FIGURES}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
