"""The navigation state at one epoch and the navigation output at many: the one state type that
the strapdown, the estimators and the application share."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_EYE3 = np.eye(3)


@dataclass(frozen=True)
class NavState:
    """Navigation state at one epoch.

    ``t`` s; ``pos`` (3,) lla (rad, rad, m) on WGS-84 or NED metres on the flat Earth;
    ``v_n`` (3,) m/s relative to the Earth in NED; ``C_nb`` (3, 3) attitude (``v_n = C_nb v_b``),
    orthonormal to 1e-9 with determinant +1.
    """

    t: float
    pos: np.ndarray
    v_n: np.ndarray
    C_nb: np.ndarray

    @classmethod
    def unchecked(cls, t: float, pos: np.ndarray, v_n: np.ndarray, C_nb: np.ndarray) -> NavState:
        """A state of arrays the strapdown itself produced (finite, orthonormal ``C_nb``), taken as
        they are: no checks and no copies (the estimators' per-update reads of their own state)."""
        state = object.__new__(cls)
        for name, value in (("t", float(t)), ("pos", pos), ("v_n", v_n), ("C_nb", C_nb)):
            object.__setattr__(state, name, value)
        return state

    def __post_init__(self) -> None:
        t = float(self.t)
        if not math.isfinite(t):
            raise ValueError(f"NavState.t = {self.t!r}: must be finite")
        object.__setattr__(self, "t", t)
        for name, shape in (("pos", (3,)), ("v_n", (3,)), ("C_nb", (3, 3))):
            arr = np.array(getattr(self, name), dtype=float)
            if arr.shape != shape:
                raise ValueError(f"NavState.{name} has shape {arr.shape}: expected {shape}")
            if not math.isfinite(arr.sum()):  # a NaN or an infinity anywhere makes the sum non-finite
                raise ValueError(f"NavState.{name} = {arr.tolist()}: all entries must be finite")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        c = self.C_nb
        ortho = float(np.abs(c @ c.T - _EYE3).max())
        (a, b, d), (e, f, g), (h, i, j) = c.tolist()
        det = a * (f * j - g * i) - b * (e * j - g * h) + d * (e * i - f * h)
        if ortho > 1e-9 or det < 0.0:
            raise ValueError(
                f"NavState.C_nb is not a rotation matrix (max |C C^T - I| = {ortho:.3g}, "
                f"det = {det:.6g}): need orthonormal to 1e-9 with det +1"
            )


@dataclass(frozen=True)
class NavSolution:
    """Navigation output at ``K`` epochs: ``t`` (K,), ``pos`` (K, 3), ``v_n`` (K, 3), ``C_nb`` (K, 3, 3)."""

    t: np.ndarray
    pos: np.ndarray
    v_n: np.ndarray
    C_nb: np.ndarray

    def __len__(self) -> int:
        return len(self.t)
