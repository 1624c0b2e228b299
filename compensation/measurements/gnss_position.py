"""GNSS antenna position: ``z`` the antenna's lla (WGS-84) or NED metres (flat Earth) at
``pos + C_nb l_b`` (lever arm ``l_b``); residual in NED metres."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from ins_sim.core import earth as E

from ..ins_error_model import DR, PHI
from .base import I3, MeasurementModel, carried_attitude, carry, lever_turned, offset_residual, rotate, skew_n


class GnssPosition(MeasurementModel):
    """``dz = (pos + v_n tau + a_n tau^2/2 + C_t l_b) - z`` with ``C_t = C_nb exp([omega tau x])``;
    ``H``: ``I`` on ``dr_n`` and ``[C_t l_b x]`` on ``phi_n`` (``C_est l = C l + (C l) x phi``);
    ``J_w = -C_t [l_b x] tau`` (the lever arm turned by ``omega tau``)."""

    kind: ClassVar[str] = "gnss_position"
    dim: ClassVar[int] = 3
    z_shape: ClassVar[tuple[int, ...]] = (3,)
    sigma_key: ClassVar[str] = "sigma_m"
    lever_arm: ClassVar[bool] = True

    @classmethod
    def simulate(cls, earth, pos, v_n, C_nb, omega_nb_b, lever_arm_b, noise):
        d_n = C_nb @ lever_arm_b + noise
        if isinstance(earth, E.Wgs84):
            return np.array([E.ned_to_lla(d, p) for d, p in zip(d_n, pos, strict=True)])
        return pos + d_n

    @classmethod
    def predict(cls, earth, z, lever_arm_b, pos, v_n, C_nb, omega_nb_b, a_n, tau):
        n = len(tau)
        C_t = carried_attitude(C_nb, omega_nb_b, tau)
        l_n = rotate(C_t, lever_arm_b)
        d_n = carry(v_n, a_n, tau) + l_n
        dz = offset_residual(pos, d_n, z) if isinstance(earth, E.Wgs84) else pos + d_n - z
        H = np.zeros((n, 3, 9))
        H[:, :, DR] = I3
        H[:, :, PHI] = skew_n(l_n)
        J_w = lever_turned(-tau[:, None, None] * C_t, lever_arm_b)
        return dz, H, J_w
