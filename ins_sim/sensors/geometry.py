"""Triad geometry: the gyros' input/output/spin axes and the accelerometers' sensitive axes in
body axes, and the projection of body-frame motion onto them.

Gyro ``j`` has nominal (i, o, s) axes ``(x, y, z)``, ``(y, z, x)``, ``(z, x, y)`` for ``j = x, y,
z`` (right-handed, cyclic). Its actual axes are the nominal ones rotated by the small rotation
vector ``m_j`` (body axes): the rows of ``gyro_axes_b[j] = N_j @ C_j^T``, ``C_j = exp([m_j x])``.
Accelerometer ``j``'s sensitive axis is ``C_j e_j`` likewise.
"""

from __future__ import annotations

import numpy as np

from ins_sim.core.rotations import rotvec_to_dcm

NOMINAL_GYRO_AXES = (
    ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0)),
    ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
)
"""Rows i, o, s of gyro x, y, z in body axes before misalignment."""


def gyro_axes_b(misalignment_rad: np.ndarray) -> np.ndarray:
    """``(3, 3, 3)``: for each gyro the rows i, o, s in body axes (see module docstring)."""
    m = np.asarray(misalignment_rad, dtype=float)
    nominal = np.array(NOMINAL_GYRO_AXES)
    return np.stack([nominal[j] @ rotvec_to_dcm(m[j]).T for j in range(3)])


def accel_axes_b(misalignment_rad: np.ndarray) -> np.ndarray:
    """``(3, 3)``: row ``j`` is accelerometer ``j``'s sensitive axis in body axes."""
    m = np.asarray(misalignment_rad, dtype=float)
    return np.stack([rotvec_to_dcm(m[j])[:, j] for j in range(3)])


def project(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v @ u`` for one axis ``u`` (3,) and vectors ``v`` (N, 3), written out element-wise
    (no BLAS) so the result does not depend on the array length (chunking invariance)."""
    return u[0] * v[:, 0] + u[1] * v[:, 1] + u[2] * v[:, 2]


def project_ios(axes: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``(N, 3)`` components of ``v`` along the rows of ``axes`` (3, 3)."""
    return np.stack([project(axes[a], v) for a in range(3)], axis=1)
