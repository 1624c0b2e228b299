"""Interop formats: KF-GINS / OB_GINS text files, EuRoC-style CSV and ROS 2 bags round-trip an
ins-sim record (to the precision each format states), follow their published column and
frame conventions, and run through ``navigate`` and ``calibrate`` with ``--format``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ins_sim.app.cli import EXIT_BAD_INPUT, EXIT_OK, main
from ins_sim.app.formats import FormatError, euroc, kf_gins, read_imu, rosbag2
from ins_sim.core.imu_data import ImuData
from ins_sim.core.rotations import attitude_error_n

from tiny_scenario import tiny_scenario


@pytest.fixture(scope="module")
def static(tmp_path_factory):
    """The record of a shipped scenario (``static``, its [quick] form)."""
    f = tmp_path_factory.mktemp("static") / "static.npz"
    assert main(["simulate", "static", "--quick", "--out", str(f), "--quiet"]) == EXIT_OK
    return f


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny scenario's record (sculling, GNSS position aiding) and the scenario file."""
    d = tmp_path_factory.mktemp("tiny")
    sc = d / "tiny.toml"
    sc.write_text(tiny_scenario("tiny-fmt", 4))
    f = d / "tiny.npz"
    assert main(["simulate", str(sc), "--out", str(f), "--quiet"]) == EXIT_OK
    return f, sc


def test_kf_gins_export_of_a_shipped_scenario_reads_back_bit_identically(static, tmp_path, capsys):
    out = tmp_path / "kf"
    assert main(["export", str(static), "--format", "kf-gins", "--out", str(out), "--json"]) == EXIT_OK
    files = {p.split("/")[-1] for p in json.loads(capsys.readouterr().out)["files"]}
    assert files == {"imu.txt", "truth.nav"}  # static has no GNSS aiding
    imu, back = ImuData.load(static), read_imu(out, "kf-gins")
    # times and increments: bit-identical (%.17g)
    np.testing.assert_array_equal(back.t, imu.t)
    np.testing.assert_array_equal(back.dtheta_b, imu.dtheta_b)
    np.testing.assert_array_equal(back.dv_b, imu.dv_b)
    # truth through degrees: within the stated few units in the last place
    np.testing.assert_allclose(back.pos[:, :2], imu.pos[:, :2], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(back.pos[:, 2], imu.pos[:, 2])
    np.testing.assert_array_equal(back.v_n, imu.v_n)
    assert np.abs(attitude_error_n(back.C_nb, imu.C_nb)).max() < 1e-14
    # the columns as KF-GINS reads them: 7 (time, dtheta xyz rad, dvel xyz m/s), time = end of interval
    cols = np.loadtxt(out / "imu.txt")
    assert cols.shape == (imu.n_intervals, 7)
    np.testing.assert_array_equal(cols[:, 0], imu.t[1:])
    np.testing.assert_array_equal(cols[:, 1:4], imu.dtheta_b)
    nav = np.loadtxt(out / "truth.nav")
    assert nav.shape == (imu.n_intervals + 1, 11) and np.all(nav[:, 0] == 0.0)
    np.testing.assert_allclose(nav[0, 2:5], [np.rad2deg(imu.pos[0, 0]), np.rad2deg(imu.pos[0, 1]), imu.pos[0, 2]])
    assert np.all((nav[:, 10] >= 0.0) & (nav[:, 10] < 360.0))  # yaw as KF-GINS writes it


def test_kf_gins_gnss_file_and_a_record_read_through_navigate_and_calibrate(tiny, tmp_path, capsys):
    f, sc = tiny
    out = tmp_path / "kf"
    assert main(["export", str(f), "--format", "kf-gins", "--out", str(out), "--quiet"]) == EXIT_OK
    t, lla, std = kf_gins.read_gnss(out / "gnss.txt")
    assert len(t) == 11 and np.allclose(std, 0.05)  # 5 Hz over the 2 s window, both ends, sigma 0.05 m
    imu = ImuData.load(f)
    k = np.searchsorted(imu.t, t[3])
    assert np.abs(lla[3, :2] - imu.pos[k, :2]).max() < 1e-6  # near the truth (0.05 m noise, lever arm)
    capsys.readouterr()
    assert main(["navigate", str(out), "--format", "kf-gins", "--start-s", "2.0", "--json"]) == EXIT_OK
    nav = json.loads(capsys.readouterr().out)
    assert main(["navigate", str(f), "--start-s", "2.0", "--json"]) == EXIT_OK
    ref = json.loads(capsys.readouterr().out)
    assert nav["raw"]["position_m_final"] == pytest.approx(ref["raw"]["position_m_final"], rel=1e-6)
    assert main(["calibrate", str(out), "--format", "kf-gins", "--scenario", str(sc), "--json"]) == EXIT_OK
    cal = json.loads(capsys.readouterr().out)["ekf"]
    assert cal["status"] == "ok" and np.isfinite(np.array(cal["K_hat"], dtype=float)).all()


def test_kf_gins_reader_refuses_truth_off_the_imu_grid(tiny, tmp_path):
    out = tmp_path / "kf"
    kf_gins.write(ImuData.load(tiny[0]), out, [])
    nav = np.loadtxt(out / "truth.nav")
    nav[:, 1] += 0.0012  # a quarter of an interval late
    np.savetxt(out / "truth.nav", nav, fmt="%.17g")
    with pytest.raises(FormatError, match=r"truth\.nav: .* expected the grid points"):
        kf_gins.read(out)
    (out / "imu.txt").write_text("1.0 2.0 x 4 5 6 7\n")
    with pytest.raises(FormatError, match=r"imu.txt:1: .* is not 7 numbers"):
        kf_gins.read(out)


def test_euroc_csv_round_trips_rates_and_stamps(tiny, tmp_path):
    imu = ImuData.load(tiny[0])
    p = euroc.write(imu, tmp_path / "data.csv")
    lines = p.read_text().splitlines()
    assert lines[0] == euroc.HEADER and lines[0].startswith("#timestamp [ns],w_RS_S_x [rad s^-1]")
    first = lines[1].split(",")
    assert first[0] == str(round(imu.t[1] * 1e9))  # integer ns, stamped at the interval's end
    assert float(first[1]) == imu.dtheta_b[0, 0] / imu.dt  # a rate: the interval's mean
    back = euroc.read(p)
    assert not back.has_truth and back.n_intervals == imu.n_intervals
    np.testing.assert_allclose(back.t, imu.t, rtol=0, atol=1e-9)  # to the nearest ns
    np.testing.assert_allclose(back.dtheta_b, imu.dtheta_b, rtol=1e-15, atol=0)
    np.testing.assert_allclose(back.dv_b, imu.dv_b, rtol=1e-15, atol=0)


def test_rosbag2_round_trips_in_the_rep103_frame(tiny, tmp_path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    imu = ImuData.load(tiny[0])
    bag = rosbag2.write(imu, tmp_path / "bag")
    ts = get_typestore(Stores.ROS2_HUMBLE)
    with Reader(bag) as r:
        assert [c.topic for c in r.connections] == ["/imu"] and r.message_count == imu.n_intervals
        conn, stamp, raw = next(iter(r.messages()))
        m = ts.deserialize_cdr(raw, conn.msgtype)
    assert m.header.frame_id == "imu_link" and m.orientation_covariance[0] == -1.0
    assert stamp == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == round(imu.t[1] * 1e9)
    w = imu.dtheta_b[0] / imu.dt
    assert (m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z) == (w[0], -w[1], -w[2])  # FRD -> FLU
    f = imu.dv_b[0] / imu.dt
    assert m.linear_acceleration.z == -f[2] and m.linear_acceleration.z > 9.0  # up, specific force
    back = rosbag2.read(bag)
    np.testing.assert_allclose(back.dtheta_b, imu.dtheta_b, rtol=1e-15, atol=0)
    np.testing.assert_allclose(back.dv_b, imu.dv_b, rtol=1e-15, atol=0)
    with pytest.raises(FormatError, match="exists"):
        rosbag2.write(imu, bag)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_records_in_other_formats_run_through_navigate_and_calibrate(tiny, tmp_path, capsys):
    f, sc = tiny
    imu = ImuData.load(f)
    csv, bag = tmp_path / "data.csv", tmp_path / "bag"
    assert main(["export", str(f), "--format", "euroc", "--out", str(csv), "--quiet"]) == EXIT_OK
    assert main(["export", str(f), "--format", "rosbag2", "--out", str(bag), "--quiet"]) == EXIT_OK
    capsys.readouterr()
    for path, fmt in ((csv, "euroc"), (bag, "rosbag2")):
        assert main(["navigate", str(path), "--format", fmt]) == EXIT_BAD_INPUT
        assert "--initial" in capsys.readouterr().err  # no truth: it says what it needs
        lat, lon = np.rad2deg(imu.pos[0, :2])
        initial = [lat, lon, imu.pos[0, 2], *imu.v_n[0], *np.rad2deg(_rpy(imu.C_nb[0]))]
        argv = ["navigate", str(path), "--format", fmt, "--json", "--initial", *map(str, initial)]
        assert main(argv) == EXIT_OK
        end = json.loads(capsys.readouterr().out)["final"]
        assert abs(end["lat_lon_deg_height_m"][2] - imu.pos[-1, 2]) < 1.0
        argv = ["calibrate", str(path), "--format", fmt, "--scenario", str(sc), "--json"]
        assert main(argv) == EXIT_OK
        cal = json.loads(capsys.readouterr().out)["ekf"]
        assert cal["status"] == "ok" and cal["truth"] is False
        assert all(v is None for row in cal["K_true"] for v in row)  # null: no truth in the file


def _rpy(C):
    from ins_sim.core.rotations import dcm_to_euler

    return dcm_to_euler(C)
