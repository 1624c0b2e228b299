"""Vibration sweep: physics mode vs the analytic model against closed forms.

Runs the measurement of ``benchmarks/vibration_sweep.py`` at a few frequencies for gyro x
(f_n = 380 Hz, Q = 150, vibration about its input axis at 100 rad/s^2) and checks

- the physics flexure error follows the exact second-order transmissibility
  ``r^2/(1 - r^2 + 2j xi r)`` (times the first-order-hold factor ``sinc^2(f h)`` of the counter-grid
  solution) and hence the ``(f/f_n)^2`` law at low frequency;
- the analytic model gives ``r^2 cos(theta_o) cos(theta_s)`` with the misalignment taken from the
  config in arcsec (independent of ``K_full``);
- physics and analytic agree within 5% just below the closed-form departure frequency
  (``|R - 1| = 5%`` with ``R = 1/(1 - r^2 + 2j xi r)``) and part just above it, with the measured ratio
  equal to the closed-form one;
- the triad's stripped output minus the ideal increment carries the same dynamic error.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "vibration_sweep.py"
_spec = importlib.util.spec_from_file_location("vibration_sweep", _PATH)
vs = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("vibration_sweep", vs)  # dataclasses look their module up
_spec.loader.exec_module(vs)

ARCSEC = math.pi / 648000.0


@pytest.fixture(scope="module")
def cfg():
    return vs.sweep_config()


@pytest.fixture(scope="module")
def gyro_x(cfg):
    g = cfg.gyros[0]
    return g.natural_frequency_hz, 0.5 / g.q_factor, 1.0 / cfg.counter_rate_hz


@pytest.fixture(scope="module")
def departure(gyro_x):
    f_n, zeta, h = gyro_x
    return vs.predicted_departure_hz(f_n, zeta, h_s=h)


@pytest.fixture(scope="module")
def runs(cfg, departure):
    freqs = (10.0, 20.0, 0.95 * departure, 1.05 * departure)
    return {f: vs.run_point(cfg, "x", f) for f in freqs}


def test_config_is_ideal_apart_from_the_dynamic_error(cfg):
    assert cfg.mode == "physics"
    for g in cfg.gyros:
        assert g.arw_deg_per_sqrt_h == 0.0 and g.lock_in_deg_per_s == 0.0
        assert g.scale_factor_error_ppm == 0.0 and g.bias_repeatability_deg_per_h == 0.0
        assert g.dither_noise_fraction == 0.0 and g.dynamic_error_model == "rigid"


def test_phasor_fits_recover_synthetic_tones():
    rng = np.random.default_rng(3)
    t = np.arange(4001) * 1e-4 + 0.37
    z = complex(rng.normal(), rng.normal())
    f = 37.3
    y = np.real(z * np.exp(2j * np.pi * f * t)) + 0.4
    assert abs(vs.fit_phasor(t, y, f) - z) < 1e-12
    assert abs(vs.fit_increment_phasor(t, np.diff(y) + 1e-3, f) - z) < 1e-10


def test_departure_closed_form(gyro_x):
    f_n, zeta, _h = gyro_x
    # |R - 1| = tol with x = r^2: x^2 + 4 zeta^2 x = tol^2 ((1 - x)^2 + 4 zeta^2 x), a quadratic
    tol = vs.AGREE_TOL
    a, b, c = 1.0 - tol**2, 4 * zeta**2 * (1.0 - tol**2) + 2 * tol**2, -(tol**2)
    x = (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)
    assert vs.predicted_departure_hz(f_n, zeta) / f_n == pytest.approx(math.sqrt(x), rel=1e-9)
    # small-damping limit r^2 = tol/(1 + tol)
    assert vs.predicted_departure_hz(f_n, 1e-9) / f_n == pytest.approx(math.sqrt(tol / (1 + tol)), rel=1e-9)


@pytest.mark.parametrize("f_hz", [10.0, 20.0])
def test_physics_follows_the_f_over_fn_squared_law(runs, gyro_x, f_hz):
    f_n, zeta, h = gyro_x
    g = runs[f_hz]["physics"][0]
    r = f_hz / f_n
    # the exact transmissibility, discretised by the first-order hold of the counter grid
    expected = r**2 / (1.0 - r**2 + 2j * zeta * r) * np.sinc(f_hz * h) ** 2
    assert abs(g / expected - 1.0) < 1e-6
    # and the (f/f_n)^2 law itself, to its first correction r^2
    assert abs(abs(g) / r**2 - 1.0) < 1.5 * r**2
    assert abs(abs(g) / r**2 - 1.0) > 0.5 * r**2
    # the block lags: arg G = -atan(2 xi r / (1 - r^2))
    assert np.angle(g) == pytest.approx(-math.atan2(2 * zeta * r, 1 - r**2), rel=1e-3)


def test_analytic_model_is_the_quasi_static_law(runs, cfg, gyro_x):
    f_n = gyro_x[0]
    th_o, th_s = (a * ARCSEC for a in cfg.gyros[0].dither_axis_misalignment_arcsec)
    for f, run in runs.items():
        expected = (f / f_n) ** 2 * math.cos(th_o) * math.cos(th_s)
        assert abs(run["analytic"][0] / expected - 1.0) < 1e-7


def test_agree_below_and_part_above_the_predicted_departure(runs, gyro_x, departure):
    f_n, zeta, h = gyro_x
    for f, run in runs.items():
        ratio = run["physics"][0] / run["analytic"][0]
        assert abs(ratio / vs.closed_form_ratio(f, f_n, zeta, h) - 1.0) < 1e-6
    low = [f for f in runs if f < departure]
    high = [f for f in runs if f > departure]
    for f in low:
        assert abs(runs[f]["physics"][0] / runs[f]["analytic"][0] - 1.0) <= vs.AGREE_TOL
    for f in high:
        assert abs(runs[f]["physics"][0] / runs[f]["analytic"][0] - 1.0) > vs.AGREE_TOL
    # the departure lies near 0.22 f_n (quasi-static expansion's first neglected term r^2)
    assert 0.2 < departure / f_n < 0.24


def test_end_to_end_output_carries_the_physics_dynamic_error(runs):
    # stripped output (pickoff subtraction, 200 Hz, 0.01 arcsec quanta) minus the ideal increment
    for f in (10.0, 20.0):
        run = runs[f]
        assert abs(run["end_to_end"][0] / run["physics"][0] - 1.0) < 2e-3
