"""``ImuData``: the triad's output stream (increments) with the truth needed to evaluate it.

A chunk covers the grid points ``t_0 .. t_N`` and the ``N`` intervals between them, like
:class:`ins_sim.core.motion.MotionChunk`; consecutive chunks share their boundary point.

File format (``.npz``, written by :meth:`ImuData.save`, read by :meth:`ImuData.load`;
``numpy.load(path, allow_pickle=False)`` reads it too). Arrays, SI units:

=================  ============  ====================================================
key                shape         meaning
=================  ============  ====================================================
``t``              (N+1,)        grid times, s
``dtheta_b``       (N, 3)        measured angle increments, rad (gyro x, y, z outputs)
``dv_b``           (N, 3)        measured velocity increments, m/s (accel x, y, z)
``pos``            (N+1, 3)      true position (lla rad, rad, m, or flat-Earth NED m)
``v_n``            (N+1, 3)      true velocity, NED, m/s
``C_nb``           (N+1, 3, 3)   true attitude
``dtheta_true_b``  (N, 3)        exact body-frame angle increments, rad
``dv_true_b``      (N, 3)        exact body-frame velocity increments, m/s
``dyn_error``      (N, 3)        true dynamic error of each gyro per interval, rad
                                 (model mode: the analytic model's; physics mode:
                                 the increment of the case-driven flexure angle)
``K_true``         (3, p)        true dynamic-error coefficients per gyro, identifiable set
``metadata_json``  ()            UTF-8 JSON string: ``format`` ("ins-sim-imu"),
                                 ``format_version``, ``config`` (sensor config dict),
                                 ``seed``, ``versions``, ``dynamic_error_model``,
                                 ``K_names``, ``sensor_truth`` (turn-on biases ...) and
                                 anything else the producer adds
=================  ============  ====================================================

The file is written to a temporary name in the target directory and moved into place with
``os.replace``, so a reader never sees a partial file.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import atomic_open
from .grid import UniformGrid

FORMAT = "ins-sim-imu"
FORMAT_VERSION = 2
_POINT_KEYS = ("t", "pos", "v_n", "C_nb")
_INTERVAL_KEYS = ("dtheta_b", "dv_b", "dtheta_true_b", "dv_true_b", "dyn_error")


@dataclass(frozen=True)
class ImuData(UniformGrid):
    """Measured increments plus truth; see the module docstring for shapes and units."""

    t: np.ndarray
    dtheta_b: np.ndarray
    dv_b: np.ndarray
    pos: np.ndarray
    v_n: np.ndarray
    C_nb: np.ndarray
    dtheta_true_b: np.ndarray
    dv_true_b: np.ndarray
    dyn_error: np.ndarray
    K_true: np.ndarray
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.t) - 1
        if n < 0:
            raise ValueError("ImuData.t must hold at least one grid point")
        for k in _POINT_KEYS:
            if len(getattr(self, k)) != n + 1:
                raise ValueError(f"ImuData.{k} has {len(getattr(self, k))} rows, expected {n + 1} (grid points)")
        for k in _INTERVAL_KEYS:
            if getattr(self, k).shape != (n, 3):
                raise ValueError(f"ImuData.{k} has shape {getattr(self, k).shape}, expected ({n}, 3)")
        if np.asarray(self.K_true).ndim != 2 or len(self.K_true) != 3:
            raise ValueError(f"ImuData.K_true has shape {np.shape(self.K_true)}, expected (3, p)")

    def slice(self, start: int, stop: int) -> ImuData:
        """Intervals ``start .. stop-1`` (grid points ``start .. stop``), as views."""
        if not 0 <= start < stop <= self.n_intervals:
            raise ValueError(f"slice [{start}, {stop}) is outside [0, {self.n_intervals})")
        kw = {k: getattr(self, k)[start : stop + 1] for k in _POINT_KEYS}
        kw.update({k: getattr(self, k)[start:stop] for k in _INTERVAL_KEYS})
        return replace(self, **kw)

    def iter_chunks(self, n_intervals: int) -> Iterator[ImuData]:
        """Consecutive chunks of ``n_intervals`` intervals (the last one may be shorter)."""
        if n_intervals < 1:
            raise ValueError(f"n_intervals = {n_intervals} must be >= 1")
        for start in range(0, self.n_intervals, n_intervals):
            yield self.slice(start, min(start + n_intervals, self.n_intervals))

    @staticmethod
    def concatenate(chunks: Iterable[ImuData]) -> ImuData:
        """Join consecutive chunks (each starting at the previous one's last grid point);
        the metadata and ``K_true`` of the first chunk are kept."""
        chunks = list(chunks)
        if not chunks:
            raise ValueError("ImuData.concatenate needs at least one chunk")
        for a, b in itertools.pairwise(chunks):
            if b.t[0] != a.t[-1]:
                raise ValueError(
                    f"chunks are not consecutive: one ends at t={a.t[-1]!r}, the next starts at t={b.t[0]!r}"
                )
        kw: dict[str, Any] = {
            k: np.concatenate([getattr(chunks[0], k)] + [getattr(c, k)[1:] for c in chunks[1:]]) for k in _POINT_KEYS
        }
        kw.update({k: np.concatenate([getattr(c, k) for c in chunks]) for k in _INTERVAL_KEYS})
        return replace(chunks[0], **kw)

    def save(self, path: str | Path) -> Path:
        """Write the documented ``.npz`` atomically (:func:`~ins_sim.core.atomic.atomic_open`)."""
        path = Path(path)
        meta = {"format": FORMAT, "format_version": FORMAT_VERSION, **self.metadata}
        arrays: dict[str, Any] = {
            f.name: np.asarray(getattr(self, f.name)) for f in fields(self) if f.name != "metadata"
        }
        arrays["metadata_json"] = np.array(json.dumps(meta, sort_keys=True))
        with atomic_open(path, "wb") as fh:
            np.savez(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> ImuData:
        """Read a file written by :meth:`save` (checks the format tag and version)."""
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["metadata_json"]))
            if meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
                raise ValueError(
                    f"{path}: format={meta.get('format')!r} version={meta.get('format_version')!r}, "
                    f"expected {FORMAT!r} version {FORMAT_VERSION}"
                )
            kw = {f.name: z[f.name] for f in fields(cls) if f.name != "metadata"}
        meta.pop("format")
        meta.pop("format_version")
        return cls(metadata=meta, **kw)
