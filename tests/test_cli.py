"""The command line: the quick bench end to end, listings, and exit codes for bad input."""
import json

import pytest

from ins_sim.cli import EXIT_BAD_INPUT, EXIT_OK, main


def test_quick_bench_runs_end_to_end_and_reports_small_errors(capsys):
    assert main(["bench", "--quick", "--json", "--quiet"]) == EXIT_OK
    rows = {r["trajectory"]: r for r in json.loads(capsys.readouterr().out)}
    assert set(rows) == {"benign-manoeuvres", "sculling-lever-arm", "coning"}
    assert rows["benign-manoeuvres"]["position_m_max"] < 1e-3
    assert rows["benign-manoeuvres"]["duration_s"] == 360.0
    for r in rows.values():
        assert r["attitude_rad_max"] < 1e-5 and r["wall_s"] > 0.0


def test_quick_bench_prints_a_table(capsys):
    assert main(["bench", "--trajectory", "coning", "--duration-s", "2", "--quiet"]) == EXIT_OK
    out = capsys.readouterr().out
    assert "pos max m" in out and "coning" in out


def test_trajectory_listing_and_show(capsys):
    assert main(["trajectories", "list", "--json"]) == EXIT_OK
    names = {r["name"] for r in json.loads(capsys.readouterr().out)}
    assert {"static", "missile", "lab-calibration"} <= names
    assert main(["trajectories", "show", "coning"]) == EXIT_OK
    assert 'kind = "coning"' in capsys.readouterr().out


def test_bad_input_exits_2_with_a_message(capsys, tmp_path):
    assert main(["trajectories", "show", "no-such-thing"]) == EXIT_BAD_INPUT
    assert "no trajectory named 'no-such-thing'" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text('[[segment]]\nkind = "hold"\nduration_s = -1.0\n')
    assert main(["trajectories", "show", str(bad)]) == EXIT_BAD_INPUT
    assert "field 'duration_s' = -1.0" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:  # argparse's own exit for malformed arguments
        main(["bench", "--rate-hz", "nan"])
    assert exc.value.code == EXIT_BAD_INPUT
    assert "must be a finite number > 0" in capsys.readouterr().err
