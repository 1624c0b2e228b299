"""Numba kernel of the strapdown integrator: the same algorithm as the numpy reference path.

:mod:`ins_sim.strapdown` documents the equations; this module only inlines them for speed
(the Earth-model maths of :mod:`ins_sim.core.earth` included, one branch per Earth kind) and is
tested against the reference path to round-off. Nothing here validates its inputs: the
public API in :mod:`ins_sim.strapdown` does that.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ins_sim.core.earth import E2, GAMMA_E, M_RATIO, RATE, SOMIGLIANA_K, A, F

#: Earth kinds understood by the kernel.
EARTH_FLAT = 0
EARTH_WGS84 = 1

#: Below this angle (rad) the rotation coefficient functions use their Taylor series.
_SERIES_ANGLE = 0.2


@njit(cache=True)
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def _rotation_coefficients(a2):
    """``(1-cos a)/a^2 - 1/2, (a-sin a)/a^3, (a-sin a)/a^3 - 1/6, (cos a-1+a^2/2)/a^4``."""
    a = math.sqrt(a2)
    if a < _SERIES_ANGLE:
        a4 = a2 * a2
        a6 = a4 * a2
        a8 = a4 * a4
        c1 = -a2 / 24.0 + a4 / 720.0 - a6 / 40320.0 + a8 / 3628800.0
        c3 = -a2 / 120.0 + a4 / 5040.0 - a6 / 362880.0 + a8 / 39916800.0
        c2 = 1.0 / 6.0 + c3
        c4 = 1.0 / 24.0 - a2 / 720.0 + a4 / 40320.0 - a6 / 3628800.0 + a8 / 479001600.0
    else:
        s = math.sin(a)
        c = math.cos(a)
        c1 = (1.0 - c) / a2 - 0.5
        c2 = (a - s) / (a2 * a)
        c3 = c2 - 1.0 / 6.0
        c4 = (c - 1.0 + 0.5 * a2) / (a2 * a2)
    return c1, c2, c3, c4


@njit(cache=True)
def _rotvec_quat_minus_one(x, y, z):
    """Scalar-first quaternion of the rotation vector ``(x, y, z)`` minus the identity.

    ``(cos(a/2) - 1, sin(a/2)/a (x, y, z))`` with ``cos(a/2) - 1 = -2 sin^2(a/4)``: kept apart
    from the identity so that the attitude update adds only the small change to ``q``.
    """
    a2 = x * x + y * y + z * z
    if a2 < 1e-8:
        c = -a2 / 8.0 + a2 * a2 / 384.0
        s = 0.5 - a2 / 48.0 + a2 * a2 / 3840.0
    else:
        a = math.sqrt(a2)
        c = -2.0 * math.sin(0.25 * a) ** 2
        s = math.sin(0.5 * a) / a
    return c, s * x, s * y, s * z


@njit(cache=True)
def _qmul(p0, p1, p2, p3, q0, q1, q2, q3):
    return (
        p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
        p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
        p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1,
        p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0,
    )


@njit(cache=True)
def _quat_dcm(q, out):
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[0, 1] = 2.0 * (x * y - w * z)
    out[0, 2] = 2.0 * (x * z + w * y)
    out[1, 0] = 2.0 * (x * y + w * z)
    out[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[1, 2] = 2.0 * (y * z - w * x)
    out[2, 0] = 2.0 * (x * z - w * y)
    out[2, 1] = 2.0 * (y * z + w * x)
    out[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@njit(cache=True)
def _earth_terms(earth_kind, g_flat, pos, v, w_ie, w_en, g):
    """Fill ``w_ie``, ``w_en`` (rad/s, NED) and ``g`` (m/s^2, NED) at ``pos``, ``v``; return radii.

    Returns ``(rho_n, rho_e)``: ``R_M + h`` and ``(R_N + h) cos lat`` on WGS-84, ones on the
    flat Earth (so that the position update is ``pos += D / rho`` for both).
    """
    if earth_kind == EARTH_FLAT:
        for k in range(3):
            w_ie[k] = 0.0
            w_en[k] = 0.0
            g[k] = 0.0
        g[2] = g_flat
        return 1.0, 1.0
    lat = pos[0]
    h = pos[2]
    sl = math.sin(lat)
    cl = math.cos(lat)
    sin2 = sl * sl
    w = 1.0 - E2 * sin2
    r_n = A / math.sqrt(w)
    r_m = r_n * (1.0 - E2) / w
    w_ie[0] = RATE * cl
    w_ie[1] = 0.0
    w_ie[2] = -RATE * sl
    w_en[0] = v[1] / (r_n + h)
    w_en[1] = -v[0] / (r_m + h)
    w_en[2] = -v[1] * (sl / cl) / (r_n + h)
    gamma0 = GAMMA_E * (1.0 + SOMIGLIANA_K * sin2) / math.sqrt(w)
    g[0] = 0.0
    g[1] = 0.0
    g[2] = gamma0 * (1.0 - 2.0 / A * (1.0 + F + M_RATIO - 2.0 * F * sin2) * h + 3.0 / (A * A) * h * h)
    return r_m + h, (r_n + h) * cl


@njit(cache=True)
def run_groups(dtheta, dv, n_group, dt, B, P, w, earth_kind, g_flat, q, v, pos, out_pos, out_v, out_C):
    """Integrate ``len(dtheta) // n_group`` update intervals; ``q``, ``v``, ``pos`` updated in place.

    ``out_pos``, ``out_v`` (M, 3) and ``out_C`` (M, 3, 3) receive the state after each update.
    """
    T = n_group * dt
    n_updates = dtheta.shape[0] // n_group
    w_ie = np.empty(3)
    w_en = np.empty(3)
    g0 = np.empty(3)
    gm = np.empty(3)
    pm = np.empty(3)
    vm = np.empty(3)
    C0 = np.empty((3, 3))
    for m in range(n_updates):
        j0 = m * n_group
        # --- body-frame integrals over the update interval --------------------------
        al0 = al1 = al2 = 0.0
        nu0 = nu1 = nu2 = 0.0
        sv0 = sv1 = sv2 = 0.0
        bx0 = bx1 = bx2 = 0.0
        px0 = px1 = px2 = 0.0
        cn0 = cn1 = cn2 = 0.0
        for i in range(n_group):
            d0, d1, d2 = dtheta[j0 + i, 0], dtheta[j0 + i, 1], dtheta[j0 + i, 2]
            u0, u1, u2 = dv[j0 + i, 0], dv[j0 + i, 1], dv[j0 + i, 2]
            al0 += d0
            al1 += d1
            al2 += d2
            nu0 += u0
            nu1 += u1
            nu2 += u2
            sv0 += w[i] * u0
            sv1 += w[i] * u1
            sv2 += w[i] * u2
            for j in range(n_group):
                e0, e1, e2 = dv[j0 + j, 0], dv[j0 + j, 1], dv[j0 + j, 2]
                c0, c1, c2 = _cross(d0, d1, d2, e0, e1, e2)
                bx0 += B[i, j] * c0
                bx1 += B[i, j] * c1
                bx2 += B[i, j] * c2
                px0 += P[i, j] * c0
                px1 += P[i, j] * c1
                px2 += P[i, j] * c2
                if j > i:
                    f0, f1, f2 = dtheta[j0 + j, 0], dtheta[j0 + j, 1], dtheta[j0 + j, 2]
                    k = 0.5 * (B[i, j] - B[j, i])
                    c0, c1, c2 = _cross(d0, d1, d2, f0, f1, f2)
                    cn0 += k * c0
                    cn1 += k * c1
                    cn2 += k * c2
        r1c0, r1c1, r1c2, r1c3 = _rotation_coefficients(al0 * al0 + al1 * al1 + al2 * al2)
        an0, an1, an2 = _cross(al0, al1, al2, nu0, nu1, nu2)
        aan0, aan1, aan2 = _cross(al0, al1, al2, an0, an1, an2)
        dvb0 = nu0 + bx0 + r1c0 * an0 + r1c1 * aan0
        dvb1 = nu1 + bx1 + r1c0 * an1 + r1c1 * aan1
        dvb2 = nu2 + bx2 + r1c0 * an2 + r1c1 * aan2
        drb0 = T * (sv0 + px0 + r1c2 * an0 + r1c3 * aan0)
        drb1 = T * (sv1 + px1 + r1c2 * an1 + r1c3 * aan1)
        drb2 = T * (sv2 + px2 + r1c2 * an2 + r1c3 * aan2)
        # --- into the n frame at the start of the interval ---------------------------
        _quat_dcm(q, C0)
        fb0 = C0[0, 0] * dvb0 + C0[0, 1] * dvb1 + C0[0, 2] * dvb2
        fb1 = C0[1, 0] * dvb0 + C0[1, 1] * dvb1 + C0[1, 2] * dvb2
        fb2 = C0[2, 0] * dvb0 + C0[2, 1] * dvb1 + C0[2, 2] * dvb2
        rb0 = C0[0, 0] * drb0 + C0[0, 1] * drb1 + C0[0, 2] * drb2
        rb1 = C0[1, 0] * drb0 + C0[1, 1] * drb1 + C0[1, 2] * drb2
        rb2 = C0[2, 0] * drb0 + C0[2, 1] * drb1 + C0[2, 2] * drb2
        # --- gravity and Coriolis at the start; predicted midpoint ---------------------
        rho_n, rho_e = _earth_terms(earth_kind, g_flat, pos, v, w_ie, w_en, g0)
        wc0 = 2.0 * w_ie[0] + w_en[0]
        wc1 = 2.0 * w_ie[1] + w_en[1]
        wc2 = 2.0 * w_ie[2] + w_en[2]
        cx0, cx1, cx2 = _cross(wc0, wc1, wc2, v[0], v[1], v[2])
        G00 = g0[0] - cx0
        G01 = g0[1] - cx1
        G02 = g0[2] - cx2
        zf0, zf1, zf2 = _cross(w_ie[0] + w_en[0], w_ie[1] + w_en[1], w_ie[2] + w_en[2], fb0, fb1, fb2)
        aT0 = fb0 - 0.5 * T * zf0 + G00 * T
        aT1 = fb1 - 0.5 * T * zf1 + G01 * T
        aT2 = fb2 - 0.5 * T * zf2 + G02 * T
        vm[0] = v[0] + 0.5 * aT0
        vm[1] = v[1] + 0.5 * aT1
        vm[2] = v[2] + 0.5 * aT2
        pm[0] = pos[0] + (0.5 * T * v[0] + 0.125 * T * aT0) / rho_n
        pm[1] = pos[1] + (0.5 * T * v[1] + 0.125 * T * aT1) / rho_e
        pm[2] = pos[2] + (0.5 * T * v[2] + 0.125 * T * aT2) * (1.0 if earth_kind == EARTH_FLAT else -1.0)
        rho_n, rho_e = _earth_terms(earth_kind, g_flat, pm, vm, w_ie, w_en, gm)
        z0 = (w_ie[0] + w_en[0]) * T
        z1 = (w_ie[1] + w_en[1]) * T
        z2 = (w_ie[2] + w_en[2]) * T
        wc0 = 2.0 * w_ie[0] + w_en[0]
        wc1 = 2.0 * w_ie[1] + w_en[1]
        wc2 = 2.0 * w_ie[2] + w_en[2]
        cx0, cx1, cx2 = _cross(wc0, wc1, wc2, vm[0], vm[1], vm[2])
        Gm0 = gm[0] - cx0
        Gm1 = gm[1] - cx1
        Gm2 = gm[2] - cx2
        # --- n-frame rotation of the specific-force integrals ---------------------------
        zf0, zf1, zf2 = _cross(z0, z1, z2, fb0, fb1, fb2)
        zzf0, zzf1, zzf2 = _cross(z0, z1, z2, zf0, zf1, zf2)
        zr0, zr1, zr2 = _cross(z0, z1, z2, rb0, rb1, rb2)
        dvn0 = fb0 - zf0 + zr0 / T + zzf0 / 6.0
        dvn1 = fb1 - zf1 + zr1 / T + zzf1 / 6.0
        dvn2 = fb2 - zf2 + zr2 / T + zzf2 / 6.0
        drn0 = rb0 - T * zf0 / 6.0 + T * zzf0 / 24.0
        drn1 = rb1 - T * zf1 / 6.0 + T * zzf1 / 24.0
        drn2 = rb2 - T * zf2 / 6.0 + T * zzf2 / 24.0
        # --- displacement, velocity ----------------------------------------------------
        hT2 = 0.5 * T * T
        D0 = v[0] * T + drn0 + hT2 * (G00 + (2.0 / 3.0) * (Gm0 - G00))
        D1 = v[1] * T + drn1 + hT2 * (G01 + (2.0 / 3.0) * (Gm1 - G01))
        D2 = v[2] * T + drn2 + hT2 * (G02 + (2.0 / 3.0) * (Gm2 - G02))
        cD0, cD1, cD2 = _cross(wc0, wc1, wc2, D0, D1, D2)
        v[0] += dvn0 + gm[0] * T - cD0
        v[1] += dvn1 + gm[1] * T - cD1
        v[2] += dvn2 + gm[2] * T - cD2
        # --- position --------------------------------------------------------------------
        if earth_kind == EARTH_FLAT:
            pos[0] += D0
            pos[1] += D1
            pos[2] += D2
        else:
            pos[0] += D0 / rho_n
            pos[1] += D1 / rho_e
            pos[2] -= D2
        # --- attitude: q <- q(-zeta) * q * q(phi), as q + (small change) --------------
        b0, b1, b2, b3 = _rotvec_quat_minus_one(al0 + cn0, al1 + cn1, al2 + cn2)
        n0, n1, n2, n3 = _rotvec_quat_minus_one(-z0, -z1, -z2)
        qb0, qb1, qb2, qb3 = _qmul(q[0], q[1], q[2], q[3], b0, b1, b2, b3)
        nq0, nq1, nq2, nq3 = _qmul(n0, n1, n2, n3, q[0], q[1], q[2], q[3])
        nb0, nb1, nb2, nb3 = _qmul(n0, n1, n2, n3, qb0, qb1, qb2, qb3)
        t0 = q[0] + ((nq0 + qb0) + nb0)
        t1 = q[1] + ((nq1 + qb1) + nb1)
        t2 = q[2] + ((nq2 + qb2) + nb2)
        t3 = q[3] + ((nq3 + qb3) + nb3)
        norm = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2 + t3 * t3)
        q[0] = t0 / norm
        q[1] = t1 / norm
        q[2] = t2 / norm
        q[3] = t3 / norm
        for k in range(3):
            out_pos[m, k] = pos[k]
            out_v[m, k] = v[k]
        _quat_dcm(q, out_C[m])
