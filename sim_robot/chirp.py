"""The excitation of the SYSID mode: a logarithmic chirp with a fade-in and a fade-out.

Shaped as ArduPilot's SystemId chirp (AP_Math/chirp): the amplitude rises from 0 over
``t_in`` s with a raised cosine (``0.5 - 0.5 cos(pi t / t_in)``), holds for the sweep's
``t_rec`` s and falls back to 0 over ``t_out`` s. The frequency is ``f0`` during the
fade-in, sweeps logarithmically from ``f0`` to ``f1`` over the ``t_rec`` s of the
sweep, ``f(tau) = f0 k^(tau / t_rec)`` with ``k = f1 / f0`` (each octave takes the same
time), and stays at ``f1`` during the fade-out. The phase is the integral of the
frequency, continuous throughout and 0 where the sweep starts::

    phi = 2 pi f0 (t - t_in)                                  t < t_in
    phi = 2 pi f0 t_rec (k^(tau / t_rec) - 1) / ln k          tau = t - t_in in [0, t_rec]
    phi = phi(t_in + t_rec) + 2 pi f1 (t - t_in - t_rec)      after

and the output is ``window(t) sin(phi)``, times the magnitude the caller applies. Before
0 and after ``t_in + t_rec + t_out`` it is 0.
"""

from __future__ import annotations

import math

from sim_robot._jit import njit


@njit
def chirp_window(t: float, t_in: float, t_rec: float, t_out: float) -> float:
    """The chirp's amplitude envelope (0 .. 1) at ``t`` s from its start."""
    if t <= 0.0:
        return 0.0
    if t < t_in:
        return 0.5 - 0.5 * math.cos(math.pi * t / t_in)
    t_end = t_in + t_rec
    if t <= t_end:
        return 1.0
    if t < t_end + t_out:
        return 0.5 + 0.5 * math.cos(math.pi * (t - t_end) / t_out)
    return 0.0


@njit
def chirp(
    t: float, f0: float, f1: float, t_in: float, t_rec: float, t_out: float
) -> tuple[float, float, float]:
    """The unit chirp at ``t`` s from its start: (value, frequency Hz, envelope).

    ``f0``, ``f1`` > 0 (Hz); ``t_in``, ``t_out`` >= 0 and ``t_rec`` > 0 (s). ``value`` is
    ``envelope * sin(phase)`` (the module docstring's phase).
    """
    w = chirp_window(t, t_in, t_rec, t_out)
    log_k = math.log(f1 / f0)
    if t < t_in:
        f = f0
        phase = 2.0 * math.pi * f0 * (t - t_in)
    elif t <= t_in + t_rec:
        u = (t - t_in) / t_rec
        if abs(log_k) < 1e-12:
            f = f0
            phase = 2.0 * math.pi * f0 * t_rec * u
        else:
            f = f0 * math.exp(log_k * u)
            phase = 2.0 * math.pi * f0 * t_rec * math.expm1(log_k * u) / log_k
    else:
        f = f1
        if abs(log_k) < 1e-12:
            swept = 2.0 * math.pi * f0 * t_rec
        else:
            swept = 2.0 * math.pi * f0 * t_rec * math.expm1(log_k) / log_k
        phase = swept + 2.0 * math.pi * f1 * (t - t_in - t_rec)
    return w * math.sin(phase), f, w


def chirp_duration_s(t_in: float, t_rec: float, t_out: float) -> float:
    """How long a chirp lasts, fades included (s)."""
    return t_in + t_rec + t_out
