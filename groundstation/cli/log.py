"""``groundstation log``: the analysis of recorded logs.

Each command is a thin shell over the analysis package; long work shows a progress bar
on stderr (a terminal only), so ``--json`` output on stdout stays clean. ``log view``
(:mod:`groundstation.cli.log_view`) shows a log in Rerun.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from groundstation.cli.paths import (
    InputFolder,
    check_distinct,
    check_figure,
    check_readable,
    check_writable,
    check_writable_folder,
)
from groundstation.cli.progress import progress_bar
from groundstation.cli.values import finite
from groundstation.errors import UsageError, kept_files, on_interrupt, report_errors
from groundstation.rerun.mode import OptionalRerunOption, RerunMode

app = typer.Typer(
    help="Analyse logs: info, summary, re-filtering, tuning, figures, export; the robot's"
    " on-board logs.",
    no_args_is_help=True,
)


def _echo_json(data: Any) -> None:
    typer.echo(json.dumps(data, indent=2, default=_json_default, allow_nan=False))


def _json_default(v: Any) -> Any:
    if hasattr(v, "item"):
        return v.item()
    if isinstance(v, Path):
        return str(v)
    raise TypeError(f"not JSON: {type(v).__name__}")


def _clean(v: Any) -> Any:
    """NaN and infinities as null, for strict JSON."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    return v


def _table(rows: list[list[str]]) -> list[str]:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]


JsonOption = Annotated[bool, typer.Option("--json", help="Print as JSON.")]
JoinOption = Annotated[
    Path | None,
    typer.Option(
        "--join",
        help="Another log of the same session (the robot's on-board log from `log download`"
        " and a recording), joined on robot time.",
    ),
]


def _joined(file: Path, join: Path | None, messages: Any) -> Any:
    """``file`` itself, or ``file`` and ``join`` read and joined on robot time."""
    if join is None:
        return file
    from analysis.load.joined import load_joined

    check_readable(join)
    return load_joined(file, join, messages)


# ---------------------------------------------------------------- info
@app.command("info")
@report_errors
def info(
    file: Annotated[Path, typer.Argument(help="An MCAP log.")],
    as_json: JsonOption = False,
) -> None:
    """Channels, counts, rates, duration, gaps, segments, parameters and source of a log."""
    from analysis.info import describe, log_info

    check_readable(file)
    with progress_bar(f"reading {file.name}") as bar:
        data = log_info(file, progress=bar)
    if as_json:
        _echo_json(_clean(data.as_dict()))
    else:
        for line in describe(data):
            typer.echo(line)


# ---------------------------------------------------------------- summary
@app.command("summary")
@report_errors
@on_interrupt(lambda: "nothing was written")
def summary(
    path: Annotated[Path, typer.Argument(help="An MCAP log, or a folder of them.")],
    as_json: JsonOption = False,
    out: Annotated[
        Path | None, typer.Option("--out", help="With a folder: the table's Parquet file.")
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option("--scheduler", help="With a folder: a Dask scheduler, tcp://HOST:PORT."),
    ] = None,
    workers: Annotated[
        int | None, typer.Option("--workers", min=1, help="With a folder: local worker processes.")
    ] = None,
    join: JoinOption = None,
) -> None:
    """Settling times, overshoot, errors while holding, torque use, falls, modes, loss.

    With a folder: one row per log, on Dask (local worker processes unless --scheduler),
    printed as a table and written as Parquet (--out, default DIR/summary.parquet)."""
    check_readable(path, folder=True)
    if path.is_dir() and join is not None:
        raise UsageError(f"--join {join}: give one log with it, not the folder {path}")
    if path.is_dir():
        from analysis.many import SUMMARY_COLUMNS, summarise_many

        _many(
            path,
            summarise_many,
            SUMMARY_COLUMNS,
            out or path / "summary.parquet",
            as_json,
            scheduler,
            workers,
            {},
        )
        return
    from analysis.summary import SUMMARY_MESSAGES, describe, summarise

    with progress_bar(f"reading {path.name}") as bar:
        source = _joined(path, join, SUMMARY_MESSAGES)
        found = summarise(source, progress=bar)
    if as_json:
        _echo_json(_clean(found.as_dict()))
    else:
        for line in describe(found):
            typer.echo(line)


_SHOWN = {
    "summary": (
        "log",
        "duration_s",
        "loss_percent",
        "falls",
        "pitch_settling_s",
        "position_settling_s",
        "max_abs_pitch_deg",
        "peak_torque_nm",
        "error",
    ),
    "tune": (
        "log",
        "samples",
        "KF_Q_ANGLE",
        "KF_Q_BIAS",
        "KF_R",
        "nis_mean",
        "rmse_logged_deg",
        "rmse_tuned_deg",
        "error",
    ),
}


def _many(
    folder: Path,
    run: Callable[..., list[dict[str, Any]]],
    columns: tuple[str, ...],
    out: Path,
    as_json: bool,
    scheduler: str | None,
    workers: int | None,
    extra: dict[str, Any],
) -> None:
    from analysis.many import check_scheduler, log_files, write_parquet

    check_writable(out, inputs=[InputFolder(folder, ".mcap")])
    if scheduler is not None:
        check_scheduler(scheduler)  # a malformed address before any log is read
    files = log_files(folder)
    with (
        on_interrupt(lambda: f"nothing was written ({out} is written when every log is done)"),
        progress_bar(f"{len(files)} logs on Dask") as bar,
    ):
        rows = run(folder, scheduler=scheduler, workers=workers, progress=bar, **extra)
    write_parquet(rows, columns, out)
    if as_json:
        _echo_json(_clean(rows))
        return
    kind = "tune" if "KF_R" in columns else "summary"
    shown = _SHOWN[kind]
    cells = [list(shown)]
    for r in rows:
        row = []
        for c in shown:
            v = r.get(c)
            if c == "log":
                v = str(Path(str(v)).relative_to(folder)) if str(v).startswith(str(folder)) else v
            row.append("-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v)))
        cells.append(row)
    for line in _table(cells):
        typer.echo(line)
    typer.echo(f"{len(rows)} logs; table written to {out}")


# ---------------------------------------------------------------- refilter
class KfComp(StrEnum):
    off = "0"
    on = "1"


@app.command("refilter")
@report_errors
@on_interrupt(lambda: "nothing was written (the log and the figure come after the re-filtering)")
def refilter(
    file: Annotated[Path, typer.Argument(help="An MCAP log with BALANCE_STATE.")],
    q_angle: Annotated[
        float | None,
        typer.Option(
            "--q-angle", callback=finite, help="KF_Q_ANGLE, deg^2/s (default: as logged)."
        ),
    ] = None,
    q_bias: Annotated[
        float | None,
        typer.Option(
            "--q-bias", callback=finite, help="KF_Q_BIAS, deg^2/s^3 (default: as logged)."
        ),
    ] = None,
    r: Annotated[
        float | None, typer.Option("--r", callback=finite, help="KF_R, deg^2 (default: as logged).")
    ] = None,
    kf_comp: Annotated[
        KfComp | None,
        typer.Option("--kf-comp", help="Acceleration compensation 0 or 1 (needs BALANCE_SENSORS)."),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Write the log with the re-filtered estimate (MCAP)."),
    ] = None,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Logged, re-filtered and true pitch (PNG).")
    ] = None,
    join: JoinOption = None,
    as_json: JsonOption = False,
) -> None:
    """Re-run the robot's Kalman filter on the logged sensor inputs.

    First the replay with the logged parameters (it must reproduce the logged estimate),
    then with the new Q, R (and KF_COMP): the error against truth where the log has it."""
    from analysis.refilter import LOG_MESSAGES, SENSOR_MESSAGES, check_noise, write_refiltered
    from analysis.refilter import refilter as run

    check_readable(file)
    check_distinct(("--out", out), ("--plot", plot))
    check_writable(out, inputs=[file])
    check_figure(plot, inputs=[file])
    for name, value in (("--q-angle", q_angle), ("--q-bias", q_bias), ("--r", r)):
        check_noise(name, value)
    with progress_bar(f"reading {file.name}") as bar:
        source = _joined(file, join, LOG_MESSAGES if kf_comp is None else SENSOR_MESSAGES)
        result = run(
            source,
            q_angle=q_angle,
            q_bias=q_bias,
            r=r,
            kf_comp=None if kf_comp is None else int(kf_comp.value),
            progress=bar,
        )
    written: list[Path] = []
    with on_interrupt(lambda: kept_files(written)):  # each file whole or not at all
        if out is not None:
            with progress_bar(f"writing {out.name}") as bar:
                written.append(write_refiltered(result, out, progress=bar))
        if plot is not None:
            from analysis.plots import refilter_figure

            written.append(refilter_figure(result, plot))
    data = result.summary()
    data["written"] = [str(p) for p in written]
    if as_json:
        _echo_json(_clean(data))
        return
    from analysis.info import counted

    rp = result.replay
    head = f"{file}: {data['samples']} samples in {counted(data['segments'], 'segment')};"
    if result.missing:
        typer.echo(f"{head} no tick-by-tick replay: {result.missing}")
    else:
        typer.echo(
            f"{head} replay with the logged parameters: max pitch difference"
            f" {rp.max_pitch_diff_rad:.2g} rad ({'exact' if rp.exact else 'NOT exact'};"
            f" {counted(rp.unexplained_restarts, 'unexplained restart')})"
        )
    if result.basis:
        typer.echo(f"replayed on {result.basis}")
    old, new = result.logged, result.new
    typer.echo(
        f"logged:      KF_Q_ANGLE {old.q_angle:.4g}  KF_Q_BIAS {old.q_bias:.4g}  KF_R {old.r:.4g} "
        f" KF_COMP {old.kf_comp}"
    )
    typer.echo(
        f"re-filtered: KF_Q_ANGLE {new.q_angle:.4g}  KF_Q_BIAS {new.q_bias:.4g}  KF_R {new.r:.4g} "
        f" KF_COMP {new.kf_comp}"
    )
    known = {k: v for k, v in result.rmse_deg.items() if math.isfinite(v)}
    if len(known) == 2:
        typer.echo(
            f"pitch RMSE against truth: logged {known['logged']:.4f} deg,"
            f" re-filtered {known['refiltered']:.4f} deg"
        )
    elif result.rmse_deg:
        typer.echo(
            "pitch RMSE against truth: no row has both the estimate and BALANCE_TRUTH"
            " at one robot time past the filter's settling"
        )
    else:
        typer.echo(
            "no BALANCE_TRUTH in the log; largest change of the estimate "
            f"{data['max_pitch_change_deg']:.4f} deg"
        )
    for p in written:
        typer.echo(f"wrote {p}")


# ---------------------------------------------------------------- tune
class Method(StrEnum):
    ml = "ml"
    als = "als"
    grid = "grid"


@app.command("tune")
@report_errors
@on_interrupt(lambda: "nothing was written (the figure and the .parm come after the fit)")
def tune(
    path: Annotated[Path, typer.Argument(help="An MCAP log, or a folder of them.")],
    method: Annotated[
        Method, typer.Option("--method", help="ml (default), als or grid.")
    ] = Method.ml,
    as_json: JsonOption = False,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="The likelihood surface (PNG).")
    ] = None,
    parm: Annotated[
        Path | None, typer.Option("--parm", help="Write the answer as a .parm file.")
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="With a folder: the table's Parquet file.")
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option("--scheduler", help="With a folder: a Dask scheduler, tcp://HOST:PORT."),
    ] = None,
    workers: Annotated[
        int | None, typer.Option("--workers", min=1, help="With a folder: local worker processes.")
    ] = None,
    join: JoinOption = None,
) -> None:
    """Estimate the filter's Q and R from a log: NIS, whiteness, error against truth.

    Prints the report card and the `param set` lines; --parm writes a .parm file for
    `param load` or MAVProxy. With a folder: one row per log on Dask, as for summary."""
    check_readable(path, folder=True)
    check_distinct(("--plot", plot), ("--parm", parm), ("--out", out))
    if path.is_dir():
        from analysis.many import TUNE_COLUMNS, tune_many

        _many(
            path,
            tune_many,
            TUNE_COLUMNS,
            out or path / "tune.parquet",
            as_json,
            scheduler,
            workers,
            {"method": method.value},
        )
        return
    from analysis.outputs import atomic_output
    from analysis.refilter import LOG_MESSAGES
    from analysis.tune import describe
    from analysis.tune import tune as run
    from analysis.tune.report import param_set_lines

    check_figure(plot, inputs=[path])
    check_writable(parm, inputs=[path])
    with progress_bar(f"reading {path.name}") as bar:
        source = _joined(path, join, LOG_MESSAGES)
        result = run(source, method.value, with_surface=plot is not None, progress=bar)
    written: list[Path] = []
    with on_interrupt(lambda: kept_files(written)):  # each file whole or not at all
        if plot is not None:
            from analysis.plots import tuning_figure

            written.append(tuning_figure(result, plot))
        if parm is not None:
            with atomic_output(parm) as tmp:
                tmp.write_text(result.parm())
            written.append(parm)
    if as_json:
        data = result.as_dict()
        data["parm"] = result.parm()
        data["written"] = [str(p) for p in written]
        _echo_json(_clean(data))
        return
    for line in describe(result):
        typer.echo(line)
    typer.echo("to use it:")
    for line in param_set_lines(result.values):
        typer.echo(f"  {line}")
    for p in written:
        typer.echo(f"wrote {p}")


# ---------------------------------------------------------------- compare, plot
@app.command("compare")
@report_errors
def compare(
    files: Annotated[list[Path], typer.Argument(help="MCAP logs (runs or re-filtered logs).")],
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Overlay of pitch and position (PNG).")
    ] = None,
    as_json: JsonOption = False,
    rerun: OptionalRerunOption = None,
) -> None:
    """Overlay runs or re-filterings: a table of their metrics, and a figure.

    With --rerun MODE the runs are overlaid in Rerun too: each under its own entity
    prefix /runs/NAME (the file's name), one plot per quantity with every run in its own
    colour, time counted from when each run's motors engaged. Without a display, spawn
    saves FIRST-compare.rrd beside the first log.
    """
    from analysis.compare import compare as run
    from analysis.compare import table_rows

    check_readable(*files)
    fallback = files[0].with_name(f"{files[0].stem}-compare.rrd")
    rrd = None if rerun is None else rerun.file(fallback)
    check_distinct(("--plot", plot), ("--rerun", rrd))
    check_figure(plot, inputs=files)
    check_writable(rrd, inputs=files)
    runs = run(files)
    if plot is not None:
        from analysis.plots import compare_figure

        compare_figure(runs, plot, title=f"{len(runs)} runs")
    if as_json:
        _echo_json(
            _clean(
                [
                    {"log": str(f), "label": r.label, **r.metrics.as_dict()}
                    for f, r in zip(files, runs, strict=True)
                ]
            )
        )
    else:
        for line in _table(table_rows(runs)):
            typer.echo(line)
        if plot is not None:
            typer.echo(f"wrote {plot}")
    if rerun is not None:
        _compare_in_rerun(files, rerun, fallback, err=as_json)  # stdout: one JSON document


def _compare_in_rerun(files: list[Path], rerun: RerunMode, fallback: Path, *, err: bool) -> None:
    from groundstation.cli.log_view import show
    from groundstation.rerun.compare import compare_blueprint, runs_of, send_runs
    from groundstation.rerun.offline import load_log
    from groundstation.rerun.sink import Sink

    logs = [load_log(f) for f in files]

    def send(sink: Sink) -> str:
        sent = send_runs(sink, logs)
        return f"rerun: {len(sent)} runs overlaid ({', '.join(sent)})"

    blueprint = compare_blueprint(runs_of(logs))
    show(rerun, blueprint, fallback, f"compare {len(files)} runs", send, err=err)


@app.command("plot")
@report_errors
def plot(
    file: Annotated[Path, typer.Argument(help="An MCAP log.")],
    out: Annotated[
        Path | None, typer.Option("--out", help="The figure (PNG); default FILE.png.")
    ] = None,
) -> None:
    """The paper's figure of a log: pitch (deg) above, position (m) below."""
    from analysis.load import load_log
    from analysis.plots.paper import log_figure

    target = out or file.with_suffix(".png")
    check_readable(file)
    check_figure(target, inputs=[file])
    with progress_bar(f"reading {file.name}") as bar:
        log = load_log(file, ("BALANCE_STATE", "BALANCE_TRUTH"), progress=bar)
    log.table("BALANCE_STATE")
    log_figure(log, target)
    typer.echo(f"wrote {target}")


# ---------------------------------------------------------------- export, import, recover
class Format(StrEnum):
    csv = "csv"
    parquet = "parquet"


@app.command("export")
@report_errors
def export(
    file: Annotated[Path, typer.Argument(help="An MCAP log.")],
    fmt: Annotated[Format, typer.Option("--format", help="csv or parquet.")],
    out: Annotated[Path, typer.Option("--out", help="Folder for one file per message type.")],
    messages: Annotated[
        list[str] | None, typer.Option("--message", help="Only this message type (repeatable).")
    ] = None,
) -> None:
    """Columnar export: a table per message type (OUT/<MESSAGE>.csv or .parquet)."""
    from analysis.export import export_log

    check_readable(file)
    check_writable_folder(out, inputs=[file], suffix=f".{fmt.value}")
    written = export_log(file, fmt.value, out, messages or None)
    for p in written:
        typer.echo(f"wrote {p}")


@app.command("import-tlog")
@report_errors
def import_tlog(
    file: Annotated[Path, typer.Argument(help="A MAVProxy / QGroundControl .tlog.")],
    out: Annotated[Path, typer.Option("--out", help="The MCAP log to write.")],
) -> None:
    """Convert a MAVProxy tlog into the project's MCAP layout (clock unix, raw frames)."""
    from analysis.tlog import import_tlog as run

    check_readable(file)
    check_writable(out, inputs=[file])
    with progress_bar(f"importing {file.name}") as bar:
        done = run(file, out, progress=bar)
    typer.echo(
        f"{done.source}: {done.messages} messages ({done.skipped} skipped), {done.params} "
        f"parameters -> {done.out}"
    )


@app.command("recover")
@report_errors
def recover(
    file: Annotated[Path, typer.Argument(help="A crashed or damaged MCAP recording.")],
    out: Annotated[Path, typer.Option("--out", help="Where to write the repaired log.")],
) -> None:
    """Rewrite a crashed recording whole: every complete chunk, a fresh summary."""
    from analysis.recover import recover as run
    from groundstation.errors import UsageError
    from protocol.errors import LogError

    check_readable(file)
    check_writable(out, inputs=[file])
    try:
        done = run(file, out)
    except LogError as exc:  # the reader's: not MCAP at all, a file it cannot use
        raise UsageError(str(exc)) from None
    typer.echo(done.describe())
    for p in done.problems:
        typer.echo(f"  {p}")


def _register_view() -> None:
    from groundstation.cli import log_identify, log_robot, log_view

    log_view.register(app)
    log_identify.register(app)
    log_robot.register(app)


_register_view()
