"""Every file and flag refuses bad input with exit code 2 and a message naming the file, the
field or flag, the value and what is allowed, before any work starts; nothing is accepted
silently and nothing ends in a traceback (exit 1)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ins_sim.app.cli import EXIT_BAD_INPUT, EXIT_OK, main
from ins_sim.core.imu_data import FORMAT, ImuData

from tiny_scenario import tiny_scenario

TINY = tiny_scenario("tiny-bad", 3)


@pytest.fixture(scope="module")
def record(tmp_path_factory) -> tuple:
    """A small IMU file written by the CLI from the tiny scenario, and the scenario file."""
    d = tmp_path_factory.mktemp("rec")
    sc = d / "tiny.toml"
    sc.write_text(TINY)
    f = d / "imu.npz"
    assert main(["simulate", str(sc), "--out", str(f), "--quiet"]) == EXIT_OK
    return f, sc


def _rewrite(src, dst, key, fn):
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays[key] = fn(arrays[key].copy())
    np.savez(dst, **arrays)
    return dst


def _set(idx, value):
    def fn(x):
        x[idx] = value
        return x

    return fn


BAD_ARRAYS = {
    "string dtheta_b": ("dtheta_b", lambda x: x.astype(str)),
    "int64 dtheta_b": ("dtheta_b", lambda x: np.rint(x * 1e9).astype(np.int64)),
    "complex dtheta_b": ("dtheta_b", lambda x: x.astype(complex)),
    "NaN increment": ("dtheta_b", _set((5, 0), np.nan)),
    "inf velocity increment": ("dv_b", _set((9, 2), np.inf)),
    "non-monotonic t": ("t", _set(3, 0.0)),
    "non-uniform t": ("t", lambda x: np.concatenate([x[:100], x[100:] + 1e-4])),
    "wrong shape dtheta_b": ("dtheta_b", lambda x: x[:-1]),
    "wrong shape C_nb": ("C_nb", lambda x: x[:, :2]),
}


@pytest.mark.parametrize("command", ["navigate", "calibrate"])
@pytest.mark.parametrize("case", sorted(BAD_ARRAYS))
def test_bad_arrays_in_an_imu_file_exit_2_naming_file_and_array(record, tmp_path, capsys, case, command):
    key, fn = BAD_ARRAYS[case]
    f = _rewrite(record[0], tmp_path / "bad.npz", key, fn)
    assert main([command, str(f), "--quiet"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert str(f) in err and key in err and "Traceback" not in err, err


BAD_FILES = {
    "empty": lambda p, good: p.write_bytes(b""),
    "truncated": lambda p, good: p.write_bytes(good.read_bytes()[:5000]),
    "text named .npz": lambda p, good: p.write_text("0.0 1 2 3 4 5 6\n"),
    "metadata of another format": lambda p, good: np.savez(
        p, metadata_json=np.array(json.dumps({"format": FORMAT, "format_version": 99})), t=np.zeros(3)
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_unreadable_imu_files_exit_2_naming_the_file(record, tmp_path, capsys, case):
    f = tmp_path / "bad.npz"
    BAD_FILES[case](f, record[0])
    assert main(["navigate", str(f)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert str(f) in err and "allow_pickle" not in err and "Traceback" not in err, err


def test_the_record_refuses_nan_increments_itself(record):
    imu = ImuData.load(record[0])
    with pytest.raises(ValueError, match=r"dtheta_b\[4, 1\] = nan is not finite"):
        ImuData.from_increments(imu.t, _set((4, 1), np.nan)(imu.dtheta_b.copy()), imu.dv_b)


@pytest.mark.parametrize("argv", [["--start-s", "nan"], ["--end-s", "inf"], ["--start-s", "-inf"]])
def test_window_bounds_must_be_finite(record, argv):
    with pytest.raises(SystemExit) as exc:
        main(["navigate", str(record[0]), *argv])
    assert exc.value.code == EXIT_BAD_INPUT


def _never(*a, **k):
    raise AssertionError("the work started before the output was checked")


@pytest.mark.parametrize(
    "command",
    [
        ["simulate", "{sc}", "--out", "{bad}/imu.npz"],
        ["simulate", "{sc}", "--out", "{tmp}/no/such/folder/imu.npz"],
        ["montecarlo", "{sc}", "--runs", "1", "--out", "{bad}/batch"],
        ["bench", "{sc}", "--out", "{bad}/bench"],
        ["export", "{imu}", "--format", "euroc", "--out", "{bad}/imu.csv"],
    ],
)
def test_an_unwritable_out_is_found_before_the_work_and_named(record, tmp_path, capsys, monkeypatch, command):
    from ins_sim.app import bench, montecarlo, simulation

    for mod, name in ((simulation, "simulate_imu"), (montecarlo, "run_batch"), (bench, "run_bench")):
        monkeypatch.setattr(mod, name, _never)
    bad = tmp_path / "a-file"
    bad.write_text("not a folder")
    argv = [a.format(sc=record[1], bad=bad, tmp=tmp_path, imu=record[0]) for a in command]
    assert main([*argv, "--quiet"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    out = argv[argv.index("--out") + 1]
    assert f"--out {out!r}" in err and ".tmp" not in err, err


def _scenario_file(tmp_path, text: str):
    p = tmp_path / "sc.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda t: t.replace('preset = "navigation-grade"', 'preset = "my-imu.toml"'), "my-imu.toml"),
        (lambda t: t.replace('trajectory = "sculling-lever-arm"', 'trajectory = "my-motion.toml"'), "my-motion.toml"),
        (lambda t: t.replace("nav_rate_hz = 200.0", "nav_rate_hz = 10.0"), "nav_rate_hz = 10"),
        (lambda t: t + "[ekf]\nsigma_gyro_matrix0 = -1.0\n", "sigma_gyro_matrix0"),
        (lambda t: t + "[smoother]\nno_such_option = 1\n", "no_such_option"),
    ],
)
def test_bad_scenario_files_exit_2_naming_the_field(tmp_path, capsys, edit, words):
    sc = _scenario_file(tmp_path, edit(TINY))
    assert main(["simulate", str(sc), "--out", str(tmp_path / "x.npz"), "--quiet"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert str(sc) in err and words in err and "Traceback" not in err, err


def test_a_navigation_rate_below_the_motion_is_refused_with_the_reason(tmp_path, capsys):
    sc = _scenario_file(tmp_path, TINY.replace("nav_rate_hz = 200.0", "nav_rate_hz = 10.0"))
    assert main(["scenarios", "show", str(sc)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "20 Hz" in err and "at least 40 Hz" in err and "Nyquist" in err, err


@pytest.mark.parametrize(
    "argv, words",
    [
        (["navigate", "{imu}", "--trajectory", "coning"], "not both"),
        (["navigate", "--trajectory", "coning", "--start-s", "1.0"], "--start-s applies to an IMU data file"),
        (["navigate", "{imu}", "--rate-hz", "400"], "--rate-hz applies to --trajectory"),
        (["bench", "{sc}", "--estimator", "none", "--estimator", "ekf"], "--estimator none cannot be combined"),
        (["bench", "static-amplified", "--sensor-mode", "physics"], "needs sensors.mode = 'model'"),
        (["calibrate", "{imu}", "--quick"], "--quick applies to --scenario"),
        (["navigate", "--trajectory", "{tmp}/none.toml"], "motion spec file not found"),
    ],
)
def test_conflicting_or_misplaced_flags_exit_2(record, tmp_path, capsys, monkeypatch, argv, words):
    from ins_sim.app import bench

    monkeypatch.setattr(bench, "run_bench", _never)
    argv = [a.format(imu=record[0], sc=record[1], tmp=tmp_path) for a in argv]
    assert main([*argv, "--quiet"]) == EXIT_BAD_INPUT
    assert words in capsys.readouterr().err


def test_montecarlo_into_another_scenarios_batch_exits_2(record, tmp_path, capsys):
    out = tmp_path / "batch"
    base = ["--runs", "1", "--out", str(out), "--workers", "0", "--no-plots", "--quiet"]
    assert main(["montecarlo", str(record[1]), *base]) == EXIT_OK
    other = _scenario_file(tmp_path, TINY.replace('name = "tiny-bad"', 'name = "another"'))
    assert main(["montecarlo", str(other), *base]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert str(out) in err and "scenario.name: 'tiny-bad' in the batch, 'another' now" in err, err
