"""The measurement-model protocol of the aiding sensors, one implementation per kind, used by
both the EKF and the batch smoother.

A model predicts ``n`` measurements of its kind at once from the navigation state at their IMU
epochs ``t_k``, each carried over ``tau = t - t_k`` (below one IMU interval) to the measurement
time ``t`` with the velocity ``v_n``, acceleration ``a_n`` and body rate ``omega_nb_b``, and
returns

- the residual ``dz = h(x_est) - z`` ``(n, dim)``, predicted minus measured, in the model's units;
- ``H = d dz / d e`` ``(n, dim, 9)``, ``e = [phi_n, dv_n, dr_n]`` the navigation error (estimate
  minus truth, :mod:`compensation.ins_error_model`);
- ``J_w = d dz / d omega_nb_b`` ``(n, dim, 3)``: how an error of the body rate used in the
  prediction moves the residual (the gyro's dynamic error reaches it this way,
  :mod:`compensation.body_rate`),

so that ``dz = H e + J_w d_omega + noise`` (to first order in ``tau`` in the Jacobians). Each
model writes its Jacobians next to its equations. :data:`compensation.measurements.MODELS`
lists the kinds.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import ClassVar, Literal

import numpy as np

from ins_sim.core import earth as E
from ins_sim.core.rotations import rotvec_to_dcm, skew


class MeasurementModel(ABC):
    """One aiding kind (module docstring). Class attributes:

    - ``kind``: its name in measurements and scenario files; ``dim``: residual dimension;
      ``z_shape``: shape of one measured value ``z``;
    - ``sigma_key``, ``sigma_to_si``: the scenario key of its noise sigma and that key's unit in SI;
    - ``lever_arm``: whether it takes a lever arm ``lever_arm_b`` (body frame, m);
    - ``mean_rate``: the prediction carries the attitude from ``t_k`` with the mean body rate
      since ``t_k`` (the angle turned, :func:`compensation.body_rate.mean_rate_since`), not with
      the rate at ``t``;
    - ``quantized_by``: the sensor whose integrated, quantized output the measured quantity is
      compared with (``"gyro"``: an attitude, ``"accel"``: a velocity, None), see
      :meth:`quantization_variance`.
    """

    kind: ClassVar[str]
    dim: ClassVar[int]
    z_shape: ClassVar[tuple[int, ...]]
    sigma_key: ClassVar[str]
    sigma_to_si: ClassVar[float] = 1.0
    lever_arm: ClassVar[bool] = False
    mean_rate: ClassVar[bool] = False
    quantized_by: ClassVar[Literal["gyro", "accel"] | None] = None

    @classmethod
    def quantization_variance(cls, gyro_quantum_rad: float, accel_quantum_m_per_s: float) -> float:
        """Variance per residual axis of the pulse remainder of the integrated output the measured
        quantity is compared with: uniform over one pulse ``q``, ``q^2/12`` (0 if not quantized)."""
        q = {"gyro": gyro_quantum_rad, "accel": accel_quantum_m_per_s, None: 0.0}[cls.quantized_by]
        return q**2 / 12.0

    @classmethod
    @abstractmethod
    def simulate(
        cls,
        earth: E.EarthModel,
        pos: np.ndarray,
        v_n: np.ndarray,
        C_nb: np.ndarray,
        omega_nb_b: np.ndarray,
        lever_arm_b: np.ndarray,
        noise: np.ndarray,
    ) -> np.ndarray:
        """Measured values ``z`` ``(n, *z_shape)`` from the true state at the measurement times
        (``pos, v_n, omega_nb_b`` (n, 3), ``C_nb`` (n, 3, 3)), the lever arm ``(3,)`` and white
        noise ``(n, dim)`` in the residual's units."""

    @classmethod
    @abstractmethod
    def predict(
        cls,
        earth: E.EarthModel,
        z: np.ndarray,
        lever_arm_b: np.ndarray,
        pos: np.ndarray,
        v_n: np.ndarray,
        C_nb: np.ndarray,
        omega_nb_b: np.ndarray,
        a_n: np.ndarray,
        tau: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(dz (n, dim), H (n, dim, 9), J_w (n, dim, 3))`` of ``n`` measurements ``z`` with lever
        arms ``lever_arm_b`` (n, 3) for the states ``pos, v_n, C_nb`` at their IMU epochs ``tau``
        (n,) s before them, with the body rate ``omega_nb_b`` and acceleration ``a_n`` (n, 3)."""


# -------------------------------------------------------------------------------- helpers
# vectorised over n; a single measurement (the EKF's update, n = 1) takes the scalar kernels of
# ins_sim.core.rotations, which compute the same formula without the broadcasting overhead


#: the 3x3 identity (read-only), for the Jacobian blocks
I3 = np.eye(3)
I3.setflags(write=False)


def carried_attitude(C_nb: np.ndarray, omega_nb_b: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``C_nb exp([omega_nb_b tau x])`` (n, 3, 3): the attitude carried over ``tau``."""
    if len(tau) == 1:
        if not (tau[0] and omega_nb_b.any()):  # exp(0) = I
            return C_nb
        return (C_nb[0] @ rotvec_to_dcm(omega_nb_b[0] * tau[0]))[None]
    return C_nb @ rotvec_to_dcm(omega_nb_b * tau[:, None])


def skew_n(v: np.ndarray) -> np.ndarray:
    """``[v x]`` (n, 3, 3) of ``v`` (n, 3)."""
    return skew(v[0])[None] if len(v) == 1 else skew(v)


def lever_turned(C: np.ndarray, lever_arm_b: np.ndarray) -> np.ndarray:
    """``C [l_b x]`` (n, 3, 3): a rotation error ``d`` (body) moves ``C l_b`` by ``-C [l_b x] d``;
    zero without a lever arm."""
    return C @ skew_n(lever_arm_b) if lever_arm_b.any() else np.zeros(np.shape(C))


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` (n, 3), written out (:func:`numpy.cross`'s products without its overhead)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def rotate(C: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``C v`` (n, 3) for ``C`` (n, 3, 3) and ``v`` (n, 3)."""
    return (C @ v[..., None])[..., 0]


def carry(v_n: np.ndarray, a_n: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """NED displacement ``v_n tau + a_n tau^2 / 2`` (n, 3) over ``tau`` (n,)."""
    t = tau[:, None]
    return v_n * t + 0.5 * a_n * t**2


def offset_residual(pos: np.ndarray, d_n: np.ndarray, z: np.ndarray) -> np.ndarray:
    """``(pos moved by the NED vector d_n) - z`` in NED metres at ``z`` (lla on WGS-84; arrays
    ``(..., 3)``), exact through ECEF: ``C_en(z)^T (r_e(pos) + C_en(pos) d_n - r_e(z))``
    (:func:`ins_sim.core.earth.ned_to_lla` and :func:`ins_sim.core.metrics.position_error_n` in
    one pass, without the inverse ``ecef_to_lla``). One measurement takes a scalar path with the
    same formulas."""
    if np.shape(pos) == (1, 3):
        r_p, C_p = _ecef_frame(*np.asarray(pos, dtype=float)[0])
        r_z, C_z = _ecef_frame(*np.asarray(z, dtype=float)[0])
        return (C_z.T @ (r_p + C_p @ np.asarray(d_n, dtype=float)[0] - r_z))[None]
    both = np.stack([np.asarray(pos, dtype=float), np.asarray(z, dtype=float)])
    r_e = E.lla_to_ecef(both)
    C = E.C_en(both[..., 0], both[..., 1])
    d_e = r_e[0] + (C[0] @ np.asarray(d_n, dtype=float)[..., None])[..., 0] - r_e[1]
    return (np.swapaxes(C[1], -1, -2) @ d_e[..., None])[..., 0]


def _ecef_frame(lat: float, lon: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """``(r_e, C_en)`` of one position: :func:`ins_sim.core.earth.lla_to_ecef` and
    :func:`ins_sim.core.earth.C_en`, scalar."""
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    r_n = E.A / math.sqrt(1.0 - E.E2 * sl * sl)
    r_e = np.array([(r_n + h) * cl * co, (r_n + h) * cl * so, (r_n * (1.0 - E.E2) + h) * sl])
    C = np.array([[-sl * co, -so, -cl * co], [-sl * so, co, -cl * so], [cl, 0.0, -sl]])
    return r_e, C
