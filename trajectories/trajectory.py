"""The :class:`Trajectory`: exact kinematic truth of a compiled motion spec at any times.

How the truth is made exact and independent of any strapdown discretisation:

1. Attitude ``C_nb(t)`` is a closed-form product of rotations (path Euler angles, mount,
   rate-table spins, vibrations, coning). Taylor-mode differentiation (:mod:`.jet`) gives
   ``C_nb`` with its derivatives to round-off, so
   ``omega_nb_b = vee(C_nb^T dC_nb/dt)`` and its derivatives are analytic.
2. The path velocity ``v_n(t) = V [cos g cos chi, cos g sin chi, -sin g]`` is closed form; the
   path position follows from ``d pos/dt = position_rate(pos, v_n)`` integrated once with
   DOP853 at ``rtol = 1e-13`` piecewise between ramp knots (dense output), and its time
   derivatives follow by the Taylor recursion ``pos_{k+1} = [rate(pos, v)]_k / (k+1)``.
   Linear vibration and the lever arm displace the sensor point; its velocity is then the
   exact derivative of its position (:func:`.earth_jets.velocity_from_position`).
3. ``omega_ib_b = omega_nb_b + C_nb^T (omega_ie_n + omega_en_n)`` and
   ``f_b = C_nb^T (dv_n/dt + (2 omega_ie_n + omega_en_n) x v_n - g_n)`` with the same Earth
   model the navigator uses (WGS-84 normal gravity or the flat Earth).
4. Increments ``dtheta_b = int omega_ib_b dt`` and ``dv_b = int f_b dt`` over each sample
   interval come from Gauss-Legendre quadrature of those analytic rates: 4 nodes when
   ``2 pi f_max h <= 0.15`` and otherwise 8 nodes on sub-intervals with
   ``2 pi f_max h_sub <= 1.2`` (relative quadrature error below 1e-16 for content up to
   ``f_max``, the highest frequency of the terms active in the chunk). The only inexactness
   is where a sample interval straddles a ramp knot (a jump in the fourth derivative of a
   C3 profile): a relative error of order ``(h/T_ramp)^5``, ~1e-12 for 200 Hz and 1 s ramps.
"""
from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from ins_sim import earth as E
from ins_sim.motion import MotionChunk

from . import earth_jets as EJ
from . import jet as J
from .jet import Jet
from .program import G0_BANK, Program, compile_spec
from .spec import MotionSpec, load_spec

_GL4 = np.polynomial.legendre.leggauss(4)
_GL8 = np.polynomial.legendre.leggauss(8)


@dataclass(frozen=True)
class Truth:
    """Truth at a set of times; ``omega[k]`` is the ``k``-th derivative of ``omega_ib_b``."""

    t: np.ndarray
    pos: np.ndarray
    v_n: np.ndarray
    C_nb: np.ndarray
    omega: list[np.ndarray]
    f_b: np.ndarray


def _euler_dcm(roll: Jet, pitch: Jet, yaw: Jet) -> Jet:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` on jets (see :func:`ins_sim.rotations.euler_to_dcm`)."""
    sr, cr = J.sin_cos(roll)
    sp, cp = J.sin_cos(pitch)
    sy, cy = J.sin_cos(yaw)
    spsr, spcr = sp * sr, sp * cr
    rows = [
        [cy * cp, cy * spsr - sy * cr, cy * spcr + sy * sr],
        [sy * cp, sy * spsr + cy * cr, sy * spcr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    return J.stack([J.stack(r, axis=-1) for r in rows], axis=-2)


def _cross(a: list[Jet], b: list[Jet]) -> list[Jet]:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _vee(m: Jet) -> Jet:
    c = m.c
    return Jet(0.5 * np.stack([c[..., 2, 1] - c[..., 1, 2], c[..., 0, 2] - c[..., 2, 0], c[..., 1, 0] - c[..., 0, 1]], axis=-1))


class Trajectory:
    """Exact truth of a motion spec, evaluable at any times and chunk by chunk.

    >>> traj = Trajectory.from_catalogue("static")          # doctest: +SKIP
    >>> for chunk in traj.iter_motion(rate_hz=200.0): ...   # doctest: +SKIP
    """

    def __init__(self, spec: MotionSpec):
        self.spec = spec
        self.program: Program = compile_spec(spec)
        self.earth = E.earth_from_name(spec.earth, spec.gravity_m_per_s2)
        self._pieces = self._solve_path()

    # construction ---------------------------------------------------------------------
    @classmethod
    def from_toml(cls, path_or_text: str | Path) -> "Trajectory":
        return cls(load_spec(path_or_text))

    @classmethod
    def from_catalogue(cls, name: str) -> "Trajectory":
        from .catalogue import catalogue_path

        return cls.from_toml(catalogue_path(name))

    @property
    def duration_s(self) -> float:
        return self.program.duration_s

    @property
    def name(self) -> str:
        return self.spec.name

    # path ----------------------------------------------------------------------------
    def _path_velocity(self, t: np.ndarray, order: int) -> list[Jet]:
        v, chi, gamma = self.program.path(t, order)
        sc, cc = J.sin_cos(chi)
        sg, cg = J.sin_cos(gamma)
        return [v * cg * cc, v * cg * sc, -(v * sg)]

    def _solve_path(self) -> list:
        """Integrate the path position piecewise between ramp knots (DOP853, dense output)."""
        kind = self.program.earth
        pos = self.program.pos0.astype(float)
        scale = np.array([E.A, E.A, 1.0]) if kind == "wgs84" else np.ones(3)
        earth = self.earth

        def rhs(t, y):
            speed, chi, gamma = self.program.path_values(t)
            cg = math.cos(gamma)
            v = np.array([speed * cg * math.cos(chi), speed * cg * math.sin(chi), -speed * math.sin(gamma)])
            return earth.position_rate(y / scale, v) * scale

        pieces = []
        knots = self.program.knots
        for a, b in zip(knots[:-1], knots[1:]):
            if b - a < 1e-12:
                continue
            sol = solve_ivp(rhs, (a, b), pos * scale, method="DOP853", rtol=1e-13, atol=1e-9, dense_output=True)
            if not sol.success:
                raise RuntimeError(f"trajectory '{self.name}': path integration failed on [{a}, {b}] s: {sol.message}")
            pieces.append((a, b, sol.sol, scale))
            pos = sol.y[:, -1] / scale
        return pieces

    def _path_position_value(self, t: np.ndarray) -> np.ndarray:
        out = np.empty(t.shape + (3,))
        starts = np.array([p[0] for p in self._pieces])
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self._pieces) - 1)
        for i in np.unique(idx):
            sel = idx == i
            _, _, sol, scale = self._pieces[i]
            out[sel] = (sol(t[sel]).T) / scale
        return out

    def _path_position(self, t: np.ndarray, order: int, v_path: list[Jet]) -> list[Jet]:
        """Path position jets by the Taylor recursion on ``d pos/dt = rate(pos, v)``."""
        c = np.zeros((order + 1, 3) + t.shape)
        c[0] = self._path_position_value(t).T
        for k in range(order):
            pos = [Jet(c[: k + 1, i]) for i in range(3)]
            rate = EJ.position_rate(self.program.earth, pos, [v.truncate(k) for v in v_path])
            for i in range(3):
                c[k + 1, i] = rate[i].c[k] / (k + 1)
        return [Jet(c[:, i]) for i in range(3)]

    # attitude --------------------------------------------------------------------------
    def _attitude(self, t: np.ndarray, order: int) -> tuple[Jet, Jet]:
        """``(C_nb0, C_nb)``: path-with-mount attitude and full attitude, as matrix jets."""
        prog = self.program
        v, chi, gamma = prog.path(t, order + 1)
        bank = J.arctan(v.truncate(order) * chi.differentiate() / G0_BANK)
        c_nb0 = _euler_dcm(bank, gamma.truncate(order), chi.truncate(order))
        c_nb0 = Jet(np.matmul(c_nb0.c, prog.C_mount))
        c_nb = c_nb0
        t_lo, t_hi = float(t.min()), float(t.max())
        const = None
        for rot in prog.rotations:
            if rot.window.overlaps(t_lo, t_hi):
                if const is not None:
                    c_nb = Jet(np.matmul(c_nb.c, const))
                    const = None
                c_nb = J.matmul(c_nb, rot.matrix(t, order))
            else:
                m = rot.matrix(np.array([t_lo]), 0).c[0, 0]
                const = m if const is None else const @ m
        if const is not None:
            c_nb = Jet(np.matmul(c_nb.c, const))
        return c_nb0, c_nb

    # evaluation ------------------------------------------------------------------------
    def _check_times(self, t: np.ndarray) -> None:
        if not np.all(np.isfinite(t)):
            raise ValueError("times must be finite")
        lo, hi = float(t.min()), float(t.max())
        if lo < -1e-9 or hi > self.duration_s + 1e-9:
            raise ValueError(f"trajectory '{self.name}': times [{lo}, {hi}] s outside [0, {self.duration_s}] s")

    def evaluate(self, t: np.ndarray, omega_order: int = 3) -> Truth:
        """Truth at times ``t`` (s) with ``omega_ib_b`` and its first ``omega_order`` derivatives."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        self._check_times(t)
        kind = self.program.earth
        q = max(omega_order, 1)  # velocity order (dv/dt for f_b)
        has_offsets = bool(self.program.offsets) or np.any(self.program.lever_arm_b != 0.0)
        p_att = omega_order + 1 if not has_offsets else max(omega_order + 1, q + 1)
        v_path = self._path_velocity(t, q + 1)
        base = self._path_position(t, q + 1, v_path)
        c_nb0, c_nb = self._attitude(t, p_att)
        if has_offsets:
            d_b = Jet.constant(0.0, q + 1, t.shape + (3,))
            for off in self.program.offsets:
                d_b = d_b + off.displacement(t, q + 1)
            d_n = J.matmul(c_nb0, d_b)
            if np.any(self.program.lever_arm_b != 0.0):
                d_n = d_n + Jet(np.matmul(c_nb.truncate(q + 1).c, self.program.lever_arm_b))
            pos = EJ.offset_position(kind, base, [d_n[..., i] for i in range(3)])
            v_n = EJ.velocity_from_position(kind, pos)
        else:
            pos, v_n = base, [v.truncate(q) for v in v_path]

        # body rate and its derivatives
        pa = omega_order + 1
        c = c_nb.truncate(pa)
        c_bn = J.transpose(c.truncate(pa - 1))
        w_nb = _vee(J.matmul(c_bn, c.differentiate()))
        ie, en = EJ.frame_rates(kind, [p.truncate(omega_order) for p in pos], [v.truncate(omega_order) for v in v_n])
        w_in = J.stack([a + b for a, b in zip(ie, en)], axis=-1)
        w_ib = w_nb + J.matmul(c_bn, w_in)

        # specific force (values)
        pos_v = np.stack([p.value for p in pos], axis=-1)
        vel = np.stack([v.value for v in v_n], axis=-1)
        acc = np.stack([v.derivative(1) for v in v_n], axis=-1)
        ie0 = np.stack([x.value for x in ie], axis=-1)
        en0 = np.stack([x.value for x in en], axis=-1)
        f_n = acc + np.cross(2.0 * ie0 + en0, vel) - self.earth.gravity_n(pos_v)
        C_nb = c.value
        f_b = np.einsum("...ji,...j->...i", C_nb, f_n)
        return Truth(t, pos_v, vel, C_nb, [w_ib.derivative(k) for k in range(omega_order + 1)], f_b)

    def increments(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact ``(dtheta_b, dv_b)`` over the intervals of the grid ``t`` (see module docstring)."""
        t = np.asarray(t, dtype=float)
        if t.ndim != 1 or len(t) < 2 or np.any(np.diff(t) <= 0.0):
            raise ValueError("increments need a strictly increasing grid of at least 2 times")
        h = np.diff(t)
        w_h = 2.0 * math.pi * self.program.f_max_hz(float(t[0]), float(t[-1])) * float(h.max())
        if w_h <= 0.15:
            (x, w), n_sub = _GL4, 1
        else:
            (x, w), n_sub = _GL8, int(math.ceil(w_h / 1.2))
        # nodes: (N, n_sub, m)
        sub = np.arange(n_sub)
        left = t[:-1, None, None] + h[:, None, None] * (sub[None, :, None] + 0.5 * (x[None, None, :] + 1.0)) / n_sub
        tr = self.evaluate(left.ravel(), omega_order=0)
        wts = (0.5 * w / n_sub)[None, None, :] * h[:, None, None]
        dtheta = np.einsum("nsm,nsmi->ni", wts, tr.omega[0].reshape(left.shape + (3,)))
        dv = np.einsum("nsm,nsmi->ni", wts, tr.f_b.reshape(left.shape + (3,)))
        return dtheta, dv

    def motion(self, t0: float, n_intervals: int, dt: float) -> MotionChunk:
        """Truth on the grid ``t0 + k dt``, ``k = 0..n_intervals``, as a :class:`MotionChunk`."""
        return self._chunk(t0 + dt * np.arange(n_intervals + 1))

    def _chunk(self, t: np.ndarray) -> MotionChunk:
        tr = self.evaluate(t, omega_order=3)
        dtheta, dv = self.increments(t)
        return MotionChunk(t=t, pos=tr.pos, v_n=tr.v_n, C_nb=tr.C_nb, omega_ib_b=tr.omega[0],
                           omega_dot_ib_b=tr.omega[1], omega_ddot_ib_b=tr.omega[2], omega_dddot_ib_b=tr.omega[3],
                           f_b=tr.f_b, dtheta_b=dtheta, dv_b=dv)

    def iter_motion(self, rate_hz: float, chunk_s: float = 10.0, t_end: float | None = None) -> Iterator[MotionChunk]:
        """Consecutive chunks at ``rate_hz`` from 0 to ``t_end`` (default: the whole trajectory).

        Grid times are ``k / rate_hz`` computed by multiplication (no accumulated round-off);
        consecutive chunks share their boundary point.
        """
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"rate_hz = {rate_hz!r}: must be finite and > 0")
        if not (math.isfinite(chunk_s) and chunk_s > 0.0):
            raise ValueError(f"chunk_s = {chunk_s!r}: must be finite and > 0")
        t_end = self.duration_s if t_end is None else t_end
        if not 0.0 < t_end <= self.duration_s + 1e-9:
            raise ValueError(f"t_end = {t_end!r}: must be in (0, {self.duration_s}] s")
        dt = 1.0 / rate_hz
        n_total = int(math.floor(t_end * rate_hz + 1e-9))
        per = max(1, int(round(chunk_s * rate_hz)))
        k = 0
        while k < n_total:
            n = min(per, n_total - k)
            yield self._chunk((k + np.arange(n + 1)) * dt)
            k += n
