"""The identification's report card: estimates, intervals, what the log cannot pin down.

- Each fitted parameter: the controller's model of it (``MDL_*``), the estimate, a 95 %
  interval (``exp(+-1.96 sigma)`` of the log-space standard deviation, within the
  parameter's range) and, for a simulator's log, the plant it was run on.
- A parameter is pinned down when its interval lies within +-:data:`PIN_REL` of the
  estimate. One that is not is flagged with the reason, and the combinations of
  parameters the log does determine (the well-determined directions of the information
  matrix, written as products of powers) are shown beside it.
- The correlations between the estimates.
- Validation: the held-out end of the log replayed in closed loop through the identified
  plant (and through the controller's model for comparison), pitch and position against
  the logged ones.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

#: Half-width of the 95 % interval, relative, within which a parameter is pinned down.
PIN_REL: Final = 0.05
Z95: Final = 1.96

#: Why a pair of parameters cannot be told apart, when both are flagged (design notes
#: section 9).
PAIR_REASONS: Final = {
    frozenset(("SIM_MB", "SIM_L", "SIM_JB")): (
        "the pitch equation divided by M_b L leaves an effective length"
        " (J_B + M_b L^2) / (M_b L) and the torque's gain 1 / (M_b L): mass, centre-of-mass"
        " height and inertia separate only when one of them is given (weigh the body:"
        " --fix SIM_MB=KG) or the wheels are driven hard"
    ),
    frozenset(("SIM_MB", "SIM_L")): (
        "the torque moves the body through M_b L and its inertia about the axle, not"
        " through M_b and L apart: mass and centre-of-mass height separate only when one"
        " is given (weigh the body: --fix SIM_MB=KG) or the wheels are driven hard"
    ),
    frozenset(("SIM_MB", "SIM_MW")): (
        "the wheels' equation sees M_b + 3 M_w: body and wheel masses separate only when"
        " one is given (weigh them: --fix SIM_MW=KG)"
    ),
}


#: Absolute resolution below which a parameter whose value may be 0 counts as pinned
#: down whatever its relative interval (in its declared unit).
TOLERANCE: Final = {
    "SIM_FRIC_V": 0.002,
    "SIM_FRIC_C": 0.005,
    "SIM_IMU_PITCH": 0.1,
    "SIM_IMU_H": 0.005,
}


@dataclass(frozen=True)
class Estimate:
    """One fitted parameter (MAVLink name, declared units)."""

    name: str
    value: float
    lo: float
    hi: float
    sd: float
    """Standard deviation of the fit coordinate: relative (log space) or in the
    parameter's unit (a linear one); inf: not determined."""
    log_space: bool
    model_name: str | None
    model_value: float | None
    """The controller's model of it in the log (``MDL_*``), where there is one."""
    logged: float | None
    """The plant the log was run on, for a simulator's log (its truth), else None."""

    @property
    def half_width(self) -> float:
        """Half the 95 % interval, in the parameter's unit."""
        return 0.5 * (self.hi - self.lo) if math.isfinite(self.sd) else math.inf

    @property
    def half_width_rel(self) -> float:
        return self.half_width / abs(self.value) if self.value != 0.0 else math.inf

    @property
    def pinned(self) -> bool:
        if not math.isfinite(self.sd):
            return False
        return self.half_width_rel <= PIN_REL or self.half_width <= TOLERANCE.get(self.name, 0.0)

    def as_dict(self) -> dict[str, Any]:
        return {
            "value": self.value,
            "ci_95": [self.lo, self.hi],
            "half_width": self.half_width,
            "half_width_relative": self.half_width_rel,
            "pinned": self.pinned,
            "model_name": self.model_name,
            "model_value": self.model_value,
            "logged_plant": self.logged,
        }


@dataclass(frozen=True)
class Combination:
    """A product of powers of parameters and its relative uncertainty (1 sd)."""

    powers: dict[str, float]
    rel_sd: float

    def text(self) -> str:
        parts = []
        for name, pw in self.powers.items():
            parts.append(name if abs(pw - 1.0) < 0.005 else f"{name}^{pw:.2f}")
        return " * ".join(parts)

    def as_dict(self) -> dict[str, Any]:
        return {"powers": self.powers, "half_width_relative": Z95 * self.rel_sd}


@dataclass(frozen=True)
class Validation:
    """The held-out part replayed through a plant: RMS differences from the log."""

    start_s: float
    end_s: float
    rms_pitch_deg: dict[str, float]
    """By plant (``identified``, ``model``): the estimated pitch against the logged one."""
    rms_position_m: dict[str, float]
    time_s: NDArray[np.float64] = field(repr=False)
    logged: dict[str, NDArray[np.float64]] = field(repr=False)
    """``pitch`` (rad) and ``x`` (m) as logged over the held-out part."""
    predicted: dict[str, dict[str, NDArray[np.float64]]] = field(repr=False)
    """By plant, ``pitch`` and ``x`` as replayed."""

    def as_dict(self) -> dict[str, Any]:
        return {
            "held_out_s": [self.start_s, self.end_s],
            "rms_pitch_deg": self.rms_pitch_deg,
            "rms_position_m": self.rms_position_m,
        }


def estimates(
    names: Sequence[str],
    values: dict[str, float],
    cov_u: NDArray[np.float64],
    scales: dict[str, float | None],
    ranges: dict[str, tuple[float, float]],
    model: dict[str, tuple[str, float] | None],
    logged: dict[str, float | None],
) -> list[Estimate]:
    """The report card's rows from the fit's values and the covariance of its
    coordinates; ``scales``: None for a parameter fitted in log space, else its step."""
    out = []
    for i, name in enumerate(names):
        v = values[name]
        var = float(cov_u[i, i])
        sd = math.sqrt(var) if math.isfinite(var) and var >= 0 else math.inf
        lo_r, hi_r = ranges[name]
        scale = scales.get(name)
        if scale is None:
            half = min(Z95 * sd, 50.0)
            lo, hi = v * math.exp(-half), v * math.exp(half)
        else:
            sd = sd * scale
            lo, hi = v - Z95 * sd, v + Z95 * sd
        m = model.get(name)
        out.append(
            Estimate(
                name=name,
                value=v,
                lo=max(lo_r, lo),
                hi=min(hi_r, hi),
                sd=sd,
                log_space=scale is None,
                model_name=m[0] if m else None,
                model_value=m[1] if m else None,
                logged=logged.get(name),
            )
        )
    return out


def correlations(cov_u: NDArray[np.float64]) -> NDArray[np.float64]:
    """The correlation matrix of the estimates (NaN where undetermined)."""
    d = np.sqrt(np.where(np.isfinite(np.diag(cov_u)), np.diag(cov_u), np.nan))
    with np.errstate(invalid="ignore", divide="ignore"):
        c = cov_u / np.outer(d, d)
    np.fill_diagonal(c, 1.0)
    return np.asarray(np.clip(c, -1.0, 1.0))


def combinations(
    names: Sequence[str],
    info_u: NDArray[np.float64],
    flagged: Sequence[str],
    log_space: Sequence[str],
) -> tuple[list[Combination], list[Combination]]:
    """The combinations of the parameters fitted in log space (``log_space``) that the
    log determines and that involve a flagged one, and those it does not determine:
    eigenvectors of their information (the others eliminated), as products of powers
    normalised so that the largest power is 1."""
    keep = [i for i, n in enumerate(names) if n in log_space]
    flagged = [f for f in flagged if f in log_space]
    if not flagged or not keep:
        return [], []
    other = [i for i in range(len(names)) if i not in keep]
    a = info_u[np.ix_(keep, keep)]
    if other:
        b = info_u[np.ix_(keep, other)]
        c = info_u[np.ix_(other, other)]
        a = a - b @ np.linalg.pinv(c) @ b.T
    names = [names[i] for i in keep]
    lam, vec = np.linalg.eigh(0.5 * (a + a.T))
    good: list[Combination] = []
    bad: list[Combination] = []
    idx = [names.index(f) for f in flagged]
    for j in range(len(lam)):
        v = vec[:, j]
        if np.max(np.abs(v[idx])) < 0.2:
            continue
        big = v[np.argmax(np.abs(v))]
        powers = {n: float(x / big) for n, x in zip(names, v, strict=True) if abs(x / big) >= 0.05}
        sd = 1.0 / math.sqrt(lam[j]) / abs(big) if lam[j] > 0 else math.inf
        (good if Z95 * sd <= PIN_REL else bad).append(Combination(powers, sd))
    return good, bad


#: The combinations a balancing body's motion determines (design notes section 9), by
#: name: their parameters and the function of them (values by MAVLink name).
Combine = Callable[[Mapping[str, float]], float]
PHYSICAL: Final[dict[str, tuple[tuple[str, ...], Combine]]] = {
    "M_b L [kg m]": (("SIM_MB", "SIM_L"), lambda v: v["SIM_MB"] * v["SIM_L"]),
    "J_B + M_b L^2 [kg m^2]": (
        ("SIM_MB", "SIM_L", "SIM_JB"),
        lambda v: v["SIM_JB"] + v["SIM_MB"] * v["SIM_L"] ** 2,
    ),
    "M_b + 3 M_w [kg]": (("SIM_MB", "SIM_MW"), lambda v: v["SIM_MB"] + 3.0 * v["SIM_MW"]),
}


@dataclass(frozen=True)
class Derived:
    """A physical combination of the estimates, with its 95 % half-width (relative)."""

    name: str
    value: float
    half_width_rel: float
    logged: float | None

    def as_dict(self) -> dict[str, Any]:
        return {
            "value": self.value,
            "half_width_relative": self.half_width_rel,
            "logged_plant": self.logged,
        }


def derived(
    names: Sequence[str],
    values: dict[str, float],
    info_u: NDArray[np.float64],
    log_space: Sequence[str],
    logged: dict[str, float] | None,
) -> list[Derived]:
    """The :data:`PHYSICAL` combinations whose parameters are all fitted in log space,
    their uncertainty by the delta method on the information's pseudo-inverse (infinite
    when the combination has a part along a direction the log does not determine)."""
    out = []
    lam, vec = np.linalg.eigh(info_u)
    top = max(float(lam.max()), 1e-300)
    good = lam > top * 1e-12
    null = vec[:, ~good]
    cov = (vec[:, good] / lam[good]) @ vec[:, good].T
    for label, (needs, fn) in PHYSICAL.items():
        if not all(n in names and n in log_space for n in needs):
            continue
        v0 = fn(values)
        grad = np.zeros(len(names))
        for n in needs:
            step = 1e-6
            bumped = dict(values)
            bumped[n] = values[n] * math.exp(step)
            grad[names.index(n)] = (math.log(fn(bumped)) - math.log(v0)) / step
        if null.size and np.max(np.abs(grad @ null)) > 1e-3 * np.linalg.norm(grad):
            half = math.inf
        else:
            half = Z95 * math.sqrt(max(float(grad @ cov @ grad), 0.0))
        truth = None
        if logged is not None and all(n in logged for n in needs):
            truth = fn(logged)
        out.append(Derived(label, v0, half, truth))
    return out


def reasons(
    flagged: Sequence[Estimate], all_flagged: bool, excitation: dict[str, float]
) -> list[str]:
    """Why each flagged parameter is not pinned down, one line each."""
    out: list[str] = []
    if not flagged:
        return out
    if all_flagged:
        out.append(
            "the log excites the plant too little to pin anything down (pitch rate"
            f" {excitation['pitch_rate_rms_deg_s']:.2g} deg/s RMS, torque"
            f" {excitation['torque_rms_nm']:.2g} N m RMS over"
            f" {excitation['seconds']:.0f} s: a quiet hold); log a chirp"
            " (`groundstation sysid ...`, `sim scenario sysid`) or moves (goto steps)"
        )
    names = {e.name for e in flagged}
    used: set[str] = set()
    for pair, why in PAIR_REASONS.items():
        if pair <= names and not pair <= used:
            out.append(f"{' and '.join(sorted(pair))}: {why}")
            used |= pair
    for e in flagged:
        if e.name in used:
            continue
        out.append(
            f"{e.name}: +-{e.half_width:.3g} at 95 %: the log moves the plant too little"
            f" along it; give it with --fix {e.name}=VALUE (measured) or log more excitation"
            if math.isfinite(e.half_width)
            else f"{e.name}: the log does not determine it at all; give it with"
            f" --fix {e.name}=VALUE"
        )
    return out


def box_lines(rows: Sequence[Estimate]) -> list[str]:
    """The .parm comments that carry the 95 % box and the flagged parameters, read back
    by :func:`read_box`."""
    lines = []
    for e in rows:
        if e.pinned:
            lines.append(f"# box {e.name} {e.lo:.6g} {e.hi:.6g}")
        else:
            lines.append(f"# unpinned {e.name} {e.lo:.6g} {e.hi:.6g}")
    return lines


@dataclass(frozen=True)
class Box:
    """The identified parameters' 95 % box, as a .parm of `log identify` carries it."""

    ranges: dict[str, tuple[float, float]]
    """Pinned parameters: (low, high) of the 95 % interval."""
    unpinned: dict[str, tuple[float, float]]
    """Parameters the log could not pin down, with their (wide) intervals."""


def read_box(text: str) -> Box:
    """The box of a .parm's ``# box`` and ``# unpinned`` comments (none: an empty box)."""
    ranges: dict[str, tuple[float, float]] = {}
    unpinned: dict[str, tuple[float, float]] = {}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 5 and parts[0] == "#" and parts[1] in ("box", "unpinned"):
            try:
                lo, hi = float(parts[3]), float(parts[4])
            except ValueError:
                continue
            if math.isfinite(lo) and math.isfinite(hi) and lo <= hi:
                (ranges if parts[1] == "box" else unpinned)[parts[2]] = (lo, hi)
    return Box(ranges, unpinned)
