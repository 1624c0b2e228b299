"""numba kernel: the sensor-error columns of the EKF transition over one propagation step.

Over the samples ``k`` of a step (interval ``dt``, attitude ``C_k``, specific force ``f_k``
in NED, compensated increments ``dtheta_k``, regressors ``R_k``) a constant sensor error
``s`` drives ``phi' = -C d_omega``, ``dv' = [f x] phi + C d_f``, ``dr' = dv``, with

``d_omega dt = dt b_g + sum_(i,j) e_i M_ij dtheta_kj + sum_j e_j (R_kj . K_j)`` and ``d_f dt = dt b_a``

(``M`` the gyro error matrix: its diagonal the scale-factor errors, the rest the axis
misalignments; only the listed ``(i, j)`` entries are states). The accumulated responses
``A_phi, A_dv, A_dr`` (3 x n_s) follow by trapezoidal integration sample by sample, which
keeps the correlation of ``f`` with the attitude response inside a step (the sculling and
lever-arm rectification that makes K observable through velocity).

Column layout: ``[b_g (3), b_a (3), M entries (len(m_pairs)), K (3p if use_k)]``.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def sensor_columns(C, f_n, dtheta, R, dt, m_pairs, use_k):
    m = C.shape[0]
    p = R.shape[2]
    n_m = m_pairs.shape[0]
    n_s = 6 + n_m + (3 * p if use_k else 0)
    A_phi = np.zeros((3, n_s))
    A_dv = np.zeros((3, n_s))
    A_dr = np.zeros((3, n_s))
    u_phi = np.zeros((3, n_s))
    u_dv = np.zeros((3, n_s))
    for k in range(m):
        u_phi[:, :] = 0.0
        u_dv[:, :] = 0.0
        for a in range(3):
            for b in range(3):
                u_phi[a, b] = -C[k, a, b] * dt
                u_dv[a, 3 + b] = C[k, a, b] * dt
        for q in range(n_m):
            i, j = m_pairs[q, 0], m_pairs[q, 1]
            for a in range(3):
                u_phi[a, 6 + q] = -C[k, a, i] * dtheta[k, j]
        if use_k:
            col = 6 + n_m
            for j in range(3):
                for q in range(p):
                    for a in range(3):
                        u_phi[a, col + j * p + q] = -C[k, a, j] * R[k, j, q]
        fx, fy, fz = f_n[k, 0], f_n[k, 1], f_n[k, 2]
        for c in range(n_s):
            # attitude response at the middle of the sample drives the velocity: [f x] phi
            px = A_phi[0, c] + 0.5 * u_phi[0, c]
            py = A_phi[1, c] + 0.5 * u_phi[1, c]
            pz = A_phi[2, c] + 0.5 * u_phi[2, c]
            dvx = (fy * pz - fz * py) * dt + u_dv[0, c]
            dvy = (fz * px - fx * pz) * dt + u_dv[1, c]
            dvz = (fx * py - fy * px) * dt + u_dv[2, c]
            A_dr[0, c] += (A_dv[0, c] + 0.5 * dvx) * dt
            A_dr[1, c] += (A_dv[1, c] + 0.5 * dvy) * dt
            A_dr[2, c] += (A_dv[2, c] + 0.5 * dvz) * dt
            A_dv[0, c] += dvx
            A_dv[1, c] += dvy
            A_dv[2, c] += dvz
            A_phi[0, c] += u_phi[0, c]
            A_phi[1, c] += u_phi[1, c]
            A_phi[2, c] += u_phi[2, c]
    return A_phi, A_dv, A_dr
