"""Regressors of the gyro output compensated for its own dynamic error: the fixed point.

The gyro output carries the dynamic error itself, ``omega (1 + |K1| (2 pi f)^2)`` for a tone,
so regressors estimated from the raw output (:mod:`compensation.regressors`) overstate
``omega_dot`` by the weighted ``(f/f_n)^2`` (4.7% on the lab-calibration tones, 28% at 20 Hz
with K x100) and bias K by as much. The compensator's regressors are therefore the fixed
point ``R = r(dtheta - R K)``: ``dtheta - R K`` are then the compensated increments.

Rigid model (linear in the increments): exact. The model gyro adds ``A omega'' dt`` to each
increment (:func:`rigid_dynamic_error_operator`); for a tone at ``W`` rad/sample that is
``-A (W/dt)^2`` times the increment, so ``dtheta_m = (I - (W/dt)^2 A) dtheta_true`` and the
compensated increments are ``dtheta_c = G_K * dtheta_m`` with ``G_K(W) = (I - (W/dt)^2 A)^-1``
up to Nyquist (:func:`rigid_compensation_kernel`, with ``W^2`` in a smooth periodic form,
:func:`smooth_w2`). For ``K1 < 0`` (the flexure lags,
docs/physics.md §2.1) ``1 + |K1| (2 pi f)^2 >= 1``: a two-sided low-pass with corner ``f_n``, well
conditioned. (Iterating ``R = r(dtheta - R K)`` diverges once ``|K| (2 pi f)^2 > 1`` inside
the differentiator's band, K x100 at 400 Hz; one step leaves ``(K (2 pi f)^2)^2``, 8% at 20 Hz
with K x100.) Flexible models (products of derivatives): the exact inverse of their K1 term
(linear, the same kernel), then their regressors from the compensated increments (one step
from the raw output instead overstates every rate in the products by ``1 + |K1| w^2``: 13x at
2 kHz for the tactical-grade missile).

Readout (:mod:`compensation.readout`): with a physics-mode gyro the increments are first
equalised for the stripping, each gyro's regressors come from its own differentiator (its
flexure's response within its band, 0 beyond) and the kernel inverts that model, so the fixed
point and the compensation stop at the band.

Sensitivity form ``R_eff``: how the compensated increments move with K. Differentiating
``(I + L_K) dtheta_c = dtheta`` gives ``d(dtheta_c)/dK_jq = -G_K * (e_j R[:, j, q])``, so a
residual coefficient error ``x`` leaves ``R_eff x`` in the output; for a tone ``R_eff = R /
(1 + |K| (2 pi f)^2)`` (0.78 R at 20 Hz with K x100, where using ``R`` would overstate the
information on K by 1.28^2). Kept in gyro ``j``'s own channel (the diagonal of ``G_K``; the
cross-channel part is of the order of K2, K3 / K1).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numba import njit

from .readout import IDEAL, ReadoutModel
from .regressors import _FIR, measured_regressors, rate_derivatives

#: FFT lengths tried for the kernel design, and the tail left out when it is cut (sum of |g_m|
#: beyond the cut, per unit increment: 1e-7 of a 5e-3 rad increment is 5e-10 rad, far below
#: a 1.2e-5 rad pulse)
_KERNEL_FFT = (256, 1024, 4096)
KERNEL_TAIL = 1e-7


def rigid_dynamic_error_operator(K: np.ndarray, gyro_axes_b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(A, h)``: the rigid model's estimated dynamic error as a linear filter of the increments.

    With the regressors of :func:`~compensation.regressors.measured_regressors` the error of
    gyro ``j`` over interval ``k`` is ``K_j . P_j (w1_(k+1) - w1_k)`` (``P_j`` its
    input/output/spin axes) and ``w1`` is the FIR ``c`` of the increments, so ``dyn_k = A
    sum_m h_m dtheta_(k+m)``, ``m = -L..L``, with ``A`` (3x3, row ``j`` = ``K_j^T P_j``) and
    ``h_m = (c_(m-1) - c_m) / dt^2``.
    """
    A = np.stack([np.asarray(K[j], dtype=float) @ np.asarray(gyro_axes_b[j], dtype=float) for j in range(3)])
    c = np.concatenate([[0.0], _FIR, [0.0]])  # c_(-L-1) .. c_L, zero outside the FIR
    return A, (c[:-1] - c[1:]) / dt**2


#: terms of the series for W^2 (:func:`smooth_w2`)
_W2_TERMS = 8


def smooth_w2(W: np.ndarray) -> np.ndarray:
    """``W^2`` as the truncated series ``(2 arcsin s)^2 = 2 sum_n (2 s)^(2n) / (n^2 C(2n, n))``,
    ``s = sin(W/2)``, ``n = 1.._W2_TERMS``: a trigonometric polynomial, so smooth and periodic.
    ``W^2`` itself has a kink at Nyquist that leaves the kernel a tail like ``1/m^2``; this one
    decays exponentially. Relative error below 5e-5 up to the regressors' passband (0.22 of
    the rate), where the series has converged; the rest of the band carries no motion."""
    s2 = np.sin(np.asarray(W, dtype=float) / 2.0) ** 2
    out = np.zeros_like(s2)
    for k in range(1, _W2_TERMS + 1):
        out += 2.0 * (4.0 * s2) ** k / (k * k * math.comb(2 * k, k))
    return out


@lru_cache(maxsize=8)
def _w2_grid(n: int) -> np.ndarray:
    return smooth_w2(2.0 * np.pi * np.fft.fftfreq(n))


def rigid_compensation_kernel(
    K: np.ndarray, gyro_axes_b: np.ndarray, dt: float, readout: ReadoutModel = IDEAL
) -> np.ndarray:
    """Convolution kernel ``g (2 G + 1, 3, 3)`` with ``dtheta_c[k] = sum_m g_m dtheta_m[k - m]``
    (module docstring), cut where the tail beyond ``G`` sums below ``KERNEL_TAIL``. With a
    physics ``readout`` gyro ``j``'s error is shaped by ``P_j``
    (:meth:`~compensation.readout.ReadoutModel.flexure_polynomial`: the flexure's response as a
    polynomial in ``sin^2(W/2)``), ``G_K(W) = (I - (W/dt)^2 diag(P(W)) A)^-1``: the exact
    inverse of the physical output within the band, smooth beyond it.

    Raises ValueError where ``I - (W/dt)^2 A`` comes near singular below Nyquist (an
    eigenvalue of ``A`` with ``(pi/dt)^2 Re(lambda) >= 1/2``: a K1 of the wrong sign, large
    enough to matter), or if the kernel has not decayed within a quarter of the longest
    design (a corner ``1/sqrt|K1|`` below ~1/500 of the rate)."""
    A = rigid_dynamic_error_operator(K, gyro_axes_b, dt)[0]
    worst = float(np.max(np.linalg.eigvals(A).real)) * (np.pi / dt) ** 2
    if worst >= 0.5:
        raise ValueError(
            f"rigid_compensation_kernel: K = {np.asarray(K).tolist()} makes I - (W/dt)^2 A near singular "
            f"below Nyquist ((pi/dt)^2 max Re eig(A) = {worst:.3g}, allowed < 0.5: K1 must be < 0)"
        )
    P = readout.flexure_polynomial(dt)
    for n in _KERNEL_FFT:  # the shortest design whose kernel has decayed within half its length
        L = _w2_grid(n)[:, None, None] * A[None]
        if P is not None:  # each gyro's row of A through its flexure
            s = np.sin(np.pi * np.fft.fftfreq(n)) ** 2
            L = L * (np.vander(s, P.shape[1], increasing=True) @ P.T)[:, :, None]
        g = np.fft.ifft(np.linalg.inv(np.eye(3)[None] - L / dt**2), axis=0).real
        mag = np.abs(g).max(axis=(1, 2))
        two_sided = mag[1 : n // 2] + mag[n - 1 : n // 2 : -1]  # |m| = 1 .. n/2-1
        tail = np.cumsum(two_sided[::-1])[::-1]  # sum over |m| >= index + 1
        if tail[n // 4] < KERNEL_TAIL:
            G = int(np.argmax(tail < KERNEL_TAIL))
            return np.ascontiguousarray(np.concatenate([g[n - G :], g[: G + 1]]))  # m = -G .. G
    raise ValueError(
        f"rigid_compensation_kernel: the kernel for K = {np.asarray(K).tolist()} does not decay within "
        f"{_KERNEL_FFT[-1] // 4} samples (|K1| / dt^2 = {np.abs(A).max() / dt**2:.3g})"
    )


@njit(cache=True)
def apply_kernel(x, g):
    """``y[k] = sum_m g_m x[k - m]`` (``g`` (2G+1, 3, 3), ``m = -G..G``) for the interior
    samples ``k = G .. N-G-1`` of ``x`` (N, 3)."""
    G = (g.shape[0] - 1) // 2
    n = x.shape[0] - 2 * G
    out = np.zeros((n, 3))
    for k in range(n):
        for i in range(2 * G + 1):
            xa = x[k + 2 * G - i]
            for a in range(3):
                out[k, a] += g[i, a, 0] * xa[0] + g[i, a, 1] * xa[1] + g[i, a, 2] * xa[2]
    return out


@njit(cache=True)
def apply_diagonal(R, g):
    """``R_eff[k, j, q] = sum_m g_m[j, j] R[k - m, j, q]`` for the interior samples of ``R`` (N, 3, p)."""
    G = (g.shape[0] - 1) // 2
    n = R.shape[0] - 2 * G
    p = R.shape[2]
    out = np.zeros((n, 3, p))
    for k in range(n):
        for i in range(2 * G + 1):
            for j in range(3):
                w = g[i, j, j]
                for q in range(p):
                    out[k, j, q] += w * R[k + 2 * G - i, j, q]
    return out


@lru_cache(maxsize=64)
def _cached_kernel(K_bytes: bytes, axes_bytes: bytes, dt: float, readout: ReadoutModel) -> np.ndarray:
    """:func:`rigid_compensation_kernel` memoised on its arguments (a filter reuses one K for
    every propagation step between two updates)."""
    K = np.frombuffer(K_bytes).reshape(3, -1)
    g = rigid_compensation_kernel(K, np.frombuffer(axes_bytes).reshape(3, 3, 3), dt, readout)
    g.setflags(write=False)
    return g


def compensated_regressors(
    kind: str, gyro_axes_b: np.ndarray, dtheta: np.ndarray, dt: float, K: np.ndarray, readout: ReadoutModel = IDEAL
) -> tuple[np.ndarray, np.ndarray]:
    """``(R, R_eff)``, both ``(N, 3, p)``: the fixed-point regressors of ``dtheta`` (the
    equalised output, :meth:`~compensation.readout.ReadoutModel.equalise`) for the coefficients
    ``K`` and their sensitivity form (module docstring), with the ``readout``'s differentiators
    (:meth:`~compensation.readout.ReadoutModel.differentiators`). Flexible models: the increments
    compensated by the exact inverse of their K1 term (the rigid kernel with K1 alone; the
    bending terms are ~1e-9 of it), then their regressors. Record ends are padded with their
    edge increments. Raises ValueError for a K1 of the unphysical sign."""
    dtheta = np.asarray(dtheta, dtype=float)
    axes = np.asarray(gyro_axes_b, dtype=float)
    K = np.asarray(K, dtype=float)
    if kind != "rigid":
        K_kernel = np.zeros((3, 3))
        K_kernel[:, 0] = K[:, 0]
    else:
        K_kernel = K
    g = _cached_kernel(np.ascontiguousarray(K_kernel).tobytes(), axes.tobytes(), float(dt), readout)
    G = (len(g) - 1) // 2
    comp = apply_kernel(np.pad(dtheta, ((G, G), (0, 0)), mode="edge"), g)
    taps = readout.differentiators(dt)
    if kind != "rigid":
        R = measured_regressors(kind, axes, comp, dt, taps)
    elif taps is None:
        w1 = rate_derivatives(comp, dt)[0]
        # rigid identifiable regressors: gyro j's input/output/spin components of Delta w1
        R = np.einsum("jab,nb->nja", axes, np.diff(w1, axis=0))
    else:  # each gyro's own differentiator
        R = np.stack(
            [
                np.einsum("ab,nb->na", axes[j], np.diff(rate_derivatives(comp, dt, c)[0], axis=0))
                for j, c in enumerate(taps)
            ],
            axis=1,
        )
    return R, apply_diagonal(np.pad(R, ((G, G), (0, 0), (0, 0)), mode="edge"), g)
