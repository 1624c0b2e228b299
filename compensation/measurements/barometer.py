"""Barometric height: ``z`` the height of the IMU (WGS-84: ellipsoidal, ``pos[2]``; flat Earth:
``-pos[2]``, NED down), residual in m. No lever arm."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from ins_sim.core import earth as E

from ..ins_error_model import DR
from .base import MeasurementModel

#: index of ``dr_D`` (down) in the navigation error ``[phi_n, dv_n, dr_n]``
_DR_D = DR.start + 2


def height(earth: E.EarthModel, pos: np.ndarray) -> np.ndarray:
    """Height (n,) m of the positions ``pos`` (n, 3): ``h`` of lla, or minus the NED down component."""
    return pos[:, 2] if isinstance(earth, E.Wgs84) else -pos[:, 2]


class Barometer(MeasurementModel):
    """``dz = h(pos) - (v_D tau + a_D tau^2/2) - z`` (the height rate is ``-v_D``); ``H``: ``-1``
    on ``dr_D`` (a down error of the estimate lowers its height, ``dh = -dr_D``,
    :mod:`compensation.ins_error_model`); ``J_w = 0``. As for the GNSS position, the carry's
    dependence on ``dv_D`` (``tau``, below one IMU interval) is left out of ``H``."""

    kind: ClassVar[str] = "barometer"
    dim: ClassVar[int] = 1
    z_shape: ClassVar[tuple[int, ...]] = (1,)
    sigma_key: ClassVar[str] = "sigma_m"

    @classmethod
    def simulate(cls, earth, pos, v_n, C_nb, omega_nb_b, lever_arm_b, noise):
        return height(earth, pos)[:, None] + noise

    @classmethod
    def predict(cls, earth, z, lever_arm_b, pos, v_n, C_nb, omega_nb_b, a_n, tau):
        n = len(tau)
        d_D = v_n[:, 2] * tau + 0.5 * a_n[:, 2] * tau**2
        H = np.zeros((n, 1, 9))
        H[:, 0, _DR_D] = -1.0
        return (height(earth, pos) - d_D)[:, None] - z, H, np.zeros((n, 1, 3))
