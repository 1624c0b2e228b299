"""The user's own files: a motion spec file wherever a catalogue name is accepted (``navigate
--trajectory FILE.toml``, a scenario's ``trajectory`` and ``preset`` relative to the scenario),
and IMU files that record no scenario (written with ``ImuData.save`` as the README shows) or no
truth, with ``--scenario`` giving the aiding plan and the windows."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import trajectories as T
from ins_sim.app.cli import EXIT_BAD_INPUT, EXIT_OK, main
from ins_sim.core.imu_data import ImuData
from ins_sim.sensors.config import load_sensor_config, preset_path
from ins_sim.sensors.triad import SensorTriad

from tiny_scenario import tiny_scenario

TINY = tiny_scenario("tiny-user", 6)


def test_navigate_takes_a_motion_spec_file_for_a_catalogue_name(tmp_path, capsys):
    f = tmp_path / "my-coning.toml"
    shutil.copy(T.catalogue_path("coning"), f)
    argv = ["--duration-s", "5", "--json", "--quiet"]
    assert main(["navigate", "--trajectory", str(f), *argv]) == EXIT_OK
    mine = json.loads(capsys.readouterr().out)
    assert main(["navigate", "--trajectory", "coning", *argv]) == EXIT_OK
    ref = json.loads(capsys.readouterr().out)
    assert {k: v for k, v in mine.items() if k != "wall_s"} == {k: v for k, v in ref.items() if k != "wall_s"}


def test_a_scenario_names_its_trajectory_and_preset_files_relative_to_itself(tmp_path, capsys):
    d = tmp_path / "project"
    d.mkdir()
    shutil.copy(T.catalogue_path("sculling-lever-arm"), d / "my-motion.toml")
    shutil.copy(preset_path("navigation-grade"), d / "my-imu.toml")
    (d / "mine.toml").write_text(
        TINY.replace('"sculling-lever-arm"', '"my-motion.toml"').replace('"navigation-grade"', '"my-imu.toml"')
    )
    (tmp_path / "ref.toml").write_text(TINY)
    assert main(["simulate", str(d / "mine.toml"), "--out", str(tmp_path / "mine.npz"), "--quiet"]) == EXIT_OK
    assert main(["simulate", str(tmp_path / "ref.toml"), "--out", str(tmp_path / "ref.npz"), "--quiet"]) == EXIT_OK
    a, b = ImuData.load(tmp_path / "mine.npz"), ImuData.load(tmp_path / "ref.npz")
    np.testing.assert_array_equal(a.dtheta_b, b.dtheta_b)
    np.testing.assert_array_equal(a.pos, b.pos)
    assert a.metadata["scenario"]["trajectory"] == str((d / "my-motion.toml").resolve())


@pytest.fixture(scope="module")
def readme_file(tmp_path_factory):
    """An IMU file written as the README's snippet does (a triad on a catalogue motion, saved
    with ImuData.save: no scenario recorded), and the scenario whose plan fits it."""
    d = tmp_path_factory.mktemp("readme")
    triad = SensorTriad(load_sensor_config("navigation-grade", {"triad.nav_rate_hz": 200.0}), np.random.default_rng(7))
    motion = T.Trajectory.from_catalogue("sculling-lever-arm").iter_motion(200.0, t_end=3.5)
    imu = ImuData.concatenate([triad.process(c) for c in motion])
    f = imu.save(d / "mine.npz")
    sc = d / "tiny.toml"
    sc.write_text(TINY)
    return f, sc


def test_a_file_without_a_scenario_navigates_and_calibrates_with_scenario(readme_file, capsys):
    f, sc = readme_file
    assert main(["navigate", str(f), "--json"]) == EXIT_OK
    out = capsys.readouterr()
    assert json.loads(out.out)["raw"]["duration_s"] == pytest.approx(3.5) and "WGS-84 Earth is assumed" in out.err
    assert main(["calibrate", str(f)]) == EXIT_BAD_INPUT
    assert "--scenario NAME_OR_FILE" in capsys.readouterr().err
    assert main(["calibrate", str(f), "--scenario", str(sc), "--json"]) == EXIT_OK
    cal = json.loads(capsys.readouterr().out)["ekf"]
    assert cal["status"] == "ok" and cal["truth"] is True
    assert np.isfinite(np.array(cal["K_true"], dtype=float)).all()  # the file's truth is used


def test_a_file_without_truth_calibrates_with_k_hat_and_sigma_only(readme_file, tmp_path, capsys):
    f, sc = readme_file
    imu = ImuData.load(f)
    bare = ImuData.from_increments(imu.t, imu.dtheta_b, imu.dv_b, {"recorded_by": "a test"}).save(tmp_path / "bare.npz")
    assert main(["calibrate", str(bare), "--scenario", str(sc), "--json"]) == EXIT_OK
    cal = json.loads(capsys.readouterr().out)["ekf"]
    assert cal["status"] == "ok" and cal["truth"] is False
    assert np.isfinite(np.array(cal["K_hat"], dtype=float)).all() and np.all(np.array(cal["K_sigma"]) > 0)
    assert all(v is None for row in cal["K_true"] for v in row)
    assert main(["calibrate", str(bare), "--scenario", str(sc)]) == EXIT_OK  # the text form prints without truth
    assert "± " in capsys.readouterr().out
    assert main(["navigate", str(bare)]) == EXIT_BAD_INPUT
    assert "records no truth" in capsys.readouterr().err


def test_a_scenario_whose_motion_is_not_the_files_is_refused(readme_file, tmp_path, capsys):
    f, _ = readme_file
    motion = T.catalogue_path("sculling-lever-arm").read_text().replace("lat_deg = 45.0", "lat_deg = 46.0")
    (tmp_path / "elsewhere.toml").write_text(motion)
    other = tmp_path / "other.toml"
    other.write_text(TINY.replace('"sculling-lever-arm"', '"elsewhere.toml"'))
    assert main(["calibrate", str(f), "--scenario", str(other)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "does not follow trajectory" in err and "elsewhere.toml" in err, err
