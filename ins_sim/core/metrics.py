"""Navigation-error metrics: estimated against true position, velocity and attitude.

Position errors are expressed in the local NED frame at the true position (exact, through
ECEF on WGS-84); attitude errors use the phi-angle convention of :mod:`ins_sim.core.rotations`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import earth as E
from .rotations import attitude_error_n


@dataclass(frozen=True)
class NavErrors:
    """Errors at ``K`` epochs: ``dpos_n`` m (NED), ``dv_n`` m/s, ``phi_n`` rad (estimate minus truth)."""

    t: np.ndarray
    dpos_n: np.ndarray
    dv_n: np.ndarray
    phi_n: np.ndarray

    def summary(self) -> dict[str, float]:
        """RMS, final and maximum of the horizontal/3-D position, speed and attitude errors."""
        pos = np.linalg.norm(self.dpos_n, axis=1)
        vel = np.linalg.norm(self.dv_n, axis=1)
        att = np.linalg.norm(self.phi_n, axis=1)
        out = {"duration_s": float(self.t[-1] - self.t[0])}
        for name, x in (("position_m", pos), ("velocity_m_per_s", vel), ("attitude_rad", att)):
            out[f"{name}_rms"] = float(np.sqrt(np.mean(x**2)))
            out[f"{name}_final"] = float(x[-1])
            out[f"{name}_max"] = float(x.max())
        return out

    @staticmethod
    def concatenate(parts: list[NavErrors]) -> NavErrors:
        return NavErrors(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("t", "dpos_n", "dv_n", "phi_n")))


def position_error_n(pos_est: np.ndarray, pos_true: np.ndarray, earth: E.EarthModel) -> np.ndarray:
    """``pos_est - pos_true`` in metres, NED axes at the true position."""
    pos_est = np.asarray(pos_est, dtype=float)
    pos_true = np.asarray(pos_true, dtype=float)
    if isinstance(earth, E.FlatEarth):
        return pos_est - pos_true
    d_e = E.lla_to_ecef(pos_est) - E.lla_to_ecef(pos_true)
    return np.einsum("...ji,...j->...i", E.C_en(pos_true[..., 0], pos_true[..., 1]), d_e)


def nav_errors(t, pos_est, v_est, C_est, pos_true, v_true, C_true, earth: E.EarthModel) -> NavErrors:
    """All three errors at once (see :class:`NavErrors`)."""
    return NavErrors(
        np.asarray(t, dtype=float),
        position_error_n(pos_est, pos_true, earth),
        np.asarray(v_est, dtype=float) - np.asarray(v_true, dtype=float),
        attitude_error_n(C_est, C_true),
    )
