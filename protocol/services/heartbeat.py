"""HEARTBEAT: our own at 1 Hz, and the remote systems' links up and down."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

from protocol.links import Peer
from protocol.messages import (
    MAV_AUTOPILOT_GENERIC,
    MAV_STATE_STANDBY,
    MAV_TYPE_GROUND_ROVER,
    ROBOT_COMPID,
    ROBOT_SYSID,
    Heartbeat,
    Message,
)
from protocol.services.common import Send

MAVLINK_VERSION: Final = 3


@dataclass(frozen=True)
class OwnStatus:
    """What our HEARTBEAT reports besides type and autopilot."""

    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = MAV_STATE_STANDBY


@dataclass
class Remote:
    """A remote system seen on a peer: its last HEARTBEAT and whether its link is up."""

    peer: Peer
    system_id: int
    component_id: int
    heartbeat: Message
    last_seen: float
    """Clock seconds of the last HEARTBEAT."""
    up: bool = True


class HeartbeatService:
    """Sends our HEARTBEAT every ``period`` s and tracks the remote systems' heartbeats.

    A remote (peer, system id) is up from its first HEARTBEAT until ``timeout`` s pass
    without one (3.5 s, as QGroundControl). ``on_change(remote)`` is called on each up or
    down transition. ``status()`` supplies base mode, custom mode and system status.
    A remote silent for ``forget_after`` s is dropped from :meth:`remotes`: every new UDP
    client port is a new peer, so the table would otherwise only grow.
    """

    def __init__(
        self,
        send: Send,
        *,
        mav_type: int = MAV_TYPE_GROUND_ROVER,
        autopilot: int = MAV_AUTOPILOT_GENERIC,
        system_id: int = ROBOT_SYSID,
        component_id: int = ROBOT_COMPID,
        status: Callable[[], OwnStatus] | None = None,
        period: float = 1.0,
        timeout: float = 3.5,
        on_change: Callable[[Remote], None] | None = None,
        forget_after: float = 60.0,
    ):
        self._send = send
        self.mav_type = mav_type
        self.autopilot = autopilot
        self._own = (system_id, component_id)
        self._status = status or OwnStatus
        self.period = period
        self.timeout = timeout
        self.forget_after = max(forget_after, timeout)
        self._on_change = on_change
        self._next = -math.inf
        self._remotes: dict[tuple[Peer, int], Remote] = {}

    def on_message(self, peer: Peer, msg: Message, now: float) -> None:
        """Take in ``msg`` from ``peer``, received at clock time ``now`` (s)."""
        if not isinstance(msg, Heartbeat):
            return
        system_id, component_id = msg.get_srcSystem(), msg.get_srcComponent()
        if (system_id, component_id) == self._own:
            return
        remote = self._remotes.get((peer, system_id))
        if remote is None:
            remote = Remote(peer, system_id, component_id, msg, now)
            self._remotes[(peer, system_id)] = remote
            self._changed(remote)
            return
        remote.heartbeat = msg
        remote.component_id = component_id
        remote.last_seen = now
        if not remote.up:
            remote.up = True
            self._changed(remote)

    def tick(self, now: float) -> None:
        if now >= self._next:
            status = self._status()
            self._send(
                Heartbeat(
                    self.mav_type,
                    self.autopilot,
                    status.base_mode,
                    status.custom_mode,
                    status.system_status,
                    MAVLINK_VERSION,
                ),
                None,
            )
            # Keep the 1 Hz grid, but do not burst to catch up after a stall.
            self._next = max(self._next + self.period, now + 0.5 * self.period)
        gone: list[tuple[Peer, int]] = []
        for key, remote in self._remotes.items():
            silent = now - remote.last_seen
            if remote.up and silent > self.timeout:
                remote.up = False
                self._changed(remote)
            if not remote.up and silent > self.forget_after:
                gone.append(key)
        for key in gone:
            del self._remotes[key]

    def _changed(self, remote: Remote) -> None:
        if self._on_change is not None:
            self._on_change(dataclasses.replace(remote))

    def is_up(self, system_id: int | None = None, peer: Peer | None = None) -> bool:
        """Whether any matching remote (all if None) has a live link."""
        return any(
            r.up
            and (system_id is None or r.system_id == system_id)
            and (peer is None or r.peer == peer)
            for r in self._remotes.values()
        )

    def remotes(self) -> list[Remote]:
        """A snapshot of every remote seen, up or down (until ``forget_after``)."""
        return [dataclasses.replace(r) for r in self._remotes.values()]

    def heartbeat_of(self, system_id: int) -> Message | None:
        """The latest HEARTBEAT of ``system_id`` on any peer, or None."""
        best: Remote | None = None
        for r in self._remotes.values():
            if r.system_id == system_id and (best is None or r.last_seen > best.last_seen):
                best = r
        return best.heartbeat if best is not None else None

    def forget(self, peer: Peer) -> None:
        """Drop the remotes of a peer that went away."""
        for key in [k for k in self._remotes if k[0] == peer]:
            del self._remotes[key]
