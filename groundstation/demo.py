"""``groundstation demo``: the product end to end, in one run of well under two minutes.

Each step is one function of :class:`Demo`, run in the order of :data:`STEPS`:

1. the paper's scenarios in lockstep: on-board logs, figures, metrics;
2. the simulator, ``sim serve`` on loopback UDP with its on-board log, in its own process;
3. ``groundstation record --rerun MODE`` in its own process, as in a second terminal:
   the session recorded, and streamed to Rerun (spawn, the default, saves
   ``recording.rrd`` beside the recording when there is no display);
4. a scripted session through the CLI's own commands, each its own process as a user
   types them: balance, a parameter change, forward, turn, back, goto 0.8, status, stop
   and ``sim reset``;
5. the recorder (and its Rerun stream) and the simulator stopped, the recording read
   back;
6. the recording analysed: its summary, and a re-filtering with tuned Q and R; then
   where every file is.

A later step is one more function in STEPS.
"""

from __future__ import annotations

import json
import math
import re
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import typer

from groundstation.errors import GroundstationError
from groundstation.rerun.mode import SPAWN, RerunMode

#: How long a process of the demo may take to start (s): the first run compiles the
#: simulator's core.
START_S = 120.0
COMMAND_S = 60.0


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "groundstation.cli", *args]


@dataclass
class Demo:
    """What the steps share: the output folder, the robot's URL, the running processes."""

    out: Path
    rerun: RerunMode = SPAWN
    url: str = ""
    files: dict[str, Path] = field(default_factory=dict)
    processes: dict[str, subprocess.Popen[str]] = field(default_factory=dict)

    # -- helpers -----------------------------------------------------------------------------

    def command(self, *args: str) -> str:
        """Run ``groundstation --connect URL ARGS`` as a user would, printing it and its output."""
        typer.echo(f"   $ groundstation {' '.join(args)}")
        proc = subprocess.run(
            _cli("--connect", self.url, *args), capture_output=True, text=True, timeout=COMMAND_S
        )
        for line in proc.stdout.splitlines():
            if not line.startswith("  "):  # progress lines are for a terminal
                typer.echo(f"     {line}")
        if proc.returncode != 0:
            raise GroundstationError(
                f"demo: `groundstation {' '.join(args)}` exited {proc.returncode}:"
                f" {proc.stderr.strip()}"
            )
        return proc.stdout

    def start(self, name: str, args: list[str], banner: str) -> str:
        """Start a long-running process and return its first line once it shows ``banner``."""
        log = self.out / f"{name}.log"
        with open(log, "w") as err:
            proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=err, text=True)
        self.processes[name] = proc
        line = self.next_line(name)
        if banner not in line:
            raise GroundstationError(f"demo: {name} did not start: {log.read_text().strip()}")
        return line.strip()

    def next_line(self, name: str, timeout: float = START_S) -> str:
        """The next line a started process prints ("" if none comes within ``timeout``)."""
        proc = self.processes[name]
        assert proc.stdout is not None
        ready, _, _ = select.select([proc.stdout], [], [], timeout)
        return proc.stdout.readline().strip() if ready else ""

    def stop(self, name: str) -> None:
        """Stop a started process with SIGINT, as Ctrl-C would, and wait for it."""
        proc = self.processes.pop(name, None)
        if proc is None:
            return
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate(timeout=5)
        for line in (out or "").splitlines():
            typer.echo(f"     {line}")

    def stop_all(self) -> None:
        for name in list(self.processes):
            self.stop(name)

    # -- the steps ---------------------------------------------------------------------------

    def scenarios(self) -> None:
        """The paper's scenarios in lockstep: on-board logs, figures, metrics."""
        from analysis.metrics import control_metrics
        from analysis.plots import pitch_position_figure
        from sim_robot.onboard_log import write_scenario_log
        from sim_robot.scenarios import run_scenario

        typer.echo("1. The paper's scenarios, in lockstep")
        for name in ("fig11", "fig14", "fig17"):
            run = run_scenario(name, seed=0)
            log, png = self.out / f"{name}.mcap", self.out / f"{name}.png"
            write_scenario_log(log, run)
            title = f"{name}: {run.scenario.description}"
            pitch_position_figure(run.telemetry, png, title=title)
            self.files[f"{name} on-board log"] = log
            self.files[f"{name} figure"] = png
            metrics = control_metrics(run.telemetry, run.params)
            typer.echo(
                f"   {title}\n      pitch settles in {metrics.pitch_settling_s} s, position in"
                f" {metrics.position_settling_s} s, peak torque"
                f" {metrics.peak_torque_nm or 0.0:.1f} N m"
            )

    def serve(self) -> None:
        """The real-time simulator in its own process, on a port the system chooses."""
        from protocol.links import reaching_url

        typer.echo("2. The simulator: groundstation sim serve, on loopback UDP")
        onboard = self.out / "onboard.mcap"
        banner = self.start(
            "sim-serve",
            _cli("sim", "serve", "--listen", "udpin:127.0.0.1:0", "--log", str(onboard)),
            "serving on",
        )
        where = re.search(r"serving on (\S+)", banner)
        assert where is not None
        self.url = reaching_url(where.group(1))
        self.files["the robot's on-board log"] = onboard
        typer.echo(f"   {banner}; the ground station reaches it at {self.url}")

    def record(self) -> None:
        """``groundstation record --rerun MODE`` in its own process, as in a second
        terminal: the session recorded and streamed to Rerun."""
        typer.echo("3. Recording, and streaming to Rerun, in another process")
        recording = self.out / "recording.mcap"
        args = ["record", str(recording), "--rerun", str(self.rerun)]
        banner = self.start("record", _cli("--connect", self.url, *args), "recording")
        self.files["the ground station's recording"] = recording
        typer.echo(f"   $ groundstation {' '.join(args)}\n     {banner}")
        where = self.next_line("record")  # where the Rerun stream goes, or why it cannot
        if where:
            typer.echo(f"     {where}")
        saved = re.match(r"rerun: saving to (\S+\.rrd)$", where)
        if saved:
            self.files["the session in Rerun"] = Path(saved.group(1))
        elif not where.startswith("rerun: "):
            warning = (self.out / "record.log").read_text().strip()
            typer.echo(f"     {warning or 'rerun: no word on the stream'}")

    def session(self) -> None:
        """The scripted session, through the CLI's own commands."""
        typer.echo("4. A session from the command line, while recording")
        self.command("balance", "--wait")
        self.command("param", "set", "KF_R", "0.2")
        self.command("forward", "--distance", "0.5", "--wait")
        self.command("turn", "left", "--angle", "90", "--wait")
        self.command("back", "--distance", "0.3", "--wait")
        self.command("goto", "0.8", "--wait")
        self.command("status")
        self.command("stop")
        time.sleep(1.0)  # motors off: the robot tips over onto the floor
        self.command("sim", "reset")

    def finish(self) -> None:
        """Stop the recorder and the simulator; read the recording back; list the files."""
        from protocol.log import read_log
        from protocol.messages import BalanceMode

        typer.echo("5. Stopped, and read back")
        self.stop("record")
        self.stop("sim-serve")
        recording = self.files["the ground station's recording"]
        log = read_log(recording, {"BALANCE_STATE": ("mode", "x", "yaw")})
        state = log.table("BALANCE_STATE").columns
        modes = state["mode"]
        balancing = [i for i, mode in enumerate(modes.tolist()) if mode == BalanceMode.BALANCE]
        last = balancing[-1] if balancing else len(modes) - 1
        summary = {
            "messages": sum(log.counts().values()),
            "raw_frames": log.raw_frames,
            "held_at_x_m": round(float(state["x"][last]), 3),
            "held_at_yaw_deg": round(math.degrees(float(state["yaw"][last])), 1),
        }
        typer.echo("   " + json.dumps(summary))

    def analyse(self) -> None:
        """The recording's summary, then a re-filtering of it with tuned Q and R."""
        from analysis.recipes import refiltering_of_recording, summary_of_recording

        recording = self.files["the ground station's recording"]
        typer.echo(f"6. The recording analysed: groundstation log summary {recording.name}")
        for line in summary_of_recording(recording).lines:
            typer.echo(f"   {line}")
        typer.echo("7. Re-filtered with tuned Q and R: groundstation log tune, log refilter")
        shown = refiltering_of_recording(recording, self.out)
        for line in shown.lines:
            typer.echo(f"   {line}")
        for path in shown.written:
            self.files[f"re-filtering ({path.suffix[1:]})"] = path

    def where(self) -> None:
        """Every file the demo wrote."""
        typer.echo("Where everything is:")
        width = max(len(k) for k in self.files)
        for what, path in self.files.items():
            size = path.stat().st_size if path.exists() else 0
            typer.echo(f"   {what:<{width}}  {path} ({size / 1024:.0f} KiB)")


#: The demo's steps, in order; each takes the Demo and prints what it did.
STEPS: list[Callable[[Demo], None]] = [
    Demo.scenarios,
    Demo.serve,
    Demo.record,
    Demo.session,
    Demo.finish,
    Demo.analyse,
    Demo.where,
]


def run_demo(out: Path, rerun: RerunMode = SPAWN) -> None:
    """Run every step of the demo, writing its files into ``out`` and streaming the
    session to ``rerun``; processes it started are stopped whatever happens."""
    out.mkdir(parents=True, exist_ok=True)
    demo = Demo(out.resolve(), rerun)
    start = time.monotonic()
    try:
        for step in STEPS:
            step(demo)
    finally:
        demo.stop_all()
    typer.echo(f"Demo done in {time.monotonic() - start:.0f} s.")
