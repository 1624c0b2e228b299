"""Damped torsional oscillators (dither flexure, dither-axis bending), solved exactly.

Model (paper eq 8, 10, 15 and 37, with the units slip of docs/physics.md §2.4 corrected)::

    theta'' + 2 zeta omega_nat theta' + omega_nat^2 theta = u(t)                      (1)

with ``theta`` the angle of the laser block *relative to the case* and ``u`` the torque per unit
inertia. For the dither flexure ``u = drive(t) - omega_dot_d(t)``; for the bending of the dither
axis about O (or S) ``u = -omega_dot_o`` (``-omega_dot_s``).

Sign convention: the inertial torque on the block is ``-J omega_dot`` (the block lags the
accelerating case), so the quasi-static deflection is ``theta ~= -omega_dot / omega_nat^2 +
2 zeta omega_ddot / omega_nat^3`` and its rate ``theta' ~= -omega_ddot / omega_nat^2``. The paper
writes ``+J omega_dot`` on the right of eq (15) and eq (37), i.e. its angle is the case relative
to the block; its ``J`` in the steady-state solutions (eq 16, 20, 24, 40) is the compliance
``J/K = 1/omega_nat^2`` (docs/physics.md §2.4).

Discretisation: (1) is the LTI system ``x' = A x + B u`` with ``x = (theta, theta')``,
``A = [[0, 1], [-omega_nat^2, -2 zeta omega_nat]]``, ``B = (0, 1)``. With ``u`` linear between grid
points (first-order hold, FOH) the solution over one step ``h`` is *exact*::

    x_{k+1} = Phi x_k + Gamma0 u_k + Gamma1 (u_{k+1} - u_k)                       (2)

    Phi = e^{A h},  Gamma0 = int_0^h e^{A (h - s)} B ds,  Gamma1 = int_0^h e^{A (h - s)} B s/h ds,

all read off one matrix exponential of the augmented system (Franklin, Powell & Workman,
*Digital Control of Dynamic Systems*, 3rd ed., §6.3.2, triangle-hold equivalent). A
piecewise-constant input (zero-order hold, used for the drive noise) enters through ``Gamma0``
alone. The sinusoidal dither drive is handled in closed form instead (:func:`dither_angle`), which
is exact at any step: the system is linear, so the total angle is the sum of the responses.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.linalg import expm


def foh_discretization(omega_nat: float, zeta: float, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(Phi, Gamma0, Gamma1)`` of eq (2) for step ``h`` (s), natural frequency ``omega_nat`` (rad/s).

    Uses ``expm([[A h, B h, 0], [0, 0, 1], [0, 0, 0]]) = [[Phi, Gamma0, Gamma1], [0, 1, 1],
    [0, 0, 1]]`` with the FOH input written as ``u(t) = u_k + w (t - t_k)/h``, ``w = u_{k+1} - u_k``.
    """
    if not (omega_nat > 0.0 and zeta > 0.0 and h > 0.0):
        raise ValueError(f"omega_nat, zeta, h must be > 0, got {omega_nat}, {zeta}, {h}")
    f = np.zeros((4, 4))
    f[0, 1] = 1.0
    f[1, 0] = -(omega_nat**2)
    f[1, 1] = -2.0 * zeta * omega_nat
    f[:2, :2] *= h
    f[1, 2] = h
    f[2, 3] = 1.0
    e = expm(f)
    return e[:2, :2].copy(), e[:2, 2].copy(), e[:2, 3].copy()


@njit(cache=True, nogil=True)
def foh_filter(phi, gamma0, gamma1, x0, u, w):
    """Run eq (2) over a chunk: ``u`` (M+1,) FOH input at the grid points, ``w`` (M,) ZOH input.

    Returns ``x`` (M+1, 2) with ``x[0] = x0``; the state for the next chunk is ``x[-1]``.
    """
    m = u.shape[0] - 1
    x = np.empty((m + 1, 2))
    a = x0[0]
    b = x0[1]
    x[0, 0] = a
    x[0, 1] = b
    p00 = phi[0, 0]
    p01 = phi[0, 1]
    p10 = phi[1, 0]
    p11 = phi[1, 1]
    for k in range(m):
        uk = u[k] + w[k]
        du = u[k + 1] - u[k]
        na = p00 * a + p01 * b + gamma0[0] * uk + gamma1[0] * du
        nb = p10 * a + p11 * b + gamma0[1] * uk + gamma1[1] * du
        a = na
        b = nb
        x[k + 1, 0] = a
        x[k + 1, 1] = b
    return x


def foh_filter_reference(phi, gamma0, gamma1, x0, u, w):
    """Pure-numpy reference of :func:`foh_filter` (same recursion, used to test the JIT path)."""
    x = np.empty((len(u), 2))
    x[0] = x0
    for k in range(len(u) - 1):
        x[k + 1] = phi @ x[k] + gamma0 * (u[k] + w[k]) + gamma1 * (u[k + 1] - u[k])
    return x


def quasi_static_state(omega_nat: float, zeta: float, u0: float, u_dot0: float) -> np.ndarray:
    """Steady state of eq (1) for the ramp ``u = u0 + u_dot0 t`` at ``t = 0``.

    ``theta = u0/omega_nat^2 - 2 zeta u_dot0/omega_nat^3``, ``theta' = u_dot0/omega_nat^2`` (paper eq 20
    with the units slip corrected): starting here means the instrument has been in this
    motion for a long time before the record begins, so no start-up transient rings.
    """
    w2 = omega_nat**2
    return np.array([u0 / w2 - 2.0 * zeta * u_dot0 / (w2 * omega_nat), u_dot0 / w2])


class DampedOscillator:
    """Streaming exact solution of eq (1) on a uniform grid, state carried across chunks.

    A standalone building block (e.g. for vibration sweeps) and the numpy-level reference that
    the fused kernel of :mod:`ins_sim.sensors.rlg_physics` is tested against.

    Parameters
    ----------
    omega_nat : rad/s, natural angular frequency.
    zeta : damping ratio ``1/(2Q)``.
    h : s, grid step.
    """

    def __init__(self, omega_nat: float, zeta: float, h: float):
        self.omega_nat = float(omega_nat)
        self.zeta = float(zeta)
        self.h = float(h)
        self._phi, self._g0, self._g1 = foh_discretization(self.omega_nat, self.zeta, self.h)
        self._x: np.ndarray | None = None

    @property
    def state(self) -> np.ndarray | None:
        """``(theta, theta')`` at the last grid point processed, or None before the first chunk."""
        return None if self._x is None else self._x.copy()

    def quasi_static_state(self, u0: float, u_dot0: float) -> np.ndarray:
        """:func:`quasi_static_state` of this oscillator."""
        return quasi_static_state(self.omega_nat, self.zeta, u0, u_dot0)

    def run(self, u: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
        """Advance over one chunk. ``u`` (M+1,) FOH input at the grid points (the first point is the
        last point of the previous chunk), ``w`` (M,) optional ZOH input per interval.

        On the first chunk the state starts quasi-static (:meth:`quasi_static_state`) for the
        input's initial value and slope. Returns ``(theta, theta')`` at the M+1 grid points.
        """
        u = np.ascontiguousarray(u, dtype=np.float64)
        if u.ndim != 1 or len(u) < 2:
            raise ValueError(f"u must be 1-D with at least 2 points, got shape {u.shape}")
        if w is None:
            w = np.zeros(len(u) - 1)
        if self._x is None:
            self._x = self.quasi_static_state(u[0], (u[1] - u[0]) / self.h)
        x = foh_filter(self._phi, self._g0, self._g1, self._x, u, np.ascontiguousarray(w, dtype=np.float64))
        self._x = x[-1].copy()
        return x


@njit(cache=True, nogil=True)
def dither_at(index, cycles_per_step, amplitude_rad, omega, phase_rad):
    """Scalar kernel of :func:`dither_angle` for the global grid index ``index``."""
    x = index * cycles_per_step
    arg = 2.0 * math.pi * (x - math.floor(x)) + phase_rad
    return amplitude_rad * math.sin(arg), amplitude_rad * omega * math.cos(arg)


@njit(cache=True, nogil=True)
def _dither_kernel(i0, n, cycles_per_step, amplitude_rad, omega, phase_rad):
    th = np.empty(n)
    thd = np.empty(n)
    for k in range(n):
        th[k], thd[k] = dither_at(i0 + k, cycles_per_step, amplitude_rad, omega, phase_rad)
    return th, thd


def dither_angle(
    start_index: int, n: int, frequency_hz: float, h: float, amplitude_rad: float, phase_rad: float
) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state dither angle and rate at the ``n`` global grid indices from ``start_index``.

    With the drive torque per unit inertia ``2 zeta omega_nat^2 A cos(omega_nat t + phase)`` at the
    natural frequency, eq (1) has the exact steady state ``theta = A sin(omega_nat t + phase)``
    (paper eq 13: the block lags the drive by 90 deg; at ``omega_d = omega_nat`` the lag is exactly
    90 deg and the amplitude ``M0/(2 zeta)``). The drive is taken as running since before the
    record starts (the paper's start-up transient, eq 12/14, is over). The phase is formed from
    the fractional number of cycles ``(index f h) mod 1`` so that it is exact for long records and
    identical however the record is chunked.
    """
    return _dither_kernel(
        np.int64(start_index), int(n), frequency_hz * h, amplitude_rad, 2.0 * math.pi * frequency_hz, phase_rad
    )


def drive_noise_sigma(noise_fraction: float, amplitude_rad: float, omega_nat: float, zeta: float, h: float) -> float:
    """Std of the ZOH drive-noise torque per unit inertia giving a flexure noise std of
    ``noise_fraction * amplitude_rad``.

    For white torque noise of intensity ``q`` (``E[w(t) w(s)] = q delta(t - s)``) eq (1) has
    ``var theta = q / (4 zeta omega_nat^3)`` (e.g. Crandall & Mark, *Random Vibration*, 1963, §2.7).
    A ZOH sequence of std ``sigma`` per step ``h`` approximates ``q = sigma^2 h`` for
    ``omega_nat h << 1``.
    """
    return noise_fraction * amplitude_rad * np.sqrt(4.0 * zeta * omega_nat**3 / h)
