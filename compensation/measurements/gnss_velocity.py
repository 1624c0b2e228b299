"""GNSS antenna velocity: ``z = v_n + C_nb (omega_nb_b x l_b)`` (the Earth-rate part of the
lever-arm velocity, < 1e-4 m/s for metre arms, is left out); residual in m/s."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from ..ins_error_model import DV, PHI
from .base import I3, MeasurementModel, carried_attitude, cross, lever_turned, rotate, skew_n


class GnssVelocity(MeasurementModel):
    """``dz = v_n + a_n tau + C_t (omega x l_b) - z``; ``H``: ``I`` on ``dv_n``, ``[C_t (omega x l_b) x]``
    on ``phi_n``; ``J_w = -C_t [l_b x]``."""

    kind: ClassVar[str] = "gnss_velocity"
    dim: ClassVar[int] = 3
    z_shape: ClassVar[tuple[int, ...]] = (3,)
    sigma_key: ClassVar[str] = "sigma_m_per_s"
    lever_arm: ClassVar[bool] = True
    quantized_by: ClassVar = "accel"

    @classmethod
    def simulate(cls, earth, pos, v_n, C_nb, omega_nb_b, lever_arm_b, noise):
        return v_n + rotate(C_nb, cross(omega_nb_b, lever_arm_b)) + noise

    @classmethod
    def predict(cls, earth, z, lever_arm_b, pos, v_n, C_nb, omega_nb_b, a_n, tau):
        n = len(tau)
        C_t = carried_attitude(C_nb, omega_nb_b, tau)
        lv_n = rotate(C_t, cross(omega_nb_b, lever_arm_b))
        dz = v_n + a_n * tau[:, None] + lv_n - z
        H = np.zeros((n, 3, 9))
        H[:, :, DV] = I3
        H[:, :, PHI] = skew_n(lv_n)
        return dz, H, lever_turned(-C_t, lever_arm_b)
