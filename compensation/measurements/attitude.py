"""Attitude reference (rate-table encoder, star tracker): ``z`` a reference ``C_nb`` whose error
is ``n_n``, ``C_ref = exp(-[n x]) C_true`` (the phi convention); residual in rad."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from ins_sim.core.rotations import attitude_error_n, rotvec_to_dcm
from ins_sim.core.units import ARCSEC

from ..ins_error_model import PHI
from .base import I3, MeasurementModel, carried_attitude


class Attitude(MeasurementModel):
    """``dz = phi(C_t, z)`` (:func:`ins_sim.core.rotations.attitude_error_n`) with ``C_t = C_nb
    exp([omega tau x])``, ``omega`` the mean rate since the epoch; ``H``: ``I`` on ``phi_n``;
    ``J_w = -C_t tau`` (``C_t exp([d_omega tau x]) = exp([C_t d_omega tau x]) C_t``, an error
    ``phi = -C_t d_omega tau``)."""

    kind: ClassVar[str] = "attitude"
    dim: ClassVar[int] = 3
    z_shape: ClassVar[tuple[int, ...]] = (3, 3)
    sigma_key: ClassVar[str] = "sigma_arcsec"
    sigma_to_si: ClassVar[float] = ARCSEC
    mean_rate: ClassVar[bool] = True
    quantized_by: ClassVar = "gyro"

    @classmethod
    def simulate(cls, earth, pos, v_n, C_nb, omega_nb_b, lever_arm_b, noise):
        return rotvec_to_dcm(-noise) @ C_nb

    @classmethod
    def predict(cls, earth, z, lever_arm_b, pos, v_n, C_nb, omega_nb_b, a_n, tau):
        n = len(tau)
        C_t = carried_attitude(C_nb, omega_nb_b, tau)
        H = np.zeros((n, 3, 9))
        H[:, :, PHI] = I3
        return attitude_error_n(C_t, z), H, -tau[:, None, None] * C_t
