"""Byte links opened from URLs: UDP, TCP, serial devices and ptys.

The robot and the ground station open their links the same way, with the URL forms of
pymavlink and MAVProxy:

- ``udpin:HOST:PORT`` listens; every address that sends to it is a peer until it has been
  silent for ``peer_timeout`` seconds (``udp:`` is accepted as pymavlink's alias).
- ``udpout:HOST:PORT`` sends to one address and hears its replies.
- ``tcp:HOST:PORT`` connects, and reconnects with backoff when the server goes away.
- ``tcpin:HOST:PORT`` listens and accepts many connections, one peer each.
- ``DEVICE[,BAUD]`` is a serial device (``/dev/ttyUSB0,57600``, baud 57600 by default),
  reopened when it disappears and comes back.

A listening URL without a host (``udpin::14550``) listens on loopback only; every
interface is asked for by name (``udpin:0.0.0.0:14550``, ``tcpin:[::]:5760``).

:func:`open_pty_pair` gives the master end of a pty as a link and the slave's path, for a
simulated robot that a serial client can reach. :class:`SharedSerialLink` holds a serial
device for one process and relays it to the others on loopback UDP.

A file per kind of link, each behind the :class:`Link` interface:

- ``link.py``: :class:`Link` and :class:`Peer`; how sending never blocks.
- ``url.py``: :func:`parse_url`, :class:`LinkSpec`, :func:`reaching_url`.
- ``streams.py``: the bounded pending buffer of a byte stream (TCP, serial, pty).
- ``udp.py``, ``tcp.py``, ``serial.py``, ``pty.py``: the links themselves.
- ``relay.py``: :class:`SharedSerialLink`, a serial device shared on loopback UDP.

:func:`open_link` (here) opens the link a URL names.
"""

from __future__ import annotations

import time

from protocol.links.link import DEFAULT_MAX_PENDING, DEFAULT_PEER_TIMEOUT, Clock, Link, Peer
from protocol.links.pty import open_pty_pair
from protocol.links.relay import SharedSerialLink
from protocol.links.serial import _SerialLink
from protocol.links.tcp import _TcpClientLink, _TcpServerLink
from protocol.links.udp import _UdpLink
from protocol.links.url import (
    DEFAULT_BAUD,
    GCS_DEFAULT_URL,
    ROBOT_DEFAULT_URL,
    Kind,
    LinkSpec,
    parse_url,
    reaching_url,
)

__all__ = [
    "DEFAULT_BAUD",
    "DEFAULT_MAX_PENDING",
    "DEFAULT_PEER_TIMEOUT",
    "GCS_DEFAULT_URL",
    "ROBOT_DEFAULT_URL",
    "Clock",
    "Kind",
    "Link",
    "LinkSpec",
    "Peer",
    "SharedSerialLink",
    "open_link",
    "open_pty_pair",
    "parse_url",
    "reaching_url",
]


def open_link(
    url: str | LinkSpec,
    *,
    max_pending: int | None = None,
    peer_timeout: float = DEFAULT_PEER_TIMEOUT,
    clock: Clock = time.monotonic,
) -> Link:
    """Open the link a URL names (see the module docstring). Raises LinkError.

    ``max_pending`` bounds the bytes waiting per peer (default 64 KiB for sockets, about
    half a second of the baud rate for serial); ``peer_timeout`` (s) is how long a udpin
    peer may stay silent before it is forgotten; ``clock`` gives seconds.
    """
    spec = parse_url(url) if isinstance(url, str) else url
    if spec.kind == "serial":
        limit = max_pending if max_pending is not None else max(1024, spec.baud // 20)
        return _SerialLink(spec, max_pending=limit, clock=clock)
    limit = max_pending if max_pending is not None else DEFAULT_MAX_PENDING
    if spec.kind in ("udpin", "udpout"):
        return _UdpLink(spec, max_pending=limit, peer_timeout=peer_timeout, clock=clock)
    if spec.kind == "tcpin":
        return _TcpServerLink(spec, max_pending=limit, clock=clock)
    return _TcpClientLink(spec, max_pending=limit, clock=clock)
