"""Exact discretisation of the damped torsional oscillator (ins_sim.sensors.flexure)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ins_sim.sensors.flexure import (
    DampedOscillator,
    dither_angle,
    drive_noise_sigma,
    foh_discretization,
    foh_filter,
    foh_filter_reference,
)

WN = 2 * np.pi * 400.0
ZETA = 1.0 / 300.0
H = 1e-4


def _ode(wn, zeta, u_of_t):
    def f(t, x):
        return [x[1], u_of_t(t) - 2 * zeta * wn * x[1] - wn**2 * x[0]]

    return f


def test_foh_solution_matches_independent_ode_solver():
    """The FOH recursion equals a high-accuracy ODE solution with the same piecewise-linear input."""
    rng = np.random.default_rng(3)
    n = 400
    t = np.arange(n + 1) * H
    u = np.cumsum(rng.standard_normal(n + 1)) * 50.0
    osc = DampedOscillator(WN, ZETA, H)
    x = osc.run(u)
    x0 = osc.quasi_static_state(u[0], (u[1] - u[0]) / H)
    sol = solve_ivp(
        _ode(WN, ZETA, lambda s: np.interp(s, t, u)),
        (0, t[-1]),
        x0,
        method="DOP853",
        t_eval=t,
        rtol=1e-12,
        atol=1e-16,
        max_step=H / 4,
    )
    scale = np.max(np.abs(sol.y[0]))
    assert np.max(np.abs(x[:, 0] - sol.y[0])) < 1e-8 * scale
    assert np.max(np.abs(x[:, 1] - sol.y[1])) < 1e-8 * np.max(np.abs(sol.y[1]))


def test_zoh_input_matches_ode_solver():
    rng = np.random.default_rng(4)
    n = 120
    t = np.arange(n + 1) * H
    w = rng.standard_normal(n) * 1e3
    osc = DampedOscillator(WN, ZETA, H)
    x = osc.run(np.zeros(n + 1), w)
    sol = solve_ivp(
        _ode(WN, ZETA, lambda s: w[min(int(s / H), n - 1)]),
        (0, t[-1]),
        [0.0, 0.0],
        method="DOP853",
        t_eval=t,
        rtol=1e-12,
        atol=1e-16,
        max_step=H / 8,
    )
    assert np.max(np.abs(x[:, 0] - sol.y[0])) < 1e-6 * np.max(np.abs(sol.y[0]))


def test_jit_matches_reference_and_chunks_are_identical():
    rng = np.random.default_rng(5)
    u = rng.standard_normal(1001)
    w = rng.standard_normal(1000)
    phi, g0, g1 = foh_discretization(WN, ZETA, H)
    x0 = np.array([1e-3, -0.2])
    np.testing.assert_allclose(
        foh_filter(phi, g0, g1, x0, u, w), foh_filter_reference(phi, g0, g1, x0, u, w), rtol=1e-12, atol=1e-18
    )
    one = DampedOscillator(WN, ZETA, H).run(u, w)
    osc = DampedOscillator(WN, ZETA, H)
    a = osc.run(u[:338], w[:337])
    b = osc.run(u[337:], w[337:])
    assert np.array_equal(one, np.vstack([a, b[1:]]))


def test_quasi_static_start_has_no_transient_for_a_ramp():
    """Paper eq (20) with the units slip fixed: theta_ss = (u0 + u1 t)/wn^2 - 2 zeta u1/wn^3."""
    t = np.arange(2001) * H
    u0, u1 = -3.0, -250.0
    x = DampedOscillator(WN, ZETA, H).run(u0 + u1 * t)
    expected = (u0 + u1 * t) / WN**2 - 2 * ZETA * u1 / WN**3
    np.testing.assert_allclose(x[:, 0], expected, rtol=1e-9, atol=1e-12 * np.max(np.abs(expected)))
    np.testing.assert_allclose(x[:, 1], u1 / WN**2, rtol=1e-9)


def test_dither_angle_is_the_steady_state_of_the_drive():
    """theta = A sin(wn t + phi) solves eq (1) with drive 2 zeta wn^2 A cos(wn t + phi)."""
    amp, phase = 1.2e-3, 0.7
    n = 500
    th, thd = dither_angle(0, n + 1, WN / (2 * np.pi), H, amp, phase)
    t = np.arange(n + 1) * H

    def drive(s):
        return 2 * ZETA * WN**2 * amp * np.cos(WN * s + phase)

    sol = solve_ivp(
        _ode(WN, ZETA, drive), (0, t[-1]), [th[0], thd[0]], method="DOP853", t_eval=t, rtol=1e-12, atol=1e-16
    )
    assert np.max(np.abs(th - sol.y[0])) < 1e-8 * amp
    # chunk invariance and long-record phase accuracy
    a1, _ = dither_angle(0, 1000, 437.3, H, amp, phase)
    a2, _ = dither_angle(600, 400, 437.3, H, amp, phase)
    assert np.array_equal(a1[600:], a2)
    # one hour at 10 kHz: 1 574 280 whole cycles exactly, so theta = A sin(phase); the phase error
    # is bounded by the float64 resolution of the cycle count (a few ulp of 1.6e6)
    far, _ = dither_angle(36_000_000, 1, 437.3, H, amp, phase)
    cycles = 36_000_000 * 437.3 * H
    assert abs(far[0] - amp * np.sin(phase)) < amp * 2 * np.pi * 4 * cycles * np.finfo(float).eps


def test_drive_noise_gives_the_configured_flexure_noise():
    """var theta = q / (4 zeta wn^3) for white torque noise: check the ZOH sigma over seeds."""
    frac, amp = 0.05, 1.2e-3
    sig = drive_noise_sigma(frac, amp, WN, ZETA, H)
    stds = []
    for seed in range(4):
        w = sig * np.random.default_rng(seed).standard_normal(400_000)
        x = DampedOscillator(WN, ZETA, H).run(np.zeros(len(w) + 1), w)
        stds.append(np.std(x[20_000:, 0]))
    # ~40 s per seed vs a correlation time 2Q/wn = 0.12 s: ~330 independent samples per seed
    assert abs(np.mean(stds) / (frac * amp) - 1.0) < 0.06


def test_discretization_rejects_bad_arguments():
    with pytest.raises(ValueError, match="must be > 0"):
        foh_discretization(WN, 0.0, H)
