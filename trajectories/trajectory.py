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
   interval. Slow content (``2 pi f_max h <= 0.05``, ``f_max`` the highest frequency of the
   terms active in the chunk): two-point Hermite quadrature from the analytic derivatives
   0..3 of both rates at the grid points (exact for degree 7; error
   ``h^9 x^(8) (4!)^2 / (8! 9!)``, relative below 1e-17), except on intervals that touch a
   profile knot, where the rate's third derivative may jump (the bank of a turn is C3, so
   the roll rate is C2) and those use the Gauss-Legendre rule below. Otherwise
   Gauss-Legendre quadrature of the rates at interior nodes: the fewest ``n >= 4`` nodes
   (:func:`gauss_size`) whose error bound ``(n!)^4 / ((2n+1) ((2n)!)^3) (w h)^(2n)``
   (A&S 25.4.30) at twice ``w = 2 pi f_max`` (second harmonics of products of terms) is below
   2e-16, on equal sub-intervals only beyond 100 nodes (relative quadrature error below
   2e-16 for content up to ``2 f_max``). Node ``m`` is at ``t_i + h_i u_m`` and the tone
   phases there are ``(w t_i + p) + w h_i u_m`` by angle addition (:func:`.profiles.tones`),
   the ``(sin, cos)(w t_i + p)`` shared with the grid point. Where it costs less
   (:func:`_taylor_pays`: many tones, e.g. random vibration), each tone group's sum is
   expanded once per interval in a Taylor polynomial about ``t_i + c0`` (phases by angle
   addition) of the degree :func:`tone_taylor_degree` whose Lagrange remainder,
   ``a w^k (w r)^(D+1-k) / (D+1-k)!`` for derivative ``k`` at offsets up to ``r``, is below
   ``TONE_TAYLOR_TOL = 1e-17`` of the tone's scale, and the nodes evaluate the polynomial.
   The only inexactness is where a sample interval straddles a knot strictly
   inside it (a jump in the fourth derivative of a C3 profile): a relative error of order
   ``(h/T_ramp)^5``, ~1e-12 for 200 Hz and 1 s ramps.

Speed: steps 1-3 run in compiled point-wise kernels below (numba; the jet recurrences of
:mod:`.jet` on one sample at a time, no temporaries): ``_path_kernel`` (path attitude,
velocity, position with the DOP853 dense output evaluated exactly as scipy does) and
``_rates_kernel`` (body rate, specific force and their derivatives, with WGS-84 gravity as
a jet of latitude and height), with ``_body_kernel`` between them (body rotations: spins,
tonal and random vibration, coning; sensor offsets: linear vibration, sculling, lever arm).
:meth:`Trajectory._truth_reference` is the numpy-jet reference they are tested against.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from ins_sim.core import earth as E
from ins_sim.core.motion import MotionChunk
from ins_sim.core.rotations import skew

from . import earth_jets as EJ
from . import jet as J
from ._kernels import _body_kernel, _hermite_increments, _path_kernel, _rates_kernel, _tone_phases, _tone_taylor
from .catalogue import catalogue_path
from .jet import Jet
from .profiles import RAMP_MAX_ORDER, RAMP_TABLE
from .program import G0_BANK, AxisRotation, LinearOffset, Program, compile_spec
from .spec import MotionSpec, load_spec

#: Gauss-Legendre sizing (module docstring, step 4): relative error bound, frequency margin
#: (second harmonics: products of tones, centripetal terms) and largest rule.
GAUSS_TOL = 2e-16
GAUSS_MARGIN = 2.0
GAUSS_MAX_NODES = 100
#: Per-interval Taylor polynomials of the tone sums at quadrature nodes (module docstring,
#: step 4): truncation bound relative to each tone's scale, and largest degree.
TONE_TAYLOR_TOL = 1e-17
TONE_TAYLOR_MAX_DEGREE = 40
#: Operations per tone and node of a direct tone sum, relative to one Taylor multiply-add.
TONE_DIRECT_COST = 12


def _gauss_error_bound(n: int, wh: float) -> float:
    """``(n!)^4 / ((2n+1) ((2n)!)^3) (w h)^(2n)``: the n-point Gauss-Legendre error on an
    interval ``h`` relative to ``h max|f|`` for content up to ``w`` rad/s (the remainder
    ``h^(2n+1) (n!)^4 / ((2n+1) ((2n)!)^3) f^(2n)``, Abramowitz & Stegun 25.4.30)."""
    return math.exp(
        4.0 * math.lgamma(n + 1) - math.log(2 * n + 1) - 3.0 * math.lgamma(2 * n + 1) + 2 * n * math.log(wh)
    )


def gauss_size(w_h: float) -> tuple[int, int]:
    """``(n, n_sub)``: the fewest nodes ``n >= 4`` (on ``n_sub`` equal sub-intervals, as few
    as possible with ``n <= GAUSS_MAX_NODES``) whose error bound at ``GAUSS_MARGIN * w_h``
    is below ``GAUSS_TOL``."""
    x = GAUSS_MARGIN * w_h
    n_sub = 1
    while True:
        for n in range(4, GAUSS_MAX_NODES + 1):
            if x <= 0.0 or _gauss_error_bound(n, x / n_sub) <= GAUSS_TOL:
                return n, n_sub
        n_sub += 1


@lru_cache(maxsize=64)
def _gauss_rule(n: int, n_sub: int) -> tuple[np.ndarray, np.ndarray]:
    """Composite Gauss-Legendre rule on [0, 1]: node fractions ``u`` and weights."""
    x, w = np.polynomial.legendre.leggauss(n)
    sub = np.arange(n_sub)[:, None]
    return ((sub + 0.5 * (x[None, :] + 1.0)) / n_sub).ravel(), np.broadcast_to(
        0.5 * w / n_sub, (n_sub, n)
    ).ravel().copy()


@dataclass(frozen=True)
class _Phases:
    """Tone phases ``(sin, cos)(w t_base + p)`` of the tone terms active on a chunk
    (:func:`._kernels._tone_phases`), shared between the grid and its quadrature nodes;
    ``cols[id(term)]`` is the term's column range, ``coef`` the transposed coefficients
    ``(k, j)`` of :func:`_signed_tone_coefficients`."""

    cols: dict
    w: np.ndarray
    coef: np.ndarray
    p: np.ndarray
    sc: np.ndarray
    amp: np.ndarray

    def rows(self, idx) -> _Phases:
        return _Phases(self.cols, self.w, self.coef, self.p, np.ascontiguousarray(self.sc[idx]), self.amp)

    def group(self, term) -> int:
        """Index of ``term`` among the tone groups (:meth:`groups`)."""
        return sorted(self.cols.values()).index(self.cols[id(term)])

    def groups(self) -> np.ndarray:
        """Column ranges ``(lo, hi)`` of the tone terms, in column order."""
        return np.array(sorted(self.cols.values()), dtype=np.int64).reshape(-1, 2)

    def taylor(self, c0: float, degree: int) -> np.ndarray:
        """Per base time and tone group, the Taylor coefficients (degree ``degree``) of the
        group's tone sum about ``t_base + c0`` (:func:`._kernels._tone_taylor`)."""
        arg = self.w * c0
        out = np.empty((self.sc.shape[0], len(self.cols), degree + 1))
        coef_t = np.ascontiguousarray(_signed_tone_coefficients(self.amp, self.w, degree).T)
        _tone_taylor(self.sc, coef_t, np.cos(arg), np.sin(arg), self.groups(), out)
        return out


def _signed_tone_coefficients(amp: np.ndarray, w: np.ndarray, order: int) -> np.ndarray:
    """``coef[j, k] = s_k a_j w_j^k / k!``, ``s_k = +1, +1, -1, -1`` for ``k mod 4 = 0..3``:
    the Taylor coefficient ``k`` of ``a sin(w t + p)`` is ``coef[j, k]`` times the sine
    (even ``k``) or cosine (odd ``k``) of the phase (:func:`.profiles.tones`)."""
    k = np.arange(order + 1)
    mag = np.cumprod(np.concatenate([np.ones((len(w), 1)), w[:, None] / k[None, 1:]], axis=1), axis=1)
    return np.ascontiguousarray(amp[:, None] * mag * np.where(k % 4 < 2, 1.0, -1.0)[None, :])


def _taylor_pays(n_tones: int, n_groups: int, n_nodes: int, degree: int, order: int) -> bool:
    """Whether per-interval Taylor polynomials (:func:`._kernels._tone_taylor`, one
    multiply-add per tone and degree, then Horner per node, group and order) cost less than
    summing every tone at every node (:func:`._kernels._tone_sum`: an angle addition and a
    multiply-add per order, ~``TONE_DIRECT_COST`` operations)."""
    taylor = (degree + 1) * (n_tones + n_nodes * n_groups * (order + 1))
    return taylor < TONE_DIRECT_COST * n_nodes * n_tones


def tone_taylor_degree(w_r: float, order: int) -> int | None:
    """Degree ``D`` of the per-interval Taylor polynomial of a tone sum (module docstring,
    step 4) for ``w_r = w_max r`` (``r`` the largest node offset from the centre) so that
    derivative ``order`` is within ``TONE_TAYLOR_TOL`` of the tone's own scale: the Lagrange
    remainder of the ``k``-th derivative, ``a w^k (w r)^(D+1-k) / (D+1-k)!``, relative to
    ``a w^k``. ``None`` beyond ``TONE_TAYLOR_MAX_DEGREE`` (tones are then summed directly)."""
    term, n = 1.0, 0
    while True:
        n += 1
        term *= w_r / n
        if term <= TONE_TAYLOR_TOL:
            d = n - 1 + order
            return d if d <= TONE_TAYLOR_MAX_DEGREE else None
        if n + order > TONE_TAYLOR_MAX_DEGREE:
            return None


def _hermite_weights(m: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Two-point Hermite quadrature on [0, 1] with derivatives ``0..m-1`` at both ends:
    ``int_0^1 p = sum_k alpha_k p^(k)(0) + beta_k p^(k)(1)``, exact for degree ``2m - 1``.

    Solved at import from the monomial exactness conditions in exact rational arithmetic
    (``alpha = [1/2, 3/28, 1/84, 1/1680]``, ``beta_k = (-1)^k alpha_k`` for ``m = 4``).
    """
    n = 2 * m
    rows = []
    for d in range(n):  # p = x^d
        row = []
        for k in range(m):  # derivative k at 0, then at 1
            row.append(Fraction(math.factorial(d)) if k == d else Fraction(0))
        for k in range(m):
            row.append(Fraction(math.factorial(d), math.factorial(d - k)) if k <= d else Fraction(0))
        rows.append(row + [Fraction(1, d + 1)])
    for col in range(n):  # Gauss-Jordan elimination
        piv = next(r for r in range(col, n) if rows[r][col] != 0)
        rows[col], rows[piv] = rows[piv], rows[col]
        rows[col] = [x / rows[col][col] for x in rows[col]]
        for r in range(n):
            if r != col and rows[r][col] != 0:
                f = rows[r][col]
                rows[r] = [a - f * b for a, b in zip(rows[r], rows[col], strict=True)]
    sol = [rows[r][n] for r in range(n)]
    return np.array([float(x) for x in sol[:m]]), np.array([float(x) for x in sol[m:]])


_HERMITE_A, _HERMITE_B = _hermite_weights(4)
#: Largest ``2 pi f_max h`` for which increments use two-point Hermite quadrature; its
#: error is ``h^9 f^(8) (4!)^2 / (8! 9!)`` (Davis & Rabinowitz, *Methods of Numerical
#: Integration*, 2.7), relative ``4e-8 (w h)^8 < 2e-18`` below this limit.
HERMITE_MAX_WH = 0.05
#: Earth constants for the compiled kernels, passed as an argument (numba's cache would
#: otherwise keep stale copies of another module's globals).
_EARTH_CONSTS = np.array(
    [E.A, E.E2, E.RATE, E.GAMMA_E, E.SOMIGLIANA_K, 2.0 / E.A * (1.0 + E.F + E.M_RATIO), 4.0 * E.F / E.A, 3.0 / E.A**2]
)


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
    """``Rz(yaw) Ry(pitch) Rx(roll)`` on jets (see :func:`ins_sim.core.rotations.euler_to_dcm`)."""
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


def _vee(m: Jet) -> Jet:
    c = m.c
    return Jet(
        0.5 * np.stack([c[..., 2, 1] - c[..., 1, 2], c[..., 0, 2] - c[..., 2, 0], c[..., 1, 0] - c[..., 0, 1]], axis=-1)
    )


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
        self._dense = self._pack_dense()
        self._tone_data = {id(term): self._tone_coefficients(term) for term in self._tone_terms(-math.inf, math.inf)}

    # construction ---------------------------------------------------------------------
    @classmethod
    def from_toml(cls, path_or_text: str | Path) -> Trajectory:
        return cls(load_spec(path_or_text))

    @classmethod
    def from_catalogue(cls, name: str) -> Trajectory:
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
        for a, b in itertools.pairwise(knots):
            if b - a < 1e-12:
                continue
            sol = solve_ivp(rhs, (a, b), pos * scale, method="DOP853", rtol=1e-13, atol=1e-9, dense_output=True)
            if not sol.success:
                raise RuntimeError(f"trajectory '{self.name}': path integration failed on [{a}, {b}] s: {sol.message}")
            pieces.append((a, b, sol.sol, scale))
            pos = sol.y[:, -1] / scale
        return pieces

    def _pack_dense(self) -> tuple[np.ndarray, ...]:
        """The dense-output pieces as flat arrays for :func:`._kernels._dense_position`."""
        seg_off, t_old, h, F, y_old = [0], [], [], [], []
        for _, _, sol, _ in self._pieces:
            for ip in sol.interpolants:
                t_old.append(ip.t_old)
                h.append(ip.h)
                F.append(ip.F)
                y_old.append(ip.y_old)
            if not np.array_equal(sol.ts[:-1], np.array(t_old[seg_off[-1] :])):
                raise AssertionError("dense output segments out of order")
            seg_off.append(len(t_old))
        return (
            np.array([p[0] for p in self._pieces]),
            np.array(seg_off, dtype=np.int64),
            np.array(t_old),
            np.array(h),
            np.ascontiguousarray(np.array(F)),
            np.array(y_old),
            np.array(self._pieces[0][3], dtype=float),
        )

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
    def _attitude(self, t: np.ndarray, order: int, split=None) -> tuple[Jet, Jet]:
        """``(C_nb0, C_nb)``: path-with-mount attitude and full attitude, as matrix jets."""
        prog = self.program
        v, chi, gamma = prog.path(t, order + 1)
        bank = J.arctan(v.truncate(order) * chi.differentiate() / G0_BANK)
        c_nb0 = _euler_dcm(bank, gamma.truncate(order), chi.truncate(order))
        c_nb0 = Jet(np.matmul(c_nb0.c, prog.C_mount))
        return c_nb0, self._rotate(c_nb0, t, order, split)

    def _rotate(self, c_nb: Jet, t: np.ndarray, order: int, split=None) -> Jet:
        """Apply the body-rotation chain to the path attitude jet (constant where inactive);
        ``split`` as in :func:`.profiles.tones`."""
        prog = self.program
        t_lo, t_hi = float(t.min()), float(t.max())
        const = None
        for rot in prog.rotations:
            if rot.window.overlaps(t_lo, t_hi):
                if const is not None:
                    c_nb = Jet(np.matmul(c_nb.c, const))
                    const = None
                c_nb = J.matmul(c_nb, rot.matrix(t, order, split))
            else:
                m = rot.matrix(np.array([t_lo]), 0).c[0, 0]
                const = m if const is None else const @ m
        if const is not None:
            c_nb = Jet(np.matmul(c_nb.c, const))
        return c_nb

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
        tr = self._truth(t.ravel(), omega_order, 0)[0]
        if t.ndim == 1:
            return tr
        sh = t.shape
        return Truth(
            t,
            tr.pos.reshape(sh + (3,)),
            tr.v_n.reshape(sh + (3,)),
            tr.C_nb.reshape(sh + (3, 3)),
            [w.reshape(sh + (3,)) for w in tr.omega],
            tr.f_b.reshape(sh + (3,)),
        )

    def _truth(
        self,
        t: np.ndarray,
        omega_order: int,
        f_order: int,
        split: tuple[np.ndarray, np.ndarray] | None = None,
        phases: _Phases | None = None,
    ) -> tuple[Truth, np.ndarray, np.ndarray]:
        """Truth at the 1-D times ``t`` by the compiled evaluator, plus ``omega_ib_b`` and
        ``f_b`` with their derivatives as arrays ``(omega_order + 1, N, 3)`` and
        ``(f_order + 1, N, 3)``. Same equations as
        :meth:`_truth_reference` (module docstring); agrees with it to round-off.

        ``split = (t_base, tau)``, ``t_base`` ``(M,)`` and ``tau`` ``(M, n)``, gives
        ``t = (t_base[:, None] + tau).ravel()`` for the tone phases (:func:`.profiles.tones`);
        ``phases`` are those of ``t_base`` if already known (:meth:`_phases`)."""
        self._check_times(t)
        prog = self.program
        wgs84 = prog.earth == "wgs84"
        m, n = int(omega_order), int(f_order)
        has_offsets = bool(prog.offsets) or bool(np.any(prog.lever_arm_b != 0.0))
        q_v = max(m, n + 1)  # velocity order: dv/dt for f_b, frame rates for omega
        p_c = max(m + 1, n)  # attitude order: dC/dt for omega
        p_att, q_pos = (max(p_c, q_v + 1), q_v + 1) if has_offsets else (p_c, max(m, n))
        if max(p_att + 1, q_v) > RAMP_MAX_ORDER:  # beyond the compiled tables: numpy jets
            if n:
                raise ValueError(f"f_order = {n}: the reference path gives f_b values only")
            tr = self._truth_reference(t, m, None if split is None else self._flat_split(split))
            return tr, np.stack(tr.omega), tr.f_b[None]
        n_s = len(t)
        t_lo, t_hi = float(t.min()), float(t.max())
        base, ramps = prog.path_table(t_lo, t_hi)
        c_out = np.empty((p_att + 1, n_s, 3, 3))
        v_out = np.empty((q_v + 1, 3, n_s))
        pos_out = np.empty((q_pos + 1, 3, n_s))
        _path_kernel(
            t,
            t_lo,
            base,
            ramps,
            RAMP_TABLE,
            p_att,
            q_v,
            q_pos,
            wgs84,
            np.ascontiguousarray(prog.C_mount),
            bool(np.array_equal(prog.C_mount, np.eye(3))),
            G0_BANK,
            _EARTH_CONSTS,
            *self._dense,
            c_out,
            v_out,
            pos_out,
        )
        ops = self._body_ops(t_lo, t_hi)
        offs = [o for o in prog.offsets if o.window.overlaps(t_lo, t_hi)]
        if ops or has_offsets:
            t_base, tau = (t, np.zeros((n_s, 1))) if split is None else split
            if phases is None:
                phases = self._phases(t_base, t_lo, t_hi)
            tau0 = np.ascontiguousarray(tau[0])
            arg = phases.w[:, None] * tau0[None, :]
            c0, degree = 0.0, None
            if split is not None and len(phases.w):  # nodes: tone sums by per-interval Taylor polynomials
                c0 = 0.5 * (float(tau.min()) + float(tau.max()))
                order = max(p_att, q_pos if has_offsets else 0)
                w_r = float(np.abs(phases.w).max()) * 0.5 * float(tau.max() - tau.min())
                degree = tone_taylor_degree(w_r, order)
                if degree is not None and not _taylor_pays(
                    len(phases.w), len(phases.cols), tau.shape[1], degree, order
                ):
                    degree = None
            poly = np.zeros((1, 1, 1)) if degree is None else phases.taylor(c0, degree)
            off_i = np.array([phases.cols[id(o)] + (phases.group(o),) for o in offs], dtype=np.int64).reshape(-1, 3)
            off_f = np.array([(o.window.start, o.window.end, o.ramp_s) for o in offs], dtype=float).reshape(-1, 3)
            off_axis = np.array([o.axis for o in offs], dtype=float).reshape(-1, 3)
            c_nb = np.empty_like(c_out)
            pos_b = np.empty((q_pos + 1, 3, n_s)) if has_offsets else pos_out
            v_b = np.empty((q_v + 1, 3, n_s)) if has_offsets else v_out
            _body_kernel(
                t,
                tau.shape[1],
                np.ascontiguousarray(tau),
                tau0,
                phases.sc,
                phases.w,
                phases.coef,
                np.cos(arg),
                np.sin(arg),
                poly,
                degree is not None,
                c0,
                *self._ops_arrays(ops, phases),
                off_i,
                off_f,
                off_axis,
                prog.lever_arm_b.astype(float),
                bool(np.any(prog.lever_arm_b != 0.0)),
                RAMP_TABLE,
                p_att,
                q_pos,
                q_v,
                has_offsets,
                wgs84,
                _EARTH_CONSTS,
                c_out,
                pos_out,
                c_nb,
                pos_b,
                v_b,
            )
            pos_arr, v_arr = pos_b, v_b
        else:
            c_nb, pos_arr, v_arr = c_out, pos_out, v_out
        w_out = np.empty((m + 1, n_s, 3))
        f_out = np.empty((n + 1, n_s, 3))
        g_flat = self.earth.gravity_m_per_s2 if isinstance(self.earth, E.FlatEarth) else 0.0
        _rates_kernel(c_nb, pos_arr, v_arr, m, n, wgs84, g_flat, _EARTH_CONSTS, w_out, f_out)
        tr = Truth(
            t,
            np.ascontiguousarray(pos_arr[0].T),
            np.ascontiguousarray(v_arr[0].T),
            c_nb[0],
            [w_out[k] for k in range(m + 1)],
            f_out[0],
        )
        return tr, w_out, f_out

    @staticmethod
    def _flat_split(split: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """``(t_base (M,), tau (M, n))`` as flat arrays matching ``t`` (for the reference)."""
        t_base, tau = split
        return np.repeat(t_base, tau.shape[1]), tau.ravel()

    # compiled body terms ---------------------------------------------------------------
    def _tone_terms(self, t_lo: float, t_hi: float) -> list:
        """The tone-driven terms (vibration rotations, linear offsets) active on ``[t_lo, t_hi]``."""
        prog = self.program
        rots = [r for r in prog.rotations if isinstance(r, AxisRotation) and not r.ramps]
        return [x for x in rots + list(prog.offsets) if x.window.overlaps(t_lo, t_hi)]

    @staticmethod
    def _tone_coefficients(term) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(w, coef, p, a)`` with ``coef`` as :func:`_signed_tone_coefficients`."""
        amp = np.asarray(term.tone_amplitude_m if isinstance(term, LinearOffset) else term.tone_a, dtype=float)
        w = 2.0 * np.pi * np.asarray(term.tone_f, dtype=float)
        return w, _signed_tone_coefficients(amp, w, RAMP_MAX_ORDER + 1), np.asarray(term.tone_p, dtype=float), amp

    def _phases(self, t_base: np.ndarray, t_lo: float, t_hi: float) -> _Phases:
        """Tone phases at ``t_base`` of the tone terms active on ``[t_lo, t_hi]``."""
        terms = self._tone_terms(t_lo, t_hi)
        data = [self._tone_data[id(x)] for x in terms]
        sizes = np.cumsum([0] + [len(d[0]) for d in data])
        cols = {id(x): (int(sizes[i]), int(sizes[i + 1])) for i, x in enumerate(terms)}
        w = np.concatenate([d[0] for d in data]) if data else np.zeros(0)
        coef = np.concatenate([d[1] for d in data]) if data else np.zeros((0, RAMP_MAX_ORDER + 2))
        p = np.concatenate([d[2] for d in data]) if data else np.zeros(0)
        amp = np.concatenate([d[3] for d in data]) if data else np.zeros(0)
        sc = np.empty((len(t_base), len(w), 2))
        if len(w):
            _tone_phases(np.ascontiguousarray(t_base), w, p, sc)
        return _Phases(cols, w, np.ascontiguousarray(coef.T), p, sc, amp)

    def _body_ops(self, t_lo: float, t_hi: float) -> list[tuple[int, Any]]:
        """The rotation chain on ``[t_lo, t_hi]`` as :func:`._kernels._body_kernel` ops, the
        inactive terms folded into constants exactly as :meth:`_rotate` does."""
        ops: list[tuple[int, Any]] = []
        const = None
        for rot in self.program.rotations:
            if rot.window.overlaps(t_lo, t_hi):
                if const is not None:
                    ops.append((0, const))
                    const = None
                ops.append(
                    (
                        1
                        if isinstance(rot, AxisRotation) and rot.ramps
                        else (2 if isinstance(rot, AxisRotation) else 3),
                        rot,
                    )
                )
            else:
                m = rot.matrix(np.array([t_lo]), 0).c[0, 0]
                const = m if const is None else const @ m
        if const is not None:
            ops.append((0, const))
        return ops

    @staticmethod
    def _ops_arrays(items: list, phases: _Phases) -> tuple[np.ndarray, ...]:
        """Pack :meth:`_body_ops` into ``ops_i, ops_f, ops_m, ops_k, ops_k2, ramp_rows``."""
        n = len(items)
        ops_i = np.zeros((n, 4), dtype=np.int64)
        ops_f = np.zeros((n, 5))
        ops_m = np.zeros((n, 3, 3))
        ops_k = np.zeros((n, 3, 3))
        ops_k2 = np.zeros((n, 3, 3))
        ramp_rows: list[tuple[float, float, float, int]] = []
        for r, (kind, x) in enumerate(items):
            ops_i[r, 0] = kind
            if kind == 0:
                ops_m[r] = x
                continue
            if kind == 3:
                ops_m[r] = x.frame
                ops_f[r] = (x.window.start, x.window.end, x.ramp_s, x.half_angle_rad, 2.0 * math.pi * x.frequency_hz)
                continue
            ops_k[r] = skew(x.axis)
            ops_k2[r] = ops_k[r] @ ops_k[r]
            if kind == 1:
                ops_i[r, 1:3] = (len(ramp_rows), len(ramp_rows) + len(x.ramps))
                ramp_rows += [(q.t0, q.duration, q.delta, q.n_int) for q in x.ramps]
            else:
                ops_i[r, 1:] = phases.cols[id(x)] + (phases.group(x),)
                ops_f[r, :3] = (x.window.start, x.window.end, x.ramp_s)
        return ops_i, ops_f, ops_m, ops_k, ops_k2, np.array(ramp_rows, dtype=float).reshape(-1, 4)

    def _offset_point(
        self, t: np.ndarray, c_nb0: Jet, c_nb: Jet, base: list[Jet], q: int, split=None
    ) -> tuple[list[Jet], list[Jet]]:
        """Position (order ``q + 1``) and velocity (order ``q``) of the displaced sensor point."""
        kind = self.program.earth
        d_b = Jet.constant(0.0, q + 1, t.shape + (3,))
        for off in self.program.offsets:
            d_b = d_b + off.displacement(t, q + 1, split)
        d_n = J.matmul(c_nb0, d_b)
        if np.any(self.program.lever_arm_b != 0.0):
            d_n = d_n + Jet(np.matmul(c_nb.truncate(q + 1).c, self.program.lever_arm_b))
        pos = EJ.offset_position(kind, base, [d_n[..., i] for i in range(3)])
        return pos, EJ.velocity_from_position(kind, pos)

    def _truth_reference(
        self, t: np.ndarray, omega_order: int = 3, split: tuple[np.ndarray, np.ndarray] | None = None
    ) -> Truth:
        """The numpy-jet reference evaluator of the truth (module docstring, steps 1-3);
        ``split = (t_base, tau)`` (same shape as ``t``) as in :func:`.profiles.tones`."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        self._check_times(t)
        kind = self.program.earth
        q = max(omega_order, 1)  # velocity order (dv/dt for f_b)
        has_offsets = bool(self.program.offsets) or np.any(self.program.lever_arm_b != 0.0)
        p_att = omega_order + 1 if not has_offsets else max(omega_order + 1, q + 1)
        v_path = self._path_velocity(t, q + 1)
        base = self._path_position(t, q + 1, v_path)
        c_nb0, c_nb = self._attitude(t, p_att, split)
        if has_offsets:
            pos, v_n = self._offset_point(t, c_nb0, c_nb, base, q, split)
        else:
            pos, v_n = base, [v.truncate(q) for v in v_path]

        # body rate and its derivatives
        pa = omega_order + 1
        c = c_nb.truncate(pa)
        c_bn = J.transpose(c.truncate(pa - 1))
        w_nb = _vee(J.matmul(c_bn, c.differentiate()))
        ie, en = EJ.frame_rates(kind, [p.truncate(omega_order) for p in pos], [v.truncate(omega_order) for v in v_n])
        w_in = J.stack([a + b for a, b in zip(ie, en, strict=True)], axis=-1)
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
        t = self._check_grid(t)
        w_h = self._w_h(t)
        phases = self._phases(t, float(t[0]), float(t[-1]))
        if w_h <= HERMITE_MAX_WH:
            _, w, f = self._truth(t, 3, 3, phases=phases)
            return self._increments_hermite(t, w_h, w, f, phases)
        return self._increments_gauss(t, w_h, phases=phases)

    def _increments_hermite(
        self, t: np.ndarray, w_h: float, w: np.ndarray, f: np.ndarray, phases: _Phases | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Two-point Hermite quadrature from the derivatives ``w``, ``f`` (0..3) on the grid,
        except on intervals that touch a profile knot (closed interval): there the third
        derivative of the rate may jump and a grid point exactly on the knot carries only one
        side of it, so those intervals use Gauss-Legendre nodes (module docstring, step 4)."""
        dtheta, dv = _hermite_increments(np.diff(t), w, f, _HERMITE_A, _HERMITE_B)
        knots = self.program.profile_knots
        knots = knots[(knots >= t[0]) & (knots <= t[-1])]
        if len(knots):
            j = np.searchsorted(t, knots, side="left")
            on_grid = t[np.minimum(j, len(t) - 1)] == knots
            sel = np.unique(np.concatenate([j - 1, j[on_grid]]))
            sel = sel[(sel >= 0) & (sel < len(t) - 1)]
            dtheta[sel], dv[sel] = self._increments_gauss(t, w_h, select=sel, phases=phases)
        return dtheta, dv

    @staticmethod
    def _check_grid(t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if t.ndim != 1 or len(t) < 2 or np.any(np.diff(t) <= 0.0):
            raise ValueError("increments need a strictly increasing grid of at least 2 times")
        return t

    def _w_h(self, t: np.ndarray) -> float:
        """``2 pi f_max h_max`` of the grid ``t``: what selects the quadrature."""
        return 2.0 * math.pi * self.program.f_max_hz(float(t[0]), float(t[-1])) * float(np.diff(t).max())

    def _increments_gauss(
        self,
        t: np.ndarray,
        w_h: float,
        reference: bool = False,
        select: np.ndarray | None = None,
        phases: _Phases | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Increments by Gauss-Legendre quadrature of the rates at interior nodes (module
        docstring, step 4) over all intervals of ``t`` or the ``select``-ed ones;
        ``reference`` evaluates the nodes with the numpy-jet evaluator. Node ``m`` of the
        interval from ``t_i`` is at ``t_i + tau_im`` with ``tau_im = h_i u_m`` (tone phases by
        angle addition, :func:`.profiles.tones`); ``phases`` are the grid's (:meth:`_phases`)."""
        h = np.diff(t)
        left0 = t[:-1]
        rows: slice | np.ndarray = slice(0, len(t) - 1)
        if select is not None:
            h, left0, rows = h[select], left0[select], select
        u, wq = _gauss_rule(*gauss_size(w_h))
        tau = h[:, None] * u[None, :]
        nodes = (left0[:, None] + tau).ravel()
        if reference:
            tr = self._truth_reference(nodes, 0, self._flat_split((left0, tau)))
        else:
            tr = self._truth(nodes, 0, 0, (left0, tau), None if phases is None else phases.rows(rows))[0]
        wts = wq[None, :] * h[:, None]
        dtheta = np.einsum("nm,nmi->ni", wts, tr.omega[0].reshape(tau.shape + (3,)))
        dv = np.einsum("nm,nmi->ni", wts, tr.f_b.reshape(tau.shape + (3,)))
        return dtheta, dv

    def motion(self, t0: float, n_intervals: int, dt: float) -> MotionChunk:
        """Truth on the grid ``t0 + k dt``, ``k = 0..n_intervals``, as a :class:`MotionChunk`."""
        return self._chunk(t0 + dt * np.arange(n_intervals + 1))

    def _chunk(self, t: np.ndarray) -> MotionChunk:
        t = self._check_grid(t)
        w_h = self._w_h(t)
        hermite = w_h <= HERMITE_MAX_WH
        phases = self._phases(t, float(t[0]), float(t[-1]))
        tr, w, f = self._truth(t, 3, 3 if hermite else 0, phases=phases)
        if hermite:
            dtheta, dv = self._increments_hermite(t, w_h, w, f, phases)
        else:
            dtheta, dv = self._increments_gauss(t, w_h, phases=phases)
        return MotionChunk(
            t=t,
            pos=tr.pos,
            v_n=tr.v_n,
            C_nb=tr.C_nb,
            omega_ib_b=tr.omega[0],
            omega_dot_ib_b=tr.omega[1],
            omega_ddot_ib_b=tr.omega[2],
            omega_dddot_ib_b=tr.omega[3],
            f_b=tr.f_b,
            dtheta_b=dtheta,
            dv_b=dv,
        )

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
        n_total = math.floor(t_end * rate_hz + 1e-9)
        per = max(1, round(chunk_s * rate_hz))
        k = 0
        while k < n_total:
            n = min(per, n_total - k)
            yield self._chunk((k + np.arange(n + 1)) * dt)
            k += n
