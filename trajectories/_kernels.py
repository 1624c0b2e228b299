"""Compiled (numba) point-wise evaluator of the trajectory truth.

The recurrences of :mod:`.jet` on one sample's Taylor-coefficient vector, the path kernel
(speed, heading, flight path, bank, path attitude, velocity and position from the DOP853
dense output) and the rates kernel (``omega_ib_b`` and ``f_b`` with their derivatives), and
the two-point Hermite increments. :class:`trajectories.trajectory.Trajectory` drives them
and keeps the numpy jet path as its reference.

Every constant is passed as an argument: numba's on-disk cache is keyed on the source file
of the compiled function only, so a constant read from another module would go stale.

Compile time (a cold compile is paid on the first run after install): the helpers are plain
``njit`` functions, not inlined into the numba IR of their callers (LLVM still inlines them),
and the largest kernel, :func:`_body_kernel`, is a thin ``prange`` loop over blocks calling
the serial :func:`_body_block` (numba's parfor passes on big inlined loop bodies take
minutes). The path and rates kernels keep their loop bodies inside ``prange``: the parfor
body is compiled with ``noalias`` arrays, which makes them 2-3x faster than a serial block
function. Everything uses ``error_model="numpy"`` (IEEE division without zero-divisor
checks, what numba applies inside ``prange`` bodies anyway).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

_BLOCK = 256


# --- compiled point-wise evaluator ------------------------------------------------------
# The recurrences of :mod:`.jet` on one sample's coefficient vector ``c[0..p]``; ``*_k``
# computes coefficient ``k`` from coefficients ``< k`` (so Taylor recursions can run
# coefficient by coefficient), the others fill ``out[0..p]``. Outputs never alias inputs.
# All compiled code lives in this one file and takes every constant as an argument:
# numba's on-disk cache is keyed on the source file of the compiled function only.
@njit(cache=True, error_model="numpy")
def _mul_k(a, b, k):
    acc = a[0] * b[k]
    for j in range(1, k + 1):
        acc += a[j] * b[k - j]
    return acc


@njit(cache=True, error_model="numpy")
def _div_k(u_k, v, q, k):
    """Coefficient ``k`` of ``q = u / v`` given ``u_k`` and ``q_0..q_{k-1}``."""
    acc = u_k
    for j in range(1, k + 1):
        acc -= v[j] * q[k - j]
    return acc / v[0]


@njit(cache=True, error_model="numpy")
def _sqrt_k(u, s, k):
    if k == 0:
        return np.sqrt(u[0])
    acc = u[k]
    for j in range(1, k):
        acc -= s[j] * s[k - j]
    return acc * 0.5 / s[0]


@njit(cache=True, error_model="numpy")
def _sin_cos_k(u, s, c, k):
    if k == 0:
        s[0] = np.sin(u[0])
        c[0] = np.cos(u[0])
        return
    acc_s = 0.0
    acc_c = 0.0
    for j in range(1, k + 1):
        acc_s += j * u[j] * c[k - j]
        acc_c += j * u[j] * s[k - j]
    s[k] = acc_s / k
    c[k] = -acc_c / k


@njit(cache=True, error_model="numpy")
def _mul(a, b, out, p):
    for k in range(p + 1):
        out[k] = _mul_k(a, b, k)


@njit(cache=True, error_model="numpy")
def _sin_cos(u, s, c, p):
    for k in range(p + 1):
        _sin_cos_k(u, s, c, k)


@njit(cache=True, error_model="numpy")
def _arctan(u, out, w, da, p):
    """``out = arctan u`` via ``a' = u' / (1 + u^2)``; ``w``, ``da`` are scratch (length >= p)."""
    out[0] = np.arctan(u[0])
    for k in range(p):
        w[k] = _mul_k(u, u, k) + (1.0 if k == 0 else 0.0)
        da[k] = _div_k((k + 1) * u[k + 1], w, da, k)
        out[k + 1] = da[k] / (k + 1)


@njit(cache=True, error_model="numpy")
def _earth_k(lat, hgt, s, c, s2, w, sq, rn, rm, rnh, rmh, k, a_, e2_):
    """Coefficient ``k`` of ``sin, cos lat``, ``sin^2``, ``w = 1 - e^2 sin^2``, ``sqrt w``,
    ``R_N = a / sqrt w``, ``R_M = R_N (1 - e^2) / w`` (T&W eq 3.83-3.84), ``R_N + h``, ``R_M + h``."""
    _sin_cos_k(lat, s, c, k)
    s2[k] = _mul_k(s, s, k)
    w[k] = -e2_ * s2[k] + (1.0 if k == 0 else 0.0)
    sq[k] = _sqrt_k(w, sq, k)
    rn[k] = _div_k(a_ if k == 0 else 0.0, sq, rn, k)
    rm[k] = _div_k((1.0 - e2_) * rn[k], w, rm, k)
    rnh[k] = rn[k] + hgt[k]
    rmh[k] = rm[k] + hgt[k]


@njit(cache=True, error_model="numpy")
def _ramp_add(t, t0, duration, delta, n_int, table, out, p):
    """``out += delta * duration^n_int * S_n((t - t0)/duration)`` as a jet in ``t`` to order ``p``
    (``S_n`` the ``n_int``-fold integral of S, :func:`.profiles.smoothstep`; ``table`` is
    :data:`.profiles.RAMP_TABLE`)."""
    u = (t - t0) / duration
    if u <= 0.0:
        return
    inside = u < 1.0
    a = 0 if inside else 1  # (indexing ``table`` directly: a view would cost reference counting)
    deg = (7 if inside else 0) + n_int  # polynomial degree in u
    scale = delta * duration**n_int
    for k in range(min(p, deg) + 1):
        acc = table[a, n_int, k, deg - k]
        for j in range(deg - k - 1, -1, -1):
            acc = acc * u + table[a, n_int, k, j]
        out[k] += scale * acc
        scale /= duration


@njit(cache=True, error_model="numpy")
def _bisect(a, lo, hi, x, right):
    """First index in ``[lo, hi)`` with ``a[idx] > x`` (``right``) or ``>= x``, else ``hi``:
    ``lo + np.searchsorted(a[lo:hi], x, side)`` without the slice."""
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] > x or (not right and a[mid] == x):
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True, error_model="numpy")
def _dense_position(t, piece_a, seg_off, t_old, h, F, y_old, scale, out):
    """DOP853 dense output at ``t`` (scipy's ``OdeSolution`` segment choice and
    ``Dop853DenseOutput`` Horner scheme, operation for operation), divided by ``scale``."""
    i = _bisect(piece_a, 0, len(piece_a), t, True) - 1
    i = min(max(i, 0), len(piece_a) - 1)
    lo, hi = seg_off[i], seg_off[i + 1]
    j = _bisect(t_old, lo, hi, t, False) - lo - 1
    j = lo + min(max(j, 0), hi - lo - 1)
    x = (t - t_old[j]) / h[j]
    for a in range(3):
        y = 0.0
        n_f = F.shape[1]
        for q in range(n_f):
            y += F[j, n_f - 1 - q, a]
            if q % 2 == 0:
                y *= x
            else:
                y *= 1 - x
        y += y_old[j, a]
        out[a] = y / scale[a]


@njit(cache=True, parallel=True, error_model="numpy")
def _path_kernel(
    t,
    t_ref,
    base,
    ramps,
    table,
    p_att,
    q_v,
    q_pos,
    wgs84,
    mount,
    mount_id,
    g0,
    consts,
    piece_a,
    seg_off,
    t_old,
    h,
    F,
    y_old,
    scale,
    c_out,
    v_out,
    pos_out,
):
    """Path attitude ``C_nb0 = Rz(chi) Ry(gamma) Rx(bank) C_mount`` (order ``p_att``), path
    velocity ``V [cos g cos chi, cos g sin chi, -sin g]`` (order ``q_v``) and path position
    (order ``q_pos``) as jets per sample; the point-wise twin of ``Trajectory._path_velocity``,
    ``_path_position`` and the path part of ``_attitude`` (module docstring, steps 1-2).
    Scratch jets are separate 1-D arrays (slicing a 2-D one per sample costs reference counting)."""
    A_, E2_ = consts[0], consts[1]
    n_s = len(t)
    R = max(p_att + 1, q_v)  # callers pass q_v >= q_pos - 1
    pv = max(p_att, q_v)
    nb = (n_s + _BLOCK - 1) // _BLOCK
    for b in prange(nb):
        L = R + 2
        spd, chi, gam = np.zeros(L), np.zeros(L), np.zeros(L)
        sc, cc, sg, cg = np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L)
        sr, cr, u, bank = np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L)
        w1, w2, t1, t2 = np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L)
        spsr, spcr = np.zeros(L), np.zeros(L)
        e00, e01, e02 = np.zeros(L), np.zeros(L), np.zeros(L)
        e10, e11, e12 = np.zeros(L), np.zeros(L), np.zeros(L)
        e20, e21, e22 = np.zeros(L), np.zeros(L), np.zeros(L)
        v0, v1, v2 = np.zeros(L), np.zeros(L), np.zeros(L)
        plat, plon, phgt = np.zeros(L), np.zeros(L), np.zeros(L)
        s, c, s2, w, sq = np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L)
        rn, rm, rnh, rmh = np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L)
        r0, r1, d1 = np.zeros(L), np.zeros(L), np.zeros(L)
        p0 = np.zeros(3)
        for i in range(b * _BLOCK, min(n_s, (b + 1) * _BLOCK)):
            ti = t[i]
            tau = ti - t_ref
            for x, q in ((spd, 0), (chi, 1), (gam, 2)):
                x[:] = 0.0
                x[0] = base[q, 0] + tau * (base[q, 1] + tau * base[q, 2])
                x[1] = base[q, 1] + 2.0 * base[q, 2] * tau
                x[2] = base[q, 2]
            for r in range(ramps.shape[0]):
                q = int(ramps[r, 0])
                x = spd if q == 0 else (chi if q == 1 else gam)
                _ramp_add(ti, ramps[r, 1], ramps[r, 2], ramps[r, 3], int(ramps[r, 4]), table, x, R)
            _sin_cos(chi, sc, cc, pv)
            _sin_cos(gam, sg, cg, pv)
            # path velocity
            _mul(spd, cg, t1, q_v)
            _mul(t1, cc, v0, q_v)
            _mul(t1, sc, v1, q_v)
            _mul(spd, sg, v2, q_v)
            for k in range(q_v + 1):
                v2[k] = -v2[k]
                v_out[k, 0, i] = v0[k]
                v_out[k, 1, i] = v1[k]
                v_out[k, 2, i] = v2[k]
            # bank = atan(V chi' / g0)
            for k in range(p_att + 1):
                t2[k] = (k + 1) * chi[k + 1] / g0
            _mul(spd, t2, u, p_att)
            _arctan(u, bank, w1, w2, p_att)
            _sin_cos(bank, sr, cr, p_att)
            # Rz(chi) Ry(gamma) Rx(bank)
            _mul(sg, sr, spsr, p_att)
            _mul(sg, cr, spcr, p_att)
            _mul(cc, cg, e00, p_att)
            _mul(sc, cg, e10, p_att)
            _mul(cg, sr, e21, p_att)
            _mul(cg, cr, e22, p_att)
            for k in range(p_att + 1):
                e20[k] = -sg[k]
                e01[k] = _mul_k(cc, spsr, k) - _mul_k(sc, cr, k)
                e02[k] = _mul_k(cc, spcr, k) + _mul_k(sc, sr, k)
                e11[k] = _mul_k(sc, spsr, k) + _mul_k(cc, cr, k)
                e12[k] = _mul_k(sc, spcr, k) - _mul_k(cc, sr, k)
            for k in range(p_att + 1):
                if mount_id:
                    c_out[k, i, 0, 0], c_out[k, i, 0, 1], c_out[k, i, 0, 2] = e00[k], e01[k], e02[k]
                    c_out[k, i, 1, 0], c_out[k, i, 1, 1], c_out[k, i, 1, 2] = e10[k], e11[k], e12[k]
                    c_out[k, i, 2, 0], c_out[k, i, 2, 1], c_out[k, i, 2, 2] = e20[k], e21[k], e22[k]
                else:
                    for bb in range(3):
                        m0, m1, m2 = mount[0, bb], mount[1, bb], mount[2, bb]
                        c_out[k, i, 0, bb] = e00[k] * m0 + e01[k] * m1 + e02[k] * m2
                        c_out[k, i, 1, bb] = e10[k] * m0 + e11[k] * m1 + e12[k] * m2
                        c_out[k, i, 2, bb] = e20[k] * m0 + e21[k] * m1 + e22[k] * m2
            # position: value from the dense output, derivatives by pos_{k+1} = [rate]_k / (k+1)
            _dense_position(ti, piece_a, seg_off, t_old, h, F, y_old, scale, p0)
            plat[0], plon[0], phgt[0] = p0[0], p0[1], p0[2]
            for k in range(q_pos):
                if wgs84:  # rate = [vN/(RM+h), vE/((RN+h) cos lat), -vD], coefficient k
                    _earth_k(plat, phgt, s, c, s2, w, sq, rn, rm, rnh, rmh, k, A_, E2_)
                    r0[k] = _div_k(v0[k], rmh, r0, k)
                    d1[k] = _mul_k(rnh, c, k)
                    r1[k] = _div_k(v1[k], d1, r1, k)
                    plat[k + 1] = r0[k] / (k + 1)
                    plon[k + 1] = r1[k] / (k + 1)
                else:
                    plat[k + 1] = v0[k] / (k + 1)
                    plon[k + 1] = v1[k] / (k + 1)
                phgt[k + 1] = -v2[k] / (k + 1)
            for k in range(q_pos + 1):
                pos_out[k, 0, i] = plat[k]
                pos_out[k, 1, i] = plon[k]
                pos_out[k, 2, i] = phgt[k]


@njit(cache=True, parallel=True, error_model="numpy")
def _rates_kernel(c_nb, pos, v_n, m, n, wgs84, g_flat, consts, w_out, f_out):
    """Body rate ``omega_ib_b`` (derivatives 0..m) and specific force ``f_b`` (0..n) per sample.

    Inputs are jets (Taylor coefficients): ``c_nb`` ``(>= max(m+1, n) + 1, N, 3, 3)``,
    ``pos`` ``(>= max(m, n) + 1, 3, N)``, ``v_n`` ``(>= max(m, n+1) + 1, 3, N)``. Outputs are
    derivatives: ``w_out`` ``(m+1, N, 3)``, ``f_out`` ``(n+1, N, 3)``. Equations:
    ``omega_ib_b = vee(C^T dC/dt) + C^T (omega_ie_n + omega_en_n)`` and
    ``f_b = C^T (dv_n/dt + (2 omega_ie_n + omega_en_n) x v_n - g_n)`` with ``omega_ie_n``,
    ``omega_en_n`` as :func:`.earth_jets.frame_rates` (T&W eq 3.87) and
    ``g_n = [0, 0, gamma(lat, h)]``, WGS-84 normal gravity as
    :func:`ins_sim.core.earth.normal_gravity` (TR8350.2 eq 4-1, 4-3) on jets; on the flat Earth
    (``wgs84`` false) the frame rates vanish and ``g = g_flat``. ``consts`` is
    :data:`_EARTH_CONSTS`.
    """
    _A, _E2, _RATE, _GAMMA_E, _K, _H1, _H2, _H3 = consts
    n_s = c_nb.shape[1]
    r = max(m, n)
    qv = max(m, n + 1)
    nb = (n_s + _BLOCK - 1) // _BLOCK
    fact = np.ones(r + 1)
    for k in range(1, r + 1):
        fact[k] = fact[k - 1] * k
    for b in prange(nb):
        L = r + 2
        lat, hgt = np.zeros(L), np.zeros(L)
        s, c, s2, w, sq = np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L)
        rn, rm, rnh, rmh = np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L)
        d2, g, hp, vs = np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L)
        en0, en1, en2 = np.zeros(L), np.zeros(L), np.zeros(L)
        wi0, wi1, wi2 = np.zeros(L), np.zeros(L), np.zeros(L)
        x0, x1, x2 = np.zeros(L), np.zeros(L), np.zeros(L)
        vv0, vv1, vv2 = np.zeros(L), np.zeros(L), np.zeros(L)
        fn0, fn1, fn2 = np.zeros(L), np.zeros(L), np.zeros(L)
        for i in range(b * _BLOCK, min(n_s, (b + 1) * _BLOCK)):
            for k in range(qv + 1):
                vv0[k], vv1[k], vv2[k] = v_n[k, 0, i], v_n[k, 1, i], v_n[k, 2, i]
            if wgs84:
                for k in range(r + 1):
                    lat[k] = pos[k, 0, i]
                    hgt[k] = pos[k, 2, i]
                for k in range(r + 1):
                    _earth_k(lat, hgt, s, c, s2, w, sq, rn, rm, rnh, rmh, k, _A, _E2)
                    # transport rate en = [vE/(RN+h), -vN/(RM+h), -vE tan(lat)/(RN+h)]
                    d2[k] = _mul_k(rnh, c, k)
                    vs[k] = _mul_k(vv1, s, k)
                    en0[k] = _div_k(vv1[k], rnh, en0, k)
                    en1[k] = _div_k(vv0[k], rmh, en1, k)
                    en2[k] = _div_k(vs[k], d2, en2, k)
                    # gamma = gamma_e (1 + k sin^2) / sqrt(w) * (1 - H1 h + H2 sin^2 h + H3 h^2)
                    g[k] = _div_k(_GAMMA_E * _K * s2[k] + (_GAMMA_E if k == 0 else 0.0), sq, g, k)
                    hp[k] = (
                        _H2 * _mul_k(s2, hgt, k) + _H3 * _mul_k(hgt, hgt, k) - _H1 * hgt[k] + (1.0 if k == 0 else 0.0)
                    )
                for k in range(r + 1):
                    # w_in = ie + en with ie = RATE [cos lat, 0, -sin lat]; x = 2 ie + en
                    wi0[k] = en0[k] + _RATE * c[k]
                    wi1[k] = -en1[k]
                    wi2[k] = -en2[k] - _RATE * s[k]
                    x0[k] = en0[k] + 2.0 * _RATE * c[k]
                    x1[k] = -en1[k]
                    x2[k] = -en2[k] - 2.0 * _RATE * s[k]
                for k in range(r, -1, -1):  # g *= hp in place: coefficient k uses g_0..g_k
                    g[k] = _mul_k(g, hp, k)
            else:
                wi0[:], wi1[:], wi2[:] = 0.0, 0.0, 0.0
                x0[:], x1[:], x2[:] = 0.0, 0.0, 0.0
                g[:] = 0.0
                g[0] = g_flat
            # omega_ib_b = vee(C^T C') + C^T w_in
            for k in range(m + 1):
                o0 = 0.0
                o1 = 0.0
                o2 = 0.0
                for j in range(k + 1):
                    d = k - j + 1  # C' coefficient k-j is d * C_{d}
                    for row in range(3):
                        cj0, cj1, cj2 = c_nb[j, i, row, 0], c_nb[j, i, row, 1], c_nb[j, i, row, 2]
                        cd0, cd1, cd2 = c_nb[d, i, row, 0] * d, c_nb[d, i, row, 1] * d, c_nb[d, i, row, 2] * d
                        o0 += 0.5 * (cj2 * cd1 - cj1 * cd2)
                        o1 += 0.5 * (cj0 * cd2 - cj2 * cd0)
                        o2 += 0.5 * (cj1 * cd0 - cj0 * cd1)
                        wl = wi0[k - j] if row == 0 else (wi1[k - j] if row == 1 else wi2[k - j])
                        o0 += cj0 * wl
                        o1 += cj1 * wl
                        o2 += cj2 * wl
                w_out[k, i, 0] = o0 * fact[k]
                w_out[k, i, 1] = o1 * fact[k]
                w_out[k, i, 2] = o2 * fact[k]
            # f_n = dv/dt + (2 ie + en) x v - g
            for k in range(n + 1):
                fn0[k] = (k + 1) * vv0[k + 1] + _mul_k(x1, vv2, k) - _mul_k(x2, vv1, k)
                fn1[k] = (k + 1) * vv1[k + 1] + _mul_k(x2, vv0, k) - _mul_k(x0, vv2, k)
                fn2[k] = (k + 1) * vv2[k + 1] + _mul_k(x0, vv1, k) - _mul_k(x1, vv0, k) - g[k]
            for k in range(n + 1):
                f0 = 0.0
                f1 = 0.0
                f2 = 0.0
                for j in range(k + 1):
                    a0, a1, a2 = fn0[k - j], fn1[k - j], fn2[k - j]
                    f0 += c_nb[j, i, 0, 0] * a0 + c_nb[j, i, 1, 0] * a1 + c_nb[j, i, 2, 0] * a2
                    f1 += c_nb[j, i, 0, 1] * a0 + c_nb[j, i, 1, 1] * a1 + c_nb[j, i, 2, 1] * a2
                    f2 += c_nb[j, i, 0, 2] * a0 + c_nb[j, i, 1, 2] * a1 + c_nb[j, i, 2, 2] * a2
                f_out[k, i, 0] = f0 * fact[k]
                f_out[k, i, 1] = f1 * fact[k]
                f_out[k, i, 2] = f2 * fact[k]


@njit(cache=True, error_model="numpy")
def _hermite_increments(h, omega, f, alpha, beta):
    """``int_{t_i}^{t_i+h_i} x dt = sum_k h_i^(k+1) (alpha_k x^(k)(t_i) + beta_k x^(k)(t_i+h_i))``
    for ``x = omega_ib_b, f_b`` from their derivatives ``(4, N+1, 3)`` on the grid (module
    docstring, step 4); smallest terms first."""
    n = len(h)
    dtheta = np.empty((n, 3))
    dv = np.empty((n, 3))
    for i in range(n):
        for a in range(3):
            acc_w = 0.0
            acc_f = 0.0
            for k in range(3, -1, -1):
                hk = h[i] ** (k + 1)
                acc_w += hk * (alpha[k] * omega[k, i, a] + beta[k] * omega[k, i + 1, a])
                acc_f += hk * (alpha[k] * f[k, i, a] + beta[k] * f[k, i + 1, a])
            dtheta[i, a] = acc_w
            dv[i, a] = acc_f
    return dtheta, dv


@njit(cache=True, parallel=True, error_model="numpy")
def _tone_phases(t, w, p, out):
    """``out[i, j] = (sin, cos)(w_j t_i + p_j)``: the tone phases at the base times, shared by
    every quadrature node of an interval (:func:`_body_kernel`)."""
    for i in prange(len(t)):
        for j in range(len(w)):
            a = w[j] * t[i] + p[j]
            out[i, j, 0] = np.sin(a)
            out[i, j, 1] = np.cos(a)


@njit(cache=True, error_model="numpy")
def _dot4(x, k, y, lo, hi):
    """``sum_{j=lo}^{hi-1} x[k, j] y[j]`` in four interleaved partial sums (independent chains)."""
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    j = lo
    while j + 4 <= hi:
        a0 += x[k, j] * y[j]
        a1 += x[k, j + 1] * y[j + 1]
        a2 += x[k, j + 2] * y[j + 2]
        a3 += x[k, j + 3] * y[j + 3]
        j += 4
    while j < hi:
        a0 += x[k, j] * y[j]
        j += 1
    return (a0 + a1) + (a2 + a3)


@njit(cache=True, error_model="numpy")
def _tone_sum(sc, ib, j_lo, j_hi, w, coef_t, cb_tab, sb_tab, m, tau, tau0, rs, rc, out, p):
    """Jet of ``sum_j a_j sin(w_j (t_base + tau) + p_j)`` (:func:`.profiles.tones` with
    ``split``): ``(sin, cos)(w t_base + p)`` from ``sc[ib]``, those of ``w tau`` from the
    table at the node's nominal offset ``tau0`` rotated by ``d = w (tau - tau0)`` (series
    to ``d^3``, error below ``d^4 / 24 < 1e-21`` for ``|d| < 1e-5``; directly beyond).
    ``coef_t[k, j] = +-a_j w_j^k / k!`` with the sign of ``d^k/dt^k sin``, which cycles sin,
    cos, -sin, -cos: even ``k`` take the sine, odd ``k`` the cosine. The phases go to the
    scratch ``rs, rc`` first, then each coefficient is one dot product (:func:`_dot4`)."""
    dt = tau - tau0
    for j in range(j_lo, j_hi):
        sa, ca = sc[ib, j, 0], sc[ib, j, 1]
        cb, sb = cb_tab[j, m], sb_tab[j, m]
        if dt != 0.0:
            d = w[j] * dt
            if abs(d) < 1e-5:
                d2 = d * d
                cd = 1.0 - 0.5 * d2
                sd = d - d * d2 / 6.0
                cb, sb = cb * cd - sb * sd, sb * cd + cb * sd
            else:
                cb, sb = np.cos(w[j] * tau), np.sin(w[j] * tau)
        rs[j] = sa * cb + ca * sb
        rc[j] = ca * cb - sa * sb
    for k in range(0, p + 1, 2):
        out[k] = _dot4(coef_t, k, rs, j_lo, j_hi)
    for k in range(1, p + 1, 2):
        out[k] = _dot4(coef_t, k, rc, j_lo, j_hi)


@njit(cache=True, parallel=True, error_model="numpy")
def _tone_taylor(sc, coef_t, cb_c, sb_c, groups, out):
    """Taylor coefficients about ``t_base[i] + c0`` of each tone group's sum
    ``sum_j a_j sin(w_j t + p_j)``: ``out[i, g, k] = sum_j coef_t[k, j] cyc_k`` with the phase
    ``(sin, cos)(w t_base + p)`` from ``sc[i]`` rotated by ``(cb_c, sb_c) = (cos, sin)(w c0)``
    (angle addition, :func:`.profiles.tones`); ``coef_t`` is the transpose of the signed
    ``coef`` of :func:`_tone_sum`. The quadrature nodes of interval ``i`` then evaluate a
    polynomial (:func:`_tone_poly`) instead of every tone."""
    n_d = out.shape[2]
    n_j = sc.shape[1]
    nb = (sc.shape[0] + _BLOCK - 1) // _BLOCK
    for b in prange(nb):
        rs = np.empty(n_j)
        rc = np.empty(n_j)
        for i in range(b * _BLOCK, min(sc.shape[0], (b + 1) * _BLOCK)):
            for j in range(n_j):
                sa, ca = sc[i, j, 0], sc[i, j, 1]
                rs[j] = sa * cb_c[j] + ca * sb_c[j]
                rc[j] = ca * cb_c[j] - sa * sb_c[j]
            for gi in range(groups.shape[0]):
                lo, hi = groups[gi, 0], groups[gi, 1]
                for k in range(0, n_d, 2):
                    out[i, gi, k] = _dot4(coef_t, k, rs, lo, hi)
                for k in range(1, n_d, 2):
                    out[i, gi, k] = _dot4(coef_t, k, rc, lo, hi)


@njit(cache=True, error_model="numpy")
def _tone_poly(poly, ib, gi, x, out, p):
    """Jet (order ``p``) at offset ``x`` of the polynomial ``sum_n poly[ib, gi, n] x^n``
    (:func:`_tone_taylor`): Horner's scheme carrying the normalised derivatives
    ``out[k] = P^(k)(x) / k!`` (in registers up to ``p = 2``)."""
    n_d = poly.shape[2]
    if p <= 2:
        b0 = 0.0
        b1 = 0.0
        b2 = 0.0
        for n in range(n_d - 1, -1, -1):
            b2 = b2 * x + b1
            b1 = b1 * x + b0
            b0 = b0 * x + poly[ib, gi, n]
        out[0] = b0
        if p >= 1:
            out[1] = b1
        if p >= 2:
            out[2] = b2
        return
    for k in range(p + 1):
        out[k] = 0.0
    for n in range(n_d - 1, -1, -1):
        for k in range(p, 0, -1):
            out[k] = out[k] * x + out[k - 1]
        out[0] = out[0] * x + poly[ib, gi, n]


@njit(cache=True, error_model="numpy")
def _envelope(t, start, end, ramp, table, up, dn, out, p):
    """``E = up - up * down`` (:func:`.profiles.envelope`) as a jet of order ``p``."""
    for k in range(p + 1):
        up[k] = 0.0
        dn[k] = 0.0
    _ramp_add(t, start, ramp, 1.0, 0, table, up, p)
    _ramp_add(t, end - ramp, ramp, 1.0, 0, table, dn, p)
    for k in range(p + 1):
        out[k] = up[k] - _mul_k(up, dn, k)


@njit(cache=True, error_model="numpy")
def _body_block(
    lo,
    hi,
    t,
    n_per,
    tau,
    tau0,
    sc,
    tone_w,
    tone_coef,
    cb_tab,
    sb_tab,
    poly,
    use_poly,
    c0,
    ops_i,
    ops_f,
    ops_m,
    ops_k,
    ops_k2,
    ramp_rows,
    off_i,
    off_f,
    off_axis,
    lever,
    has_lever,
    table,
    p_att,
    q_pos,
    q_v,
    has_offsets,
    wgs84,
    consts,
    c_in,
    pos_in,
    c_out,
    pos_out,
    v_out,
):
    """Samples ``lo..hi-1`` of :func:`_body_kernel` (serial; the wrapper runs blocks in parallel,
    module docstring)."""
    A_, E2_ = consts[0], consts[1]
    p = p_att
    Q = q_pos
    n_ops = ops_i.shape[0]
    n_off = off_i.shape[0]
    L = max(p, Q) + 2
    C = np.zeros((L, 3, 3))
    Cn = np.zeros((L, 3, 3))
    R = np.zeros((L, 3, 3))
    K = np.zeros((L, 3, 3))
    K2 = np.zeros((L, 3, 3))
    u = np.zeros((L, 3))
    db = np.zeros((L, 3))
    dn = np.zeros((L, 3))
    up, dnr, env, ts = np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L)
    rs, rc = np.empty(sc.shape[1]), np.empty(sc.shape[1])
    beta, s, c, omc = np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L)
    ph, su, cu = np.zeros(L), np.zeros(L), np.zeros(L)
    lat, lon, hgt = np.zeros(L), np.zeros(L), np.zeros(L)
    nlat, nlon, nhgt = np.zeros(L), np.zeros(L), np.zeros(L)
    es, ec, es2, ew, esq = np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L)
    rn, rm, rnh, rmh = np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L)
    den, o0, o1, dd0, dd1 = np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L), np.zeros(L)
    for g in range(lo, hi):
        tg = t[g]
        ib = g // n_per
        m = g - ib * n_per
        tau_g = tau[ib, m]
        tau0_g = tau0[m]
        for k in range(p + 1):
            for a in range(3):
                for bb in range(3):
                    C[k, a, bb] = c_in[k, g, a, bb]
        for r in range(n_ops):
            kind = ops_i[r, 0]
            if kind == 0:
                for k in range(p + 1):
                    for a in range(3):
                        for bb in range(3):
                            Cn[k, a, bb] = (
                                C[k, a, 0] * ops_m[r, 0, bb]
                                + C[k, a, 1] * ops_m[r, 1, bb]
                                + C[k, a, 2] * ops_m[r, 2, bb]
                            )
            else:
                if kind == 1:
                    for k in range(p + 1):
                        beta[k] = 0.0
                    for q in range(ops_i[r, 1], ops_i[r, 2]):
                        _ramp_add(
                            tg, ramp_rows[q, 0], ramp_rows[q, 1], ramp_rows[q, 2], int(ramp_rows[q, 3]), table, beta, p
                        )
                else:
                    _envelope(tg, ops_f[r, 0], ops_f[r, 1], ops_f[r, 2], table, up, dnr, env, p)
                if kind == 2:
                    if use_poly:
                        _tone_poly(poly, ib, ops_i[r, 3], tau_g - c0, ts, p)
                    else:
                        _tone_sum(
                            sc,
                            ib,
                            ops_i[r, 1],
                            ops_i[r, 2],
                            tone_w,
                            tone_coef,
                            cb_tab,
                            sb_tab,
                            m,
                            tau_g,
                            tau0_g,
                            rs,
                            rc,
                            ts,
                            p,
                        )
                    _mul(env, ts, beta, p)
                if kind <= 2:
                    _sin_cos(beta, s, c, p)
                    for k in range(p + 1):
                        for a in range(3):
                            for bb in range(3):
                                x = s[k] * ops_k[r, a, bb] - c[k] * ops_k2[r, a, bb]
                                if k == 0:
                                    x += (1.0 if a == bb else 0.0) + ops_k2[r, a, bb]
                                R[k, a, bb] = x
                else:  # coning
                    for k in range(p + 1):
                        beta[k] = env[k] * ops_f[r, 3]
                        ph[k] = 0.0
                    ph[0] = ops_f[r, 4] * tg
                    if p >= 1:
                        ph[1] = ops_f[r, 4]
                    _sin_cos(beta, s, c, p)
                    _sin_cos(ph, su, cu, p)
                    for k in range(p + 1):
                        omc[k] = (1.0 - c[k]) if k == 0 else -c[k]
                        for a in range(3):
                            u[k, a] = cu[k] * ops_m[r, a, 1] + su[k] * ops_m[r, a, 2]
                    for k in range(p + 1):
                        K[k, 0, 0], K[k, 0, 1], K[k, 0, 2] = 0.0, -u[k, 2], u[k, 1]
                        K[k, 1, 0], K[k, 1, 1], K[k, 1, 2] = u[k, 2], 0.0, -u[k, 0]
                        K[k, 2, 0], K[k, 2, 1], K[k, 2, 2] = -u[k, 1], u[k, 0], 0.0
                        for a in range(3):
                            for bb in range(3):
                                acc = u[0, a] * u[k, bb]
                                for j in range(1, k + 1):
                                    acc += u[j, a] * u[k - j, bb]
                                K2[k, a, bb] = acc - (1.0 if (k == 0 and a == bb) else 0.0)
                    for k in range(p + 1):
                        for a in range(3):
                            for bb in range(3):
                                x1 = s[0] * K[k, a, bb]
                                x2 = omc[0] * K2[k, a, bb]
                                for j in range(1, k + 1):
                                    x1 += s[j] * K[k - j, a, bb]
                                    x2 += omc[j] * K2[k - j, a, bb]
                                R[k, a, bb] = x1 + x2 + (1.0 if (k == 0 and a == bb) else 0.0)
                for k in range(p + 1):  # C <- C R (jet product)
                    for a in range(3):
                        for bb in range(3):
                            acc = 0.0
                            for j in range(k + 1):
                                acc += (
                                    C[j, a, 0] * R[k - j, 0, bb]
                                    + C[j, a, 1] * R[k - j, 1, bb]
                                    + C[j, a, 2] * R[k - j, 2, bb]
                                )
                            Cn[k, a, bb] = acc
            for k in range(p + 1):
                for a in range(3):
                    for bb in range(3):
                        C[k, a, bb] = Cn[k, a, bb]
        for k in range(p + 1):
            for a in range(3):
                for bb in range(3):
                    c_out[k, g, a, bb] = C[k, a, bb]
        if not has_offsets:
            continue
        # displacement d_n = C_nb0 d_b + C_nb l
        for k in range(Q + 1):
            for a in range(3):
                db[k, a] = 0.0
        for o in range(n_off):
            _envelope(tg, off_f[o, 0], off_f[o, 1], off_f[o, 2], table, up, dnr, env, Q)
            if use_poly:
                _tone_poly(poly, ib, off_i[o, 2], tau_g - c0, ts, Q)
            else:
                _tone_sum(
                    sc, ib, off_i[o, 0], off_i[o, 1], tone_w, tone_coef, cb_tab, sb_tab, m, tau_g, tau0_g, rs, rc, ts, Q
                )
            for k in range(Q + 1):
                x = _mul_k(env, ts, k)
                for a in range(3):
                    db[k, a] += x * off_axis[o, a]
        for k in range(Q + 1):
            for a in range(3):
                acc = 0.0
                for j in range(k + 1):
                    acc += (
                        c_in[j, g, a, 0] * db[k - j, 0]
                        + c_in[j, g, a, 1] * db[k - j, 1]
                        + c_in[j, g, a, 2] * db[k - j, 2]
                    )
                if has_lever:
                    acc += C[k, a, 0] * lever[0] + C[k, a, 1] * lever[1] + C[k, a, 2] * lever[2]
                dn[k, a] = acc
        for k in range(Q + 1):
            lat[k], lon[k], hgt[k] = pos_in[k, 0, g], pos_in[k, 1, g], pos_in[k, 2, g]
        if wgs84:  # lat + d_N/(R_M+h), lon + d_E/((R_N+h) cos lat), h - d_D at the base point
            for k in range(Q + 1):
                _earth_k(lat, hgt, es, ec, es2, ew, esq, rn, rm, rnh, rmh, k, A_, E2_)
                den[k] = _mul_k(rnh, ec, k)
                o0[k] = _div_k(dn[k, 0], rmh, o0, k)
                o1[k] = _div_k(dn[k, 1], den, o1, k)
                nlat[k] = lat[k] + o0[k]
                nlon[k] = lon[k] + o1[k]
                nhgt[k] = hgt[k] - dn[k, 2]
            # v = [(R_M+h) lat', (R_N+h) cos lat lon', -h'] at the displaced point
            for k in range(q_v + 1):
                dd0[k] = (k + 1) * nlat[k + 1]
                dd1[k] = (k + 1) * nlon[k + 1]
            for k in range(q_v + 1):
                _earth_k(nlat, nhgt, es, ec, es2, ew, esq, rn, rm, rnh, rmh, k, A_, E2_)
                den[k] = _mul_k(rnh, ec, k)
            for k in range(q_v + 1):
                v_out[k, 0, g] = _mul_k(rmh, dd0, k)
                v_out[k, 1, g] = _mul_k(den, dd1, k)
                v_out[k, 2, g] = -(k + 1) * nhgt[k + 1]
        else:
            for k in range(Q + 1):
                nlat[k] = lat[k] + dn[k, 0]
                nlon[k] = lon[k] + dn[k, 1]
                nhgt[k] = hgt[k] + dn[k, 2]
            for k in range(q_v + 1):
                v_out[k, 0, g] = (k + 1) * nlat[k + 1]
                v_out[k, 1, g] = (k + 1) * nlon[k + 1]
                v_out[k, 2, g] = (k + 1) * nhgt[k + 1]
        for k in range(Q + 1):
            pos_out[k, 0, g] = nlat[k]
            pos_out[k, 1, g] = nlon[k]
            pos_out[k, 2, g] = nhgt[k]


@njit(cache=True, parallel=True, error_model="numpy")
def _body_kernel(
    t,
    n_per,
    tau,
    tau0,
    sc,
    tone_w,
    tone_coef,
    cb_tab,
    sb_tab,
    poly,
    use_poly,
    c0,
    ops_i,
    ops_f,
    ops_m,
    ops_k,
    ops_k2,
    ramp_rows,
    off_i,
    off_f,
    off_axis,
    lever,
    has_lever,
    table,
    p_att,
    q_pos,
    q_v,
    has_offsets,
    wgs84,
    consts,
    c_in,
    pos_in,
    c_out,
    pos_out,
    v_out,
):
    """Body rotations and sensor offsets per sample: the point-wise twin of
    ``Trajectory._rotate`` and ``Trajectory._offset_point`` (module docstring of
    :mod:`.trajectory`, steps 1-2).

    Point ``g`` is at ``t[g] = t_base[g // n_per] + tau[g // n_per, g % n_per]``; tone phases
    come from ``sc`` (:func:`_tone_phases` at ``t_base``) by angle addition
    (:func:`_tone_sum`), or with ``use_poly`` from the Taylor polynomials ``poly`` of each
    tone group about ``t_base + c0`` (:func:`_tone_taylor`, :func:`_tone_poly`; group index
    ``ops_i[r, 3]``, ``off_i[o, 2]``); everything else is evaluated at ``t[g]``.

    The chain ``C_nb = C_nb0 R_1 R_2 ...`` (order ``p_att``) applies ``ops`` in order:
    kind 0 a constant matrix ``ops_m`` (inactive terms folded), kind 1 a rotation by a sum of
    ramps (rows ``ramp_rows[lo:hi]``: ``t0, duration, delta, n_int``) about the axis with
    ``K = ops_k``, ``K^2 = ops_k2``: ``R = I + sin(beta) K + (1 - cos(beta)) K^2``; kind 2 the
    same with ``beta = E(t) sum tones[lo:hi]``; kind 3 classical coning
    ``R = I + sin(alpha) [u x] + (1 - cos(alpha)) (u u^T - I)``,
    ``u = cos(w t) e2 + sin(w t) e3`` with ``(e1, e2, e3) = ops_m``. ``ops_f`` rows are
    ``start, end, ramp_s, half_angle, w``.

    With ``has_offsets``: the displacement ``d_n = C_nb0 sum_o axis_o E_o(t) tones_o + C_nb l``
    (order ``q_pos``), the displaced position (:func:`.earth_jets.offset_position`, order
    ``q_pos``) and its velocity (:func:`.earth_jets.velocity_from_position`, order ``q_v``).
    """
    n_s = len(t)
    nb = (n_s + _BLOCK - 1) // _BLOCK
    for b in prange(nb):
        _body_block(
            b * _BLOCK,
            min(n_s, (b + 1) * _BLOCK),
            t,
            n_per,
            tau,
            tau0,
            sc,
            tone_w,
            tone_coef,
            cb_tab,
            sb_tab,
            poly,
            use_poly,
            c0,
            ops_i,
            ops_f,
            ops_m,
            ops_k,
            ops_k2,
            ramp_rows,
            off_i,
            off_f,
            off_axis,
            lever,
            has_lever,
            table,
            p_att,
            q_pos,
            q_v,
            has_offsets,
            wgs84,
            consts,
            c_in,
            pos_in,
            c_out,
            pos_out,
            v_out,
        )
