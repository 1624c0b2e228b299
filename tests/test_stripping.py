"""Dither stripping (ins_sim.sensors.stripping): dither removal, alignment (no delay), pass-band
flatness against the flexure's dynamic error, latency, streaming."""

import numpy as np
import pytest

from ins_sim.sensors.rlg_physics import RlgCounts, RlgPhysics, RlgPhysicsParams
from ins_sim.sensors.stripping import STRIPPERS, FirDesign, FirStripper, make_stripper

EARTH = 7.292115e-5
METHODS = sorted(STRIPPERS)


def _static(p, n, seed=0):
    w = np.zeros((n + 1, 3))
    w[:, 0] = EARTH
    return RlgPhysics(p, np.random.default_rng(seed)).process(w, np.zeros((n + 1, 3)), w[1:] * p.dt_s)


def _slice_counts(c, i, j):
    """Counts of intervals i..j-1 (grid points i..j) as a chunk."""
    return RlgCounts(
        pulses=c.pulses[i:j],
        pickoff_rad=c.pickoff_rad[i : j + 1],
        flexure_dynamic_rad=c.flexure_dynamic_rad[i : j + 1],
        bending_o_rad=c.bending_o_rad[i : j + 1],
        bending_s_rad=c.bending_s_rad[i : j + 1],
        sagnac_rad=c.sagnac_rad[i:j],
        tilt_rad=c.tilt_rad[i:j],
        lock_in_rad=c.lock_in_rad[i:j],
        start_index=c.start_index + i,
    )


@pytest.mark.parametrize("fd", [380.0, 440.0, 520.0])
@pytest.mark.parametrize("method", METHODS)
def test_static_run_dither_removed_below_one_quantum(method, fd):
    """Earth rate only, 250" dither (~100 pulses peak): residual RMS < 1 pulse after start-up."""
    p = RlgPhysicsParams(natural_frequency_hz=fd, dither_noise_fraction=0.02)
    c = _static(p, 40_000)
    s = make_stripper(method, p)
    out = s.process(c)
    sf = p.scale_factor_rad_per_pulse
    n_out = len(out.dtheta_rad)
    # every epoch released whose latency has passed (consecutive, from the first interval)
    assert 800 - int(np.ceil(s.latency_s / 0.005)) <= n_out <= 800
    assert np.array_equal(out.epoch_index, np.arange(1, n_out + 1) * 50)
    resid = (out.dtheta_rad - EARTH * 0.005) / sf
    start = 1 + int(np.ceil(len(getattr(s, "taps", [])) / 50))
    rms = np.sqrt(np.mean(resid[start:] ** 2))
    assert rms < 1.0
    # and the dither really was there: the raw counts over one output interval swing by tens of pulses
    raw = np.add.reduceat(c.pulses, np.arange(0, 40_000, 10))
    assert np.std(raw) > 10.0


@pytest.mark.parametrize("fd", [380.0, 520.0])
@pytest.mark.parametrize("method", METHODS)
def test_measured_delay_matches_documented(method, fd):
    """5 Hz, 2 rad/s case rate: the output is the true increment shifted by delay_s (0: aligned;
    a causal 51-tap FIR measures 2.5 ms)."""
    p = RlgPhysicsParams(natural_frequency_hz=fd)
    h = p.dt_s
    n = 30_000
    f, amp = 5.0, 2.0
    w = 2 * np.pi * f
    t = np.arange(n + 1) * h
    om = np.zeros((n + 1, 3))
    od = np.zeros((n + 1, 3))
    dth = np.zeros((n, 3))
    om[:, 0] = amp * np.sin(w * t)
    od[:, 0] = amp * w * np.cos(w * t)
    dth[:, 0] = amp / w * (np.cos(w * t[:-1]) - np.cos(w * t[1:]))
    c = RlgPhysics(p, np.random.default_rng(1)).process(om, od, dth)
    s = make_stripper(method, p)
    out = s.process(c)
    te = out.epoch_index * h
    truth = amp / w * (np.cos(w * (te - 0.005)) - np.cos(w * te))
    sel = te >= 0.1  # whole cycles from 0.1 s to 3 s
    basis = np.column_stack([np.cos(w * te[sel]), np.sin(w * te[sel])])
    zo = np.linalg.lstsq(basis, out.dtheta_rad[sel], rcond=None)[0]
    zt = np.linalg.lstsq(basis, truth[sel], rcond=None)[0]
    ratio = complex(zo[0], -zo[1]) / complex(zt[0], -zt[1])
    measured = -np.angle(ratio) / w
    # quantization (0.4 pulse RMS on 1700-pulse increments, 580 samples) gives ~0.5 us of scatter
    assert abs(measured - s.delay_s) < 5e-6
    assert abs(abs(ratio) - 1.0) < 0.01


def test_documented_delays_latencies_and_attenuation():
    p = RlgPhysicsParams(natural_frequency_hz=400.0)
    for name in METHODS:
        assert make_stripper(name, p).delay_s == 0.0
    assert make_stripper("whole_period", p).latency_s == pytest.approx(2.5e-3 + p.dt_s)
    assert make_stripper("pickoff_subtraction", p).latency_s == 0.0
    fir = make_stripper("fir", p)
    assert fir.latency_s == pytest.approx(0.5 * (len(fir.taps) - 1) * p.dt_s)
    assert fir.dither_attenuation < 1e-5  # < 1e-3 pulse left on a 100-pulse dither
    # linear phase: symmetric taps, unit DC gain; independent evaluation of |H(f_d)|
    assert np.allclose(fir.taps, fir.taps[::-1]) and fir.taps.sum() == pytest.approx(1.0)
    k = np.arange(len(fir.taps))
    hd = abs(np.sum(fir.taps * np.exp(-2j * np.pi * 400.0 * p.dt_s * k)))
    assert hd == pytest.approx(fir.dither_attenuation, rel=1e-6, abs=1e-12)
    sub = make_stripper("pickoff_subtraction", RlgPhysicsParams(scale_factor_error_ppm=5.0))
    assert sub.dither_attenuation == pytest.approx(5e-6, rel=1e-4)


@pytest.mark.parametrize("fd", [380.0, 440.0, 520.0])
def test_fir_pass_band_is_flat_against_the_flexure_dynamic_error(fd):
    """A pass-band gain loss 1 - |H(f)| acts like a dynamic-error coefficient (1 - |H|)/(2 pi f)^2
    on top of the flexure's K1 = 1/omega_nat^2 (docs/physics.md §2.4–2.5). Independent evaluation of
    H(f) = sum h_k exp(-2 pi i f k h): below 1e-3 K1 up to 20 Hz and 1e-2 K1 at 50 Hz (a
    51-tap equiripple design: 4.2 K1, a 1.15% gain loss at 20 Hz); the even moments
    of the taps about their centre vanish to order 6 (maximally flat at DC); >= 100 dB over
    f_d +- 25 Hz."""
    p = RlgPhysicsParams(natural_frequency_hz=fd)
    fir = make_stripper("fir", p)
    c = np.arange(len(fir.taps)) - 0.5 * (len(fir.taps) - 1)

    def gain(f):
        return abs(np.sum(fir.taps * np.exp(-2j * np.pi * f * p.dt_s * c)))

    for f, bound in ((1.0, 1e-3), (5.0, 1e-3), (10.0, 1e-3), (20.0, 1e-3), (50.0, 1e-2)):
        k_eq = (1.0 - gain(f)) / (2 * np.pi * f) ** 2
        assert abs(k_eq) < bound * p.k1_s2, (f, k_eq / p.k1_s2)
        assert fir.k1_equivalent_s2(np.array([f]))[0] == pytest.approx(k_eq, rel=1e-6, abs=1e-14 / (2 * np.pi * f) ** 2)
    m = c / c[-1]
    for order in (2, 4, 6):
        assert abs(np.sum(fir.taps * m**order)) < 1e-12
    assert max(gain(f) for f in np.linspace(fd - 25.0, fd + 25.0, 101)) < 1e-5


@pytest.mark.parametrize("fd", [380.0, 520.0])
@pytest.mark.parametrize("method", METHODS)
def test_vibration_output_is_the_aligned_truth_plus_the_flexure(method, fd):
    """1 deg at 20 Hz about the input axis (2.2 rad/s peak; the sculling scenario's motion), no
    noise, no lock-in: the cumulative stripped output equals the exact case angle plus the true
    flexure angle over the same intervals (no delay) to within the quantization seen through the
    stripper: the count is ``floor`` of the angle, its remainder r in [0, 1) pulse, and a
    stripper that weights readings by w_i moves a difference of two outputs by at most
    ``sum |w_i|`` pulses (FIR: sum |taps|; cubic interpolation: sum |Lagrange weights| <= 1.25;
    pickoff: 1). From the first output on: the start-up values (pickoff-referenced, error in
    (-1, 0] pulse) lie inside the same range. For scale, the rejected alternatives: the FIR
    output left delayed by its 2.5 ms is off by 680 pulses, a 1.15% FIR gain loss at 20 Hz by
    31; whole-period counting left delayed by 250-345, with linear interpolation between
    crossings by 5-9."""
    p = RlgPhysicsParams(natural_frequency_hz=fd)
    h = p.dt_s
    n = 6000
    f, amp = 20.0, np.deg2rad(1.0)
    w = 2 * np.pi * f
    t = np.arange(n + 1) * h
    om = np.zeros((n + 1, 3))
    od = np.zeros((n + 1, 3))
    dth = np.zeros((n, 3))
    om[:, 0] = amp * w * np.cos(w * t)
    od[:, 0] = -amp * w * w * np.sin(w * t)
    dth[:, 0] = amp * (np.sin(w * t[1:]) - np.sin(w * t[:-1]))
    c = RlgPhysics(p, np.random.default_rng(2)).process(om, od, dth)
    s = make_stripper(method, p)
    out = s.process(c)
    e = out.epoch_index
    e = np.concatenate([[0], e])
    truth = amp * np.sin(w * e * h) + c.flexure_dynamic_rad[e]
    sf = p.scale_factor_rad_per_pulse
    err = np.cumsum(out.dtheta_rad) - (truth[1:] - truth[0])  # from the first output on
    weights = np.abs(s.taps).sum() if method == "fir" else 1.25 if method == "whole_period" else 1.0
    assert len(err) > 100
    assert np.abs(err).max() / sf < weights, (np.abs(err).max() / sf, weights)


@pytest.mark.parametrize("method", METHODS)
def test_chunked_equals_one_shot(method):
    p = RlgPhysicsParams(natural_frequency_hz=437.3, dither_noise_fraction=0.02, arw_deg_per_sqrt_h=0.01)
    c = _static(p, 9_000, seed=4)
    one = make_stripper(method, p).process(c)
    s = make_stripper(method, p)
    parts, i = [], 0
    for size in (7, 43, 1, 1999, 6950):
        parts.append(s.process(_slice_counts(c, i, i + size)))
        i += size
    assert np.array_equal(one.epoch_index, np.concatenate([q.epoch_index for q in parts]))
    np.testing.assert_allclose(
        np.concatenate([q.dtheta_rad for q in parts]), one.dtheta_rad, rtol=0, atol=1e-9 * p.scale_factor_rad_per_pulse
    )


def test_bad_configuration_errors():
    p = RlgPhysicsParams()
    with pytest.raises(ValueError, match="unknown; choose one of"):
        make_stripper("notch", p)
    with pytest.raises(ValueError, match="must divide counter_rate_hz"):
        make_stripper("fir", p, output_rate_hz=300.0)
    with pytest.raises(ValueError, match="dither_amplitude_arcsec > 0"):
        make_stripper("whole_period", RlgPhysicsParams(dither_amplitude_arcsec=0.0))
    with pytest.raises(ValueError, match="too short for the 13 design constraints"):
        FirStripper(p, design=FirDesign(taps=11))
    with pytest.raises(ValueError, match="reaches only"):
        FirStripper(p, design=FirDesign(taps=27))
    with pytest.raises(ValueError, match="odd integer"):
        FirStripper(p, design=FirDesign(taps=50))
    s = make_stripper("fir", p)
    c = _static(p, 100)
    s.process(c)
    with pytest.raises(ValueError, match="expected 100"):
        s.process(c)


def test_fir_length_follows_the_counter_rate_and_never_amplifies():
    """The default FIR spans 20 ms at any counter rate (201 taps at 10 kHz, 401 at 20 kHz) and its
    gain stays <= 1.05 at every frequency; 201 taps at 20 kHz with a 560 Hz dither would reach
    169 near 1 kHz (amplifying out-of-band vibration) and is refused."""
    from scipy import signal

    for fs in (10_000.0, 20_000.0):
        p = RlgPhysicsParams(natural_frequency_hz=560.0, counter_rate_hz=fs)
        s = FirStripper(p, 1000.0)
        assert len(s.taps) == round(0.02 * fs) + 1
        assert np.abs(signal.freqz(s.taps, worN=8192, fs=fs)[1]).max() <= 1.05
    with pytest.raises(ValueError, match="amplify out-of-band motion"):
        FirStripper(RlgPhysicsParams(natural_frequency_hz=560.0, counter_rate_hz=20_000.0), 1000.0, FirDesign(taps=201))
