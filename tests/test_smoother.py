"""Batch smoother: preintegration Jacobians, residuals at the truth, measurement models,
marginals, and the statistics of K over seeds (slow; INS_SIM_FULL=1 runs the full size)."""

from __future__ import annotations

import functools
import os
from types import MappingProxyType

import gtsam
import numpy as np
import pytest

from compensation._smoother_factors import imu_factors
from compensation._smoother_marginals import chain_marginals
from compensation._smoother_preint import preintegrate
from compensation.compensator import compensate
from compensation.config import GYRO_ERRORS, SmootherConfig
from compensation.measurements import MODELS, AidingSource, Measurement, simulate
from compensation.priors import EstimatorPriors
from compensation.regressors import truth_regressors
from compensation.smoother import BatchSmoother
from ins_sim.core import earth as E
from ins_sim.core.imu_data import ImuData
from ins_sim.core.nav_state import NavState
from ins_sim.core.rotations import dcm_to_rotvec, euler_to_dcm, rotvec_to_dcm
from ins_sim.core.units import ARCSEC, UG
from ins_sim.sensors.config import load_sensor_config
from ins_sim.sensors.triad import SensorTriad
from trajectories import Trajectory

from lab_data import lab_record

FULL = os.environ.get("INS_SIM_FULL") == "1"


# ----------------------------------------------------------------------------- helpers
def _synthetic(n=400, dt=0.005, p=3, seed=0):
    """Vibration-like increments (20 Hz, interval comparable to 1 keyframe), random regressors."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    dtheta = np.stack([0.02 * np.sin(2 * np.pi * 20 * t + a) * dt * 30 + 1e-4 * dt for a in (0.0, 1.0, 2.0)], axis=1)
    dv = np.stack([9.8 * dt * np.sin(2 * np.pi * 20 * t + a) + 0.3 * dt for a in (0.5, 1.5, 2.5)], axis=1)
    dv[:, 2] -= 9.8 * dt
    R = rng.normal(0.0, 500.0, (n, 3, p)) * np.sin(2 * np.pi * 20 * t)[:, None, None]
    return dtheta, dv, dt, R


#: every entry of the gyro error matrix (``gyro_errors="full"``), and a matrix with
#: scale factors of 1e-4 and misalignments of 1-5e-5 rad (the preset's 3-5 arcsec)
FULL_PAIRS = np.array(GYRO_ERRORS["full"], dtype=np.int64)
M_TEST = np.array([[1e-4, 2e-5, -5e-5], [-3e-5, -2e-4, 1e-5], [4e-5, -2.5e-5, 3e-4]])
NO_PAIRS = np.zeros((0, 2), dtype=np.int64)


def _matrix(m, pairs=FULL_PAIRS):
    out = np.zeros((3, 3))
    out[pairs[:, 0], pairs[:, 1]] = m
    return out


def _run_pre(dtheta, dv, dt, R, kf, bg, ba, m, K, higher):
    M = len(kf) - 1
    q_idx = np.concatenate([kf[1:], [kf[0] + 77, kf[1] + 33]]).astype(np.int64)
    q_int = np.concatenate([np.arange(M), [0, 1]]).astype(np.int64)
    o = np.lexsort((q_idx, q_int))
    return preintegrate(
        dtheta, dv, dt, R, kf, bg, ba, _matrix(m), FULL_PAIRS, K, q_idx[o], q_int[o], 1e-12, 1e-8, True, higher
    ), o


def _nav_grade(rate_hz, amplified=False, sf_ppm=None):
    ov = {"triad.nav_rate_hz": rate_hz}
    if sf_ppm is not None:  # gyro scale-factor errors drawn per seed (Monte Carlo over the prior)
        for ax, v in zip("xyz", sf_ppm, strict=True):
            ov[f"gyro.{ax}.scale_factor_error_ppm"] = float(v)
    for ax, f in zip("xyz", (50.0, 62.0, 90.0), strict=True):
        if amplified:  # K ~ 1/omega_nat^2: x58, x50, x33 (the config's floor is 50 Hz)
            ov[f"gyro.{ax}.natural_frequency_hz"] = f
        # neither estimator models axis misalignments or accelerometer scale factors
        ov[f"gyro.{ax}.axis_misalignment_arcsec"] = [0.0, 0.0, 0.0]
        ov[f"accel.{ax}.axis_misalignment_arcsec"] = [0.0, 0.0, 0.0]
        ov[f"accel.{ax}.scale_factor_error_ppm"] = 0.0
    return load_sensor_config("navigation-grade", overrides=ov)


def _smoother_config(cfg, **kw):
    """The smoother with the preset's noise densities and quanta; ``kw``: design options and
    overrides of the priors."""
    g, a = cfg.gyros[0], cfg.accels[0]
    priors = EstimatorPriors(
        arw_rad_per_sqrt_s=g.arw_rad_per_sqrt_s,
        vrw_m_per_s_per_sqrt_s=a.vrw_m_per_s_per_sqrt_h / 60.0,
        gyro_quantum_rad=g.scale_factor_rad_per_pulse,
        accel_quantum_m_per_s=a.quantum_m_per_s,
        accel_bias_rw_m_per_s2_per_sqrt_s=a.bias_instability_ug * UG * np.sqrt(2.0 / a.bias_correlation_time_s),
        **{k: v for k, v in kw.items() if k in EstimatorPriors.names()},
    )
    return SmootherConfig(priors=priors, **{k: v for k, v in kw.items() if k not in EstimatorPriors.names()})


def _record(name, cfg, seed, t_end, sources):
    traj = Trajectory.from_catalogue(name)
    tri = SensorTriad(cfg, np.random.default_rng(seed))
    chunks = list(traj.iter_motion(cfg.nav_rate_hz, 10.0, t_end))
    imu = ImuData.concatenate([tri.process(c) for c in chunks])

    def cat(f):
        return np.concatenate([getattr(chunks[0], f)] + [getattr(c, f)[1:] for c in chunks[1:]])

    R_truth = truth_regressors(
        "rigid", tri.gyro_axes_b, cat("omega_dot_ib_b"), cat("omega_ddot_ib_b"), cat("omega_dddot_ib_b"), imu.dt
    )

    def truth(t):
        tr = traj.evaluate(np.asarray(t), 0)
        return tr.pos, tr.v_n, tr.C_nb, tr.omega[0]

    meas = simulate(sources, truth, imu.t[-1], E.WGS84, np.random.default_rng(10_000 + seed))
    return imu, meas, R_truth


# ----------------------------------------------------------------------------- preintegration
@pytest.mark.parametrize("higher", [False, True])
def test_preintegration_jacobians_match_finite_differences(higher):
    """d(dR, dV, dP)/d(b_g, b_a, M_ij, K) accumulated sample by sample equals central
    differences of re-preintegration, for all nine entries of the gyro error matrix (scale
    factors and misalignments, compensator ``(I + M)^-1 (...)`` at a non-zero ``M``), with
    keyframe intervals (0.75 s, 1.25 s) spanning many vibration periods and time-varying
    regressors. Exact without the coning/sculling terms; with them the coning/sculling terms
    too. Relative to each block's size, below 1e-7 (the central differences' own truncation
    error with these steps is ~1e-8)."""
    dtheta, dv, dt, R = _synthetic()
    kf = np.array([0, 150, 400], dtype=np.int64)
    bg = np.array([[1e-6, -2e-6, 3e-6], [2e-6, 1e-6, -1e-6]])
    ba = np.array([[1e-3, -2e-3, 5e-4], [-1e-3, 2e-3, 1e-3]])
    m_ij = M_TEST[FULL_PAIRS[:, 0], FULL_PAIRS[:, 1]]
    K = np.array([[-1e-5, 2e-7, 1e-7], [-2e-5, 1e-7, -3e-7], [-1.5e-5, 5e-8, 2e-7]])
    (dR, _dV, _dP, _, _, J, _), _ = _run_pre(dtheta, dv, dt, R, kf, bg, ba, m_ij, K, higher)
    assert J.shape[2] == 6 + 9 + 9
    steps = {"bg": 1e-5, "ba": 1e-3, "M": 1e-5, "K": 1e-8}
    worst = 0.0
    for col in range(6 + 9 + 9):

        def perturbed(h, col=col):
            bg2, ba2, m2, K2 = bg.copy(), ba.copy(), m_ij.copy(), K.copy()
            if col < 3:
                bg2[:, col] += h * steps["bg"]
            elif col < 6:
                ba2[:, col - 3] += h * steps["ba"]
            elif col < 15:
                m2[col - 6] += h * steps["M"]
            else:
                K2.ravel()[col - 15] += h * steps["K"]
            return _run_pre(dtheta, dv, dt, R, kf, bg2, ba2, m2, K2, higher)[0]

        step = steps["bg" if col < 3 else "ba" if col < 6 else "M" if col < 15 else "K"]
        p, m = perturbed(1.0), perturbed(-1.0)
        for q in range(len(dR)):
            d_phi = (dcm_to_rotvec(dR[q].T @ p[0][q]) - dcm_to_rotvec(dR[q].T @ m[0][q])) / (2 * step)
            fd = np.concatenate([d_phi, (p[1][q] - m[1][q]) / (2 * step), (p[2][q] - m[2][q]) / (2 * step)])
            an = J[q][:, col]
            for b in (slice(0, 3), slice(3, 6), slice(6, 9)):
                size = np.abs(an[b]).max()
                if size == 0.0:  # e.g. rotation w.r.t. the accelerometer bias: exactly zero
                    assert np.abs(fd[b]).max() == 0.0
                else:
                    worst = max(worst, float(np.abs(fd[b] - an[b]).max() / size))
    assert worst < 1e-7, worst


def _truth_residuals(traj, t0, duration, rate, keyframe_s, arw, vrw):
    """Whitened IMU residuals with the exact increments and the true keyframe states."""
    n = round(duration * rate)
    ch = traj.motion(t0, n, 1.0 / rate)
    step = round(keyframe_s * rate)
    kf = np.arange(0, n + 1, step).astype(np.int64)
    M = len(kf) - 1
    dt = 1.0 / rate
    pre = preintegrate(
        ch.dtheta_b,
        ch.dv_b,
        dt,
        np.zeros((n, 3, 0)),
        kf,
        np.zeros((M, 3)),
        np.zeros((M, 3)),
        np.zeros((3, 3)),
        NO_PAIRS,
        np.zeros((3, 0)),
        kf[1:].copy(),
        np.arange(M, dtype=np.int64),
        arw**2 * dt,
        vrw**2 * dt,
        True,
        True,
    )
    _, _, _, r, _, _ = imu_factors(E.WGS84, ch.pos[kf], ch.v_n[kf], ch.C_nb[kf], np.diff(kf) * dt, pre, np.ones(6))
    return r


ARW_NAV, VRW_NAV = 0.003 * np.pi / 180 / 60, 0.006 / 60  # navigation-grade preset, SI


@pytest.mark.parametrize("keyframe_s", [1.0, 0.1])
def test_imu_residuals_at_truth_are_far_below_the_noise(keyframe_s):
    """At the truth (exact increments, true states on WGS-84 with Earth rate, transport rate and
    Coriolis), during the three-axis vibration of lab-calibration at 1 kHz (coning, sculling):
    the rotation residual is a bounded, periodic discretisation remainder below 5e-8 rad per
    interval whatever its length (1% of the gyro quantization q/sqrt(12) = 3.4e-6 rad), the
    velocity residual below 1e-5 m/s per second of interval (a ~5e-6 m/s^2 = 0.5 ug sculling
    remainder), and every whitened residual below 0.15 sigma of the navigation-grade noise."""
    r = _truth_residuals(Trajectory.from_catalogue("lab-calibration"), 185.0, 6.0, 1000.0, keyframe_s, ARW_NAV, VRW_NAV)
    raw_rot = np.abs(r[:, 0:3]) * ARW_NAV * np.sqrt(keyframe_s)
    raw_vel = np.abs(r[:, 3:6]) * VRW_NAV * np.sqrt(keyframe_s)
    assert raw_rot.max() < 5e-8, raw_rot.max(axis=0)
    assert raw_vel.max() < 1e-5 * keyframe_s, raw_vel.max(axis=0)
    assert np.max(np.abs(r)) < 0.15, np.abs(r).max(axis=0)


@pytest.mark.xfail(
    strict=True,
    reason="known limit: the three-previous-sample coning/sculling terms leave ~8e-5 "
    "m/s^2 of rectified sculling (1.4 sigma of the navigation-grade VRW over 1 s; 1.7e-3 with one "
    "previous sample) of a 1 g / 1 deg 20 Hz motion at 200 Hz; at 400 Hz 5e-6",
)
def test_imu_residuals_at_truth_sculling_200hz():
    r = _truth_residuals(Trajectory.from_catalogue("sculling-lever-arm"), 5.0, 20.0, 200.0, 1.0, ARW_NAV, VRW_NAV)
    assert np.max(np.abs(r)) < 0.1, np.abs(r).max(axis=0)


# ----------------------------------------------------------------------------- measurement models
def test_body_rates_match_body_rate_module_and_finite_differences():
    """The vectorised compensated rate and its sensor Jacobian: with ``M = 0`` the rate is
    :func:`body_rate.rate` of the compensated window and ``G`` is minus
    :func:`body_rate.sensitivity` (all nine entries of ``M``); with ``M != 0`` the rate is
    that of :func:`compensation.compensator.compensate`'s increments and every column equals central
    differences of the rate (the map is exactly as written)."""
    from compensation import body_rate
    from compensation._smoother_factors import body_rates

    rng = np.random.default_rng(5)
    dtheta, _, dt, R = _synthetic(n=200, p=3)
    t = rng.uniform(0.05, 0.9, 4)
    loc = [body_rate.locate(tk, 0.0, dt, len(dtheta)) for tk in t]
    taps = np.array([body_rate.weights(x) for _, x in loc])
    win = np.array([f for f, _ in loc])[:, None] + np.arange(taps.shape[1])
    bg = rng.normal(0, 1e-5, (4, 3))
    K = rng.normal(0, 1e-5, (3, 3))
    w, G = body_rates(dtheta[win], R[win], taps, dt, bg, np.zeros((3, 3)), FULL_PAIRS, K)
    for k in range(4):
        dth = dtheta[win[k]] - bg[k] * dt - np.einsum("mjq,jq->mj", R[win[k]], K)
        np.testing.assert_allclose(w[k], body_rate.rate(dth, taps[k], dt), rtol=1e-13, atol=1e-15)
        D = body_rate.sensitivity(dth, R[win[k]], taps[k], dt, FULL_PAIRS, np.eye(3))
        np.testing.assert_allclose(G[k][:, [0, 1, 2] + list(range(6, 24))], -D, rtol=1e-13, atol=1e-15)
        assert np.all(G[k][:, 3:6] == 0.0)
    m = M_TEST[FULL_PAIRS[:, 0], FULL_PAIRS[:, 1]]
    w, G = body_rates(dtheta[win], R[win], taps, dt, bg, M_TEST, FULL_PAIRS, K)
    for k in range(4):
        dth, _ = compensate(dtheta[win[k]], np.zeros((len(win[k]), 3)), dt, bg[k], np.zeros(3), M_TEST, K, R[win[k]])
        np.testing.assert_allclose(w[k], body_rate.rate(dth, taps[k], dt), rtol=1e-13, atol=1e-15)
    for col, h in (
        [(c, 1e-6) for c in range(3)] + [(c, 1e-6) for c in range(6, 15)] + [(c, 1e-8) for c in range(15, 24)]
    ):

        def f(sign, col=col, h=h):
            bg2, m2, K2 = bg.copy(), m.copy(), K.copy()
            if col < 3:
                bg2[:, col] += sign * h
            elif col < 15:
                m2[col - 6] += sign * h
            else:
                K2.ravel()[col - 15] += sign * h
            return body_rates(dtheta[win], R[win], taps, dt, bg2, _matrix(m2), FULL_PAIRS, K2)[0]

        fd = (f(1.0) - f(-1.0)) / (2 * h)
        np.testing.assert_allclose(G[:, :, col], fd, rtol=1e-6, atol=1e-9 * np.abs(G[:, :, col]).max())


@pytest.mark.parametrize("kind", ["gnss_velocity", "gnss_position", "attitude", "barometer"])
def test_measurement_sensor_jacobian_matches_finite_differences(kind):
    """The whitened rows of an aiding measurement 33 samples after its keyframe, on a 1.8 m
    lever arm, against central differences of the whole chain (partial preintegration from
    the keyframe, compensated body rate at the measurement time from its window, model of
    the measurement model): the keyframe's gyro-bias columns and every gyro-error-matrix
    (scale factors and misalignments, at a non-zero ``M``) and K column agree to 1e-5 of the
    largest block entry (the rate noise term, which only
    re-weights, is zero here). The measurement is on an IMU epoch: between epochs the models'
    ``H`` leaves out the attitude dependence of the carry ``a_n tau`` (first order in ``tau``;
    0.7% of the bias columns of a velocity row at 0.3 samples here)."""
    from compensation import body_rate
    from compensation._smoother_factors import body_rates, imu_predict, measurement_factors

    dtheta, dv, dt, R = _synthetic()
    kf = np.array([0, 150, 400], dtype=np.int64)
    k_m, t_m = 183, 183 * dt
    q_idx, q_int = np.array([150, 183, 400]), np.array([0, 1, 1])
    first, x = body_rate.locate(t_m, 0.0, dt, len(dtheta))
    taps = body_rate.weights(x)[None]
    win = first + np.arange(taps.shape[1])[None]
    # positions on the flat Earth for the position rows (latitude in float64 resolves 1e-9 m,
    # too coarse for central differences of a 1e-9 m response)
    flat = kind in ("gnss_position", "barometer")
    earth = E.FlatEarth() if flat else E.WGS84
    pos = np.array([[10.0, -5.0, -100.0]]) if flat else np.array([[np.radians(45.0), np.radians(7.0), 100.0]])
    v = np.array([[3.0, -1.0, 0.2]])
    C = euler_to_dcm(np.array([[0.1, -0.2, 0.7]]))
    model = MODELS[kind]
    lever = np.array([[0.3, -0.5, 1.8]]) if model.lever_arm else np.zeros((1, 3))
    Rm = np.eye(model.dim)[None] * 1e-4

    def partial(bg, m, K):
        bgs, bas = np.tile(bg, (2, 1)), np.zeros((2, 3))
        pre = preintegrate(
            dtheta, dv, dt, R, kf, bgs, bas, _matrix(m), FULL_PAIRS, K, q_idx, q_int, 1e-12, 1e-8, False, True
        )
        return tuple(a[1:2] for a in pre[:6])

    def rows(bg, m, K):
        pm = partial(bg, m, K)
        w, G = body_rates(dtheta[win], R[win], taps, dt, bg[None], _matrix(m), FULL_PAIRS, K)
        return measurement_factors(
            model,
            earth,
            z,
            Rm,
            lever,
            np.array([t_m - k_m * dt]),
            pos,
            v,
            C,
            pm,
            np.array([(k_m - 150) * dt]),
            w,
            G,
            np.zeros(1),
            dv[k_m : k_m + 1] / dt,
        )

    bg, m = np.array([1e-6, -2e-6, 3e-6]), M_TEST[FULL_PAIRS[:, 0], FULL_PAIRS[:, 1]]
    K = np.array([[-1e-5, 2e-7, 1e-7], [-2e-5, 1e-7, -3e-7], [-1.5e-5, 5e-8, 2e-7]])
    # a measurement near the prediction (the residual models are linearised at small errors)
    pos_k, v_k, C_k = imu_predict(earth, pos, v, C, *partial(bg, m, K)[:5], np.array([(k_m - 150) * dt]))
    if kind == "gnss_position":
        z = pos_k + C_k[0] @ lever[0] + np.array([0.01, -0.02, 0.01])
    elif kind == "barometer":
        z = -pos_k[:, 2:] + 0.01
    elif kind == "attitude":
        z = rotvec_to_dcm(np.array([[1e-6, -2e-6, 5e-7]])) @ C_k
    else:
        z = v_k + np.array([[0.01, -0.02, 0.01]])
    Ax, As, _ = rows(bg, m, K)
    an = np.concatenate([Ax[0][:, 9:12], As[0]], axis=1)
    fd = np.empty_like(an)
    for col in range(an.shape[1]):
        h = 1e-6 if col < 12 else 1e-8

        def r(sign, col=col, h=h):
            bg2, m2, K2 = bg.copy(), m.copy(), K.copy()
            if col < 3:
                bg2[col] += sign * h
            elif col < 12:
                m2[col - 3] += sign * h
            else:
                K2.ravel()[col - 12] += sign * h
            return rows(bg2, m2, K2)[2][0]

        fd[:, col] = (r(1.0) - r(-1.0)) / (2 * h)
    assert an.shape[1] == 3 + 9 + 9
    for blk in (slice(0, 3), slice(3, 6), slice(6, 12), slice(12, 21)):
        scale = np.abs(an[:, blk]).max()
        assert scale > 0.0
        assert np.abs(fd[:, blk] - an[:, blk]).max() < 1e-5 * scale, (blk, fd[:, blk], an[:, blk])


# ----------------------------------------------------------------------------- solver pieces
@pytest.fixture(scope="module")
def short_gnss_record():
    cfg = _nav_grade(200.0, amplified=True)
    srcs = [AidingSource("gnss_position", 1.0, 0.3), AidingSource("gnss_velocity", 1.0, 0.01)]
    imu, meas, R_truth = _record("sculling-lever-arm", cfg, 0, 12.0, srcs)
    return cfg, imu, meas, R_truth


@pytest.fixture(scope="module")
def short_gnss_run(short_gnss_record):
    cfg, imu, meas, R_truth = short_gnss_record
    sm = BatchSmoother(_smoother_config(cfg, sigma_K0_s2=1e-4), E.WGS84)
    init = NavState(imu.t[0], imu.pos[0], imu.v_n[0], imu.C_nb[0])
    res = sm.run(imu, meas, init, regressors=R_truth)
    return sm, res


def test_gyro_error_options_are_nested_models(short_gnss_record):
    """``gyro_errors`` "none" < "scale_factor" < "full" are nested least-squares models with the
    same priors on their shared variables (an extra entry at zero costs nothing), so the final
    cost cannot rise with the larger model; the variables and the reported matrix follow the
    option (entries not estimated are exactly zero, with zero sigma)."""
    cfg, imu, meas, R_truth = short_gnss_record
    init = NavState(imu.t[0], imu.pos[0], imu.v_n[0], imu.C_nb[0])
    cost = []
    for option in ("none", "scale_factor", "full"):
        sm = BatchSmoother(_smoother_config(cfg, sigma_K0_s2=1e-4, gyro_errors=option), E.WGS84)
        res = sm.run(imu, meas, init, regressors=R_truth)
        pairs = GYRO_ERRORS[option]
        assert [n for n in res.state_names if n.startswith("M_")] == [f"M_{'xyz'[i]}{'xyz'[j]}" for i, j in pairs]
        mask = np.zeros((3, 3), dtype=bool)
        for i, j in pairs:
            mask[i, j] = True
        assert np.all(res.sensor_hat["gyro_matrix"][~mask] == 0.0) and np.all(
            res.sensor_sigma["gyro_matrix"][~mask] == 0.0
        )
        assert np.all(res.sensor_sigma["gyro_matrix"][mask] > 0.0)
        np.testing.assert_array_equal(res.sensor_hat["gyro_scale_factor"], np.diag(res.sensor_hat["gyro_matrix"]))
        cost.append(res.chi2)
    # no misalignments in this record: the costs agree to the convergence tolerance
    assert cost[2] <= cost[1] * (1 + 1e-6) and cost[1] <= cost[0] * (1 + 1e-6), cost


@pytest.mark.slow
def test_lab_calibration_misalignments_lower_chi2_far_beyond_their_dof():
    """On lab-calibration (the runner's cases) the 0.1" attitude reference resolves the
    preset's 3-5" gyro axis misalignments: the six extra entries of ``gyro_errors="full"``
    lower the final chi2 by more than 6 + 5 sqrt(12) (the chi-square(6) mean plus five of its
    sigmas, what six parameters without signal would take) on every seed."""
    from dataclasses import replace

    from ins_sim.app import estimation

    for sc, *rest in _scenario_cases("lab-calibration"):
        chi2 = {}
        for option in ("scale_factor", "full"):
            opts = MappingProxyType({"gyro_errors": option})
            chi2[option] = estimation.run_estimator("smoother", replace(sc, smoother_options=opts), *rest).chi2
        assert chi2["scale_factor"] - chi2["full"] > 6.0 + 5.0 * np.sqrt(12.0), chi2


def test_chain_marginals_equal_dense_inverse(short_gnss_run):
    """The square-root marginal recursion equals the dense covariance ``R^-1 R^-T`` from a dense
    QR of the whole whitened Jacobian (entries compared as correlations, to 1e-6)."""
    sm, _ = short_gnss_run
    A, _ = sm.last_graph.jacobian()
    Rd = np.linalg.qr(A, mode="r")
    Ri = np.linalg.inv(Rd)
    cov = Ri @ Ri.T
    keys = [gtsam.symbol("x", i) for i in range(len(sm.keyframe_indices))]
    s_key = gtsam.symbol("s", 0)
    dims = dict.fromkeys(keys, 15)
    dims[s_key] = sm.n_s
    P_x, P_s = chain_marginals(sm.last_bayes_net, keys, s_key, dims)

    # column order of jacobian(): gtsam orders the variables by key (s before x)
    def close(P, ref):
        d = np.sqrt(np.diag(ref))
        assert np.max(np.abs(P - ref) / np.outer(d, d)) < 1e-6

    close(P_s, cov[: sm.n_s, : sm.n_s])
    for i in (0, len(keys) // 2, len(keys) - 1):
        close(P_x[i], cov[sm.n_s + 15 * i : sm.n_s + 15 * (i + 1), sm.n_s + 15 * i : sm.n_s + 15 * (i + 1)])


def test_result_structure_and_convergence(short_gnss_run):
    sm, res = short_gnss_run
    assert res.method == "smoother"
    assert res.K_hat.shape == (3, 3) and res.K_cov.shape == (9, 9)
    assert res.nav_sigma.shape == (len(sm.keyframe_indices), 9)
    assert np.all(np.diff(sm.cost_history) <= 0.0)
    assert res.dof > 0 and np.isfinite(res.chi2)


def test_config_validation():
    with pytest.raises(ValueError, match="keyframe_interval_s"):
        SmootherConfig(keyframe_interval_s=0.0)
    with pytest.raises(ValueError, match=r"arw_rad_per_sqrt_s = 0\.0: must be > 0 for the smoother"):
        SmootherConfig(priors=EstimatorPriors(arw_rad_per_sqrt_s=0.0))
    with pytest.raises(ValueError, match="dynamic_error"):
        SmootherConfig(dynamic_error="elastic")
    with pytest.raises(ValueError, match="gyro_errors"):
        SmootherConfig(gyro_errors="diagonal")
    with pytest.raises(ValueError, match="coning"):
        SmootherConfig(coning=True)
    with pytest.raises(ValueError, match="sigma_gyro_matrix0"):
        EstimatorPriors(sigma_gyro_matrix0=0.0)
    with pytest.raises(ValueError, match=r"sigma_gyro_matrix0 = .*3x3 table"):
        EstimatorPriors(sigma_gyro_matrix0=((1e-5, 1e-5), (1e-5, 1e-5)))
    with pytest.raises(ValueError, match=r"sigma_accel_bias0_m_per_s2 = .*three numbers"):
        EstimatorPriors(sigma_accel_bias0_m_per_s2=(1e-4, 1e-4))
    assert EstimatorPriors(sigma_accel_bias0_m_per_s2=2e-4).sigma_accel_bias0_m_per_s2 == (2e-4, 2e-4, 2e-4)


# ----------------------------------------------------------------------------- statistics over seeds
GNSS_SEEDS = list(range(12)) if FULL else [0, 1, 2]
GNSS_T = 120.0 if FULL else 60.0


SF_PRIOR = 5e-6  # gyro scale-factor prior, and the spread it is drawn with per seed
ATT0, VEL0, POS0 = 2e-5, 0.01, 0.3  # initial-state prior sigmas, and the error drawn per seed
#: K prior: K1 far wider than the physics (1e-5 s^2 amplified); the rigid cross terms K2, K3
#: (``theta K1``) the preset's largest dither-axis misalignment (20") times it, as the runner's
#: priors set them (:meth:`compensation.priors.EstimatorPriors.from_sensor_config`)
K1_PRIOR = 1e-4
K_CROSS_PRIOR = 20.0 * ARCSEC * K1_PRIOR


def _gnss_runs(keyframe_s=1.0, dynamic_error="rigid"):
    """Monte Carlo over the priors: every quantity with a prior (initial state, turn-on biases,
    gyro scale factors) is drawn per seed from that prior, so that the spread of K across seeds
    can be compared with the reported sigma (a fixed confounder with a wide prior would make
    sigma larger than the spread). K itself is fixed by physics (priors :data:`K1_PRIOR`,
    :data:`K_CROSS_PRIOR`, wider than it)."""
    srcs = [AidingSource("gnss_position", 1.0, 0.3), AidingSource("gnss_velocity", 1.0, 0.01)]
    out = []
    for seed in GNSS_SEEDS:
        draw = np.random.default_rng(20_000 + seed)
        cfg = _nav_grade(200.0, amplified=True, sf_ppm=draw.normal(0.0, SF_PRIOR * 1e6, 3))
        imu, meas, R_truth = _record("sculling-lever-arm", cfg, seed, GNSS_T, srcs)
        a = cfg.accels[0]
        sc = _smoother_config(
            cfg,
            sigma_K0_s2=K1_PRIOR,
            sigma_K0_cross_s2=K_CROSS_PRIOR,
            keyframe_interval_s=keyframe_s,
            dynamic_error=dynamic_error,
            sigma_gyro_matrix0=SF_PRIOR,
            sigma_attitude0_rad=ATT0,
            sigma_velocity0_m_per_s=VEL0,
            sigma_position0_m=POS0,
            sigma_gyro_bias0_rad_per_s=cfg.gyros[0].bias_repeatability_deg_per_h * np.pi / 180 / 3600,
            sigma_accel_bias0_m_per_s2=np.hypot(a.bias_repeatability_ug, a.bias_instability_ug) * UG,
        )
        C0 = rotvec_to_dcm(-draw.normal(0.0, ATT0, 3)) @ imu.C_nb[0]
        pos0 = E.ned_to_lla(draw.normal(0.0, POS0, 3), imu.pos[0])
        init = NavState(imu.t[0], pos0, imu.v_n[0] + draw.normal(0.0, VEL0, 3), C0)
        sm = BatchSmoother(sc, E.WGS84)
        out.append(sm.run(imu, meas, init, regressors=R_truth if dynamic_error else None))
    return out


@pytest.fixture(scope="module")
def gnss_runs():
    return _gnss_runs()


def _observable(res):
    """The coefficients the data determine: posterior sigma below 0.3 of the prior's."""
    return res.K_sigma < 0.3 * np.array([K1_PRIOR, K_CROSS_PRIOR, K_CROSS_PRIOR])


@pytest.mark.slow
def test_gnss_amplified_K_within_2_sigma_and_spread_matches_sigma(gnss_runs):
    """sculling-lever-arm, K amplified, GNSS 1 Hz; truth regressors (the measured ones are
    judged separately: :func:`test_lab_calibration_K1_from_measured_regressors` and the
    scenario tests below). K within 2 sigma for
    >= 90% of coefficient-seed pairs; with >= 10 seeds, the spread of the data-determined
    coefficients across seeds agrees with the reported sigma within 30%. (With the cross
    terms' prior at K1's, 1e-4 s^2, K2 of gyro y wanders to +-6e-5 s^2, six times K1x, and
    K1x's sigma, linearised there, grows with it, 5e-8 to 2e-7 s^2 across seeds (correlation
    0.997): its spread is then 0.42 of the mean sigma.)"""
    z = np.array([(r.K_hat - r.K_true) / r.K_sigma for r in gnss_runs])
    assert np.mean(np.abs(z) < 2.0) >= 0.9, z
    obs = np.all([_observable(r) for r in gnss_runs], axis=0)
    assert obs[0, 0]  # K1 of the vibrating gyro is determined by the data
    if len(gnss_runs) >= 10:
        K = np.array([r.K_hat for r in gnss_runs])
        sig = np.mean([r.K_sigma for r in gnss_runs], axis=0)
        ratio = K.std(axis=0, ddof=1)[obs] / sig[obs]
        assert np.all(np.abs(ratio - 1.0) < 0.3), ratio


@pytest.mark.slow
def test_chi2_matches_dof_and_grows_without_K(gnss_runs):
    """Pooled over seeds, chi2/dof within 3 sigma of its chi-square spread and of a few percent
    of 1 with the right model; leaving K out raises it by more than 50%."""
    chi2 = sum(r.chi2 for r in gnss_runs)
    dof = sum(r.dof for r in gnss_runs)
    assert abs(chi2 / dof - 1.0) < max(3.0 * np.sqrt(2.0 / dof), 0.03) + 0.05, chi2 / dof
    no_k = _gnss_runs(dynamic_error=None)
    chi2_nk = sum(r.chi2 for r in no_k)
    assert chi2_nk / dof > 1.5 * chi2 / dof, (chi2_nk / dof, chi2 / dof)


@pytest.mark.slow
def test_keyframe_spacing_does_not_bias_K(gnss_runs):
    """1 s and 0.1 s keyframes give K estimates that agree within their sigma."""
    fine = _gnss_runs(keyframe_s=0.1)
    for a, b in zip(gnss_runs, fine, strict=True):
        obs = _observable(a)
        assert np.all(np.abs(a.K_hat - b.K_hat)[obs] < a.K_sigma[obs]), (a.K_hat, b.K_hat)


LAB_SEEDS = list(range(10)) if FULL else [0]
LAB_T = 240.0 if FULL else 60.0


@pytest.mark.slow
def test_lab_calibration_K_within_2_sigma():
    """lab-calibration at 1 kHz, attitude reference 100 Hz (0.1"), zero velocity 10 Hz; truth
    regressors. Reduced: the first segment (x vibration), K1 of gyro x; full: 240 s, 10 seeds."""
    cfg = _nav_grade(1000.0)
    srcs = [AidingSource("attitude", 100.0, 0.1 * ARCSEC), AidingSource("zupt", 10.0, 1e-3)]
    z = []
    for seed in LAB_SEEDS:
        imu, meas, R_truth = _record("lab-calibration", cfg, seed, LAB_T, srcs)
        sm = BatchSmoother(_smoother_config(cfg), E.WGS84)
        res = sm.run(imu, meas, NavState(imu.t[0], imu.pos[0], imu.v_n[0], imu.C_nb[0]), regressors=R_truth)
        zz = (res.K_hat - res.K_true) / res.K_sigma
        z.append(zz if FULL else zz[0, :1])
    z = np.array(z)
    assert np.mean(np.abs(z) < 2.0) >= 0.9, z


def test_runner_gives_both_estimators_one_priors_object():
    """The runner builds the priors once from the sensor specification and both estimators hold
    that object; the scenario's ``[ekf]`` sets the gyro error model and its priors for both
    (lab-calibration: the full matrix), the EKF's own options only for the EKF; the dynamic-error
    model and the coning algorithm come from the sensors and the scenario, and an option table
    that sets them is refused."""
    from dataclasses import replace
    from types import SimpleNamespace

    from compensation.priors import gyro_matrix_magnitude
    from ins_sim.app import estimation
    from ins_sim.app.scenario import load_scenario

    sc = load_scenario("lab-calibration")
    imu = SimpleNamespace(metadata={"dynamic_error_model": "rigid"})
    priors = estimation.estimator_priors(sc)
    ekf, sm = estimation.ekf_config(sc, imu, priors), estimation.smoother_config(sc, imu, priors)
    assert ekf.priors is not priors and ekf.priors == sm.priors  # [ekf] sigma_gyro_matrix0 on both
    assert ekf.priors.sigma_gyro_matrix0 == ((1e-4,) * 3,) * 3 and ekf.gyro_errors == sm.gyro_errors == "full"
    assert (ekf.dynamic_error, ekf.coning) == (sm.dynamic_error, sm.coning) == ("rigid", "two-sample")
    bare = replace(sc, ekf_options=MappingProxyType({"propagation_samples": 40}))
    ekf, sm = estimation.ekf_config(bare, imu, priors), estimation.smoother_config(bare, imu, priors)
    assert ekf.priors is priors and sm.priors is priors and ekf.propagation_samples == 40
    assert priors.sigma_gyro_matrix0 == gyro_matrix_magnitude(sc.sensor_config().gyros)
    for key, value in (("coning", "none"), ("dynamic_error", "flexible_printed")):
        with pytest.raises(ValueError, match=f"{key} = .*set by"):
            estimation.ekf_config(replace(sc, ekf_options=MappingProxyType({key: value})), imu, priors)


def test_lab_calibration_K1_from_measured_regressors():
    """The smoother's own regressors (from the output compensated for its dynamic error, one
    fixed-point step) recover K1 of the vibrated gyro within 2% and 3 sigma on the first 20 s
    of lab-calibration; from raw output the (f/f_n)^2 inflation biases it by ~7%."""
    from ins_sim.core.units import DEG_PER_SQRT_H

    imu, ms, _, cfg = lab_record(0, 20.0)
    g = cfg.gyros[0]
    priors = EstimatorPriors(
        arw_rad_per_sqrt_s=g.arw_deg_per_sqrt_h * DEG_PER_SQRT_H,
        gyro_quantum_rad=g.scale_factor_arcsec_per_pulse * ARCSEC,
        sigma_gyro_bias0_rad_per_s=3 * 0.005 * np.pi / 180 / 3600,
    )
    sm = BatchSmoother(SmootherConfig(priors=priors), E.WGS84)
    res = sm.run(imu, ms, NavState(0.0, imu.pos[0], imu.v_n[0], imu.C_nb[0]))
    k_true, k_hat, k_sig = res.K_true[0, 0], res.K_hat[0, 0], res.K_sigma[0, 0]
    assert abs(k_hat - k_true) < 0.02 * abs(k_true), (k_hat, k_true)
    assert abs(k_hat - k_true) < 3 * k_sig, (k_hat, k_true, k_sig)


# ----------------------------------------------------------------------------- scenarios over seeds
SCENARIO_SEEDS = list(range(10)) if FULL else [0, 1]


@functools.cache
def _scenario_cases(name, unit_population=False, gyro_readout=None):
    """The calibration windows of ``name`` as the runner's stages make them
    (``ins_sim.app.runner``: ``simulate``, ``simulate_aiding``, the window with its
    margin, the true initial state), the scenario seed replaced per run: ``[(sc, cal, meas,
    initial, earth)]``; reduced: ``[quick]`` windows at the scenario's own nav rate.
    ``unit_population``: each seed simulates another unit of the preset
    (``Scenario.with_unit_draw``), the estimators tuned from the nominal scenario ``sc``.
    ``gyro_readout``: the sensors' ``triad.gyro_readout`` in place of the scenario's."""
    from dataclasses import replace

    from ins_sim.app import simulation
    from ins_sim.app.scenario import load_scenario

    base = load_scenario(name)
    out = []
    for seed in SCENARIO_SEEDS:
        sc = load_scenario(name, quick=not FULL).with_seed(100 + seed)
        sc = replace(sc, nav_rate_hz=base.nav_rate_hz)
        if gyro_readout is not None:
            sc = replace(
                sc, sensor_overrides=MappingProxyType({**sc.sensor_overrides, "triad.gyro_readout": gyro_readout})
            )
        traj = simulation.trajectory_of(sc)
        unit = sc.with_unit_draw(np.random.default_rng([seed, 11])) if unit_population else sc
        imu, _ = simulation.simulate(unit, False, traj)
        meas = simulation.simulate_aiding(sc, traj, traj.earth)
        cal, k0 = simulation.calibration_window(sc, imu)
        out.append((sc, cal, meas, simulation.true_state(imu, k0), traj.earth))
    return tuple(out)


@functools.cache
def _scenario_runs(name, estimator="smoother", unit_population=False, gyro_readout=None):
    """``estimator`` as the runner runs it (:func:`ins_sim.app.estimation.run_estimator`: the priors
    of the sensor specification, the scenario's ``[ekf]`` gyro error model for both estimators,
    measured regressors with the fixed-point pass) on :func:`_scenario_cases`."""
    from ins_sim.app import estimation

    return tuple(
        estimation.run_estimator(estimator, sc, *rest)
        for sc, *rest in _scenario_cases(name, unit_population, gyro_readout)
    )


def _seed_statistics(runs):
    """Normalised K errors (seeds, 3, p) and spread across seeds over the mean sigma (3, p)."""
    z = np.array([(r.K_hat - r.K_true) / r.K_sigma for r in runs])
    K = np.array([r.K_hat for r in runs])
    return z, K.std(axis=0, ddof=1) / np.mean([r.K_sigma for r in runs], axis=0)


def _determined(runs):
    """(3, p): the coefficients determined to 10% (sigma below a tenth of |K|) on every run."""
    return np.all([r.K_sigma < 0.1 * np.abs(r.K_true) for r in runs], axis=0)


def _post_fit_nis_below_dim(runs):
    """Post-fit NIS: its mean per kind is ``dim - influence`` (module docstring of the smoother),
    so below the kind's dimension up to the chi-square spread of the mean, and not far below
    (the influences sum to the number of variables, a small share of the rows)."""
    for kind in runs[0].nis:
        q, d = np.concatenate([r.nis[kind] for r in runs]), MODELS[kind].dim
        assert np.all(q >= 0.0)
        assert d - 0.5 < q.mean() < d + 3.0 * np.sqrt(2.0 * d / len(q)), (kind, q.mean(), len(q))


_SCULLING_ONE_UNIT = pytest.mark.xfail(
    FULL,
    strict=True,
    reason="one unit, not a population: full size (10 seeds, "
    "60 s) all pairs within 2 sigma, but K1x is off by +1.2 to +2.5e-7 s^2 (0.7-1.4%, "
    "z 0.8-1.75) on every seed, the EKF by as much, so its spread is 0.29 of sigma: the "
    "unit's fixed 50 ppm accelerometer z scale factor is 49 ug of z bias under gravity, "
    "which a K1x error's rectified vertical force mimics; with the unit drawn per seed "
    "(the unit-population case) the truth is a draw from the prior",
)


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, unit_population",
    [
        pytest.param("sculling-lever-arm-amplified", False, marks=_SCULLING_ONE_UNIT),
        pytest.param("sculling-lever-arm-amplified", True, id="sculling-lever-arm-amplified-unit-population"),
    ],
)
def test_scenario_K_within_2_sigma_over_seeds(name, unit_population):
    """K on the shipped scenarios, estimated regressors: K within 2 sigma for
    >= 90% of the coefficient-seed pairs; with >= 10 seeds (INS_SIM_FULL=1) the spread of the
    data-determined coefficients across seeds within 30% of the reported sigma; chi2/dof within
    its chi-square spread and a few percent of 1, and the post-fit NIS per kind
    consistent with the model."""
    runs = _scenario_runs(name, "smoother", unit_population)
    z, ratio = _seed_statistics(runs)
    assert np.mean(np.abs(z) < 2.0) >= 0.9, z
    chi2, dof = sum(r.chi2 for r in runs), sum(r.dof for r in runs)
    assert abs(chi2 / dof - 1.0) < 3.0 * np.sqrt(2.0 / dof) + 0.05, chi2 / dof
    _post_fit_nis_below_dim(runs)
    if len(runs) >= 10:
        det = _determined(runs)
        assert np.any(det)
        assert np.all(np.abs(ratio[det] - 1.0) < 0.3), ratio


def _rms_at_common_epochs(ekf, sm, dt):
    """RMS of the 3-D attitude (rad) and position (m) errors of the smoothed keyframes and of
    the EKF's filtered solution at the same epochs (the keyframes the EKF also reports)."""
    te, ts = ekf.nav_errors.t, sm.nav_errors.t
    idx = np.clip(np.searchsorted(te, ts - 0.5 * dt), 0, len(te) - 1)
    common = np.abs(te[idx] - ts) < 0.5 * dt
    assert common.sum() >= 0.8 * len(ts), (common.sum(), len(ts))
    i = idx[common]

    def rms(x):
        return float(np.sqrt(np.mean(np.sum(x**2, axis=1))))

    return (
        rms(ekf.nav_errors.phi_n[i]),
        rms(sm.nav_errors.phi_n[common]),
        rms(ekf.nav_errors.dpos_n[i]),
        rms(sm.nav_errors.dpos_n[common]),
    )


@pytest.mark.slow
def test_smoother_beats_ekf_on_sculling_lever_arm_amplified():
    """The smoother against the EKF on the same data (the runner's stages, :func:`_scenario_cases`):
    the median over seeds of the smoother's ``|K1x_hat - K1x|`` is no larger than the EKF's,
    and the RMS over seeds and epochs of its smoothed attitude and position errors is below
    that of the EKF's filtered solution at the same epochs (the start-edge rotation matters
    here: docs/decisions.md D32)."""
    name = "sculling-lever-arm-amplified"
    ekf, sm = _scenario_runs(name, "ekf"), _scenario_runs(name)
    dt = _scenario_cases(name)[0][1].dt
    k_err = np.array([[abs(r.K_hat[0, 0] - r.K_true[0, 0]) for r in runs] for runs in (ekf, sm)])
    assert np.median(k_err[1]) <= np.median(k_err[0]), k_err
    figs = np.array([_rms_at_common_epochs(e, s, dt) for e, s in zip(ekf, sm, strict=True)])  # (seeds, 4)
    pooled = np.sqrt(np.mean(figs**2, axis=0))
    assert pooled[1] < pooled[0], ("attitude", figs[:, :2])
    assert pooled[3] < pooled[2], ("position", figs[:, 2:])


@pytest.mark.slow
def test_start_edge_rotation_and_end_cut():
    """Record edges (module docstring of the smoother), sculling x100, estimated regressors:
    the edge rotation of the vibrated gyro x is resolved (sigma below a third of it) and
    within 3 sigma of the true dynamic error of the first ``FIR_HALF_LENGTH`` intervals,
    which the held regressors leave uncompensated (-470 urad on one seed); the roll of the
    keyframes after the first then has no offset (mean within 3 of its sigma); the keyframes
    end ``FIR_HALF_LENGTH`` intervals before the record, and a measurement after that is
    rejected."""
    from compensation.regressors import FIR_HALF_LENGTH as L
    from ins_sim.app import estimation

    name = "sculling-lever-arm-amplified"
    cases = _scenario_cases(name)
    for (_, cal, *_), res in zip(cases, _scenario_runs(name), strict=True):
        true_edge = cal.dyn_error[:L].sum(axis=0)
        edge, sig = res.sensor_hat["edge_rotation_rad"], res.sensor_sigma["edge_rotation_rad"]
        assert sig[0] < abs(true_edge[0]) / 3.0, (sig, true_edge)
        assert abs(edge[0] - true_edge[0]) < 3.0 * sig[0], (edge, true_edge, sig)
        roll = res.nav_errors.phi_n[1:] @ cal.C_nb[0][:, 0]  # about body x at the start
        assert abs(roll.mean()) < 3.0 * res.nav_sigma[1:, 0].mean(), (roll.mean(), res.nav_sigma[1:, 0].mean())
        assert abs(res.nav_errors.t[-1] - cal.t[cal.n_intervals - L]) < 1e-9
    sc, cal, meas, init, earth = cases[-1]
    late = Measurement("gnss_velocity", float(cal.t[-1]), cal.v_n[-1], np.eye(3) * 1e-4)
    res = estimation.run_estimator("smoother", sc, cal, list(meas) + [late], init, earth)
    assert len(res.rejected) == 1 and res.rejected[0][:2] == (late.t, "gnss_velocity")


@pytest.mark.slow
def test_lab_calibration_spread_matches_sigma():
    """K on ``lab-calibration`` (the runner's stages, estimated regressors): K
    within 2 sigma for >= 90% of the coefficient-seed pairs and, with >= 10 seeds, the spread
    of the determined coefficients within 30% of the reported sigma (the profile's tones are
    off integer Hz, see the trajectory; at integer Hz the remainders repeat and the spread is
    0.38-1.49). Reduced (the x segment, 20 s, two seeds, too few pairs for a 90%
    rule): K1 of the vibrated gyro x, the one coefficient determined there, within 3 sigma on
    each seed (the still gyros' K1, half determined there, reach -3.3 sigma)."""
    runs = _scenario_runs("lab-calibration", "smoother")
    z, ratio = _seed_statistics(runs)
    det = _determined(runs)
    assert det[0, 0]
    if len(runs) < 10:
        assert np.all(np.abs(z[:, 0, 0]) < 3.0), z[:, 0, 0]
        return
    assert np.mean(np.abs(z) < 2.0) >= 0.9, z
    assert np.all(np.abs(ratio[det] - 1.0) < 0.3), ratio


@pytest.mark.slow
def test_lab_calibration_chi2_matches_dof_with_white_remainders():
    """chi2 on ``lab-calibration``, the same motion and noise read out two ways. The
    smoother's quantization model is white ``q^2/12`` (module docstring of the smoother). With
    the dither-subtracted readout (``triad.gyro_readout = "randomised"``) the remainders are
    white: chi2/dof within its chi-square spread and a few percent of 1, post-fit NIS
    consistent, and K right: with >= 10 seeds the normalised errors of the determined K1
    (sum of squares over seeds) inside the chi-square 99% interval and >= 90% of all pairs
    within 2 sigma; reduced, K1 of the vibrated gyro x within 3 sigma (the still gyros' K1,
    half determined on the x segment, read +8 sigma there: their regressors are then
    differentiated readout noise, errors in variables). With the shipped readout the still
    east gyro holds one remainder for seconds, which the white model over-counts: chi2/dof
    below 1 by far more than its spread (0.85 at full size, 0.66-0.71 reduced; the K
    statistics are unaffected, :func:`test_lab_calibration_spread_matches_sigma`)."""
    from scipy import stats

    white = _scenario_runs("lab-calibration", "smoother", gyro_readout="randomised")
    chi2, dof = sum(r.chi2 for r in white), sum(r.dof for r in white)
    assert abs(chi2 / dof - 1.0) < 3.0 * np.sqrt(2.0 / dof) + 0.05, chi2 / dof
    _post_fit_nis_below_dim(white)
    z, _ = _seed_statistics(white)
    if len(white) < 10:
        assert np.all(np.abs(z[:, 0, 0]) < 3.0), z[:, 0, 0]
    else:
        det = _determined(white)
        q, n = float(np.sum(z[:, det] ** 2)), int(z[:, det].size)
        assert stats.chi2.ppf(0.005, n) < q < stats.chi2.ppf(0.995, n), (q, n)
        assert np.mean(np.abs(z) < 2.0) >= 0.9, z
    shipped = _scenario_cases("lab-calibration")[0][0]
    assert load_sensor_config(shipped.sensor_preset, overrides=shipped.sensor_overrides).gyro_readout == "carried"
    carried = _scenario_runs("lab-calibration", "smoother")
    chi2_c, dof_c = sum(r.chi2 for r in carried), sum(r.dof for r in carried)
    assert chi2_c / dof_c < 1.0 - 10.0 * np.sqrt(2.0 / dof_c), chi2_c / dof_c
