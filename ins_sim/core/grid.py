"""Chunks of a record on a uniform time grid: ``N + 1`` grid points ``t_0 .. t_N`` and the ``N``
intervals between them; consecutive chunks share their boundary point."""

from __future__ import annotations

import numpy as np


class UniformGrid:
    """The grid accessors shared by :class:`~ins_sim.core.motion.MotionChunk` and
    :class:`~ins_sim.core.imu_data.ImuData` (dataclasses with a field ``t`` (N+1,) s)."""

    t: np.ndarray

    @property
    def n_intervals(self) -> int:
        """Number of sample intervals ``N``."""
        return len(self.t) - 1

    @property
    def dt(self) -> float:
        """Grid spacing in s."""
        return float(self.t[1] - self.t[0])
