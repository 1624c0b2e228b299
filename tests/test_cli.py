"""The command line end to end: quick bench, simulate -> navigate -> calibrate, listings, exit codes."""

import json
import math

import numpy as np
import pytest

from ins_sim.app.bench import QUICK
from ins_sim.app.cli import EXIT_BAD_INPUT, EXIT_OK, main
from ins_sim.app.scenario import load_scenario

from tiny_scenario import tiny_scenario

TINY = tiny_scenario("tiny-cli", 3, aiding=("gnss_velocity",))


def test_quick_bench_runs_end_to_end_and_prints_the_table(capsys):
    assert main(["bench", "--quick", "--json", "--quiet"]) == EXIT_OK
    out = json.loads(capsys.readouterr().out)
    runs = {r["scenario"]: r for r in out["runs"]}
    assert set(runs) == set(QUICK)
    for r in runs.values():
        assert r["status"] in ("ok", "partial")  # partial: an estimator failed, recorded with its message
        fi = r["metrics"]["free_inertial"]["errors"]
        assert {"raw", "true_K", "true_dyn"} <= set(fi)
        assert all(math.isfinite(v) for e in fi.values() for v in e.values())
        # K truth from the preset's physics (independent closed form): K1 = -cos(th_o) cos(th_s) / w_n^2
        f_n = (380.0, 440.0, 520.0)
        th = ((20.0, -15.0), (-10.0, 20.0), (15.0, 10.0))
        amp = r["config"]["amplification"]
        for j in range(3):
            k1 = -math.cos(th[j][0] / 206264.806) * math.cos(th[j][1] / 206264.806) / (2 * math.pi * f_n[j]) ** 2
            assert r["metrics"]["K_true"][j][0] == pytest.approx(amp * k1, rel=1e-12)
        assert set(r["wall_s"]) >= {"simulate", "aiding", "free_inertial"} and all(v > 0 for v in r["wall_s"].values())
    from ins_sim.app.report import format_table, table_rows

    text = format_table(table_rows(list(runs.values())))  # what the command prints without --json
    labels = [n.replace("-amplified", f" ×{load_scenario(n).amplified_factor:g}") for n in QUICK]
    assert "pos raw" in text and all(n in text for n in labels)
    assert max(len(line) for line in text.splitlines()) <= 120  # the console table fits 120 columns


def test_simulate_navigate_calibrate(tmp_path, capsys):
    sc = tmp_path / "tiny.toml"
    sc.write_text(TINY)
    f = tmp_path / "imu.npz"
    assert main(["simulate", str(sc), "--out", str(f), "--json", "--quiet"]) == EXIT_OK
    info = json.loads(capsys.readouterr().out)
    from ins_sim.app.simulation import MARGIN_INTERVALS

    n = 600 + MARGIN_INTERVALS  # 3 s at 200 Hz and the margin past the free-inertial window
    assert info["n_intervals"] == n and info["rate_hz"] == pytest.approx(200.0)
    with np.load(f) as z:
        assert z["dtheta_b"].shape == (n, 3)
    assert main(["navigate", str(f), "--start-s", "2.0", "--end-s", "3.0", "--json"]) == EXIT_OK
    nav = json.loads(capsys.readouterr().out)
    assert nav["start_s"] == 2.0 and nav["raw"]["duration_s"] == pytest.approx(1.0)
    assert {"raw", "true_K", "true_dyn"} <= set(nav)
    code = main(["calibrate", str(f), "--json"])
    cal = json.loads(capsys.readouterr().out)
    assert set(cal) == {"ekf"}
    assert code == EXIT_OK and cal["ekf"]["status"] == "ok", cal["ekf"]
    assert np.shape(cal["ekf"]["K_hat"]) == (3, 3) and cal["ekf"]["observability"]["regime"]


def test_error_free_navigation_check(capsys):
    assert main(["navigate", "--trajectory", "benign-manoeuvres", "--json", "--quiet"]) == EXIT_OK
    r = json.loads(capsys.readouterr().out)
    assert r["duration_s"] == 360.0 and r["position_m_max"] < 1e-3 and r["attitude_rad_max"] < 1e-5


def test_listings(capsys):
    assert main(["trajectories", "list", "--json"]) == EXIT_OK
    assert {"static", "missile", "lab-calibration"} <= {r["name"] for r in json.loads(capsys.readouterr().out)}
    assert main(["trajectories", "show", "coning"]) == EXIT_OK
    assert 'kind = "coning"' in capsys.readouterr().out
    assert main(["scenarios", "list", "--json"]) == EXIT_OK
    names = {r["name"] for r in json.loads(capsys.readouterr().out)}
    assert {"static", "static-amplified", "missile-amplified"} <= names


@pytest.mark.parametrize(
    "argv, message",
    [
        (["trajectories", "show", "no-such-thing"], "no trajectory named 'no-such-thing'"),
        (["bench", "no-such-scenario"], "no scenario named 'no-such-scenario'"),
        (["simulate", "nope.toml", "--out", "x.npz"], "scenario file 'nope.toml' not found"),
        (["navigate", "missing.npz"], "IMU data file 'missing.npz' not found"),
        (["montecarlo", "static", "--out", "x", "--scheduler", "localhost:1"], "expected an address such as tcp://"),
    ],
)
def test_bad_input_exits_2_with_a_message(argv, message, capsys):
    assert main(argv) == EXIT_BAD_INPUT
    assert message in capsys.readouterr().err


def test_bad_files_and_arguments_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[segment]]\nkind = "hold"\nduration_s = -1.0\n')
    assert main(["trajectories", "show", str(bad)]) == EXIT_BAD_INPUT
    assert "field 'duration_s' = -1.0" in capsys.readouterr().err
    sc = tmp_path / "sc.toml"
    sc.write_text(TINY.replace("duration_s = 2.0", "duration_s = 500.0"))
    assert main(["simulate", str(sc), "--out", str(tmp_path / "o.npz")]) == EXIT_BAD_INPUT
    assert "after the end of trajectory 'sculling-lever-arm'" in capsys.readouterr().err
    notimu = tmp_path / "n.npz"
    np.savez(notimu, a=np.zeros(3))
    assert main(["calibrate", str(notimu)]) == EXIT_BAD_INPUT
    assert "not an ins-sim IMU data file" in capsys.readouterr().err
    assert main(["report", str(tmp_path)]) == EXIT_BAD_INPUT
    assert "no run results" in capsys.readouterr().err
    for argv in (
        ["bench", "--jobs", "0"],
        ["montecarlo", "static", "--out", "x", "--runs", "-1"],
        ["navigate", "--trajectory", "coning", "--rate-hz", "nan"],
    ):
        with pytest.raises(SystemExit) as exc:  # argparse's own exit for malformed arguments
            main(argv)
        assert exc.value.code == EXIT_BAD_INPUT


def test_bench_sensor_mode_override_runs_the_physics_gyros(tmp_path, capsys):
    """``bench --sensor-mode physics`` runs a model-mode scenario with the dithered flexure and
    pulse counting: the recorded sensor configuration says so and the true dynamic error is
    the flexure's (not the analytic model's), with finite navigation errors."""
    sc = tmp_path / "tiny.toml"
    sc.write_text(TINY)
    assert main(["bench", str(sc), "--sensor-mode", "physics", "--estimator", "none", "--json", "--quiet"]) == EXIT_OK
    run = json.loads(capsys.readouterr().out)["runs"][0]
    assert run["sensor_config"]["triad"]["mode"] == "physics"
    fi = run["metrics"]["free_inertial"]["errors"]
    assert all(math.isfinite(v) for e in fi.values() for v in e.values())
    with pytest.raises(SystemExit) as exc:
        main(["bench", str(sc), "--sensor-mode", "quantum", "--quiet"])
    assert exc.value.code == EXIT_BAD_INPUT
