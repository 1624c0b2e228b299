"""numba kernels of the EKF propagation: the sensor-error columns of the transition over one
propagation step, and the whole step (:func:`propagate_step`).

Over the samples ``k`` of a step (interval ``dt``, attitude ``C_k`` at the start of the
sample's coning group, specific force ``f_k`` in NED, compensated increments ``dtheta_k``,
regressors ``R_k``) a constant sensor error ``s`` drives ``phi' = -C d_omega``,
``dv' = [f x] phi + C d_f``, ``dr' = dv``, with

``d_omega dt = dt b_g + sum_(i,j) e_i M_ij dtheta_kj + sum_j e_j (R_kj . K_j)`` and ``d_f dt = dt b_a``

(``M`` the gyro error matrix: its diagonal the scale-factor errors, the rest the axis
misalignments; only the listed ``(i, j)`` entries are states).

The velocity response mirrors the strapdown's update of each coning group of ``n`` samples
(:mod:`ins_sim.strapdown`: ``dv_b = sum u_j + sum_(i,j) B_ij d_i x u_j``, ``B = 1/2 +`` the
antisymmetric sculling coefficients): a gyro error ``delta_i`` in sample ``i`` (attitude
response ``u_i = -C delta_i``) moves the group's velocity by ``sum_(i,j) B_ij [dv_j x] u_i``,
on top of ``[dv_j x] phi_s`` from the attitude error ``phi_s`` at the group's start. A plain
per-sample trapezoid (``B_ij = 1`` for ``i < j``, ``1/2`` on the diagonal) misses the sculling
part, ``(1/6)(u_1 x dv_2 - u_2 x dv_1)`` for two samples, which rectifies when the gyro error is
in quadrature with the specific force (with the trapezoid, K1 comes out 1.1% biased under
in-phase sculling at 20 Hz / 400 Hz, 20 samples a period). Position: trapezoidal in the velocity
response.

Column layout: ``[b_g (3), b_a (3), M entries (len(m_pairs)), K (3p if use_k)]``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ins_sim.strapdown._kernels import EARTH_FLAT, _quat_dcm, run_groups

from .ins_error_model import N_NAV, nav_error_kernel


@njit(cache=True)
def sensor_columns(C, f_n, dtheta, R, dt, m_pairs, use_k, B):
    m = C.shape[0]
    n = B.shape[0]
    p = R.shape[2]
    n_m = m_pairs.shape[0]
    n_s = 6 + n_m + (3 * p if use_k else 0)
    A_phi = np.zeros((3, n_s))
    A_dv = np.zeros((3, n_s))
    A_dr = np.zeros((3, n_s))
    u_phi = np.zeros((n, 3, n_s))
    u_dv = np.zeros((n, 3, n_s))
    for g0 in range(0, m, n):
        u_phi[:, :, :] = 0.0
        u_dv[:, :, :] = 0.0
        for i in range(n):
            k = g0 + i
            for a in range(3):
                for b in range(3):
                    u_phi[i, a, b] = -C[k, a, b] * dt
                    u_dv[i, a, 3 + b] = C[k, a, b] * dt
            for q in range(n_m):
                ii, jj = m_pairs[q, 0], m_pairs[q, 1]
                for a in range(3):
                    u_phi[i, a, 6 + q] = -C[k, a, ii] * dtheta[k, jj]
            if use_k:
                col = 6 + n_m
                for j in range(3):
                    for q in range(p):
                        for a in range(3):
                            u_phi[i, a, col + j * p + q] = -C[k, a, j] * R[k, j, q]
        for j in range(n):
            k = g0 + j
            vx, vy, vz = f_n[k, 0] * dt, f_n[k, 1] * dt, f_n[k, 2] * dt
            for c in range(n_s):
                # attitude the velocity increment j sees: phi_s plus sum_i B_ij u_i
                px, py, pz = A_phi[0, c], A_phi[1, c], A_phi[2, c]
                for i in range(n):
                    w = B[i, j]
                    px += w * u_phi[i, 0, c]
                    py += w * u_phi[i, 1, c]
                    pz += w * u_phi[i, 2, c]
                dvx = vy * pz - vz * py + u_dv[j, 0, c]
                dvy = vz * px - vx * pz + u_dv[j, 1, c]
                dvz = vx * py - vy * px + u_dv[j, 2, c]
                A_dr[0, c] += (A_dv[0, c] + 0.5 * dvx) * dt
                A_dr[1, c] += (A_dv[1, c] + 0.5 * dvy) * dt
                A_dr[2, c] += (A_dv[2, c] + 0.5 * dvz) * dt
                A_dv[0, c] += dvx
                A_dv[1, c] += dvy
                A_dv[2, c] += dvz
        for i in range(n):
            for a in range(3):
                for c in range(n_s):
                    A_phi[a, c] += u_phi[i, a, c]
    return A_phi, A_dv, A_dr


@njit(cache=True)
def propagate_step(
    dtheta,
    dv,
    R,
    R_eff,
    K,
    K_lin,
    b_g,
    b_a,
    M,
    dt,
    n_group,
    B,
    P,
    w,
    earth_kind,
    g_flat,
    q,
    v,
    pos,
    m_pairs,
    use_k,
    scales,
):
    """One propagation step of the augmented EKF (:mod:`compensation.ekf`) over the samples of
    ``dtheta``, ``dv`` (whole update intervals of ``n_group``):

    1. the compensator, ``dtheta_c = (I + M)^-1 (dtheta - b_g dt - dyn)``, ``dv_c = dv - b_a dt``
       with ``dyn = R K + (R_eff - R)(K - K_lin)`` (:func:`compensation.compensator.compensate`);
    2. the strapdown (:func:`ins_sim.strapdown._kernels.run_groups`; ``q``, ``v``, ``pos`` are the
       integrator's live state, updated in place);
    3. the transition ``Phi``: navigation block ``I + F T + (F T)^2 / 2`` with ``F``
       (:func:`~compensation.ins_error_model.nav_error_kernel`) at the step's middle epoch
       and mean specific force, sensor columns from :func:`sensor_columns` (times ``scales``).

    Returns ``(Phi, pos, v_n, C_nb, a_n)`` at the step's end, ``a_n`` its mean acceleration.
    """
    m = dtheta.shape[0]
    p = R.shape[2]
    n_state = scales.shape[0]
    Minv = np.linalg.inv(np.eye(3) + M)
    dth = np.empty((m, 3))
    dvc = np.empty((m, 3))
    d = np.empty(3)
    for k in range(m):
        for j in range(3):
            dyn = 0.0
            for c in range(p):
                dyn += R[k, j, c] * K[j, c] + (R_eff[k, j, c] - R[k, j, c]) * (K[j, c] - K_lin[j, c])
            d[j] = dtheta[k, j] - b_g[j] * dt - dyn
            dvc[k, j] = dv[k, j] - b_a[j] * dt
        for a in range(3):
            dth[k, a] = Minv[a, 0] * d[0] + Minv[a, 1] * d[1] + Minv[a, 2] * d[2]
    C0 = np.empty((3, 3))
    _quat_dcm(q, C0)
    v0 = v.copy()
    ng = m // n_group
    out_pos = np.empty((ng, 3))
    out_v = np.empty((ng, 3))
    out_C = np.empty((ng, 3, 3))
    run_groups(dth, dvc, n_group, dt, B, P, w, earth_kind, g_flat, q, v, pos, out_pos, out_v, out_C)
    Cs = np.empty((m, 3, 3))
    f_n = np.empty((m, 3))
    f_mean = np.zeros(3)
    for g in range(ng):
        Cg = C0 if g == 0 else out_C[g - 1]
        for i in range(n_group):
            k = g * n_group + i
            Cs[k] = Cg
            for a in range(3):
                f_n[k, a] = (Cg[a, 0] * dvc[k, 0] + Cg[a, 1] * dvc[k, 1] + Cg[a, 2] * dvc[k, 2]) / dt
                f_mean[a] += f_n[k, a] / m
    A_phi, A_dv, A_dr = sensor_columns(Cs, f_n, dth, R_eff, dt, m_pairs, use_k, B)
    mid = ng // 2
    F = nav_error_kernel(earth_kind == EARTH_FLAT, out_pos[mid], out_v[mid], out_C[mid], out_C[mid].T @ f_mean)
    T = m * dt
    FT = F * T
    Phi = np.eye(n_state)
    Phi[:N_NAV, :N_NAV] += FT + 0.5 * (FT @ FT)
    for c in range(n_state - N_NAV):
        s = scales[N_NAV + c]
        for a in range(3):
            Phi[a, N_NAV + c] = A_phi[a, c] * s
            Phi[3 + a, N_NAV + c] = A_dv[a, c] * s
            Phi[6 + a, N_NAV + c] = A_dr[a, c] * s
    a_n = (out_v[ng - 1] - v0) / T
    return Phi, out_pos[ng - 1].copy(), out_v[ng - 1].copy(), out_C[ng - 1].copy(), a_n
