"""``ins-sim map`` (ins_sim.app.error_map): the raw-minus-true-K coning drift against the closed
form (docs/physics.md §4.2), the bounded single-axis error, and bad grids refused before any work."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ins_sim.app import error_map as EM
from ins_sim.app.cli import main
from ins_sim.sensors.config import load_sensor_config
from ins_sim.sensors.triad import SensorTriad


def _cfg(rate_hz: float = 1000.0):
    return load_sensor_config("navigation-grade", {"triad.nav_rate_hz": rate_hz, "triad.mode": "model"})


@pytest.mark.parametrize("f_hz", [20.0, 50.0, 100.0])
def test_coning_drift_matches_closed_form(f_hz):
    """Small coning (half-angle 0.01-0.7 deg) of a realistic unit: the drift the true K removes
    is ``(s_y + s_z) theta^2 W / 2`` with ``s = -K1 W^2`` within 5% (the closed form neglects the
    K2/K3 cross terms and the discrete coning algorithm's own error, both below 1% here)."""
    A = 200.0
    grid = EM.MapGrid("coning", (f_hz,), (A,), duration_s=10.0)
    cfg = _cfg()
    p = EM.run_point(grid, cfg, f_hz, A, None, seed=0)
    arrays = EM.map_arrays(grid, [p])
    measured = arrays["drift_raw_minus_true_K_rad_per_s"][0, 0]
    K1 = SensorTriad(cfg, np.random.default_rng(0)).K_true[:, 0]
    theta = A / (2.0 * math.pi * f_hz) ** 2
    expected = abs(EM.coning_drift_closed_form(K1, f_hz, theta))
    assert expected > 1e-9, "the point must carry a drift the test can resolve"
    assert measured == pytest.approx(expected, rel=0.05)


def test_single_axis_error_is_bounded_coning_is_not():
    """At the same amplitude the single-axis dynamic error is an oscillating scale-factor error
    (no drift: raw and true-K attitude drifts agree within the noise), while coning rectifies it
    into a drift the true K removes (docs/physics.md §4.2)."""
    f_hz, A = 20.0, 200.0
    cfg = _cfg()
    drift = {}
    for kind in ("single_axis", "coning"):
        grid = EM.MapGrid(kind, (f_hz,), (A,), duration_s=10.0)
        drift[kind] = EM.map_arrays(grid, [EM.run_point(grid, cfg, f_hz, A, None, seed=0)])[
            "drift_raw_minus_true_K_rad_per_s"
        ][0, 0]
    assert drift["coning"] > 50.0 * drift["single_axis"]


def test_lab_K_variant_uses_the_given_coefficients():
    """With a calibration's K equal to the truth the lab-K variant reproduces the true-K errors;
    with K = 0 it reproduces raw."""
    f_hz, A = 50.0, 200.0
    grid = EM.MapGrid("coning", (f_hz,), (A,), duration_s=2.0)
    cfg = _cfg()
    K_true = SensorTriad(cfg, np.random.default_rng(0)).K_true
    same = EM.run_point(grid, cfg, f_hz, A, K_true, seed=1)
    assert same.errors["lab_K"] == pytest.approx(same.errors["true_K"], rel=1e-9)
    zero = EM.run_point(grid, cfg, f_hz, A, np.zeros_like(K_true), seed=1)
    assert zero.errors["lab_K"] == pytest.approx(zero.errors["raw"], rel=1e-9)


@pytest.mark.parametrize(
    "grid, message",
    [
        ({"kind": "coning", "frequencies_hz": (), "amplitudes_rad_per_s2": (10.0,)}, "no points"),
        ({"kind": "coning", "frequencies_hz": (600.0,), "amplitudes_rad_per_s2": (10.0,)}, "Nyquist"),
        ({"kind": "twist", "frequencies_hz": (10.0,), "amplitudes_rad_per_s2": (10.0,)}, "allowed kinds"),
        ({"kind": "single_axis", "frequencies_hz": (10.0,), "amplitudes_rad_per_s2": (-1.0,)}, "> 0"),
        ({"kind": "coning", "frequencies_hz": (1.0,), "amplitudes_rad_per_s2": (100.0,)}, "at most 10 deg"),
    ],
)
def test_bad_grid_is_refused(grid, message):
    with pytest.raises(EM.MapError, match=message):
        EM.MapGrid(**grid)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--f-min-hz", "5", "--f-max-hz", "800"], "Nyquist"),
        (["--unit", "/nonexistent/unit.toml"], "no such file"),
        (["--kind", "coning", "--a-max", "1000"], "at most 10 deg"),
    ],
)
def test_map_cli_bad_input_exits_2_before_work(argv, message, capsys, tmp_path):
    """Bad map requests exit 2 with the offending value named, and write nothing."""
    out = tmp_path / "out"
    assert main(["map", "--no-lab", "--quiet", "--out", str(out), *argv]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())


def test_map_cli_zero_frequencies_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["map", "--n-frequencies", "0"])
    assert exc.value.code == 2
    assert "--n-frequencies" in capsys.readouterr().err
