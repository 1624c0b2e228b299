"""Rotation utilities: skew matrices, rotation vectors, DCMs, quaternions, Euler angles.

Conventions (used everywhere in ins-sim):

- ``C_nb`` maps body vectors to NED: ``v_n = C_nb @ v_b``. Arrays of DCMs are ``(N, 3, 3)``.
- Euler angles are ``(roll, pitch, yaw)`` in rad with ``C_nb = Rz(yaw) @ Ry(pitch) @ Rx(roll)``
  (aerospace z-y-x sequence).
- Quaternions are scalar first, ``q = (w, x, y, z)``, Hamilton product, ``q_nb`` rotating
  body vectors into NED like ``C_nb``.
- A rotation vector ``phi`` is the axis times the angle; ``exp([phi x])`` is its DCM.
- **Attitude error** (the phi-angle, stated once here): the estimated attitude is the true
  one rotated by a small NED-frame angle ``phi_n``,
  ``C_nb_est = exp(-[phi_n x]) @ C_nb_true ~= (I - [phi_n x]) C_nb_true``
  (Titterton & Weston eq 12.5; Savage's "phi" convention). :func:`attitude_error_n`
  returns that ``phi_n``.

Hot loops (strapdown, sensors) inline their own maths in numba; these functions are the
vectorised numpy versions used by tests, generators and analysis. Where scipy's
``Rotation`` is the robust choice (DCM to rotation vector at large angles) it is used.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix ``[v x]`` so that ``skew(v) @ u == cross(v, u)``; ``(..., 3, 3)``.
    A single vector takes a scalar path (the filters' per-update calls)."""
    if np.ndim(v) == 1:
        x, y, w = float(v[0]), float(v[1]), float(v[2])
        return np.array([[0.0, -w, y], [w, 0.0, -x], [-y, x, 0.0]])
    v = np.asarray(v, dtype=float)
    z = np.zeros_like(v[..., 0])
    return np.stack(
        [
            np.stack([z, -v[..., 2], v[..., 1]], axis=-1),
            np.stack([v[..., 2], z, -v[..., 0]], axis=-1),
            np.stack([-v[..., 1], v[..., 0], z], axis=-1),
        ],
        axis=-2,
    )


def vee(m: np.ndarray) -> np.ndarray:
    """Inverse of :func:`skew` for the antisymmetric part of ``m``."""
    m = np.asarray(m, dtype=float)
    return 0.5 * np.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], axis=-1
    )


def rotvec_to_dcm(phi: np.ndarray) -> np.ndarray:
    """Rodrigues' formula ``I + sin(a)/a [phi x] + (1 - cos a)/a^2 [phi x]^2``, ``a = |phi|``.

    Series expansions below ``a = 1e-4`` keep it accurate to round-off for tiny angles. A
    single rotation vector takes a scalar path with the same formula and series.
    """
    if np.ndim(phi) == 1:
        k1 = skew(phi)
        b2 = float(phi[0]) ** 2 + float(phi[1]) ** 2 + float(phi[2]) ** 2
        if b2 < 1e-8:
            c1, c2 = 1.0 - b2 / 6.0 + b2 * b2 / 120.0, 0.5 - b2 / 24.0 + b2 * b2 / 720.0
        else:
            b = np.sqrt(b2)
            c1, c2 = np.sin(b) / b, (1.0 - np.cos(b)) / b2
        return np.eye(3) + c1 * k1 + c2 * (k1 @ k1)
    phi = np.asarray(phi, dtype=float)
    a2 = np.sum(phi**2, axis=-1)
    a = np.sqrt(a2)
    small = a < 1e-4
    a_safe = np.where(small, 1.0, a)
    s1 = np.where(small, 1.0 - a2 / 6.0 + a2**2 / 120.0, np.sin(a_safe) / a_safe)
    s2 = np.where(small, 0.5 - a2 / 24.0 + a2**2 / 720.0, (1.0 - np.cos(a_safe)) / a_safe**2)
    k = skew(phi)
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye + s1[..., None, None] * k + s2[..., None, None] * (k @ k)


def dcm_to_rotvec(C: np.ndarray) -> np.ndarray:
    """Rotation vector of a DCM (angle in ``[0, pi]``), via scipy's robust algorithm."""
    C = np.asarray(C, dtype=float)
    return Rotation.from_matrix(C.reshape(-1, 3, 3)).as_rotvec().reshape(C.shape[:-2] + (3,))


def euler_to_dcm(rpy: np.ndarray) -> np.ndarray:
    """``C_nb = Rz(yaw) Ry(pitch) Rx(roll)`` from ``rpy = (roll, pitch, yaw)`` in rad."""
    rpy = np.asarray(rpy, dtype=float)
    sr, cr = np.sin(rpy[..., 0]), np.cos(rpy[..., 0])
    sp, cp = np.sin(rpy[..., 1]), np.cos(rpy[..., 1])
    sy, cy = np.sin(rpy[..., 2]), np.cos(rpy[..., 2])
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=-1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=-1),
            np.stack([-sp, cp * sr, cp * cr], axis=-1),
        ],
        axis=-2,
    )


def dcm_to_euler(C_nb: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_to_dcm`; pitch in ``[-pi/2, pi/2]``, roll and yaw in ``(-pi, pi]``."""
    C = np.asarray(C_nb, dtype=float)
    roll = np.arctan2(C[..., 2, 1], C[..., 2, 2])
    pitch = -np.arcsin(np.clip(C[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(C[..., 1, 0], C[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p * q`` of scalar-first quaternions (two single quaternions take a
    scalar path with the same products)."""
    if np.ndim(p) == 1 and np.ndim(q) == 1:
        (pw, px, py, pz), (qw, qx, qy, qz) = np.asarray(p, dtype=float).tolist(), np.asarray(q, dtype=float).tolist()
        return np.array(
            [
                pw * qw - px * qx - py * qy - pz * qz,
                pw * qx + px * qw + py * qz - pz * qy,
                pw * qy - px * qz + py * qw + pz * qx,
                pw * qz + px * qy - py * qx + pz * qw,
            ]
        )
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def rotvec_to_quat(phi: np.ndarray) -> np.ndarray:
    """Quaternion ``(cos(a/2), sin(a/2) phi/a)`` with a series for small ``a`` (one rotation
    vector takes a scalar path with the same formula and series)."""
    phi = np.asarray(phi, dtype=float)
    if phi.ndim == 1:
        b2 = float(phi[0]) ** 2 + float(phi[1]) ** 2 + float(phi[2]) ** 2
        if b2 < 1e-8:
            c1, s1 = 1.0 - b2 / 8.0 + b2 * b2 / 384.0, 0.5 - b2 / 48.0 + b2 * b2 / 3840.0
        else:
            b = np.sqrt(b2)
            c1, s1 = np.cos(0.5 * b), np.sin(0.5 * b) / b
        return np.array([c1, s1 * phi[0], s1 * phi[1], s1 * phi[2]])
    a2 = np.sum(phi**2, axis=-1)
    a = np.sqrt(a2)
    small = a < 1e-4
    a_safe = np.where(small, 1.0, a)
    c = np.where(small, 1.0 - a2 / 8.0 + a2**2 / 384.0, np.cos(0.5 * a_safe))
    s = np.where(small, 0.5 - a2 / 48.0 + a2**2 / 3840.0, np.sin(0.5 * a_safe) / a_safe)
    return np.concatenate([c[..., None], s[..., None] * phi], axis=-1)


def quat_to_dcm(q: np.ndarray) -> np.ndarray:
    """DCM of a (normalised) scalar-first quaternion."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def dcm_to_quat(C: np.ndarray) -> np.ndarray:
    """Scalar-first quaternion with ``w >= 0`` of a DCM (scipy's robust algorithm)."""
    C = np.asarray(C, dtype=float)
    xyzw = Rotation.from_matrix(C.reshape(-1, 3, 3)).as_quat()
    q = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=-1)
    q *= np.where(q[:, :1] < 0.0, -1.0, 1.0)
    return q.reshape(C.shape[:-2] + (4,))


def attitude_error_n(C_nb_est: np.ndarray, C_nb_true: np.ndarray) -> np.ndarray:
    """NED attitude error ``phi_n`` with ``C_nb_est = exp(-[phi_n x]) C_nb_true`` (rad).

    ``phi_n = rotvec(C_nb_true @ C_nb_est^T)``; see the module docstring.
    """
    C_nb_est = np.asarray(C_nb_est, dtype=float)
    C_nb_true = np.asarray(C_nb_true, dtype=float)
    return dcm_to_rotvec(C_nb_true @ np.swapaxes(C_nb_est, -1, -2))
