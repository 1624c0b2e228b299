"""Linearised INS error dynamics in the local NED frame on WGS-84 (or the flat Earth).

Navigation error state ``e = [phi_n, dv_n, dr_n]`` (9):

- ``phi_n`` rad: attitude error in the convention of :mod:`ins_sim.rotations`,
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
height (``d gamma/dh ~ -2 gamma/R``: the unstable vertical channel). The Jacobians are written next to the maths and checked in
the tests against finite differences of the full nonlinear mechanization equations.
"""
from __future__ import annotations

import numpy as np

from ins_sim import earth as E
from ins_sim.rotations import skew3 as skew

#: Indices of the navigation error blocks.
PHI, DV, DR = slice(0, 3), slice(3, 6), slice(6, 9)
N_NAV = 9


def _rate_jacobians(earth: E.EarthModel, pos: np.ndarray, v_n: np.ndarray):
    """``omega_ie``, ``omega_en`` and their Jacobians w.r.t. ``dv_n`` and ``dr_n``."""
    z3 = np.zeros((3, 3))
    if isinstance(earth, E.FlatEarth):
        return np.zeros(3), np.zeros(3), z3, z3, z3
    lat, h = pos[0], pos[2]
    r_m, r_n = E.principal_radii(lat)
    rm, rn = r_m + h, r_n + h
    sl, cl, tl = np.sin(lat), np.cos(lat), np.tan(lat)
    vn, ve = v_n[0], v_n[1]
    w_ie = earth.omega_ie_n(pos)
    w_en = earth.omega_en_n(pos, v_n)
    # d(position)/d(dr_n): dlat = dr_N / rm, dh = -dr_D
    dlat = np.array([1.0 / rm, 0.0, 0.0])
    dh = np.array([0.0, 0.0, -1.0])
    # omega_ie = Omega [cos lat, 0, -sin lat]
    J_ie_r = np.outer([-E.RATE * sl, 0.0, -E.RATE * cl], dlat)
    # omega_en = [ve/rn, -vn/rm, -ve tan/rn]
    J_en_v = np.array([[0.0, 1.0 / rn, 0.0], [-1.0 / rm, 0.0, 0.0], [0.0, -tl / rn, 0.0]])
    J_en_lat = np.array([0.0, 0.0, -ve / (cl**2 * rn)])
    J_en_h = np.array([-ve / rn**2, vn / rm**2, ve * tl / rn**2])
    J_en_r = np.outer(J_en_lat, dlat) + np.outer(J_en_h, dh)
    return w_ie, w_en, J_ie_r, J_en_v, J_en_r


def nav_error_matrix(earth: E.EarthModel, pos: np.ndarray, v_n: np.ndarray, C_nb: np.ndarray,
                     f_b: np.ndarray) -> np.ndarray:
    """The 9x9 continuous-time matrix ``F`` of the navigation error state (module docstring)."""
    pos = np.asarray(pos, dtype=float)
    v_n = np.asarray(v_n, dtype=float)
    w_ie, w_en, J_ie_r, J_en_v, J_en_r = _rate_jacobians(earth, pos, v_n)
    w_in = w_ie + w_en
    f_n = C_nb @ np.asarray(f_b, dtype=float)
    F = np.zeros((N_NAV, N_NAV))
    F[PHI, PHI] = -skew(w_in)
    F[PHI, DV] = J_en_v
    F[PHI, DR] = J_ie_r + J_en_r
    F[DV, PHI] = skew(f_n)
    F[DV, DV] = -skew(2.0 * w_ie + w_en) + skew(v_n) @ J_en_v
    F[DV, DR] = skew(v_n) @ (2.0 * J_ie_r + J_en_r)
    if not isinstance(earth, E.FlatEarth):
        # normal gravity changes with latitude and height: dlat = dr_N/(R_M+h), dh = -dr_D
        r_m, _ = E.principal_radii(pos[0])
        dg_dlat, dg_dh = E.normal_gravity_gradient(pos[0], pos[2])
        F[5, 6] += dg_dlat / (r_m + pos[2])
        F[5, 8] -= dg_dh
    F[DR, DV] = np.eye(3)
    # the NED frames at the estimated and true positions differ by J_en_v dr (same structure
    # as the transport rate), and the true frame turns at omega_en
    F[DR, DR] = -skew(w_en) - skew(v_n) @ J_en_v
    return F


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
