"""Dither stripping (ins_sim.sensors.stripping): dither removal, delay, streaming."""
import numpy as np
import pytest

from ins_sim.sensors.rlg_physics import RlgCounts, RlgPhysics, RlgPhysicsParams
from ins_sim.sensors.stripping import STRIPPERS, FirStripper, make_stripper

EARTH = 7.292115e-5
METHODS = sorted(STRIPPERS)


def _static(p, n, seed=0):
    w = np.zeros((n + 1, 3))
    w[:, 0] = EARTH
    return RlgPhysics(p, np.random.default_rng(seed)).process(w, np.zeros((n + 1, 3)), w[1:] * p.dt_s)


def _slice_counts(c, i, j):
    """Counts of intervals i..j-1 (grid points i..j) as a chunk."""
    return RlgCounts(pulses=c.pulses[i:j], pickoff_rad=c.pickoff_rad[i:j + 1],
                     flexure_dynamic_rad=c.flexure_dynamic_rad[i:j + 1], bending_o_rad=c.bending_o_rad[i:j + 1],
                     bending_s_rad=c.bending_s_rad[i:j + 1], sagnac_rad=c.sagnac_rad[i:j],
                     tilt_rad=c.tilt_rad[i:j], lock_in_rad=c.lock_in_rad[i:j], start_index=c.start_index + i)


@pytest.mark.parametrize("fd", [380.0, 440.0, 520.0])
@pytest.mark.parametrize("method", METHODS)
def test_static_run_dither_removed_below_one_quantum(method, fd):
    """Earth rate only, 250" dither (~100 pulses peak): residual RMS < 1 pulse after start-up."""
    p = RlgPhysicsParams(natural_frequency_hz=fd, dither_noise_fraction=0.02)
    c = _static(p, 40_000)
    s = make_stripper(method, p)
    out = s.process(c)
    sf = p.scale_factor_rad_per_pulse
    assert len(out.dtheta_rad) == 40_000 // 50
    assert np.array_equal(out.epoch_index, np.arange(1, 801) * 50)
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
    """5 Hz, 2 rad/s case rate: the output is the true increment shifted by delay_s."""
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
    sel = te >= 0.1   # whole cycles from 0.1 s to 3 s
    basis = np.column_stack([np.cos(w * te[sel]), np.sin(w * te[sel])])
    zo = np.linalg.lstsq(basis, out.dtheta_rad[sel], rcond=None)[0]
    zt = np.linalg.lstsq(basis, truth[sel], rcond=None)[0]
    ratio = complex(zo[0], -zo[1]) / complex(zt[0], -zt[1])
    measured = -np.angle(ratio) / w
    # quantization (0.4 pulse RMS on 1700-pulse increments, 580 samples) gives ~0.5 us of scatter
    assert abs(measured - s.delay_s) < 5e-6
    assert abs(abs(ratio) - 1.0) < 0.01


def test_documented_delays_and_attenuation():
    p = RlgPhysicsParams(natural_frequency_hz=400.0)
    assert make_stripper("whole_period", p).delay_s == pytest.approx(1.25e-3)
    assert make_stripper("pickoff_subtraction", p).delay_s == 0.0
    fir = make_stripper("fir", p)
    assert fir.delay_s == pytest.approx(2.5e-3)
    assert fir.dither_attenuation < 1e-3          # < 0.1 pulse left on a 100-pulse dither
    # linear phase: symmetric taps, unit DC gain; independent evaluation of |H(f_d)|
    assert np.allclose(fir.taps, fir.taps[::-1]) and fir.taps.sum() == pytest.approx(1.0)
    k = np.arange(len(fir.taps))
    hd = abs(np.sum(fir.taps * np.exp(-2j * np.pi * 400.0 * p.dt_s * k)))
    assert hd == pytest.approx(fir.dither_attenuation, rel=1e-6)
    sub = make_stripper("pickoff_subtraction", RlgPhysicsParams(scale_factor_error_ppm=5.0))
    assert sub.dither_attenuation == pytest.approx(5e-6, rel=1e-4)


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
    np.testing.assert_allclose(np.concatenate([q.dtheta_rad for q in parts]), one.dtheta_rad,
                               rtol=0, atol=1e-9 * p.scale_factor_rad_per_pulse)


def test_bad_configuration_errors():
    p = RlgPhysicsParams()
    with pytest.raises(ValueError, match="unknown; choose one of"):
        make_stripper("notch", p)
    with pytest.raises(ValueError, match="must divide counter_rate_hz"):
        make_stripper("fir", p, output_rate_hz=300.0)
    with pytest.raises(ValueError, match="dither_amplitude_arcsec > 0"):
        make_stripper("whole_period", RlgPhysicsParams(dither_amplitude_arcsec=0.0))
    with pytest.raises(ValueError, match="reaches only"):
        FirStripper(p, taps=11)
    with pytest.raises(ValueError, match="odd integer"):
        FirStripper(p, taps=50)
    s = make_stripper("fir", p)
    c = _static(p, 100)
    s.process(c)
    with pytest.raises(ValueError, match="expected 100"):
        s.process(c)
