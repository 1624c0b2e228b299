"""Aiding measurement models: residuals vanish at the truth, Jacobians match perturbations,
simulated noise has the configured covariance, and bad inputs are refused."""
import numpy as np
import pytest

from compensation.aiding import AidingSource, Measurement, predict, simulate
from ins_sim import earth as E
from ins_sim.rotations import euler_to_dcm, rotvec_to_dcm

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
