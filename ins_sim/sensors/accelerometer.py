"""Streaming accelerometer: scale factor, bias, bias instability, velocity random walk, pulses.

Per interval ``k`` of length ``dt``, for one accelerometer with sensitive axis ``a``:

    y_k = (1 + eps) dv_in_k + (b0 + g_k) dt + VRW sqrt(dt) n_k        [m/s]

- ``dv_in_k``: exact increment of the specific force along ``a`` (the trajectory's exact
  ``dv_b`` projected on the axis fixed in the body);
- ``b0``: fixed bias plus a turn-on draw (1-sigma ``bias_repeatability_ug``);
- ``g``: bias instability, a first-order Gauss-Markov process (Gelb, *Applied Optimal
  Estimation*, 1974, table 3.8-1; exact discretisation)
  ``g_{k+1} = phi g_k + sigma sqrt(1 - phi^2) w_k``, ``phi = exp(-dt/tau)``, stationary
  1-sigma ``sigma = bias_instability_ug``; ``g_0`` is drawn from the stationary law and
  ``g_k`` is held over interval ``k``;
- ``n_k, w_k ~ N(0, 1)``; VRW in m/s/sqrt(s);
- quantization (``quantum_m_per_s > 0``): integer pulses with the remainder carried, as for
  the gyros (:func:`ins_sim.sensors.gyro_model.quantize_carry_reference`).

Random draws: the turn-on bias, ``g_0`` and the initial remainder come from the
accelerometer's Generator at construction; the VRW and Gauss-Markov normals come from two
child streams spawned from it, each consumed one value per interval in order, so a record cut
into chunks gives bit-identical output to the one-shot run.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ins_sim.core.units import M_PER_S_PER_SQRT_H, UG
from ins_sim.sensors.config import AccelConfig
from ins_sim.sensors.gyro_model import quantize_carry_reference


def gauss_markov_reference(w: np.ndarray, g0: float, phi: float, q: float) -> tuple[np.ndarray, float]:
    """``g_k`` for ``k = 0..N-1`` (``g_0`` given), ``g_{k+1} = phi g_k + q w_k``; returns
    ``(g, g_N)``. Pure-Python reference of the recursion inside :func:`accel_kernel`."""
    out = np.empty(len(w))
    g = float(g0)
    for k, wk in enumerate(np.asarray(w, dtype=float)):
        out[k] = g
        g = phi * g + q * float(wk)
    return out, g


@njit(cache=True, nogil=True)
def accel_kernel(axis, dv_b, one_sfe, bias_dt, gm_w, g0, phi, q, dt, vrw_std, vrw_normals, quantum, r0):
    """One chunk of :class:`Accelerometer` in a single pass (JIT path), same operations in
    the same order as :meth:`Accelerometer.process_reference`. ``gm_w`` / ``vrw_normals``
    empty mean "off"; ``quantum = 0`` means no quantization. Returns ``(y, g_N, remainder)``."""
    n = dv_b.shape[0]
    y = np.empty(n)
    g = g0
    r = r0
    for k in range(n):
        v = one_sfe * (axis[0] * dv_b[k, 0] + axis[1] * dv_b[k, 1] + axis[2] * dv_b[k, 2]) + bias_dt
        if gm_w.shape[0] > 0:
            v = v + g * dt
            g = phi * g + q * gm_w[k]
        if vrw_normals.shape[0] > 0:
            v = v + vrw_std * vrw_normals[k]
        if quantum > 0.0:
            r += v / quantum
            p = np.floor(r)
            r -= p
            v = p * quantum
        y[k] = v
    return y, g, r


class Accelerometer:
    """Streaming accelerometer (see module docstring); ``rng`` is owned by it from now on;
    ``axis_b`` (3,) is its sensitive axis in body axes (default body x)."""

    def __init__(self, cfg: AccelConfig, rng: np.random.Generator, axis_b: np.ndarray | None = None):
        self.cfg = cfg
        self.axis_b = np.array([1.0, 0.0, 0.0]) if axis_b is None else np.ascontiguousarray(axis_b, dtype=float)
        self.bias_m_per_s2 = (cfg.bias_ug + cfg.bias_repeatability_ug * rng.standard_normal()) * UG
        self.sigma_gm_m_per_s2 = cfg.bias_instability_ug * UG
        self.gm_state = self.sigma_gm_m_per_s2 * rng.standard_normal()
        self.remainder = float(rng.uniform())
        self._rng_vrw, self._rng_gm = rng.spawn(2)
        self.scale_factor_error = cfg.scale_factor_error_ppm * 1e-6
        self.vrw_m_per_s_per_sqrt_s = cfg.vrw_m_per_s_per_sqrt_h * M_PER_S_PER_SQRT_H
        self.quantum = cfg.quantum_m_per_s
        self._gm_dt: float | None = None
        self._phi = self._q = 0.0

    def _gm_coeffs(self, dt: float) -> tuple[float, float]:
        if self.sigma_gm_m_per_s2 > 0.0 and self._gm_dt != dt:
            phi = math.exp(-dt / self.cfg.bias_correlation_time_s)
            self._phi, self._q, self._gm_dt = phi, self.sigma_gm_m_per_s2 * math.sqrt(1.0 - phi * phi), dt
        return self._phi, self._q

    def _draws(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        gm_w = self._rng_gm.standard_normal(n) if self.sigma_gm_m_per_s2 > 0.0 else np.zeros(0)
        vrw = self._rng_vrw.standard_normal(n) if self.vrw_m_per_s_per_sqrt_s > 0.0 else np.zeros(0)
        return gm_w, vrw

    def process(self, dv_b: np.ndarray, dt: float) -> np.ndarray:
        """One chunk: ``dv_b`` (N, 3) exact body-frame increments -> measured (N,) m/s along
        the sensitive axis (a multiple of the quantum when quantization is on). JIT path."""
        gm_w, vrw = self._draws(len(dv_b))
        phi, q = self._gm_coeffs(dt)
        y, self.gm_state, self.remainder = accel_kernel(
            self.axis_b,
            dv_b,
            1.0 + self.scale_factor_error,
            self.bias_m_per_s2 * dt,
            gm_w,
            self.gm_state,
            phi,
            q,
            dt,
            self.vrw_m_per_s_per_sqrt_s * math.sqrt(dt),
            vrw,
            self.quantum,
            self.remainder,
        )
        return y

    def process_reference(self, dv_b: np.ndarray, dt: float) -> np.ndarray:
        """Numpy path of :meth:`process` (reference kernels); bit-identical, for tests."""
        ax = self.axis_b
        gm_w, vrw = self._draws(len(dv_b))
        dv_in = ax[0] * dv_b[:, 0] + ax[1] * dv_b[:, 1] + ax[2] * dv_b[:, 2]
        y = (1.0 + self.scale_factor_error) * dv_in + self.bias_m_per_s2 * dt
        if len(gm_w):
            phi, q = self._gm_coeffs(dt)
            g, self.gm_state = gauss_markov_reference(gm_w, self.gm_state, phi, q)
            y = y + g * dt
        if len(vrw):
            y = y + (self.vrw_m_per_s_per_sqrt_s * math.sqrt(dt)) * vrw
        if self.quantum > 0.0:
            pulses, self.remainder = quantize_carry_reference(y / self.quantum, self.remainder)
            y = pulses * self.quantum
        return y
