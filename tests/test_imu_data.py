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


# ---------------------------------------------------------------------------- bad files and values
KEYS = ("t", "dtheta_b", "dv_b", "pos", "v_n", "C_nb", "dtheta_true_b", "dv_true_b", "dyn_error", "K_true")


def _arrays(imu: ImuData) -> dict:
    return {k: np.asarray(getattr(imu, k)) for k in KEYS}


def _write(path, arrays, meta=None):
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION} if meta is None else meta
    np.savez(path, metadata_json=np.array(json.dumps(meta)), **arrays)
    return path


def _mutated(imu, key, fn):
    a = _arrays(imu)
    a[key] = fn(a[key].copy())
    return a


def _nan_row(x):
    x[7, 1] = np.nan
    return x


def _swap(x):
    x[[3, 4]] = x[[4, 3]]
    return x


def _stretch(x):
    x[500:] += 1e-4
    return x


BAD_ARRAYS = {
    "string dtheta_b": ("dtheta_b", lambda x: x.astype(str), "dtheta_b"),
    "int64 dtheta_b": ("dtheta_b", lambda x: (x * 1e9).astype(np.int64), "int64"),
    "complex dtheta_b": ("dtheta_b", lambda x: x.astype(complex), "complex"),
    "NaN increment": ("dtheta_b", _nan_row, "not finite"),
    "NaN velocity increment": ("dv_b", _nan_row, "dv_b"),
    "non-monotonic t": ("t", _swap, "increasing"),
    "non-uniform t": ("t", _stretch, "uniform"),
    "wrong shape dv_b": ("dv_b", lambda x: x[:, :2], "dv_b"),
    "2-D t": ("t", lambda x: x[:, None], "t"),
}


@pytest.mark.parametrize("case", sorted(BAD_ARRAYS))
def test_load_refuses_bad_arrays_naming_the_file_and_the_array(imu, tmp_path, case):
    key, fn, words = BAD_ARRAYS[case]
    p = _write(tmp_path / "bad.npz", _mutated(imu, key, fn))
    with pytest.raises(ValueError) as exc:
        ImuData.load(p)
    msg = str(exc.value)
    assert str(p) in msg and key in msg and words in msg, msg


def _npy(p):
    with open(p, "wb") as fh:  # a plain .npy array under an .npz name
        np.save(fh, np.zeros(3))


def _truncated(p):
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])


BAD_FILES = {
    "empty": lambda p: p.write_bytes(b""),
    "truncated": _truncated,
    "text": lambda p: p.write_text("time,gx,gy,gz\n0.0,1,2,3\n"),
    "npy renamed": _npy,
    "metadata not JSON": lambda p: np.savez(p, metadata_json=np.array("{not json"), t=np.zeros(2)),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_load_refuses_unreadable_files_naming_the_file(imu, tmp_path, case):
    p = tmp_path / "bad.npz"
    imu.save(p)
    BAD_FILES[case](p)
    with pytest.raises(ValueError) as exc:
        ImuData.load(p)
    assert str(p) in str(exc.value) and "allow_pickle" not in str(exc.value), str(exc.value)


@pytest.mark.parametrize("case", ["NaN increment", "int64 dtheta_b", "non-uniform t", "non-monotonic t"])
def test_the_record_itself_refuses_bad_values(imu, case):
    key, fn, words = BAD_ARRAYS[case]
    with pytest.raises(ValueError, match=words):
        ImuData(**_mutated(imu, key, fn))


def test_a_record_without_truth_round_trips_and_says_so(imu, tmp_path):
    bare = ImuData.from_increments(imu.t, imu.dtheta_b, imu.dv_b, {"source": "test"})
    assert not bare.has_truth and imu.has_truth
    assert bare.pos.shape == imu.pos.shape and np.isnan(bare.C_nb).all() and bare.K_true.shape == (3, 0)
    p = bare.save(tmp_path / "bare.npz")
    with np.load(p, allow_pickle=False) as z:
        assert "pos" not in z.files and "dyn_error" not in z.files  # truth is absent, not NaN-filled
    back = ImuData.load(p)
    assert not back.has_truth and back.metadata["source"] == "test"
    np.testing.assert_array_equal(back.dtheta_b, imu.dtheta_b)
    assert back.slice(10, 20).n_intervals == 10 and not back.slice(10, 20).has_truth
    partial = _arrays(imu)
    del partial["v_n"]
    with pytest.raises(ValueError, match="v_n"):
        ImuData.load(_write(tmp_path / "partial.npz", partial))
