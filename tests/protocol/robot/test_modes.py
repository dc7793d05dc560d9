"""The robot's modes (protocol.robot.modes): which drive the motors, and the mode in
HEARTBEAT as standard clients read it (pymavlink's PX4 decoder is the second
implementation of what MAVSDK reads)."""

from __future__ import annotations

import pytest
from pymavlink import mavutil

from protocol import messages as m
from protocol.robot import modes


def test_the_motors_are_driven_in_every_mode_but_idle_startup_and_fallen() -> None:
    # The mode machine's own description (sim_robot/modes.py, the spec): motors off in
    # IDLE, held still in STARTUP, cut when FALLEN.
    off = {m.BalanceMode.IDLE, m.BalanceMode.STARTUP, m.BalanceMode.FALLEN}
    driven = frozenset(m.BalanceMode) - off
    assert driven == modes.MOTOR_MODES
    assert [int(b) for b in sorted(driven)] == list(modes.MOTOR_MODE_VALUES)


@pytest.mark.parametrize(
    ("mode", "px4_name"),
    [
        (m.BalanceMode.STARTUP, "TAKEOFF"),
        (m.BalanceMode.BALANCE, "LOITER"),  # MAVSDK calls it HOLD
        (m.BalanceMode.DRIVE, "OFFBOARD"),
        (m.BalanceMode.GOTO, "OFFBOARD"),
        (m.BalanceMode.MISSION, "MISSION"),
        (m.BalanceMode.RTL, "RTL"),
        (m.BalanceMode.PITCH, "STABILIZED"),
        (m.BalanceMode.MANUAL, "POSCTL"),
        (m.BalanceMode.FALLEN, "LAND"),
    ],
)
def test_custom_mode_reads_as_px4_and_keeps_the_balance_mode(
    mode: m.BalanceMode, px4_name: str
) -> None:
    # pymavlink's PX4 decoder is the second implementation of what MAVSDK reads.
    custom = modes.custom_mode(mode)
    assert mavutil.interpret_px4_mode(0, custom) == px4_name
    assert modes.balance_mode_of(custom) == mode
    armed = bool(modes.base_mode(mode) & m.MAV_MODE_FLAG_SAFETY_ARMED)
    assert armed == (mode != m.BalanceMode.FALLEN)


def test_idle_is_px4_auto_ready_and_every_mode_is_told_apart() -> None:
    # pymavlink has no name for AUTO/READY; MAVSDK shows it as READY.
    custom = modes.custom_mode(m.BalanceMode.IDLE)
    assert (custom >> 16 & 0xFF, custom >> 24) == (modes.PX4_AUTO, modes.PX4_AUTO_READY)
    assert not modes.base_mode(m.BalanceMode.IDLE) & m.MAV_MODE_FLAG_SAFETY_ARMED
    values = {modes.custom_mode(b) for b in m.BalanceMode}
    assert len(values) == len(m.BalanceMode)
