"""Strapdown navigation in NED from gyro and accelerometer increments (WGS-84 or flat Earth).

Inputs are the increments of an ideal or simulated IMU over consecutive intervals ``dt``:
``dtheta_b`` (rad, integral of ``omega_ib_b``) and ``dv_b`` (m/s, integral of ``f_b`` in body
axes). ``N`` consecutive samples (``N = 1, 2, 3`` for coning ``"none"``, ``"two-sample"``,
``"three-sample"``) form one update interval ``T = N dt``; the state is produced at the end
of each interval. Attitude is carried as the scalar-first quaternion ``q_nb``, renormalised
after every update (it is exported as ``C_nb``).

Body-frame integrals over ``[t_{m-1}, t_m]`` (Savage, *Strapdown Analytics*, 2nd ed., ch. 7,
and "Strapdown inertial navigation integration algorithm design", JGCD 21(1-2), 1998),
``alpha = sum d_i``, ``nu = sum u_i`` (``d_i``, ``u_i`` the gyro and accelerometer samples):

- rotation vector ``phi = alpha + sum_{i<j} k_ij d_i x d_j``: two-sample
  ``(2/3) d1 x d2``; three-sample ``(9/20) d1 x d3 + (27/40) d2 x (d3 - d1)`` (Ignagni 1990,
  the coning-optimal set; see docs/physics.md §8.1 for why not 33/80, 57/80);
- velocity ``dv_b = nu + (1/2) alpha x nu + sum_ij s_ij (d_i x u_j + u_i x d_j)`` with
  ``s_ij = k_ij`` (sculling dual to the coning algorithm, Ignagni 1998; two-sample
  ``(2/3)(d1 x u2 + u1 x d2)``), plus the higher-order rotation terms of Savage's exact
  constant-rate form, ``((1-cos a)/a^2 - 1/2) alpha x nu + ((a - sin a)/a^3) alpha x (alpha x nu)``,
  ``a = |alpha|``;
- position ("scrolling", Savage 1998 part 2, eq 55-58): the double integral
  ``dr_b = int_0^T int_0^t C_b(t_{m-1})b(s) f(s) ds dt``, its first-order part computed exactly
  for ``omega`` and ``f`` polynomials of degree ``N - 1`` fitted to the samples
  (``S_nu + int (T - s) alpha(s) x f(s) ds``), plus the constant-rate higher-order terms
  ``T [((a - sin a)/a^3 - 1/6) alpha x nu + ((cos a - 1 + a^2/2)/a^4) alpha x (alpha x nu)]``.

Navigation frame (NED) over the interval, with mid-interval values predicted from the
state and this interval's own increments (so the scheme needs no history and is second
order or better in every term):

- midpoint prediction ``v_{m-1/2} = v_{m-1} + a T/2``, ``pos_{m-1/2}`` from the displacement
  ``v_{m-1} T/2 + a T^2/8`` with ``a T = (I - zeta_0 x / 2) C_nb dv_b + G_{m-1} T`` and
  ``zeta_0`` the n-frame rotation at the start (the ``zeta_0`` term matters: without it a
  static system sees a spurious ``v_mid`` of ``omega_ie x g T^2/4`` and drifts);
- ``zeta = (omega_ie_n + omega_en_n)(t_{m-1/2}) T``, the rotation of the n frame;
- with ``A(t) = C_n(t_{m-1})^n(t) ~ I - zeta t/T x`` and ``U(t)`` the specific-force integral
  in the frame ``n(t_{m-1})`` (``U(T) = C_nb dv_b``, ``int U = C_nb dr_b``), integration by
  parts of ``int A dU`` gives, to second order in ``zeta`` and exactly for linear ``dU/dt``,
  ``dv_n = U(T) - zeta x U(T) + zeta x (C_nb dr_b) / T + (zeta x)^2 U(T) / 6`` and
  ``dr_n = C_nb dr_b - (T/6) zeta x U(T) + (T/24) (zeta x)^2 U(T)``. (The symmetric
  ``(I - zeta x/2 + ...) U(T)`` form is exact only for ``dU/dt`` constant in ``n(t_{m-1})``,
  which a static system on a rotating Earth is not: it leaves an ``(omega_ie T)^2 g / 12``
  bias.)
- ``G = g - (2 omega_ie_n + omega_en_n) x v_n``; displacement
  ``D = v_{m-1} T + dr_n + (T^2/2) G(t_{m-1} + T/3)`` (exact for linear ``G``);
  velocity ``v_m = v_{m-1} + dv_n + g_{m-1/2} T - (2 omega_ie_n + omega_en_n)_{m-1/2} x D``;
- position ``pos_m = pos_{m-1} + position_rate(pos_{m-1/2}, D)`` (the position rate is linear
  in the velocity: ``D_N/(R_M+h)``, ``D_E/((R_N+h) cos lat)``, ``-D_D`` on WGS-84, ``D`` flat);
- attitude ``q_m = q(-zeta) * q_{m-1} * q(phi)`` (Savage 1998 part 1, eq 13-18).

The reference path below is plain numpy calling the Earth model's own methods; the numba
path (:mod:`ins_sim.strapdown._kernels`) inlines the same maths and is tested against it. The
numba path forms the attitude update as ``q + (small change)`` (quaternions minus identity),
so that a static or slowly turning system does not collect a systematic rounding drift
(~1e-17 rad per update otherwise, i.e. micrometres of position over 10 minutes).
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from ins_sim.core.earth import WGS84, EarthModel, FlatEarth, Wgs84
from ins_sim.core.nav_state import NavSolution, NavState
from ins_sim.core.rotations import dcm_to_quat, quat_multiply, quat_to_dcm, rotvec_to_quat

from . import _kernels as jit

#: Allowed coning-correction names and the number of samples per update interval.
CONING_SAMPLES = {"none": 1, "two-sample": 2, "three-sample": 3}
#: Allowed backends.
BACKENDS = ("numba", "python")

#: Coning cross-product coefficients ``k_ij`` (i < j, 0-based) per group size.
_CONING = {
    1: {},
    2: {(0, 1): Fraction(2, 3)},
    3: {(0, 2): Fraction(9, 20), (0, 1): Fraction(27, 40), (1, 2): Fraction(27, 40)},
}


def _poly_moments(n: int) -> tuple[list[list[Fraction]], list[Fraction]]:
    """Exact first-order position integrals for polynomial ``omega``, ``f`` of degree ``n - 1``.

    With time in samples ``s in [0, n]`` and ``omega(s) = sum a_k s^k``, the samples are
    ``d = M a`` with ``M_jk = (j^{k+1} - (j-1)^{k+1})/(k+1)``; likewise ``u = M b`` for ``f``.
    Returns ``P`` and ``w`` such that ``int_0^T (T - t) alpha x f dt = T sum P_ij d_i x u_j``
    and ``S_nu = int_0^T nu dt = T sum w_j u_j`` (``alpha``, ``nu`` the running integrals).
    """
    m = [[Fraction((j + 1) ** (k + 1) - j ** (k + 1), k + 1) for k in range(n)] for j in range(n)]
    mi = _fraction_inverse(m)
    kp = [[Fraction(n ** (k + q + 3), (k + 1) * (k + q + 2) * (k + q + 3)) for q in range(n)] for k in range(n)]
    p = [
        [sum((mi[k][i] * kp[k][q] * mi[q][j] for k in range(n) for q in range(n)), Fraction(0)) / n for j in range(n)]
        for i in range(n)
    ]
    w = [
        sum((mi[q][j] * Fraction(n ** (q + 2), (q + 1) * (q + 2)) for q in range(n)), Fraction(0)) / n for j in range(n)
    ]
    return p, w


def _fraction_inverse(m: list[list[Fraction]]) -> list[list[Fraction]]:
    """Exact inverse of a small non-singular matrix by Gauss-Jordan elimination."""
    n = len(m)
    a = [row[:] + [Fraction(int(i == j)) for j in range(n)] for i, row in enumerate(m)]
    for c in range(n):
        p = next(r for r in range(c, n) if a[r][c] != 0)
        a[c], a[p] = a[p], a[c]
        a[c] = [x / a[c][c] for x in a[c]]
        for r in range(n):
            if r != c and a[r][c] != 0:
                a[r] = [x - a[r][c] * y for x, y in zip(a[r], a[c], strict=True)]
    return [row[n:] for row in a]


@dataclass(frozen=True)
class IncrementCoefficients:
    """Coefficients of one update interval of ``n`` samples (see the module docstring).

    ``B`` (n, n): ``dv_b`` first-order part ``sum B_ij d_i x u_j`` (rotation ``1/2`` plus the
    sculling ``k_ij`` antisymmetrically); ``P`` (n, n) and ``w`` (n,) the position integrals;
    the coning term is ``sum_{i<j} (B_ij - B_ji)/2 d_i x d_j``.
    """

    n: int
    B: np.ndarray
    P: np.ndarray
    w: np.ndarray


def increment_coefficients(coning: str) -> IncrementCoefficients:
    """The coefficient tables for a coning-correction name (one of :data:`CONING_SAMPLES`)."""
    return _coefficients(_check_coning(coning))


@functools.cache
def _coefficients(n: int) -> IncrementCoefficients:
    """Exact-fraction derivation of the tables, done once per group size."""
    b = [[Fraction(1, 2)] * n for _ in range(n)]
    for (i, j), k in _CONING[n].items():
        b[i][j] += k
        b[j][i] -= k
    p, w = _poly_moments(n)
    return IncrementCoefficients(n, np.array(b, dtype=float), np.array(p, dtype=float), np.array(w, dtype=float))


def _check_coning(coning: str) -> int:
    if coning not in CONING_SAMPLES:
        raise ValueError(f"coning = {coning!r}: allowed values are {', '.join(map(repr, CONING_SAMPLES))}")
    return CONING_SAMPLES[coning]


def _check_earth(earth: object) -> None:
    if not isinstance(earth, (Wgs84, FlatEarth)):
        raise ValueError(f"earth = {earth!r}: must be an ins_sim.core.earth.Wgs84 or FlatEarth instance")


class Strapdown:
    """Streaming strapdown integrator; state and an incomplete coning group carry over chunks.

    Parameters
    ----------
    initial : NavState
        State at the start of the first sample interval.
    dt : float
        IMU sample interval in s (> 0).
    earth : Wgs84 or FlatEarth
        Earth model; ``initial.pos`` follows its position convention. On WGS-84 the latitude
        must lie strictly inside (-pi/2, pi/2) (the longitude rate is singular at the poles).
    coning : {"none", "two-sample", "three-sample"}
        Samples per update (1, 2, 3) and the matching coning/sculling algorithm.
    backend : {"numba", "python"}
        The JIT kernel or the numpy reference path (same results to round-off).
    """

    def __init__(
        self,
        initial: NavState,
        dt: float,
        earth: EarthModel = WGS84,
        coning: str = "two-sample",
        backend: str = "numba",
    ) -> None:
        if not isinstance(initial, NavState):
            raise ValueError(f"initial = {initial!r}: must be a NavState")
        dt = float(dt)
        if not (np.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt = {dt!r} s: must be finite and > 0")
        _check_earth(earth)
        if backend not in BACKENDS:
            raise ValueError(f"backend = {backend!r}: allowed values are {', '.join(map(repr, BACKENDS))}")
        if isinstance(earth, Wgs84) and not abs(initial.pos[0]) < 0.5 * np.pi:
            raise ValueError(f"initial.pos[0] (latitude) = {initial.pos[0]!r} rad: must lie in (-pi/2, pi/2)")
        self.dt = dt
        self.earth = earth
        self.coning = coning
        self.backend = backend
        self.coefficients = increment_coefficients(coning)
        self._t0 = initial.t
        self._n_used = 0
        self._q = dcm_to_quat(initial.C_nb)
        self._v = np.array(initial.v_n, dtype=float)
        self._pos = np.array(initial.pos, dtype=float)
        self._pending_dtheta = np.empty((0, 3))
        self._pending_dv = np.empty((0, 3))

    @property
    def samples_per_update(self) -> int:
        """Samples per update interval (1, 2 or 3)."""
        return self.coefficients.n

    @property
    def n_pending(self) -> int:
        """Samples held back, waiting to complete an update interval."""
        return len(self._pending_dtheta)

    @property
    def state(self) -> NavState:
        """State at the last update epoch (pending samples are not included)."""
        return NavState(self._t0 + self._n_used * self.dt, self._pos.copy(), self._v.copy(), quat_to_dcm(self._q))

    def copy(self) -> Strapdown:
        """An independent integrator in the same state (the Earth model and tables shared)."""
        out = copy.copy(self)
        for name in ("_q", "_v", "_pos", "_pending_dtheta", "_pending_dv"):
            setattr(out, name, getattr(self, name).copy())
        return out

    def kernel_state(self) -> tuple:
        """``(n, B, P, w, earth_kind, g_flat, q, v, pos)``: what
        :func:`ins_sim.strapdown._kernels.run_groups` needs to integrate whole update intervals
        from within another numba kernel (with ``dt``), with the live state arrays ``q``, ``v``, ``pos`` (it
        updates them in place). The caller then reports the samples it used with
        :meth:`advanced`. Only with no samples pending (raises ValueError otherwise)."""
        if len(self._pending_dtheta):
            raise ValueError(f"Strapdown.kernel_state: {len(self._pending_dtheta)} samples are pending")
        c = self.coefficients
        return (
            c.n,
            c.B,
            c.P,
            c.w,
            jit.EARTH_FLAT if isinstance(self.earth, FlatEarth) else jit.EARTH_WGS84,
            self.earth.gravity_m_per_s2 if isinstance(self.earth, FlatEarth) else 0.0,
            self._q,
            self._v,
            self._pos,
        )

    def advanced(self, n_samples: int) -> None:
        """Account for ``n_samples`` (whole update intervals) integrated through :meth:`kernel_state`."""
        if n_samples % self.coefficients.n:
            raise ValueError(
                f"Strapdown.advanced: n_samples = {n_samples} is not a multiple of "
                f"{self.coefficients.n} samples per update"
            )
        self._n_used += n_samples

    def correct(self, phi_n: np.ndarray, dv_n: np.ndarray, pos: np.ndarray) -> None:
        """Closed-loop feedback at the current epoch: remove an estimated attitude error
        ``phi_n`` (``C_nb <- exp([phi_n x]) C_nb``, the phi convention of
        :mod:`ins_sim.core.rotations`), subtract ``dv_n`` and set the position to ``pos``.

        Only between update epochs (no samples pending), so the correction applies to a
        well-defined state.
        """
        if len(self._pending_dtheta):
            raise ValueError(
                f"Strapdown.correct: {len(self._pending_dtheta)} samples are pending; correct only at an update epoch"
            )
        q = quat_multiply(rotvec_to_quat(np.asarray(phi_n, dtype=float)), self._q)
        self._q = q / np.linalg.norm(q)
        self._v = self._v - np.asarray(dv_n, dtype=float)
        self._pos = np.array(pos, dtype=float)

    def run(self, dtheta_b: np.ndarray, dv_b: np.ndarray) -> NavSolution:
        """Consume ``(n, 3)`` gyro and accelerometer increments; return the new update epochs."""
        dtheta_b, dv_b = _check_increments(dtheta_b, dv_b)
        dtheta = np.concatenate([self._pending_dtheta, dtheta_b])
        dv = np.concatenate([self._pending_dv, dv_b])
        n = self.samples_per_update
        m = len(dtheta) // n
        used = m * n
        self._pending_dtheta = dtheta[used:].copy()
        self._pending_dv = dv[used:].copy()
        out_pos = np.empty((m, 3))
        out_v = np.empty((m, 3))
        out_C = np.empty((m, 3, 3))
        c = self.coefficients
        if self.backend == "numba":
            kind = jit.EARTH_FLAT if isinstance(self.earth, FlatEarth) else jit.EARTH_WGS84
            g_flat = self.earth.gravity_m_per_s2 if isinstance(self.earth, FlatEarth) else 0.0
            jit.run_groups(
                np.ascontiguousarray(dtheta[:used]),
                np.ascontiguousarray(dv[:used]),
                n,
                self.dt,
                c.B,
                c.P,
                c.w,
                kind,
                g_flat,
                self._q,
                self._v,
                self._pos,
                out_pos,
                out_v,
                out_C,
            )
        else:
            for k in range(m):
                sl = slice(k * n, (k + 1) * n)
                self._q, self._v, self._pos = _update_python(
                    self._q, self._v, self._pos, dtheta[sl], dv[sl], n * self.dt, c, self.earth
                )
                out_pos[k], out_v[k], out_C[k] = self._pos, self._v, quat_to_dcm(self._q)
        t = self._t0 + (self._n_used + n * np.arange(1, m + 1)) * self.dt
        self._n_used += used
        return NavSolution(t, out_pos, out_v, out_C)


def _check_increments(dtheta_b: np.ndarray, dv_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    out = []
    for name, x in (("dtheta_b", dtheta_b), ("dv_b", dv_b)):
        arr = np.asarray(x, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise ValueError(f"{name} has shape {arr.shape}: expected (n, 3)")
        bad = ~np.isfinite(arr)
        if bad.any():
            row = int(np.argwhere(bad)[0, 0])
            raise ValueError(f"{name}[{row}] = {arr[row].tolist()}: increments must be finite")
        out.append(arr)
    if out[0].shape != out[1].shape:
        raise ValueError(f"dtheta_b has shape {out[0].shape} but dv_b has shape {out[1].shape}: they must match")
    return out[0], out[1]


def _rotation_coefficients(a2: float) -> tuple[float, float, float, float]:
    """``(1-cos a)/a^2 - 1/2``, ``(a-sin a)/a^3``, that minus 1/6, ``(cos a - 1 + a^2/2)/a^4``."""
    a = np.sqrt(a2)
    if a < 0.2:  # Taylor series (truncation below 1e-16 here)
        c1 = -a2 / 24 + a2**2 / 720 - a2**3 / 40320 + a2**4 / 3628800
        c3 = -a2 / 120 + a2**2 / 5040 - a2**3 / 362880 + a2**4 / 39916800
        c4 = 1 / 24 - a2 / 720 + a2**2 / 40320 - a2**3 / 3628800 + a2**4 / 479001600
        return c1, 1 / 6 + c3, c3, c4
    s, c = np.sin(a), np.cos(a)
    c2 = (a - s) / a**3
    return (1 - c) / a2 - 0.5, c2, c2 - 1 / 6, (c - 1 + a2 / 2) / a2**2


def _update_python(q, v, pos, d, u, T, c: IncrementCoefficients, earth):
    """One update interval, numpy reference path; returns the new ``(q, v, pos)``."""
    alpha, nu = d.sum(axis=0), u.sum(axis=0)
    crosses = np.cross(d[:, None, :], u[None, :, :])  # (i, j, 3): d_i x u_j
    bx = np.einsum("ij,ijk->k", c.B, crosses)
    px = np.einsum("ij,ijk->k", c.P, crosses)
    iu, ju = np.triu_indices(c.n, 1)
    cone = np.einsum("p,pk->k", 0.5 * (c.B[iu, ju] - c.B[ju, iu]), np.cross(d[iu], d[ju]))
    c1, c2, c3, c4 = _rotation_coefficients(float(alpha @ alpha))
    an = np.cross(alpha, nu)
    aan = np.cross(alpha, an)
    dv_b = nu + bx + c1 * an + c2 * aan
    dr_b = T * (c.w @ u + px + c3 * an + c4 * aan)

    C0 = quat_to_dcm(q)
    fb, rb = C0 @ dv_b, C0 @ dr_b
    w_ie0, w_en0 = earth.omega_ie_n(pos), earth.omega_en_n(pos, v)
    G0 = earth.gravity_n(pos) - np.cross(2 * w_ie0 + w_en0, v)
    a_T = fb - 0.5 * T * np.cross(w_ie0 + w_en0, fb) + G0 * T
    v_mid = v + 0.5 * a_T
    pos_mid = pos + earth.position_rate(pos, 0.5 * T * v + 0.125 * T * a_T)
    w_ie, w_en = earth.omega_ie_n(pos_mid), earth.omega_en_n(pos_mid, v_mid)
    g_mid = earth.gravity_n(pos_mid)
    w_c = 2 * w_ie + w_en
    G_mid = g_mid - np.cross(w_c, v_mid)
    zeta = (w_ie + w_en) * T
    zf = np.cross(zeta, fb)
    zzf = np.cross(zeta, zf)
    dv_n = fb - zf + np.cross(zeta, rb) / T + zzf / 6
    dr_n = rb - T * zf / 6 + T * zzf / 24
    D = v * T + dr_n + 0.5 * T * T * (G0 + (2 / 3) * (G_mid - G0))
    v_new = v + dv_n + g_mid * T - np.cross(w_c, D)
    pos_new = pos + earth.position_rate(pos_mid, D)
    q_new = quat_multiply(rotvec_to_quat(-zeta), quat_multiply(q, rotvec_to_quat(alpha + cone)))
    return q_new / np.linalg.norm(q_new), v_new, pos_new


def integrate(
    initial: NavState,
    dtheta_b: np.ndarray,
    dv_b: np.ndarray,
    dt: float,
    earth: EarthModel = WGS84,
    coning: str = "two-sample",
    backend: str = "numba",
) -> NavSolution:
    """Navigate a whole record; the solution starts with the initial epoch.

    The number of samples must be a multiple of the coning group size (1, 2 or 3): use
    :class:`Strapdown` to stream records that are not.
    """
    sd = Strapdown(initial, dt, earth, coning, backend)
    dtheta_b, dv_b = _check_increments(dtheta_b, dv_b)
    if len(dtheta_b) % sd.samples_per_update:
        raise ValueError(
            f"{len(dtheta_b)} samples is not a multiple of {sd.samples_per_update} "
            f"(samples per update for coning = {coning!r}): trim the record or stream it with Strapdown"
        )
    sol = sd.run(dtheta_b, dv_b)
    return NavSolution(
        np.concatenate([[initial.t], sol.t]),
        np.concatenate([initial.pos[None], sol.pos]),
        np.concatenate([initial.v_n[None], sol.v_n]),
        np.concatenate([initial.C_nb[None], sol.C_nb]),
    )
