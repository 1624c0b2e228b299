"""Round trip: exact generated increments → strapdown → truth. Generator and integrator share
no discretisation (closed-form kinematics + quadrature vs. rotation-vector/sculling recursions),
so agreement here checks both."""

import tomllib

import numpy as np
import pytest

from ins_sim.core import earth as E
from ins_sim.strapdown.free_inertial import navigate_chunks
from trajectories import Trajectory, catalogue_path, parse_spec

from conftest import FULL


def benign(duration_s: float) -> Trajectory:
    """The catalogue's benign manoeuvres repeated (speed keeps > 0) up to ``duration_s``."""
    data = tomllib.loads(catalogue_path("benign-manoeuvres").read_text())
    base = data["segment"]
    segs, t = [], 0.0
    while t < duration_s:
        for s in base:
            if t + s["duration_s"] > duration_s:
                if duration_s - t > 0.0:
                    segs.append({"kind": "hold", "duration_s": duration_s - t})
                t = duration_s
                break
            segs.append(dict(s))
            t += s["duration_s"]
    data["segment"] = segs
    data["name"] = f"benign-{duration_s:.0f}s"
    return Trajectory(parse_spec(data, data["name"]))


@pytest.mark.parametrize("coning", ["two-sample", "three-sample"])
def test_benign_600s_position_error_below_1mm(coning):
    err = navigate_chunks(benign(600.0).iter_motion(200.0, chunk_s=30.0), E.WGS84, coning)
    pos = np.linalg.norm(err.dpos_n, axis=1)
    assert err.t[-1] == pytest.approx(600.0)
    assert pos.max() <= 1e-3, pos.max()
    assert np.abs(err.phi_n).max() < 1e-9  # rad


@pytest.mark.slow
def test_benign_1h_position_error_below_1cm():
    """Full 1 h in the slow run (INS_SIM_FULL=1); CI's reduced form navigates 1200 s."""
    duration = 3600.0 if FULL else 1200.0
    err = navigate_chunks(benign(duration).iter_motion(200.0, chunk_s=60.0), E.WGS84, "two-sample")
    pos = np.linalg.norm(err.dpos_n, axis=1)
    assert err.t[-1] == pytest.approx(duration)
    assert pos.max() <= 1e-2, pos.max()


def test_flat_earth_sculling_round_trip():
    """Flat Earth with angular and linear vibration plus a lever arm: the sculling and coning
    corrections must keep the error small (error budget: algorithm residuals at 20 Hz, 400 Hz)."""
    data = tomllib.loads(catalogue_path("sculling-lever-arm").read_text())
    data["earth"] = "flat"
    data["initial"] = {}
    data["segment"][0]["duration_s"] = 20.0
    traj = Trajectory(parse_spec(data, "flat-sculling"))
    err = navigate_chunks(traj.iter_motion(400.0, chunk_s=5.0), E.FlatEarth(9.81), "two-sample")
    # residual of the two-sample algorithms at lambda = 2 pi 20 / 200 = 0.63 for 1 deg vibration
    assert np.abs(err.phi_n).max() < 1e-6
    assert np.linalg.norm(err.dpos_n, axis=1).max() < 0.05
