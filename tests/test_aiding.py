"""Aiding measurement models: residuals vanish at the truth, Jacobians match perturbations,
simulated noise has the configured covariance, and bad inputs are refused; the barometer, the
model added through the protocol alone, serves the EKF and the smoother."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from compensation import body_rate
from compensation.config import EkfConfig, SmootherConfig
from compensation.ekf import AugmentedEkf
from compensation.measurements import MODELS, AidingSource, Measurement, MeasurementModel, simulate
from compensation.measurements.barometer import Barometer
from compensation.priors import EstimatorPriors
from compensation.smoother import BatchSmoother
from ins_sim.core import earth as E
from ins_sim.core.imu_data import ImuData
from ins_sim.core.nav_state import NavState
from ins_sim.core.rotations import euler_to_dcm, rotvec_to_dcm
from ins_sim.core.units import ARCSEC
from ins_sim.sensors.config import load_sensor_config
from ins_sim.sensors.triad import SensorTriad
from trajectories import Trajectory

POS = np.array([np.radians(45.0), np.radians(7.0), 120.0])
V = np.array([12.0, -3.0, 0.5])
C = euler_to_dcm(np.array([0.05, -0.02, 1.2]))
W = np.array([0.3, -0.2, 0.5])
A = np.array([0.4, 0.1, -0.2])
L = np.array([1.2, -0.3, -0.8])


def _truth(t):
    n = len(t)
    return np.tile(POS, (n, 1)), np.tile(V, (n, 1)), np.tile(C, (n, 1, 1)), np.tile(W, (n, 1))


def _perturbed(e):
    return E.ned_to_lla(e[6:9], POS), V + e[3:6], rotvec_to_dcm(-e[:3]) @ C


def _predict(m: Measurement, pos, v_n, C_nb, omega_nb_b, a_n, tau):
    """The model's prediction of one measurement (n = 1, as the EKF calls it): ``(dz, H, J_w)``."""
    out = MODELS[m.kind].predict(
        E.WGS84,
        np.asarray(m.z)[None],
        np.asarray(m.lever_arm_b)[None],
        pos[None],
        v_n[None],
        C_nb[None],
        omega_nb_b[None],
        a_n[None],
        np.array([tau]),
    )
    return tuple(x[0] for x in out)


def _source(kind: str, sigma: float = 1e-9, rate_hz: float = 1.0, **kw) -> AidingSource:
    arm = tuple(L) if MODELS[kind].lever_arm else (0.0, 0.0, 0.0)
    return AidingSource(kind, rate_hz, sigma, lever_arm_b=arm, **kw)


def test_every_model_states_the_protocol():
    """Each registered kind is a MeasurementModel whose class attributes the estimators, the
    simulation and the scenario files read, consistent with its predict's shapes."""
    for kind, model in MODELS.items():
        assert issubclass(model, MeasurementModel) and model.kind == kind
        assert model.dim >= 1 and model.sigma_key.startswith("sigma_") and model.sigma_to_si > 0.0
        assert model.quantized_by in (None, "gyro", "accel")
        m = simulate([_source(kind)], _truth, 0.5, E.WGS84, np.random.default_rng(0))[0]
        assert np.shape(m.z) == model.z_shape and np.shape(m.R) == (model.dim, model.dim)
        dz, H, J = _predict(m, POS, V, C, W, A, 1e-3)
        assert dz.shape == (model.dim,) and H.shape == (model.dim, 9) and J.shape == (model.dim, 3)


@pytest.mark.parametrize("kind", list(MODELS))
def test_residual_zero_at_truth_and_jacobian_matches_perturbation(kind):
    m = simulate([_source(kind)], _truth, 0.5, E.WGS84, np.random.default_rng(0))[0]
    v0 = V  # the simulated zero-velocity measurement carries the true (residual) velocity
    dz0, H, _ = _predict(m, POS, v0, C, W, 0.0 * A, 0.0)
    assert np.abs(dz0).max() < 1e-7
    rng = np.random.default_rng(3)
    for _ in range(5):
        e = np.concatenate([rng.normal(0, 1e-5, 3), rng.normal(0, 1e-3, 3), rng.normal(0, 0.1, 3)])
        dz = []
        for sign in (1.0, -1.0):
            p, v, c = _perturbed(sign * e)
            dz.append(_predict(m, p, v + (v0 - V), c, W, 0.0 * A, 0.0)[0])
        lin = (dz[0] - dz[1]) / 2
        assert np.allclose(lin, H @ e, rtol=1e-5, atol=1e-10), (kind, lin, H @ e)


@pytest.mark.parametrize("kind", list(MODELS))
def test_rate_jacobian_matches_perturbation(kind):
    """d dz / d omega against central differences of predict, 2 ms after the IMU epoch; the
    Jacobian is first order in tau, so it may differ by ~|omega| tau (1e-3) relative."""
    m = simulate([_source(kind)], _truth, 0.5, E.WGS84, np.random.default_rng(0))[0]
    tau = 2e-3
    J = _predict(m, POS, V, C, W, A, tau)[2]
    for d in np.random.default_rng(5).normal(0.0, 1e-3, (4, 3)):
        lin = (_predict(m, POS, V, C, W + d, A, tau)[0] - _predict(m, POS, V, C, W - d, A, tau)[0]) / 2
        assert np.linalg.norm(lin - J @ d) <= 3.0 * np.linalg.norm(W) * tau * np.linalg.norm(lin) + 1e-12, (
            kind,
            lin,
            J @ d,
        )
    if kind == "gnss_velocity":
        assert np.abs(J).max() > 0.5  # the lever arm (1.2, -0.3, -0.8) m
    if kind in ("zupt", "barometer"):
        assert not J.any()


@pytest.mark.parametrize("kind", list(MODELS))
def test_vectorised_prediction_equals_single_ones(kind):
    """The smoother predicts many measurements at once, the EKF one at a time (the scalar
    rotation kernels): the same residuals and Jacobians to round-off, on both Earth models."""
    rng = np.random.default_rng(3)
    n = 5
    model = MODELS[kind]
    for earth in (E.WGS84, E.FlatEarth()):
        lla = isinstance(earth, E.Wgs84)
        pos = np.column_stack(
            [np.radians(45 + rng.normal(0, 1, n)), np.radians(7 + rng.normal(0, 1, n)), rng.normal(100, 10, n)]
        )
        if not lla:
            pos = rng.normal(0, 100, (n, 3))
        v, C_nb = rng.normal(0, 10, (n, 3)), euler_to_dcm(rng.normal(0, 0.5, (n, 3)))
        w, a, tau = rng.normal(0, 0.5, (n, 3)), rng.normal(0, 2, (n, 3)), rng.uniform(0, 0.005, n)
        lever = rng.normal(0, 1, (n, 3)) if model.lever_arm else np.zeros((n, 3))
        z = model.simulate(earth, pos, v, C_nb, w, np.zeros(3), rng.normal(0, 1e-3, (n, model.dim)))
        dz, H, J = model.predict(earth, z, lever, pos, v, C_nb, w, a, tau)
        for k in range(n):
            one = model.predict(earth, *(x[k : k + 1] for x in (z, lever, pos, v, C_nb, w, a, tau)))
            for got, ref in zip(one, (dz, H, J), strict=True):
                np.testing.assert_allclose(got[0], ref[k], rtol=1e-12, atol=1e-12)


def test_barometer_measures_height_with_the_error_convention():
    """The barometer's residual is the height error: on WGS-84 ``pos[2]``, on the flat Earth
    ``-pos[2]`` (NED down); an estimate ``dr_D`` too low (down) reads ``-dr_D`` high, the ``H``
    of the navigation error convention (estimate minus truth, compensation.ins_error_model)."""
    tau = np.zeros(1)
    zero = np.zeros((1, 3))
    for earth, pos, low in (
        (E.WGS84, POS[None], E.ned_to_lla(np.array([0.0, 0.0, 0.2]), POS)[None]),
        (E.FlatEarth(), np.array([[10.0, 5.0, -120.0]]), np.array([[10.0, 5.0, -119.8]])),
    ):
        z = Barometer.simulate(earth, pos, zero, C[None], zero, np.zeros(3), np.zeros((1, 1)))
        assert z[0, 0] == pytest.approx(120.0)
        dz, H, J = Barometer.predict(earth, z, zero, low, zero, C[None], zero, zero, tau)
        assert dz[0, 0] == pytest.approx(-0.2, abs=1e-8) and H[0, 0, 8] == -1.0 and not J.any()
        assert dz[0] == pytest.approx(H[0] @ np.r_[np.zeros(8), 0.2], abs=1e-8)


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
    tau = 3e-3
    # state at t_k = t - tau whose extrapolation lands on the truth
    d = -(V * tau + 0.5 * A * tau**2)
    for kind in ("gnss_position", "barometer"):
        m = simulate([AidingSource(kind, 1.0, 1e-9)], _truth, 0.5, E.WGS84, np.random.default_rng(0))[0]
        dz = _predict(m, E.ned_to_lla(d, POS), V, C, W, A, tau)[0]
        assert np.abs(dz).max() < 1e-8, kind  # m; lla <-> ECEF round-off is ~1e-9 m


@pytest.mark.parametrize("kind, truth", [("gnss_velocity", V), ("barometer", POS[2:])])
def test_simulated_noise_statistics(kind, truth):
    rng = np.random.default_rng(5)
    ms = simulate([AidingSource(kind, 50.0, 0.1, offset_s=0.013)], _truth, 200.0, E.WGS84, rng)
    z = np.array([m.z for m in ms]) - truth  # no lever arm
    n = len(z)
    assert n == 10000 and ms[0].t == pytest.approx(0.013) and z.shape == (n, MODELS[kind].dim)
    assert np.all([np.allclose(m.R, 0.01 * np.eye(MODELS[kind].dim), rtol=1e-12) for m in ms[:3]])
    # zero mean, and the sample variance per axis within the 99.9% chi-square interval for n dof
    for ax in range(z.shape[1]):
        assert abs(z[:, ax].mean()) < 3.3 * 0.1 / np.sqrt(n)
        s2 = np.sum(z[:, ax] ** 2) / 0.01
        assert n - 3.3 * np.sqrt(2 * n) < s2 < n + 3.3 * np.sqrt(2 * n)


def test_bad_measurements_are_refused():
    with pytest.raises(ValueError, match="NaN"):
        Measurement("zupt", 1.0, [np.nan, 0, 0], np.eye(3))
    with pytest.raises(ValueError, match="positive definite"):
        Measurement("zupt", 1.0, [0, 0, 0], -np.eye(3))
    with pytest.raises(ValueError, match="allowed kinds"):
        Measurement("lidar", 1.0, [0, 0, 0], np.eye(3))
    with pytest.raises(ValueError, match="R must be a finite 1x1 matrix"):
        Measurement("barometer", 1.0, [120.0], np.eye(3))
    with pytest.raises(ValueError, match=r"z has shape \(3,\), expected \(1,\)"):
        Measurement("barometer", 1.0, [0, 0, 120.0], np.eye(1))
    with pytest.raises(ValueError, match="takes no lever arm"):
        Measurement("zupt", 1.0, [0, 0, 0], np.eye(3), np.array([1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="offset_s"):
        AidingSource("gnss_position", 10.0, 1.0, offset_s=0.2)
    with pytest.raises(ValueError, match="takes no lever arm"):
        AidingSource("barometer", 10.0, 1.0, lever_arm_b=(0.0, 0.0, 1.0))


# ----------------------------------------------------------------------------- barometer in both estimators
BARO_SEEDS = (0, 1, 2)
BARO_SIGMA_M, POS0_M = 0.05, 0.5


def _baro_record(seed: int, t_end: float = 20.0, rate: float = 200.0):
    """A static record (navigation-grade preset at 200 Hz) with a 1" attitude reference and,
    separately, barometric heights at 10 Hz; the initial state drawn from a 0.5 m position prior."""
    cfg = load_sensor_config("navigation-grade", overrides={"triad.nav_rate_hz": rate})
    traj = Trajectory.from_catalogue("static")
    imu = ImuData.concatenate(
        [SensorTriad(cfg, np.random.default_rng(seed)).process(c) for c in traj.iter_motion(rate, 10.0, t_end)]
    )

    def truth(t):
        tr = traj.evaluate(np.asarray(t), 0)
        return tr.pos, tr.v_n, tr.C_nb, tr.omega[0]

    rng = np.random.default_rng(100 + seed)
    att = simulate([AidingSource("attitude", 10.0, 1.0 * ARCSEC)], truth, t_end, E.WGS84, rng)
    baro = simulate([AidingSource("barometer", 10.0, BARO_SIGMA_M)], truth, t_end, E.WGS84, rng)
    both = sorted(att + baro, key=lambda m: m.t)
    priors = EstimatorPriors.from_sensor_config(cfg)
    priors = replace(priors, sigma_position0_m=POS0_M)
    pos0 = E.ned_to_lla(rng.normal(0.0, POS0_M, 3), imu.pos[0])
    return imu, att, both, priors, NavState(imu.t[0], pos0, imu.v_n[0], imu.C_nb[0])


def test_barometer_aids_the_ekf_and_the_smoother():
    """The barometer model, added through the protocol alone, in both estimators (no K states):
    over three seeds the barometer's NIS is consistent with its one degree of freedom (EKF: the
    mean innovation NIS inside its 99% chi-square band; smoother: the post-fit mean below 1 and
    not far below), and the final vertical position error is far below the one without it,
    which keeps the drawn 0.5 m initial error (RMS over seeds below a fifth)."""
    nis = {"ekf": [], "smoother": []}
    err = {(est, aided): [] for est in nis for aided in (False, True)}
    for seed in BARO_SEEDS:
        imu, att, both, priors, init = _baro_record(seed)
        for aided, ms in ((False, att), (True, both)):
            design = {"priors": priors, "dynamic_error": None, "gyro_errors": "none"}
            results = {
                "ekf": AugmentedEkf(EkfConfig(**design), E.WGS84).run(imu, ms, init),
                "smoother": BatchSmoother(SmootherConfig(**design), E.WGS84).run(imu, ms, init),
            }
            for est, res in results.items():
                err[est, aided].append(res.nav_errors.dpos_n[-1, 2])
                if aided:
                    nis[est].append(res.nis["barometer"])
    for est, q in nis.items():
        q = np.concatenate(q)
        lo, hi = chi2.ppf([0.005, 0.995], len(q)) / len(q)
        assert len(q) >= 3 * 190, (est, len(q))
        if est == "ekf":
            assert lo < q.mean() < hi, (est, q.mean(), lo, hi)
        else:  # post-fit: E = 1 - influence
            assert 0.5 < q.mean() < hi, (est, q.mean(), hi)
        rms = {aided: float(np.sqrt(np.mean(np.square(err[est, aided])))) for aided in (False, True)}
        assert rms[False] > 0.2 and rms[True] < 0.2 * rms[False], (est, rms)
