"""Dynamic-error regressors estimated from the gyros' own output (no truth).

The analytic models (:mod:`ins_sim.sensors.dynamic_error`) need the case angular
acceleration ``w1``, jerk ``w2`` and snap ``w3`` of each gyro at the grid points. An honest
estimator has only the measured increments ``dtheta_k`` (rad per interval ``k``, centred at
``t_k + dt/2``), so:

- mean rates ``w_{k+1/2} = dtheta_k / dt``;
- ``w1(t_k) = (dtheta_k - dtheta_{k-1}) / dt^2`` (central difference, error ``dt^2 w'''/24``);
- ``w2(t_k) = (w1(t_{k+1}) - w1(t_{k-1})) / (2 dt)``, ``w3(t_k) = (w1(t_{k+1}) - 2 w1(t_k) + w1(t_{k-1})) / dt^2``;
- at the two ends of a record the nearest interior value is repeated.

The rigid model's interval regressor is then ``Delta w1`` over the interval — a second
difference of the increments, which is why one derivative less is needed than in the rate
form (PHYSICS.md §5). Quantization noise ``q/sqrt(12)`` per increment becomes
``~ sqrt(6) q / (sqrt(12) dt^2)`` on ``Delta w1``; content near the Nyquist rate is distorted
(a 50 Hz tone at 200 Hz loses 19% in ``w1``): run vibration calibrations at a nav rate well
above the vibration band. ``truth_regressors`` gives the same regressors from the exact
derivatives, for ablation studies only.
"""
from __future__ import annotations

import numpy as np

from ins_sim.sensors import dynamic_error as de
from ins_sim.sensors.triad import project_ios


def rate_derivatives(dtheta: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(w1, w2, w3)`` at the ``N+1`` grid points from ``N`` increments (module docstring)."""
    dtheta = np.asarray(dtheta, dtype=float)
    n = len(dtheta)
    if n < 4:
        raise ValueError(f"rate_derivatives needs at least 4 increments, got {n}")
    w1 = np.empty((n + 1, 3))
    w1[1:n] = (dtheta[1:] - dtheta[:-1]) / dt**2
    w1[0], w1[n] = w1[1], w1[n - 1]
    w2 = np.empty_like(w1)
    w2[1:n] = (w1[2:] - w1[:-2]) / (2 * dt)
    w2[0], w2[n] = w2[1], w2[n - 1]
    w3 = np.empty_like(w1)
    w3[1:n] = (w1[2:] - 2 * w1[1:n] + w1[:-2]) / dt**2
    w3[0], w3[n] = w3[1], w3[n - 1]
    return w1, w2, w3


def gyro_regressors(kind: str, gyro_axes_b: np.ndarray, w1_b: np.ndarray, w2_b: np.ndarray,
                    w3_b: np.ndarray, dt: float) -> np.ndarray:
    """Identifiable increment regressors ``(N, 3, p)``: interval ``k``, gyro ``j``, coefficient.

    The increment error of gyro ``j`` over interval ``k`` is ``R[k, j] @ K[j]`` (rad).
    """
    out = []
    for j in range(3):
        axes = gyro_axes_b[j]
        out.append(de.identifiable_increment_regressors(
            kind, project_ios(axes, w1_b), project_ios(axes, w2_b), project_ios(axes, w3_b), dt))
    return np.stack(out, axis=1)


def measured_regressors(kind: str, gyro_axes_b: np.ndarray, dtheta: np.ndarray, dt: float) -> np.ndarray:
    """Regressors from the measured increments (the estimator's honest input).

    The gyro outputs are treated as body-axis increments (nominal geometry): the navigator
    does not know the small axis misalignments.
    """
    w1, w2, w3 = rate_derivatives(dtheta, dt)
    return gyro_regressors(kind, gyro_axes_b, w1, w2, w3, dt)


def truth_regressors(kind: str, gyro_axes_b: np.ndarray, omega_dot_b: np.ndarray, omega_ddot_b: np.ndarray,
                     omega_dddot_b: np.ndarray, dt: float) -> np.ndarray:
    """Regressors from exact derivatives at the grid points (ablation only)."""
    return gyro_regressors(kind, gyro_axes_b, omega_dot_b, omega_ddot_b, omega_dddot_b, dt)
