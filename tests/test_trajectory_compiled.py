"""The compiled (numba) truth evaluator and the Hermite increments against their references.

- Compiled point-wise evaluator against the numpy-jet reference evaluator, every catalogue
  motion, including times on ramp and envelope knots and across chunk starts.
- Specific-force derivatives (computed by the compiled path only; they feed the Hermite rule)
  against finite differences of f_b, checking the convergence order.
- The two-point Hermite weights against monomial integrals and the classical error constant.
- Hermite increments against Gauss-Legendre quadrature of the same rates on a slow path.
"""

from math import factorial

import numpy as np
import pytest

import trajectories.trajectory as T
from trajectories import Trajectory, names


def _times(traj, n, seed):
    rng = np.random.default_rng(seed)
    knots = traj.program.profile_knots
    t = np.concatenate([rng.uniform(0.0, traj.duration_s, n), knots, knots + 1e-4])
    return np.sort(np.clip(t, 0.0, traj.duration_s))


@pytest.mark.parametrize("name", names())
def test_compiled_truth_matches_numpy_reference(name):
    traj = Trajectory.from_catalogue(name)
    t = _times(traj, 150, 1)
    fast, ref = traj.evaluate(t, 3), traj._truth_reference(t, 3)
    assert np.abs(fast.pos[:, :2] - ref.pos[:, :2]).max() <= 1e-15
    assert np.abs(fast.pos[:, 2] - ref.pos[:, 2]).max() <= 1e-9
    for a, b in [(fast.v_n, ref.v_n), (fast.C_nb, ref.C_nb), (fast.f_b, ref.f_b)] + list(
        zip(fast.omega, ref.omega, strict=True)
    ):
        # round-off: the smoothstep derivative polynomials cancel terms ~100x their value
        assert np.abs(a - b).max() <= 1e-12 * max(np.abs(b).max(), 1e-12), name
    # a chunk starting mid-trajectory (finished ramps folded into the base polynomial)
    t2 = t[t >= 0.6 * traj.duration_s]
    part = traj.evaluate(t2, 3)
    for k in range(4):
        assert np.abs(part.omega[k] - ref.omega[k][-len(t2) :]).max() <= 1e-12 * max(np.abs(ref.omega[k]).max(), 1e-12)


@pytest.mark.parametrize("name", ["benign-manoeuvres", "sculling-lever-arm", "missile", "coning"])
def test_force_derivatives_converge_to_finite_differences(name):
    traj = Trajectory.from_catalogue(name)
    t = np.sort(np.random.default_rng(2).uniform(0.2, traj.duration_s - 0.2, 4))
    _, _, f = traj._truth(t, 3, 3)
    h0 = min(4e-4, 0.05 / (2 * np.pi * traj.program.f_max_hz(0.0, traj.duration_s)))
    for k in (1, 2, 3):
        errs = []
        for h in (h0, h0 / 2):
            lo = traj._truth(t - h, 0, 3)[2][k - 1]
            hi = traj._truth(t + h, 0, 3)[2][k - 1]
            errs.append(np.abs((hi - lo) / (2 * h) - f[k]).max() / max(np.abs(f[k]).max(), 1e-12))
        assert errs[1] < 1e-8 or 3.0 < errs[0] / errs[1] < 5.0, (name, k, errs)
        assert errs[1] < 1e-2, (name, k, errs)


def test_hermite_weights_are_exact_to_degree_seven():
    a, b = T._HERMITE_A, T._HERMITE_B
    assert np.allclose(a, [1 / 2, 3 / 28, 1 / 84, 1 / 1680], rtol=1e-15, atol=0)
    rng = np.random.default_rng(3)
    t0, h = 0.3, 0.01
    for deg in range(8):
        c = rng.normal(size=deg + 1)
        p = np.polynomial.Polynomial(c)
        exact = p.integ()(t0 + h) - p.integ()(t0)
        quad = sum(h ** (k + 1) * (a[k] * p.deriv(k)(t0) + b[k] * p.deriv(k)(t0 + h)) for k in range(4))
        assert abs(quad - exact) <= 1e-15 * h * np.abs(c).sum() * 10
    # x^8 on [0, 1]: the error is -(4!)^2 / (8! 9!) * 8! (Davis & Rabinowitz 2.7)
    quad = sum(b[k] * factorial(8) / factorial(8 - k) for k in range(4))
    assert quad - 1 / 9 == pytest.approx(-(factorial(4) ** 2) / (factorial(8) * factorial(9)) * factorial(8), rel=1e-12)


def test_hermite_increments_match_gauss_legendre_on_a_slow_path():
    traj = Trajectory.from_catalogue("benign-manoeuvres")
    t = np.arange(int(traj.duration_s * 200) + 1) * 0.005
    w_h = traj._w_h(t)
    assert w_h <= T.HERMITE_MAX_WH  # the chunk path takes the Hermite rule here
    dth, dv = traj.increments(t)
    dth_g, dv_g = traj._increments_gauss(t, w_h)
    tr = traj.evaluate(t, 0)
    assert np.abs(dth - dth_g).max() <= 5e-14 * 0.005 * np.abs(tr.omega[0]).max()
    assert np.abs(dv - dv_g).max() <= 5e-14 * 0.005 * np.abs(tr.f_b).max()
    chunk = traj.motion(150.0, 400, 0.005)  # starts on a turn knot
    dth_g, dv_g = traj._increments_gauss(chunk.t, traj._w_h(chunk.t), reference=True)
    assert np.abs(chunk.dtheta_b - dth_g).max() <= 5e-14 * 0.005 * np.abs(chunk.omega_ib_b).max()
    assert np.abs(chunk.dv_b - dv_g).max() <= 5e-14 * 0.005 * np.abs(chunk.f_b).max()


def test_compiled_gauss_nodes_match_reference_on_vibration():
    traj = Trajectory.from_catalogue("sculling-lever-arm")
    t = 3.0 + np.arange(101) * 0.005
    w_h = traj._w_h(t)
    assert w_h > T.HERMITE_MAX_WH
    fast = traj.increments(t)
    ref = traj._increments_gauss(t, w_h, reference=True)
    for a, b in zip(fast, ref, strict=True):
        assert np.abs(a - b).max() <= 1e-13 * np.abs(b).max()


def _overlay_spec(earth):
    """Every compiled body term at once: a rate-table spin (ramped angle), tonal and random
    angular vibration, coning, sculling and linear vibration (sensor offsets), a lever arm and
    a mount rotation, over a manoeuvring path; ``earth`` is ``wgs84`` or ``flat``."""
    init = (
        "lat_deg = 30.0\nlon_deg = 10.0\nheight_m = 500.0"
        if earth == "wgs84"
        else "north_m = 10.0\neast_m = -5.0\nheight_m = 500.0"
    )
    return f'''
name = "all-overlays-{earth}"
earth = "{earth}"
lever_arm_m = [0.05, -0.02, 0.1]
[initial]
{init}
speed_m_per_s = 40.0
heading_deg = 30.0
mount_rpy_deg = [1.0, -2.0, 3.0]
[[segment]]
kind = "turn"
duration_s = 4.0
heading_change_deg = 45.0
ramp_s = 1.0
[[segment]]
kind = "rate"
axis = [0.0, 0.6, 0.8]
duration_s = 3.0
rate_deg_per_s = 90.0
ramp_s = 0.5
[[segment]]
kind = "accelerate"
duration_s = 3.0
delta_speed_m_per_s = 5.0
[[overlay]]
kind = "angular_vibration"
axis = "z"
start_s = 0.5
duration_s = 8.0
tones = [
    {{ frequency_hz = 37.0, amplitude_deg = 0.2 }},
    {{ frequency_hz = 61.0, rate_amplitude_deg_per_s = 30.0, phase_deg = 40.0 }},
]
[[overlay]]
kind = "random_angular_vibration"
axis = [1.0, 0.6, 0.4]
start_s = 0.0
duration_s = 10.0
f_min_hz = 20.0
f_max_hz = 300.0
accel_psd_rad2_per_s4_per_hz = 5.0
n_tones = 25
seed = 3
[[overlay]]
kind = "coning"
axis = "y"
start_s = 1.0
duration_s = 7.0
half_angle_deg = 0.5
frequency_hz = 9.0
[[overlay]]
kind = "sculling"
start_s = 2.0
duration_s = 6.0
frequency_hz = 25.0
angular_amplitude_deg = 0.5
linear_accel_amplitude_m_per_s2 = 5.0
phase_deg = 30.0
[[overlay]]
kind = "linear_vibration"
axis = "x"
start_s = 0.0
duration_s = 9.0
tones = [
    {{ frequency_hz = 45.0, accel_amplitude_m_per_s2 = 20.0 }},
    {{ frequency_hz = 80.0, accel_amplitude_m_per_s2 = 7.0, phase_deg = -60.0 }},
]
'''


def _assert_close(a, b, what):
    assert np.abs(a - b).max() <= 1e-12 * max(np.abs(b).max(), 1e-12), what


@pytest.mark.parametrize("earth", ["wgs84", "flat"])
def test_compiled_body_terms_match_reference_at_every_order(earth):
    """The compiled rotation chain and sensor offsets (every overlay kind, lever arm, mount)
    against the numpy jets, for omega_ib_b to orders 0..3 and f_b with its derivatives
    (the latter against finite differences of the reference's f_b)."""
    traj = Trajectory.from_toml(_overlay_spec(earth))
    t = _times(traj, 120, 5)
    ref = traj._truth_reference(t, 3)
    for m in range(4):
        tr, w, _ = traj._truth(t, m, 0)
        _assert_close(tr.C_nb, ref.C_nb, (earth, m, "C_nb"))
        _assert_close(tr.v_n, ref.v_n, (earth, m, "v_n"))
        _assert_close(tr.f_b, ref.f_b, (earth, m, "f_b"))
        for k in range(m + 1):
            _assert_close(w[k], ref.omega[k], (earth, m, k))
    assert np.abs(tr.pos[:, 2] - ref.pos[:, 2]).max() <= 1e-9
    _assert_close(tr.pos[:, :2], ref.pos[:, :2], (earth, "pos"))
    # f_b derivatives (orders 1..3): central differences converge to them at second order
    tm = np.array([2.5, 4.3, 6.7])
    _, _, f = traj._truth(tm, 0, 3)
    h0 = 0.05 / (2 * np.pi * traj.program.f_max_hz(0.0, traj.duration_s))
    for k in (1, 2, 3):
        errs = []
        for h in (h0, h0 / 2):
            fd = (traj._truth(tm + h, 0, 3)[2][k - 1] - traj._truth(tm - h, 0, 3)[2][k - 1]) / (2 * h)
            errs.append(np.abs(fd - f[k]).max() / np.abs(f[k]).max())
        assert errs[1] < 1e-8 or 3.0 < errs[0] / errs[1] < 5.0, (earth, k, errs)
        assert errs[1] < 1e-2, (earth, k, errs)


@pytest.mark.parametrize("spec", ["all-wgs84", "all-flat", "field-isolator", "missile", "sculling-lever-arm", "coning"])
def test_compiled_gauss_increments_match_reference(spec):
    """Gauss-Legendre increments from the compiled evaluator (tone phases shared with the grid)
    against the numpy-jet nodes, early and late in the motion."""
    traj = (
        Trajectory.from_toml(_overlay_spec(spec.split("-")[1]))
        if spec.startswith("all-")
        else Trajectory.from_catalogue(spec)
    )
    tested = 0
    for t0 in (0.9, 0.7 * traj.duration_s, 0.97 * traj.duration_s):
        t = t0 + np.arange(41) * 0.005
        w_h = traj._w_h(t)
        if w_h <= T.HERMITE_MAX_WH:  # slow content: the chunk takes the Hermite rule
            continue
        tested += 1
        chunk = traj.motion(t0, 40, 0.005)
        ref = traj._increments_gauss(chunk.t, w_h, reference=True)
        for a, b in zip((chunk.dtheta_b, chunk.dv_b), ref, strict=True):
            assert np.abs(a - b).max() <= 1e-13 * np.abs(b).max(), (spec, t0)
    assert tested >= 2, spec


def test_split_tone_phase_matches_direct_evaluation():
    """Tone phases by angle addition (t = t_base + tau) equal the direct evaluation at
    t_base + tau up to the rounding of that sum (w ulp(t)), so at small times to round-off."""
    traj = Trajectory.from_toml(_overlay_spec("wgs84"))
    left = np.array([1.1, 2.3, 5.7])
    tau = np.array([0.0013, 0.0031, 0.0049])
    t = left + tau
    direct = traj._truth_reference(t, 2)
    split = traj._truth_reference(t, 2, (left, tau))
    for a, b in zip(split.omega, direct.omega, strict=True):
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
    assert np.abs(split.f_b - direct.f_b).max() <= 1e-12 * np.abs(direct.f_b).max()


@pytest.mark.parametrize("w_h", [0.1, 0.6, 1.9, 7.0, 63.0])
def test_gauss_rule_sizing_integrates_tones_at_the_margin_frequency(w_h):
    """The chosen rule integrates cos(w t + p) over [0, h] for w up to GAUSS_MARGIN times the
    sizing frequency against the closed form, to the stated bound (plus round-off)."""
    n, n_sub = T.gauss_size(w_h)
    u, wq = T._gauss_rule(n, n_sub)
    assert abs(wq.sum() - 1.0) <= 1e-15 and np.all((u > 0) & (u < 1))
    for frac in (0.5, 1.0):
        wx = T.GAUSS_MARGIN * w_h * frac  # w h in units of h = 1
        for p in (0.0, 0.7, 1.9):
            exact = (np.sin(wx + p) - np.sin(p)) / wx
            quad = np.dot(wq, np.cos(wx * u + p))
            assert abs(quad - exact) <= T.GAUSS_TOL + 4e-16 * n * n_sub, (w_h, n, n_sub, frac, p)
    if n > 4:  # and it is the fewest nodes that meet the bound
        assert T._gauss_error_bound(n - 1, T.GAUSS_MARGIN * w_h / n_sub) > T.GAUSS_TOL


@pytest.mark.parametrize("w_r, order", [(0.05, 0), (0.47, 1), (0.94, 2), (3.0, 4)])
def test_tone_taylor_degree_is_the_fewest_meeting_its_bound(w_r, order):
    """The degree bounds the Lagrange remainder of derivative ``order`` relative to the tone's
    scale, (w r)^(D+1-order) / (D+1-order)!, by TONE_TAYLOR_TOL, and D - 1 would not."""
    d = T.tone_taylor_degree(w_r, order)

    def bound(deg):
        return w_r ** (deg + 1 - order) / factorial(deg + 1 - order)

    assert bound(d) <= T.TONE_TAYLOR_TOL < bound(d - 1)
    # and the polynomial meets it: Taylor series of sin about 0.3 at offset r = 1 (w = w_r)
    x = np.linspace(-1.0, 1.0, 9)
    k = np.arange(d + 1)
    coef = T._signed_tone_coefficients(np.array([1.0]), np.array([w_r]), d)[0]
    cyc = np.where(k % 2 == 0, np.sin(0.3), np.cos(0.3))
    deriv = np.polynomial.polynomial.polyder(coef * cyc, order) if order else coef * cyc
    exact = w_r**order * np.sin(w_r * x + 0.3 + order * np.pi / 2)
    assert np.abs(np.polynomial.polynomial.polyval(x, deriv) - exact).max() <= 2e-15 * max(1.0, w_r) ** order


@pytest.mark.parametrize("name", ["field-isolator", "sculling-lever-arm", "vibration-sweep"])
def test_node_tone_polynomials_match_direct_tone_sums(name, monkeypatch):
    """Quadrature nodes take their tone sums from per-interval Taylor polynomials; with them
    disabled (direct sums of every tone) the increments agree to round-off."""
    traj = Trajectory.from_catalogue(name)
    t0 = 0.55 * traj.duration_s
    chunk = traj.motion(t0, 40, 0.0025)
    w_r = 2.0 * np.pi * traj.program.f_max_hz(t0, t0 + 0.1) * 0.0025 / 2.0
    assert traj._w_h(chunk.t) > T.HERMITE_MAX_WH and T.tone_taylor_degree(w_r, 3) is not None  # polynomials used
    monkeypatch.setattr(T, "TONE_TAYLOR_MAX_DEGREE", -1)
    assert T.tone_taylor_degree(0.5, 0) is None
    direct = traj.motion(t0, 40, 0.0025)
    for a, b in ((chunk.dtheta_b, direct.dtheta_b), (chunk.dv_b, direct.dv_b)):
        assert np.abs(a - b).max() <= 4e-15 * np.abs(b).max(), name
