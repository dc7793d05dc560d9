"""What a long-running part of a command has to tell its user, as data: library code
never prints, and the command decides where (and whether) each notice is shown."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Notice:
    """One line for the user: on stdout (what happens: where a stream goes, a robot
    that restarted), or with ``err`` on stderr as ``groundstation: TEXT`` (a note, or a
    ``warning: ...`` of something that did not work while the command goes on)."""

    text: str
    err: bool = False

    @property
    def line(self) -> str:
        """The line as printed."""
        return f"groundstation: {self.text}" if self.err else self.text
