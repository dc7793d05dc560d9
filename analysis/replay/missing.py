"""What a log lacks for a tick-by-tick replay, in words that say how to get it.

A replay re-runs the filter tick by tick; it needs every tick's input and measurement.
A log whose BALANCE_STATE is slower than the loop has them only where
BALANCE_FILTER_INPUTS fills the ticks in (the robot sends it on a link that cannot
carry BALANCE_STATE at the loop rate); without it every row is a restart from the
logged state, and a comparison with the logged estimate proves nothing. The remedies:
record with the batched stream on (it is, by default, whenever BALANCE_STATE is
decimated), or fetch the robot's own full-rate log with ``groundstation log download``.
"""

from __future__ import annotations

from analysis.replay.filterlog import FilterLog

#: Below this share of the loop's ticks, a replay is called partial.
FULL_COVER = 0.98
REMEDY = (
    "record again with the robot sending BALANCE_FILTER_INPUTS (it does whenever"
    " BALANCE_STATE is slower than the loop), or fetch the robot's full-rate on-board"
    " log with `groundstation log download`"
)


def what_is_missing(fl: FilterLog) -> str:
    """A sentence on what the log lacks for a tick-by-tick replay, or "" if nothing."""
    d = fl.decimation
    if d is None or not d.decimated:
        return ""
    rate = f"BALANCE_STATE is at {d.state_hz:.3g} Hz, the loop at {d.loop_hz:.3g} Hz"
    if not fl.from_batches:
        return (
            f"{rate} and the log has no BALANCE_FILTER_INPUTS, so the filter cannot be"
            f" replayed tick by tick; {REMEDY}"
        )
    if d.covered < FULL_COVER:
        return (
            f"{rate}; BALANCE_FILTER_INPUTS fills in {100 * d.covered:.0f} % of the"
            " ticks (the link carried no more): the replay restarts from the next"
            f" BALANCE_STATE after each missing batch; for every tick, {REMEDY}"
        )
    return ""


def replay_basis(fl: FilterLog) -> str:
    """What the replay ran on, for the report: "" for every tick of BALANCE_STATE."""
    d = fl.decimation
    if fl.from_batches and d is not None:
        return (
            f"BALANCE_STATE at {d.state_hz:.3g} Hz with BALANCE_FILTER_INPUTS: every tick"
            f" of the {d.loop_hz:.3g} Hz loop ({100 * d.covered:.0f} % of them)"
        )
    return ""
