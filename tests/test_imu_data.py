"""ImuData: chunking helpers and the documented npz format (atomic save, round trip)."""

from __future__ import annotations

import itertools
import json
import os

import numpy as np
import pytest

from ins_sim.core.imu_data import FORMAT, FORMAT_VERSION, ImuData
from ins_sim.core.motion import MotionChunk
from ins_sim.sensors.config import load_sensor_config
from ins_sim.sensors.triad import SensorTriad


def static_chunk(n, dt, t0=0.0):
    t = t0 + np.arange(n + 1) * dt
    z = np.zeros((n + 1, 3))
    return MotionChunk(
        t=t,
        pos=np.tile([0.6, 0.2, 100.0], (n + 1, 1)),
        v_n=z,
        C_nb=np.broadcast_to(np.eye(3), (n + 1, 3, 3)).copy(),
        omega_ib_b=z + [1e-5, 2e-5, -3e-5],
        omega_dot_ib_b=z,
        omega_ddot_ib_b=z,
        omega_dddot_ib_b=z,
        f_b=z + [0.0, 0.0, -9.8],
        dtheta_b=np.tile([1e-5 * dt, 2e-5 * dt, -3e-5 * dt], (n, 1)),
        dv_b=np.tile([0.0, 0.0, -9.8 * dt], (n, 1)),
    )


@pytest.fixture
def imu():
    tri = SensorTriad(load_sensor_config("navigation-grade"), np.random.default_rng(11))
    return tri.process(static_chunk(1000, 1 / 200))


def assert_same(a: ImuData, b: ImuData):
    for k in ("t", "dtheta_b", "dv_b", "pos", "v_n", "C_nb", "dtheta_true_b", "dv_true_b", "dyn_error", "K_true"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    assert json.loads(json.dumps(a.metadata)) == json.loads(json.dumps(b.metadata))


def test_save_load_round_trip(imu, tmp_path):
    p = imu.save(tmp_path / "run.npz")
    assert p.exists() and not [f for f in os.listdir(tmp_path) if f != "run.npz"]  # no temp left
    back = ImuData.load(p)
    assert_same(back, imu)
    assert back.metadata["seed"]["entropy"] == 11
    assert back.metadata["config"]["name"] == "navigation-grade"
    assert back.metadata["K_names"] == ["K1", "K2", "K3"]
    # Readable with plain numpy, no pickle.
    with np.load(p, allow_pickle=False) as z:
        meta = json.loads(str(z["metadata_json"]))
        assert meta["format"] == FORMAT and meta["format_version"] == FORMAT_VERSION
        assert z["dtheta_b"].shape == (1000, 3) and z["t"].shape == (1001,)


def test_save_overwrites_atomically(imu, tmp_path, monkeypatch):
    p = tmp_path / "run.npz"
    imu.save(p)
    before = p.read_bytes()

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(RuntimeError):
        imu.slice(0, 10).save(p)
    assert p.read_bytes() == before  # old file intact, temp removed
    assert os.listdir(tmp_path) == ["run.npz"]


def test_load_refuses_other_format(imu, tmp_path):
    p = tmp_path / "x.npz"
    arrays = {
        k: getattr(imu, k)
        for k in ("t", "dtheta_b", "dv_b", "pos", "v_n", "C_nb", "dtheta_true_b", "dv_true_b", "dyn_error", "K_true")
    }
    np.savez(p, metadata_json=np.array(json.dumps({"format": "other", "format_version": 1})), **arrays)
    with pytest.raises(ValueError, match="format"):
        ImuData.load(p)


def test_chunks_and_concatenate(imu):
    parts = list(imu.iter_chunks(300))
    assert [p.n_intervals for p in parts] == [300, 300, 300, 100]
    assert all(a.t[-1] == b.t[0] for a, b in itertools.pairwise(parts))
    assert_same(ImuData.concatenate(parts), imu)
    with pytest.raises(ValueError, match="consecutive"):
        ImuData.concatenate([parts[0], parts[2]])
    with pytest.raises(ValueError, match="slice"):
        imu.slice(5, 2000)


def test_streamed_triad_concatenates_to_one_shot():
    cfg = load_sensor_config("tactical-grade")
    whole = static_chunk(600, 1 / 200)
    one = SensorTriad(cfg, np.random.default_rng(5)).process(whole)
    tri = SensorTriad(cfg, np.random.default_rng(5))
    chunks = [static_chunk(200, 1 / 200, t0=whole.t[k]) for k in (0, 200, 400)]
    joined = ImuData.concatenate(tri.process(c) for c in chunks)
    np.testing.assert_array_equal(joined.dtheta_b, one.dtheta_b)
    np.testing.assert_array_equal(joined.dv_b, one.dv_b)
    np.testing.assert_allclose(joined.t, one.t, rtol=1e-15)  # the test builds the grids separately


def test_shape_validation(imu):
    with pytest.raises(ValueError, match="dv_b has shape"):
        ImuData(
            **{
                **{
                    k: getattr(imu, k)
                    for k in (
                        "t",
                        "dtheta_b",
                        "pos",
                        "v_n",
                        "C_nb",
                        "dtheta_true_b",
                        "dv_true_b",
                        "dyn_error",
                        "K_true",
                    )
                },
                "dv_b": imu.dv_b[:-1],
            }
        )
