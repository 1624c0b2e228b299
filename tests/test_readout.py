"""The readout chain in the estimators (compensation.readout): the stripping's response in
closed form against the strippers' own output, and K from the physics-level gyros with and
without the chain."""

import dataclasses

import numpy as np
import pytest

from compensation.readout import IDEAL, ReadoutModel, _whole_period_gain
from ins_sim.app.estimation import estimator_priors
from ins_sim.app.runner import run_scenario
from ins_sim.app.scenario import load_scenario
from ins_sim.core.units import ARCSEC
from ins_sim.sensors.config import load_sensor_config
from ins_sim.sensors.rlg_physics import RlgCounts
from ins_sim.sensors.stripping import make_stripper
from ins_sim.sensors.triad import physics_params

RATE_HZ = 1000.0


def _config(method: str):
    return load_sensor_config(
        "navigation-grade", {"triad.mode": "physics", "triad.stripping": method, "triad.nav_rate_hz": RATE_HZ}
    )


def _stripper_gain(method: str, f_hz: float) -> float:
    """Gain of the stripper's own code on a tone of ``f_hz`` riding on the undisturbed dither
    (fine pulses: the response, not the quantization), fitted against the exact increments."""
    cfg = _config(method)
    params = physics_params(cfg.gyros[0], cfg.counter_rate_hz, 0.0).model_copy(
        update={"scale_factor_arcsec_per_pulse": 0.01}
    )
    fs, fd = params.counter_rate_hz, params.natural_frequency_hz
    n = int(2.0 * fs)
    t = np.arange(n + 1) / fs
    dither = params.dither_amplitude_arcsec * ARCSEC * np.sin(2.0 * np.pi * fd * t)
    amp = 1e-4
    tone = amp * np.sin(2.0 * np.pi * f_hz * t)
    pulses = np.diff(np.floor((dither + tone) / (0.01 * ARCSEC))).astype(np.int64)
    zero = np.zeros(n + 1)
    counts = RlgCounts(pulses, dither, zero, zero, zero, np.zeros(n), np.zeros(n), np.zeros(n), 0)
    out = make_stripper(method, params, RATE_HZ).process(counts)
    te = out.epoch_index / fs
    cols = [amp * (fn(2 * np.pi * f_hz * te) - fn(2 * np.pi * f_hz * (te - 1 / RATE_HZ))) for fn in (np.sin, np.cos)]
    sl = slice(8, len(te) - 8)
    return float(np.linalg.lstsq(np.array(cols).T[sl], out.dtheta_rad[sl], rcond=None)[0][0])


@pytest.mark.parametrize("f_hz", [40.3, 101.7, 154.7])
def test_fir_response_from_its_taps_matches_the_stripper(f_hz):
    """``H(f) = sum_k h_k cos(2 pi f k / f_c)`` of the FIR's taps against the FIR stripper run
    on counts: within 2e-3 (0.73 at 155 Hz for the 380 Hz gyro)."""
    readout = ReadoutModel.from_sensor_config(_config("fir"))
    H = readout.stripping_gain(np.array([f_hz]))[0, 0]
    assert _stripper_gain("fir", f_hz) == pytest.approx(H, abs=2e-3)
    if f_hz > 150.0:
        assert H < 0.8  # far from transparent: a readout-free estimator sees 27% less motion


@pytest.mark.parametrize("f_hz", [40.3, 154.7])
def test_whole_period_closed_form_matches_the_stripper(f_hz):
    """The cubic interpolation's mean response, a quadrature over the epochs' offset between
    crossings, against the whole-period stripper run on counts: within 3e-3."""
    cfg = _config("whole_period")
    fd = cfg.gyros[0].natural_frequency_hz
    H = _whole_period_gain(np.array([f_hz / (2.0 * fd)]))[0]
    assert _stripper_gain("whole_period", f_hz) == pytest.approx(H, abs=3e-3)


def test_model_mode_and_pickoff_readouts_are_transparent():
    assert ReadoutModel.from_sensor_config(load_sensor_config("navigation-grade", {})) is IDEAL
    pick = ReadoutModel.from_sensor_config(_config("pickoff_subtraction"))
    assert np.array_equal(pick.stripping_gain(np.array([10.0, 150.0])), np.ones((2, 3)))
    assert pick.equaliser_taps(1.0 / RATE_HZ) is None


def _lab_k1x(readout_free: bool) -> tuple[float, float]:
    """Relative error and z-score of gyro x's K1 from the EKF, physics gyros with FIR stripping,
    the quick lab calibration (x vibrated alone)."""
    sc = load_scenario("lab-calibration", quick=True).with_sensor_mode("physics")
    sc = dataclasses.replace(sc, estimators=("ekf",))
    priors = estimator_priors(sc)
    if readout_free:
        priors = dataclasses.replace(priors, readout=IDEAL)
    m = run_scenario(sc, priors=priors).summary["metrics"]["estimators"]["ekf"]
    return m["K_relative_error"][0][0], m["K_error_over_sigma"][0][0]


def test_physics_gyro_k1_with_the_readout_chain_and_without():
    """With the chain the EKF's K1x is within 2% and 3 sigma of the flexure's; without it (the
    estimator's model alone) the FIR's gain loss puts it more than 10% off."""
    err, z = _lab_k1x(readout_free=False)
    assert abs(err) < 0.02 and abs(z) < 3.0, (err, z)
    err_free, _ = _lab_k1x(readout_free=True)
    assert abs(err_free) > 0.10, err_free


def test_an_idle_gyros_coefficients_are_not_applied():
    """The quick lab calibration vibrates x alone: the regressors of y and z are their own
    readout noise (``regressor_snr`` below 0), x's stands hundreds of times above it; an
    estimate of y or z, however many sigmas from zero, is then not applied (its K is biased by
    that noise: errors in variables), x's is."""
    from compensation.readout import regressor_snr
    from ins_sim.app import simulation
    from ins_sim.app.runner import determined_K

    sc = load_scenario("lab-calibration", quick=True)
    traj = simulation.trajectory_of(sc)
    imu, _ = simulation.simulate(sc, False, traj)
    cal, _ = simulation.calibration_window(sc, imu)
    pr = estimator_priors(sc)
    snr = regressor_snr(cal.dtheta_b, cal.dt, pr.readout, pr.gyro_quantum_rad, pr.arw_rad_per_sqrt_s)
    assert snr[0] > 100.0 and snr[1] < 1.0 and snr[2] < 1.0, snr
    K_hat = np.array([[-1.75e-7, 0.0, 0.0], [-1.3e-7, 0.0, 0.0], [-1.29e-6, 0.0, 0.0]])
    K_sigma = np.full((3, 3), 1e-9)
    K = determined_K(K_hat, K_sigma, snr)
    assert K[0, 0] == K_hat[0, 0] and not K[1:].any()
    assert determined_K(K_hat, K_sigma)[2, 0] == K_hat[2, 0]  # without the regressor test it would be


def test_band_excess_is_the_share_of_angular_acceleration_power_beyond_the_band():
    """Two tones about x, one inside the model-mode band (0.22 of the rate) and one beyond, of
    angular-acceleration amplitudes a1 and a2: the excess is a2^2 / (a1^2 + a2^2) (exact
    increments of sin tones, whole periods); a motion below 1 rad/s^2 is not scored."""
    rate, n = 1000.0, 10_000
    t = np.arange(n + 1) / rate
    (f1, a1), (f2, a2) = (50.0, 30.0), (400.0, 20.0)  # Hz, rad/s^2
    angle = sum(a / (2 * np.pi * f) ** 2 * np.sin(2 * np.pi * f * t) for f, a in ((f1, a1), (f2, a2)))
    dtheta = np.zeros((n, 3))
    dtheta[:, 0] = np.diff(angle)
    ex = IDEAL.band_excess(dtheta, 1.0 / rate)
    assert ex[0] == pytest.approx(a2**2 / (a1**2 + a2**2), rel=0.02)
    assert ex[1] == ex[2] == 0.0
    assert IDEAL.band_excess(dtheta * 1e-3, 1.0 / rate)[0] == 0.0  # 0.036 rad/s^2 RMS: not scored
