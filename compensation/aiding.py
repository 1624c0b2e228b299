"""Aiding measurements shared by the EKF and the batch smoother: definitions, simulation
from truth, and measurement models with their Jacobians.

Kinds (``Measurement.kind``), their measured quantity ``z`` and residual units:

- ``"gnss_position"``: antenna position ``lla`` at ``pos + C_nb l_b`` (lever arm ``l_b``);
  residual in NED metres;
- ``"gnss_velocity"``: antenna velocity ``v_n + C_nb (omega_nb_b x l_b)`` (the Earth-rate
  part of the lever-arm velocity, < 1e-4 m/s for metre arms, is neglected); m/s;
- ``"attitude"``: a reference attitude ``C_nb`` (rate-table encoder, star tracker); its
  error is ``n_n`` with ``C_ref = exp(-[n x]) C_true`` (the phi convention); rad;
- ``"zupt"``: zero velocity, ``z = 0`` with ``R`` the variance of the true residual motion;
  simulated as ``v_true + noise`` so that its NIS is chi-square when the body is nearly still; m/s.

Residual convention: ``dz = h(x_est) - z`` (predicted minus measured, in the local units
above), linearised as ``dz = H e + noise`` with ``e = [phi_n, dv_n, dr_n]`` the navigation
error of :mod:`compensation.ins_error_model` (estimate minus truth). Measurement times need
not fall on IMU samples: the model extrapolates the navigation state from the last IMU
epoch ``t_k`` to the measurement time with the current rates (first order in ``t - t_k``,
which is below one IMU interval).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ins_sim.core import earth as E
from ins_sim.core.rotations import attitude_error_n, rotvec_to_dcm, rotvec_to_dcm3, skew3

from .ins_error_model import DR, DV, N_NAV, PHI

KINDS = ("gnss_position", "gnss_velocity", "attitude", "zupt")


@dataclass(frozen=True)
class Measurement:
    """One aiding measurement: ``kind``, time ``t`` s, value ``z``, covariance ``R`` (3x3, local units)."""

    kind: str
    t: float
    z: np.ndarray
    R: np.ndarray
    lever_arm_b: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Measurement.kind = {self.kind!r}: allowed kinds are {', '.join(KINDS)}")
        if not np.isfinite(self.t):
            raise ValueError(f"Measurement.t = {self.t!r}: must be finite")
        z = np.asarray(self.z, dtype=float)
        if not np.all(np.isfinite(z)):
            raise ValueError(f"{self.kind} measurement at t = {self.t} s: z = {z.tolist()} has NaN or inf")
        R = np.asarray(self.R, dtype=float)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise ValueError(f"{self.kind} measurement at t = {self.t} s: R must be a finite 3x3 matrix")
        if (
            not np.allclose(R, R.T, rtol=0.0, atol=1e-12 * np.abs(R).max())
            or np.linalg.eigvalsh(0.5 * (R + R.T)).min() <= 0.0
        ):
            raise ValueError(
                f"{self.kind} measurement at t = {self.t} s: R = {R.tolist()} is not symmetric positive definite"
            )


@dataclass(frozen=True)
class AidingSource:
    """A stream of one kind: ``rate_hz`` from ``start_s`` (first epoch ``start_s + offset_s``)
    to ``end_s``, white noise of standard deviation ``sigma`` per axis (m, m/s or rad)."""

    kind: str
    rate_hz: float
    sigma: float
    start_s: float = 0.0
    end_s: float = np.inf
    offset_s: float = 0.0
    lever_arm_b: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"AidingSource.kind = {self.kind!r}: allowed kinds are {', '.join(KINDS)}")
        if not (np.isfinite(self.rate_hz) and 0.0 < self.rate_hz <= 1e4):
            raise ValueError(f"AidingSource({self.kind}).rate_hz = {self.rate_hz!r}: must be in (0, 1e4]")
        if not (np.isfinite(self.sigma) and self.sigma > 0.0):
            raise ValueError(f"AidingSource({self.kind}).sigma = {self.sigma!r}: must be finite and > 0")
        if not (self.end_s > self.start_s >= 0.0):
            raise ValueError(f"AidingSource({self.kind}): need 0 <= start_s < end_s, got {self.start_s}, {self.end_s}")
        if not 0.0 <= self.offset_s < 1.0 / self.rate_hz:
            raise ValueError(f"AidingSource({self.kind}).offset_s = {self.offset_s!r}: must be in [0, 1/rate_hz)")

    def times(self, t_end: float) -> np.ndarray:
        end = min(self.end_s, t_end)
        n = int(np.floor((end - self.start_s - self.offset_s) * self.rate_hz + 1e-9)) + 1
        return self.start_s + self.offset_s + np.arange(max(n, 0)) / self.rate_hz


TruthFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]


def simulate(
    sources: list[AidingSource], truth: TruthFn, t_end: float, earth: E.EarthModel, rng: np.random.Generator
) -> list[Measurement]:
    """Noisy measurements of each source up to ``t_end``, time-ordered.

    ``truth(t)`` returns ``(pos, v_n, C_nb, omega_nb_b)`` at the times ``t``.
    """
    out: list[Measurement] = []
    for src in sources:
        t = src.times(t_end)
        if len(t) == 0:
            continue
        pos, v_n, C_nb, w_nb = truth(t)
        l_b = np.asarray(src.lever_arm_b, dtype=float)
        noise = rng.normal(0.0, src.sigma, (len(t), 3))
        R = np.eye(3) * src.sigma**2
        for k in range(len(t)):
            if src.kind == "gnss_position":
                d_n = C_nb[k] @ l_b + noise[k]
                z = E.ned_to_lla(d_n, pos[k]) if isinstance(earth, E.Wgs84) else pos[k] + d_n
            elif src.kind == "gnss_velocity":
                z = v_n[k] + C_nb[k] @ np.cross(w_nb[k], l_b) + noise[k]
            elif src.kind == "attitude":
                z = rotvec_to_dcm(-noise[k]) @ C_nb[k]
            else:  # zero velocity: the deviation of the true velocity from zero is the noise
                z = v_n[k] + noise[k]
            out.append(Measurement(src.kind, float(t[k]), z, R, l_b))
    out.sort(key=lambda m: m.t)
    return out


def _attitude_at(C_nb: np.ndarray, omega_nb_b: np.ndarray, tau: float) -> np.ndarray:
    """``C_nb exp([omega_nb_b tau x])``: the attitude carried over ``tau``."""
    return C_nb @ rotvec_to_dcm3(omega_nb_b * tau) if tau and np.any(omega_nb_b) else C_nb


def offset_residual(pos: np.ndarray, d_n: np.ndarray, z: np.ndarray) -> np.ndarray:
    """``(pos moved by the NED vector d_n) - z`` in NED metres at ``z`` (lla on WGS-84; arrays
    ``(..., 3)``), exact through ECEF: ``C_en(z)^T (r_e(pos) + C_en(pos) d_n - r_e(z))``,
    :func:`ins_sim.core.earth.ned_to_lla` and :func:`ins_sim.core.metrics.position_error_n` in one pass
    without the inverse ``ecef_to_lla``."""
    both = np.stack([np.asarray(pos, dtype=float), np.asarray(z, dtype=float)])
    r_e = E.lla_to_ecef(both)
    C = E.C_en(both[..., 0], both[..., 1])
    d_e = r_e[0] + (C[0] @ np.asarray(d_n, dtype=float)[..., None])[..., 0] - r_e[1]
    return (np.swapaxes(C[1], -1, -2) @ d_e[..., None])[..., 0]


def predict(
    m: Measurement,
    earth: E.EarthModel,
    pos: np.ndarray,
    v_n: np.ndarray,
    C_nb: np.ndarray,
    omega_nb_b: np.ndarray,
    a_n: np.ndarray,
    tau: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Residual ``dz = h(x_est) - z`` and Jacobian ``H`` (3x9) for the state at ``t_k = m.t - tau``.

    The state is carried to ``m.t`` with velocity ``v_n``, acceleration ``a_n`` and body rate
    ``omega_nb_b``.
    """
    H = np.zeros((3, N_NAV))
    C_t = _attitude_at(C_nb, omega_nb_b, tau)
    v_t = v_n + a_n * tau
    if m.kind == "gnss_position":
        l_n = C_t @ m.lever_arm_b
        d_n = v_n * tau + 0.5 * a_n * tau**2 + l_n
        if isinstance(earth, E.Wgs84):
            dz = offset_residual(pos, d_n, m.z)
        else:
            dz = pos + d_n - m.z
        H[:, DR] = np.eye(3)
        H[:, PHI] = skew3(l_n)  # C_est l = C l + (C l) x phi
    elif m.kind == "gnss_velocity":
        lv_n = C_t @ np.cross(omega_nb_b, m.lever_arm_b) if np.any(m.lever_arm_b) else np.zeros(3)
        dz = v_t + lv_n - m.z
        H[:, DV] = np.eye(3)
        H[:, PHI] = skew3(lv_n)
    elif m.kind == "attitude":
        dz = attitude_error_n(C_t, m.z)
        H[:, PHI] = np.eye(3)
    else:
        dz = v_t - m.z
        H[:, DV] = np.eye(3)
    return dz, H


def rate_jacobian(m: Measurement, C_nb: np.ndarray, omega_nb_b: np.ndarray, tau: float) -> np.ndarray:
    """``J = d dz / d omega_nb_b`` (3x3) of :func:`predict`: how an error of the body rate used
    in the prediction moves the residual. To first order in ``tau`` (below one IMU interval):

    - ``gnss_velocity``: ``C_t (omega x l)``: ``J = -C_t [l x]``;
    - ``gnss_position``: ``C_t l`` with ``C_t = C_nb exp([omega tau x])``: ``J = -C_t [l x] tau``;
    - ``attitude``: ``C_t exp([d_omega tau x]) = exp([C_t d_omega tau x]) C_t``, an error
      ``phi = -C_t d_omega tau`` in the phi convention: ``J = -C_t tau``;
    - ``zupt``: 0.

    The rate errors that matter are the sensor errors in the gyro output (the dynamic error
    ``K1 omega''`` under vibration): see :mod:`compensation.body_rate`.
    """
    if m.kind == "zupt" or (m.kind != "attitude" and not np.any(m.lever_arm_b)):
        return np.zeros((3, 3))
    C_t = _attitude_at(C_nb, omega_nb_b, tau)
    if m.kind == "gnss_velocity":
        return -C_t @ skew3(m.lever_arm_b)
    if m.kind == "gnss_position":
        return -tau * C_t @ skew3(m.lever_arm_b)
    return -tau * C_t  # attitude
