"""The result structure shared by the EKF and the batch smoother, so reports treat both alike."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ins_sim.core.metrics import NavErrors


@dataclass(frozen=True)
class EstimationResult:
    """What an estimator reports about one record.

    Attributes
    ----------
    method : ``"ekf"`` or ``"smoother"``.
    state_names : names of the estimated states, in covariance order.
    nav_errors : estimated minus true navigation state at the reported epochs.
    nav_sigma : (K, 9) one-sigma of ``[phi_n (rad), dv_n (m/s), dr_n (m)]`` at those epochs.
    K_hat, K_true : (3, p) dynamic-error coefficients per gyro (identifiable set); p = 0
        when the estimator has no K states.
    K_cov : (3p, 3p) covariance of ``K_hat.ravel()``.
    K_history_t, K_history, K_history_sigma : K estimates and sigmas over time (EKF: after
        each update; smoother: the final value only).
    sensor_hat, sensor_sigma : ``{"gyro_bias_rad_per_s", "accel_bias_m_per_s2", "gyro_scale_factor"}``
        final estimates and sigmas, each (3,).
    nis : per aiding kind, the normalised innovation squares of the accepted measurements.
    nees_attitude : normalised attitude error squares at the reported epochs (3 dof).
    rejected : ``(t, kind, nis)`` of gated-out measurements.
    chi2, dof : final cost and degrees of freedom (smoother; NaN for the EKF).
    wall_s : wall time of the estimation.
    """

    method: str
    state_names: tuple[str, ...]
    nav_errors: NavErrors
    nav_sigma: np.ndarray
    K_hat: np.ndarray
    K_true: np.ndarray
    K_cov: np.ndarray
    K_history_t: np.ndarray
    K_history: np.ndarray
    K_history_sigma: np.ndarray
    sensor_hat: dict
    sensor_sigma: dict
    nis: dict
    nees_attitude: np.ndarray
    rejected: list = field(default_factory=list)
    chi2: float = float("nan")
    dof: float = float("nan")
    wall_s: float = 0.0

    @property
    def K_sigma(self) -> np.ndarray:
        """(3, p) one-sigma of ``K_hat``."""
        return np.sqrt(np.diag(self.K_cov)).reshape(self.K_hat.shape) if self.K_hat.size else self.K_hat

    def nees_K(self) -> float:
        """``(K_hat - K_true)^T K_cov^-1 (K_hat - K_true)`` (3p degrees of freedom)."""
        e = (self.K_hat - self.K_true).ravel()
        return float(e @ np.linalg.solve(self.K_cov, e)) if e.size else float("nan")
