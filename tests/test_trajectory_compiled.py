"""The compiled (numba) truth evaluator and the Hermite increments against their references.

- Compiled point-wise evaluator against the numpy-jet reference evaluator, every catalogue
  motion, including times on ramp and envelope knots and across chunk starts.
- Specific-force derivatives (new with the compiled path; they feed the Hermite rule)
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
    for a, b in [(fast.v_n, ref.v_n), (fast.C_nb, ref.C_nb), (fast.f_b, ref.f_b)] + list(zip(fast.omega, ref.omega)):
        # round-off: the smoothstep derivative polynomials cancel terms ~100x their value
        assert np.abs(a - b).max() <= 1e-12 * max(np.abs(b).max(), 1e-12), name
    # a chunk starting mid-trajectory (finished ramps folded into the base polynomial)
    t2 = t[t >= 0.6 * traj.duration_s]
    part = traj.evaluate(t2, 3)
    for k in range(4):
        assert np.abs(part.omega[k] - ref.omega[k][-len(t2):]).max() <= 1e-12 * max(np.abs(ref.omega[k]).max(), 1e-12)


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
    for a, b in zip(fast, ref):
        assert np.abs(a - b).max() <= 1e-13 * np.abs(b).max()
