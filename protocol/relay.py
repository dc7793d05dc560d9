"""The shared serial relay, kept importable from here: it lives in
:mod:`protocol.links.relay` with the other links."""

from protocol.links.relay import SharedSerialLink

__all__ = ["SharedSerialLink"]
