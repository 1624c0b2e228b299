"""Augmented EKF: regressors against closed forms, K recovery on a lab calibration against
truth (with the truth-regressor ablation), the compensator, and bad-input handling."""

import itertools
import os

import numpy as np
import pytest

from compensation.compensator import compensate
from compensation.config import EkfConfig
from compensation.ekf import AugmentedEkf, FilterDivergence
from compensation.measurements import AidingSource, Measurement, simulate
from compensation.priors import EstimatorPriors
from compensation.regressors import differentiator_gain, measured_regressors, rate_derivatives, truth_regressors
from ins_sim.core import earth as E
from ins_sim.core.imu_data import ImuData
from ins_sim.core.nav_state import NavState
from ins_sim.core.units import ARCSEC, DEG_PER_SQRT_H
from ins_sim.sensors.config import load_sensor_config
from ins_sim.sensors.triad import SensorTriad
from trajectories import Trajectory

from lab_data import lab_record, table_record

FULL = os.environ.get("INS_SIM_FULL") == "1"
RATE = 1000.0


def test_differentiator_gain_is_flat_in_band_and_suppressed_above():
    f = np.linspace(1e-3, 0.22, 200)
    assert np.abs(differentiator_gain(f) - 1.0).max() < 6e-3
    assert np.abs(differentiator_gain(np.linspace(0.36, 0.5, 50))).max() < 0.05
    # the same on data: exact increments of a tone, against its closed-form acceleration
    dt, w, a = 1e-3, 2 * np.pi * 97.0, 0.01
    t = dt * np.arange(2001)
    # rate a w sin(w t): exact increments a (cos w t_k - cos w t_k+1), acceleration a w^2 cos(w t)
    dtheta = (a * np.cos(w * t[:-1]) - a * np.cos(w * t[1:]))[:, None] * np.ones(3)
    w1 = rate_derivatives(dtheta, dt)[0]
    exact = a * w**2 * np.cos(w * t)
    core = slice(40, -40)
    gain = differentiator_gain(np.array([97.0 * dt]))[0]
    assert np.allclose(w1[core, 0], gain * exact[core], rtol=0, atol=1e-9 * a * w**2)


def test_output_range_matches_a_direct_computation():
    from compensation.ekf import output_range

    d = np.random.default_rng(3).normal(size=(200, 3))
    angle = np.concatenate([np.zeros((1, 3)), np.cumsum(d, axis=0)])
    for before, after in ((10, 0), (7, 0), (16, 16), (0, 5), (3, 8)):
        direct = np.array([np.ptp(angle[max(0, k - before) : k + after + 1], axis=0) for k in range(len(angle))])
        assert np.allclose(output_range(d, before, after), direct, rtol=0, atol=1e-12), (before, after)


def _lab_priors(cfg, **kw) -> EstimatorPriors:
    """Priors for the rate-table records: the preset's ARW and pulse, a 3 x 0.005 deg/h gyro bias."""
    g = cfg.gyros[0]
    return EstimatorPriors(
        arw_rad_per_sqrt_s=g.arw_deg_per_sqrt_h * DEG_PER_SQRT_H,
        gyro_quantum_rad=g.scale_factor_arcsec_per_pulse * ARCSEC,
        sigma_gyro_bias0_rad_per_s=3 * 0.005 * np.pi / 180 / 3600,
        **kw,
    )


def _ekf(cfg) -> AugmentedEkf:
    return AugmentedEkf(EkfConfig(priors=_lab_priors(cfg), dynamic_error="rigid", gyro_errors="full"), E.WGS84)


def test_w1_noise_variance_matches_monte_carlo():
    """The noise of the w1 estimate from quantized increments with angle random walk, under
    vibration (tens of pulses per interval: independent remainders), against its closed form."""
    from compensation.regressors import w1_noise_variance

    rng = np.random.default_rng(4)
    dt, q, arw, n = 1e-3, 1.2e-5, 3e-6, 200_000
    true = np.cumsum(rng.normal(0.0, 30.0 * q, n + 1))
    angles = true + np.concatenate([[0.0], np.cumsum(rng.normal(0.0, arw * np.sqrt(dt), n))])
    d_meas = np.diff(np.floor(angles / q) * q)
    d_true = np.diff(true)
    w_meas = rate_derivatives(np.stack([d_meas] * 3, axis=1), dt)[0][:, 0]
    w_true = rate_derivatives(np.stack([d_true] * 3, axis=1), dt)[0][:, 0]
    err = (w_meas - w_true)[100:-100]
    assert abs(err.var() / w1_noise_variance(dt, q, arw) - 1.0) < 0.03


def test_raw_output_overstates_the_regressor_by_the_transmissibility():
    """The gyro output carries the dynamic error itself: for a tone its rate is
    omega (1 - K1 W^2), so regressors from raw output are too large by -K1 W^2 = (f/f_n)^2."""
    imu, _, cat, cfg = lab_record(0, 6.0, {"gyro.arw_deg_per_sqrt_h": 0.0, "gyro.scale_factor_arcsec_per_pulse": 0.01})
    axes = np.array(imu.metadata["sensor_truth"]["gyro_axes_b"])
    Rm = measured_regressors("rigid", axes, imu.dtheta_b, imu.dt)
    Rt = truth_regressors("rigid", axes, cat("omega_dot_ib_b"), cat("omega_ddot_ib_b"), cat("omega_dddot_ib_b"), imu.dt)
    a, b = np.cumsum(Rm[:, 0, 0])[200:-200], np.cumsum(Rt[:, 0, 0])[200:-200]
    slope = (a @ b) / (b @ b)
    # energy-weighted (f/f_n)^2 of the x segment's tones (5-155 Hz, equal omega_dot amplitude)
    import tomllib
    from pathlib import Path

    import trajectories

    spec = tomllib.loads((Path(trajectories.__file__).parent / "catalogue" / "lab-calibration.toml").read_text())
    f = np.array([tone["frequency_hz"] for tone in spec["segment"][0]["tones"]])
    assert spec["segment"][0]["axis"] == "x" and len(f) == 5
    expected = np.mean((f / cfg.gyros[0].natural_frequency_hz) ** 2 * differentiator_gain(f / RATE)) + np.mean(
        differentiator_gain(f / RATE)
    )
    assert slope == pytest.approx(expected, rel=3e-3)
    assert slope > 1.04


@pytest.mark.parametrize("seed", [0] if not FULL else list(range(5)))
def test_lab_calibration_recovers_K1_of_the_excited_gyro(seed):
    """First 20 s of lab-calibration (vibration about x, 1 kHz, navigation-grade preset with
    its misalignments, ARW and 2.42" pulses; 0.1" attitude reference at 100 Hz): K1 of gyro x
    within 2% of truth and within 3 sigma, from measured regressors; the truth-regressor
    ablation is no better than the statistical sigma allows."""
    imu, ms, cat, cfg = lab_record(seed, 20.0)
    init = NavState(0.0, imu.pos[0], imu.v_n[0], imu.C_nb[0])
    res = _ekf(cfg).run(imu, ms, init)
    k_true, k_hat, k_sig = res.K_true[0, 0], res.K_hat[0, 0], res.K_sigma[0, 0]
    assert abs(k_hat - k_true) < 0.02 * abs(k_true), (k_hat, k_true)
    assert abs(k_hat - k_true) < 3 * k_sig, (k_hat, k_true, k_sig)
    assert k_sig < 0.01 * abs(k_true)
    axes = np.array(imu.metadata["sensor_truth"]["gyro_axes_b"])
    Rt = truth_regressors("rigid", axes, cat("omega_dot_ib_b"), cat("omega_ddot_ib_b"), cat("omega_dddot_ib_b"), imu.dt)
    ab = _ekf(cfg).run(imu, ms, init, regressors=Rt)
    assert abs(ab.K_hat[0, 0] - k_true) < 3 * ab.K_sigma[0, 0]
    # scale-factor error of gyro x separated from K1 (2 ppm true): under one tone K1 looks like a
    # scale-factor error -K1 W^2 (docs/physics.md §5), 170 ppm at the lowest tone (5 Hz); the
    # multi-tone motion pins the scale factor far below that
    sf_true = imu.metadata["sensor_truth"]["gyro_scale_factor_error"][0]
    sf_sigma = res.sensor_sigma["gyro_scale_factor"][0]
    assert abs(res.sensor_hat["gyro_scale_factor"][0] - sf_true) < 3 * sf_sigma
    assert sf_sigma < 0.05 * abs(k_true) * (2 * np.pi * 5.0) ** 2
    # the gate throws out the rare innovations where a quantization remainder is not the uniform
    # one of the moment match (docs/decisions.md D20): well under 1% of updates
    n_att = sum(m.kind == "attitude" for m in ms)
    assert len([r for r in res.rejected if np.isfinite(r[2])]) < 0.01 * n_att  # gated


def _static_record(seed: int, t_end: float):
    """A rate table at rest at 45 deg N for ``t_end`` s (:func:`lab_data.table_record`: 1 kHz,
    2.42" pulses, a 0.1" attitude reference at 100 Hz): the north and down gyros see the
    Earth rate, 10.6"/s, one pulse every 0.23 s; the east gyro sees none."""
    imu, ms, _, cfg = table_record("static", seed, t_end)
    return imu, ms, cfg


def test_quantization_remainder_of_slowly_turning_gyros_is_consistent():
    """At rest the north and down gyros' remainders are sawtooths of one pulse (2.42", uniform:
    q^2/12 = (0.7")^2) that a 0.1" reference sees at every update, the east gyro's a constant.
    Over seeds: no update gated, the mean NIS no higher than its 99% chi-square bound and the
    mean attitude NEES (against truth) no higher either. (Counting only the remainder swept
    since the previous update puts R near (0.1")^2 on the Earth-rate axes: gated from 0.1 s on,
    1, 31 and 57 of 400 updates on seeds 0-2, NEES 3.6-18.)"""
    from scipy.stats import chi2

    seeds = range(5) if FULL else range(2)
    nis, nees, gated = [], [], []
    for seed in seeds:
        imu, ms, cfg = _static_record(seed, 4.0)
        ekf = AugmentedEkf(
            EkfConfig(
                priors=_lab_priors(cfg, sigma_K0_s2=5.3e-7, sigma_K0_cross_s2=5.3e-10),
                dynamic_error="rigid",
                gyro_errors="full",
                max_consecutive_rejections=10**6,
            ),
            E.WGS84,
        )
        res = ekf.run(imu, ms, NavState(0.0, imu.pos[0], imu.v_n[0], imu.C_nb[0]))
        gated += [r for r in res.rejected if np.isfinite(r[2])]
        nis.append(res.nis["attitude"])
        nees.append(res.nees_attitude[1:])
    assert not gated, gated
    nis, nees = np.concatenate(nis), np.concatenate(nees)
    assert nis.mean() < chi2.ppf(0.995, 3 * len(nis)) / len(nis), nis.mean()
    assert nees.mean() < chi2.ppf(0.995, 3 * len(nees)) / len(nees), nees.mean()
    # and not bought by an R far too large: the Earth-rate axes' remainders are really there
    assert nis.mean() > 2.0


def test_flexible_coefficient_priors_have_the_physical_scale():
    """The runner's K prior for the flexible model (missile scenario, tactical-grade preset):
    each identifiable coefficient's true value (from the sensor's physical parameters) lies
    within 3 sigma of the zero-mean prior, and no sigma is more than 100x the largest true
    magnitude of its coefficient. (sigma_K1, 2.4e-7 s^2, on K5, K6 of order 1e-20 makes the
    filter's attitude sigma tens of radians within 0.1 s.)"""
    from ins_sim.app import estimation
    from ins_sim.app.scenario import load_scenario

    sc = load_scenario("missile")
    cfg = sc.sensor_config()
    kind = cfg.gyros[0].dynamic_error_model
    assert kind == "flexible_corrected"
    sig = estimation.estimator_priors(sc).k_sigma(kind)
    K_true = np.abs(SensorTriad(cfg, np.random.default_rng(0)).K_true)  # (3 gyros, 4)
    assert np.all(K_true <= 3.0 * sig), (K_true, sig)
    assert np.all(sig <= 100.0 * K_true.max(axis=0)), (K_true, sig)


def test_runner_k_prior_of_the_rigid_cross_terms_scales_with_dither_axis_misalignment():
    """The runner's K prior for the rigid model (sculling x100, navigation grade, dither-axis
    misalignments 10-20"): the true K2 = theta_s K1, K3 = -theta_o K1 of every gyro lie within
    3 sigma of the zero-mean prior, and their sigma is at most 10x the largest of them (a prior
    of 1e-3 of K1's sigma is 31x, and lets the EKF's heading sigma grow from 110 to 210 urad in
    60 s against errors of 15-75 urad)."""
    from ins_sim.app import estimation
    from ins_sim.app.scenario import load_scenario

    sc = load_scenario("sculling-lever-arm-amplified")
    cfg = sc.sensor_config()
    sig = estimation.estimator_priors(sc).k_sigma("rigid")
    K_true = np.abs(SensorTriad(cfg, np.random.default_rng(0)).K_true) * sc.amplification  # (3 gyros, 3)
    assert np.all(K_true[:, 1:] > 0.0)
    assert np.all(K_true <= 3.0 * sig), (K_true, sig)
    assert np.all(sig[1:] <= 10.0 * K_true[:, 1:].max()), (K_true, sig)


def test_compensator_inverts_the_sensor_model():
    rng = np.random.default_rng(4)
    true = rng.normal(size=(50, 3)) * 1e-3
    dv_true = rng.normal(size=(50, 3)) * 1e-2
    b_g, b_a = np.array([1e-6, -2e-6, 3e-6]), np.array([1e-3, 2e-3, -1e-3])
    M = np.array([[2e-5, 1e-5, 0.0], [-3e-5, 1e-5, 2e-5], [0.0, 4e-6, -1e-5]])
    R = rng.normal(size=(50, 3, 3))
    K = np.array([[-1.7e-7, 1e-11, 2e-11], [-1.3e-7, 0.0, 0.0], [-9e-8, 0.0, 0.0]])
    dt = 5e-3
    dyn = np.einsum("njp,jp->nj", R, K)
    meas = true @ (np.eye(3) + M).T + b_g * dt + dyn
    dth, dv = compensate(meas, dv_true + b_a * dt, dt, b_g, b_a, M, K, R)
    assert np.allclose(dth, true, atol=1e-17) and np.allclose(dv, dv_true, atol=1e-16)


def test_per_axis_priors_reach_the_initial_covariance():
    """Accelerometer-bias priors per body axis and gyro-matrix priors per entry (a 3x3 table,
    row: gyro) land on their states; one number still means every axis or entry."""
    table = ((1e-6, 2e-5, 3e-5), (4e-5, 5e-6, 6e-5), (7e-5, 8e-5, 9e-6))
    priors = EstimatorPriors(sigma_accel_bias0_m_per_s2=(1e-4, 2e-4, 5e-4), sigma_gyro_matrix0=table)
    ekf = AugmentedEkf(EkfConfig(priors=priors, gyro_errors="full"), E.WGS84)
    sig = np.sqrt(np.diag(ekf._initial_covariance())) * ekf.scales
    assert np.allclose(sig[ekf.sl_ba], [1e-4, 2e-4, 5e-4], rtol=1e-12)
    assert np.allclose(sig[ekf.sl_M], [table[i][j] for i, j in ekf.m_pairs], rtol=1e-12)
    priors = EstimatorPriors(sigma_accel_bias0_m_per_s2=3e-4, sigma_gyro_matrix0=2e-5)
    flat = AugmentedEkf(EkfConfig(priors=priors, gyro_errors="full"), E.WGS84)
    sig = np.sqrt(np.diag(flat._initial_covariance())) * flat.scales
    assert np.allclose(sig[flat.sl_ba], 3e-4, rtol=1e-12) and np.allclose(sig[flat.sl_M], 2e-5, rtol=1e-12)


def test_bad_inputs_and_divergence_are_reported():
    imu, ms, _, cfg = lab_record(1, 3.0)
    init = NavState(0.0, imu.pos[0], imu.v_n[0], imu.C_nb[0])
    ekf = _ekf(cfg)
    with pytest.raises(ValueError, match="out of time order"):
        ekf.run(imu, [ms[3], ms[1]], init)
    late = Measurement("zupt", 99.0, np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match="outside the IMU record"):
        ekf.run(imu, [late], init)
    with pytest.raises(ValueError, match="propagation_samples"):
        EkfConfig(propagation_samples=3)
    with pytest.raises(ValueError, match="sigma_K0_s2"):
        EstimatorPriors(sigma_K0_s2=float("nan"))
    with pytest.raises(ValueError, match="quantization_memory_s"):
        EkfConfig(quantization_memory_s=0.0)
    with pytest.raises(ValueError, match="gate_probability"):
        EkfConfig(gate_probability=1.0)
    with pytest.raises(ValueError, match="priors"):
        EkfConfig(priors={"sigma_K0_s2": 1e-6})
    with pytest.raises(ValueError, match="flexible_bending"):
        EstimatorPriors(flexible_bending=(1e-8, -1e-5))
    with pytest.raises(
        ValueError, match=r"sigma_accel_bias0_m_per_s2 = \(1e-05, 0.0, 1e-05\): must be a number or three"
    ):
        EstimatorPriors(sigma_accel_bias0_m_per_s2=(1e-5, 0.0, 1e-5))
    with pytest.raises(ValueError, match=r"sigma_gyro_matrix0 = .*3x3 table"):
        EstimatorPriors(sigma_gyro_matrix0=(1e-5, 2e-5, 3e-5))
    # an attitude reference that is off by 10 degrees: every update is gated out, then the run stops
    bad = [
        Measurement(
            "attitude",
            m.t,
            m.z @ np.array([[1, 0, 0], [0, np.cos(0.17), -np.sin(0.17)], [0, np.sin(0.17), np.cos(0.17)]]),
            m.R,
        )
        for m in ms
        if m.kind == "attitude"
    ]
    with pytest.raises(FilterDivergence, match="consecutive measurements rejected"):
        ekf.run(imu, bad, init)


def test_gnss_aided_field_isolator_is_consistent():
    """field-isolator (random angular vibration 20-60 Hz, turns; 400 Hz IMU, K x10 by lowering
    f_n by sqrt(10)), GNSS position + velocity at 1 Hz with a 1 m lever arm at times off the IMU
    grid: mean NIS of each kind inside its 99% chi-square interval, no gating, and every K
    coefficient within 3 sigma of truth (over 2 minutes K is barely observable and the
    reported sigma says so)."""
    from scipy.stats import chi2

    rate, t_end = 400.0, 120.0
    ov = {"triad.nav_rate_hz": rate}
    for a, f in zip("xyz", (380.0, 440.0, 560.0), strict=True):
        ov[f"gyro.{a}.natural_frequency_hz"] = f / np.sqrt(10.0)
    cfg = load_sensor_config("navigation-grade", overrides=ov)
    traj = Trajectory.from_catalogue("field-isolator")
    imu = ImuData.concatenate(
        [
            SensorTriad(cfg, np.random.default_rng(3)).process(c)
            for c in traj.iter_motion(rate, chunk_s=10.0, t_end=t_end)
        ]
    )

    def truth(t):
        tr = traj.evaluate(np.asarray(t), 0)
        return tr.pos, tr.v_n, tr.C_nb, tr.omega[0]

    arm = (0.5, 0.2, -0.8)
    sources = [
        AidingSource("gnss_position", 1.0, 0.5, offset_s=0.37, lever_arm_b=arm),
        AidingSource("gnss_velocity", 1.0, 0.02, offset_s=0.37, lever_arm_b=arm),
    ]
    ms = simulate(sources, truth, t_end, E.WGS84, np.random.default_rng(7))
    priors = _lab_priors(
        cfg,
        sigma_K0_s2=1e-5,
        sigma_K0_cross_s2=1e-8,
        sigma_attitude0_rad=1e-3,
        sigma_velocity0_m_per_s=0.1,
        sigma_position0_m=1.0,
        vrw_m_per_s_per_sqrt_s=cfg.accels[0].vrw_m_per_s_per_sqrt_h / 60.0,
        accel_bias_rw_m_per_s2_per_sqrt_s=1e-6,
    )
    ekf = AugmentedEkf(EkfConfig(priors=priors, dynamic_error="rigid", propagation_samples=40), E.WGS84)
    res = ekf.run(imu, ms, NavState(0.0, imu.pos[0], imu.v_n[0], imu.C_nb[0]))
    assert not [r for r in res.rejected if np.isfinite(r[2])]  # none gated (the record's start is not used)
    for kind in ("gnss_position", "gnss_velocity"):
        nis = res.nis[kind]
        n = len(nis)
        lo, hi = chi2.ppf([0.005, 0.995], 3 * n) / n
        assert n >= 119 and lo < nis.mean() < hi, (kind, nis.mean(), lo, hi)
    z = (res.K_hat - res.K_true) / res.K_sigma
    assert np.all(np.abs(z) < 3.0), z


def test_rigid_compensation_kernel_recovers_the_true_increments():
    """The exact fixed point of the rigid model: increments of tones (7, 20, 33 Hz at 400 Hz)
    plus the dynamic error ``A omega'' dt`` of K x100 (the output 28% too large at 20 Hz) go
    through the kernel and come out as the true increments (closed form) to 1e-4 of the error
    removed; the kernel's operator form matches the regressors times K."""
    from compensation.fixed_point import (
        apply_kernel,
        compensated_regressors,
        rigid_compensation_kernel,
        rigid_dynamic_error_operator,
    )
    from compensation.regressors import FIR_HALF_LENGTH
    from ins_sim.sensors.geometry import NOMINAL_GYRO_AXES

    axes, dt, N = np.array(NOMINAL_GYRO_AXES), 1 / 400.0, 2000
    t = dt * np.arange(N + 1)
    W, amp = 2 * np.pi * np.array([20.0, 7.0, 33.0]), np.array([0.02, 0.05, 0.01])
    theta = np.sin(np.outer(t, W)) * amp
    theta_ddot = -np.sin(np.outer(t, W)) * amp * W**2  # integral of omega'' is omega_dot
    K = np.array([[-1.75e-5, 2e-7, -3e-7], [-1.3e-5, 1e-7, 0.0], [-9e-6, 0.0, 1e-7]])
    A, h = rigid_dynamic_error_operator(K, axes, dt)
    d_true = np.diff(theta, axis=0)
    d_meas = d_true + np.diff(theta_ddot, axis=0) @ A.T
    L = FIR_HALF_LENGTH
    dyn = np.einsum("njp,jp->nj", measured_regressors("rigid", axes, d_meas, dt), K)
    dyn_op = np.stack([h @ d_meas[k - L : k + L + 1] for k in range(L + 1, N - L - 1)]) @ A.T
    assert np.abs(dyn[L + 1 : N - L - 1] - dyn_op).max() < 1e-12 * np.abs(dyn).max()
    g = rigid_compensation_kernel(K, axes, dt)
    G = (len(g) - 1) // 2
    d_comp = apply_kernel(d_meas, g)
    err = np.abs(d_comp - d_true[G : N - G]).max()
    assert err < 1e-4 * np.abs(d_meas - d_true).max(), err
    # the fixed point: the compensated increments dtheta - R K, with R the (FIR-estimated)
    # regressors of the exactly compensated ones, are the true increments up to the
    # differentiator's gain error at the tones
    R, R_eff = compensated_regressors("rigid", axes, d_meas, dt, K)
    gain_err = np.abs(differentiator_gain(W / (2 * np.pi) * dt) - 1.0).max()
    sl = slice(G + L, N - G - L)
    err = np.abs((d_meas - np.einsum("njp,jp->nj", R, K))[sl] - d_true[sl]).max()
    assert err < 2.0 * gain_err * np.abs(d_meas - d_true).max(), (err, gain_err)
    # R are the generic identifiable regressors of the exactly compensated increments
    R_ref = measured_regressors("rigid", axes, apply_kernel(np.pad(d_meas, ((G, G), (0, 0)), mode="edge"), g), dt)
    assert np.abs(R - R_ref).max() < 1e-12 * np.abs(R).max()
    # sensitivity form against a finite difference of the compensated increments in K1 of gyro x
    dK = np.zeros_like(K)
    dK[0, 0] = 1e-8
    d_plus = d_meas - np.einsum("njp,jp->nj", compensated_regressors("rigid", axes, d_meas, dt, K + dK)[0], K + dK)
    d_minus = d_meas - np.einsum("njp,jp->nj", compensated_regressors("rigid", axes, d_meas, dt, K - dK)[0], K - dK)
    fd = -(d_plus - d_minus)[:, 0] / 2e-8  # d(dtheta_c)/dK = -R_eff
    assert np.abs(fd[sl] - R_eff[sl, 0, 0]).max() < 2e-3 * np.abs(R_eff[sl, 0, 0]).max()
    assert np.abs(R_eff[sl, 0, 0]).max() < 0.9 * np.abs(R[sl, 0, 0]).max()  # 1/(1 + 0.28) at 20 Hz
    with pytest.raises(ValueError, match="singular"):
        rigid_compensation_kernel(-K * 1e3, axes, dt)


def test_compensator_expands_the_fixed_point_to_second_order():
    """Between regressor recomputations the compensator expands the fixed point about its
    linearisation point, ``R K_lin + R_eff (K - K_lin)``: its error against the exact fixed point
    at K is second order in ``K - K_lin`` (quarters when the step halves) and below the
    ``w^4 dK^2 |dtheta|`` bound of the EKF's recompute rule at the strongest tone, while
    using the stale regressors as they are (``R(K_lin) K``) leaves a first-order error."""
    from compensation.fixed_point import compensated_regressors
    from ins_sim.sensors.geometry import NOMINAL_GYRO_AXES

    axes, dt, N = np.array(NOMINAL_GYRO_AXES), 1 / 400.0, 2000
    t = dt * np.arange(N + 1)
    W, amp = 2 * np.pi * np.array([20.0, 7.0, 33.0]), np.array([0.02, 0.05, 0.01])
    d_meas = np.diff(np.sin(np.outer(t, W)) * amp, axis=0)
    K = np.array([[-1.75e-5, 2e-7, -3e-7], [-1.3e-5, 1e-7, 0.0], [-9e-6, 0.0, 1e-7]])
    sl = slice(200, N - 200)
    R, _ = compensated_regressors("rigid", axes, d_meas, dt, K)
    exact = (d_meas - np.einsum("njp,jp->nj", R, K))[sl]
    z3, errs_lin, errs_old = np.zeros(3), [], []
    for step in (4e-7, 2e-7, 1e-7):
        K_lin = K.copy()
        K_lin[0, 0] -= step
        K_lin[1, 0] += 0.5 * step
        R0, R0_eff = compensated_regressors("rigid", axes, d_meas, dt, K_lin)
        lin = compensate(d_meas, d_meas, dt, z3, z3, np.zeros((3, 3)), K, R0, R0_eff, K_lin)[0][sl]
        old = compensate(d_meas, d_meas, dt, z3, z3, np.zeros((3, 3)), K, R0)[0][sl]
        errs_lin.append(np.abs(lin - exact).max())
        errs_old.append(np.abs(old - exact).max())
        assert errs_lin[-1] < W.max() ** 4 * step**2 * np.abs(d_meas).max(), (step, errs_lin[-1])
        assert errs_lin[-1] < 0.05 * errs_old[-1], (step, errs_lin[-1], errs_old[-1])
    for a, b in itertools.pairwise(errs_lin):
        assert 3.0 < a / b < 5.0, errs_lin  # second order
    for a, b in itertools.pairwise(errs_old):
        assert 1.7 < a / b < 2.3, errs_old  # first order


def test_gnss_aided_amplified_sculling_recovers_K1_of_the_excited_gyro():
    """sculling-lever-arm-amplified (K x100: the output 28% too large at 20 Hz; GNSS position +
    velocity at 10 Hz, 60 s at 400 Hz), the scenario's own EKF: K1 of the x gyro (the one the
    sculling excites) within 2% and 3 sigma, mean NIS of each kind in its 99% band, nothing
    gated. (With a one-step regressor correction instead of the exact fixed point K1 comes out
    9.5% high, 10 sigma.)"""
    from scipy.stats import chi2

    from compensation.measurements import MODELS
    from ins_sim.app import estimation, simulation
    from ins_sim.app.scenario import load_scenario

    sc = load_scenario("sculling-lever-arm-amplified")
    traj = simulation.trajectory_of(sc)
    imu, _ = simulation.simulate(sc, False, traj)
    ms = simulation.simulate_aiding(sc, traj, traj.earth)
    cal, k0 = simulation.calibration_window(sc, imu)
    res = estimation.run_estimator("ekf", sc, cal, ms, simulation.true_state(imu, k0), traj.earth)
    k, k_true, sig = res.K_hat[0, 0], res.K_true[0, 0], res.K_sigma[0, 0]
    assert abs(k - k_true) < 0.02 * abs(k_true) and abs(k - k_true) < 3 * sig, (k, k_true, sig)
    assert sig < 0.02 * abs(k_true)
    assert not [r for r in res.rejected if np.isfinite(r[2])]  # none gated (the record's start is not used)
    for kind, nis in res.nis.items():
        if len(nis):
            lo, hi = chi2.ppf([0.005, 0.995], MODELS[kind].dim * len(nis)) / len(nis)
            assert lo < nis.mean() < hi, (kind, nis.mean(), lo, hi)


@pytest.mark.parametrize("coning", ["two-sample", "three-sample"])
def test_sensor_columns_match_the_strapdowns_response(coning):
    """The K and gyro-bias columns of the transition over 0.6 s of in-phase sculling (20 Hz,
    400 Hz, the gyro error in quadrature with the specific force, where the strapdown's
    sculling terms rectify) against the strapdown itself: navigate the exact increments with
    and without an error ``R dK`` (and ``b dt``) and compare the changes of attitude, velocity
    and position with the columns times the error (first order: to 2e-3 of the response).
    Columns without the strapdown's sculling terms give a K1 velocity response off by 1%, which
    biases K1 by as much on the amplified sculling scenario."""
    from compensation._ekf_kernels import sensor_columns
    from ins_sim.core.metrics import nav_errors
    from ins_sim.sensors.geometry import NOMINAL_GYRO_AXES
    from ins_sim.strapdown.mechanization import CONING_SAMPLES, Strapdown, increment_coefficients

    rate, n = 400.0, 240
    traj = Trajectory.from_catalogue("sculling-lever-arm")
    ch = traj.motion(0.0, n, 1.0 / rate)
    init = NavState(0.0, ch.pos[0], ch.v_n[0], ch.C_nb[0])
    axes = np.array(NOMINAL_GYRO_AXES)
    R = measured_regressors("rigid", axes, ch.dtheta_b, 1.0 / rate)
    base = Strapdown(init, 1.0 / rate, traj.earth, coning).run(ch.dtheta_b, ch.dv_b)
    group = CONING_SAMPLES[coning]
    C_start = np.concatenate([ch.C_nb[:1], base.C_nb[:-1]])
    Cs = np.repeat(C_start, group, axis=0)
    f_n = np.einsum("nij,nj->ni", Cs, ch.dv_b * rate)
    A_phi, A_dv, A_dr = sensor_columns(
        Cs, f_n, ch.dtheta_b, R, 1.0 / rate, np.zeros((0, 2), dtype=np.int64), True, increment_coefficients(coning).B
    )
    cases = {
        "K1 of gyro x": (6 + 0, R[:, :, 0] * np.array([1e-7, 0.0, 0.0])),
        "gyro bias z": (2, np.tile([0.0, 0.0, 1e-4 / rate], (n, 1))),
    }
    for name, (col, d) in cases.items():
        err = Strapdown(init, 1.0 / rate, traj.earth, coning).run(ch.dtheta_b + d, ch.dv_b)
        e = nav_errors(
            err.t[-1:],
            err.pos[-1:],
            err.v_n[-1:],
            err.C_nb[-1:],
            base.pos[-1:],
            base.v_n[-1:],
            base.C_nb[-1:],
            traj.earth,
        )
        scale = 1e-7 if col >= 6 else 1e-4
        # (absolute floors: round-off of the attitude, and of lla positions, ~1e-9 m)
        for got, want, floor in (
            (e.phi_n[0], A_phi[:, col] * scale, 1e-15),
            (e.dv_n[0], A_dv[:, col] * scale, 1e-12),
            (e.dpos_n[0], A_dr[:, col] * scale, 5e-9),
        ):
            assert np.linalg.norm(got - want) < 2e-3 * np.linalg.norm(want) + floor, (name, got, want)


def test_record_start_dynamic_error_is_held_by_the_initial_attitude_covariance():
    """A vibration already running at the record's start (quadrature 100 rad/s^2 at 20 Hz, K x100):
    the regressors do not exist over the first START_INTERVALS, so the filter leaves their
    dynamic error (up to 360") in the attitude, widens the initial attitude covariance to hold
    it, and uses no measurement there (listed as rejected, NIS NaN); without this the filter
    stops itself at t = 0.6 s. The attitude error stays within 4 sigma at every epoch
    before the first update, and the excited gyros' K1 ends within 3 sigma."""
    from compensation.ekf import START_INTERVALS
    from ins_sim.app import estimation, simulation
    from ins_sim.app.scenario import load_scenario

    sc = load_scenario("quadrature-vibration-amplified", quick=True)
    traj = simulation.trajectory_of(sc)
    imu, _ = simulation.simulate(sc, False, traj)
    ms = simulation.simulate_aiding(sc, traj, traj.earth)
    cal, _ = simulation.calibration_window(sc, imu)
    res = AugmentedEkf(estimation.ekf_config(sc, cal), traj.earth).run(cal, ms, simulation.true_state(cal, 0))
    t_start = cal.t[0] + START_INTERVALS * cal.dt
    early = [r for r in res.rejected if r[0] < t_start]
    assert len(early) == sum(m.t < t_start - 1e-9 for m in ms) > 0
    assert all(np.isnan(nis) for _, _, nis in early)
    before = res.nav_errors.t < t_start
    z = np.abs(res.nav_errors.phi_n[before]) / res.nav_sigma[before, :3]
    assert z.max() < 4.0, z.max()
    assert np.abs(res.nav_errors.phi_n[before]).max() > 20 * 4.848e-6  # the start error is there to hold
    zK = (res.K_hat - res.K_true)[1:, 0] / np.sqrt(np.diag(res.K_cov)).reshape(3, -1)[1:, 0]
    assert np.all(np.abs(zK) < 3.0), zK


def test_scenario_estimator_options_are_checked_at_load():
    """A scenario's ``[ekf]`` and ``[smoother]`` tables are validated by the estimators' config
    classes when the file is loaded: an unknown key or an invalid value (an option or a prior
    override) is a ScenarioError naming the file, the field, the value and what is allowed."""
    from ins_sim.app.scenario import ScenarioError, load_scenario, scenario_from_dict

    base = load_scenario("lab-calibration").to_dict()
    cases = {
        (
            "ekf",
            "sigma_gyro_matrix0",
            -1.0,
        ): r"ekf\.sigma_gyro_matrix0 = -1\.0 is not allowed: must be a number or a 3x3",
        (
            "ekf",
            "propagation_samples",
            3,
        ): r"ekf\.propagation_samples = 3 is not allowed: must be None or a positive mult",
        (
            "smoother",
            "keyframes_s",
            1.0,
        ): r"smoother\.keyframes_s = 1\.0 is not allowed: unknown key; allowed keys are \[",
        ("smoother", "keyframe_interval_s", 20.0): r"smoother\.keyframe_interval_s = 20\.0 .* in \(0, 10\]",
        ("smoother", "gyro_errors", "diagonal"): r"smoother\.gyro_errors = 'diagonal' is not allowed: allowed: 'none'",
    }
    for (table, key, value), message in cases.items():
        d = {**base, table: {key: value}}
        with pytest.raises(ScenarioError, match=r"^lab\.toml: " + message):
            scenario_from_dict(d, "lab.toml")
    ok = scenario_from_dict({**base, "smoother": {"keyframe_interval_s": 0.5, "sigma_K0_s2": 1e-6}}, "lab.toml")
    assert ok.smoother_options["keyframe_interval_s"] == 0.5


@pytest.mark.parametrize("inflate", [True, False])
def test_accel_ramps_amplified_runs_to_the_end_by_inflating_with_a_logged_reason(inflate, caplog):
    """accel-ramps x100: the jerk ramps' kinks put dynamic error beyond the regressors' band, the
    attitude innovations leave the model and are rejected; after ``inflate_after_rejections``
    in a row the navigation covariance is inflated (logged) and the filter reaches the end of
    the record. Without the inflation the same record stops with FilterDivergence."""
    import dataclasses
    import logging

    from compensation.ekf import FilterDivergence
    from ins_sim.app import estimation, simulation
    from ins_sim.app.scenario import load_scenario

    sc = load_scenario("accel-ramps-amplified")
    if not inflate:
        sc = dataclasses.replace(sc, ekf_options={**sc.ekf_options, "inflate_after_rejections": 10**9})
    traj = simulation.trajectory_of(sc)
    imu, _ = simulation.simulate(sc, False, traj)
    ms = simulation.simulate_aiding(sc, traj, traj.earth)
    cal, k0 = simulation.calibration_window(sc, imu)
    with caplog.at_level(logging.WARNING, logger="compensation.ekf"):
        if not inflate:
            with pytest.raises(FilterDivergence, match="consecutive measurements rejected"):
                estimation.run_estimator("ekf", sc, cal, ms, simulation.true_state(imu, k0), traj.earth)
            return
        res = estimation.run_estimator("ekf", sc, cal, ms, simulation.true_state(imu, k0), traj.earth)
    assert "navigation covariance inflated" in caplog.text
    assert res.K_history_t[-1] > cal.t[-1] - 0.1  # the estimate reaches the end of the calibration window
