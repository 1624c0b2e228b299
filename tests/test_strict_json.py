"""Strict JSON and clean output folders: one serializer writes ``null`` for NaN and infinities
(never the bare ``NaN`` that strict parsers refuse), the readers take ``null`` where a number
may be undefined, stale temporary files of the atomic writer are swept at the next run, and a
SIGTERM removes the temporary file of a write in progress."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from ins_sim.app import montecarlo as MC
from ins_sim.app.output import dumps, sweep_stale_temp

ROOT = Path(__file__).resolve().parents[1]


def strict_loads(text: str):
    def refuse(name):
        raise AssertionError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def test_dumps_writes_null_for_nan_and_infinity():
    obj = {"a": math.nan, "b": [math.inf, -math.inf, 1.5], "c": np.array([np.nan, 2.0]), "d": np.float64("nan")}
    out = strict_loads(dumps(obj))
    assert out == {"a": None, "b": [None, None, 1.5], "c": [None, 2.0], "d": None}
    assert strict_loads(dumps({"n": np.int64(3), "m": np.array([[1, 2]])})) == {"n": 3, "m": [[1, 2]]}


def _summary(seed: int, rel, z, nees, pos) -> dict:
    est = {"status": "ok", "K_hat": [[1.0]], "K_relative_error": rel, "K_error_over_sigma": z, "nees_K": nees}
    errors = {"raw": {"position_m_final": pos, "attitude_rad_final": 1e-6, "velocity_m_per_s_final": 0.1}}
    return {"seed": seed, "status": "ok", "metrics": {"estimators": {"ekf": est}, "free_inertial": {"errors": errors}}}


def test_aggregate_reads_null_where_a_number_is_undefined(tmp_path):
    runs = [_summary(0, [[0.1, None]], [[1.0, None]], None, 3.0), _summary(1, [[0.3, None]], [[-1.0, 0.5]], 2.0, None)]
    for s in runs:
        d = tmp_path / f"seed-{s['seed']:06d}"
        d.mkdir()
        (d / "summary.json").write_text(dumps(s))
    agg = strict_loads(dumps(MC.aggregate(tmp_path)))
    assert agg["n_runs"] == 2
    assert agg["ekf"]["K_relative_error_median"] == [[pytest.approx(0.2), None]]  # undefined in every run: null
    assert agg["ekf"]["nees_K_mean"] == 2.0 and agg["free_inertial_median"]["raw"]["position_m_final"] == 3.0


def test_stale_temporary_files_are_swept_and_nothing_else(tmp_path):
    sub = tmp_path / "seed-000001"
    sub.mkdir()
    stale = [tmp_path / ".batch.json.abc_1234.tmp", sub / ".summary.json.zz99xx00.tmp"]
    keep = [tmp_path / ".notes.tmp", tmp_path / "x.abcd1234.tmp", sub / "summary.json"]
    for p in stale + keep:
        p.write_text("x")
    old = time.time() - 3600
    for p in stale + keep:
        os.utime(p, (old, old))
    fresh = tmp_path / ".report.md.q1w2e3r4.tmp"  # a write in progress of a run started after ours
    fresh.write_text("x")
    removed = sweep_stale_temp(tmp_path, before=time.time() - 60)
    assert sorted(removed) == sorted(stale)
    assert all(p.exists() for p in keep + [fresh]) and not any(p.exists() for p in stale)


def test_sigterm_during_an_atomic_write_leaves_no_temporary_file(tmp_path):
    code = textwrap.dedent(
        f"""
        import os, signal, time
        from ins_sim.app.cli import install_signal_handlers
        from ins_sim.core.atomic import atomic_open
        install_signal_handlers()
        try:
            with atomic_open({str(tmp_path / "out.txt")!r}) as fh:
                fh.write("partial")
                fh.flush()
                print("writing", flush=True)
                time.sleep(30)
        except KeyboardInterrupt:
            raise SystemExit(143)
        """
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    assert p.stdout is not None and p.stdout.readline().strip() == "writing"
    assert [f.name for f in tmp_path.iterdir() if f.name.endswith(".tmp")]  # the write is in progress
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=20) == 143
    assert list(tmp_path.iterdir()) == []  # no temp file, no partial target
