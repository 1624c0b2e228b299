"""numba kernel: on-manifold IMU preintegration between keyframes with sensor Jacobians.

Forster, Carlone, Dellaert, Scaramuzza, "On-Manifold Preintegration for Real-Time
Visual-Inertial Odometry", IEEE T-RO 33(1), 2017, eq (33)-(38) (preintegrated rotation,
velocity, position in the body frame of keyframe ``i``), (59)-(63) (noise propagation) and
appendix B (bias Jacobians, accumulated sample by sample), written here for increments
instead of rates and extended to the gyro error matrix and the dynamic-error coefficients.

Per IMU sample ``k`` (interval ``dt``) the compensated increments are those of
:func:`compensation.compensator.compensate`, with the gyro error matrix ``M`` (diagonal: scale-factor
errors; off-diagonal: axis misalignments; only the entries listed in ``m_pairs`` vary)::

    dth_k = (I + M)^-1 (dtheta_k - b_g dt - R_k K),   dv_k = dv_k^m - b_a dt

and with ``u_k = dv_k + dth_k x dv_k / 2`` (velocity increment rotated to the middle of the
sample) and ``w_k = (dv_k / 2 + dth_k x dv_k / 6) dt`` (its double integral)::

    dP += dV dt + dR w_k,   dV += dR u_k,   dR <- dR Exp(dth_k)

plus the moments ``V1 = int tau dR f dtau`` and ``P1 = int_0^t V1`` used for the rotation of
the navigation frame during the interval (see :mod:`compensation.smoother`).

Errors ``e = [dphi (right perturbation of dR), d(dV), d(dP)]`` obey ``e' = A e + B n`` with::

    A = [[Exp(dth)^T, 0, 0], [-dR [u x], I, 0], [-dR [w x], dt I, I]]
    B = [[Jr(dth), 0], [-dR [dv x]/2, dR (I + [dth x]/2)], [-dR [dv x] dt/6, dR (I/2 + [dth x]/6) dt]]

for an input error ``n = [d(dth), d(dv)]``. The sensor Jacobian ``J = de/ds`` follows from
``J <- A J + B G_k`` with ``G_k = d[dth_k, dv_k]/ds`` the *time-varying* per-sample sensitivity
(columns ``[b_g (3), b_a (3), M_ij (n_m), K (3p)]``; with ``N = (I + M)^-1`` and
``dN/dM_ij = -N e_i e_j^T N``: ``d dth/d b_g = -N dt``, ``d dth/d M_ij = -N e_i dth_j``,
``d dth/d K_jq = -N e_j R_kjq``; for a diagonal ``M`` the scale-factor column of gyro ``j`` is
``-e_j dth_j / (1 + M_jj)``):
no mean-over-interval "equivalent bias" is formed, so the first-order model of the K
error stays exact however long the keyframe interval is compared with the vibration
period. The noise covariance ``S <- A S A^T + B Q B^T`` with ``Q = diag(q_th I, q_v I)``
per sample (angle and velocity random walk).

``higher_order``: with ``p_th = sum_j c_j dth_{k-j}`` and ``p_v = sum_j c_j dv_{k-j}`` over the
three previous samples (compensated with the current interval's parameters), the rotation
vector of a sample gets the coning term ``p_th x dth_k`` and ``u_k`` the sculling term
``p_th x dv_k + p_v x dth_k``, the sculling coefficients equal to the coning ones (Savage,
JGCD 21(1), 1998, the coning/sculling equivalence). The coefficients match the exact coning
of a pure coning motion, ``sum_j c_j 4 sin^2(x/2) sin(j x) = (x - sin x)/2`` (``x = W dt``;
Ignagni, JGCD 19(2), 1996), through ``x^7``: with ``4 sin^2(x/2) sin(j x) = 2 sin(j x) -
sin((j+1) x) - sin((j-1) x)``, ``sum_j c_j (2 j^n - (j+1)^n - (j-1)^n) = -1/2`` for
``n = 3, 5, 7``, so ``c = (113/840, -13/420, 1/280)``. (One previous sample, ``c_1 = 1/12``,
matches through ``x^3`` only: at 200 Hz it leaves a rectified sculling remainder of 1.7e-3
m/s^2 in the 1 deg / 1 g 20 Hz motion of sculling-lever-arm, 12% of what K1 x100 rectifies,
and biases K1 by several percent; the relative coning error at ``x = 0.63`` is 8e-2 with it,
5e-4 with the three.) Without these terms a three-axis vibration leaves residuals of ~3e-7 rad per 1 s
interval at the truth. Their sensor Jacobians are included (``B`` gains the ``[p_th x]``,
``[p_v x]`` terms and the previous samples enter through ``B_prev sum_j c_j G_{k-j}``); in the
noise covariance the correlation they create between neighbouring samples (relative size
``|dth|/12``) is left out.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Coning/sculling coefficients of the previous samples ``k-1, k-2, k-3`` (module docstring).
CONING_C = np.array([113.0 / 840.0, -13.0 / 420.0, 1.0 / 280.0])


@njit(cache=True)
def _mm3_into(a, b, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@njit(cache=True)
def _skew_into(x, S):
    S[0, 0] = S[1, 1] = S[2, 2] = 0.0
    S[0, 1], S[0, 2], S[1, 2] = -x[2], x[1], -x[0]
    S[1, 0], S[2, 0], S[2, 1] = x[2], -x[1], x[0]


@njit(cache=True)
def _exp_jr_into(x, E, Jr, S, S2):
    """``Exp(x)`` and ``Jr(x)`` of a rotation vector (Forster eq (1), (8)) into ``E``, ``Jr``
    (scratch ``S``, ``S2``)."""
    a2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2]
    a = np.sqrt(a2)
    _skew_into(x, S)
    _mm3_into(S, S, S2)
    if a < 1e-6:
        c1, c2, c3 = 1.0 - a2 / 6.0, 0.5 - a2 / 24.0, 1.0 / 6.0 - a2 / 120.0
    else:
        c1 = np.sin(a) / a
        c2 = (1.0 - np.cos(a)) / a2
        c3 = (a - np.sin(a)) / (a2 * a)
    for i in range(3):
        for j in range(3):
            d = 1.0 if i == j else 0.0
            E[i, j] = d + c1 * S[i, j] + c2 * S2[i, j]
            Jr[i, j] = d - c2 * S[i, j] + c3 * S2[i, j]


@njit(cache=True)
def _compensate(dtheta, dv, dt, R, k, bg, ba, N, m_pairs, K, m, dth, dvc, G):
    """Compensated increments of sample ``k`` with interval ``m``'s parameters (``N = (I + M)^-1``),
    and their sensitivity ``G`` (6 x ns) to ``[b_g, b_a, M entries (m_pairs), K]``."""
    p = R.shape[2]
    n_m = m_pairs.shape[0]
    G[:, :] = 0.0
    for j in range(3):
        dyn = 0.0
        for q in range(p):
            dyn += R[k, j, q] * K[j, q]
        dvc[j] = dtheta[k, j] - bg[m, j] * dt - dyn  # uncompensated for M (dvc as scratch)
    r0, r1, r2 = dvc[0], dvc[1], dvc[2]
    for j in range(3):
        dvc[j] = dv[k, j] - ba[m, j] * dt
        G[3 + j, 3 + j] = -dt
    for a in range(3):
        dth[a] = N[a, 0] * r0 + N[a, 1] * r1 + N[a, 2] * r2
        for j in range(3):
            G[a, j] = -dt * N[a, j]
    for c in range(n_m):
        i, j = m_pairs[c, 0], m_pairs[c, 1]
        for a in range(3):
            G[a, 6 + c] = -N[a, i] * dth[j]
    col = 6 + n_m
    for j in range(3):
        for q in range(p):
            r = R[k, j, q]
            for a in range(3):
                G[a, col + j * p + q] = -N[a, j] * r


@njit(cache=True)
def _update_jacobian(J, E, Mu, Mw, Bth, Bvth, Bvv, Bpth, Bpv, Pth, Pvth, Pvv, G, G_prev, dt, higher_order):
    """``J <- A J + B G_k + B_prev G_prev`` written out column by column (no temporaries);
    ``G_prev = sum_j c_j G_{k-j}`` over the three previous samples (they enter the coning and
    sculling terms with the same structure, scaled by their coefficients)."""
    for c in range(J.shape[1]):
        f0, f1, f2 = J[0, c], J[1, c], J[2, c]
        v0, v1, v2 = J[3, c], J[4, c], J[5, c]
        g0, g1, g2, g3, g4, g5 = G[0, c], G[1, c], G[2, c], G[3, c], G[4, c], G[5, c]
        if higher_order:
            h0, h1, h2, h3, h4, h5 = G_prev[0, c], G_prev[1, c], G_prev[2, c], G_prev[3, c], G_prev[4, c], G_prev[5, c]
        else:
            h0 = h1 = h2 = h3 = h4 = h5 = 0.0
        for r in range(3):
            phi = (
                E[0, r] * f0
                + E[1, r] * f1
                + E[2, r] * f2
                + Bth[r, 0] * g0
                + Bth[r, 1] * g1
                + Bth[r, 2] * g2
                + Pth[r, 0] * h0
                + Pth[r, 1] * h1
                + Pth[r, 2] * h2
            )
            vel = (
                J[3 + r, c]
                - (Mu[r, 0] * f0 + Mu[r, 1] * f1 + Mu[r, 2] * f2)
                + Bvth[r, 0] * g0
                + Bvth[r, 1] * g1
                + Bvth[r, 2] * g2
                + Bvv[r, 0] * g3
                + Bvv[r, 1] * g4
                + Bvv[r, 2] * g5
                + Pvth[r, 0] * h0
                + Pvth[r, 1] * h1
                + Pvth[r, 2] * h2
                + Pvv[r, 0] * h3
                + Pvv[r, 1] * h4
                + Pvv[r, 2] * h5
            )
            pos = (
                J[6 + r, c]
                + dt * (v0 if r == 0 else v1 if r == 1 else v2)
                - (Mw[r, 0] * f0 + Mw[r, 1] * f1 + Mw[r, 2] * f2)
                + Bpth[r, 0] * g0
                + Bpth[r, 1] * g1
                + Bpth[r, 2] * g2
                + Bpv[r, 0] * g3
                + Bpv[r, 1] * g4
                + Bpv[r, 2] * g5
            )
            J[r, c] = phi
            J[3 + r, c] = vel
            J[6 + r, c] = pos


@njit(cache=True)
def preintegrate(
    dtheta, dv, dt, R, kf, bg, ba, gyro_matrix, m_pairs, K, q_idx, q_int, q_th, q_v, with_cov, higher_order
):
    """Preintegrate every keyframe interval and record at the query samples.

    ``kf`` (M+1,) keyframe sample indices; ``bg, ba`` (M, 3) per-interval biases;
    ``gyro_matrix`` (3, 3) the gyro error matrix ``M`` and ``m_pairs`` (n_m, 2) int64 its
    estimated entries ``(i, j)`` (the Jacobian columns); ``K`` (3, p); ``R`` (N, 3, p). Query ``n``
    reads interval ``q_int[n]`` after the samples ``kf[q_int[n]] .. q_idx[n] - 1`` (queries sorted
    by interval, then sample). Returns ``dR (Q,3,3), dV, dP, V1, P1 (Q,3), J (Q,9,ns), S (Q,9,9)``
    (``S`` zero unless ``with_cov``).
    """
    p = R.shape[2]
    ns = 6 + m_pairs.shape[0] + 3 * p
    N = np.linalg.inv(np.eye(3) + gyro_matrix)
    Q = q_idx.shape[0]
    o_R = np.zeros((Q, 3, 3))
    o_V = np.zeros((Q, 3))
    o_P = np.zeros((Q, 3))
    o_V1 = np.zeros((Q, 3))
    o_P1 = np.zeros((Q, 3))
    o_J = np.zeros((Q, 9, ns))
    o_S = np.zeros((Q, 9, 9))
    A = np.eye(9)
    B = np.zeros((9, 6))
    G = np.zeros((6, ns))
    Gc = np.zeros((6, ns))
    n_prev = len(CONING_C) if higher_order else 0
    pth = np.zeros(3)
    pdv = np.zeros(3)
    n = 0
    M = kf.shape[0] - 1
    v3 = np.empty((7, 3))  # scratch vectors and 3x3 blocks, reused for every sample
    dth, dvc, rot, u, w, Ru, Rw = v3[0], v3[1], v3[2], v3[3], v3[4], v3[5], v3[6]
    m3 = np.empty((20, 3, 3))
    E, Jr, Sth, Sdv, Sp, Svp, Mu, Mw = m3[0], m3[1], m3[2], m3[3], m3[4], m3[5], m3[6], m3[7]
    Bth, Bvth, Bvv, Bpth, Bpv, Pth, Pvth, Pvv = m3[8], m3[9], m3[10], m3[11], m3[12], m3[13], m3[14], m3[15]
    T1, T2, T3, T4 = m3[16], m3[17], m3[18], m3[19]
    for m in range(M):
        dR = np.eye(3)
        V = np.zeros(3)
        P = np.zeros(3)
        V1 = np.zeros(3)
        P1 = np.zeros(3)
        J = np.zeros((9, ns))
        S = np.zeros((9, 9))
        k0, k1 = kf[m], kf[m + 1]
        # previous samples, compensated with this interval's parameters, in a ring buffer:
        # sample k - 1 - j in row (head + j) % n_prev
        head = 0
        pr_th = np.zeros((n_prev, 3))
        pr_dv = np.zeros((n_prev, 3))
        pr_G = np.zeros((n_prev, 6, ns))
        if higher_order:
            for j in range(min(n_prev, k0)):
                _compensate(dtheta, dv, dt, R, k0 - 1 - j, bg, ba, N, m_pairs, K, m, pr_th[j], pr_dv[j], pr_G[j])
        for k in range(k0, k1 + 1):
            while n < Q and q_int[n] == m and q_idx[n] == k:
                o_R[n] = dR
                o_V[n] = V
                o_P[n] = P
                o_V1[n] = V1
                o_P1[n] = P1
                o_J[n] = J
                o_S[n] = S
                n += 1
            if k == k1:
                break
            _compensate(dtheta, dv, dt, R, k, bg, ba, N, m_pairs, K, m, dth, dvc, G)
            # rotation vector and velocity terms (coning/sculling with the three previous
            # samples, module docstring), all into preallocated buffers
            # the previous samples' weighted sums sum_j c_j x_{k-j}
            for i in range(3):
                pth[i] = 0.0
                pdv[i] = 0.0
                for j in range(n_prev):
                    r = (head + j) % n_prev
                    pth[i] += CONING_C[j] * pr_th[r, i]
                    pdv[i] += CONING_C[j] * pr_dv[r, i]
            for i in range(3):
                i1, i2 = (i + 1) % 3, (i + 2) % 3
                rot[i] = dth[i] + (pth[i1] * dth[i2] - pth[i2] * dth[i1])
                cr = dth[i1] * dvc[i2] - dth[i2] * dvc[i1]
                scul = pth[i1] * dvc[i2] - pth[i2] * dvc[i1] + pdv[i1] * dth[i2] - pdv[i2] * dth[i1]
                u[i] = dvc[i] + 0.5 * cr + scul
                w[i] = (0.5 * dvc[i] + cr / 6.0) * dt
            _exp_jr_into(rot, E, Jr, T1, T2)
            _skew_into(dth, Sth)
            _skew_into(dvc, Sdv)
            _skew_into(pth, Sp)
            _skew_into(pdv, Svp)
            tau = (k - k0) * dt
            for i in range(3):
                Ru[i] = dR[i, 0] * u[0] + dR[i, 1] * u[1] + dR[i, 2] * u[2]
                Rw[i] = dR[i, 0] * w[0] + dR[i, 1] * w[1] + dR[i, 2] * w[2]
            # B blocks (3x3) at the start of the sample (old dR); A is applied structurally
            _skew_into(u, T1)
            _mm3_into(dR, T1, Mu)
            _skew_into(w, T1)
            _mm3_into(dR, T1, Mw)
            for i in range(3):
                for j in range(3):
                    d = 1.0 if i == j else 0.0
                    T1[i, j] = d + Sp[i, j]
                    T2[i, j] = -0.5 * Sdv[i, j] + Svp[i, j]
                    T3[i, j] = d + 0.5 * Sth[i, j] + Sp[i, j]
                    T4[i, j] = (0.5 * d + Sth[i, j] / 6.0) * dt
            _mm3_into(Jr, T1, Bth)
            _mm3_into(dR, T2, Bvth)
            _mm3_into(dR, T3, Bvv)
            _mm3_into(dR, T4, Bpv)
            _mm3_into(dR, Sdv, Bpth)
            _mm3_into(Jr, Sth, Pth)
            _mm3_into(dR, Sth, Pvv)
            for i in range(3):
                for j in range(3):
                    Pvth[i, j] = -Bpth[i, j]  # -(dR [dv x]), per unit coefficient
                    Bpth[i, j] *= -dt / 6.0
                    Pth[i, j] = -Pth[i, j]
                    Pvv[i, j] = -Pvv[i, j]
            if higher_order:
                for i in range(6):
                    for j in range(ns):
                        acc = 0.0
                        for q in range(n_prev):
                            acc += CONING_C[q] * pr_G[(head + q) % n_prev, i, j]
                        Gc[i, j] = acc
            _update_jacobian(J, E, Mu, Mw, Bth, Bvth, Bvv, Bpth, Bpv, Pth, Pvth, Pvv, G, Gc, dt, higher_order)
            if with_cov:
                A[0:3, 0:3] = E.T
                A[3:6, 0:3] = -Mu
                A[6:9, 0:3] = -Mw
                A[6:9, 3:6] = np.eye(3) * dt
                B[0:3, 0:3] = Bth
                B[3:6, 0:3] = Bvth
                B[3:6, 3:6] = Bvv
                B[6:9, 0:3] = Bpth
                B[6:9, 3:6] = Bpv
                B_th, B_v = np.ascontiguousarray(B[:, 0:3]), np.ascontiguousarray(B[:, 3:6])
                S = A @ S @ A.T + q_th * (B_th @ B_th.T) + q_v * (B_v @ B_v.T)
            if higher_order:
                head = (head + n_prev - 1) % n_prev
                pr_th[head] = dth
                pr_dv[head] = dvc
                pr_G[head] = G
            for i in range(3):
                P1[i] += V1[i] * dt + (tau + dt / 3.0) * Rw[i]
                V1[i] += (tau + 0.5 * dt) * Ru[i]
                P[i] += V[i] * dt + Rw[i]
                V[i] += Ru[i]
            _mm3_into(dR, E, T1)
            dR[:, :] = T1
    return o_R, o_V, o_P, o_V1, o_P1, o_J, o_S
