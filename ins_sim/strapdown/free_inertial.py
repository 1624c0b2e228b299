"""Navigate a stream of chunks that carry their truth (:class:`~ins_sim.core.motion.MotionChunk`
or :class:`~ins_sim.core.imu_data.ImuData`), with their exact or measured increments, and
compare with that truth, chunk by chunk, in bounded memory."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Protocol

import numpy as np

from ins_sim.core.earth import EarthModel
from ins_sim.core.metrics import NavErrors, nav_errors
from ins_sim.core.nav_state import NavState

from .mechanization import Strapdown


class TruthChunk(Protocol):
    """A chunk on a uniform grid with its true navigation state at the grid points."""

    @property
    def t(self) -> np.ndarray: ...
    @property
    def pos(self) -> np.ndarray: ...
    @property
    def v_n(self) -> np.ndarray: ...
    @property
    def C_nb(self) -> np.ndarray: ...
    @property
    def dt(self) -> float: ...
    @property
    def dtheta_b(self) -> np.ndarray: ...
    @property
    def dv_b(self) -> np.ndarray: ...


Increments = Callable[[TruthChunk], tuple[np.ndarray, np.ndarray]]


def _own(chunk: TruthChunk) -> tuple[np.ndarray, np.ndarray]:
    return chunk.dtheta_b, chunk.dv_b


def navigate_chunks(
    chunks: Iterable[TruthChunk],
    earth: EarthModel,
    coning: str = "two-sample",
    increments: Increments = _own,
    backend: str = "numba",
) -> NavErrors:
    """Free-inertial navigation from the true initial state along ``chunks``.

    ``increments(chunk)`` returns the ``(dtheta_b, dv_b)`` to navigate for that chunk (by
    default the chunk's own: exact for a motion chunk, measured for IMU data). Errors are
    evaluated at every update epoch, the first included, against the chunk's truth.
    """
    sd = None
    parts = []
    for ch in chunks:
        if sd is None:
            sd = Strapdown(NavState(ch.t[0], ch.pos[0], ch.v_n[0], ch.C_nb[0]), ch.dt, earth, coning, backend)
            parts.append(
                nav_errors(ch.t[:1], ch.pos[:1], ch.v_n[:1], ch.C_nb[:1], ch.pos[:1], ch.v_n[:1], ch.C_nb[:1], earth)
            )
        dtheta, dv = increments(ch)
        sol = sd.run(dtheta, dv)
        if len(sol) == 0:
            continue
        idx = np.rint((sol.t - ch.t[0]) / ch.dt).astype(int)
        parts.append(nav_errors(sol.t, sol.pos, sol.v_n, sol.C_nb, ch.pos[idx], ch.v_n[idx], ch.C_nb[idx], earth))
    if sd is None:
        raise ValueError("navigate_chunks: no motion chunks given")
    return NavErrors.concatenate(parts)


def navigate_record(
    record: TruthChunk, dtheta_b: np.ndarray, dv_b: np.ndarray, earth: EarthModel, coning: str = "two-sample"
) -> NavErrors:
    """:func:`navigate_chunks` of one record with the increments ``dtheta_b``, ``dv_b`` (N, 3)."""
    return navigate_chunks([record], earth, coning, lambda _chunk: (dtheta_b, dv_b))
