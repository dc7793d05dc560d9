"""Link URLs in pymavlink's and MAVProxy's forms, parsed into a :class:`LinkSpec`."""

from __future__ import annotations

import dataclasses
import os
import re
import socket
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Final, Literal

from protocol.errors import LinkError, UrlError
from protocol.links.link import _join_host

DEFAULT_BAUD: Final = 57600
#: The highest baud rate a serial port takes: pyserial hands the rate to the kernel as a
#: C int, so one beyond it fails there (OverflowError), not as a malformed URL.
MAX_BAUD: Final = 2**31 - 1
#: The simulated robot's default endpoint, and the ground station's way to reach it.
ROBOT_DEFAULT_URL: Final = "udpin:127.0.0.1:14550"
GCS_DEFAULT_URL: Final = "udpout:127.0.0.1:14550"
#: Where a listening URL without a host listens.
LOOPBACK: Final = "127.0.0.1"

_FORMS: Final = (
    "expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT"
    " or DEVICE[,BAUD] such as /dev/ttyUSB0,57600"
)
_DIGITS: Final = re.compile(r"[0-9]+")

Kind = Literal["udpin", "udpout", "tcp", "tcpin", "serial"]
_SOCKET_KINDS: Final[Mapping[str, Kind]] = MappingProxyType(
    {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcp": "tcp", "tcpin": "tcpin"}
)


@dataclass(frozen=True)
class LinkSpec:
    """A parsed link URL. ``host``/``port`` for sockets, ``device``/``baud`` for serial."""

    kind: Kind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD

    @property
    def url(self) -> str:
        if self.kind == "serial":
            return f"{self.device},{self.baud}"
        return f"{self.kind}:{_join_host(self.host)}:{self.port}"

    @property
    def listens(self) -> bool:
        return self.kind in ("udpin", "tcpin")


def _bad(url: str, what: str) -> UrlError:
    return UrlError(f"bad link URL {url!r}: {what}; {_FORMS}")


def _split_host_port(url: str, rest: str) -> tuple[str, int]:
    if rest.startswith("["):
        close = rest.find("]")
        if close < 0 or not rest[close + 1 :].startswith(":"):
            raise _bad(url, "an IPv6 address needs the form [ADDRESS]:PORT")
        host, port_text = rest[1:close], rest[close + 2 :]
    else:
        host, sep, port_text = rest.rpartition(":")
        if not sep:
            raise _bad(url, "missing :PORT")
        if ":" in host:
            raise _bad(url, "an IPv6 address must be written in brackets, [ADDRESS]:PORT")
    # Not str.isdigit: it takes '²' (which int() refuses) and '٣' (which int() reads as 3).
    if not _DIGITS.fullmatch(port_text) or not 0 <= int(port_text) <= 65535:
        raise _bad(url, f"port {port_text!r} is not a number from 0 to 65535")
    return host, int(port_text)


def parse_url(url: str) -> LinkSpec:
    """Parse a link URL (forms in :mod:`protocol.links`); raise LinkError if malformed."""
    text = url.strip()
    if not text:
        raise _bad(url, "empty")
    prefix, sep, rest = text.partition(":")
    kind = _SOCKET_KINDS.get(prefix.lower()) if sep else None
    if kind is not None:
        host, port = _split_host_port(url, rest)
        spec = LinkSpec(kind, host, port)
        if not host:
            if not spec.listens:
                raise _bad(url, f"{kind} needs a host to reach")
            # Listening beyond this machine is asked for by name (0.0.0.0, [::]): a robot
            # that anyone on the network can command should not be a default.
            spec = LinkSpec(kind, LOOPBACK, port)
        if port == 0 and not spec.listens:
            raise _bad(url, f"{kind} needs a port from 1 to 65535")
        return spec
    if text.startswith(("/", ".", "~")) or re.fullmatch(r"(?i)COM[0-9]+(,.*)?", text):
        device, sep, baud_text = text.partition(",")
        baud = DEFAULT_BAUD
        if sep:
            if not _DIGITS.fullmatch(baud_text.strip()) or int(baud_text) <= 0:
                raise _bad(url, f"baud rate {baud_text!r} is not a positive whole number")
            baud = int(baud_text)
            if baud > MAX_BAUD:
                raise _bad(
                    url, f"baud rate {baud} is beyond what a serial port takes (at most {MAX_BAUD})"
                )
        if not device.strip():
            raise _bad(url, "missing device path")
        return LinkSpec("serial", device=os.path.expanduser(device.strip()), baud=baud)
    if sep and "/" not in prefix:
        raise _bad(url, f"unknown link type {prefix!r}")
    raise _bad(url, "not a link URL")


def reaching_url(url: str) -> str:
    """The URL a peer opens to reach the listening link at ``url`` (udpin -> udpout,
    tcpin -> tcp, same host and port). Raises LinkError for a link that does not listen."""
    spec = parse_url(url)
    kinds: dict[str, Kind] = {"udpin": "udpout", "tcpin": "tcp"}
    if spec.kind not in kinds:
        raise LinkError(f"{url} does not listen: nothing to reach")
    return dataclasses.replace(spec, kind=kinds[spec.kind]).url


def _resolve(spec: LinkSpec, socktype: int) -> tuple[int, Any]:
    try:
        infos = socket.getaddrinfo(spec.host, spec.port, 0, socktype)
    except (socket.gaierror, UnicodeError) as exc:
        raise LinkError(f"cannot resolve host {spec.host!r} of {spec.url}: {exc}") from None
    family, _, _, _, addr = infos[0]
    return family, addr
