"""Tests of the strapdown integrator against closed forms (coning, uniform motion, static Earth)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ins_sim.core.earth import WGS84, FlatEarth, lla_to_ned
from ins_sim.core.nav_state import NavState
from ins_sim.core.rotations import attitude_error_n, euler_to_dcm, rotvec_to_dcm
from ins_sim.strapdown.mechanization import CONING_SAMPLES, Strapdown, increment_coefficients, integrate

LLA0 = np.array([np.radians(45.0), np.radians(10.0), 100.0])
C0 = euler_to_dcm(np.array([0.1, -0.2, 0.7]))


# --- coefficient tables -------------------------------------------------------------------


def test_coning_coefficients_are_the_published_sets():
    """Coning terms sum_{i<j} (B_ij - B_ji)/2 d_i x d_j: 2/3 and (9/20, 27/40) (docs/physics.md §8.1)."""
    assert increment_coefficients("none").B.tolist() == [[0.5]]
    b2 = increment_coefficients("two-sample").B
    assert 0.5 * (b2[0, 1] - b2[1, 0]) == pytest.approx(2 / 3, abs=1e-15)
    b3 = increment_coefficients("three-sample").B
    k = 0.5 * (b3 - b3.T)
    assert k[0, 2] == pytest.approx(9 / 20, abs=1e-15)
    assert k[0, 1] == pytest.approx(27 / 40, abs=1e-15)
    assert k[1, 2] == pytest.approx(27 / 40, abs=1e-15)
    # the symmetric part is the rotation correction (1/2) alpha x nu
    for c in ("none", "two-sample", "three-sample"):
        b = increment_coefficients(c).B
        np.testing.assert_allclose(0.5 * (b + b.T), 0.5, atol=1e-15)


@pytest.mark.parametrize("coning", list(CONING_SAMPLES))
def test_velocity_and_position_integrals_exact_for_polynomial_rates(coning):
    """B (for linear rates), P and w against Gauss-Legendre quadrature of polynomial omega, f."""
    c = increment_coefficients(coning)
    n, dt = c.n, 0.01
    T = n * dt
    rng = np.random.default_rng(3)
    deg = n - 1
    a = rng.normal(size=(deg + 1, 3))  # omega(t) = sum a_k t^k
    b = rng.normal(size=(deg + 1, 3))  # f(t)
    x, wq = np.polynomial.legendre.leggauss(12)

    def integral(fun, t0, t1):
        tq = 0.5 * (t1 - t0) * x + 0.5 * (t1 + t0)
        return 0.5 * (t1 - t0) * np.einsum("q,q...->...", wq, fun(tq))

    poly = lambda coef, t: sum(np.multiply.outer(t**k, coef[k]) for k in range(len(coef)))  # noqa: E731
    ipoly = lambda coef, t: sum(np.multiply.outer(t ** (k + 1) / (k + 1), coef[k]) for k in range(len(coef)))  # noqa: E731
    d = np.array([integral(lambda t: poly(a, t), i * dt, (i + 1) * dt) for i in range(n)])
    u = np.array([integral(lambda t: poly(b, t), i * dt, (i + 1) * dt) for i in range(n)])
    crosses = np.cross(d[:, None, :], u[None, :, :])
    # position: int_0^T (T - t) alpha(t) x f(t) dt and int_0^T nu(t) dt
    want_p = integral(lambda t: (T - t)[:, None] * np.cross(ipoly(a, t), poly(b, t)), 0.0, T)
    np.testing.assert_allclose(T * np.einsum("ij,ijk->k", c.P, crosses), want_p, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(T * (c.w @ u), integral(lambda t: ipoly(b, t), 0.0, T), rtol=1e-12)
    # velocity: int alpha x f dt, exact for omega and f linear (all structures)
    a1, b1 = a[:2] if n > 1 else a, b[:2] if n > 1 else b
    d1 = np.array([integral(lambda t: poly(a1, t), i * dt, (i + 1) * dt) for i in range(n)])
    u1 = np.array([integral(lambda t: poly(b1, t), i * dt, (i + 1) * dt) for i in range(n)])
    want_v = integral(lambda t: np.cross(ipoly(a1, t), poly(b1, t)), 0.0, T)
    got_v = np.einsum("ij,ijk->k", c.B, np.cross(d1[:, None, :], u1[None, :, :]))
    np.testing.assert_allclose(got_v, want_v, rtol=1e-12, atol=1e-18)


# --- classical coning -----------------------------------------------------------------------


def _coning_truth(alpha: float, omega: float, dt: float, n: int):
    """Attitude ``C_nb = exp([phi x])``, ``phi = alpha (0, cos Wt, sin Wt)``, and exact increments.

    Body rate ``omega_b = (-2 W sin^2(alpha/2), -W sin(alpha) sin Wt, W sin(alpha) cos Wt)``
    (checked below by differentiating the attitude), integrated in closed form.
    """
    t = np.arange(n + 1) * dt
    C = rotvec_to_dcm(alpha * np.stack([0 * t, np.cos(omega * t), np.sin(omega * t)], axis=-1))
    s = np.sin(alpha)
    dtheta = np.stack(
        [
            np.full(n, -2.0 * omega * np.sin(alpha / 2) ** 2 * dt),
            s * (np.cos(omega * t[1:]) - np.cos(omega * t[:-1])),
            s * (np.sin(omega * t[1:]) - np.sin(omega * t[:-1])),
        ],
        axis=-1,
    )
    return t, C, dtheta


def test_coning_body_rate_matches_attitude_derivative():
    alpha, omega, t, h = 0.3, 2.0, 0.7, 1e-5
    Cm, Cp = (rotvec_to_dcm(alpha * np.array([0.0, np.cos(omega * x), np.sin(omega * x)])) for x in (t - h, t + h))
    Ct = rotvec_to_dcm(alpha * np.array([0.0, np.cos(omega * t), np.sin(omega * t)]))
    W = Ct.T @ (Cp - Cm) / (2 * h)
    w_fd = np.array([W[2, 1], W[0, 2], W[1, 0]])
    s = np.sin(alpha)
    w = np.array([-2 * omega * np.sin(alpha / 2) ** 2, -omega * s * np.sin(omega * t), omega * s * np.cos(omega * t)])
    np.testing.assert_allclose(w_fd, w, atol=1e-9)


_RESIDUAL = {
    "none": lambda lam: lam**2 / 12,
    "two-sample": lambda lam: lam**4 / 960,
    "three-sample": lambda lam: lam**6 / 204120,
}
# (coning, half-angle rad, cone frequency Hz, lambda = Omega T with T the update interval).
# The formulas are leading order in the cone angle; the three-sample lambda^6 term is so small
# that the O(alpha^4) terms of the exact rotation-vector equation would mask it at large
# alpha, hence its small angles.
_CONING_CASES = [
    ("none", 0.05, 10.0, 0.1),
    ("none", 0.02, 5.0, 0.05),
    ("none", 0.1, 20.0, 0.2),
    ("two-sample", 0.05, 10.0, 0.2),
    ("two-sample", 0.02, 5.0, 0.1),
    ("two-sample", 0.1, 20.0, 0.4),
    ("three-sample", 0.01, 20.0, 0.5),
    ("three-sample", 0.003, 20.0, 0.3),
    ("three-sample", 0.01, 5.0, 0.8),
]


@pytest.mark.parametrize("coning, alpha, freq_hz, lam", _CONING_CASES)
def test_coning_residual_drift_matches_analytic_formula(coning, alpha, freq_hz, lam):
    omega = 2 * np.pi * freq_hz
    k = CONING_SAMPLES[coning]
    dt = lam / (k * omega)
    n = round(200 * 2 * np.pi / (omega * dt))  # 200 cone cycles
    n -= n % k
    _, C, dtheta = _coning_truth(alpha, omega, dt, n)
    sol = integrate(
        NavState(0.0, np.zeros(3), np.zeros(3), C[0]), dtheta, np.zeros_like(dtheta), dt, FlatEarth(0.0), coning
    )
    err = attitude_error_n(sol.C_nb, C[::k])  # n-frame error; the cone axis is n-frame x
    drift = np.polyfit(sol.t, err[:, 0], 1)[0]
    expected = omega * np.sin(alpha) ** 2 * _RESIDUAL[coning](lam)
    assert drift == pytest.approx(expected, rel=0.05)
    # no drift off the cone axis
    assert abs(np.polyfit(sol.t, err[:, 1], 1)[0]) < 0.05 * expected
    assert abs(np.polyfit(sol.t, err[:, 2], 1)[0]) < 0.05 * expected


# --- backends, chunking ---------------------------------------------------------------------


def _random_motion(n: int, dt: float, seed: int):
    """Random-ish increments around a static attitude: rates ~0.3 rad/s, forces ~ g."""
    rng = np.random.default_rng(seed)
    w = 0.3 * np.cumsum(rng.normal(size=(n, 3)), axis=0) / np.sqrt(n) + 0.05 * rng.normal(size=(n, 3))
    f = np.array([0.5, -0.3, -9.8]) + 2.0 * rng.normal(size=(n, 3))
    return w * dt, f * dt


@pytest.mark.parametrize("coning", list(CONING_SAMPLES))
@pytest.mark.parametrize("earth", [WGS84, FlatEarth()], ids=["wgs84", "flat"])
def test_python_and_numba_paths_agree_to_round_off(coning, earth):
    dt = 0.005
    dtheta, dv = _random_motion(1998, dt, seed=7)
    pos0 = LLA0 if earth is WGS84 else np.array([10.0, -20.0, -300.0])
    s0 = NavState(2.5, pos0, np.array([120.0, -30.0, 2.0]), C0)
    a = integrate(s0, dtheta, dv, dt, earth, coning, backend="numba")
    b = integrate(s0, dtheta, dv, dt, earth, coning, backend="python")
    np.testing.assert_array_equal(a.t, b.t)
    ned_a = lla_to_ned(a.pos, pos0) if earth is WGS84 else a.pos
    ned_b = lla_to_ned(b.pos, pos0) if earth is WGS84 else b.pos
    scale_p = np.max(np.abs(ned_b - pos0 * (earth is not WGS84)))
    assert np.max(np.abs(ned_a - ned_b)) <= 1e-12 * scale_p
    assert np.max(np.abs(a.v_n - b.v_n)) <= 1e-12 * np.max(np.abs(b.v_n))
    assert np.max(np.abs(a.C_nb - b.C_nb)) <= 1e-12


@pytest.mark.parametrize("coning", list(CONING_SAMPLES))
@pytest.mark.parametrize("backend", ["numba", "python"])
def test_chunked_run_equals_one_shot(coning, backend):
    dt = 0.01
    dtheta, dv = _random_motion(601 if backend == "numba" else 121, dt, seed=11)
    s0 = NavState(0.0, LLA0, np.array([50.0, 5.0, -1.0]), C0)
    whole = Strapdown(s0, dt, WGS84, coning, backend).run(dtheta, dv)
    sd = Strapdown(s0, dt, WGS84, coning, backend)
    rng = np.random.default_rng(5)
    cuts = np.unique(np.concatenate([[0, 1, 2], rng.integers(0, len(dtheta), 12), [len(dtheta)]]))
    parts = [sd.run(dtheta[i:j], dv[i:j]) for i, j in itertools.pairwise(cuts)]
    assert sd.n_pending == len(dtheta) % CONING_SAMPLES[coning]
    for name in ("t", "pos", "v_n", "C_nb"):
        np.testing.assert_array_equal(np.concatenate([getattr(p, name) for p in parts]), getattr(whole, name))
    st = sd.state
    assert st.t == whole.t[-1]
    np.testing.assert_array_equal(st.pos, whole.pos[-1])
    np.testing.assert_array_equal(st.v_n, whole.v_n[-1])


def test_copy_continues_identically_and_independently():
    """A copy taken at an update epoch continues exactly as the original, correcting the copy
    leaves the original untouched, and a copy with a pending sample carries it."""
    dt = 0.01
    dtheta, dv = _random_motion(201, dt, seed=3)
    sd = Strapdown(NavState(0.0, LLA0, np.array([50.0, 5.0, -1.0]), C0), dt, WGS84, "two-sample")
    sd.run(dtheta[:100], dv[:100])
    before = sd.state
    other = sd.copy()
    other.correct(np.full(3, 1e-3), np.ones(3), before.pos + 1e-6)
    np.testing.assert_array_equal(sd.state.C_nb, before.C_nb)
    np.testing.assert_array_equal(sd.state.v_n, before.v_n)
    sd.run(dtheta[100:101], dv[100:101])
    assert sd.n_pending == 1
    twin = sd.copy()
    a, b = sd.run(dtheta[101:], dv[101:]), twin.run(dtheta[101:], dv[101:])
    for name in ("t", "pos", "v_n", "C_nb"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


# --- closed-form motions --------------------------------------------------------------------


@pytest.mark.parametrize("coning", list(CONING_SAMPLES))
def test_flat_earth_uniform_acceleration_is_exact(coning):
    """Constant attitude and specific force: p = p0 + v0 t + a t^2/2, a = C_nb f_b + g."""
    earth = FlatEarth(9.81)
    dt, n = 0.005, 6000
    f_b = np.array([1.5, -0.7, -10.3])
    p0, v0 = np.array([100.0, -50.0, -20.0]), np.array([12.0, -3.0, 0.5])
    sol = integrate(NavState(0.0, p0, v0, C0), np.zeros((n, 3)), np.tile(f_b * dt, (n, 1)), dt, earth, coning)
    acc = C0 @ f_b + np.array([0.0, 0.0, 9.81])
    t = sol.t[:, None]
    np.testing.assert_allclose(sol.v_n, v0 + acc * t, rtol=0, atol=1e-11)
    np.testing.assert_allclose(sol.pos, p0 + v0 * t + 0.5 * acc * t**2, rtol=0, atol=1e-9)
    np.testing.assert_allclose(sol.C_nb, np.broadcast_to(C0, sol.C_nb.shape), rtol=0, atol=1e-15)


@pytest.mark.parametrize("coning", list(CONING_SAMPLES))
def test_static_on_wgs84_stays_put_for_600_s(coning):
    """Exact static increments (omega_ie in body, f = -gravity) at 200 Hz: no motion to 1 um."""
    dt, n = 0.005, 120000
    w_b = C0.T @ WGS84.omega_ie_n(LLA0)
    f_b = -C0.T @ WGS84.gravity_n(LLA0)
    sol = integrate(
        NavState(0.0, LLA0, np.zeros(3), C0), np.tile(w_b * dt, (n, 1)), np.tile(f_b * dt, (n, 1)), dt, WGS84, coning
    )
    assert sol.t[-1] == pytest.approx(600.0, abs=1e-9)
    assert np.max(np.abs(lla_to_ned(sol.pos, LLA0))) < 1e-6
    assert np.max(np.abs(sol.v_n)) < 1e-9
    assert np.max(np.abs(attitude_error_n(sol.C_nb[-1], C0))) < 1e-12


# --- validation -----------------------------------------------------------------------------


def _state():
    return NavState(0.0, LLA0, np.zeros(3), np.eye(3))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"dt": 0.0}, "dt = 0.0"),
        ({"dt": -1.0}, "dt = -1.0"),
        ({"dt": float("nan")}, "dt = nan"),
        ({"coning": "four-sample"}, "coning = 'four-sample'.*'none', 'two-sample', 'three-sample'"),
        ({"backend": "cuda"}, "backend = 'cuda'.*'numba', 'python'"),
        ({"earth": "wgs84"}, "earth = 'wgs84'"),
    ],
)
def test_bad_configuration_raises(kwargs, match):
    args = {"dt": 0.01, "earth": WGS84, "coning": "two-sample", "backend": "numba"} | kwargs
    with pytest.raises(ValueError, match=match):
        Strapdown(_state(), **args)


@pytest.mark.parametrize(
    "dtheta, dv, match",
    [
        (np.zeros((4, 2)), np.zeros((4, 3)), r"dtheta_b has shape \(4, 2\)"),
        (np.zeros((4, 3)), np.zeros(12), r"dv_b has shape \(12,\)"),
        (np.zeros((4, 3)), np.zeros((5, 3)), "must match"),
        (np.array([[0.0, np.nan, 0.0]] * 2), np.zeros((2, 3)), r"dtheta_b\[0\].*finite"),
        (np.zeros((2, 3)), np.array([[0.0, 0.0, 0.0], [np.inf, 0.0, 0.0]]), r"dv_b\[1\].*finite"),
    ],
)
def test_bad_increments_raise(dtheta, dv, match):
    with pytest.raises(ValueError, match=match):
        Strapdown(_state(), 0.01).run(dtheta, dv)


def test_bad_states_raise():
    with pytest.raises(ValueError, match=r"NavState.pos has shape \(2,\)"):
        NavState(0.0, np.zeros(2), np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match=r"NavState\.v_n.*finite"):
        NavState(0.0, np.zeros(3), np.array([0.0, np.nan, 0.0]), np.eye(3))
    with pytest.raises(ValueError, match="not a rotation matrix"):
        NavState(0.0, np.zeros(3), np.zeros(3), np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="latitude"):
        Strapdown(NavState(0.0, np.array([np.pi / 2, 0.0, 0.0]), np.zeros(3), np.eye(3)), 0.01)
    with pytest.raises(ValueError, match="initial"):
        Strapdown("state", 0.01)


def test_integrate_includes_initial_epoch_and_rejects_partial_group():
    s0 = _state()
    sol = integrate(s0, np.zeros((6, 3)), np.zeros((6, 3)), 0.01, FlatEarth(), "three-sample")
    assert len(sol) == 3
    np.testing.assert_allclose(sol.t, [0.0, 0.03, 0.06])
    np.testing.assert_array_equal(sol.pos[0], s0.pos)
    with pytest.raises(ValueError, match="7 samples is not a multiple of 3"):
        integrate(s0, np.zeros((7, 3)), np.zeros((7, 3)), 0.01, FlatEarth(), "three-sample")


def test_correct_applies_feedback_in_the_phi_convention():
    C = euler_to_dcm([0.1, -0.2, 0.3])
    sd = Strapdown(NavState(0.0, [0.7, 0.1, 10.0], [1.0, 2.0, 3.0], C), 0.01, WGS84, "two-sample")
    phi = np.array([1e-4, -2e-4, 3e-4])
    sd.correct(phi, np.array([0.1, 0.2, 0.3]), [0.7, 0.1, 11.0])
    st = sd.state
    assert np.allclose(st.C_nb, rotvec_to_dcm(phi) @ C, atol=1e-15)
    assert np.allclose(attitude_error_n(C, st.C_nb), phi, atol=1e-15)  # the removed error
    assert np.allclose(st.v_n, [0.9, 1.8, 2.7]) and st.pos[2] == 11.0
    sd.run(np.zeros((1, 3)), np.zeros((1, 3)))  # one sample pending in a two-sample group
    with pytest.raises(ValueError, match="pending"):
        sd.correct(phi, np.zeros(3), st.pos)
