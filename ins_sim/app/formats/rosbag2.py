"""ROS 2 bags of ``sensor_msgs/msg/Imu`` (written and read with ``rosbags``, pure Python; SQLite3
storage, bag format version 8, the Humble message definitions).

Frame. ROS REP 103: a body frame is x forward, y left, z up (FLU); ins-sim's body frame is
forward-right-down (FRD). The two differ by a rotation of pi about x: ``v_FLU = (x, -y, -z)``
of ``v_FRD``. The writer converts, so the bag follows REP 103, and the reader converts back.
``header.frame_id`` is ``"imu_link"`` (REP 105's name for the IMU's frame).

Content. One message per sample on topic ``/imu``: the interval ``t_{k-1} .. t_k`` stamped at
its end (``header.stamp`` and the bag time stamp, integer ns), ``angular_velocity`` its mean
rate ``dtheta / dt`` (rad/s), ``linear_acceleration`` its mean specific force ``dv / dt``
(m/s^2; REP 145: specific force, gravity not removed); no orientation
(``orientation_covariance[0] = -1``, as sensor_msgs/Imu specifies), the other covariances zero
(unknown). Reading multiplies back by ``dt = (stamp_N - stamp_1) / (N - 1)`` (increments
within a few units in the last place, stamps to the nearest ns) and gives a record without
truth. A bag is a folder: the writer builds it under a temporary name beside ``path`` and
renames it into place (a reader never sees a partial bag; ``path`` must not exist).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader, Writer
from rosbags.typesys import Stores, get_typestore

from ins_sim.core.imu_data import ImuData

from .common import FormatError, rates_of, record_from_rates

TOPIC = "/imu"
FRAME_ID = "imu_link"
MSGTYPE = "sensor_msgs/msg/Imu"
#: FRD -> FLU (and back): a rotation of pi about x.
FRD_TO_FLU = np.array([1.0, -1.0, -1.0])


def _typestore():
    return get_typestore(Stores.ROS2_HUMBLE)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write(imu: ImuData, path: str | Path, topic: str = TOPIC) -> Path:
    """The bag of ``imu`` at ``path`` (module docstring)."""
    p = Path(path)
    if p.exists():
        raise FormatError(f"{p}: exists; a ROS 2 bag is a new folder (remove it or choose another --out)")
    ts = _typestore()
    Imu = ts.types[MSGTYPE]
    Header, Time, Vector3, Quaternion = (
        ts.types[n]
        for n in (
            "std_msgs/msg/Header",
            "builtin_interfaces/msg/Time",
            "geometry_msgs/msg/Vector3",
            "geometry_msgs/msg/Quaternion",
        )
    )
    stamps, w, a = rates_of(imu)
    w, a = w * FRD_TO_FLU, a * FRD_TO_FLU
    no_orientation = np.zeros(9)
    no_orientation[0] = -1.0
    tmp = Path(tempfile.mkdtemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp"))
    try:
        bag = tmp / "bag"
        with Writer(bag, version=8) as writer:
            conn = writer.add_connection(topic, MSGTYPE, typestore=ts)
            for k, s in enumerate(stamps):
                sec, nsec = divmod(int(s), 1_000_000_000)
                msg = Imu(
                    header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=FRAME_ID),
                    orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=no_orientation,
                    angular_velocity=Vector3(x=w[k, 0], y=w[k, 1], z=w[k, 2]),
                    angular_velocity_covariance=np.zeros(9),
                    linear_acceleration=Vector3(x=a[k, 0], y=a[k, 1], z=a[k, 2]),
                    linear_acceleration_covariance=np.zeros(9),
                )
                writer.write(conn, int(s), ts.serialize_cdr(msg, MSGTYPE))
        mode = 0o777 & ~_umask()
        os.chmod(bag, mode)
        for f in bag.iterdir():
            os.chmod(f, 0o666 & ~_umask())
        os.replace(bag, p)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return p


def read(path: str | Path, topic: str | None = None) -> ImuData:
    """The record of the ``sensor_msgs/msg/Imu`` messages of a bag (module docstring); ``topic``
    picks one when the bag has several IMU topics."""
    p = Path(path)
    if not p.is_dir():
        raise FormatError(f"{p}: not a ROS 2 bag (a bag is a folder with metadata.yaml)")
    ts = _typestore()
    try:
        with Reader(p) as reader:
            conns = [c for c in reader.connections if c.msgtype == MSGTYPE and (topic is None or c.topic == topic)]
            topics = sorted({c.topic for c in conns})
            if len(topics) != 1:
                raise FormatError(
                    f"{p}: {len(topics)} topics of {MSGTYPE} ({', '.join(topics) or 'none'}"
                    f"{'' if topic is None else f', asked for {topic!r}'}); expected one"
                )
            stamps, w, a = [], [], []
            for conn, _, raw in reader.messages(connections=conns):
                m = ts.deserialize_cdr(raw, conn.msgtype)
                stamps.append(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
                w.append((m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z))
                a.append((m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z))
    except FormatError:
        raise
    except Exception as exc:  # rosbags' own errors: a damaged or foreign folder
        raise FormatError(f"{p}: not a readable ROS 2 bag ({type(exc).__name__}: {exc})") from None
    meta = {"source": {"format": "rosbag2", "file": str(p), "topic": topics[0]}}
    return record_from_rates(
        p, np.array(stamps, dtype=np.int64), np.array(w) * FRD_TO_FLU, np.array(a) * FRD_TO_FLU, meta
    )
