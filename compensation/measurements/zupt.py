"""Zero-velocity update: ``z = 0`` with ``R`` the variance of the true residual motion, simulated
as ``v_true + noise`` so that its NIS is chi-square when the body is nearly still; residual in m/s."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from ..ins_error_model import DV
from .base import I3, MeasurementModel


class Zupt(MeasurementModel):
    """``dz = v_n + a_n tau - z``; ``H``: ``I`` on ``dv_n``; ``J_w = 0``."""

    kind: ClassVar[str] = "zupt"
    dim: ClassVar[int] = 3
    z_shape: ClassVar[tuple[int, ...]] = (3,)
    sigma_key: ClassVar[str] = "sigma_m_per_s"
    quantized_by: ClassVar = "accel"

    @classmethod
    def simulate(cls, earth, pos, v_n, C_nb, omega_nb_b, lever_arm_b, noise):
        return v_n + noise

    @classmethod
    def predict(cls, earth, z, lever_arm_b, pos, v_n, C_nb, omega_nb_b, a_n, tau):
        n = len(tau)
        H = np.zeros((n, 3, 9))
        H[:, :, DV] = I3
        return v_n + a_n * tau[:, None] - z, H, np.zeros((n, 3, 3))
