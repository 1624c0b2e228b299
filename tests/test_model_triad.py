"""Model-mode gyros, accelerometers and the triad: errors, statistics over seeds, streaming."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy import stats

from ins_sim.core.motion import MotionChunk
from ins_sim.core.units import ARCSEC, DEG_PER_H, UG
from ins_sim.sensors import dynamic_error as de
from ins_sim.sensors.accelerometer import Accelerometer, gauss_markov_reference
from ins_sim.sensors.config import AccelConfig, GyroConfig, load_sensor_config
from ins_sim.sensors.geometry import gyro_axes_b
from ins_sim.sensors.gyro_model import (
    ModelGyro,
    carry_reference,
    quantize_carry_reference,
    randomised_readout_reference,
)
from ins_sim.sensors.triad import SensorTriad

from conftest import FULL

G = 9.80665


def vibration_chunk(
    n,
    dt,
    amp=(0.3, 0.2, 0.25),
    freq_hz=(7.0, 11.0, 13.0),
    phase=(0.0, 1.0, 2.0),
    rate=(0.0, 0.0, 0.0),
    f_amp=(0.5, 0.3, 0.2),
    t0=0.0,
):
    """Closed-form body motion at a fixed place: omega_a = rate_a + A_a sin(w_a t + p_a),
    f_b = (0, 0, -g) + F_a cos(w_a t); exact derivatives and increments. C_nb, pos, v_n are
    carried for completeness (the sensors read only omega, its derivatives, the increments)."""
    t = t0 + np.arange(n + 1) * dt
    A, w, p, c = np.asarray(amp), 2 * np.pi * np.asarray(freq_hz), np.asarray(phase), np.asarray(rate)
    arg = w * t[:, None] + p
    om = c + A * np.sin(arg)
    d1 = A * w * np.cos(arg)
    d2 = -A * w**2 * np.sin(arg)
    d3 = -A * w**3 * np.cos(arg)
    dtheta = c * dt + (A / w) * (np.cos(arg[:-1]) - np.cos(arg[1:]))
    F = np.asarray(f_amp)
    f_b = np.array([0.0, 0.0, -G]) + F * np.cos(w * t[:, None])
    dv = np.array([0.0, 0.0, -G]) * dt + (F / w) * (np.sin(w * t[1:, None]) - np.sin(w * t[:-1, None]))
    return MotionChunk(
        t=t,
        pos=np.zeros((n + 1, 3)),
        v_n=np.zeros((n + 1, 3)),
        C_nb=np.broadcast_to(np.eye(3), (n + 1, 3, 3)).copy(),
        omega_ib_b=om,
        omega_dot_ib_b=d1,
        omega_ddot_ib_b=d2,
        omega_dddot_ib_b=d3,
        f_b=f_b,
        dtheta_b=dtheta,
        dv_b=dv,
    )


def split(chunk, cuts):
    """Sub-chunks sharing their boundary points, cut at the interval indices ``cuts``."""
    edges = [0, *cuts, chunk.n_intervals]
    out = []
    for a, b in itertools.pairwise(edges):
        kw = {
            k: getattr(chunk, k)[a : b + 1]
            for k in (
                "t",
                "pos",
                "v_n",
                "C_nb",
                "omega_ib_b",
                "omega_dot_ib_b",
                "omega_ddot_ib_b",
                "omega_dddot_ib_b",
                "f_b",
            )
        }
        kw.update(dtheta_b=chunk.dtheta_b[a:b], dv_b=chunk.dv_b[a:b])
        out.append(MotionChunk(**kw))
    return out


QUIET = {
    "gyro.bias_repeatability_deg_per_h": 0.0,
    "gyro.arw_deg_per_sqrt_h": 0.0,
    "gyro.x.scale_factor_error_ppm": 0.0,
    "gyro.y.scale_factor_error_ppm": 0.0,
    "gyro.z.scale_factor_error_ppm": 0.0,
    "accel.bias_repeatability_ug": 0.0,
    "accel.vrw_m_per_s_per_sqrt_h": 0.0,
    "accel.bias_instability_ug": 0.0,
    "accel.x.scale_factor_error_ppm": 0.0,
    "accel.y.scale_factor_error_ppm": 0.0,
    "accel.z.scale_factor_error_ppm": 0.0,
}


# ------------------------------------------------------------------------------ kernels


def test_quantize_reference_carries_the_remainder():
    r = np.random.default_rng(0)
    x = r.normal(0.3, 2.0, 5000)
    p, rem = quantize_carry_reference(x, 0.25)
    assert 0.0 <= rem < 1.0 and np.issubdtype(p.dtype, np.integer)
    # The counted total never leaves the true total by a pulse, and closes exactly.
    assert np.abs(np.cumsum(p) - (0.25 + np.cumsum(x))).max() < 1.0
    assert abs(p.sum() + rem - (0.25 + x.sum())) < 1e-9


def test_randomised_readout_reference_by_hand():
    """Three intervals by hand: r0 = 0.3, x = (0.5, 0.4, 0.9) pulses -> r = 0.8, 0.2 (p = 1),
    0.1 (p = 1); u = (0.1, 0.9, 0.5): rho = floor(r + u) - u = -0.1, 0.1, -0.5; increments
    p + rho - rho_prev from rho_0 = 0.25."""
    p, r = carry_reference(np.array([0.5, 0.4, 0.9]), 0.3)
    np.testing.assert_array_equal(p, [0, 1, 1])
    np.testing.assert_allclose(r, [0.8, 0.2, 0.1], atol=1e-12)
    inc, rho = randomised_readout_reference(p, r, np.array([0.1, 0.9, 0.5]), 0.25)
    np.testing.assert_allclose(inc, [-0.35, 1.2, 0.4], atol=1e-12)
    assert abs(rho + 0.5) < 1e-12


def test_gauss_markov_reference_recursion():
    w = np.array([1.0, -2.0, 0.5])
    g, gN = gauss_markov_reference(w, 0.1, 0.9, 0.2)
    np.testing.assert_allclose(g, [0.1, 0.09 + 0.2, 0.9 * 0.29 - 0.4], rtol=1e-15)
    assert gN == pytest.approx(0.9 * g[2] + 0.1)


@pytest.mark.parametrize("kind", ["none", "rigid", "flexible_printed", "flexible_corrected"])
def test_jit_gyro_equals_numpy_reference(kind):
    """The single-pass JIT kernel and the numpy path (dynamic_error + reference counter)
    give bit-identical pulses and dynamic errors, chunk after chunk."""
    cfg = GyroConfig(
        dynamic_error_model=kind,
        arw_deg_per_sqrt_h=0.2,
        bias_deg_per_h=3.0,
        scale_factor_error_ppm=50.0,
        scale_factor_arcsec_per_pulse=0.1,
        bending_natural_frequency_o_hz=300.0,
        bending_natural_frequency_s_hz=450.0,
    )
    axes = gyro_axes_b(np.array([[1e-4, -2e-4, 3e-4]] * 3))[1]
    ch = vibration_chunk(3000, 1 / 200, amp=(2.0, 1.5, 1.8), freq_hz=(17.0, 23.0, 29.0))
    a = ModelGyro(cfg, np.random.default_rng(9), axes)
    b = ModelGyro(cfg, np.random.default_rng(9), axes)
    for c in split(ch, [100, 2000]):
        args = (c.dtheta_b, c.omega_dot_ib_b, c.omega_ddot_ib_b, c.omega_dddot_ib_b, c.dt)
        oa, ob = a.process(*args), b.process_reference(*args)
        np.testing.assert_array_equal(oa.pulses, ob.pulses)
        np.testing.assert_array_equal(oa.dyn_error, ob.dyn_error)
        assert a.remainder == b.remainder
    if kind != "none":
        assert np.abs(oa.dyn_error).max() > 0


def test_jit_randomised_readout_equals_reference_and_chunks():
    """Randomised readout: JIT and numpy paths bit-identical chunk after chunk, a chunked run
    equal to the one-shot run (the readout's own stream and offset carried), and the same
    counter pulses as the carried readout of the same seed (its stream leaves the noise's)."""
    cfg = GyroConfig(arw_deg_per_sqrt_h=0.2, bias_deg_per_h=3.0, scale_factor_arcsec_per_pulse=0.1)
    ch = vibration_chunk(3000, 1 / 200, amp=(2.0, 1.5, 1.8), freq_hz=(17.0, 23.0, 29.0))
    a, b, one = (ModelGyro(cfg, np.random.default_rng(9), readout="randomised") for _ in range(3))
    outs = []
    for c in split(ch, [100, 2000]):
        args = (c.dtheta_b, c.omega_dot_ib_b, c.omega_ddot_ib_b, c.omega_dddot_ib_b, c.dt)
        oa, ob = a.process(*args), b.process_reference(*args)
        np.testing.assert_array_equal(oa.dtheta_rad, ob.dtheta_rad)
        np.testing.assert_array_equal(oa.pulses, ob.pulses)
        assert a.remainder == b.remainder and a.readout_offset == b.readout_offset
        outs.append(oa.dtheta_rad)
    full = one.process(ch.dtheta_b, ch.omega_dot_ib_b, ch.omega_ddot_ib_b, ch.omega_dddot_ib_b, ch.dt)
    np.testing.assert_array_equal(np.concatenate(outs), full.dtheta_rad)
    carried = ModelGyro(cfg, np.random.default_rng(9)).process(
        ch.dtheta_b, ch.omega_dot_ib_b, ch.omega_ddot_ib_b, ch.omega_dddot_ib_b, ch.dt
    )
    np.testing.assert_array_equal(carried.pulses, full.pulses)  # the same noise, read out two ways
    with pytest.raises(ValueError, match=r"readout = 'dithered'.*carried"):
        ModelGyro(cfg, np.random.default_rng(0), readout="dithered")


def test_jit_accel_equals_numpy_reference():
    cfg = AccelConfig(
        bias_ug=100.0,
        scale_factor_error_ppm=-40.0,
        vrw_m_per_s_per_sqrt_h=0.05,
        bias_instability_ug=30.0,
        bias_correlation_time_s=2.0,
        quantum_m_per_s=1e-4,
    )
    axis = np.array([0.01, -0.02, 1.0]) / np.linalg.norm([0.01, -0.02, 1.0])
    ch = vibration_chunk(3000, 1 / 200)
    a = Accelerometer(cfg, np.random.default_rng(3), axis)
    b = Accelerometer(cfg, np.random.default_rng(3), axis)
    for c in split(ch, [7, 1500]):
        np.testing.assert_array_equal(a.process(c.dv_b, c.dt), b.process_reference(c.dv_b, c.dt))
        assert a.gm_state == b.gm_state and a.remainder == b.remainder


# ------------------------------------------------------------------------------ gyros


def test_model_gyro_dynamic_error_and_deterministic_errors():
    """With noise off: measured total = (1 + eps)(true + sum dyn) + b T within one pulse, and
    dyn_error equals K . Delta(omega_dot) along the gyro's (i, o, s) axes (closed form)."""
    cfg = GyroConfig(
        natural_frequency_hz=400.0,
        dither_axis_misalignment_arcsec=(20.0, -30.0),
        scale_factor_error_ppm=300.0,
        bias_deg_per_h=36.0,
        scale_factor_arcsec_per_pulse=0.5,
    )
    g = ModelGyro(cfg, np.random.default_rng(1))
    ch = vibration_chunk(4000, 1 / 200, rate=(0.05, 0.0, 0.0))
    w1 = ch.omega_dot_ib_b
    out = g.process(ch.dtheta_b, w1, ch.omega_ddot_ib_b, ch.omega_dddot_ib_b, ch.dt)
    K = de.rigid_coefficients(2 * np.pi * 400, 20 * ARCSEC, -30 * ARCSEC)
    np.testing.assert_allclose(out.dyn_error, np.diff(w1 @ K), rtol=1e-12, atol=1e-12 * np.abs(out.dyn_error).max())
    T = ch.t[-1] - ch.t[0]
    expect = (1 + 300e-6) * (ch.dtheta_b[:, 0] + out.dyn_error).cumsum() + 36 * DEG_PER_H * (ch.t[1:] - ch.t[0])
    assert np.abs(out.dtheta_rad.cumsum() - expect).max() < cfg.scale_factor_rad_per_pulse
    assert np.issubdtype(out.pulses.dtype, np.integer)
    np.testing.assert_array_equal(out.dtheta_rad, out.pulses * cfg.scale_factor_rad_per_pulse)
    assert T > 0


def test_gyro_arw_and_turn_on_bias_over_seeds():
    """End-of-run angle error over M seeds: mean 0 and variance N^2 T + b_sigma^2 T^2 + SF^2/6
    (quantization: difference of two uniform remainders), chi-square bounds at 1e-3."""
    M = 400 if FULL else 150
    n, dt = 2000, 1 / 200
    T = n * dt
    cfg = GyroConfig(
        arw_deg_per_sqrt_h=0.5,
        bias_repeatability_deg_per_h=20.0,
        scale_factor_arcsec_per_pulse=0.05,
        dynamic_error_model="none",
    )
    ch = vibration_chunk(n, dt)
    e = np.empty(M)
    biases = np.empty(M)
    for m in range(M):
        g = ModelGyro(cfg, np.random.default_rng(1000 + m))
        e[m] = (
            g.process(ch.dtheta_b, ch.omega_dot_ib_b, ch.omega_ddot_ib_b, ch.omega_dddot_ib_b, dt).dtheta_rad.sum()
            - ch.dtheta_b[:, 0].sum()
        )
        biases[m] = g.bias_rad_per_s
    var = cfg.arw_rad_per_sqrt_s**2 * T + (20 * DEG_PER_H * T) ** 2 + cfg.scale_factor_rad_per_pulse**2 / 6
    assert abs(e.mean()) < 4 * np.sqrt(var / M)
    ratio = e.var(ddof=1) / var * (M - 1)
    assert stats.chi2.ppf(1e-3, M - 1) < ratio < stats.chi2.ppf(1 - 1e-3, M - 1)
    # The turn-on bias alone: N(0, sigma^2).
    sb = 20 * DEG_PER_H
    assert stats.chi2.ppf(1e-3, M - 1) < biases.var(ddof=1) / sb**2 * (M - 1) < stats.chi2.ppf(1 - 1e-3, M - 1)
    # ARW alone: the residual after removing each seed's own bias has variance N^2 T + SF^2/6.
    r = e - biases * T
    v2 = cfg.arw_rad_per_sqrt_s**2 * T + cfg.scale_factor_rad_per_pulse**2 / 6
    assert stats.chi2.ppf(1e-3, M - 1) < r.var(ddof=1) / v2 * (M - 1) < stats.chi2.ppf(1 - 1e-3, M - 1)


def test_quantization_two_point_law_over_seeds():
    """No noise: with u = frac(true total / SF) the total error is SF(-u) or SF(1-u) (the
    random initial remainder picks which), the second with probability u (binomial bound)."""
    M = 2000 if FULL else 600
    cfg = GyroConfig(scale_factor_arcsec_per_pulse=2.42, dynamic_error_model="none")
    ch = vibration_chunk(500, 1 / 200)
    true = ch.dtheta_b[:, 0].sum()
    sf = cfg.scale_factor_rad_per_pulse
    u = (true / sf) % 1.0
    hi = np.empty(M, bool)
    for m in range(M):
        e = (
            ModelGyro(cfg, np.random.default_rng(m))
            .process(ch.dtheta_b, ch.omega_dot_ib_b, ch.omega_ddot_ib_b, ch.omega_dddot_ib_b, ch.dt)
            .dtheta_rad.sum()
            - true
        )
        lo_e, hi_e = -u * sf, (1 - u) * sf
        assert min(abs(e - lo_e), abs(e - hi_e)) < 1e-9 * sf
        hi[m] = abs(e - hi_e) < abs(e - lo_e)
    k = hi.sum()
    assert stats.binom.ppf(1e-4, M, u) <= k <= stats.binom.ppf(1 - 1e-4, M, u)


def _assert_uncorrelated(e: np.ndarray) -> None:
    """Autocorrelations of ``e`` (mean removed) at lags 1-3 within 4/sqrt(n) of 0 (white)."""
    c = e - e.mean()
    for lag in (1, 2, 3):
        assert abs(np.dot(c[:-lag], c[lag:]) / np.dot(c, c)) < 4.0 / np.sqrt(len(c)), lag


@pytest.mark.parametrize("rate_rad_per_s", [0.0, 3e-5])
def test_randomised_readout_error_is_white_uniform_and_bounded(rate_rad_per_s):
    """No noise or bias: a gyro at rest and one at about the Earth rate (3e-5 rad/s, 2.4"
    pulses: one pulse per 0.4 s). The integrated output's error against the true angle stays
    within one pulse for both readouts. Randomised: the error is (rho_k - r_k) - (rho_-1 -
    r_0), the first term uniform on (-1, 0] pulses and independent per interval: KS test
    against the uniform and lag-1..3 autocorrelations within 4/sqrt(n). Carried, for contrast:
    at rest its error is one constant (spread 0) and at the slow rate a sawtooth of ``P`` =
    pulse / (rate dt) samples per period, whose lag-1 autocorrelation is ``1 - 6/P`` (0.985)."""
    n, dt = 20_000, 1e-3
    cfg = GyroConfig(scale_factor_arcsec_per_pulse=2.42, dynamic_error_model="none")
    sf = cfg.scale_factor_rad_per_pulse
    ch = vibration_chunk(n, dt, amp=(0.0, 0.0, 0.0), rate=(rate_rad_per_s, 0.0, 0.0), f_amp=(0.0, 0.0, 0.0))
    true = np.cumsum(ch.dtheta_b[:, 0])
    args = (ch.dtheta_b, ch.omega_dot_ib_b, ch.omega_ddot_ib_b, ch.omega_dddot_ib_b, dt)
    g = ModelGyro(cfg, np.random.default_rng(5), readout="randomised")
    start = g.readout_offset - g.remainder  # rho_-1 - r_0, pulses
    err = (np.cumsum(g.process(*args).dtheta_rad) - true) / sf
    assert np.all(np.abs(err) < 1.0)
    e = err + start  # rho_k - r_k
    assert stats.kstest(-e, "uniform").pvalue > 1e-3
    _assert_uncorrelated(e)
    carried = ModelGyro(cfg, np.random.default_rng(5))
    err_c = (np.cumsum(carried.process(*args).dtheta_rad) - true) / sf
    assert np.all(np.abs(err_c) < 1.0)
    if rate_rad_per_s == 0.0:
        assert np.ptp(err_c) == 0.0
    else:
        cc = err_c - err_c.mean()
        P = sf / (rate_rad_per_s * dt)
        assert abs(np.dot(cc[:-1], cc[1:]) / np.dot(cc, cc) - (1.0 - 6.0 / P)) < 0.003


# ------------------------------------------------------------------------ accelerometers


def test_accel_deterministic_errors():
    cfg = AccelConfig(bias_ug=200.0, scale_factor_error_ppm=-500.0, quantum_m_per_s=1e-4)
    a = Accelerometer(cfg, np.random.default_rng(2), np.array([0.0, 0.0, 1.0]))
    ch = vibration_chunk(3000, 1 / 200)
    y = a.process(ch.dv_b, ch.dt)
    expect = np.cumsum((1 - 500e-6) * ch.dv_b[:, 2] + 200 * UG * ch.dt)
    assert np.abs(np.cumsum(y) - expect).max() < 1e-4
    np.testing.assert_allclose(y / 1e-4, np.round(y / 1e-4), atol=1e-6)


def test_accel_vrw_and_gauss_markov_over_seeds():
    """VRW: end error variance VRW^2 T. Gauss-Markov: at a fixed sample, variance sigma^2;
    the correlation of g_k and g_{k+L} is exp(-L dt / tau) (Fisher-z bound)."""
    M = 600 if FULL else 300
    dt, n = 1 / 200, 400
    tau, sig = 0.5, 80.0
    cfg_v = AccelConfig(vrw_m_per_s_per_sqrt_h=0.3)
    cfg_g = AccelConfig(bias_instability_ug=sig, bias_correlation_time_s=tau)
    dv = np.zeros((n, 3))
    ev = np.empty(M)
    g0 = np.empty(M)
    gL = np.empty(M)
    L = 60
    for m in range(M):
        ev[m] = Accelerometer(cfg_v, np.random.default_rng(m)).process(dv, dt).sum()
        y = Accelerometer(cfg_g, np.random.default_rng(10_000 + m)).process(dv, dt) / dt
        g0[m], gL[m] = y[100], y[100 + L]
    var_v = (0.3 / 60) ** 2 * n * dt
    lo, hi = stats.chi2.ppf(1e-3, M - 1), stats.chi2.ppf(1 - 1e-3, M - 1)
    assert lo < ev.var(ddof=1) / var_v * (M - 1) < hi
    s2 = (sig * UG) ** 2  # known zero mean: sum of squares ~ sigma^2 chi2(M)
    assert stats.chi2.ppf(1e-3, M) < np.sum(g0**2) / s2 < stats.chi2.ppf(1 - 1e-3, M)
    rho = np.exp(-L * dt / tau)
    z = np.arctanh(np.corrcoef(g0, gL)[0, 1])
    assert abs(z - np.arctanh(rho)) < 3.3 / np.sqrt(M - 3)


# --------------------------------------------------------------------------------- triad


def test_triad_chunked_equals_one_shot_and_seeds():
    cfg = load_sensor_config("navigation-grade")
    ch = vibration_chunk(3000, 1 / 200, rate=(0.01, -0.02, 0.03))
    one = SensorTriad(cfg, np.random.default_rng(7)).process(ch)
    tri = SensorTriad(cfg, np.random.default_rng(7))
    parts = [tri.process(c) for c in split(ch, [1, 8, 1500, 2999])]
    for k in ("dtheta_b", "dv_b", "dyn_error", "t", "dtheta_true_b"):
        np.testing.assert_array_equal(
            np.concatenate([getattr(p, k) for p in parts])
            if k != "t"
            else np.concatenate([parts[0].t] + [p.t[1:] for p in parts[1:]]),
            getattr(one, k),
        )
    again = SensorTriad(cfg, np.random.default_rng(7)).process(ch)
    np.testing.assert_array_equal(again.dtheta_b, one.dtheta_b)
    np.testing.assert_array_equal(again.dv_b, one.dv_b)
    serial = SensorTriad(cfg, np.random.default_rng(7), threads=1).process(ch)
    np.testing.assert_array_equal(serial.dtheta_b, one.dtheta_b)
    np.testing.assert_array_equal(serial.dv_b, one.dv_b)
    other = SensorTriad(cfg, np.random.default_rng(8)).process(ch)
    assert not np.array_equal(other.dtheta_b, one.dtheta_b)
    assert one.metadata["seed"]["entropy"] == 7


@pytest.mark.parametrize("kind", ["rigid", "flexible_printed", "flexible_corrected"])
def test_triad_gyros_see_motion_in_their_own_axes(kind):
    """Quiet sensors: gyro j's output = projection of the exact increment on its input axis
    + its dynamic error (computed here from the closed-form motion in its (i, o, s) axes)."""
    cfg = load_sensor_config(
        "navigation-grade",
        overrides={**QUIET, "gyro.dynamic_error_model": kind, "gyro.scale_factor_arcsec_per_pulse": 0.01},
    )
    ch = vibration_chunk(1000, 1 / 200, amp=(2.0, 1.5, 1.8), freq_hz=(17.0, 23.0, 29.0))
    out = SensorTriad(cfg, np.random.default_rng(3)).process(ch)
    mis = np.array([g.axis_misalignment_arcsec for g in cfg.gyros]) * ARCSEC
    nominal = [np.eye(3), np.eye(3)[[1, 2, 0]], np.eye(3)[[2, 0, 1]]]
    for j in range(3):
        axes = gyro_axes_b(mis)[j]
        # Small rotation m of the nominal triad: u' = u + m x u to first order, orthonormal.
        np.testing.assert_allclose(axes, nominal[j] + np.cross(mis[j], nominal[j]), rtol=0, atol=1e-8)
        np.testing.assert_allclose(axes @ axes.T, np.eye(3), rtol=0, atol=1e-15)
        assert np.linalg.det(axes) == pytest.approx(1.0)
        w = [ch.omega_dot_ib_b @ axes.T, ch.omega_ddot_ib_b @ axes.T, ch.omega_dddot_ib_b @ axes.T]
        K = SensorTriad(cfg, np.random.default_rng(0)).K_full[j]
        dyn = de.increment_error(kind, K, *w, ch.dt)
        np.testing.assert_allclose(out.dyn_error[:, j], dyn, rtol=1e-9, atol=1e-12 * np.abs(dyn).max())
        true = ch.dtheta_b @ axes[0] + dyn
        sf = cfg.gyros[j].scale_factor_rad_per_pulse
        assert np.abs(np.cumsum(out.dtheta_b[:, j]) - np.cumsum(true)).max() < sf
        assert np.abs(np.cumsum(dyn)).max() > 100 * sf  # the dynamic error is well above a pulse
    K_id = np.array([de.to_identifiable(kind, k) for k in SensorTriad(cfg, np.random.default_rng(0)).K_full])
    np.testing.assert_array_equal(out.K_true, K_id)


def test_triad_accels_see_specific_force_on_their_own_axes():
    cfg = load_sensor_config("navigation-grade", overrides={**QUIET, "accel.quantum_m_per_s": 0.0})
    ch = vibration_chunk(500, 1 / 200, f_amp=(3.0, 2.0, 1.0))
    out = SensorTriad(cfg, np.random.default_rng(3)).process(ch)
    mis = np.array([a.axis_misalignment_arcsec for a in cfg.accels]) * ARCSEC
    for j in range(3):
        e = np.eye(3)[j]
        axis = e + np.cross(mis[j], e)  # first order in the small misalignment
        np.testing.assert_allclose(out.dv_b[:, j], ch.dv_b @ axis, rtol=0, atol=1e-9 * np.abs(ch.dv_b).max())
    np.testing.assert_array_equal(out.dv_true_b, ch.dv_b)


def test_triad_refuses_wrong_grid():
    cfg = load_sensor_config("navigation-grade")
    with pytest.raises(ValueError, match="nav_rate_hz"):
        SensorTriad(cfg, np.random.default_rng(0)).process(vibration_chunk(10, 1 / 400))


def test_triad_accepts_its_grid_far_from_the_start():
    """A 10 kHz physics-mode chunk 2400 s into a record: the spacing of its grid times carries
    their rounding (4.5e-9 of an interval), which a relative test alone would refuse (a 40 min
    record reaches 2400 s); a wrong grid there is still refused."""
    from trajectories import Trajectory

    cfg = load_sensor_config("navigation-grade", overrides={"triad.mode": "physics"})
    traj = Trajectory.from_catalogue("static")
    dt = 1.0 / cfg.counter_rate_hz
    t0 = 2400.0 + 3 * dt
    ch = traj.motion(t0, 50, dt)
    assert abs(ch.dt - dt) > 1e-9 * dt  # the rounding the check has to allow
    SensorTriad(cfg, np.random.default_rng(0)).process(ch)
    with pytest.raises(ValueError, match="counter_rate_hz"):
        SensorTriad(cfg, np.random.default_rng(0)).process(traj.motion(t0, 50, dt * (1 + 1e-6)))


def test_preset_coefficients_follow_physics_table():
    """docs/physics.md §7.1: K1 = 1/omega_nat^2 = 1.75e-7 / 1.31e-7 / 9.4e-8 s^2 (lag sign: negative)."""
    tri = SensorTriad(load_sensor_config("navigation-grade"), np.random.default_rng(0))
    np.testing.assert_allclose(-tri.K_full[:, 0], [1.75e-7, 1.31e-7, 9.4e-8], rtol=0.01)


# ------------------------------------------------------------------ physics-mode wiring


def test_stripping_names_match_the_stripping_module():
    from ins_sim.sensors.config import STRIPPING_METHODS
    from ins_sim.sensors.stripping import STRIPPERS

    assert sorted(STRIPPING_METHODS) == sorted(STRIPPERS)


def test_physics_mode_triad_agrees_with_the_analytic_model():
    """Counter-rate chunk -> nav-rate ImuData. With pickoff subtraction (no delay) the output
    is the exact increment + flexure increment within a quantum or so, the flexure increment
    matches the rigid analytic model K . Delta(omega_dot) to the (f/f_n)^2 ~ 0.5 % of
    docs/physics.md §2.5, and chunked == one-shot."""
    over = {**QUIET, "triad.mode": "physics", "triad.stripping": "pickoff_subtraction", "gyro.lock_in_deg_per_s": 0.0}
    cfg = load_sensor_config("navigation-grade", overrides=over)
    ch = vibration_chunk(10000, 1e-4, amp=(0.5, 0.4, 0.3), freq_hz=(17.0, 23.0, 29.0))
    out = SensorTriad(cfg, np.random.default_rng(4)).process(ch)
    assert out.dtheta_b.shape == (200, 3) and out.dt == pytest.approx(1 / 200)
    nav = vibration_chunk(200, 1 / 200, amp=(0.5, 0.4, 0.3), freq_hz=(17.0, 23.0, 29.0))
    np.testing.assert_allclose(out.dtheta_true_b, nav.dtheta_b, rtol=0, atol=1e-15)
    model = SensorTriad(load_sensor_config("navigation-grade", overrides=QUIET), np.random.default_rng(4)).process(nav)
    settle = 40  # the flexure starts from rest: let the 2Q/omega_nat ~ 0.1 s transient go
    d_phys, d_model = out.dyn_error[settle:], model.dyn_error[settle:]
    assert np.sqrt(np.mean((d_phys - d_model) ** 2)) < 0.01 * np.sqrt(np.mean(d_model**2))
    sf = cfg.gyros[0].scale_factor_rad_per_pulse
    resid = np.cumsum(out.dtheta_b - out.dtheta_true_b - out.dyn_error, axis=0)
    assert np.abs(resid).max() < 3 * sf
    tri = SensorTriad(cfg, np.random.default_rng(4))
    parts = [tri.process(c) for c in split(ch, [50, 5000])]
    from ins_sim.core.imu_data import ImuData

    np.testing.assert_array_equal(ImuData.concatenate(parts).dtheta_b, out.dtheta_b)
    with pytest.raises(ValueError, match="multiple of"):
        SensorTriad(cfg, np.random.default_rng(4)).process(split(ch, [49])[0])


def test_physics_pickoff_readout_error_is_white_like_the_randomised_model_readout():
    """Independent check of the model gyro's ``"randomised"`` readout against the physics
    gyro it stands for: a physics-mode triad at rest (no noise, bias or lock-in) with pickoff
    subtraction, 20 s at 1 kHz. Gyro y (no Earth rate in the chunk) has an integrated
    output error of variance 1/12 pulse^2 (the uniform remainder; bound from the uniform's
    fourth moment, 4 standard errors) and lag-1..3 autocorrelations within 4/sqrt(n) of 0."""
    over = {
        **QUIET,
        "triad.mode": "physics",
        "triad.stripping": "pickoff_subtraction",
        "triad.nav_rate_hz": 1000.0,
        "gyro.lock_in_deg_per_s": 0.0,
    }
    cfg = load_sensor_config("navigation-grade", overrides=over)
    ch = vibration_chunk(200_000, 1.0 / cfg.counter_rate_hz, amp=(0.0, 0.0, 0.0), f_amp=(0.0, 0.0, 0.0))
    out = SensorTriad(cfg, np.random.default_rng(3)).process(ch)
    e = np.cumsum(out.dtheta_b[:, 1] - out.dtheta_true_b[:, 1]) / cfg.gyros[1].scale_factor_rad_per_pulse
    n = len(e)
    assert n > 19_000
    c = e - e.mean()
    se = np.sqrt((1 / 80 - 1 / 144) / n)  # standard error of the variance of a uniform on one pulse
    assert abs(np.mean(c**2) - 1 / 12) < 4 * se, (np.mean(c**2), 1 / 12, se)
    _assert_uncorrelated(e)


@pytest.mark.parametrize("method", ["whole_period", "fir", "pickoff_subtraction"])
def test_physics_mode_output_is_aligned_with_its_truth(method):
    """Physics-mode ImuData: each gyro's increment equals the exact increment over the *same*
    interval (projected on its input axis) plus the true flexure increment, to within the
    quantization seen through the stripper (a difference of two outputs moves by at most
    ``sum |w_i|`` pulses for reading weights w_i: FIR sum |taps|, cubic crossing interpolation
    1.25, pickoff 1; stripping.py). Motion: 2.2 rad/s at 20 Hz about x (1 deg, the sculling
    scenario) plus slower y, z tones. A stripper delay of 2.5 ms left in the output would give
    ~470 pulses, a 1.15% FIR gain loss at 20 Hz 17 pulses. Also: the emitted truth is
    the closed form on the nav grid, the output lags the motion by at most latency_intervals
    (the first 1-interval chunk is held back entirely unless there is no latency), and chunked
    equals one-shot."""
    kw = {"amp": (2.2, 0.4, 0.3), "freq_hz": (20.0, 5.0, 7.0)}
    over = {**QUIET, "triad.mode": "physics", "triad.stripping": method, "gyro.lock_in_deg_per_s": 0.0}
    cfg = load_sensor_config("navigation-grade", overrides=over)
    ch = vibration_chunk(20000, 1e-4, **kw)
    tri = SensorTriad(cfg, np.random.default_rng(0))
    parts = [tri.process(c) for c in split(ch, [50, 7000])]
    lat = tri.latency_intervals
    assert parts[0].n_intervals == (1 if lat == 0 else 0)
    from ins_sim.core.imu_data import ImuData

    out = ImuData.concatenate(parts)
    assert 400 - lat <= out.n_intervals <= 400
    n = out.n_intervals
    nav = vibration_chunk(400, 1 / 200, **kw)
    np.testing.assert_allclose(out.t, nav.t[: n + 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(out.dtheta_true_b, nav.dtheta_b[:n], rtol=0, atol=1e-15)
    np.testing.assert_allclose(out.dv_true_b, nav.dv_b[:n], rtol=0, atol=1e-15)
    one = SensorTriad(cfg, np.random.default_rng(0)).process(ch)
    assert one.n_intervals == n
    sf = min(g.scale_factor_rad_per_pulse for g in cfg.gyros)
    np.testing.assert_allclose(out.dtheta_b, one.dtheta_b, rtol=0, atol=1e-8 * sf)
    np.testing.assert_array_equal(out.dv_b, one.dv_b)
    for j, g in enumerate(tri.gyros):  # from the first interval on (start-up included)
        true_j = out.dtheta_true_b @ tri.gyro_axes_b[j][0]
        err = np.cumsum(out.dtheta_b[:, j] - true_j - out.dyn_error[:, j])
        weights = np.abs(g.stripper.taps).sum() if method == "fir" else 1.25 if method == "whole_period" else 1.0
        assert np.abs(err).max() < weights * cfg.gyros[j].scale_factor_rad_per_pulse, (method, j)
