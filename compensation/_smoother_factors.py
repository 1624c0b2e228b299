"""Linearised factors of the batch smoother: preintegrated IMU + bias random walk, aiding, priors.

Tangent space of a keyframe (15): ``[phi_n, dv_n, dr_n, db_g, db_a]`` with the conventions of
:mod:`compensation.ins_error_model` (``C_nb = exp(-[phi x]) C_nb_ref``, NED velocity, NED
metres of position, additive biases); of the constant sensor variable: ``[dM_ij (the
estimated entries of the gyro error matrix), dK (3p)]``. Every function returns whitened Jacobian blocks ``A``
and the whitened residual ``r`` (so that the linearised cost is ``|A delta + r|^2``).

IMU factor between keyframes ``i`` and ``j`` (interval ``T``), navigation on WGS-84 NED
with the Earth rate and the transport rate: the n frame turns by ``zeta = omega_in T``
(``omega_in = omega_ie + omega_en``) against inertial space, so that
``C_nb(t) = exp(-[omega_in tau x]) C_nb_i dR(tau)`` (Titterton & Weston eq 3.29 integrated
with a constant ``omega_in``); integrating ``v' = C_nb f + g - (2 omega_ie + omega_en) x v``
(T&W eq 3.72) with the preintegrated ``dR, dV, dP`` and moments ``V1, P1`` of
:mod:`compensation._smoother_preint` gives the residuals::

    r_R = Log(dR^T C_i^T Exp(zeta) C_j)
    r_v = C_i^T (v_j - v_i - g T + W x (v_i + v_j) T / 2 + omega_in x C_i V1) - dV
    r_p = C_i^T (dr(p_j - p_i) - v_i T - g T^2 / 2 + W x v_i T^2 / 2 + omega_in x C_i P1) - dP

with ``W = 2 omega_ie + omega_en`` and ``g`` at the interval midpoint, ``dr`` the NED metres
between two positions (:func:`compensation.ins_error_model.ned_delta`). The sensor dependence is
``dR(s) = dR Exp(J_R ds)``, ``dV + J_v ds``,
``dP + J_p ds`` (Forster et al. 2017 eq (44)). The small dependence of ``omega_in``, ``W`` and
``g`` on the state (< 2e-7 relative) is left out of the Jacobians (the residual is exact, so
Gauss-Newton still converges to the right point).
"""

from __future__ import annotations

import numpy as np

from ins_sim.core import earth as E
from ins_sim.core.rotations import dcm_to_rotvec, rotvec_to_dcm, skew

from .ins_error_model import ned_delta, retract_position
from .measurements import MeasurementModel


def jr_inv(r: np.ndarray) -> np.ndarray:
    """Inverse right Jacobian of SO(3), ``I + [r x]/2 + [r x]^2 / 12`` (error O(|r|^4); the
    residual rotations here are below 1e-3 rad); ``r`` (..., 3)."""
    S = skew(r)
    return np.eye(3) + 0.5 * S + (S @ S) / 12.0


def frame_rates(earth: E.EarthModel, pos: np.ndarray, v_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(omega_in, W = 2 omega_ie + omega_en)`` in NED, rad/s."""
    w_ie = earth.omega_ie_n(pos)
    w_en = earth.omega_en_n(pos, v_n)
    return w_ie + w_en, 2.0 * w_ie + w_en


def imu_predict(earth, pos_i, v_i, C_i, dR, dV, dP, V1, P1, T):
    """Navigation state at the end of a preintegrated span from the one at its start
    (the residual equations above solved for ``j``, Coriolis with ``v_i``)."""
    w_in, W = frame_rates(earth, pos_i, v_i)
    g = earth.gravity_n(pos_i)
    T_ = np.asarray(T)[..., None]
    C_j = rotvec_to_dcm(-w_in * T_) @ C_i @ dR
    CV = np.einsum("...ij,...j->...i", C_i, dV)
    CV1 = np.einsum("...ij,...j->...i", C_i, V1)
    CP = np.einsum("...ij,...j->...i", C_i, dP)
    CP1 = np.einsum("...ij,...j->...i", C_i, P1)
    a = g - np.cross(W, v_i)
    v_j = v_i + CV - np.cross(w_in, CV1) + a * T_
    D = v_i * T_ + CP - np.cross(w_in, CP1) + 0.5 * a * T_**2
    return retract_position(earth, pos_i, D), v_j, C_j


def imu_factors(earth, pos, v, C, T, pre, sigma_bias_rw):
    """Whitened IMU + bias-random-walk factors of all ``M`` intervals at once.

    ``pos, v, C`` (M+1, ...) keyframe states, ``T`` (M,) interval lengths, ``pre`` the kernel
    output at the interval ends (``dR, dV, dP, V1, P1, J, S``), ``sigma_bias_rw`` (6,)
    random-walk densities of ``[b_g, b_a]`` per sqrt(s). Returns the whitened IMU rows
    ``(A_i (M,9,15), A_j (M,9,15), A_s (M,9,n_s), r (M,9))`` and the whitened bias
    random-walk Jacobians ``(B_i, B_j)`` (M,6,15) (their residual is ``(b_j - b_i)/sigma``).
    """
    dR, dV, dP, V1, P1, J, S = pre
    M = len(T)
    pi, pj, vi, vj, Ci, Cj = pos[:-1], pos[1:], v[:-1], v[1:], C[:-1], C[1:]
    mid = pi if isinstance(earth, E.FlatEarth) else 0.5 * (pi + pj)
    w_in, W = frame_rates(earth, pi, 0.5 * (vi + vj))
    g = earth.gravity_n(mid)
    Tc = T[:, None]
    CiT = np.swapaxes(Ci, 1, 2)
    Ez = rotvec_to_dcm(w_in * Tc)
    Mrot = np.swapaxes(dR, 1, 2) @ CiT @ Ez @ Cj
    rR = dcm_to_rotvec(Mrot)
    CV1 = np.einsum("nij,nj->ni", Ci, V1)
    CP1 = np.einsum("nij,nj->ni", Ci, P1)
    xv = vj - vi - g * Tc + np.cross(W, 0.5 * (vi + vj)) * Tc + np.cross(w_in, CV1)
    xp = ned_delta(earth, pj, pi) - vi * Tc - 0.5 * g * Tc**2 + 0.5 * np.cross(W, vi) * Tc**2 + np.cross(w_in, CP1)
    rv = np.einsum("nij,nj->ni", CiT, xv) - dV
    rp = np.einsum("nij,nj->ni", CiT, xp) - dP
    r = np.concatenate([rR, rv, rp], axis=1)

    Jinv = jr_inv(rR)
    CjT = np.swapaxes(Cj, 1, 2)
    SW = skew(W)
    I3 = np.broadcast_to(np.eye(3), (M, 3, 3))
    Ai = np.zeros((M, 9, 15))
    Aj = np.zeros((M, 9, 15))
    Ai[:, 0:3, 0:3] = Jinv @ CjT @ np.swapaxes(Ez, 1, 2)
    Aj[:, 0:3, 0:3] = -Jinv @ CjT
    Ai[:, 3:6, 0:3] = -CiT @ skew(xv)
    Ai[:, 3:6, 3:6] = CiT @ (-I3 + 0.5 * SW * Tc[:, :, None])
    Aj[:, 3:6, 3:6] = CiT @ (I3 + 0.5 * SW * Tc[:, :, None])
    Ai[:, 6:9, 0:3] = -CiT @ skew(xp)
    Ai[:, 6:9, 3:6] = CiT @ (-I3 * Tc[:, :, None] + 0.5 * SW * (Tc**2)[:, :, None])
    Ai[:, 6:9, 6:9] = -CiT
    Aj[:, 6:9, 6:9] = CiT
    # sensor columns [b_g, b_a, M entries, K] of the preintegration
    Jsens = np.empty_like(J)
    Jsens[:, 0:3] = -Jinv @ np.swapaxes(Mrot, 1, 2) @ J[:, 0:3]
    Jsens[:, 3:9] = -J[:, 3:9]
    Ai[:, :, 9:15] = Jsens[:, :, 0:6]
    As = Jsens[:, :, 6:]
    # whitening by the preintegration covariance
    L = np.linalg.cholesky(S)
    Wh = np.linalg.inv(L)
    Ai = Wh @ Ai
    Aj = Wh @ Aj
    As = Wh @ As
    r = np.einsum("nij,nj->ni", Wh, r)
    # bias random walk b_j - b_i
    sb = sigma_bias_rw[None, :] * np.sqrt(Tc)
    Bi = np.zeros((M, 6, 15))
    Bj = np.zeros((M, 6, 15))
    idx = np.arange(6)
    Bi[:, idx, 9 + idx] = -1.0 / sb
    Bj[:, idx, 9 + idx] = 1.0 / sb
    return Ai, Aj, As, r, Bi, Bj


def body_rates(dtheta_w, R_w, taps, dt, bg, gyro_matrix, m_pairs, K):
    """Compensated body rate at many measurement times and its sensor Jacobian.

    :mod:`compensation.body_rate` vectorised over ``n`` measurements: ``dtheta_w (n, L, 3)``
    and ``R_w (n, L, 3, p)`` the increments and regressors of each measurement's window,
    ``taps (n, L)`` their interpolation taps, ``bg (n, 3)`` the gyro bias of the keyframe
    each measurement hangs on, ``gyro_matrix`` (3, 3) the gyro error matrix ``M`` with its
    estimated entries ``m_pairs`` (n_m, 2), ``K (3, p)``. With the compensation of
    :mod:`compensation._smoother_preint`, ``dth_m = N (dtheta_m - b_g dt - R_m K)``,
    ``N = (I + M)^-1``, the rate is ``w = sum_m a_m dth_m / dt`` and (exactly, the map being
    linear in ``b_g`` and ``K`` and ``dN/dM_ij = -N e_i e_j^T N``) ``dw/db_g = -N``,
    ``dw/dM_ij = -N e_i w_j``, ``dw/dK_jq = -N e_j (sum_m a_m R_mjq) / dt``: at ``M = 0`` the
    negative of :func:`body_rate.sensitivity` (which gives the change per unit *residual*
    sensor error).

    Returns ``(w (n, 3), G (n, 3, 6 + n_m + 3p))``, the columns of ``G`` in the order of the
    preintegration Jacobian ``[b_g, b_a (zero), M entries, K (gyro-major)]``.
    """
    n, p, n_m = len(taps), K.shape[1], len(m_pairs)
    N = np.linalg.inv(np.eye(3) + gyro_matrix)
    dyn = np.einsum("nmjq,jq->nmj", R_w, K) if p else 0.0
    dth = (dtheta_w - bg[:, None, :] * dt - dyn) @ N.T
    w = np.einsum("nm,nmj->nj", taps, dth) / dt
    G = np.zeros((n, 3, 6 + n_m + 3 * p))
    G[:, :, 0:3] = -N
    for c, (i, j) in enumerate(m_pairs):
        G[:, :, 6 + c] = -N[:, i][None, :] * w[:, j : j + 1]
    if p:
        r = np.einsum("nm,nmjq->njq", taps, R_w) / dt
        col = 6 + n_m
        for j in range(3):
            G[:, :, col + j * p : col + (j + 1) * p] = -N[None, :, j, None] * r[:, None, j, :]
    return w, G


def measurement_factors(
    model: type[MeasurementModel], earth, z, R, lever_b, dt_m, pos_i, v_i, C_i, pre, tau_k, omega_b, G_w, var_w, f_b
):
    """Whitened rows of ``n`` aiding measurements of one kind (``model``), each on its keyframe ``i``
    through a partial preintegration (``pre`` at the measurement's IMU epoch, ``tau_k`` s
    after the keyframe; ``dt_m`` s from that epoch to the measurement time; ``f_b`` the
    compensated specific force there). ``omega_b (n, 3)`` is the compensated body rate at
    the measurement time, ``G_w (n, 3, 6 + n_m + 3p)`` its sensor Jacobian and ``var_w (n,)`` its
    noise variance per axis (:func:`body_rates`, :func:`compensation.body_rate.noise_variance`).
    Returns ``(A_x (n, dim, 15), A_s (n, dim, n_s), r (n, dim))``.

    The state at the epoch, ``e_k = Phi e_i + Gamma ds``, with ``phi_k = phi_i - C_k J_R ds``,
    ``dv_k = dv_i + [C_i dV x] phi_i + C_i J_v ds``, ``dr_k = dr_i + tau dv_i +
    [C_i dP x] phi_i + C_i J_p ds``; the residual, ``H`` and the rate Jacobian ``J_w`` are the
    model's (:meth:`~compensation.measurements.base.MeasurementModel.predict`), the
    acceleration for the extrapolation over ``dt_m`` is ``C f + g - W x v``. The sensor
    columns are ``H Gamma + J_w G_w`` (the gyro bias enters through the keyframe's bias
    block), and the covariance ``R + var_w J_w J_w^T``.
    """
    dR, dV, dP, V1, P1, J = pre
    pos_k, v_k, C_k = imu_predict(earth, pos_i, v_i, C_i, dR, dV, dP, V1, P1, tau_k)
    a_n = np.einsum("nij,nj->ni", C_k, f_b) + earth.gravity_n(pos_k) - np.cross(frame_rates(earth, pos_k, v_k)[1], v_k)
    dz, H, Jw = model.predict(earth, z, lever_b, pos_k, v_k, C_k, omega_b, a_n, dt_m)
    n = len(tau_k)
    Phi = np.broadcast_to(np.eye(9), (n, 9, 9)).copy()
    Phi[:, 3:6, 0:3] = skew(np.einsum("nij,nj->ni", C_i, dV))
    Phi[:, 6:9, 0:3] = skew(np.einsum("nij,nj->ni", C_i, dP))
    Phi[:, 6:9, 3:6] = np.eye(3) * tau_k[:, None, None]
    Gam = np.empty((n, 9, J.shape[2]))
    Gam[:, 0:3] = -C_k @ J[:, 0:3]
    Gam[:, 3:6] = C_i @ J[:, 3:6]
    Gam[:, 6:9] = C_i @ J[:, 6:9]
    HG = H @ Gam + Jw @ G_w
    Ax = np.concatenate([H @ Phi, HG[:, :, 0:6]], axis=2)
    As = HG[:, :, 6:]
    Rm = R + var_w[:, None, None] * (Jw @ np.swapaxes(Jw, 1, 2))
    Wh = np.linalg.inv(np.linalg.cholesky(Rm))
    return Wh @ Ax, Wh @ As, np.einsum("nij,nj->ni", Wh, dz)
