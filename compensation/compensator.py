"""The compensator: gyro and accelerometer outputs corrected with estimated (or true) sensor
errors and dynamic-error coefficients.

Full form (:func:`compensate`): ``dtheta_c = (I + M)^-1 (dtheta_m - b_g dt - R K)``,
``dv_c = dv_m - b_a dt`` with the gyro error matrix ``M`` (scale factors on the diagonal, axis
misalignments off it), biases ``b_g, b_a`` and the dynamic-error regressors ``R (N, 3, p)``
times the coefficients ``K (3, p)``. Dynamic error only (:func:`compensate_dynamic_error`):
``dtheta_m - R(K) K`` with ``R(K)`` the regressors of the output compensated for its own
dynamic error (:func:`output_regressors`, the fixed point of docs/physics.md §6.4), the same
function of ``K`` whichever coefficients are applied.
"""

from __future__ import annotations

import numpy as np

from ins_sim.sensors.geometry import NOMINAL_GYRO_AXES

from .fixed_point import compensated_regressors
from .readout import IDEAL, ReadoutModel
from .regressors import measured_regressors

#: Intervals of output a compensated interval depends on after it (and before it): the
#: regressors' differentiator reads ``FIR_HALF_LENGTH`` (16) increments either side and the
#: rigid compensation kernel up to 64 more (K x100 at 400 Hz: 27); a physics readout adds its
#: equaliser (24) to a kernel of a few taps (K x1)
#: (:mod:`compensation.readout`); at a record's ends all repeat the nearest interior value. A
#: record must extend this far past every interval whose compensated output is scored.
LOOK_AHEAD_INTERVALS = 64


def compensate(
    dtheta: np.ndarray,
    dv: np.ndarray,
    dt: float,
    b_g: np.ndarray,
    b_a: np.ndarray,
    M: np.ndarray,
    K: np.ndarray,
    R: np.ndarray | None,
    R_eff: np.ndarray | None = None,
    K_lin: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The compensator: ``((I + M)^-1 (dtheta - b_g dt - R K), dv - b_a dt)`` (:mod:`compensation.ekf`).

    ``M`` is the 3x3 gyro error matrix, ``R`` ``(N, 3, p)`` and ``K`` ``(3, p)``; R/K may be empty.
    With ``R_eff`` and ``K_lin``: ``R`` are the fixed-point regressors for ``K_lin`` and
    ``R_eff`` their sensitivity form (:func:`~compensation.fixed_point.compensated_regressors`);
    the dynamic term is then the first-order expansion of ``R(K) K`` about ``K_lin``,
    ``R K_lin + R_eff (K - K_lin) = R K + (R_eff - R)(K - K_lin)`` (``d(R(K) K)/dK = R_eff``), the
    fixed point for ``K`` up to ``(|K - K_lin| (2 pi f)^2)^2``.
    """
    dyn = np.einsum("njp,jp->nj", R, K) if R is not None and K.size else 0.0
    if R_eff is not None and K.size:
        dyn = dyn + np.einsum("njp,jp->nj", R_eff - R, K - K_lin)
    return (dtheta - b_g * dt - dyn) @ np.linalg.inv(np.eye(3) + M).T, dv - b_a * dt


def output_regressors(
    kind: str, dtheta: np.ndarray, dt: float, K: np.ndarray, readout: ReadoutModel = IDEAL
) -> np.ndarray:
    """Regressors of the measured increments compensated for their own dynamic error ``K``
    (:func:`compensation.fixed_point.compensated_regressors`, nominal gyro axes), so that
    ``dtheta - R K`` is what a compensator with coefficients ``K`` outputs: the same function
    of K for the true and the estimated coefficients, so the free-inertial variants differ only
    in K. Regressors from the raw output instead would carry the output's own dynamic error,
    ``a (f/f_n)^2`` of the motion (28% at 20 Hz with K x100), and compensating with the *true*
    K through them injects more error than it removes in several amplified scenarios. A rigid
    K of the unphysical sign (an estimate) has no inverse: raw-output regressors then. With a
    physics ``readout`` ``dtheta`` must be the equalised output
    (:meth:`~compensation.readout.ReadoutModel.equalise`) and the regressors stop at its band."""
    axes = np.asarray(NOMINAL_GYRO_AXES)
    try:
        return compensated_regressors(kind, axes, dtheta, dt, K, readout)[0]
    except ValueError:
        return measured_regressors(kind, axes, dtheta, dt, readout.differentiators(dt))


def compensate_dynamic_error(
    kind: str, dtheta_b: np.ndarray, dt: float, K: np.ndarray, readout: ReadoutModel = IDEAL
) -> np.ndarray:
    """``E dtheta_b - R(K) K`` (module docstring): the gyro output (equalised for a physics
    ``readout``, :meth:`~compensation.readout.ReadoutModel.equalise`) with the dynamic error of
    the coefficients ``K`` (3, p) of model ``kind`` removed within the readout's band; a
    record's first and last ``FIR_HALF_LENGTH`` intervals take the nearest interior regressors
    (give a record wider than the part that is used)."""
    y = readout.equalise(dtheta_b, dt)
    return y - np.einsum("njp,jp->nj", output_regressors(kind, y, dt, K, readout), K)
