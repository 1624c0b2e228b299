"""The kinematic truth of a body on a uniform time grid: the hand-off between motion and sensors.

``trajectories`` produces :class:`MotionChunk` objects; ``ins_sim.sensors`` consumes them
chunk by chunk (carrying their own state across chunks) and never imports ``trajectories``.

A chunk covers the grid points ``t_0 .. t_N`` (``N + 1`` points) and the ``N`` intervals
between them. Consecutive chunks share their boundary point: chunk ``k+1`` starts at the
last time of chunk ``k``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .grid import UniformGrid


@dataclass(frozen=True)
class MotionChunk(UniformGrid):
    """Truth on a grid of ``N + 1`` points, SI units, body frame ``b`` = forward-right-down.

    Attributes
    ----------
    t : (N+1,) s
    pos : (N+1, 3)
        ``lla`` (rad, rad, m) on WGS-84, NED metres on the flat Earth.
    v_n : (N+1, 3) m/s, velocity relative to the Earth in NED.
    C_nb : (N+1, 3, 3) attitude, ``v_n = C_nb @ v_b``.
    omega_ib_b : (N+1, 3) rad/s, inertial angular rate in body axes.
    omega_dot_ib_b, omega_ddot_ib_b, omega_dddot_ib_b : (N+1, 3)
        Its first, second and third time derivatives (rad/s^2, rad/s^3, rad/s^4), taken
        in the body frame (component-wise derivatives of ``omega_ib_b``).
    f_b : (N+1, 3) m/s^2, specific force in body axes.
    dtheta_b : (N, 3) rad, ``integral of omega_ib_b dt`` over each interval.
    dv_b : (N, 3) m/s, ``integral of f_b dt`` over each interval (body frame, no rotation
        compensation: what an ideal accelerometer triad integrates).
    """

    t: np.ndarray
    pos: np.ndarray
    v_n: np.ndarray
    C_nb: np.ndarray
    omega_ib_b: np.ndarray
    omega_dot_ib_b: np.ndarray
    omega_ddot_ib_b: np.ndarray
    omega_dddot_ib_b: np.ndarray
    f_b: np.ndarray
    dtheta_b: np.ndarray
    dv_b: np.ndarray
