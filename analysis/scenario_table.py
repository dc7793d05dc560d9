"""The paper's scenarios as a Markdown table, made from runs.

The README's table and docs/robot.md's are this module's output
(``groundstation sim scenarios --markdown``; a test runs the scenarios and compares), so
a change of the robot that moves a figure shows there. Each row says what its scenario
shows: the settling of a tilt, a pitch reference or a position step, the recovery from a
push, or the worst errors while holding; figures on the plant's truth, three
significant digits.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from analysis.metrics import ControlMetrics, control_metrics
from sim_robot.path_figures import PathMetrics, path_metrics
from sim_robot.scenarios import SCENARIOS, Scenario, run_scenario


@dataclass(frozen=True)
class ScenarioFigures:
    """A scenario run's figures: its control metrics, and its path's if it has one."""

    control: ControlMetrics
    path: PathMetrics | None = None


def scenario_metrics(
    overrides: Mapping[str, float] | None = None, seed: int = 0
) -> dict[str, ScenarioFigures]:
    """Every scenario run in lockstep with ``overrides`` (MAVLink name -> value) and
    ``seed``, measured on the plant's truth, by name."""
    metrics = {}
    for name in SCENARIOS:
        run = run_scenario(name, overrides=overrides, seed=seed)
        path = None
        if run.settings.path:
            truth = run.telemetry["BALANCE_TRUTH"]
            path = path_metrics(truth["north"], truth["east"], run.settings.path)
        metrics[name] = ScenarioFigures(control_metrics(run.telemetry, run.params), path)
    return metrics


def _g(value: float | None, scale: float = 1.0) -> str:
    return "never" if value is None else f"{value * scale:.3g}"


def result_text(scenario: Scenario, f: ScenarioFigures, *, short: bool = False) -> str:
    """What ``scenario``'s run ``f`` shows, in words (``short``: the figures alone, for a
    column beside the full text)."""
    s = scenario.settings
    m = f.control
    if m.fell:
        return f"fell after {_g(m.fell_after_s)} s"
    if f.path is not None:
        miss, rms = _g(f.path.max_waypoint_miss_m, 100), _g(f.path.cross_track_rms_m, 100)
        worst = _g(f.path.cross_track_max_m, 100)
        if short:
            return f"{miss} cm, {rms} cm"
        return (
            f"every point within {miss} cm, cross-track RMS {rms} cm (max {worst} cm),"
            f" max pitch {_g(m.max_abs_pitch_deg)} deg"
        )
    deg, cm = _g(m.pitch_band_deg), _g(m.position_band_m, 100)
    if s.push_force_n:
        after = None if m.pitch_settling_s is None else m.pitch_settling_s - s.push_at_s
        return f"max {_g(m.max_abs_pitch_deg)} deg, within {deg} deg {_g(after)} s after it"
    if s.pitch_ref_deg is not None:
        return f"within {deg} deg of {s.pitch_ref_deg:g} deg after {_g(m.pitch_settling_s)} s"
    if s.x_ref is not None:
        over = m.position_overshoot_m or 0.0
        settles = f"{_g(m.position_settling_s)} s, overshoot {_g(over, 100)} cm"
        share = f"({_g(over / abs(s.x_ref), 100)} %)"
        if short:
            return f"{settles} {share}"
        return f"within {cm} cm of {s.x_ref:g} m after {settles} {share}"
    if s.theta0_deg:
        if short:
            return f"{_g(m.pitch_settling_s)} s, {_g(m.position_settling_s)} s"
        return (
            f"pitch within {deg} deg after {_g(m.pitch_settling_s)} s, position within"
            f" {cm} cm after {_g(m.position_settling_s)} s, peak torque"
            f" {_g(m.peak_torque_nm)} N m"
        )
    pitch, position = _g(m.max_abs_pitch_deg), _g(m.max_abs_position_error_m, 100)
    if short:
        return f"{pitch} deg, {position} cm"
    return f"max pitch {pitch} deg, max position {position} cm"


def scenarios_markdown(
    metrics: Mapping[str, ScenarioFigures],
    beside: Mapping[str, ScenarioFigures] | None = None,
    beside_title: str = "",
) -> str:
    """The table of :func:`scenario_metrics`' runs; with ``beside``, a column of other runs
    (``beside_title`` its heading), left empty where the position loop is off and the
    two would be the same run."""
    head = "| scenario | setting | result |"
    rule = "|---|---|---|"
    if beside is not None:
        head += f" {beside_title} |"
        rule += "---|"
    lines = [head, rule]
    for name, scenario in SCENARIOS.items():
        row = f"| {name} | {scenario.description} | {result_text(scenario, metrics[name])} |"
        if beside is not None:
            loop_on = scenario.settings.pitch_ref_deg is None
            other = result_text(scenario, beside[name], short=True) if loop_on else ""
            row += f" {other} |" if other else " |"
        lines.append(row)
    return "\n".join(lines)
