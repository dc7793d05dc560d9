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

from analysis.metrics import ControlMetrics, control_metrics
from sim_robot.scenarios import SCENARIOS, Scenario, run_scenario


def scenario_metrics(
    overrides: Mapping[str, float] | None = None, seed: int = 0
) -> dict[str, ControlMetrics]:
    """Every scenario run in lockstep with ``overrides`` (MAVLink name -> value) and
    ``seed``, measured on the plant's truth, by name."""
    metrics = {}
    for name in SCENARIOS:
        run = run_scenario(name, overrides=overrides, seed=seed)
        metrics[name] = control_metrics(run.telemetry, run.params)
    return metrics


def _g(value: float | None, scale: float = 1.0) -> str:
    return "never" if value is None else f"{value * scale:.3g}"


def result_text(scenario: Scenario, m: ControlMetrics, *, short: bool = False) -> str:
    """What ``scenario``'s run ``m`` shows, in words (``short``: the figures alone, for a
    column beside the full text)."""
    s = scenario.settings
    if m.fell:
        return f"fell after {_g(m.fell_after_s)} s"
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
    metrics: Mapping[str, ControlMetrics],
    beside: Mapping[str, ControlMetrics] | None = None,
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
