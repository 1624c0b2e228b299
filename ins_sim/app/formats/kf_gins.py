"""KF-GINS / OB_GINS text files (the i2Nav group's formats, also those of their
awesome-gins-datasets): a folder with

``imu.txt``    one row per IMU sample, 7 columns: time s (GNSS seconds of week), angle increments
               x y z rad, velocity increments x y z m/s, in the IMU frame forward-right-down
               (ins-sim's body frame ``b``, so no axis is changed). A row's time is the *end* of its
               interval (KF-GINS integrates the row over ``t_prev .. t``), so a record of ``N``
               intervals has ``N`` rows ``t_1 .. t_N`` and no row for ``t_0``.
``truth.nav``  the truth at the grid points ``t_0 .. t_N`` (only for a record with truth on the
               WGS-84 Earth), 11 columns as KF-GINS writes its navigation result: GNSS week (0
               here), time s, latitude deg, longitude deg, ellipsoidal height m, velocity north
               east down m/s, roll pitch yaw deg (z-y-x Euler angles of ``C_nb``, yaw in [0, 360)).
``gnss.txt``   GNSS positions (the record's scenario's ``gnss_position`` aiding), 7 columns: time
               s, latitude deg, longitude deg, height m, standard deviation north east down m.

Numbers are printed with ``%.17g``: times and increments read back bit-identically; the
degrees of ``truth.nav`` and ``gnss.txt`` are converted from radians and back (a few units in
the last place, below 1e-15 rad). Columns are separated by spaces (the reader also takes tabs
and commas, as KF-GINS's loader does, and reads the first 7 or 11 columns of longer rows).

Reading (:func:`read`, a folder or its ``imu.txt``): the grid is ``t_1 .. t_N`` with ``t_0 =
t_1 - (t_2 - t_1)``; a ``truth.nav`` beside it supplies ``t_0`` and the truth when its rows are
the grid points ``t_0 .. t_N`` (or ``t_1 .. t_N``: the first interval, whose start has no truth,
is then left out and the metadata says so); otherwise the file is refused. Without
``truth.nav`` the record has no truth (:meth:`~ins_sim.core.imu_data.ImuData.from_increments`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from compensation.measurements import Measurement
from ins_sim.core.atomic import atomic_open
from ins_sim.core.imu_data import UNIFORM_TOLERANCE, ImuData
from ins_sim.core.rotations import dcm_to_euler, euler_to_dcm

from .common import FormatError, grid_from_ends, read_table, write_lines

IMU_FILE, TRUTH_FILE, GNSS_FILE = "imu.txt", "truth.nav", "gnss.txt"


def write(imu: ImuData, out_dir: str | Path, measurements: list[Measurement], wgs84: bool = True) -> list[Path]:
    """The folder ``out_dir`` (created): ``imu.txt``; ``truth.nav`` when the record has truth
    and ``wgs84`` (its positions are latitude, longitude, height); ``gnss.txt`` for the
    ``gnss_position`` measurements given. Returns the files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [out / IMU_FILE]
    write_imu_text(imu, files[0])
    if imu.has_truth and wgs84:
        files.append(out / TRUTH_FILE)
        write_truth(files[-1], imu.t, imu.pos, imu.v_n, imu.C_nb)
    gnss = [m for m in measurements if m.kind == "gnss_position"]
    if gnss:
        files.append(out / GNSS_FILE)
        t = np.array([m.t for m in gnss])
        lla = np.array([m.z for m in gnss])
        std = np.sqrt(np.array([np.diag(m.R) for m in gnss]))
        write_gnss(files[-1], t, lla, std)
    return files


def write_imu_text(imu: ImuData, path: Path) -> None:
    with atomic_open(path, "w") as fh:
        write_lines(fh, np.column_stack([imu.t[1:], imu.dtheta_b, imu.dv_b]))


def write_truth(path: Path, t: np.ndarray, lla: np.ndarray, v_n: np.ndarray, C_nb: np.ndarray) -> None:
    rpy = np.rad2deg(dcm_to_euler(C_nb))
    rpy[:, 2] = np.where(rpy[:, 2] < 0.0, rpy[:, 2] + 360.0, rpy[:, 2])
    rows = np.column_stack([np.zeros(len(t)), t, np.rad2deg(lla[:, :2]), lla[:, 2], v_n, rpy])
    with atomic_open(path, "w") as fh:
        write_lines(fh, rows)


def write_gnss(path: Path, t: np.ndarray, lla: np.ndarray, std_ned_m: np.ndarray) -> None:
    with atomic_open(path, "w") as fh:
        write_lines(fh, np.column_stack([t, np.rad2deg(lla[:, :2]), lla[:, 2], std_ned_m]))


def read_truth(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(t, lla rad/rad/m, v_n, C_nb)`` of a ``truth.nav``."""
    a = read_table(path, 11, "KF-GINS truth: week, time, lat, lon, h, vN, vE, vD, roll, pitch, yaw")
    lla = np.column_stack([np.deg2rad(a[:, 2:4]), a[:, 4]])
    return a[:, 1], lla, a[:, 5:8], euler_to_dcm(np.deg2rad(a[:, 8:11]))


def read_gnss(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, lla rad/rad/m, std north east down m)`` of a ``gnss.txt``."""
    a = read_table(Path(path), 7, "KF-GINS GNSS: time, lat, lon, h, std N, E, D")
    return a[:, 0], np.column_stack([np.deg2rad(a[:, 1:3]), a[:, 3]]), a[:, 4:7]


def read(path: str | Path) -> ImuData:
    """The record of a KF-GINS folder or ``imu.txt`` (module docstring)."""
    p = Path(path)
    imu_file = p / IMU_FILE if p.is_dir() else p
    a = read_table(imu_file, 7, "KF-GINS IMU: time, dtheta x y z, dvel x y z")
    t = grid_from_ends(imu_file, a[:, 0])
    meta: dict[str, Any] = {"source": {"format": "kf-gins", "file": str(imu_file)}}
    truth_file = imu_file.parent / TRUTH_FILE
    if not truth_file.is_file():
        return _record(imu_file, ImuData.from_increments, t, a[:, 1:4], a[:, 4:7], meta)
    tt, lla, v_n, C_nb = read_truth(truth_file)
    dt = t[1] - t[0]
    first = 0 if abs(tt[0] - t[0]) <= UNIFORM_TOLERANCE * dt else 1
    if len(tt) != len(t) - first or np.any(np.abs(tt - t[first:]) > UNIFORM_TOLERANCE * dt):
        raise FormatError(
            f"{truth_file}: {len(tt)} rows from {float(tt[0])!r} to {float(tt[-1])!r} s; expected the grid points of "
            f"{imu_file} ({len(t)} from {float(t[0])!r} s, or {len(t) - 1} from {float(t[1])!r} s)"
        )
    if first:
        meta["note"] = (
            f"the first IMU interval (ending at {float(t[1])!r} s) is left out: {truth_file} has no truth before it"
        )
    n = len(tt) - 1
    nan = np.full((n, 3), np.nan)
    kw = {"pos": lla, "v_n": v_n, "C_nb": C_nb, "dtheta_true_b": nan, "dv_true_b": nan, "dyn_error": nan}
    return _record(
        imu_file,
        ImuData,
        t=tt,
        dtheta_b=a[first:, 1:4],
        dv_b=a[first:, 4:7],
        K_true=np.zeros((3, 0)),
        metadata=meta,
        **kw,
    )


def _record(path: Path, build, *args, **kw) -> ImuData:
    """``build(*args, **kw)`` with the record's own checks reported against ``path``."""
    try:
        return build(*args, **kw)
    except ValueError as exc:
        raise FormatError(f"{path}: {exc}") from None
