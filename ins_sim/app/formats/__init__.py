"""IMU records in other programs' formats: export an ins-sim record, and read one back (or a
recorded or externally simulated one) into :class:`~ins_sim.core.imu_data.ImuData`.

=============  ===========================================  ===============================
format         what is written / read                       module
=============  ===========================================  ===============================
``ins-sim``    the documented ``.npz`` (ImuData.save/load)  :mod:`ins_sim.core.imu_data`
``kf-gins``    KF-GINS / OB_GINS text files in a folder:    :mod:`.kf_gins`
               ``imu.txt``, ``truth.nav``, ``gnss.txt``
``euroc``      EuRoC-style ``data.csv``: rates, ns stamps   :mod:`.euroc`
``rosbag2``    a ROS 2 bag of ``sensor_msgs/msg/Imu``       :mod:`.rosbag2`
=============  ===========================================  ===============================

Units, frames and the time convention of each are in its module docstring and in the
README's "Data formats" section. Every reader raises :class:`FormatError` naming the file, the
line or field, the value and the rule.
"""

from __future__ import annotations

from pathlib import Path

from ins_sim.core.imu_data import ImuData

from . import euroc, kf_gins, rosbag2
from .common import FormatError

#: The formats of ``--format`` (``ins-sim export`` writes every one but ``ins-sim``).
FORMATS = ("ins-sim", "kf-gins", "euroc", "rosbag2")
EXPORT_FORMATS = FORMATS[1:]

__all__ = ["EXPORT_FORMATS", "FORMATS", "FormatError", "read_imu", "write_imu"]


def read_imu(path: str | Path, fmt: str = "ins-sim") -> ImuData:
    """The record at ``path`` in format ``fmt`` (:data:`FORMATS`)."""
    if fmt == "ins-sim":
        return ImuData.load(path)
    if fmt == "kf-gins":
        return kf_gins.read(path)
    if fmt == "euroc":
        return euroc.read(path)
    if fmt == "rosbag2":
        return rosbag2.read(path)
    raise FormatError(f"format {fmt!r}: allowed {', '.join(FORMATS)}")


def write_imu(imu: ImuData, path: str | Path, fmt: str, measurements: list | None = None) -> list[Path]:
    """Write ``imu`` at ``path`` in format ``fmt`` (:data:`EXPORT_FORMATS`); ``measurements``
    (GNSS positions) go to the formats that carry them (``kf-gins``). Returns the files written."""
    if fmt == "kf-gins":
        return kf_gins.write(imu, path, measurements or [])
    if fmt == "euroc":
        return [euroc.write(imu, path)]
    if fmt == "rosbag2":
        return [rosbag2.write(imu, path)]
    raise FormatError(f"export format {fmt!r}: allowed {', '.join(EXPORT_FORMATS)}")
