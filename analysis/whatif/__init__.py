"""`log whatif`: a logged session replayed through an identified plant, with the logged
gains and with new ones, beside the log.

The plant is the log's parameters with the identified ``SIM_*`` values of a `log
identify` .parm. The first replay keeps the logged controller (its gains and its model):
it must reproduce the log (:data:`GOAL_PITCH_DEG`, :data:`GOAL_POSITION_M` RMS), which
shows the plant and the replayed inputs are the robot's. The second adds the .parm's
other values (the controller's model ``MDL_*``) and the caller's changes (``--set``).
Both are written as on-board logs and compared with the log as `log compare` does.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np

from analysis.compare import Run, run_of
from analysis.errors import BadValueError
from analysis.load import load_log
from analysis.outputs import atomic_output
from analysis.whatif.replay import params_with, replay, session_inputs
from protocol.errors import ParamError
from protocol.messages import StateFlags
from protocol.params import to_values
from sim_robot.params import PARAM_SPECS, RobotParams

#: A replay with the logged gains reproduces the log within these (RMS, motors on).
GOAL_PITCH_DEG: Final = 0.3
GOAL_POSITION_M: Final = 0.02
_KNOWN: Final = frozenset(s.name for s in PARAM_SPECS)


@dataclass(frozen=True)
class WhatIf:
    """The answer of :func:`whatif`."""

    log: str
    written: tuple[Path, Path]
    """The replays' logs: with the logged gains, with the new ones."""
    runs: list[Run]
    """The log, the replay with the logged gains, the replay with the new ones."""
    changes: dict[str, float]
    """What the second replay changes from the first (MAVLink names)."""
    rms_pitch_deg: float
    rms_position_m: float
    """The logged-gains replay against the log (estimates, motors on)."""
    from_s: float = 0.0
    """Where the replays start (robot time, s): 0 from boot, else the row a log that
    starts mid-session is joined at."""

    @property
    def reproduces(self) -> bool:
        return self.rms_pitch_deg <= GOAL_PITCH_DEG and self.rms_position_m <= GOAL_POSITION_M

    def as_dict(self) -> dict[str, Any]:
        return {
            "log": self.log,
            "written": [str(p) for p in self.written],
            "changes": self.changes,
            "from_s": self.from_s,
            "reproduction": {
                "rms_pitch_deg": self.rms_pitch_deg,
                "rms_position_m": self.rms_position_m,
                "goal_pitch_deg": GOAL_PITCH_DEG,
                "goal_position_m": GOAL_POSITION_M,
                "reproduces": self.reproduces,
            },
            "runs": [{"label": r.label, **r.metrics.as_dict()} for r in self.runs],
        }


def check_names(values: Mapping[str, float], what: str) -> None:
    """BadValueError naming the parameters of ``values`` this robot does not have."""
    unknown = sorted(n for n in values if n not in _KNOWN)
    if unknown:
        raise BadValueError(
            f"{what}: {', '.join(unknown)}: no such parameter of the plant; see `sim params`"
        )


def outputs_of(path: str | Path, out_dir: str | Path | None = None) -> tuple[Path, Path]:
    """Where the two replays of the log at ``path`` are written (beside it by default)."""
    p = Path(path)
    folder = Path(out_dir) if out_dir is not None else p.parent
    return folder / f"{p.stem}.whatif-logged.mcap", folder / f"{p.stem}.whatif-new.mcap"


def whatif(
    path: str | Path,
    identified: Mapping[str, float],
    changes: Mapping[str, float],
    *,
    out_dir: str | Path | None = None,
    seed: int | None = None,
) -> WhatIf:
    """Replay the log at ``path`` (see the module docstring). ``identified``: a .parm's
    values; ``changes``: the new gains (MAVLink names). Raises BadValueError for a name
    the robot lacks or a value out of range, MissingDataError for a log that cannot be
    replayed. ``seed``: the replays' sensor noise (default: the log's own seed, for a
    simulator's log that has one, else 0)."""
    check_names(identified, "--params")
    check_names(changes, "--set")
    log = load_log(path)
    plant = {k: v for k, v in identified.items() if k.startswith("SIM_")}
    others = {k: v for k, v in identified.items() if not k.startswith("SIM_")}
    try:
        logged = params_with(log.params, plant)
        new = params_with(log.params, plant, others, changes)
    except ParamError as exc:
        raise BadValueError(str(exc)) from None
    tel = log.telemetry()
    inputs = session_inputs(tel, logged)
    if seed is None:
        seed_text = log.info.get("seed", "0")
        seed = int(seed_text) if seed_text.isdigit() else 0
    runs_tel = [replay(inputs, logged, seed), replay(inputs, new, seed)]
    outs = outputs_of(path, out_dir)
    for out, run_tel, params, label in zip(
        outs, runs_tel, (logged, new), ("logged gains", "new gains"), strict=True
    ):
        _write(out, run_tel, params, Path(path).name, label)
    # The log's rows the replays cover (all of them for a log from boot).
    state = {k: np.asarray(v)[inputs.first_row :] for k, v in tel["BALANCE_STATE"].items()}
    on = (np.asarray(state["flags"], dtype=np.int64) & int(StateFlags.MOTORS_ON)) != 0
    rep = runs_tel[0]["BALANCE_STATE"]
    dp = (np.asarray(state["pitch"], dtype=float) - rep["pitch"])[on]
    dx = (np.asarray(state["x"], dtype=float) - rep["x"])[on]
    old_values, new_values = to_values(logged), to_values(new)
    diff = {k: v for k, v in new_values.items() if v != old_values[k]}
    label = f"{Path(path).name} (log)"
    runs = [
        run_of(log, label),
        run_of(load_log(outs[0]), "replay, logged gains"),
        run_of(load_log(outs[1]), "replay, new gains"),
    ]
    return WhatIf(
        log=str(path),
        written=outs,
        runs=runs,
        changes=diff,
        rms_pitch_deg=float(np.degrees(np.sqrt(np.mean(dp**2)))) if dp.size else float("nan"),
        rms_position_m=float(np.sqrt(np.mean(dx**2))) if dx.size else float("nan"),
        from_s=inputs.start.tick / logged.loop_rate_hz if inputs.start is not None else 0.0,
    )


def _write(out: Path, telemetry: Any, params: RobotParams, source: str, label: str) -> None:
    from sim_robot.onboard_log import open_onboard_log

    meta = {"mode": "lockstep", "scenario": f"whatif {label}", "replay_of": source}
    with atomic_output(out) as tmp, open_onboard_log(tmp, params, meta) as w:
        w.write_columns(telemetry)
