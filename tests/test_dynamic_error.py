"""The analytic dynamic-error models (paper eq 35, 45; docs/physics.md §3.3–3.5).

Motion is closed form: each gyro axis a sum of sinusoids, so every derivative, every
increment and every long-run average is known exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

from ins_sim.sensors import dynamic_error as de


class Sines:
    """omega_a(t) = sum_k A_ak sin(w_ak t + p_ak) for a in (i, o, s)."""

    def __init__(self, amp, freq_hz, phase):
        self.A = np.asarray(amp, float)
        self.w = 2 * np.pi * np.asarray(freq_hz, float)
        self.p = np.asarray(phase, float)

    def deriv(self, t, n):
        """n-th derivative of omega, (len(t), 3)."""
        arg = self.w[None] * np.asarray(t, float)[:, None, None] + self.p[None]
        return np.sum(self.A[None] * self.w[None] ** n * np.sin(arg + n * np.pi / 2), axis=2)


def generic_motion(seed=0, n_sines=3):
    r = np.random.default_rng(seed)
    return Sines(
        r.uniform(0.5, 2.0, (3, n_sines)), r.uniform(2.0, 30.0, (3, n_sines)), r.uniform(0, 2 * np.pi, (3, n_sines))
    )


def ws(m, t):
    return m.deriv(t, 1), m.deriv(t, 2), m.deriv(t, 3)


def normalised_singular_values(X):
    Xn = X / np.linalg.norm(X, axis=0)
    s = np.linalg.svd(Xn, compute_uv=False)
    return s / s[0]


def test_regressors_match_their_defining_formulas():
    m = generic_motion(1)
    t = np.linspace(0, 2, 801)
    w1, w2, w3 = ws(m, t)
    i, o, s = 0, 1, 2
    rigid = np.stack([w2[:, i], w2[:, o], w2[:, s]], 1)
    printed = np.stack(
        [
            w2[:, i],
            w1[:, s] * w2[:, o],
            w1[:, o] * w2[:, s],
            w2[:, o] * w2[:, s],
            w1[:, o] * w2[:, s],
            w1[:, s] * w2[:, o],
        ],
        1,
    )
    corrected = np.stack(
        [
            w2[:, i],
            w1[:, s] * w2[:, o],
            w1[:, o] * w2[:, s],
            w2[:, o] * w2[:, s],
            w1[:, o] * w3[:, s],
            w1[:, s] * w3[:, o],
        ],
        1,
    )
    for kind, ref in (("rigid", rigid), ("flexible_printed", printed), ("flexible_corrected", corrected)):
        got = de.regressors(kind, w1, w2, w3)
        np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-13 * np.abs(ref).max())


def test_printed_rank_4_and_least_squares_recovers_the_identifiable_sums():
    m = generic_motion(2)
    t = np.arange(0, 4, 1 / 200)
    w1, w2, w3 = ws(m, t)
    X = de.regressors("flexible_printed", w1, w2, w3)
    sv = normalised_singular_values(X)
    assert sv[3] > 1e-3 and sv[4] < 1e-12, sv
    K = np.array([-1.7e-7, 3e-9, -2e-9, 5e-10, 7e-9, -4e-9])
    y = X @ K
    Xid = de.identifiable_regressors("flexible_printed", w1, w2, w3)
    K_hat = np.linalg.lstsq(Xid, y, rcond=None)[0]
    expect = np.array([K[0], K[1] + K[5], K[2] + K[4], K[3]])
    np.testing.assert_allclose(K_hat, expect, rtol=1e-9)
    np.testing.assert_allclose(de.to_identifiable("flexible_printed", K), expect, rtol=1e-15)
    # Same from the integrated form (what an estimator on increments uses).
    dt = t[1] - t[0]
    yi = de.increment_error("flexible_printed", K, w1, w2, w3, dt)
    K_hat_i = np.linalg.lstsq(de.identifiable_increment_regressors("flexible_printed", w1, w2, w3, dt), yi, rcond=None)[
        0
    ]
    np.testing.assert_allclose(K_hat_i, expect, rtol=1e-9)


def test_corrected_regressors_full_rank_and_tied_set_recovered():
    m = generic_motion(3)
    t = np.arange(0, 4, 1 / 200)
    w1, w2, w3 = ws(m, t)
    X = de.regressors("flexible_corrected", w1, w2, w3)
    assert normalised_singular_values(X)[-1] > 1e-3
    Xid = de.identifiable_regressors("flexible_corrected", w1, w2, w3)
    assert normalised_singular_values(Xid)[-1] > 1e-3
    # Coefficients scaled so that every term contributes alike (identifiability, not magnitude).
    K_id = np.array([1.0, 0.3, -0.2, 0.5]) / np.linalg.norm(Xid, axis=0)
    K = de.from_identifiable("flexible_corrected", K_id)
    K_hat = np.linalg.lstsq(Xid, X @ K, rcond=None)[0]
    np.testing.assert_allclose(K_hat, K_id, rtol=1e-9)
    K_phys = de.flexible_coefficients(2 * np.pi * 440, 6e-9, 3e-9, 0.02, 2 * np.pi * 1500)
    np.testing.assert_array_equal(
        de.from_identifiable("flexible_corrected", de.to_identifiable("flexible_corrected", K_phys)), K_phys
    )


def test_identifiable_maps():
    K = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    back = de.from_identifiable("flexible_printed", de.to_identifiable("flexible_printed", K))
    m = generic_motion(4)
    t = np.linspace(0, 1, 300)
    w1, w2, w3 = ws(m, t)
    np.testing.assert_allclose(
        de.rate_error("flexible_printed", back, w1, w2, w3),
        de.rate_error("flexible_printed", K, w1, w2, w3),
        rtol=1e-12,
    )
    with pytest.raises(ValueError, match="ties"):
        de.to_identifiable("flexible_corrected", K)
    with pytest.raises(ValueError, match="kind"):
        de.to_identifiable("flexible", K)
    Kr = np.array([1.0, -2.0, 3.0])
    np.testing.assert_array_equal(de.from_identifiable("rigid", de.to_identifiable("rigid", Kr)), Kr)


@pytest.mark.parametrize("kind", ["rigid", "flexible_printed", "flexible_corrected"])
def test_increment_equals_integral_of_rate(kind):
    """Interval integrals vs adaptive-free dense Gauss-Legendre quadrature of the rate."""
    m = generic_motion(5)
    dt = 1 / 2000  # products of derivatives reach 60 Hz: (w h)^4 / 720 ~ 2e-6
    t = np.arange(0, 0.1 + dt / 2, dt)
    K = np.array([-1.7e-7, 2e-9, -3e-9]) if kind == "rigid" else np.array([-1.7e-7, 3e-9, -2e-9, 5e-10, 7e-9, -4e-9])
    inc = de.increment_error(kind, K, *ws(m, t), dt)
    x, wq = np.polynomial.legendre.leggauss(40)
    ref = np.empty(len(t) - 1)
    for k in range(len(t) - 1):
        tq = t[k] + (x + 1) * dt / 2
        ref[k] = np.sum(wq * de.rate_error(kind, K, *ws(m, tq))) * dt / 2
    # Rigid: exact. Printed/corrected: Hermite on A and R4, O(h^5) per interval.
    tol = 1e-12 if kind == "rigid" else 1e-5
    np.testing.assert_allclose(inc, ref, rtol=0, atol=tol * np.abs(ref).max())


def test_rigid_and_corrected_integrated_error_is_bounded_and_exact():
    """Cumulative error == K . (potential(t) - potential(0)) from the closed form: no growth."""
    m = Sines([[0.5, 0.2], [0.7, 0.1], [0.6, 0.3]], [[20, 7], [20, 11], [20, 3]], [[0, 1], [0, 2], [0, 0.5]])
    dt = 1 / 200
    t = np.arange(0, 600 + dt / 2, dt)  # 10 min of vibration
    w1, w2, w3 = ws(m, t)
    Kr = de.rigid_coefficients(2 * np.pi * 400, 1e-4, -2e-4)
    cum = np.concatenate([[0.0], np.cumsum(de.increment_error("rigid", Kr, w1, w2, w3, dt))])
    closed = (w1 - w1[0]) @ Kr
    np.testing.assert_allclose(cum, closed, rtol=0, atol=1e-10 * np.abs(closed).max())
    Kc = de.flexible_coefficients(2 * np.pi * 400, 6e-9, 3e-9, 0.02, 2 * np.pi * 1500)
    cumc = np.concatenate([[0.0], np.cumsum(de.increment_error("flexible_corrected", Kc, w1, w2, w3, dt))])
    P = np.stack([w1[:, 0], w1[:, 1] * w1[:, 2], w1[:, 1] * w2[:, 2], w1[:, 2] * w2[:, 1]], 1)
    closedc = (P - P[0]) @ de.to_identifiable("flexible_corrected", Kc)
    np.testing.assert_allclose(cumc, closedc, rtol=0, atol=1e-10 * np.abs(closedc).max())
    tenth = len(t) // 10
    for c in (cum, cumc):
        assert np.abs(c[-tenth:]).max() <= 1.0001 * np.abs(c[:tenth]).max() + 1e-300


@pytest.mark.parametrize("phase", [0.0, 0.7])
def test_printed_model_drifts_as_predicted(phase):
    """omega_o = A sin(wt), omega_s = B sin(wt + phase): the printed model's non-derivative
    terms average to K4 A B w^4 cos(phase)/2 + c_A A B w^3 sin(phase), c_A = (K2+K6-K3-K5)/2;
    the corrected model (same physical parameters) returns to zero at whole periods."""
    A, B, f = 0.4, 0.3, 15.0
    w = 2 * np.pi * f
    m = Sines([[0.0], [A], [B]], [[9.0], [f], [f]], [[0.3], [0.0], [phase]])
    dt = 1 / 200
    n_per = 40  # 200 Hz / 15 Hz * 3 -> 40 samples = 3 periods
    t = np.arange(0, 300 * n_per + 1) * dt
    w1, w2, w3 = ws(m, t)
    K = de.flexible_coefficients(2 * np.pi * 400, 8e-9, 2e-9, 0.05, 2 * np.pi * 800)
    cum = np.cumsum(de.increment_error("flexible_printed", K, w1, w2, w3, dt))
    c_A = 0.5 * (K[1] + K[5] - K[2] - K[4])
    rate = K[3] * A * B * w**4 * np.cos(phase) / 2 + c_A * A * B * w**3 * np.sin(phase)
    T = t[-1]
    # At whole periods the derivative terms vanish; trapezoid + end correction is exact there.
    assert rate != 0
    np.testing.assert_allclose(cum[-1], rate * T, rtol=1e-9)
    np.testing.assert_allclose(cum[n_per - 1 :: n_per], rate * t[n_per::n_per], rtol=1e-9)
    cumc = np.cumsum(de.increment_error("flexible_corrected", K, w1, w2, w3, dt))
    assert np.abs(cumc[n_per - 1 :: n_per]).max() < 1e-9 * abs(rate * T)


def _flex_part_numeric(m, t, c_o, c_s, tau_o, tau_s, h=1e-4):
    """d/dt of (theta_s w1_o - theta_o w1_s) by a 5-point stencil, theta from eq (40)-(41)
    with the lag sign: theta = -c (w1 - tau w2)."""

    def q(tt):
        w1, w2 = m.deriv(tt, 1), m.deriv(tt, 2)
        th_o = -c_o * (w1[:, 1] - tau_o * w2[:, 1])
        th_s = -c_s * (w1[:, 2] - tau_s * w2[:, 2])
        return th_s * w1[:, 1] - th_o * w1[:, 2]

    return (q(t - 2 * h) - 8 * q(t - h) + 8 * q(t + h) - q(t + 2 * h)) / (12 * h)


@pytest.mark.parametrize(
    "c_o, c_s, xi1, f1",
    [(6e-9, 2e-9, 0.05, 700.0), (5e-9, 5e-9, 0.05, 700.0), (6e-9, 4e-9, (0.05, 0.02), (650.0, 800.0))],
)
def test_corrected_matches_numerical_derivative_printed_does_not(c_o, c_s, xi1, f1):
    m = generic_motion(6, n_sines=2)
    t = np.linspace(0.1, 1.1, 500)
    omega_nat = 2 * np.pi * 440
    omega_bend = 2 * np.pi * np.asarray(f1)
    tau_o, tau_s = np.broadcast_to(2 * np.asarray(xi1) / omega_bend, (2,))
    K = de.flexible_coefficients(
        omega_nat, c_o, c_s, xi1, tuple(np.atleast_1d(omega_bend)) if np.ndim(f1) else omega_bend
    )
    a = de.DITHER_SIGN / omega_nat**2
    ref = a * _flex_part_numeric(m, t, c_o, c_s, tau_o, tau_s)
    w1, w2, w3 = ws(m, t)
    corrected = de.rate_error("flexible_corrected", K, w1, w2, w3) - K[0] * w2[:, 0]
    printed = de.rate_error("flexible_printed", K, w1, w2, w3) - K[0] * w2[:, 0]
    scale = np.abs(ref).max()
    assert np.abs(corrected - ref).max() < 1e-6 * scale
    err_printed = np.abs(printed - ref).max() / scale
    if c_o == c_s and np.ndim(f1) == 0:
        assert err_printed > 0.5  # "100% wrong" with symmetric bending
    else:
        assert err_printed > 1e-3


def test_rigid_coefficients_match_tilted_axis_projection():
    """dw = d/dt [a d . omega_dot], d = dither axis (cos, theta_s, -theta_o) per eq (33)."""
    omega_nat, th_o, th_s = 2 * np.pi * 380, 2e-4, -1e-4
    K = de.rigid_coefficients(omega_nat, th_o, th_s)
    a = -1 / omega_nat**2
    c = np.cos(th_o) * np.cos(th_s)
    np.testing.assert_allclose(K, a * c * np.array([1.0, th_s, -th_o]), rtol=1e-15)
    m = generic_motion(7)
    t = np.linspace(0, 1, 200)
    h = 1e-4
    d = c * np.array([1.0, th_s, -th_o])

    def p(tt):
        return m.deriv(tt, 1) @ d

    num = a * (p(t - 2 * h) - 8 * p(t - h) + 8 * p(t + h) - p(t + 2 * h)) / (12 * h)
    np.testing.assert_allclose(de.rate_error("rigid", K, *ws(m, t)), num, rtol=0, atol=1e-8 * np.abs(num).max())
    assert K[0] < 0  # the block lags the case: the output under-reads a jerk (docs/physics.md §2.4)
    with pytest.raises(ValueError, match="natural_frequency_rad_per_s"):
        de.rigid_coefficients(0.0, 0, 0)


def test_increment_error_is_chunking_invariant():
    m = generic_motion(8)
    dt = 1 / 200
    t = np.arange(0, 401) * dt
    w1, w2, w3 = ws(m, t)
    K = np.array([-1.7e-7, 3e-9, -2e-9, 5e-10, 7e-9, -4e-9])
    full = de.increment_error("flexible_printed", K, w1, w2, w3, dt)
    parts = [
        de.increment_error("flexible_printed", K, w1[a : b + 1], w2[a : b + 1], w3[a : b + 1], dt)
        for a, b in ((0, 3), (3, 250), (250, 400))
    ]
    np.testing.assert_array_equal(np.concatenate(parts), full)
