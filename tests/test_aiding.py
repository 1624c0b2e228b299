"""Aiding measurement models: residuals vanish at the truth, Jacobians match perturbations,
simulated noise has the configured covariance, and bad inputs are refused."""

import numpy as np
import pytest

from compensation import body_rate
from compensation.aiding import AidingSource, Measurement, predict, rate_jacobian, simulate
from ins_sim.core import earth as E
from ins_sim.core.rotations import euler_to_dcm, rotvec_to_dcm

POS = np.array([np.radians(45.0), np.radians(7.0), 120.0])
V = np.array([12.0, -3.0, 0.5])
C = euler_to_dcm([0.05, -0.02, 1.2])
W = np.array([0.3, -0.2, 0.5])
A = np.array([0.4, 0.1, -0.2])
L = np.array([1.2, -0.3, -0.8])


def _truth(t):
    n = len(t)
    return np.tile(POS, (n, 1)), np.tile(V, (n, 1)), np.tile(C, (n, 1, 1)), np.tile(W, (n, 1))


def _perturbed(e):
    return E.ned_to_lla(e[6:9], POS), V + e[3:6], rotvec_to_dcm(-e[:3]) @ C


@pytest.mark.parametrize("kind", ["gnss_position", "gnss_velocity", "attitude", "zupt"])
def test_residual_zero_at_truth_and_jacobian_matches_perturbation(kind):
    src = AidingSource(kind, 1.0, 1e-9, lever_arm_b=tuple(L))
    m = simulate([src], _truth, 0.5, E.WGS84, np.random.default_rng(0))[0]
    v0 = V  # the simulated zero-velocity measurement carries the true (residual) velocity
    dz0, H = predict(m, E.WGS84, POS, v0, C, W, 0.0 * A, 0.0)
    assert np.abs(dz0).max() < 1e-7
    rng = np.random.default_rng(3)
    for _ in range(5):
        e = np.concatenate([rng.normal(0, 1e-5, 3), rng.normal(0, 1e-3, 3), rng.normal(0, 0.1, 3)])
        dz = []
        for sign in (1.0, -1.0):
            p, v, c = _perturbed(sign * e)
            dz.append(predict(m, E.WGS84, p, v + (v0 - V), c, W, 0.0 * A, 0.0)[0])
        lin = (dz[0] - dz[1]) / 2
        assert np.allclose(lin, H @ e, rtol=1e-5, atol=1e-10), (kind, lin, H @ e)


@pytest.mark.parametrize("kind", ["gnss_position", "gnss_velocity", "attitude", "zupt"])
def test_rate_jacobian_matches_perturbation(kind):
    """d dz / d omega against central differences of predict, 2 ms after the IMU epoch; the
    Jacobian is first order in tau, so it may differ by ~|omega| tau (1e-3) relative."""
    src = AidingSource(kind, 1.0, 1e-9, lever_arm_b=tuple(L))
    m = simulate([src], _truth, 0.5, E.WGS84, np.random.default_rng(0))[0]
    tau, J = 2e-3, rate_jacobian(m, C, W, 2e-3)
    for d in np.random.default_rng(5).normal(0.0, 1e-3, (4, 3)):
        lin = (predict(m, E.WGS84, POS, V, C, W + d, A, tau)[0] - predict(m, E.WGS84, POS, V, C, W - d, A, tau)[0]) / 2
        assert np.linalg.norm(lin - J @ d) <= 3.0 * np.linalg.norm(W) * tau * np.linalg.norm(lin) + 1e-12, (
            kind,
            lin,
            J @ d,
        )
    if kind == "gnss_velocity":
        assert np.abs(J).max() > 0.5  # the lever arm (1.2, -0.3, -0.8) m
    if kind == "zupt":
        assert not J.any()


def test_rate_interpolation_reproduces_in_band_tones_and_its_noise_matches_monte_carlo():
    """The interpolated rate from interval means (exact increments of tones up to 0.3 of the
    sample rate, random phases, off-grid times) matches the closed-form rate to 1e-4 of the
    amplitude; its sensitivity to a bias is the identity; its noise variance matches a Monte
    Carlo of quantized and random-walk increments under vibration (a slowly turning gyro's
    remainder is a sawtooth, correlated from epoch to epoch: the moment match does not claim
    that case)."""
    dt, t0 = 0.005, 0.0
    rng = np.random.default_rng(2)
    f = np.array([7.0, 23.0, 41.0, 60.0])  # Hz, at 200 Hz: up to 0.3 fs
    amp, ph = rng.uniform(0.5, 1.5, (3, 4)), rng.uniform(0, 2 * np.pi, (3, 4))
    tk = t0 + dt * np.arange(201)
    W = 2 * np.pi * f
    theta = (amp / W * (np.sin(W * tk[:, None, None] + ph) - np.sin(ph))).sum(axis=2)  # integral of amp cos(W t + ph)
    dth = np.diff(theta, axis=0)
    for t in rng.uniform(0.2, 0.8, 20):
        first, x = body_rate.locate(t, t0, dt, len(dth))
        a = body_rate.weights(x)
        win = dth[first : first + len(a)]
        want = (amp * np.cos(W * t + ph)).sum(axis=1)
        assert np.abs(body_rate.rate(win, a, dt) - want).max() < 1e-4 * amp.sum(axis=1).max()
        D = body_rate.sensitivity(win, None, a, dt, np.zeros((0, 2), dtype=np.int64), np.eye(3))
        assert np.allclose(D, np.eye(3), rtol=0, atol=1e-6)
    assert body_rate.response_error(0.3, np.linspace(0, body_rate.PASS, 100)).max() < 1e-4
    q, arw, x = 1.2e-5, 3e-6, 0.3
    a = body_rate.weights(x)
    n, k = 100_000, len(a) + 1
    # angles at the window's epochs under vibration (tens of quanta per interval): independent remainders
    true = rng.uniform(0.0, 50.0 * q, (n, 1)) + np.cumsum(rng.normal(0.0, 30.0 * q, (n, k)), axis=1)
    angles = true + rng.normal(0.0, arw * np.sqrt(dt), (n, k)).cumsum(axis=1)
    counted = np.floor(angles / q) * q
    err = (np.diff(counted, axis=1) - np.diff(true, axis=1)) / dt @ a
    want = body_rate.noise_variance(a, dt, q, arw)
    assert abs(err.var() / want - 1.0) < 0.02, (err.var(), want)


def test_mean_rate_since_an_epoch_reproduces_the_angle_turned():
    """The mean rate from an epoch to an off-grid time (0-2 whole intervals plus a partial one)
    times tau is the angle the tones turned over it (closed form) to 1e-4 of an interval's
    angle; a rate times tau, the extrapolation it replaces, is off by ``omega_dot tau^2 / 2``.
    Its quantization variance without the epoch's own remainder matches a Monte Carlo of
    counted angles once that remainder is put back into the count (the strapdown carries it)."""
    dt, t0 = 0.0025, 0.0
    rng = np.random.default_rng(4)
    f = np.array([20.0, 47.0, 90.0, 120.0])  # Hz, at 400 Hz: up to 0.3 fs
    amp, ph = rng.uniform(0.5, 1.5, (3, 4)), rng.uniform(0, 2 * np.pi, (3, 4))
    W = 2 * np.pi * f

    def angle(t):
        return (amp / W * (np.sin(W * np.asarray(t)[..., None, None] + ph) - np.sin(ph))).sum(axis=-1)

    dth = np.diff(angle(t0 + dt * np.arange(401)), axis=0)
    worst_old = 0.0
    for n_full in (0, 1, 2):
        for u in rng.uniform(0.0, 1.0, 8):
            e = int(rng.integers(100, 300))
            t = t0 + (e + n_full + u) * dt
            first, x = body_rate.locate(t, t0, dt, len(dth))
            assert first + body_rate.HALF == e + n_full
            a = body_rate.mean_rate_weights(n_full, x, dt)
            tau = t - (t0 + e * dt)
            turned = body_rate.rate(dth[first : first + len(a)], a, dt) * tau
            want = angle(t) - angle(t0 + e * dt)
            assert np.abs(turned - want).max() < 1e-4 * (amp.sum(axis=1) * dt).max(), (n_full, u)
            rate_at_t = (amp * np.cos(W * t + ph)).sum(axis=1)
            worst_old = max(worst_old, np.abs(rate_at_t * tau - want).max())
    assert worst_old > 100 * 1e-4 * (amp.sum(axis=1) * dt).max()
    assert not body_rate.mean_rate_weights(0, -0.5, dt).any()  # tau = 0
    # quantization: counted angles (independent remainders under vibration), the epoch's remainder
    # kept (it is in the integrated attitude), the others are the noise of the turned angle
    q, n_full, x = 1.2e-5, 1, 0.2
    a = body_rate.mean_rate_weights(n_full, x, dt)
    tau = (n_full + x + 0.5) * dt
    skip = body_rate.HALF - n_full
    n, k = 100_000, len(a) + 1
    true = rng.uniform(0.0, 50.0 * q, (n, 1)) + np.cumsum(rng.normal(0.0, 30.0 * q, (n, k)), axis=1)
    counted = np.floor(true / q) * q
    err = (np.diff(counted, axis=1) - np.diff(true, axis=1)) / dt @ a * tau  # turned-angle error
    err += (counted - true)[:, skip]  # plus the epoch's remainder, as in the integrated attitude
    want = body_rate.noise_variance(a, dt, q, 0.0, skip) * tau**2
    assert abs(err.var() / want - 1.0) < 0.03, (err.var(), want)


def test_time_offset_extrapolation():
    """A measurement 3 ms after the IMU epoch is predicted by carrying the state forward."""
    m = simulate([AidingSource("gnss_position", 1.0, 1e-9)], _truth, 0.5, E.WGS84, np.random.default_rng(0))[0]
    tau = 3e-3
    # state at t_k = t - tau whose extrapolation lands on the truth
    d = -(V * tau + 0.5 * A * tau**2)
    dz, _ = predict(m, E.WGS84, E.ned_to_lla(d, POS), V, C, W, A, tau)
    assert np.abs(dz).max() < 1e-8  # m; lla <-> ECEF round-off is ~1e-9 m


def test_simulated_noise_statistics():
    rng = np.random.default_rng(5)
    ms = simulate([AidingSource("gnss_velocity", 50.0, 0.1, offset_s=0.013)], _truth, 200.0, E.WGS84, rng)
    z = np.array([m.z for m in ms]) - V - C @ np.cross(W, np.zeros(3))
    n = len(z)
    assert n == 10000 and ms[0].t == pytest.approx(0.013)
    # sample variance per axis within the 99.9% chi-square interval for n dof
    for ax in range(3):
        s2 = np.sum(z[:, ax] ** 2) / 0.01
        assert n - 3.3 * np.sqrt(2 * n) < s2 < n + 3.3 * np.sqrt(2 * n)


def test_bad_measurements_are_refused():
    with pytest.raises(ValueError, match="NaN"):
        Measurement("zupt", 1.0, [np.nan, 0, 0], np.eye(3))
    with pytest.raises(ValueError, match="positive definite"):
        Measurement("zupt", 1.0, [0, 0, 0], -np.eye(3))
    with pytest.raises(ValueError, match="allowed kinds"):
        Measurement("lidar", 1.0, [0, 0, 0], np.eye(3))
    with pytest.raises(ValueError, match="offset_s"):
        AidingSource("gnss_position", 10.0, 1.0, offset_s=0.2)
