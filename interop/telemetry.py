"""What the robot itself recorded (its on-board log at the loop rate): the judge of
every tool's claim that it armed, drove or set something."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from protocol import messages as m
from protocol.log import Record, log_records, read_log


@dataclass
class Onboard:
    """The on-board log read back, with the questions the checks ask of it."""

    records: list[Record]

    @classmethod
    def read(cls, path: Path) -> Onboard:
        return cls(log_records(read_log(path)))

    def states(self) -> list[dict[str, float]]:
        return [r.fields for r in self.records if r.name == "BALANCE_STATE"]

    def modes(self) -> list[str]:
        """The BALANCE_MODE names in the order the robot went through them."""
        out: list[str] = []
        for s in self.states():
            name = m.BalanceMode(int(s["mode"])).name
            if not out or out[-1] != name:
                out.append(name)
        return out

    def max_x_in(self, mode: m.BalanceMode) -> float:
        xs = [float(s["x"]) for s in self.states() if int(s["mode"]) == mode]
        return max(xs) if xs else float("nan")

    def param_changes(self) -> dict[str, float]:
        """Each parameter's last value set while the robot ran (PARAM_VALUE records)."""
        out: dict[str, float] = {}
        for r in self.records:
            if r.name == "PARAM_VALUE":
                out[str(r.fields["param_id"])] = float(r.fields["param_value"])
        return out

    def state_at(self, time_usec: int) -> dict[str, float] | None:
        for s in self.states():
            if int(s["time_usec"]) == time_usec:
                return s
        return None
