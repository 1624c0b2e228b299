"""Dynamic-error regressors estimated from the gyros' own output (no truth).

The analytic models (:mod:`ins_sim.sensors.dynamic_error`) need the case angular
acceleration ``w1``, jerk ``w2`` and snap ``w3`` of each gyro at the grid points. An honest
estimator has only the measured increments ``dtheta_k`` (rad per interval ``k``), so:

- ``w1(t_k)`` comes from a band-limited least-squares differentiator over the ``2L``
  increments around ``t_k`` (skipping the two next to it) (:func:`_design_differentiator`): gain 1 to ~1e-4 up to
  ``FIR_PASS`` of the sample rate, and suppression of quantization noise above
  ``FIR_STOP``. (The plain central difference ``(dtheta_k - dtheta_{k-1})/dt^2`` has gain
  ``sinc^2(pi f/f_s)``: -19% at a quarter of the rate, which biases K by as much.)
- ``w2(t_k) = (w1(t_{k+1}) - w1(t_{k-1})) / (2 dt)``,
  ``w3(t_k) = (w1(t_{k+1}) - 2 w1(t_k) + w1(t_{k-1})) / dt^2`` (used by the flexible models only);
- at the two ends of a record (``L`` samples) the nearest interior value is repeated.

The rigid model's interval regressor is then ``Delta w1`` over the interval: one derivative
less than the rate form needs (PHYSICS.md §5). The estimate needs ``L`` samples of
look-ahead (16 ms at 1 kHz), so the EKF computes regressors over the record before filtering.
Above ``FIR_PASS`` the estimate rolls off: run vibration calibrations at a nav rate of at
least ~5x the highest vibration frequency. ``truth_regressors`` gives the same regressors
from the exact derivatives, for ablation studies only.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from ins_sim.sensors import dynamic_error as de
from ins_sim.sensors.triad import project_ios

#: Half-length L of the band-limited differentiator (2L increments per estimate).
FIR_HALF_LENGTH = 16
#: Passband and stopband edges as fractions of the sample rate.
FIR_PASS, FIR_STOP = 0.22, 0.36


def _design_differentiator(L: int, f_pass: float, f_stop: float) -> np.ndarray:
    """Antisymmetric FIR ``c`` (2L taps, ``i = -L .. L-1``) with ``sum_i c_i dtheta_{k+i} ~ omega_dot(t_k)``
    for unit ``dt``.

    For a tone ``e^{jWt}`` the increments are ``dtheta_{k+i} = e^{jW t_k} e^{jW(i+1/2)} sinc(W/2)``,
    so the gain relative to ``omega_dot`` is ``2 sum_{i>=0} c_i sin(W(i+1/2)) sinc(W/2) / W``.
    Weighted least squares: 1 on ``[0, f_pass]``, 0 (weight 0.1) on ``[f_stop, 1/2]``.

    The two taps next to ``t_k`` are held at zero: the quantization error of the integrated
    angle at ``t_k``, ``e_k``, enters ``sum_i c_i dtheta_{k+i}`` with weight ``c_{-1} - c_0``; with
    it nonzero the regressor correlates with the attitude error an aiding update sees at
    ``t_k`` (errors in variables), which biased K by several percent in a lab calibration.
    """
    f = np.concatenate([np.linspace(1e-4, f_pass, 200), np.linspace(f_stop, 0.5, 200)])
    W = 2 * np.pi * f
    target = np.concatenate([np.ones(200), np.zeros(200)])
    weight = np.concatenate([np.ones(200), np.full(200, 0.1)])
    i = np.arange(1, L)
    A = 2 * np.sin(np.outer(W, i + 0.5)) * (np.sinc(W / (2 * np.pi)) / W)[:, None]
    half = np.concatenate([[0.0], np.linalg.lstsq(A * weight[:, None], target * weight, rcond=None)[0]])
    return np.concatenate([-half[::-1], half])


_FIR = _design_differentiator(FIR_HALF_LENGTH, FIR_PASS, FIR_STOP)


def differentiator_gain(f_over_fs: np.ndarray) -> np.ndarray:
    """Gain of the ``w1`` estimate relative to the true ``omega_dot`` at ``f / f_s``."""
    W = 2 * np.pi * np.asarray(f_over_fs, dtype=float)
    half = _FIR[FIR_HALF_LENGTH:]
    return 2 * (np.sin(np.outer(W, np.arange(FIR_HALF_LENGTH) + 0.5)) @ half) * np.sinc(W / (2 * np.pi)) / W


def rate_derivatives(dtheta: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(w1, w2, w3)`` at the ``N+1`` grid points from ``N`` increments (module docstring)."""
    dtheta = np.asarray(dtheta, dtype=float)
    n = len(dtheta)
    L = FIR_HALF_LENGTH
    if n < 2 * L + 2:
        raise ValueError(f"rate_derivatives needs at least {2 * L + 2} increments, got {n}")
    w1 = np.empty((n + 1, 3))
    for a in range(3):  # grid point k uses increments k-L .. k+L-1
        w1[L:n - L + 1, a] = np.correlate(dtheta[:, a], _FIR, mode="valid") / dt**2
    w1[:L], w1[n - L + 1:] = w1[L], w1[n - L]
    w2 = np.empty_like(w1)
    w2[1:n] = (w1[2:] - w1[:-2]) / (2 * dt)
    w2[0], w2[n] = w2[1], w2[n - 1]
    w3 = np.empty_like(w1)
    w3[1:n] = (w1[2:] - 2 * w1[1:n] + w1[:-2]) / dt**2
    w3[0], w3[n] = w3[1], w3[n - 1]
    return w1, w2, w3


def gyro_regressors(kind: str, gyro_axes_b: np.ndarray, w1_b: np.ndarray, w2_b: np.ndarray,
                    w3_b: np.ndarray, dt: float) -> np.ndarray:
    """Identifiable increment regressors ``(N, 3, p)``: interval ``k``, gyro ``j``, coefficient.

    The increment error of gyro ``j`` over interval ``k`` is ``R[k, j] @ K[j]`` (rad).
    """
    out = []
    for j in range(3):
        axes = gyro_axes_b[j]
        out.append(de.identifiable_increment_regressors(
            kind, project_ios(axes, w1_b), project_ios(axes, w2_b), project_ios(axes, w3_b), dt))
    return np.stack(out, axis=1)


def measured_regressors(kind: str, gyro_axes_b: np.ndarray, dtheta: np.ndarray, dt: float) -> np.ndarray:
    """Regressors from the measured increments (the estimator's honest input).

    The gyro outputs are treated as body-axis increments (nominal geometry): the navigator
    does not know the small axis misalignments.
    """
    w1, w2, w3 = rate_derivatives(dtheta, dt)
    return gyro_regressors(kind, gyro_axes_b, w1, w2, w3, dt)


def truth_regressors(kind: str, gyro_axes_b: np.ndarray, omega_dot_b: np.ndarray, omega_ddot_b: np.ndarray,
                     omega_dddot_b: np.ndarray, dt: float) -> np.ndarray:
    """Regressors from exact derivatives at the grid points (ablation only)."""
    return gyro_regressors(kind, gyro_axes_b, omega_dot_b, omega_ddot_b, omega_dddot_b, dt)



# ---------------------------------------------------------------------------- rigid fixed point
#: taps either side of the rigid compensation kernel; its impulse response decays within a few
#: ``sqrt(|K1|) / dt`` samples (2 at K1 x100, 400 Hz), far inside this
RIGID_KERNEL_HALF = 64
_KERNEL_FFT = 1024


def rigid_dynamic_error_operator(K: np.ndarray, gyro_axes_b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(A, h)``: the rigid model's estimated dynamic error as a linear filter of the increments.

    With the regressors of :func:`measured_regressors` the error of gyro ``j`` over interval
    ``k`` is ``K_j . P_j (w1_(k+1) - w1_k)`` (``P_j`` its input/output/spin axes) and ``w1`` is
    the FIR ``c`` of the increments, so ``dyn_k = A sum_m h_m dtheta_(k+m)``, ``m = -L..L``, with
    ``A`` (3x3, row ``j`` = ``K_j^T P_j``) and ``h_m = (c_(m-1) - c_m) / dt^2``.
    """
    A = np.stack([np.asarray(K[j], dtype=float) @ np.asarray(gyro_axes_b[j], dtype=float) for j in range(3)])
    c = np.concatenate([[0.0], _FIR, [0.0]])  # c_(-L-1) .. c_L, zero outside the FIR
    h = (c[:-1] - c[1:]) / dt**2  # m = -L .. L
    return A, h


def rigid_compensation_kernel(K: np.ndarray, gyro_axes_b: np.ndarray, dt: float) -> np.ndarray:
    """Convolution kernel ``g (2 G + 1, 3, 3)`` (``G = RIGID_KERNEL_HALF``) that removes the
    rigid dynamic error ``K`` from measured increments: ``dtheta_c[k] = sum_m g_m dtheta_m[k - m]``.

    The model gyro adds ``A omega'' dt`` to each increment (``A`` of
    :func:`rigid_dynamic_error_operator`); for a tone at ``W`` rad/sample that is ``-A (W/dt)^2``
    times the increment, so ``dtheta_m = (I - (W/dt)^2 A) dtheta_true`` and the exact inverse is
    ``(I - (W/dt)^2 A)^-1`` at every frequency up to Nyquist. For ``K1 < 0`` (the flexure lags,
    PHYSICS.md §2.1) ``1 + |K1| (2 pi f)^2 >= 1``: a two-sided low-pass with corner ``f_n``,
    well conditioned. (Iterating ``R = r(dtheta - R K)`` instead diverges once
    ``|K| (2 pi f)^2 > 1`` inside the differentiator's band: K x100 at 400 Hz; and the one-step
    correction leaves ``(K (2 pi f)^2)^2``: 8% at 20 Hz with K x100.) Raises ValueError where
    ``I - (W/dt)^2 A`` is singular (a K of the wrong sign)."""
    A = rigid_dynamic_error_operator(K, gyro_axes_b, dt)[0]
    worst = float(np.max(np.linalg.eigvals(A).real)) * (np.pi / dt) ** 2
    if worst >= 0.5:
        raise ValueError(f"rigid_compensation_kernel: K = {np.asarray(K).tolist()} makes I - (W/dt)^2 A near singular "
                         f"below Nyquist ((pi/dt)^2 max Re eig(A) = {worst:.3g}, allowed < 0.5: K1 must be < 0)")
    n = _KERNEL_FFT
    W = 2.0 * np.pi * np.fft.fftfreq(n)
    M = np.eye(3)[None] - (W / dt)[:, None, None] ** 2 * A[None]
    g = np.fft.ifft(np.linalg.inv(M), axis=0).real
    G = RIGID_KERNEL_HALF
    return np.concatenate([g[n - G:], g[:G + 1]])  # m = -G .. G


def apply_kernel(dtheta: np.ndarray, g: np.ndarray) -> np.ndarray:
    """``y[k] = sum_m g_m x[k - m]`` for the ``N - 2G`` interior samples ``k = G .. N-G-1``."""
    G = (len(g) - 1) // 2
    n = len(dtheta)
    out = np.zeros((n - 2 * G, 3))
    for i, m in enumerate(range(-G, G + 1)):
        out += dtheta[G - m:n - G - m] @ g[i].T
    return out


@lru_cache(maxsize=64)
def _cached_kernel(K_bytes: bytes, axes_bytes: bytes, dt: float) -> np.ndarray:
    """:func:`rigid_compensation_kernel` memoised on its arguments (a filter reuses one K for
    every propagation step between two updates)."""
    g = rigid_compensation_kernel(np.frombuffer(K_bytes).reshape(3, -1), np.frombuffer(axes_bytes).reshape(3, 3, 3), dt)
    g.setflags(write=False)
    return g


def compensated_regressors(kind: str, gyro_axes_b: np.ndarray, dtheta: np.ndarray, dt: float,
                           K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(R, R_eff)``, both ``(N, 3, p)``: the regressors of the output compensated for its own
    dynamic error ``K``, and their sensitivity form.

    ``R`` is the fixed point ``R = r(dtheta - R K)``, so that ``dtheta - R K`` are the
    compensated increments. Rigid: exact, through :func:`rigid_compensation_kernel` ``G_K``
    (record ends padded with their edge increments); flexible (not linear in the increments):
    one step from the raw output, leaving ``~(K (2 pi f)^2)^2``.

    ``R_eff`` is how the compensated increments move with ``K``: ``d(dtheta_c)/dK_jq =
    -G_K * (e_j R[:, j, q])`` (differentiating ``(I + L_K) dtheta_c = dtheta``), so a residual
    coefficient error ``x`` leaves ``R_eff x`` in the output; kept in gyro ``j``'s own channel
    (the diagonal of ``G_K``; the cross-channel part is of the order of K2, K3 / K1). For a tone ``R_eff = R / (1 +
    |K| (2 pi f)^2)``: 0.78 R at 20 Hz with K x100, where using ``R`` would overstate the
    information on K by (1.28)^2. Flexible: ``R_eff = R`` (first order). Raises ValueError for
    a rigid ``K`` of the unphysical sign (see the kernel)."""
    if kind == "rigid":
        G = RIGID_KERNEL_HALF
        g = _cached_kernel(np.asarray(K, dtype=float).tobytes(), np.asarray(gyro_axes_b, dtype=float).tobytes(), dt)
        x = np.pad(np.asarray(dtheta, dtype=float), ((G, G), (0, 0)), mode="edge")
        R = measured_regressors(kind, gyro_axes_b, apply_kernel(x, g), dt)
        R_pad = np.pad(R, ((G, G), (0, 0), (0, 0)), mode="edge")
        n = len(R)
        R_eff = np.zeros_like(R)
        for i, m in enumerate(range(-G, G + 1)):  # gyro j's own channel: the diagonal of G_K
            R_eff += R_pad[G - m:G - m + n] * np.diagonal(g[i])[None, :, None]
        return R, R_eff
    R0 = measured_regressors(kind, gyro_axes_b, dtheta, dt)
    R = measured_regressors(kind, gyro_axes_b, dtheta - np.einsum("njp,jp->nj", R0, K), dt)
    return R, R
