"""Dynamic-error regressors estimated from the gyros' own output (no truth).

The analytic models (:mod:`ins_sim.sensors.dynamic_error`) need the case angular
acceleration ``w1``, jerk ``w2`` and snap ``w3`` of each gyro at the grid points. An honest
estimator has only the measured increments ``dtheta_k`` (rad per interval ``k``), so:

- ``w1(t_k)`` comes from a band-limited least-squares differentiator over the ``2L``
  increments around ``t_k`` (skipping the two next to it) (:func:`design_differentiator`): gain 1 to ~1e-4 up to
  ``FIR_PASS`` of the sample rate, and suppression of quantization noise above
  ``FIR_STOP``. (The plain central difference ``(dtheta_k - dtheta_{k-1})/dt^2`` has gain
  ``sinc^2(pi f/f_s)``: -19% at a quarter of the rate, which biases K by as much.)
- ``w2(t_k) = (w1(t_{k+1}) - w1(t_{k-1})) / (2 dt)``,
  ``w3(t_k) = (w1(t_{k+1}) - 2 w1(t_k) + w1(t_{k-1})) / dt^2`` (used by the flexible models only);
- at the two ends of a record (``L`` samples) the nearest interior value is repeated.

The rigid model's interval regressor is then ``Delta w1`` over the interval: one derivative
less than the rate form needs (docs/physics.md §5). The estimate needs ``L`` samples of
look-ahead (16 ms at 1 kHz), so the EKF computes regressors over the record before filtering.
Above ``FIR_PASS`` the estimate rolls off: run vibration calibrations at a nav rate of at
least ~5x the highest vibration frequency. ``truth_regressors`` gives the same regressors
from the exact derivatives, for ablation studies only.
"""

from __future__ import annotations

import numpy as np

from ins_sim.sensors import dynamic_error as de
from ins_sim.sensors.geometry import project_ios

#: Half-length L of the band-limited differentiator (2L increments per estimate).
FIR_HALF_LENGTH = 16
#: Passband and stopband edges as fractions of the sample rate.
FIR_PASS, FIR_STOP = 0.22, 0.36


def design_differentiator(L: int, f_pass: float, f_stop: float, shape: np.ndarray | None = None) -> np.ndarray:
    """Antisymmetric FIR ``c`` (2L taps, ``i = -L .. L-1``) with ``sum_i c_i dtheta_{k+i} ~ omega_dot(t_k)``
    for unit ``dt``.

    For a tone ``e^{jWt}`` the increments are ``dtheta_{k+i} = e^{jW t_k} e^{jW(i+1/2)} sinc(W/2)``,
    so the gain relative to ``omega_dot`` is ``2 sum_{i>=0} c_i sin(W(i+1/2)) sinc(W/2) / W``.
    Weighted least squares: 1 (or ``shape``, the target gain at the 200 frequencies
    ``linspace(1e-4, f_pass, 200)``) on ``[0, f_pass]``, 0 (weight 0.1) on ``[f_stop, 1/2]``.

    The two taps next to ``t_k`` are held at zero: the quantization error of the integrated
    angle at ``t_k``, ``e_k``, enters ``sum_i c_i dtheta_{k+i}`` with weight ``c_{-1} - c_0``; with
    it nonzero the regressor correlates with the attitude error an aiding update sees at
    ``t_k`` (errors in variables), which biases K by several percent in a lab calibration.
    """
    f = np.concatenate([np.linspace(1e-4, f_pass, 200), np.linspace(f_stop, 0.5, 200)])
    W = 2 * np.pi * f
    target = np.concatenate([np.ones(200) if shape is None else np.asarray(shape, dtype=float), np.zeros(200)])
    weight = np.concatenate([np.ones(200), np.full(200, 0.1)])
    i = np.arange(1, L)
    A = 2 * np.sin(np.outer(W, i + 0.5)) * (np.sinc(W / (2 * np.pi)) / W)[:, None]
    half = np.concatenate([[0.0], np.linalg.lstsq(A * weight[:, None], target * weight, rcond=None)[0]])
    return np.concatenate([-half[::-1], half])


_FIR = design_differentiator(FIR_HALF_LENGTH, FIR_PASS, FIR_STOP)


def differentiator_gain(f_over_fs: np.ndarray, taps: np.ndarray = _FIR) -> np.ndarray:
    """Gain of the ``w1`` estimate (differentiator ``taps``) relative to the true ``omega_dot``
    at ``f / f_s`` (``f > 0``)."""
    W = 2 * np.pi * np.asarray(f_over_fs, dtype=float)
    half = np.asarray(taps)[FIR_HALF_LENGTH:]
    return 2 * (np.sin(np.outer(W, np.arange(FIR_HALF_LENGTH) + 0.5)) @ half) * np.sinc(W / (2 * np.pi)) / W


def rate_derivatives(
    dtheta: np.ndarray, dt: float, taps: np.ndarray = _FIR
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(w1, w2, w3)`` at the ``N+1`` grid points from ``N`` increments (module docstring),
    ``w1`` by the differentiator ``taps``."""
    dtheta = np.asarray(dtheta, dtype=float)
    n = len(dtheta)
    L = FIR_HALF_LENGTH
    if n < 2 * L + 2:
        raise ValueError(f"rate_derivatives needs at least {2 * L + 2} increments, got {n}")
    w1 = np.empty((n + 1, 3))
    for a in range(3):  # grid point k uses increments k-L .. k+L-1
        w1[L : n - L + 1, a] = np.correlate(dtheta[:, a], taps, mode="valid") / dt**2
    w1[:L], w1[n - L + 1 :] = w1[L], w1[n - L]
    w2 = np.empty_like(w1)
    w2[1:n] = (w1[2:] - w1[:-2]) / (2 * dt)
    w2[0], w2[n] = w2[1], w2[n - 1]
    w3 = np.empty_like(w1)
    w3[1:n] = (w1[2:] - 2 * w1[1:n] + w1[:-2]) / dt**2
    w3[0], w3[n] = w3[1], w3[n - 1]
    return w1, w2, w3


def gyro_regressors(
    kind: str, gyro_axes_b: np.ndarray, w1_b: np.ndarray, w2_b: np.ndarray, w3_b: np.ndarray, dt: float
) -> np.ndarray:
    """Identifiable increment regressors ``(N, 3, p)``: interval ``k``, gyro ``j``, coefficient.

    The increment error of gyro ``j`` over interval ``k`` is ``R[k, j] @ K[j]`` (rad).
    """
    out = []
    for j in range(3):
        axes = gyro_axes_b[j]
        out.append(
            de.identifiable_increment_regressors(
                kind, project_ios(axes, w1_b), project_ios(axes, w2_b), project_ios(axes, w3_b), dt
            )
        )
    return np.stack(out, axis=1)


def measured_regressors(
    kind: str, gyro_axes_b: np.ndarray, dtheta: np.ndarray, dt: float, taps: np.ndarray | None = None
) -> np.ndarray:
    """Regressors from the measured increments (the estimator's honest input); ``taps`` (3, 2L):
    each gyro's own differentiator (a physics readout's, :meth:`compensation.readout.ReadoutModel.differentiators`),
    None: the one of this module for all three.

    The gyro outputs are treated as body-axis increments (nominal geometry): the navigator
    does not know the small axis misalignments.
    """
    if taps is None:
        return gyro_regressors(kind, gyro_axes_b, *rate_derivatives(dtheta, dt), dt)
    per_gyro = [
        gyro_regressors(kind, gyro_axes_b, *rate_derivatives(dtheta, dt, c), dt)[:, j] for j, c in enumerate(taps)
    ]
    return np.stack(per_gyro, axis=1)


def truth_regressors(
    kind: str,
    gyro_axes_b: np.ndarray,
    omega_dot_b: np.ndarray,
    omega_ddot_b: np.ndarray,
    omega_dddot_b: np.ndarray,
    dt: float,
) -> np.ndarray:
    """Regressors from exact derivatives at the grid points (ablation only)."""
    return gyro_regressors(kind, gyro_axes_b, omega_dot_b, omega_ddot_b, omega_dddot_b, dt)


def w1_noise_variance(
    dt: float, quantum_rad: float, arw_rad_per_sqrt_s: float, taps: np.ndarray = _FIR, before: np.ndarray | None = None
) -> float:
    """Variance (rad/s^2)^2 of the ``w1`` estimate at a grid point from the output's own noise.

    Pulse quantization leaves a remainder ``e`` (uniform over one quantum ``q``; independent
    from epoch to epoch under vibration: a moment match, as in :mod:`compensation.ekf`) at each
    epoch, ``dtheta_k = theta_k + e_(k+1) - e_k``, so the FIR gives ``sum_m (c_(m-1) - c_m) e_(k+m) / dt^2``:
    ``var = q^2/12 sum_m (c_(m-1) - c_m)^2 / dt^4``; angle random walk ``N`` adds
    ``N^2 dt sum c_i^2 / dt^4``. A compensator applying coefficients ``K`` injects ``K`` times this
    noise into the attitude (bounded: the rigid regressors telescope to ``w1``), e.g. 0.2" at
    1 kHz with K1 = 1.75e-7 s^2 and 2.42" pulses, next to a 0.1" attitude reference.
    ``taps``: the differentiator; ``before``: symmetric taps filtering the increments before it
    (a physics readout's equaliser, :mod:`compensation.readout`): the same sums over the
    combined taps."""
    c = np.asarray(taps, dtype=float) if before is None else np.convolve(taps, before)
    c = np.concatenate([[0.0], c, [0.0]])
    d = c[:-1] - c[1:]
    return float((quantum_rad**2 / 12.0 * (d @ d) + arw_rad_per_sqrt_s**2 * dt * (c @ c)) / dt**4)
