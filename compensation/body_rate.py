"""The body rate at an arbitrary time from interval increments, for aiding models that need it.

An aiding measurement between IMU epochs needs the body rate at its own time: the antenna
velocity of a lever arm is ``C_nb (omega_nb_b x l_b)``, and the navigation state is carried
from the last epoch to the measurement time with it (:mod:`compensation.measurements`).
Under vibration the rate changes by ``omega_dot dt`` within an interval (isolator vibration
of 20-60 Hz at a 200 Hz output turns the phase by up to 1.9 rad per sample), so neither the
last interval's mean rate nor a local quadratic through three of them will do.

Band-limited fractional-delay interpolation from the interval means ``w_m = dtheta_m / dt``:
with ``m`` counted from the interval holding the time and ``x`` the time's offset from that
interval's middle (samples, ``-0.5 <= x < 0.5``),

``omega(x) = sum_(m=-L..L) a_m(x) w_m``.

A tone ``e^(i W t)`` (``W`` rad/sample) has interval means ``e^(i W m) sinc(W / 2 pi)``, so the
taps solve the least-squares design ``sum_m a_m e^(i W m) sinc(W / 2 pi) = e^(i W x)`` over
``0 <= W <= 2 pi PASS`` (``PASS`` of the sample rate), with a small ridge that keeps the noise
gain bounded (Oppenheim & Schafer, filter design by least squares; the boxcar of the interval
mean is the ``sinc``). In-band error (:func:`response_error`): below 1e-4 of the amplitude.

Sensor errors reach the interpolated rate through the same taps: with the compensated
increments ``dtheta_m - b_g dt - R_m K`` (:func:`compensation.compensator.compensate`) a residual
sensor error ``s`` (``d_omega dt = b_g dt + M dtheta + R K``, :mod:`compensation._ekf_kernels`)
shifts it by ``D s`` (:func:`sensitivity`). The dynamic error is what makes this matter:
``K1 omega''`` is 0.012 rad/s for 20-60 Hz isolator vibration (28 rad/s^2 rms) with K x10,
0.02 m/s through a 1.8 m lever arm, as large as the GNSS velocity noise.

Noise of the interpolated rate (:func:`noise_variance`): pulse quantization leaves a remainder
``e`` (uniform over one quantum ``q``; independent from epoch to epoch under vibration: a
moment match, see :mod:`compensation.ekf`) at each epoch, ``w_m = (theta_m + e_(m+1) - e_m)/dt``,
so ``var = q^2/12 sum_k c_k^2 / dt^2`` with ``c`` the differences of the zero-padded taps;
angle random walk ``N`` (rad/sqrt(s)) adds ``N^2 sum a_m^2 / dt``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

#: taps either side of the interval holding the time (2 HALF + 1 in all)
HALF = 8
#: upper edge of the design band, as a fraction of the sample rate
PASS = 0.32
_RIDGE = 1e-8


def _interval_means(W: np.ndarray) -> np.ndarray:
    """``(len(W), 2 HALF + 1)``: the interval means ``w_m`` of tones ``e^(i W t)`` (W rad/sample,
    ``t`` in samples from the middle of interval 0), ``e^(i W m) sinc(W / 2 pi)``."""
    m = np.arange(-HALF, HALF + 1)
    return np.exp(1j * np.outer(W, m)) * np.sinc(W / (2.0 * np.pi))[:, None]


def _partial_angle(W: np.ndarray, x: float) -> np.ndarray:
    """``int_(-1/2)^x e^(i W s) ds`` (``x + 1/2`` at ``W = 0``)."""
    Ws = np.where(W == 0.0, 1.0, W)
    return np.where(W == 0.0, x + 0.5, (np.exp(1j * Ws * x) - np.exp(-0.5j * Ws)) / (1j * Ws))


def _real_imag(z: np.ndarray) -> np.ndarray:
    """Real and imaginary parts stacked along axis 0 (complex least squares as a real one)."""
    return np.concatenate([z.real, z.imag])


#: design band (rad/sample) and the real least-squares matrix of the interval means over it
_W_DESIGN = np.linspace(0.0, 2.0 * np.pi * PASS, 256)
_A_DESIGN = _real_imag(_interval_means(_W_DESIGN))
_NORMAL = _A_DESIGN.T @ _A_DESIGN + _RIDGE * np.eye(_A_DESIGN.shape[1])


def _fit(target: np.ndarray) -> np.ndarray:
    """Taps whose response to the interval means matches ``target`` over the design band, least
    squares with a small ridge (module docstring); read-only."""
    a = np.linalg.solve(_NORMAL, _A_DESIGN.T @ _real_imag(target))
    a.setflags(write=False)
    return a


@lru_cache(maxsize=4096)
def _taps(x_micro: int) -> np.ndarray:
    return _fit(np.exp(1j * _W_DESIGN * (x_micro * 1e-6)))


@lru_cache(maxsize=4096)
def _partial_taps(x_micro: int) -> np.ndarray:
    return _fit(_partial_angle(_W_DESIGN, x_micro * 1e-6))


def partial_angle_weights(x: float) -> np.ndarray:
    """Taps ``c (2 HALF + 1,)`` of the angle turned from the start of the interval holding a time
    to the time itself (``x`` as for :func:`weights`): ``sum_m c_m dtheta_m``. For a tone the
    target is ``int_(-1/2)^x e^(i W s) ds = (e^(i W x) - e^(-i W / 2)) / (i W)``, designed like
    :func:`weights` (:func:`partial_angle_error`)."""
    return _partial_taps(round(float(x) * 1e6))


def partial_angle_error(x: float, f_over_fs: np.ndarray) -> np.ndarray:
    """Error of :func:`partial_angle_weights` for unit-amplitude tones (rate ``e^(i W t)``, W
    rad/sample), in samples of angle (the design check)."""
    W = 2.0 * np.pi * np.asarray(f_over_fs, dtype=float)
    return np.abs(_interval_means(W) @ partial_angle_weights(x) - _partial_angle(W, x))


def mean_rate_weights(n_full: int, x: float, dt: float) -> np.ndarray:
    """Taps ``a`` (as for :func:`weights`, same window) of the mean rate from an epoch ``n_full``
    whole intervals before the interval holding a time (offset ``x`` from its middle) to that
    time, ``tau = (n_full + x + 1/2) dt``: the exact increments of the whole intervals plus the
    partial angle, over ``tau``. The attitude at the time is the epoch's carried by ``a @ w tau``
    (the rotation vector; the coning within ``tau`` is left out). Zeros for ``tau = 0``. Near a
    record's start the window is not centred (``x`` beyond ``[-1/2, 1/2)``, see :func:`locate`):
    the partial angle then runs back from the interval's start, less accurately."""
    tau = (n_full + x + 0.5) * dt
    if tau <= 1e-9 * dt:
        return np.zeros(2 * HALF + 1)
    if not 0 <= n_full <= HALF:
        raise ValueError(f"n_full = {n_full}: must be in [0, {HALF}]")
    c = partial_angle_weights(x).copy()
    c[HALF - n_full : HALF] += 1.0
    return c * dt / tau


def mean_rate_since(first: int, x: float, epoch: int, dt: float) -> tuple[np.ndarray, int]:
    """``(a, skip)`` for the window of :func:`locate` (``first``, ``x``) and the IMU epoch index
    ``epoch`` the mean rate starts from: :func:`mean_rate_weights` and the window boundary of
    that epoch, whose remainder :func:`noise_variance` leaves out (``skip_boundary``)."""
    n_full = int(first + HALF - epoch)
    return mean_rate_weights(n_full, x, dt), HALF - n_full


def weights(x: float) -> np.ndarray:
    """Taps ``a (2 HALF + 1,)`` for the offset ``x`` (samples from the middle of the interval
    holding the time; cached per micro-sample of offset)."""
    return _taps(round(float(x) * 1e6))


def response_error(x: float, f_over_fs: np.ndarray) -> np.ndarray:
    """``|sum_m a_m e^(i W m) sinc(W/2pi) - e^(i W x)|`` for tones at ``f_over_fs`` (the design check)."""
    W = 2.0 * np.pi * np.asarray(f_over_fs, dtype=float)
    return np.abs(_interval_means(W) @ weights(x) - np.exp(1j * W * x))


def locate(t: float, t0: float, dt: float, n_intervals: int) -> tuple[int, float]:
    """``(first, x)``: the first interval of the window (``j - HALF``, with the middle interval
    ``j`` kept where the whole window exists) and the offset ``x`` of ``t`` from the middle of
    ``j``, in samples (outside ``[-0.5, 0.5)`` only near the record's ends)."""
    if n_intervals < 2 * HALF + 1:
        raise ValueError(f"n_intervals = {n_intervals}: the rate interpolation needs at least {2 * HALF + 1}")
    j = int(np.clip(np.floor((t - t0) / dt), HALF, n_intervals - 1 - HALF))
    return j - HALF, (t - (t0 + (j + 0.5) * dt)) / dt


def rate(dtheta_window: np.ndarray, a: np.ndarray, dt: float) -> np.ndarray:
    """``omega (3,)`` from the window's increments ``(2 HALF + 1, 3)`` and taps ``a``."""
    return a @ dtheta_window / dt


def sensitivity(
    dtheta_window: np.ndarray,
    R_window: np.ndarray | None,
    a: np.ndarray,
    dt: float,
    m_pairs: np.ndarray,
    gyro_input_axes_b: np.ndarray,
) -> np.ndarray:
    """``D (3, 3 + n_m + 3p)``: change of the interpolated rate per unit residual sensor error
    ``s = [b_g (3), M entries (n_m), K (3p)]`` (the EKF's sensor states without the
    accelerometer bias): ``b_g -> I``, ``M_ik -> e_i omega_k``, ``K_jq -> u_j (a . R[:, j, q]) / dt``
    with ``u_j`` gyro ``j``'s input axis. ``R_window`` ``(2 HALF + 1, 3, p)`` or None (no K)."""
    p = 0 if R_window is None else R_window.shape[2]
    n_m = len(m_pairs)
    D = np.zeros((3, 3 + n_m + 3 * p))
    D[:, :3] = np.eye(3)
    w = rate(dtheta_window, a, dt)
    for q, (i, k) in enumerate(m_pairs):
        D[i, 3 + q] = w[k]
    if R_window is not None and p:
        r = np.einsum("m,mjq->jq", a, R_window) / dt  # (3, p): interpolated rate regressors
        for g in range(3):
            D[:, 3 + n_m + g * p : 3 + n_m + (g + 1) * p] = np.outer(gyro_input_axes_b[g], r[g])
    return D


def noise_variance(
    a: np.ndarray, dt: float, quantum_rad: float, arw_rad_per_sqrt_s: float, skip_boundary: int | None = None
) -> float:
    """Variance (rad/s)^2 of each axis of the interpolated rate from pulse quantization and
    angle random walk (module docstring). ``skip_boundary``: a sample boundary of the window
    (``0 .. 2 HALF + 1``) whose remainder the caller accounts for elsewhere (the epoch a mean
    rate starts from: its remainder is in the integrated attitude too, and cancels)."""
    c = np.diff(np.concatenate([[0.0], a, [0.0]]))
    if skip_boundary is not None:
        c[skip_boundary] = 0.0
    return float(quantum_rad**2 / 12.0 * (c @ c) / dt**2 + arw_rad_per_sqrt_s**2 * (a @ a) / dt)
