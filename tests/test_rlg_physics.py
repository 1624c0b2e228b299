"""Physics-level dithered RLG (ins_sim.sensors.rlg_physics) against closed forms."""

import os

import allantools
import numpy as np
import pytest
from numba import njit
from scipy.signal import hilbert

from ins_sim.core.units import DEG_PER_H, DEG_PER_SQRT_H
from ins_sim.sensors.rlg_physics import RlgPhysics, RlgPhysicsParams, count_pulses
from ins_sim.sensors.stream_pool import block_edges, run_streams
from ins_sim.sensors.stripping import make_stripper

FULL = os.environ.get("INS_SIM_FULL") == "1"
EARTH = 7.292115e-5


def quiet(**kw):
    """Parameters with every error source off unless given."""
    return RlgPhysicsParams(**kw)


def static_motion(n, rate_i=EARTH, h=1e-4):
    w = np.zeros((n + 1, 3))
    w[:, 0] = rate_i
    return w, np.zeros((n + 1, 3)), w[1:] * h


def sine_motion(n, amp, f, h=1e-4, axis=0, t0=0.0):
    """omega_axis = amp sin(2 pi f t): rate, acceleration and exact increments."""
    t = t0 + np.arange(n + 1) * h
    w = 2 * np.pi * f
    om = np.zeros((n + 1, 3))
    od = np.zeros((n + 1, 3))
    dth = np.zeros((n, 3))
    om[:, axis] = amp * np.sin(w * t)
    od[:, axis] = amp * w * np.cos(w * t)
    dth[:, axis] = amp / w * (np.cos(w * t[:-1]) - np.cos(w * t[1:]))
    return t, om, od, dth


def run_chunks(gyro, om, od, dth, sizes):
    out, i = [], 0
    for s in sizes:
        out.append(gyro.process(om[i : i + s + 1], od[i : i + s + 1], dth[i : i + s]))
        i += s
    assert i == len(dth)
    return out


# --------------------------------------------------------------------------------------------
# flexure: ramp and transmissibility


def test_flexure_ramp_steady_error_and_transient_time_constant():
    """omega_dot_i = A1 (t - t1)+: error rate -> -A1/wn^2 (eq 24, units slip fixed), transient
    decays with 2Q/wn; checked on the flexure truth and on the stripped pulse output."""
    p = quiet(natural_frequency_hz=400.0, q_factor=150.0)
    h = p.dt_s
    wn = p.omega_n_rad_per_s
    a1, t1 = 2.0e4, 0.2
    n = 40_000
    t = np.arange(n + 1) * h
    tr = np.maximum(t - t1, 0.0)
    om = np.zeros((n + 1, 3))
    od = np.zeros((n + 1, 3))
    dth = np.zeros((n, 3))
    om[:, 0] = 0.5 * a1 * tr**2
    od[:, 0] = a1 * tr
    dth[:, 0] = a1 / 6.0 * (tr[1:] ** 3 - tr[:-1] ** 3)
    c = RlgPhysics(p, np.random.default_rng(0)).process(om, od, dth)
    # physics error per interval = Sagnac angle - case rotation - dither
    err = c.sagnac_rad - dth[:, 0] - np.diff(c.pickoff_rad)
    ss = slice(int(1.6 / h), n)
    expected_rate = -a1 / wn**2
    assert abs(np.mean(err[ss]) / h / expected_rate - 1.0) < 0.01
    # transient: theta_dyn minus its steady state rings with envelope exp(-t wn/(2Q))
    steady = expected_rate * (tr - 2 * p.zeta / wn)
    ring = c.flexure_dynamic_rad - steady
    seg = (t > t1 + 0.02) & (t < t1 + 0.62)
    env = np.abs(hilbert(ring[(t > t1) & (t < t1 + 0.8)]))[: seg.sum()]  # trim Hilbert edges
    tt = t[seg]
    slope = np.polyfit(tt, np.log(env), 1)[0]
    assert abs(-1.0 / slope / (2 * p.q_factor / wn) - 1.0) < 0.01
    # the same on the counted and stripped output (quantization bounded by one pulse per reading)
    s = make_stripper("pickoff_subtraction", p).process(c)
    k0, k1 = int(1.6 / h) // 50, n // 50
    out = np.sum(s.dtheta_rad[k0:k1])
    truth = a1 / 6.0 * (tr[k1 * 50] ** 3 - tr[k0 * 50] ** 3)
    expected = expected_rate * (k1 - k0) * 50 * h
    assert abs(out - truth - expected) < 2 * p.scale_factor_rad_per_pulse
    assert abs(expected) > 200 * 2 * p.scale_factor_rad_per_pulse  # so that 2 pulses is < 1%


def _fit_complex(t, y, f):
    """Least-squares complex amplitude Y of y = Re(Y exp(j 2 pi f t))."""
    a = np.column_stack([np.cos(2 * np.pi * f * t), -np.sin(2 * np.pi * f * t)])
    cr, ci = np.linalg.lstsq(a, y, rcond=None)[0]
    return cr + 1j * ci


def _foh_grid_response(f, wn, zeta, h, n_images=200):
    """theta/omega_dot on the grid for the FOH input: sum over the hold's images of
    sinc^2(f h + k) H(j 2 pi (f + k/h)), H(s) = -1/(s^2 + 2 zeta wn s + wn^2)."""
    k = np.arange(-n_images, n_images + 1)
    fk = f + k / h
    s = 2j * np.pi * fk
    return np.sum(np.sinc(f * h + k) ** 2 * (-1.0 / (s**2 + 2 * zeta * wn * s + wn**2)))


@pytest.mark.parametrize("f", [2.0, 20.0, 100.0, 200.0, 300.0, 1000.0])
def test_transmissibility_closed_form(f):
    """Block/case gain 1 + w^2/(wn^2 - w^2 + 2j zeta wn w) (with the hold's spectrum); for
    f << f_n the gain error is (f/f_n)^2."""
    p = quiet(natural_frequency_hz=400.0, q_factor=150.0)
    h, wn = p.dt_s, p.omega_n_rad_per_s
    n = 22_000
    t, om, od, dth = sine_motion(n, 0.3, f, h)
    c = RlgPhysics(p, np.random.default_rng(0)).process(om, od, dth)
    block = c.sagnac_rad - np.diff(c.pickoff_rad)
    ncyc = int(np.floor(0.6 * f))  # integer cycles after 1.4 s (> 11 time constants)
    i0 = int(1.4 / h)
    i1 = i0 + round(ncyc / f / h) if ncyc else n
    sel = slice(i0, min(i1, n))
    tm = t[:-1][sel]
    gain = _fit_complex(tm, block[sel], f) / _fit_complex(tm, dth[sel, 0], f)
    w = 2 * np.pi * f
    expected = 1.0 + (1j * w) ** 2 * _foh_grid_response(f, wn, p.zeta, h)
    assert abs((gain - 1.0) / (expected - 1.0) - 1.0) < 1e-6  # exact discretisation
    cont = 1.0 + w**2 / (wn**2 - w**2 + 2j * p.zeta * wn * w)
    assert abs((expected - 1) / (cont - 1) - 1) < 2 * (np.pi * f * h) ** 2  # hold only shaves (f h)^2
    if f <= 20.0:
        assert abs(abs(gain) - 1.0 - (f / 400.0) ** 2) < 0.01 * (f / 400.0) ** 2


# --------------------------------------------------------------------------------------------
# misalignment and bending


def test_misaligned_dither_axis_couples_cross_axis_jerk():
    """Rigid misalignment (eq 33/34): acceleration about the dither axis omega_dot_i +
    theta_s omega_dot_o - theta_o omega_dot_s, so a ramp in omega_dot_o / omega_dot_s gives the
    error rates -theta_s A/wn^2 and +theta_o A/wn^2."""
    th_o, th_s = 4e-3, -7e-3
    p = quiet(natural_frequency_hz=440.0, misalignment_o_rad=th_o, misalignment_s_rad=th_s)
    h, wn = p.dt_s, p.omega_n_rad_per_s
    n = 25_000
    t = np.arange(n + 1) * h
    a = 3.0e4
    for axis, coeff in ((1, th_s), (2, -th_o)):
        om = np.zeros((n + 1, 3))
        od = np.zeros((n + 1, 3))
        dth = np.zeros((n, 3))
        om[:, axis] = 0.5 * a * t**2
        od[:, axis] = a * t
        dth[:, axis] = a / 6 * (t[1:] ** 3 - t[:-1] ** 3)
        c = RlgPhysics(p, np.random.default_rng(1)).process(om, od, dth)
        err = c.sagnac_rad - dth[:, 0] - np.diff(c.pickoff_rad)
        np.testing.assert_allclose(np.mean(err[5000:]) / h, -coeff * a / wn**2, rtol=1e-6)


def test_bending_quasi_static_and_input_axis_tilt_rectification():
    """Bending (eq 37): beta_o -> -omega_dot_o/w_bo^2. Under the cross-axis motion
    omega_o = a cos wt, omega_s = a sin wt the tilted input axis (docs/physics.md §4.4) rectifies:
    mean(beta_s omega_o - beta_o omega_s) = -(w a^2/2) Re(G_o + G_s), G = 1/(w_b^2 - w^2 + 2j z w_b w)."""
    fo, fs_, zo, zs = 1500.0, 2300.0, 0.05, 0.08
    p = quiet(
        natural_frequency_hz=400.0,
        bending_enabled=True,
        bending_natural_frequency_o_hz=fo,
        bending_natural_frequency_s_hz=fs_,
        bending_damping_ratio_o=zo,
        bending_damping_ratio_s=zs,
    )
    h = p.dt_s
    n = 30_000
    t = np.arange(n + 1) * h
    amp, f = 0.5, 20.0
    w = 2 * np.pi * f
    om = np.column_stack([np.zeros(n + 1), amp * np.cos(w * t), amp * np.sin(w * t)])
    od = np.column_stack([np.zeros(n + 1), -amp * w * np.sin(w * t), amp * w * np.cos(w * t)])
    dth = np.column_stack(
        [
            np.zeros(n),
            amp / w * (np.sin(w * t[1:]) - np.sin(w * t[:-1])),
            amp / w * (np.cos(w * t[:-1]) - np.cos(w * t[1:])),
        ]
    )
    c = RlgPhysics(p, np.random.default_rng(2)).process(om, od, dth)
    wbo, wbs = 2 * np.pi * fo, 2 * np.pi * fs_
    go = 1 / (wbo**2 - w**2 + 2j * zo * wbo * w)
    gs = 1 / (wbs**2 - w**2 + 2j * zs * wbs * w)
    expected_bo = np.real(-go * 1j * w * amp * np.exp(1j * w * t))
    sel = slice(5000, None)
    np.testing.assert_allclose(c.bending_o_rad[sel], expected_bo[sel], rtol=0, atol=2e-3 * np.max(np.abs(expected_bo)))
    tilt = c.sagnac_rad - dth[:, 0] - np.diff(c.pickoff_rad) - np.diff(c.flexure_dynamic_rad)
    np.testing.assert_allclose(c.tilt_rad, tilt, rtol=0, atol=1e-15)
    ncyc = slice(5000, 5000 + round(20 / f / h))  # 20 whole cycles
    mean_rate = np.mean(tilt[ncyc]) / h
    expected = -0.5 * w * amp**2 * np.real(go + gs)
    assert abs(mean_rate / expected - 1.0) < 2e-3


# --------------------------------------------------------------------------------------------
# lock-in (Adler)


@njit(cache=True)
def _adler_brute_force(inc, g, b, h, r0, steps_per_rad):
    """Reference: RK4 on psi' = a(t) - b sin psi over the whole record with tiny steps, the same
    piecewise-linear a(t) as count_pulses; returns the lock-in phase change per interval (pulses)."""
    m = inc.shape[0]
    out = np.zeros(m)

    def f(x, tt, a0, s):
        return a0 + s * tt - b * np.sin(x)

    psi = 2 * np.pi * r0
    for k in range(m):
        c = inc[k] / h - 0.5 * (g[k] + g[k + 1])
        a0 = 2 * np.pi * (g[k] + c)
        s = 2 * np.pi * (g[k + 1] - g[k]) / h
        amax = max(abs(a0), abs(a0 + s * h), b)
        n = max(1, int(np.ceil(h * amax * steps_per_rad)))
        dt = h / n
        start = psi
        for j in range(n):
            tau = j * dt
            k1 = f(psi, tau, a0, s)
            k2 = f(psi + 0.5 * dt * k1, tau + 0.5 * dt, a0, s)
            k3 = f(psi + 0.5 * dt * k2, tau + 0.5 * dt, a0, s)
            k4 = f(psi + dt * k3, tau + dt, a0, s)
            psi += dt * (k1 + 2 * k2 + 2 * k3 + k4) / 6
        out[k] = (psi - start) / (2 * np.pi) - inc[k]
    return out


def _capture_counter_inputs(p, om, od, dth, seed):
    """Run the gyro without lock-in to get the counter's inputs (inc, g) for the same physics."""
    import ins_sim.sensors.rlg_physics as mod

    captured = {}
    orig = mod.count_pulses

    def spy(inc, g, b, h, state):
        captured.update(inc=inc.copy(), g=g.copy(), r0=state[0])
        return orig(inc, g, b, h, state)

    mod.count_pulses = spy
    try:
        RlgPhysics(p, np.random.default_rng(seed)).process(om, od, dth)
    finally:
        mod.count_pulses = orig
    return captured


@pytest.mark.parametrize("lock_deg", [0.05, 0.5])
def test_lock_in_windowed_integration_matches_brute_force_adler(lock_deg):
    """0.05 deg/s: navigation grade (kicks ~0.02 rad, no re-anchoring of the RK4 stages'
    Taylor offset); 0.5 deg/s: kicks ~0.2 rad, re-anchored several times per turn-around."""
    p = quiet(natural_frequency_hz=440.0, lock_in_deg_per_s=lock_deg, dither_noise_fraction=0.02)
    n = 1500  # 66 dither turn-arounds
    om, od, dth = static_motion(n)
    cap = _capture_counter_inputs(p, om, od, dth, seed=7)
    sf = p.scale_factor_rad_per_pulse
    b = 2 * np.pi * lock_deg * np.pi / 180 / sf
    ref = np.cumsum(_adler_brute_force(cap["inc"], cap["g"], b, p.dt_s, cap["r0"], 20.0))
    _, lock = count_pulses(cap["inc"], cap["g"], b, p.dt_s, np.array([cap["r0"], 0.0]))
    fast = np.cumsum(lock)
    # compare where the beat rate is high (the wiggle b/|a| that the fast path drops is tiny)
    a = 2 * np.pi * np.abs(cap["g"][1:])
    sel = a > 0.5 * a.max()
    kick = lock_deg * np.pi / 180 * np.sqrt(sf / (2 * p.dither_amplitude_rad * p.omega_n_rad_per_s**2)) / sf
    assert np.std(ref[sel]) > 2 * kick  # the lock-in does act: a random walk of kicks
    # bound: the dropped wiggle b/|a| plus 1 % of a kick per turn-around accumulated at random
    wiggle = np.max(b / a[sel]) / (2 * np.pi)
    assert np.max(np.abs(fast[sel] - ref[sel])) < wiggle + 0.01 * kick * np.sqrt(66)


def test_inverse_rate_integral_matches_the_closed_form():
    """Outside-window pull int_0^h dt / a(t), a linear of one sign: series branch (|y| < 0.25)
    and log1p branch against h log(a1/a0) / (a1 - a0) in long double; s -> 0 gives h / a."""
    from ins_sim.sensors.rlg_physics import _inv_rate_interval

    h = 1e-4
    for a0, a1 in ((1.0e6, 1.3e6), (-2.0e5, -1.4e5), (3.0e5, 2.0e6), (-9.0e5, -1.0e5)):
        la0, la1 = np.longdouble(a0), np.longdouble(a1)
        exact = float(np.longdouble(h) * np.log(la1 / la0) / (la1 - la0))
        assert abs(_inv_rate_interval(a0, a1, h) / exact - 1.0) < 1e-13, (a0, a1)
    assert _inv_rate_interval(-4e5, -4e5, h) == h / -4e5
    assert abs(_inv_rate_interval(5e5, 5e5 * (1 + 1e-9), h) / (h / (5e5 * (1 + 0.5e-9))) - 1.0) < 1e-15


def test_lock_in_without_dither_follows_adler_closed_form():
    """Undithered: locked (zero output) below Omega_L, mean rate sqrt(W^2 - Omega_L^2) above."""
    lock_deg = 0.05
    lock = np.deg2rad(lock_deg)
    p = quiet(dither_amplitude_arcsec=0.0, lock_in_deg_per_s=lock_deg)
    n = 100_000
    sf = p.scale_factor_rad_per_pulse
    for ratio in (0.8, 2.0, 30.0):
        om, od, dth = static_motion(n, rate_i=ratio * lock)
        c = RlgPhysics(p, np.random.default_rng(3)).process(om, od, dth)
        expected = np.sqrt(max(ratio**2 - 1.0, 0.0)) * lock * n * p.dt_s / sf
        assert abs(c.pulses.sum() - expected) <= 1.0 + 1e-4 * expected


def _lock_in_rw_closed_form(p):
    """Per turn-around kick amplitude Omega_L sqrt(SF/Omega_dot) (first-order stationary phase:
    delta = -Omega_L sqrt(2 pi / a') sin(psi_c + pi/4) in beat units), random phases: random walk
    N = (Omega_L / 2 pi) sqrt(SF / (A f_d)) rad/sqrt(s)."""
    lock = np.deg2rad(p.lock_in_deg_per_s)
    return (
        lock / (2 * np.pi) * np.sqrt(p.scale_factor_rad_per_pulse / (p.dither_amplitude_rad * p.natural_frequency_hz))
    )


def test_dither_lock_in_random_walk_matches_closed_form():
    p = quiet(natural_frequency_hz=437.3, lock_in_deg_per_s=0.05, dither_noise_fraction=0.02)
    n_seg, seg = 240, 10_000  # 240 one-second segments
    variances = []
    for seed in (11, 12):
        om, od, dth = static_motion(n_seg // 2 * seg)
        c = RlgPhysics(p, np.random.default_rng(seed)).process(om, od, dth)
        cum = np.concatenate([[0.0], np.cumsum(c.lock_in_rad)])
        variances.append(np.diff(cum[::seg]) ** 2)
    var = np.mean(np.concatenate(variances))
    n_fit = np.sqrt(var / (seg * p.dt_s))
    # 240 segments: std of the variance estimate sqrt(2/240) = 9 %, so ~4.6 % on N; 15 % is > 3 sigma
    assert abs(n_fit / _lock_in_rw_closed_form(p) - 1.0) < 0.15


# --------------------------------------------------------------------------------------------
# noise, quantization, Allan deviation


def _allan_fit(rate, tau0):
    """Fit AVAR(tau) = 3 Q^2/tau^2 + N^2/tau (IEEE Std 952-1997 annex C: quantization and angle
    random walk) to the overlapping Allan variance by weighted linear least squares; the weights
    are edf/AVAR_model^2 with the white-FM equivalent degrees of freedom of NIST SP 1065 §5.3."""
    taus, adev, _, _ = allantools.oadev(rate, rate=1.0 / tau0, data_type="freq", taus="octave")
    n = len(rate)
    m = np.round(taus / tau0)
    keep = m <= n / 20
    taus, avar, m = taus[keep], adev[keep] ** 2, m[keep]
    edf = (3 * (n - 1) / (2 * m) - 2 * (n - 2) / n) * 4 * m**2 / (4 * m**2 + 5)
    a = np.column_stack([3 / taus**2, 1 / taus])
    model = avar
    for _ in range(3):
        w = np.sqrt(edf) / model
        x = np.linalg.lstsq(a * w[:, None], avar * w, rcond=None)[0]
        model = a @ x
    return np.sqrt(x)


def _allan_case(arw_deg, duration_s, seeds, fd=(437.3,)):
    """Static pickoff-subtraction output of independent gyros; (params, Q estimates, N estimates).

    The dither frequencies are chosen incommensurate with the 200 Hz output rate: with
    f_d T_out rational the dither phase at the epochs repeats and the quantization error is
    periodic rather than white."""
    chunk = 200_000
    q_est, n_est = [], []
    for seed in seeds:
        for f in fd:
            p = quiet(natural_frequency_hz=f, arw_deg_per_sqrt_h=arw_deg)
            gyro = RlgPhysics(p, np.random.default_rng(seed))
            strip = make_stripper("pickoff_subtraction", p)
            om, od, dth = static_motion(chunk)
            out = [strip.process(gyro.process(om, od, dth)).dtheta_rad for _ in range(int(duration_s * 1e4) // chunk)]
            rate = np.concatenate(out) / 0.005 - EARTH
            q, nn = _allan_fit(rate, 0.005)
            q_est.append(q)
            n_est.append(nn)
    return p, np.array(q_est), np.array(n_est)


def _check_allan(p, q_est, n_est):
    q_true = p.scale_factor_rad_per_pulse / np.sqrt(12.0)
    n_true = p.arw_deg_per_sqrt_h * DEG_PER_SQRT_H
    assert abs(np.mean(q_est) / q_true - 1) < 0.10, q_est / q_true
    assert abs(np.mean(n_est) / n_true - 1) < 0.10, n_est / n_true


def test_allan_deviation_recovers_arw_and_quantization_short():
    """CI variant: 5 min per seed with a large ARW so that both Allan slopes are well sampled."""
    _check_allan(*_allan_case(0.05, 300.0, seeds=(1, 2, 3)))


@pytest.mark.slow
def test_allan_deviation_recovers_arw_and_quantization_long():
    """INS_SIM_FULL=1: navigation grade (0.003 deg/sqrt h, 2.42"/pulse), 2 h of three gyros.
    Reduced: 0.01 deg/sqrt h, 20 min of three gyros."""
    if FULL:
        _check_allan(*_allan_case(0.003, 7200.0, seeds=(1,), fd=(379.3, 437.3, 521.7)))
    else:
        _check_allan(*_allan_case(0.01, 1200.0, seeds=(1,), fd=(379.3, 437.3, 521.7)))


def test_bias_and_scale_factor_error():
    p = quiet(natural_frequency_hz=437.3, bias_deg_per_h=3.0, scale_factor_error_ppm=500.0)
    n = 200_000
    rate = 0.2
    om, od, dth = static_motion(n, rate_i=rate)
    c = RlgPhysics(p, np.random.default_rng(4)).process(om, od, dth)
    total = c.pulses.sum() * p.scale_factor_rad_per_pulse
    expected = (rate * (1 + 500e-6) + 3.0 * DEG_PER_H) * n * p.dt_s
    assert abs(total - expected) < 2 * p.scale_factor_rad_per_pulse


def test_arw_increment_statistics():
    """White rate noise: sigma of the angle per step = N sqrt(h) (checked on the Sagnac truth)."""
    p = quiet(arw_deg_per_sqrt_h=0.5)
    om, od, dth = static_motion(200_000, rate_i=0.0)
    c = RlgPhysics(p, np.random.default_rng(5)).process(om, od, dth)
    noise = c.sagnac_rad - np.diff(c.pickoff_rad) - np.diff(c.flexure_dynamic_rad)
    sigma = 0.5 * DEG_PER_SQRT_H * np.sqrt(p.dt_s)
    # 200 000 samples: std of the std estimate 0.16 %
    assert abs(np.std(noise) / sigma - 1) < 0.01
    assert abs(np.mean(noise)) < 4 * sigma / np.sqrt(len(noise))


# --------------------------------------------------------------------------------------------
# streaming and validation


def test_chunked_equals_one_shot_with_every_feature_on():
    p = quiet(
        natural_frequency_hz=520.0,
        dither_noise_fraction=0.03,
        misalignment_o_rad=1e-4,
        misalignment_s_rad=-2e-4,
        bending_enabled=True,
        scale_factor_error_ppm=3.0,
        bias_deg_per_h=0.01,
        arw_deg_per_sqrt_h=0.003,
        lock_in_deg_per_s=0.05,
    )
    n = 12_345
    rng = np.random.default_rng(9)
    t = np.arange(n + 1) * p.dt_s
    om = np.zeros((n + 1, 3))
    od = np.zeros((n + 1, 3))
    dth = np.zeros((n, 3))
    for ax, (a, f) in enumerate(zip(rng.uniform(0.1, 1, 3), (7.0, 31.0, 113.0), strict=True)):
        w = 2 * np.pi * f
        om[:, ax] = a * np.sin(w * t)
        od[:, ax] = a * w * np.cos(w * t)
        dth[:, ax] = a / w * (np.cos(w * t[:-1]) - np.cos(w * t[1:]))
    one = RlgPhysics(p, np.random.default_rng(42)).process(om, od, dth)
    parts = run_chunks(RlgPhysics(p, np.random.default_rng(42)), om, od, dth, [1, 4000, 17, 8327])
    for field in ("pulses", "sagnac_rad", "tilt_rad", "lock_in_rad"):
        assert np.array_equal(getattr(one, field), np.concatenate([getattr(q, field) for q in parts])), field
    for field in ("pickoff_rad", "flexure_dynamic_rad", "bending_o_rad", "bending_s_rad"):
        joined = np.concatenate([getattr(parts[0], field)] + [getattr(q, field)[1:] for q in parts[1:]])
        assert np.array_equal(getattr(one, field), joined), field
    assert parts[2].start_index == 4001
    # a different seed gives a different record
    other = RlgPhysics(p, np.random.default_rng(43)).process(om, od, dth)
    assert not np.array_equal(one.pulses, other.pulses)


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("q_factor", -3.0, r"q_factor = -3.0 is not allowed: allowed range is \[5, 10000\]"),
        ("natural_frequency_hz", float("nan"), "natural_frequency_hz"),
        ("scale_factor_arcsec_per_pulse", 0.0, "scale_factor_arcsec_per_pulse"),
        ("lock_in_deg_per_s", -0.1, "lock_in_deg_per_s"),
        ("counter_rate_hz", 4000.0, "counter_rate_hz = 4000.0"),
        ("bending_enabled", 1, "bending_enabled = 1 is not allowed: expected a bool"),
        ("misalignment_o_rad", 0.1, "misalignment_o_rad"),
    ],
)
def test_bad_params_raise_clear_errors(field, value, match):
    with pytest.raises(ValueError, match=match):
        RlgPhysicsParams(**{field: value})


def test_counter_rate_too_low_for_the_dither_frequency():
    with pytest.raises(ValueError, match=r"too low for natural_frequency_hz = 2500.0.*5500.0 Hz"):
        RlgPhysicsParams(natural_frequency_hz=2500.0, counter_rate_hz=5000.0)
    RlgPhysicsParams(natural_frequency_hz=2500.0, counter_rate_hz=5500.0)


def test_bad_inputs_raise():
    g = RlgPhysics(quiet(), np.random.default_rng(0))
    om, od, dth = static_motion(10)
    with pytest.raises(ValueError, match="expected omega_ios"):
        g.process(om[:-1], od, dth)
    bad = od.copy()
    bad[3, 1] = np.inf
    with pytest.raises(ValueError, match="finite"):
        g.process(om, bad, dth)
    with pytest.raises(ValueError, match="Generator"):
        RlgPhysics(quiet(), np.random.RandomState(0))


def _reference_chunk(p, rng, om, od, dth):
    """Independent numpy composition of steps 1-5 (DampedOscillator, dither_angle), one chunk,
    with the same random draws as RlgPhysics (spawned drive / ARW streams, initial remainder)."""
    from ins_sim.sensors.flexure import DampedOscillator, dither_angle, drive_noise_sigma

    h = p.dt_s
    m = len(dth)
    rng_drive, rng_arw = rng.spawn(2)
    r0 = rng.uniform(0.0, 1.0)
    if p.bending_enabled:
        bo = DampedOscillator(2 * np.pi * p.bending_natural_frequency_o_hz, p.bending_damping_ratio_o, h).run(
            -od[:, 1]
        )[:, 0]
        bs = DampedOscillator(2 * np.pi * p.bending_natural_frequency_s_hz, p.bending_damping_ratio_s, h).run(
            -od[:, 2]
        )[:, 0]
    else:
        bo = bs = np.zeros(m + 1)
    odd = od[:, 0] + (p.misalignment_s_rad + bs) * od[:, 1] - (p.misalignment_o_rad + bo) * od[:, 2]
    x_dyn = DampedOscillator(p.omega_n_rad_per_s, p.zeta, h).run(-odd)
    th, thd = dither_angle(0, m + 1, p.natural_frequency_hz, h, p.dither_amplitude_rad, p.dither_phase_rad)
    sig = drive_noise_sigma(p.dither_noise_fraction, p.dither_amplitude_rad, p.omega_n_rad_per_s, p.zeta, h)
    osc = DampedOscillator(p.omega_n_rad_per_s, p.zeta, h)
    osc._x = np.zeros(2)
    x_n = osc.run(np.zeros(m + 1), sig * rng_drive.standard_normal(m))
    pick = th + x_n[:, 0]
    theta = pick + x_dyn[:, 0]
    theta_dot = thd + x_n[:, 1] + x_dyn[:, 1]
    one = 1 + 1e-6 * p.scale_factor_error_ppm
    case = dth[:, 0] + 0.5 * (bs[1:] + bs[:-1]) * dth[:, 1] - 0.5 * (bo[1:] + bo[:-1]) * dth[:, 2]
    sag = (
        one * (case + np.diff(theta))
        + p.bias_deg_per_h * DEG_PER_H * h
        + p.arw_deg_per_sqrt_h * DEG_PER_SQRT_H * np.sqrt(h) * rng_arw.standard_normal(m)
    )
    sf = p.scale_factor_rad_per_pulse
    rate = one * (om[:, 0] + bs * om[:, 1] - bo * om[:, 2] + theta_dot) / sf
    b = 2 * np.pi * np.deg2rad(p.lock_in_deg_per_s) / sf
    pulses, _ = count_pulses.py_func(sag / sf, rate, b, h, np.array([r0, 0.0]))
    return pick, x_dyn[:, 0], bo, bs, sag, pulses


def test_fused_kernel_matches_numpy_reference():
    p = quiet(
        natural_frequency_hz=380.0,
        dither_noise_fraction=0.03,
        misalignment_o_rad=3e-4,
        misalignment_s_rad=-2e-4,
        bending_enabled=True,
        bending_natural_frequency_o_hz=900.0,
        scale_factor_error_ppm=30.0,
        bias_deg_per_h=1.0,
        arw_deg_per_sqrt_h=0.01,
        lock_in_deg_per_s=0.05,
    )
    n = 3000
    rng = np.random.default_rng(21)
    t = np.arange(n + 1) * p.dt_s
    om, od, dth = np.zeros((n + 1, 3)), np.zeros((n + 1, 3)), np.zeros((n, 3))
    for ax, (a, f) in enumerate(zip(rng.uniform(0.5, 2, 3), (11.0, 37.0, 71.0), strict=True)):
        w = 2 * np.pi * f
        om[:, ax] = a * np.sin(w * t + ax)
        od[:, ax] = a * w * np.cos(w * t + ax)
        dth[:, ax] = a / w * (np.cos(w * t[:-1] + ax) - np.cos(w * t[1:] + ax))
    c = RlgPhysics(p, np.random.default_rng(5)).process(om, od, dth)
    pick, thd, bo, bs, sag, pulses = _reference_chunk(p, np.random.default_rng(5), om, od, dth)
    amp = p.dither_amplitude_rad
    np.testing.assert_allclose(c.pickoff_rad, pick, rtol=0, atol=1e-12 * amp)
    np.testing.assert_allclose(c.flexure_dynamic_rad, thd, rtol=0, atol=1e-12 * np.max(np.abs(thd)))
    np.testing.assert_allclose(c.bending_o_rad, bo, rtol=0, atol=1e-12 * np.max(np.abs(bo)))
    np.testing.assert_allclose(c.bending_s_rad, bs, rtol=0, atol=1e-12 * np.max(np.abs(bs)))
    np.testing.assert_allclose(c.sagnac_rad, sag, rtol=0, atol=1e-11 * amp)
    assert np.array_equal(c.pulses, pulses)


# --------------------------------------------------------------------------------------------
# load-balanced threading of the gyro streams (stream_pool)


def test_block_edges_cover_the_chunk_on_aligned_boundaries():
    assert block_edges(20_000, 2, 50) == [0, 10_000, 20_000]
    assert block_edges(1050, 4, 50) == [0, 250, 500, 800, 1050]
    assert block_edges(30, 4, 50) == [0, 30]  # no aligned interior boundary: one block
    assert block_edges(7, 1) == [0, 7]
    for bad in ({"pieces": 0}, {"align": 0}, {"n": 0}):
        kw = {"n": 100, "pieces": 2, "align": 1, **bad}
        with pytest.raises(ValueError, match=next(iter(bad))):
            block_edges(**kw)


def _triad_run(threads, chunks, edges_of):
    """Three lock-in gyros + FIR strippers streamed through run_streams; per-gyro outputs."""
    from concurrent.futures import ThreadPoolExecutor

    fds = (380.0, 440.0, 520.0)
    params = [
        quiet(
            natural_frequency_hz=f,
            dither_noise_fraction=0.02,
            arw_deg_per_sqrt_h=0.003,
            lock_in_deg_per_s=0.05,
            misalignment_o_rad=1e-4,
        )
        for f in fds
    ]
    gyros = [RlgPhysics(p, g) for p, g in zip(params, np.random.default_rng(77).spawn(3), strict=True)]
    strips = [make_stripper("fir", p) for p in params]
    out = [[] for _ in fds]
    calls = [[] for _ in fds]

    def job(k, om, od, dth):
        def run(i0, i1):
            calls[k].append((i0, i1))
            c = gyros[k].process(om[i0 : i1 + 1], od[i0 : i1 + 1], dth[i0:i1])
            return c.pulses, strips[k].process(c).dtheta_rad

        return run

    with ThreadPoolExecutor(max_workers=threads) as pool:
        i = 0
        for n in chunks:
            _, om, od, dth = sine_motion(n, 0.4, 17.0, t0=i * 1e-4)
            res = run_streams(pool, threads, [job(k, om, od, dth) for k in range(3)], edges_of(n))
            for k in range(3):
                out[k].extend(res[k])
            i += n
    return ([np.concatenate([q[0] for q in o]) for o in out], [np.concatenate([q[1] for q in o]) for o in out], calls)


def test_run_streams_bit_identical_for_any_thread_count_and_in_time_order():
    chunks = (4000, 3000)
    pulses1, strip1, calls1 = _triad_run(1, chunks, lambda n: block_edges(n, 3, 50))
    for threads in (2, 3):
        pulses, strip, calls = _triad_run(threads, chunks, lambda n: block_edges(n, 3, 50))
        for k in range(3):
            assert np.array_equal(pulses[k], pulses1[k]) and np.array_equal(strip[k], strip1[k])
            assert calls[k] == calls1[k]  # each gyro's blocks in time order
    assert calls1[0] == [(0, 1350), (1350, 2650), (2650, 4000), (0, 1000), (1000, 2000), (2000, 3000)]
    # the pulse counts are chunking-invariant: the same as one whole chunk per gyro
    pulses_whole, _, _ = _triad_run(1, chunks, lambda n: [0, n])
    for k in range(3):
        assert np.array_equal(pulses_whole[k], pulses1[k])


def test_run_streams_reraises_a_job_error():
    from concurrent.futures import ThreadPoolExecutor

    def bad(i0, i1):
        if i0 > 0:
            raise RuntimeError("block failed")
        return i1

    with ThreadPoolExecutor(max_workers=2) as pool:
        with pytest.raises(RuntimeError, match="block failed"):
            run_streams(pool, 2, [bad, bad, bad], [0, 5, 10])


def test_physics_triad_threads_do_not_change_the_output():
    """SensorTriad physics mode (navigation-grade preset, lock-in on) through run_streams:
    bit-identical for 1, 2 and 3 threads, chunk after chunk."""
    from ins_sim.core.motion import MotionChunk
    from ins_sim.sensors.config import load_sensor_config
    from ins_sim.sensors.triad import SensorTriad

    cfg = load_sensor_config("navigation-grade", overrides={"triad.mode": "physics", "triad.stripping": "fir"})
    assert cfg.gyros[0].lock_in_deg_per_s > 0.0

    def chunk(i0, n, h=1e-4):
        t = (i0 + np.arange(n + 1)) * h
        amp, w = np.array([0.3, 0.2, 0.25]), 2 * np.pi * np.array([7.0, 11.0, 13.0])
        arg = w * t[:, None]
        z = np.zeros((n + 1, 3))
        return MotionChunk(
            t=t,
            pos=z,
            v_n=z,
            C_nb=np.broadcast_to(np.eye(3), (n + 1, 3, 3)).copy(),
            omega_ib_b=amp * np.sin(arg),
            omega_dot_ib_b=amp * w * np.cos(arg),
            omega_ddot_ib_b=-amp * w**2 * np.sin(arg),
            omega_dddot_ib_b=-amp * w**3 * np.cos(arg),
            f_b=z + [0.0, 0.0, -9.8],
            dtheta_b=(amp / w) * (np.cos(arg[:-1]) - np.cos(arg[1:])),
            dv_b=np.zeros((n, 3)) + [0.0, 0.0, -9.8 * h],
        )

    outs = []
    for threads in (1, 2, 3):
        tri = SensorTriad(cfg, np.random.default_rng(123), threads=threads)
        outs.append(np.concatenate([tri.process(chunk(i0, 3000)).dtheta_b for i0 in (0, 3000)]))
    assert np.array_equal(outs[0], outs[1]) and np.array_equal(outs[0], outs[2])
    assert np.ptp(outs[0]) > 0.0
