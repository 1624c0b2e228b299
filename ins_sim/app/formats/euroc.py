"""EuRoC-style IMU CSV (the ``imu0/data.csv`` of the EuRoC MAV datasets, as ASL's dataset
format writes it)::

    #timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],
        a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]        (one line in the file)

one row per sample: the time stamp in integer nanoseconds, the angular rate of the sensor
frame S relative to inertial space in S (rad/s) and the specific force in S (m/s^2). Here S is
ins-sim's body frame ``b``, forward-right-down: no axis is changed (a consumer whose sensor
frame differs applies its own rotation).

Rates, not increments. A row is the interval ``t_{k-1} .. t_k``, stamped at its end ``t_k``,
with the mean rate over it: ``w = dtheta_b / dt`` and ``a = dv_b / dt`` (``dt`` the grid
step), so reading multiplies back by ``dt = (stamp_N - stamp_1) / (N - 1)``: increments read
back within a few units in the last place (relative 1e-15), stamps to the nearest ns. ``t_0 =
t_1 - dt`` (no row has it). Values are printed with ``%.17g``. The file carries no truth: the
record read has none (:meth:`~ins_sim.core.imu_data.ImuData.from_increments`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ins_sim.core.atomic import atomic_open
from ins_sim.core.imu_data import ImuData

from .common import FormatError, rates_of, read_table, record_from_rates

HEADER = (
    "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
    "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"
)


def write(imu: ImuData, path: str | Path) -> Path:
    """The CSV of ``imu`` at ``path`` (module docstring)."""
    p = Path(path)
    stamps, w, a = rates_of(imu)
    with atomic_open(p, "w") as fh:
        fh.write(HEADER + "\n")
        for s, row in zip(stamps, np.column_stack([w, a]), strict=True):
            fh.write(f"{s}," + ",".join(f"{v:.17g}" for v in row) + "\n")
    return p


def read(path: str | Path) -> ImuData:
    """The record of a EuRoC-style CSV (module docstring)."""
    p = Path(path)
    a = read_table(p, 7, "EuRoC IMU: timestamp ns, w x y z rad/s, a x y z m/s^2")
    stamps = a[:, 0]
    if np.any(stamps != np.rint(stamps)):
        k = int(np.flatnonzero(stamps != np.rint(stamps))[0])
        raise FormatError(f"{p}: timestamp {float(stamps[k])!r} of row {k + 1} is not an integer number of ns")
    return record_from_rates(
        p, stamps.astype(np.int64), a[:, 1:4], a[:, 4:7], {"source": {"format": "euroc", "file": str(p)}}
    )
