"""Closed-form scalar time profiles, evaluated as jets (value and exact derivatives).

Every motion in ins-sim is built from three primitives:

- the **septic smoothstep** ``S(u) = 35u^4 - 84u^5 + 70u^6 - 20u^7`` on ``u in [0, 1]``
  (0 before, 1 after). ``S', S'', S'''`` vanish at both ends, so a quantity ramped with
  ``S`` is three times continuously differentiable (C3) and its fourth derivative is
  bounded. Its integral ``IS(u) = 7u^5 - 14u^6 + 10u^7 - 2.5u^8`` (``IS(1) = 1/2``)
  gives angles from ramped rates in closed form.
- **tones** ``A sin(2 pi f t + phase)``, whose derivatives are exact.
- **envelopes** ``E(t) = S((t - t_a)/T_r) (1 - S((t - t_b + T_r)/T_r))`` that fade a
  vibration in and out over ``T_r``, so an enveloped tone is C3 too.

All functions take a time array ``t`` (s) and the jet order ``P`` and return a
:class:`~trajectories.jet.Jet` of shape ``(P+1, len(t))``. ``RAMP_TABLE`` holds the
smoothstep polynomials and their derivatives for the compiled evaluator in :mod:`.trajectory`.
"""

from __future__ import annotations

from math import factorial

import numpy as np
from numpy.polynomial import polynomial as P

from .jet import Jet

#: Septic smoothstep coefficients, lowest power first.
_S = np.array([0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0])
#: Number of continuous derivatives of a smoothstep ramp (S in C3).
SMOOTHNESS = 3


def _piecewise_poly(u: np.ndarray, coef: np.ndarray, after: np.ndarray, order: int, scale: float) -> np.ndarray:
    """Taylor coefficients in ``t`` of ``poly(u)`` on [0,1], 0 before, ``after(u)`` beyond.

    ``u = (t - t0) / scale``; ``after`` holds the (low-degree) polynomial used for ``u > 1``.
    """
    out = np.zeros((order + 1,) + u.shape)
    inside = (u > 0.0) & (u < 1.0)
    beyond = u >= 1.0
    c_in, c_after = coef, after
    for k in range(order + 1):
        d = np.zeros_like(u)
        if np.any(inside):
            d[inside] = P.polyval(u[inside], c_in)
        if np.any(beyond):
            d[beyond] = P.polyval(u[beyond], c_after) if len(c_after) else 0.0
        out[k] = d / (scale**k * factorial(k))
        c_in = P.polyder(c_in) if len(c_in) > 1 else np.zeros(1)
        c_after = P.polyder(c_after) if len(c_after) > 1 else np.zeros(1)
    return out


def _after_poly(n_int: int) -> np.ndarray:
    """Polynomial in ``u`` of the ``n_int``-fold integral of S for ``u >= 1``."""
    # Integrals of the constant 1 starting at u = 1, plus the values at u = 1 carried along.
    coef = np.array([1.0])
    inside = _S
    for _ in range(n_int):
        inside = P.polyint(inside)
        coef = P.polyint(coef, lbnd=1.0, k=P.polyval(1.0, inside))
    return coef


_INSIDE = [_S, P.polyint(_S), P.polyint(_S, 2)]
_AFTER = [_after_poly(n) for n in range(3)]


#: Highest jet order ``RAMP_TABLE`` supports.
RAMP_MAX_ORDER = 8


def _ramp_tables() -> np.ndarray:
    """``D[after, n_int, k, j]``: coefficient of ``u^j`` in ``poly^(k)(u) / k!``."""
    d = np.zeros((2, 3, RAMP_MAX_ORDER + 1, 10))
    for after, polys in enumerate((_INSIDE, _AFTER)):
        for n_int, c in enumerate(polys):
            for k in range(RAMP_MAX_ORDER + 1):
                d[after, n_int, k, : len(c)] = c / factorial(k)
                c = P.polyder(c) if len(c) > 1 else np.zeros(1)
    return d


RAMP_TABLE = _ramp_tables()


def smoothstep(t: np.ndarray, t0: float, duration: float, order: int, n_int: int = 0) -> Jet:
    """``S((t - t0) / duration)`` or its ``n_int``-fold time integral (``n_int`` in 0, 1, 2).

    0 before ``t0``; after ``t0 + duration`` the step is 1, its integral
    ``duration (u - 1/2)`` and its double integral the matching parabola, so a ramped
    angular acceleration yields closed-form rate and angle.
    """
    u = (np.asarray(t, dtype=float) - t0) / duration
    c = _piecewise_poly(u, _INSIDE[n_int], _AFTER[n_int], order, duration)
    return Jet(c * duration**n_int)


def smoothstep_integral(t: np.ndarray, t0: float, duration: float, order: int) -> Jet:
    """``integral_{-inf}^{t} S((tau - t0)/duration) dtau`` (see :func:`smoothstep`)."""
    return smoothstep(t, t0, duration, order, n_int=1)


def envelope(t: np.ndarray, t_start: float, t_end: float, ramp: float, order: int) -> Jet:
    """Fade-in over ``[t_start, t_start + ramp]``, fade-out over ``[t_end - ramp, t_end]``."""
    up = smoothstep(t, t_start, ramp, order)
    down = smoothstep(t, t_end - ramp, ramp, order)
    return up - up * down


def tones(
    t: np.ndarray,
    freq_hz: np.ndarray,
    amp: np.ndarray,
    phase_rad: np.ndarray,
    order: int,
    split: tuple[np.ndarray, np.ndarray] | None = None,
) -> Jet:
    """``sum_j amp_j sin(2 pi f_j t + phase_j)`` with exact derivatives.

    ``d^k/dt^k A sin(w t + p) = A w^k sin(w t + p + k pi / 2)``.

    ``split = (t_base, tau)`` gives the times as ``t = t_base + tau`` (quadrature nodes at
    offsets ``tau`` from a grid point): the phase is then ``(w t_base + p) + w tau`` by the
    angle-addition formulas, so it does not carry the rounding of ``t_base + tau`` (an error
    of ``w ulp(t) / 2`` rad, 1e-10 rad at 60 Hz after 40 min) and the sine and cosine of
    ``w t_base + p`` are shared by all nodes of an interval.
    """
    t = np.asarray(t, dtype=float)
    out = np.zeros((order + 1,) + t.shape)
    for f, a, p in zip(np.atleast_1d(freq_hz), np.atleast_1d(amp), np.atleast_1d(phase_rad), strict=True):
        w = 2.0 * np.pi * f
        if split is None:
            arg = w * t + p
            s, c = np.sin(arg), np.cos(arg)
        else:
            arg, off = w * split[0] + p, w * split[1]
            sa, ca, so, co = np.sin(arg), np.cos(arg), np.sin(off), np.cos(off)
            s, c = sa * co + ca * so, ca * co - sa * so
        # sin(x + k pi/2) cycles through sin, cos, -sin, -cos.
        cyc = (s, c, -s, -c)
        for k in range(order + 1):
            out[k] += a * w**k / factorial(k) * cyc[k % 4]
    return Jet(out)
