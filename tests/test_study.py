"""``ins-sim study`` (ins_sim.app.study): the statistics and the sentences drawn from them on
synthetic runs, bad requests refused before any work, and the headline outcome on the real
pipeline — under two-axis quadrature (coning) vibration a realistic unit's attitude error is
reduced by the true, the lab-calibrated and the online-EKF K, with a 95% interval over units
that excludes zero (3 units in CI, 10 with ``INS_SIM_FULL=1``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ins_sim.app import study as ST
from ins_sim.app.cli import main
from ins_sim.app.output import dumps
from ins_sim.app.scenario import load_scenario
from ins_sim.app.study_report import console_table, write_study_report

from conftest import FULL

#: the example unit and environment of docs/guide.md
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _run(seed: int, raw: float, comp: dict[str, float], pos: float = 1.0, n_applied: int = 3) -> dict:
    errors = {"raw": {"att_rms_arcsec": raw, "pos_rms_m": pos}}
    errors.update({m: {"att_rms_arcsec": v, "pos_rms_m": pos} for m, v in comp.items()})
    est = {name: {"status": "ok", "n_applied": n_applied} for name in ("ekf", "smoother")}
    return {"seed": seed, "status": "ok", "errors": errors, "estimators": est, "wall_s": 1.0}


def _summary(runs: list[dict], failed: list[dict] = ()) -> dict:
    sc = load_scenario("quadrature-vibration", quick=True)
    return ST.summarise([("coning", sc)], [list(runs) + list(failed)], {}, [r["seed"] for r in runs])


def test_median_ci_brackets_the_median_and_is_reproducible():
    x = np.random.default_rng(4).normal(1.0, 0.1, 40)
    r = ST.median_ci(x)
    assert r["ci95"][0] < r["median"] < r["ci95"][1]
    assert r == ST.median_ci(x)
    # the interval of the median of 40 normal draws: about +-1.96 * 1.2533 sigma / sqrt(40)
    assert r["ci95"][1] - r["ci95"][0] == pytest.approx(2 * 1.96 * 1.2533 * 0.1 / np.sqrt(40), rel=0.4)
    assert ST.median_ci([]) == {"median": None, "ci95": None, "n": 0}
    assert ST.median_ci([2.0])["ci95"] is None
    assert ST.median_ci([1.0, float("nan"), 3.0])["n"] == 2


def test_significant_reduction_is_reported_with_its_interval():
    runs = [_run(s, 10.0 + s, {"true_K": 1.0, "lab_K": 2.0, "ekf_K": 3.0, "smoother_K": 2.5}) for s in range(8)]
    env = _summary(runs)["environments"][0]
    red = env["reduction"]["true_K"]["att_rms_arcsec"]
    assert red["significant"] and not red["worse_than_raw"]
    assert red["ci95"][0] > 0.8 and red["median"] == pytest.approx(np.median([1 - 1 / (10 + s) for s in range(8)]))
    assert "significant in attitude" in env["conclusion"] and "lab-calibrated K" in env["conclusion"]
    # position: raw and compensated equal, the dynamic error is not significant there
    pos = env["reduction"]["true_K"]["pos_rms_m"]
    assert not pos["significant"] and pos["median"] is None
    assert "not significant in position" in env["conclusion"]


def test_compensation_worse_than_raw_is_said_plainly():
    runs = [_run(s, 10.0, {"true_K": 5.0, "ekf_K": 30.0 + s, "lab_K": 5.0, "smoother_K": 5.0}) for s in range(6)]
    env = _summary(runs)["environments"][0]
    ekf = env["reduction"]["ekf_K"]["att_rms_arcsec"]
    assert ekf["worse_than_raw"] and ekf["ci95"][1] < 0
    assert "online EKF K makes it worse than raw" in env["conclusion"]
    assert "-2" in console_table(_summary(runs)), "the console shows the negative reduction, not a gain"


def test_worse_than_raw_is_said_where_the_dynamic_error_is_not_significant():
    runs = [_run(s, 10.0, {"true_K": 10.0 + 0.01 * s, "ekf_K": 40.0 + s}) for s in range(6)]
    env = _summary(runs)["environments"][0]
    assert not env["reduction"]["true_K"]["att_rms_arcsec"]["significant"]
    assert env["reduction"]["ekf_K"]["att_rms_arcsec"]["worse_than_raw"]
    assert "not significant in attitude" in env["conclusion"] and "makes it worse than raw" in env["conclusion"]


def test_a_difference_inside_the_practical_band_is_not_significant():
    """Identical noise in raw and compensated runs leaves a tiny, perfectly consistent
    difference: its interval excludes zero but lies inside +-1%, so it is not a result."""
    runs = [_run(s, 10.0 + s, {"true_K": (10.0 + s) * (1 - 1e-4)}) for s in range(6)]
    red = _summary(runs)["environments"][0]["reduction"]["true_K"]["att_rms_arcsec"]
    assert red["ci95"] is None and not red["significant"]


def test_an_estimator_that_determined_nothing_is_not_credited():
    """An EKF that determined no coefficient to 3 sigma applies none: its mode is raw
    navigation, shown as 'n.d.' and said so, not as a 0% reduction."""
    runs = [_run(s, 10.0 + s, {"true_K": 1.0, "ekf_K": 10.0 + s}, n_applied=0) for s in range(5)]
    study = _summary(runs)
    env = study["environments"][0]
    ekf = env["reduction"]["ekf_K"]["att_rms_arcsec"]
    assert ekf["nothing_applied"] and ekf["applied_in"] == 0
    assert "online EKF K: no coefficient determined to 3 sigma, nothing applied" in env["conclusion"]
    assert "n.d." in console_table(study)


def test_an_estimator_that_applied_something_in_some_units_says_in_how_many():
    """Units where the estimator determined nothing are raw navigation in its median: the
    sentence says in how many units it applied anything."""
    runs = [
        _run(s, 10.0 + s, {"true_K": 1.0, "ekf_K": 1.0 if s < 2 else 10.0 + s}, n_applied=int(s < 2)) for s in range(6)
    ]
    env = _summary(runs)["environments"][0]
    ekf = env["reduction"]["ekf_K"]["att_rms_arcsec"]
    assert ekf["applied_in"] == 2 and not ekf["nothing_applied"]
    assert "(applied in 2 of 6 units)" in env["conclusion"]


def test_failed_runs_and_missing_modes_are_reported_not_dropped():
    runs = [_run(s, 10.0, {"true_K": 1.0}) for s in range(4)]
    failed = [{"scenario": "quadrature-vibration", "seed": 9, "status": "failed", "message": "EKF diverged"}]
    study = _summary(runs, failed)
    env = study["environments"][0]
    assert env["failed"] == [{"seed": 9, "message": "EKF diverged"}]
    assert env["reduction"]["lab_K"]["att_rms_arcsec"]["missing"]
    assert env["metrics"]["lab_K"] is None
    assert "1 runs failed (EKF diverged)" in env["conclusion"]


def test_an_estimator_failure_is_in_the_sentence():
    runs = [_run(s, 10.0 + s, {"true_K": 1.0}) for s in range(3)]
    for r in runs[:2]:
        r["estimators"]["ekf"] = {"status": "failed", "message": "IndeterminateSystem"}
    env = _summary(runs)["environments"][0]
    assert env["estimators"]["ekf"]["failed"] == ["IndeterminateSystem"] * 2
    assert "the ekf failed in 2 of 3 runs (IndeterminateSystem)" in env["conclusion"]


def _square(task):
    return {"seed": task * task}


def test_runs_go_to_a_dask_cluster_on_loopback():
    """``--scheduler``: the same tasks on a Dask cluster (in-process, no socket) give the same
    results, in order."""
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster,
        distributed.Client(cluster) as client,
    ):
        done = []
        out = ST._map(_square, list(range(6)), 1, client, done.append)
    assert out == [{"seed": k * k} for k in range(6)] and len(done) == 6


def test_study_json_is_strict_and_the_report_has_every_part(tmp_path):
    runs = [_run(s, 10.0, {"true_K": 1.0 + 0.1 * s, "lab_K": float("nan")}) for s in range(5)]
    study = _summary(runs)
    text = dumps(study)

    def refuse(name):
        raise AssertionError(f"non-strict JSON constant {name}")

    back = json.loads(text, parse_constant=refuse)
    env = back["environments"][0]
    for mode in ST.MODES:
        m = env["metrics"][mode]
        if m is not None:
            assert set(m) == {"pos_rms_m", "att_rms_arcsec"} and set(m["att_rms_arcsec"]) == {"median", "ci95", "n"}
    report = write_study_report(study, tmp_path).read_text()
    for part in ("Realistic units", "![reductions](reductions.png)", "**Legend.**", "Per environment"):
        assert part in report
    assert (tmp_path / "reductions.png").stat().st_size > 10_000
    assert max(len(line) for line in console_table(study).splitlines()) <= 120


@pytest.mark.parametrize(
    "argv, message",
    [
        (["study", "no-such-environment"], "no-such-environment"),
        (["study", "--unit", "/nonexistent/unit.toml"], "no such file"),
    ],
)
def test_bad_study_request_exits_2_before_work(argv, message, capsys, monkeypatch):
    calls = []
    monkeypatch.setattr(ST, "run_study", lambda *a, **k: calls.append(a))
    code = main([*argv, "--quiet"])
    assert code == 2 and not calls
    assert message in capsys.readouterr().err


def test_zero_seeds_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["study", "--seeds", "0"])
    assert exc.value.code == 2
    assert "--seeds" in capsys.readouterr().err


def test_quadrature_vibration_realistic_unit_reduction(capsys):
    """The headline outcome end to end (``ins-sim study --json``): realistic units under 20 Hz
    two-axis quadrature vibration; the true, lab-calibrated and EKF K each reduce the
    free-inertial attitude RMS, the 95% interval over units excluding zero, and the
    lab-calibrated K comes from every unit's own lab calibration."""
    seeds = "10" if FULL else "3"
    argv = ["study", "quadrature-vibration", "--seeds", seeds, "--jobs", "2", "--json", "--quiet"]
    assert main(argv + ([] if FULL else ["--quick"])) == 0
    study = json.loads(capsys.readouterr().out)
    env = study["environments"][0]
    assert env["seeds"] == list(range(int(seeds))) and not env["failed"]
    for mode in ("true_K", "lab_K", "ekf_K"):
        red = env["reduction"][mode]["att_rms_arcsec"]
        assert red["significant"] and red["ci95"][0] > 0.5, (mode, red)
    assert all(x["K_source"] == "ekf" for x in study["lab_calibrations"])


def test_a_motion_spec_becomes_the_default_field_environment():
    """``--environment FILE`` with a motion spec (docs/guide.md §2): the lowest rate whose
    regressors' band holds the motion, half aided by GNSS, half free inertial, the record's
    last second kept as the margin, the user's unit as the preset."""
    from compensation.regressors import FIR_PASS

    vibration, unit = str(EXAMPLES / "my-vibration.toml"), str(EXAMPLES / "my-unit.toml")
    envs = ST.resolve_environments([vibration], quick=False, stress=False, unit_preset=unit)
    (title, sc), *rest = envs
    assert not rest and title == "my-vibration"
    assert sc.nav_rate_hz == 1000.0 and 200.0 <= FIR_PASS * sc.nav_rate_hz  # 200 Hz content: 400 Hz would not hold it
    assert sc.calibration_duration_s == sc.free_inertial_duration_s == 60.0
    assert {a.kind for a in sc.aiding} == {"gnss_position", "gnss_velocity"}
    assert Path(sc.sensor_preset) == Path(unit).resolve()
    assert [g.natural_frequency_hz for g in sc.sensor_config().gyros] == [400.0, 460.0, 540.0]
    quick = ST.resolve_environments([vibration], quick=True, stress=False)[0][1]
    assert quick.calibration_duration_s == quick.free_inertial_duration_s == 20.0


def test_a_motion_beyond_every_rate_is_refused(tmp_path, capsys):
    spec = tmp_path / "fast.toml"
    spec.write_text(
        'name = "fast"\n[initial]\nlat_deg = 45.0\n[[segment]]\nkind = "hold"\nduration_s = 20.0\n'
        '[[overlay]]\nkind = "angular_vibration"\naxis = "x"\nstart_s = 0.0\nduration_s = 20.0\n'
        "tones = [{ frequency_hz = 1500.0, accel_amplitude_rad_per_s2 = 10.0 }]\n"
    )
    with pytest.raises(ST.StudyError, match="1500 Hz, beyond the regressors' band"):
        ST.resolve_environments([str(spec)], quick=False, stress=False)
    assert main(["study", "--environment", str(spec), "--quiet"]) == 2
    assert "beyond the regressors' band" in capsys.readouterr().err
    assert main(["study", "--environment", str(tmp_path / "missing.toml"), "--quiet"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_the_lab_environment_is_its_own_lab_calibration_run(monkeypatch):
    """In the full study the lab-calibration environment is the scenario every unit is calibrated
    on: its runs are the calibrations themselves (not run twice), and their lab-calibrated
    variant is that of the estimator the lab K came from (the EKF's)."""
    calls = []

    def fake(task):
        calls.append((task.record["name"], task.seed, bool(task.applied_K)))
        K = [[-1e-7, 0.0, 0.0]] * 3
        est = {"status": "ok", "K_hat": K, "K_sigma": [[1e-9, 1.0, 1.0]] * 3, "K_true": K, "n_applied": 3}
        errors = {
            m: {"att_rms_arcsec": v, "pos_rms_m": 1.0}
            for m, v in (("raw", 10.0), ("true_K", 2.0), ("ekf_K", 3.0), ("smoother_K", 4.0))
        }
        if task.applied_K:
            errors["lab_K"] = {"att_rms_arcsec": 3.0, "pos_rms_m": 1.0}
        return {"seed": task.seed, "status": "ok", "errors": errors, "estimators": {"ekf": est, "smoother": est}}

    monkeypatch.setattr(ST, "run_task", fake)
    envs = ST.resolve_environments(["lab-calibration", "quadrature-vibration"], quick=False, stress=False)
    study = ST.run_study(envs, [0, 1], jobs=1)
    assert sorted(calls) == sorted(
        [("lab-calibration", s, False) for s in (0, 1)] + [("quadrature-vibration", s, True) for s in (0, 1)]
    )
    lab_env = study["environments"][0]
    assert lab_env["metrics"]["lab_K"]["att_rms_arcsec"]["median"] == 3.0  # the EKF's variant


def test_an_environment_beyond_the_band_is_said_so():
    runs = [_run(s, 10.0 + s, {"true_K": 10.0 + s}) for s in range(4)]
    for r in runs:
        r["band_excess"], r["band_hz"] = [0.66, 0.1, 0.2], [880.0, 880.0, 880.0]
    env = _summary(runs)["environments"][0]
    assert env["band"]["excess_median"] == [0.66, 0.1, 0.2]
    assert (
        "66% of the motion's angular-acceleration power about gyro x lies beyond the estimators' band (880 Hz)"
        in (env["conclusion"])
    )
