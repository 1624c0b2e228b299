"""Linearised INS error dynamics in the local NED frame on WGS-84 (or the flat Earth).

Navigation error state ``e = [phi_n, dv_n, dr_n]`` (9):

- ``phi_n`` rad: attitude error in the convention of :mod:`ins_sim.core.rotations`,
  ``C_nb_est = (I - [phi_n x]) C_nb_true``;
- ``dv_n = v_est - v_true`` m/s;
- ``dr_n`` m: position error, estimated minus true, in NED metres at the true position
  (``dlat = dr_N/(R_M+h)``, ``dlon = dr_E/((R_N+h) cos lat)``, ``dh = -dr_D``).

Continuous-time model (Titterton & Weston, 2nd ed., eq 12.6-12.17, with the same sign
convention), for sensor errors ``d_omega_b`` (gyro, measured minus true) and ``d_f_b``
(accelerometer):

``phi' = -[omega_in x] phi + d_omega_in - C_nb d_omega_b``
``dv'  = [f_n x] phi + C_nb d_f_b - [(2 omega_ie + omega_en) x] dv + [v x](2 d_omega_ie + d_omega_en) + dg``
``dr'  = dv - [omega_en x] dr - [v x] J dr`` (``J dr`` the tilt between the NED frames at
the estimated and the true position, ``J = d omega_en / d v_n``)

with ``d_omega_ie``, ``d_omega_en`` the changes of Earth and transport rate caused by the
position and velocity errors, and ``dg`` the change of normal gravity with latitude and
height (``d gamma/dh ~ -2 gamma/R``: the unstable vertical channel). The Jacobians are written
next to the maths and checked in the tests against finite differences of the full nonlinear
mechanization equations.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ins_sim.core import earth as E

#: Indices of the navigation error blocks.
PHI, DV, DR = slice(0, 3), slice(3, 6), slice(6, 9)
N_NAV = 9


#: normal gravity's gradient, compiled from :func:`ins_sim.core.earth.normal_gravity_gradient` itself
_gravity_gradient = njit(cache=True)(E.normal_gravity_gradient)


@njit(cache=True)
def _skew_into(F, r0, c0, x0, x1, x2, sign):
    F[r0, c0 + 1] += -sign * x2
    F[r0, c0 + 2] += sign * x1
    F[r0 + 1, c0] += sign * x2
    F[r0 + 1, c0 + 2] += -sign * x0
    F[r0 + 2, c0] += -sign * x1
    F[r0 + 2, c0 + 1] += sign * x0


@njit(cache=True)
def nav_error_kernel(flat, pos, v_n, C_nb, f_b):
    """:func:`nav_error_matrix` compiled: ``flat`` selects the flat non-rotating Earth (no Earth or
    transport rate, constant gravity), else WGS-84 with ``pos`` = lla."""
    F = np.zeros((N_NAV, N_NAV))
    f_n = C_nb @ f_b
    _skew_into(F, 3, 0, f_n[0], f_n[1], f_n[2], 1.0)  # dv' = [f_n x] phi
    for i in range(3):
        F[6 + i, 3 + i] = 1.0  # dr' = dv
    if flat:
        return F
    lat, h = pos[0], pos[2]
    sl, cl = np.sin(lat), np.cos(lat)
    tl = sl / cl
    w = 1.0 - E.E2 * sl * sl
    r_n = E.A / np.sqrt(w)
    r_m = r_n * (1.0 - E.E2) / w
    rm, rn = r_m + h, r_n + h
    vn, ve, vd = v_n[0], v_n[1], v_n[2]
    w_ie = np.array([E.RATE * cl, 0.0, -E.RATE * sl])
    w_en = np.array([ve / rn, -vn / rm, -ve * tl / rn])
    # d(position)/d(dr_n): dlat = dr_N / rm, dh = -dr_D
    # omega_ie = Omega [cos lat, 0, -sin lat]: J_ie_r = d omega_ie / d dr (column N only)
    J_ie_r = np.zeros((3, 3))
    J_ie_r[0, 0] = -E.RATE * sl / rm
    J_ie_r[2, 0] = -E.RATE * cl / rm
    # omega_en = [ve/rn, -vn/rm, -ve tan/rn]
    J_en_v = np.zeros((3, 3))
    J_en_v[0, 1] = 1.0 / rn
    J_en_v[1, 0] = -1.0 / rm
    J_en_v[2, 1] = -tl / rn
    J_en_r = np.zeros((3, 3))
    J_en_r[2, 0] = -ve / (cl * cl * rn) / rm  # through lat
    J_en_r[0, 2] = ve / rn**2  # through h = -dr_D
    J_en_r[1, 2] = -vn / rm**2
    J_en_r[2, 2] = -ve * tl / rn**2
    w_in = w_ie + w_en
    _skew_into(F, 0, 0, w_in[0], w_in[1], w_in[2], -1.0)
    V = np.zeros((3, 3))
    _skew_into(V, 0, 0, vn, ve, vd, 1.0)
    F[0:3, 3:6] = J_en_v
    F[0:3, 6:9] = J_ie_r + J_en_r
    _skew_into(F, 3, 3, 2.0 * w_ie[0] + w_en[0], 2.0 * w_ie[1] + w_en[1], 2.0 * w_ie[2] + w_en[2], -1.0)
    F[3:6, 3:6] += V @ J_en_v
    F[3:6, 6:9] = V @ (2.0 * J_ie_r + J_en_r)
    # normal gravity changes with latitude and height: dlat = dr_N/(R_M+h), dh = -dr_D
    dg_dlat, dg_dh = _gravity_gradient(lat, h)
    F[5, 6] += dg_dlat / rm
    F[5, 8] -= dg_dh
    # the NED frames at the estimated and true positions differ by J_en_v dr (same structure
    # as the transport rate), and the true frame turns at omega_en
    _skew_into(F, 6, 6, w_en[0], w_en[1], w_en[2], -1.0)
    F[6:9, 6:9] -= V @ J_en_v
    return F


def nav_error_matrix(
    earth: E.EarthModel, pos: np.ndarray, v_n: np.ndarray, C_nb: np.ndarray, f_b: np.ndarray
) -> np.ndarray:
    """The 9x9 continuous-time matrix ``F`` of the navigation error state (module docstring)."""
    return nav_error_kernel(
        isinstance(earth, E.FlatEarth),
        np.asarray(pos, dtype=float),
        np.asarray(v_n, dtype=float),
        np.ascontiguousarray(C_nb, dtype=float),
        np.asarray(f_b, dtype=float),
    )


def sensor_input_matrices(C_nb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(G_gyro, G_accel)``: how body-frame gyro and accelerometer errors enter ``e'``.

    ``e' = F e + G_gyro d_omega_b + G_accel d_f_b`` with ``G_gyro = [-C_nb; 0; 0]`` and
    ``G_accel = [0; C_nb; 0]``.
    """
    g_gyro = np.zeros((N_NAV, 3))
    g_acc = np.zeros((N_NAV, 3))
    g_gyro[PHI] = -C_nb
    g_acc[DV] = C_nb
    return g_gyro, g_acc


def retract_position(earth: E.EarthModel, pos: np.ndarray, dr_n: np.ndarray) -> np.ndarray:
    """``pos`` moved by ``dr_n`` NED metres (arrays ``(..., 3)``): on WGS-84 the lla step
    ``(dr_N/(R_M+h), dr_E/((R_N+h) cos lat), -dr_D)`` at ``pos`` (first order in ``dr/R``: 1e-7 m
    for metre-level steps); on the flat Earth the sum."""
    if isinstance(earth, E.FlatEarth):
        return pos + dr_n
    r_m, r_n = E.principal_radii(pos[..., 0])
    h = pos[..., 2]
    step = np.empty(np.shape(dr_n))
    step[..., 0] = dr_n[..., 0] / (r_m + h)
    step[..., 1] = dr_n[..., 1] / ((r_n + h) * np.cos(pos[..., 0]))
    step[..., 2] = -dr_n[..., 2]
    return pos + step


def ned_delta(earth: E.EarthModel, pos_j: np.ndarray, pos_i: np.ndarray) -> np.ndarray:
    """NED metres from ``pos_i`` to ``pos_j`` (the inverse of :func:`retract_position` at the
    midpoint; flat Earth: the difference)."""
    if isinstance(earth, E.FlatEarth):
        return pos_j - pos_i
    lat_m = 0.5 * (pos_i[..., 0] + pos_j[..., 0])
    h_m = 0.5 * (pos_i[..., 2] + pos_j[..., 2])
    r_m, r_n = E.principal_radii(lat_m)
    d = pos_j - pos_i
    return np.stack([d[..., 0] * (r_m + h_m), d[..., 1] * (r_n + h_m) * np.cos(lat_m), -d[..., 2]], axis=-1)
