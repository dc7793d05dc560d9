"""A Ctrl-C that comes while numba compiles (or loads its cache) is not lost: the console
script's SIGINT handler gives it again once the compiler is done, where it can be taken
(numba calls back into Python from native code, which prints and drops an exception).

Checked against a real frame of numba's compiler, taken while it compiled."""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Iterator
from types import FrameType
from typing import Any

import numba
import numpy as np
import pytest

from groundstation.errors import on_sigint


@pytest.fixture
def handler() -> Iterator[None]:
    previous = signal.signal(signal.SIGINT, on_sigint)
    yield
    signal.signal(signal.SIGINT, previous)


def _a_compiler_frame() -> FrameType:
    """A frame of numba's own code, caught while it compiled a new function."""
    caught: list[FrameType] = []

    def watch(frame: FrameType, event: str, arg: Any) -> None:
        if not caught and "/numba/core/" in frame.f_code.co_filename:
            caught.append(frame)

    @numba.njit(cache=False)
    def square_sum(x: np.ndarray) -> float:
        s = 0.0
        for v in x:
            s += v * v
        return s

    sys.setprofile(watch)
    try:
        assert square_sum(np.arange(4.0)) == 14.0
    finally:
        sys.setprofile(None)
    assert caught
    return caught[0]


def test_ctrl_c_inside_the_compiler_is_given_again_after_it(handler: None) -> None:
    frame = _a_compiler_frame()
    on_sigint(signal.SIGINT, frame)  # inside the compiler: not raised there
    # ... but given again, to this frame, outside it.
    with pytest.raises(KeyboardInterrupt):
        while True:
            time.sleep(0.001)


def test_ctrl_c_elsewhere_is_a_keyboard_interrupt_at_once(handler: None) -> None:
    with pytest.raises(KeyboardInterrupt):
        on_sigint(signal.SIGINT, sys._getframe())
