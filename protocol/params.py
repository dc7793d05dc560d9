"""Parameter declarations shared by the robot's table and the parameter protocol.

A parameter is declared once, as a field of a frozen dataclass made with :func:`param`.
The same declaration gives the default, the validation, the MAVLink parameter table,
``sim params``, the CLI's ``--set`` and the log's metadata.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

from protocol.errors import ParamError

MAX_NAME_LEN = 16

Kind = Literal["float", "int"]


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: MAVLink name (<= 16 characters), default, unit, range, meaning."""

    name: str
    default: float
    unit: str
    minimum: float
    maximum: float
    description: str
    kind: Kind = "float"

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= MAX_NAME_LEN:
            raise ValueError(f"parameter name {self.name!r} must have 1 to 16 characters")
        if not self.minimum <= self.default <= self.maximum:
            raise ValueError(f"{self.name}: default {self.default} outside its range")

    def check(self, value: float) -> float:
        """Return ``value`` as stored (an int parameter is rounded), or raise ParamError."""
        if not math.isfinite(value):
            raise ParamError(f"{self.name}: {value} is not a finite number")
        if self.kind == "int":
            if value != round(value):
                raise ParamError(f"{self.name}: {value} is not a whole number")
            value = float(round(value))
        if not self.minimum <= value <= self.maximum:
            raise ParamError(f"{self.name}: {value:g} is outside the range {self.describe_range()}")
        return value

    def describe_range(self, *, with_unit: bool = True) -> str:
        """``min .. max`` and the unit, as every listing and error shows a range."""
        unit = f" {self.unit}" if self.unit and with_unit else ""
        return f"{self.minimum:g} .. {self.maximum:g}{unit}"


def param(
    name: str,
    default: float,
    unit: str,
    minimum: float,
    maximum: float,
    description: str,
    kind: Kind = "float",
) -> Any:
    """A dataclass field that is also a MAVLink parameter."""
    spec = ParamSpec(name, float(default), unit, float(minimum), float(maximum), description, kind)
    value: float | int = int(default) if kind == "int" else float(default)
    return dataclasses.field(default=value, metadata={"param": spec})


T = TypeVar("T")


def specs_of(cls: type[Any]) -> list[ParamSpec]:
    """The ParamSpecs of a dataclass declared with :func:`param`, in declaration order."""
    return [f.metadata["param"] for f in dataclasses.fields(cls) if "param" in f.metadata]


def _field_names(cls: type[Any]) -> dict[str, str]:
    return {
        f.metadata["param"].name: f.name for f in dataclasses.fields(cls) if "param" in f.metadata
    }


def to_values(obj: Any) -> dict[str, float]:
    """The MAVLink name -> value map of a params dataclass instance."""
    return {name: float(getattr(obj, attr)) for name, attr in _field_names(type(obj)).items()}


def from_values(cls: type[T], values: Mapping[str, float], base: T | None = None) -> T:
    """Build ``cls`` from MAVLink names -> values (validated); others from ``base`` or defaults."""
    names = _field_names(cls)
    specs = {s.name: s for s in specs_of(cls)}
    changes: dict[str, Any] = {}
    for name, value in values.items():
        spec = specs.get(name)
        if spec is None:
            raise ParamError(unknown_message(name, specs))
        checked = spec.check(float(value))
        changes[names[name]] = int(checked) if spec.kind == "int" else checked
    if base is None:
        return cls(**changes)
    return dataclasses.replace(base, **changes)  # type: ignore[type-var]


def unknown_message(name: str, known: Iterable[str]) -> str:
    """'unknown parameter X' with the closest valid names, for a one-line error."""
    import difflib

    names = sorted(known)
    close = difflib.get_close_matches(name.upper(), names, n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(close)}?" if close else f"; valid names: {', '.join(names)}"
    return f"unknown parameter {name!r}{hint}"


def parse_assignment(text: str) -> tuple[str, float]:
    """Parse ``NAME=VALUE`` (as given to ``--set``) into its parts, or raise ParamError."""
    name, sep, raw = text.partition("=")
    if not sep or not name.strip():
        raise ParamError(f"expected NAME=VALUE, got {text!r}")
    try:
        value = float(raw)
    except ValueError:
        raise ParamError(f"{name.strip()}: {raw!r} is not a number") from None
    return name.strip().upper(), value


class ParamTable:
    """The live values of a declared parameter list, by name and by index.

    The robot's parameter server holds one; every change goes through :meth:`set`,
    which validates against the declaration.
    """

    def __init__(self, specs: Iterable[ParamSpec], values: Mapping[str, float] | None = None):
        self.specs: list[ParamSpec] = list(specs)
        self._by_name = {s.name: s for s in self.specs}
        if len(self._by_name) != len(self.specs):
            raise ValueError("duplicate parameter names")
        self._index = {s.name: i for i, s in enumerate(self.specs)}
        self._values = {s.name: s.default for s in self.specs}
        for name, value in (values or {}).items():
            self.set(name, value)

    def __len__(self) -> int:
        return len(self.specs)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def spec(self, name: str) -> ParamSpec:
        try:
            return self._by_name[name]
        except KeyError:
            raise ParamError(unknown_message(name, self._by_name)) from None

    def index(self, name: str) -> int:
        self.spec(name)
        return self._index[name]

    def get(self, name: str) -> float:
        self.spec(name)
        return self._values[name]

    def set(self, name: str, value: float) -> float:
        """Validate and store; return the stored value. Raises ParamError, changing nothing."""
        stored = self.spec(name).check(value)
        self._values[name] = stored
        return stored

    def values(self) -> dict[str, float]:
        return dict(self._values)
