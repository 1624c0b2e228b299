"""Navigate a stream of motion chunks (or of measured increments aligned with them) and
compare with the truth they carry, chunk by chunk, in bounded memory."""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

from ins_sim.core.earth import EarthModel
from ins_sim.core.metrics import NavErrors, nav_errors
from ins_sim.core.motion import MotionChunk

from .mechanization import NavState, Strapdown

Increments = Callable[[MotionChunk], tuple[np.ndarray, np.ndarray]]


def _ideal(chunk: MotionChunk) -> tuple[np.ndarray, np.ndarray]:
    return chunk.dtheta_b, chunk.dv_b


def navigate_chunks(
    chunks: Iterable[MotionChunk],
    earth: EarthModel,
    coning: str = "two-sample",
    increments: Increments = _ideal,
    backend: str = "numba",
) -> NavErrors:
    """Free-inertial navigation from the true initial state along ``chunks``.

    ``increments(chunk)`` returns the ``(dtheta_b, dv_b)`` to navigate for that chunk (the
    exact ones by default: an error-free IMU). Errors are evaluated at every update epoch
    against the chunk's truth.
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
