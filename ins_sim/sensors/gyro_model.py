"""Model-mode dithered RLG: ideal increment + analytic dynamic error + errors + pulse counting.

Cheap stand-in for the physics-level gyro (``rlg_physics``), for long runs and estimator tests.
Per navigation interval ``k`` (length ``dt``), for one gyro with input axis ``i``:

    x_k = (1 + eps) (dtheta_in_k + ddyn_k) + b dt + N sqrt(dt) n_k      [rad]
    pulses_k = floor(r_{k-1} + x_k / SF) - ... (integer part, remainder carried)

- ``dtheta_in_k``: exact increment of the case rate along the gyro input axis (the trajectory's
  exact ``dtheta_b`` projected on ``i``, which is fixed in the body);
- ``ddyn_k``: integrated analytic dynamic error of ``dynamic_error`` (eq 35 / 45), computed from
  the case motion in the gyro's (i, o, s) axes; it enters before the scale factor because the
  Sagnac effect sees the block's rotation (case + flexure);
- ``eps``: scale-factor error (ppm), ``b``: bias (fixed part + a turn-on draw, 1-sigma
  ``bias_repeatability``), ``N``: angle random walk (rad/sqrt(s)), ``n_k ~ N(0, 1)``;
- quantization: ``SF`` rad per pulse; the fractional pulse remainder ``r`` is carried from
  interval to interval and across chunks (its initial value is drawn uniform in [0, 1)), so
  the counted angle never drifts from the true one by more than one pulse.
- readout (``readout``, :data:`ins_sim.sensors.config.GYRO_READOUTS`): ``"carried"`` emits
  the counted pulses, ``dtheta_k = SF p_k`` — the counts of whole dither periods (the
  physics gyro's ``whole_period`` stripping), whose remainder changes only as the input
  angle does: a gyro at rest holds one remainder for seconds. ``"randomised"`` emits the
  readout of the counted angle with the dither subtracted, as the physics gyro's
  ``pickoff_subtraction`` stripper does: the dither sweeps tens of pulses per counter sample,
  so the remainder it leaves is uniform and independent from interval to interval (that
  stripper's integrated output error at rest, 20 s at 1 kHz: 0.288 pulse RMS against
  ``1/sqrt(12)`` = 0.289, autocorrelations at lags 1-3 within ``2/sqrt(n)`` of 0,
  ``tests/test_model_triad.py``; the ``fir`` stripper's: 0.12 pulse, lag-1 0.81). Modelled
  as subtractive dither, ``rho_k = floor(r_k + u_k) - u_k`` pulses with ``u_k`` iid uniform
  on [0, 1) (Lipshitz, Wannamaker & Vanderkooy 1992: the error ``rho_k - r_k`` is uniform on
  (-1, 0] and independent of the input), ``dtheta_k = SF (p_k + rho_k - rho_{k-1})``: the
  integrated output is still within one pulse of the counted angle, and its error is white.

Randomness comes from the gyro's own Generator, in a fixed order (turn-on bias, initial
remainder, then one normal per interval; a randomised readout draws its ``u_k`` from a
child Generator spawned from it, so both readouts see the same noise), so a record cut into
chunks gives bit-identical output to the one-shot run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ins_sim.core.units import DEG_PER_H
from ins_sim.sensors import dynamic_error as de
from ins_sim.sensors.config import GYRO_READOUTS, GyroConfig


def carry_reference(x: np.ndarray, r0: float) -> tuple[np.ndarray, np.ndarray]:
    """Integer pulses of the running sum ``r0 + cumsum(x)`` (in pulses) and the remainder after
    each interval: ``r += x_k; p_k = floor(r); r -= p_k``, ``0 <= r_k < 1``. Pure-Python
    reference of the counting inside :func:`gyro_kernel` and the accelerometer's."""
    pulses = np.empty(len(x), dtype=np.int64)
    rem = np.empty(len(x))
    r = float(r0)
    for k, xk in enumerate(np.asarray(x, dtype=float)):
        r += float(xk)
        p = np.floor(r)
        r -= p
        pulses[k], rem[k] = int(p), r
    return pulses, rem


def quantize_carry_reference(x: np.ndarray, r0: float) -> tuple[np.ndarray, float]:
    """:func:`carry_reference` with only the final remainder: ``(p, r)``."""
    pulses, rem = carry_reference(x, r0)
    return pulses, float(rem[-1]) if len(rem) else float(r0)


def randomised_readout_reference(
    pulses: np.ndarray, remainders: np.ndarray, u: np.ndarray, rho0: float
) -> tuple[np.ndarray, float]:
    """Readout increments (pulses, float) of the counts ``pulses`` with remainders
    ``remainders`` (:func:`carry_reference`) under the subtractive-dither readout ``rho_k =
    floor(r_k + u_k) - u_k`` (module docstring): ``p_k + rho_k - rho_{k-1}`` from ``rho0``;
    returns ``(increments, rho)``. Numpy reference of the randomised readout inside
    :func:`gyro_kernel`."""
    rho = np.floor(remainders + u) - u
    inc = pulses + rho - np.concatenate([[rho0], rho[:-1]])
    return inc, float(rho[-1]) if len(rho) else float(rho0)


def dynamic_coefficients(cfg: GyroConfig) -> np.ndarray:
    """Full coefficients of ``cfg.dynamic_error_model`` from the gyro's physical parameters.

    rigid: :func:`dynamic_error.rigid_coefficients` with ``(theta_o, theta_s)`` =
    ``dither_axis_misalignment_arcsec``; flexible: :func:`dynamic_error.flexible_coefficients`
    (the paper's flexible model ignores the rigid misalignment); "none": empty.
    """
    kind = cfg.dynamic_error_model
    if kind == "none":
        return np.zeros(0)
    if kind == "rigid":
        th_o, th_s = (a * np.pi / 648000.0 for a in cfg.dither_axis_misalignment_arcsec)
        return de.rigid_coefficients(cfg.natural_frequency_rad_per_s, th_o, th_s)
    c_o, c_s = cfg.bending_compliance_s2
    return de.flexible_coefficients(
        cfg.natural_frequency_rad_per_s,
        c_o,
        c_s,
        (cfg.bending_damping_ratio_o, cfg.bending_damping_ratio_s),
        (2.0 * np.pi * cfg.bending_natural_frequency_o_hz, 2.0 * np.pi * cfg.bending_natural_frequency_s_hz),
    )


@njit(cache=True, nogil=True)
def gyro_kernel(
    axes, dtheta_b, w1_b, w2_b, w3_b, wts, order, dt, one_sfe, bias_dt, noise_std, normals, sf, r0, u, rho0
):
    """One chunk of :class:`ModelGyro` in a single pass (JIT path).

    Projects the body-frame inputs on the gyro axes, forms the integrated dynamic error from
    the eight basis weights ``wts`` exactly as :func:`dynamic_error.increment_error` does
    (same operations, same order: potentials P0..P5 differenced, A and R4 by the Hermite
    trapezoid with their derivatives A', R4'), adds scale factor, bias and the ARW
    ``noise_std * normals`` (``normals`` empty: none) and counts pulses with the remainder
    carried. ``order`` (0-3) is the highest derivative read. ``u`` empty: the carried
    readout, ``dtheta = pulses * sf``; else the randomised readout with these ``u_k`` and the
    previous readout offset ``rho0`` (module docstring). Returns ``(pulses, dtheta,
    dyn_error, remainder, rho)``.

    The loop starts at ``k = -1`` to fill the basis values of grid point 0; the projections
    use the operation order of ``triad.project`` (bit-identical to the numpy path).
    """
    n = dtheta_b.shape[0]
    half_dt = 0.5 * dt
    h2 = dt * dt / 12.0
    pulses = np.empty(n, dtype=np.int64)
    dtheta = np.empty(n)
    dyn = np.empty(n)
    a00, a01, a02 = axes[0, 0], axes[0, 1], axes[0, 2]
    a10, a11, a12 = axes[1, 0], axes[1, 1], axes[1, 2]
    a20, a21, a22 = axes[2, 0], axes[2, 1], axes[2, 2]
    w0, w1, w2, w3, w4, w5, w6, w7 = wts[0], wts[1], wts[2], wts[3], wts[4], wts[5], wts[6], wts[7]
    has_noise = normals.shape[0] > 0
    randomised = u.shape[0] > 0
    rho_prev = rho0
    # Basis values at the previous grid point: P0..P5, A, A', R4, R4'.
    q0 = q1 = q2 = q3 = q4 = q5 = q6 = q7 = q8 = q9 = 0.0
    r = r0
    for k in range(-1, n):
        d = 0.0
        if order >= 1:
            j = k + 1
            i1 = a00 * w1_b[j, 0] + a01 * w1_b[j, 1] + a02 * w1_b[j, 2]
            o1 = a10 * w1_b[j, 0] + a11 * w1_b[j, 1] + a12 * w1_b[j, 2]
            s1 = a20 * w1_b[j, 0] + a21 * w1_b[j, 1] + a22 * w1_b[j, 2]
            c3 = o1 * s1
            c4 = c5 = c6 = c7 = c8 = c9 = 0.0
            if order >= 2:
                o2 = a10 * w2_b[j, 0] + a11 * w2_b[j, 1] + a12 * w2_b[j, 2]
                s2 = a20 * w2_b[j, 0] + a21 * w2_b[j, 1] + a22 * w2_b[j, 2]
                c4 = o1 * s2
                c5 = s1 * o2
                c6 = s1 * o2 - o1 * s2
                c8 = o2 * s2
                if order >= 3:
                    o3 = a10 * w3_b[j, 0] + a11 * w3_b[j, 1] + a12 * w3_b[j, 2]
                    s3 = a20 * w3_b[j, 0] + a21 * w3_b[j, 1] + a22 * w3_b[j, 2]
                    c7 = s1 * o3 - o1 * s3
                    c9 = o3 * s2 + o2 * s3
            if k >= 0:
                if w0 != 0.0:
                    d += w0 * (i1 - q0)
                if w1 != 0.0:
                    d += w1 * (o1 - q1)
                if w2 != 0.0:
                    d += w2 * (s1 - q2)
                if w3 != 0.0:
                    d += w3 * (c3 - q3)
                if w4 != 0.0:
                    d += w4 * (c4 - q4)
                if w5 != 0.0:
                    d += w5 * (c5 - q5)
                if w6 != 0.0:
                    d += w6 * (half_dt * (q6 + c6) + h2 * (q7 - c7))
                if w7 != 0.0:
                    d += w7 * (half_dt * (q8 + c8) + h2 * (q9 - c9))
            q0, q1, q2, q3, q4, q5, q6, q7, q8, q9 = i1, o1, s1, c3, c4, c5, c6, c7, c8, c9
        if k < 0:
            continue
        dyn[k] = d
        x = one_sfe * ((a00 * dtheta_b[k, 0] + a01 * dtheta_b[k, 1] + a02 * dtheta_b[k, 2]) + d) + bias_dt
        if has_noise:
            x = x + noise_std * normals[k]
        r += x / sf
        p = np.floor(r)
        r -= p
        pulses[k] = np.int64(p)
        if randomised:
            rho = np.floor(r + u[k]) - u[k]
            dtheta[k] = (p + rho - rho_prev) * sf
            rho_prev = rho
        else:
            dtheta[k] = p * sf
    return pulses, dtheta, dyn, r, rho_prev


@dataclass(frozen=True)
class GyroOutput:
    """One chunk of one gyro: the counter's ``pulses`` (N,) int64, the readout ``dtheta_rad`` (N,)
    rad (``pulses * SF`` for the carried readout), and the true integrated dynamic error
    ``dyn_error`` (N,) rad (before scale factor)."""

    pulses: np.ndarray
    dtheta_rad: np.ndarray
    dyn_error: np.ndarray


class ModelGyro:
    """Streaming model-mode gyro (see module docstring).

    Parameters
    ----------
    cfg : GyroConfig
    rng : numpy.random.Generator, owned by this gyro from now on.
    axes_b : (3, 3) rows i, o, s of this gyro in body axes (default: the body axes).
    readout : one of :data:`ins_sim.sensors.config.GYRO_READOUTS` (module docstring).
    """

    def __init__(
        self, cfg: GyroConfig, rng: np.random.Generator, axes_b: np.ndarray | None = None, readout: str = "carried"
    ):
        if readout not in GYRO_READOUTS:
            raise ValueError(f"readout = {readout!r} is not allowed: expected one of {list(GYRO_READOUTS)}")
        self.cfg = cfg
        self._rng = rng
        self.axes_b = np.eye(3) if axes_b is None else np.ascontiguousarray(axes_b, dtype=float)
        self.kind = cfg.dynamic_error_model
        self.K_full = dynamic_coefficients(cfg)
        if self.kind == "none":
            self._wts, self.order = np.zeros(8), 0
        else:
            self._wts, self.order = (
                de.basis_weights(self.kind, self.K_full),
                de.needed_derivatives(self.kind, self.K_full),
            )
        self.bias_rad_per_s = (
            cfg.bias_deg_per_h + cfg.bias_repeatability_deg_per_h * rng.standard_normal()
        ) * DEG_PER_H
        self.scale_factor_error = cfg.scale_factor_error_ppm * 1e-6
        self.sf_rad_per_pulse = cfg.scale_factor_rad_per_pulse
        self.arw_rad_per_sqrt_s = cfg.arw_rad_per_sqrt_s
        self.remainder = float(rng.uniform())
        self.readout = readout
        self._readout_rng = rng.spawn(1)[0] if readout == "randomised" else None  # leaves rng's stream as it is
        self.readout_offset = 0.0  # rho of the previous epoch, pulses (module docstring)
        if self._readout_rng is not None:
            u0 = self._readout_rng.random()
            self.readout_offset = float(np.floor(self.remainder + u0) - u0)

    @property
    def K_identifiable(self) -> np.ndarray:
        """True coefficients in the identifiable parameterisation (empty for "none")."""
        return np.zeros(0) if self.kind == "none" else de.to_identifiable(self.kind, self.K_full)

    def _normals(self, n: int) -> np.ndarray:
        return self._rng.standard_normal(n) if self.arw_rad_per_sqrt_s > 0.0 else np.zeros(0)

    def _readout_u(self, n: int) -> np.ndarray:
        return self._readout_rng.random(n) if self._readout_rng is not None else np.zeros(0)

    def process(
        self, dtheta_b: np.ndarray, w1_b: np.ndarray, w2_b: np.ndarray, w3_b: np.ndarray, dt: float
    ) -> GyroOutput:
        """One chunk from body-frame inputs: ``dtheta_b`` (N, 3) exact increments, ``w1_b,
        w2_b, w3_b`` (N+1, 3) first to third derivatives of ``omega_ib_b`` (JIT path)."""
        n = len(dtheta_b)
        pulses, dtheta, dyn, self.remainder, self.readout_offset = gyro_kernel(
            self.axes_b,
            dtheta_b,
            w1_b,
            w2_b,
            w3_b,
            self._wts,
            self.order,
            dt,
            1.0 + self.scale_factor_error,
            self.bias_rad_per_s * dt,
            self.arw_rad_per_sqrt_s * np.sqrt(dt),
            self._normals(n),
            self.sf_rad_per_pulse,
            self.remainder,
            self._readout_u(n),
            self.readout_offset,
        )
        return GyroOutput(pulses=pulses, dtheta_rad=dtheta, dyn_error=dyn)

    def process_reference(
        self, dtheta_b: np.ndarray, w1_b: np.ndarray, w2_b: np.ndarray, w3_b: np.ndarray, dt: float
    ) -> GyroOutput:
        """Same as :meth:`process` through the numpy path (:mod:`dynamic_error`, numpy
        projections, :func:`carry_reference`, :func:`randomised_readout_reference`); bit-identical,
        for tests."""
        ax = self.axes_b

        def ios(v):
            return np.stack([ax[a, 0] * v[:, 0] + ax[a, 1] * v[:, 1] + ax[a, 2] * v[:, 2] for a in range(3)], axis=1)

        n = len(dtheta_b)
        if self.kind == "none":
            dyn = np.zeros(n)
        else:
            dyn = de.increment_error(self.kind, self.K_full, ios(w1_b), ios(w2_b), ios(w3_b), dt)
        dtheta_in = ax[0, 0] * dtheta_b[:, 0] + ax[0, 1] * dtheta_b[:, 1] + ax[0, 2] * dtheta_b[:, 2]
        x = (1.0 + self.scale_factor_error) * (dtheta_in + dyn) + self.bias_rad_per_s * dt
        normals = self._normals(n)
        if len(normals):
            x = x + (self.arw_rad_per_sqrt_s * np.sqrt(dt)) * normals
        pulses, rem = carry_reference(x / self.sf_rad_per_pulse, self.remainder)
        self.remainder = float(rem[-1]) if n else self.remainder
        u = self._readout_u(n)
        if len(u) == 0:
            return GyroOutput(pulses=pulses, dtheta_rad=pulses * self.sf_rad_per_pulse, dyn_error=dyn)
        inc, self.readout_offset = randomised_readout_reference(pulses, rem, u, self.readout_offset)
        return GyroOutput(pulses=pulses, dtheta_rad=inc * self.sf_rad_per_pulse, dyn_error=dyn)
