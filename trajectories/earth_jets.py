"""Earth-model relations evaluated on jets, so positions, velocities and frame rates carry
exact time derivatives. Same formulas as :mod:`ins_sim.core.earth` (which works on plain arrays).

Vectors are lists of three scalar jets ``[north, east, down]`` (or ``[lat, lon, h]``).
"""

from __future__ import annotations

from ins_sim.core import earth as E

from . import jet as J
from .jet import Jet

Vec = list[Jet]


def _radii(lat: Jet) -> tuple[Jet, Jet]:
    """``R_M, R_N`` as jets (T&W eq 3.83-3.84)."""
    s, _ = J.sin_cos(lat)
    w = 1.0 - E.E2 * (s * s)
    r_n = J.sqrt(w).reciprocal() * E.A
    r_m = r_n * (1.0 - E.E2) / w
    return r_m, r_n


def position_rate(kind: str, pos: Vec, v_n: Vec) -> Vec:
    """``d pos / dt`` (see :meth:`ins_sim.core.earth.Wgs84.position_rate`)."""
    if kind == "flat":
        return list(v_n)
    lat, h = pos[0], pos[2]
    r_m, r_n = _radii(lat)
    _, c = J.sin_cos(lat)
    return [v_n[0] / (r_m + h), v_n[1] / ((r_n + h) * c), -v_n[2]]


def velocity_from_position(kind: str, pos: Vec) -> Vec:
    """Inverse of :func:`position_rate`: ``v_n`` from the position jet (one order less)."""
    d = [p.differentiate() for p in pos]
    if kind == "flat":
        return d
    p = d[0].order
    lat, h = pos[0].truncate(p), pos[2].truncate(p)
    r_m, r_n = _radii(lat)
    _, c = J.sin_cos(lat)
    return [(r_m + h) * d[0], (r_n + h) * c * d[1], -d[2]]


def offset_position(kind: str, base: Vec, d_n: Vec) -> Vec:
    """Position of a point displaced by the NED vector ``d_n`` from ``base``.

    WGS-84: ``lat + d_N/(R_M+h)``, ``lon + d_E/((R_N+h) cos lat)``, ``h - d_D`` evaluated at the
    base point (a first-order map; exactness of the truth does not depend on it, because the
    velocity is then *defined* as the derivative of the resulting position).
    """
    if kind == "flat":
        return [b + d for b, d in zip(base, d_n, strict=True)]
    lat, h = base[0], base[2]
    r_m, r_n = _radii(lat)
    _, c = J.sin_cos(lat)
    return [lat + d_n[0] / (r_m + h), base[1] + d_n[1] / ((r_n + h) * c), h - d_n[2]]


def frame_rates(kind: str, pos: Vec, v_n: Vec) -> tuple[Vec, Vec]:
    """``omega_ie_n`` and ``omega_en_n`` as jets (T&W eq 3.87); zero on the flat Earth."""
    p = min(v_n[0].order, pos[0].order)
    zero = Jet.constant(0.0, p, pos[0].value.shape)
    if kind == "flat":
        return [zero, zero, zero], [zero, zero, zero]
    lat, h = pos[0].truncate(p), pos[2].truncate(p)
    s, c = J.sin_cos(lat)
    r_m, r_n = _radii(lat)
    ie = [c * E.RATE, zero, s * (-E.RATE)]
    en = [v_n[1] / (r_n + h), -v_n[0] / (r_m + h), -(v_n[1] * s) / ((r_n + h) * c)]
    return ie, en
