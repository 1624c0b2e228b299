"""The readout chain the estimators see: from the case motion to the navigation-rate gyro output.

Model-mode gyros (:mod:`ins_sim.sensors.gyro_model`) output the exact increment plus the
analytic dynamic error ``K . Delta P`` (docs/physics.md §5.5): the estimators' model as it is,
:data:`IDEAL`. A physics-mode gyro ``j`` (docs/physics.md §5.1-5.4) outputs

``y_j = H_j * (u_j + F_j * (K_j . Delta P_j)) + quantization``

with ``u_j`` the exact increment about its input axis, ``F_j`` the flexure's own response
beyond the quasi-static model (2.8): the flexure ``theta'' + 2 zeta omega_n theta' +
omega_n^2 theta = -omega_dot_d`` gives ``theta = K1 F(w) omega_dot_d``,

``F(w) = 1 / (1 - r^2 + 2 j zeta r),   r = f / f_n``                            (2.8)

(``K1 = -1/omega_n^2``: the quasi-static coefficient keeps its meaning; 20% above it at
155 Hz for ``f_n`` = 380 Hz), and ``H_j`` the zero-phase gain of the configured stripping
(docs/physics.md §5.4, :mod:`ins_sim.sensors.stripping`):

- ``"fir"``: ``H(f) = sum_k h_k cos(2 pi f k / f_c)`` of the stripper's own taps
  (``FirStripper.taps``, computed once; 0.73 / 0.84 / 0.84 at 155 Hz for ``f_d`` = 380 / 440 /
  520 Hz);
- ``"whole_period"``: the cubic Lagrange interpolation through two crossings either side,
  ``T = 1/(2 f_d)`` apart, averaged over the epoch's offset ``u`` between its middle crossings
  (the epochs drift through the crossings): ``H(f) = int_0^1 sum_i L_i(u) e^(j 2 pi f T (n_i -
  u)) du``, ``n = (-1, 0, 1, 2)`` (0.965 at 155 Hz for 380 Hz; the part varying with ``u``
  acts as noise);
- ``"pickoff_subtraction"``: 1.

Measured on the physics gyro (lab-calibration, gyro x, tone fits of output over truth): FIR
0.7344 at 154.7 Hz, whole period 0.9644, pickoff 0.9999; the flexure 1.1986 against the
quasi-static 1.1658.

Band (:meth:`ReadoutModel.band_hz`): per gyro, the frequency up to which the estimators'
model of the output holds: the regressors' flat band (``FIR_PASS`` of the rate,
:mod:`compensation.regressors`), where the stripping keeps at least ``STRIPPING_MIN_GAIN`` of
the motion (its inverse stays below ``1/STRIPPING_MIN_GAIN``), and below ``FLEXURE_MAX_RATIO``
of the flexure's natural frequency (the real part of ``F`` is used; its phase ``2 zeta r /
(1 - r^2)``, 3e-3 rad at r = 0.4, is left out; a natural frequency off by ``d`` moves ``F`` by
``2 d r^2 / (1 - r^2)``, 0.9% per percent at ``r = FLEXURE_MAX_RATIO``). Two filters carry it:

- the equaliser ``E_j ~ 1/H_j`` over the band and 1 beyond a free transition of
  ``TRANSITION`` of the rate, a zero-phase weighted least-squares FIR of ``2
  EQUALISER_HALF + 1`` taps (:func:`_fit_zero_phase`): the estimators navigate with ``E * y``
  (:meth:`ReadoutModel.equalise`);
- each gyro's own regressor differentiator (:meth:`ReadoutModel.differentiators`,
  :func:`compensation.regressors.design_differentiator`, the same ``2 FIR_HALF_LENGTH`` taps
  and transition width as the model-mode one) with the target gain ``F_j`` over the band and 0
  from ``DIFFERENTIATOR_TRANSITION`` of the rate beyond it: the estimated and the compensated
  dynamic error follow the flexure and stop at the band (beyond it the output is left as it
  is). Its two taps next to each epoch are zero, as in the model-mode one, so that the
  regressors' noise does not correlate with the attitude error at the epoch (docs/decisions.md
  D17).

In model mode the differentiator is the regressors' own and no equaliser is needed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
from scipy.ndimage import correlate1d

from ins_sim.core.imu_data import ImuData
from ins_sim.core.units import ARCSEC
from ins_sim.sensors.config import TriadConfig
from ins_sim.sensors.rlg_physics import RlgCounts, RlgPhysicsParams
from ins_sim.sensors.stripping import FirStripper, WholePeriodStripper
from ins_sim.sensors.triad import physics_params

from .regressors import (
    _FIR,
    FIR_HALF_LENGTH,
    FIR_PASS,
    FIR_STOP,
    design_differentiator,
    rate_derivatives,
    w1_noise_variance,
)

#: Half-length (taps either side of an epoch) of the equaliser: with the differentiator's
#: FIR_HALF_LENGTH and the compensation kernel it stays within
#: :data:`compensation.compensator.LOOK_AHEAD_INTERVALS`.
EQUALISER_HALF = 24
#: Width (fraction of the rate) of the equaliser's free transition beyond the band: it then
#: matches ``1/H`` to 3e-4 in the band of the lab-calibration FIR at 1 kHz.
TRANSITION = 0.1
#: Width (fraction of the rate) of the differentiators' transition beyond the band: that of the
#: model-mode differentiator (``FIR_STOP - FIR_PASS``).
DIFFERENTIATOR_TRANSITION = FIR_STOP - FIR_PASS
#: Least stripping gain inside the band (its inverse is the equaliser's largest gain there).
STRIPPING_MIN_GAIN = 0.6
#: Top of the band as a fraction of the flexure's natural frequency.
FLEXURE_MAX_RATIO = 0.6
#: Degree of the polynomial in ``sin^2(W/2)`` standing for the flexure's response in the
#: compensation kernel (:meth:`ReadoutModel.flexure_polynomial`).
FLEXURE_DEGREE = 6
#: Angular-acceleration RMS (rad/s^2) below which a motion's band excess is not scored
#: (:meth:`ReadoutModel.band_excess`): its dynamic error is below 2e-7 rad with a navigation-grade K1.
ACCEL_FLOOR = 1.0

_GRID = 2048  # frequency grid of the equaliser design, [0, pi] rad/sample


@dataclass(frozen=True)
class ReadoutModel:
    """The readout chain of one triad (module docstring): ``physics`` False is the model-mode
    gyro (the estimators' model as it is); else the flexures' natural frequencies ``f_n_hz``
    and quality factors ``q_factor`` per gyro, the ``stripping`` method, the counter rate, and
    for ``"fir"`` the stripper's taps per gyro (``fir_taps``, computed once)."""

    physics: bool = False
    stripping: str = "none"
    counter_rate_hz: float = 0.0
    f_n_hz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    q_factor: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fir_taps: tuple[tuple[float, ...], ...] = ()
    nav_rate_hz: float = 0.0
    whole_period_correction: tuple[tuple[float, ...], ...] = ()

    @classmethod
    def from_sensor_config(cls, cfg: TriadConfig) -> ReadoutModel:
        """The readout of a sensor configuration: :data:`IDEAL` in model mode."""
        if cfg.mode == "model":
            return IDEAL
        taps: tuple[tuple[float, ...], ...] = ()
        correction: tuple[tuple[float, ...], ...] = ()
        if cfg.stripping == "whole_period":
            correction = tuple(
                tuple(_whole_period_correction(physics_params(g, cfg.counter_rate_hz, 0.0), cfg.nav_rate_hz).tolist())
                for g in cfg.gyros
            )
        if cfg.stripping == "fir":
            taps = tuple(
                tuple(FirStripper(physics_params(g, cfg.counter_rate_hz, 0.0), cfg.nav_rate_hz).taps.tolist())
                for g in cfg.gyros
            )
        return cls(
            physics=True,
            stripping=cfg.stripping,
            counter_rate_hz=float(cfg.counter_rate_hz),
            f_n_hz=tuple(float(g.natural_frequency_hz) for g in cfg.gyros),  # type: ignore[arg-type]
            q_factor=tuple(float(g.q_factor) for g in cfg.gyros),  # type: ignore[arg-type]
            fir_taps=taps,
            nav_rate_hz=float(cfg.nav_rate_hz),
            whole_period_correction=correction,
        )

    # ------------------------------------------------------------------ responses
    def stripping_gain(self, f_hz: np.ndarray) -> np.ndarray:
        """``(n, 3)``: the zero-phase gain ``H_j(f)`` of each gyro's stripping (module docstring)."""
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        if not self.physics or self.stripping == "pickoff_subtraction":
            return np.ones((len(f), 3))
        if self.stripping == "fir":
            out = []
            for h in self.fir_taps:
                h_ = np.asarray(h)
                m = (len(h_) - 1) // 2
                k = np.arange(-m, m + 1)
                out.append(np.cos(2.0 * np.pi * np.outer(f, k) / self.counter_rate_hz) @ h_)
            return np.stack(out, axis=1)
        out = []
        for j, fd in enumerate(self.f_n_hz):
            H = _whole_period_gain(f / (2.0 * fd))
            if self.whole_period_correction:  # the stripper's own, measured (linear in f between tones)
                fk = WP_TONES * self.nav_rate_hz
                H = H * np.interp(
                    f, np.concatenate([[0.0], fk]), np.concatenate([[1.0], self.whole_period_correction[j]])
                )
            out.append(H)
        return np.stack(out, axis=1)

    def flexure_gain(self, f_hz: np.ndarray) -> np.ndarray:
        """``(n, 3)``: the real part of ``F_j(f)`` (2.8), 1 in model mode."""
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        if not self.physics:
            return np.ones((len(f), 3))
        r = f[:, None] / np.asarray(self.f_n_hz)[None, :]
        zeta = 0.5 / np.asarray(self.q_factor)[None, :]
        a = 1.0 - r**2
        return a / (a**2 + (2.0 * zeta * r) ** 2)

    def band_hz(self, rate_hz: float) -> np.ndarray:
        """``(3,)``: the top of each gyro's band at the navigation rate ``rate_hz`` (module
        docstring)."""
        return _design(self, float(rate_hz)).band_hz.copy()

    # ------------------------------------------------------------------ filters
    def equalise(self, dtheta: np.ndarray, dt: float) -> np.ndarray:
        """``E * dtheta`` per gyro channel (record ends padded with the edge increments);
        the increments unchanged where the stripping is transparent."""
        d = _design(self, 1.0 / dt)
        if d.equaliser is None:
            return np.asarray(dtheta, dtype=float)
        out = np.empty_like(np.asarray(dtheta, dtype=float))
        for j in range(3):
            out[:, j] = correlate1d(np.asarray(dtheta[:, j], dtype=float), d.equaliser[j], mode="nearest")
        return out

    def equaliser_taps(self, dt: float) -> np.ndarray | None:
        """``(3, 2 EQUALISER_HALF + 1)`` taps of the equaliser (None: the identity)."""
        d = _design(self, 1.0 / dt)
        return None if d.equaliser is None else d.equaliser.copy()

    def differentiators(self, dt: float) -> np.ndarray | None:
        """``(3, 2 FIR_HALF_LENGTH)``: each gyro's regressor differentiator (module docstring;
        None: the model-mode one for all three)."""
        d = _design(self, 1.0 / dt)
        return None if d.differentiators is None else d.differentiators.copy()

    def flexure_polynomial(self, dt: float) -> np.ndarray | None:
        """``(3, FLEXURE_DEGREE + 1)``: per gyro, the coefficients (ascending) of a polynomial
        ``P_j(s)`` in ``s = sin^2(W/2)`` that matches ``F_j`` over the band to ~3e-3 (least
        squares, pulled towards ``F_j`` at the top of the band beyond it: positive, smooth and
        periodic, so the compensation kernel built with it decays within ~25 taps,
        :func:`compensation.fixed_point.rigid_compensation_kernel`); None in model mode."""
        d = _design(self, 1.0 / dt)
        return None if d.flexure_polynomial is None else d.flexure_polynomial.copy()

    def band_excess(self, dtheta_b: np.ndarray, dt: float) -> np.ndarray:
        """``(3,)``: per gyro, the fraction of the motion's angular-acceleration power about its
        input axis (``W^4 |Theta(W)|^2 / (4 sin^2(W/2) dt^4)`` of the periodogram of the exact
        increments ``dtheta_b``, an increment being the rate times ``dt sinc(W/2)``; the rigid
        dynamic error is ``K1`` times it, docs/physics.md §3.1) that lies above its band
        (:meth:`band_hz`), where the dynamic error is neither estimated nor compensated; 0 where
        the angular acceleration's RMS is below :data:`ACCEL_FLOOR`. Nominal gyro axes (the body
        axes)."""
        y = np.asarray(dtheta_b, dtype=float)
        n = len(y)
        if n < 2 * FIR_HALF_LENGTH:
            return np.zeros(3)
        Y = np.fft.rfft(y - y.mean(axis=0), axis=0)
        W = 2.0 * np.pi * np.fft.rfftfreq(n)
        # an increment of a tone is its rate times dt sinc(W / 2): undone, then times W / dt
        s2 = 4.0 * np.sin(W / 2.0) ** 2
        gain = np.divide(W**4, s2, out=np.zeros_like(W), where=s2 > 0.0)
        acc = np.abs(Y) ** 2 * gain[:, None] / dt**4 * (2.0 / n**2)  # per bin, (rad/s^2)^2
        band = self.band_hz(1.0 / dt) * dt * 2.0 * np.pi  # rad/sample
        total = acc.sum(axis=0)
        above = np.array([acc[W > band[j], j].sum() for j in range(3)])
        return np.where(total >= ACCEL_FLOOR**2, above / np.maximum(total, ACCEL_FLOOR**2), 0.0)


#: The model-mode readout: the estimators' model as it is.
IDEAL = ReadoutModel()


def equalised(imu: ImuData, readout: ReadoutModel) -> ImuData:
    """The record with its gyro increments equalised (:meth:`ReadoutModel.equalise`): what the
    estimators navigate with; the record itself for a transparent stripping."""
    if readout.equaliser_taps(imu.dt) is None:
        return imu
    return replace(imu, dtheta_b=readout.equalise(imu.dtheta_b, imu.dt))


def injected_noise_variance(
    readout: ReadoutModel, dt: float, quantum_rad: float, arw_rad_per_sqrt_s: float
) -> np.ndarray:
    """``(3,)``: per gyro, the variance (rad/s^2)^2 of its regressors' ``w1`` noise
    (:func:`compensation.regressors.w1_noise_variance`) through its channel's equaliser and its
    own differentiator: what compensating with ``K`` injects per unit ``K^2``."""
    E, C = readout.equaliser_taps(dt), readout.differentiators(dt)
    return np.array(
        [
            w1_noise_variance(
                dt, quantum_rad, arw_rad_per_sqrt_s, _FIR if C is None else C[j], None if E is None else E[j]
            )
            for j in range(3)
        ]
    )


def regressor_snr(
    dtheta: np.ndarray, dt: float, readout: ReadoutModel, quantum_rad: float, arw_rad_per_sqrt_s: float
) -> np.ndarray:
    """``(3,)``: per gyro, how far its regressor stands above its own noise over the record:
    ``var(w1_j) / var(n_w1_j) - 1``, with ``w1_j`` the angular acceleration about its input axis
    estimated from the (equalised) output by its own differentiator and ``var(n_w1_j)`` that
    estimate's quantization and angle-random-walk variance (:func:`injected_noise_variance`).
    Near 0 (or below: a still gyro's carried remainder is quieter than white) the regressor is
    the gyro's own readout noise, and a K estimated from it is biased by that noise (errors in
    variables); tens and more: the gyro is excited."""
    y = readout.equalise(np.asarray(dtheta, dtype=float), dt)
    taps = readout.differentiators(dt)
    noise = injected_noise_variance(readout, dt, quantum_rad, arw_rad_per_sqrt_s)
    L = FIR_HALF_LENGTH
    out = np.empty(3)
    for j in range(3):
        w1 = rate_derivatives(y, dt, _FIR if taps is None else taps[j])[0][L : len(y) - L + 1, j]
        out[j] = float(np.var(w1)) / noise[j] - 1.0 if noise[j] > 0.0 and len(w1) > 1 else np.inf
    return out


@dataclass(frozen=True)
class _Design:
    band_hz: np.ndarray
    equaliser: np.ndarray | None
    differentiators: np.ndarray | None
    flexure_polynomial: np.ndarray | None


#: Whole-period stripping, measured response (:func:`_whole_period_correction`): tones
#: (fractions of the navigation rate), seconds of counts per tone, tone amplitude (rad), and
#: the pulse of the measurement (arcsec; the smallest allowed, so that the response measured
#: is the interpolation's own, without the quantization).
WP_TONES = np.linspace(0.01, 0.46, 46) * (1.0 + 1.0 / np.sqrt(1000.0))
WP_TONE_S = 2.0
WP_TONE_RAD = 1e-4
WP_PULSE_ARCSEC = 0.01


def _whole_period_correction(params: RlgPhysicsParams, rate_hz: float) -> np.ndarray:
    """The whole-period stripper's mean response over the ideal cubic's,
    ``H(f) / H_cubic(f)`` (:func:`_whole_period_gain`) at :data:`WP_TONES` of the rate,
    measured once on its own code (:class:`~ins_sim.sensors.stripping.WholePeriodStripper`)
    with single tones of ``WP_TONE_RAD`` on the undisturbed dither with ``WP_PULSE_ARCSEC``
    pulses (a tone's rate well below the dither's: the linear regime; 4 s give the same to
    1e-5). The stripper reads 0.98337 at 145.5 Hz for 440 Hz against the ideal cubic's 0.98403:
    the crossings are found by linear interpolation between counter samples."""
    fs, fd = params.counter_rate_hz, params.natural_frequency_hz
    sf = WP_PULSE_ARCSEC * ARCSEC
    fine = params.model_copy(update={"scale_factor_arcsec_per_pulse": WP_PULSE_ARCSEC})
    n = int(WP_TONE_S * fs)
    t = np.arange(n + 1) / fs
    dither = params.dither_amplitude_arcsec * ARCSEC * np.sin(2.0 * np.pi * fd * t)
    zero = np.zeros(n + 1)
    ratio = []
    for frac in WP_TONES:
        f = frac * rate_hz
        tone = WP_TONE_RAD * np.sin(2.0 * np.pi * f * t)
        pulses = np.diff(np.floor((dither + tone) / sf)).astype(np.int64)
        counts = RlgCounts(pulses, dither, zero, zero, zero, np.zeros(n), np.zeros(n), np.zeros(n), 0)
        out = WholePeriodStripper(fine, rate_hz).process(counts)
        te = out.epoch_index / fs
        cols = [
            WP_TONE_RAD * (fn(2.0 * np.pi * f * te) - fn(2.0 * np.pi * f * (te - 1.0 / rate_hz)))
            for fn in (np.sin, np.cos)
        ]
        sl = slice(8, len(te) - 8)
        gain = np.linalg.lstsq(np.array(cols).T[sl], out.dtheta_rad[sl], rcond=None)[0][0]
        ratio.append(gain / _whole_period_gain(np.array([f / (2.0 * fd)]))[0])
    return np.array(ratio)


def _whole_period_gain(x: np.ndarray) -> np.ndarray:
    """Mean response of the whole-period stripper's cubic interpolation at ``x = f T`` (module
    docstring), by 24-point Gauss-Legendre quadrature over the offset ``u``."""
    u, w = np.polynomial.legendre.leggauss(24)
    u, w = 0.5 * (u + 1.0), 0.5 * w
    nodes = np.array([-1.0, 0.0, 1.0, 2.0])
    L = np.ones((len(u), 4))
    for i in range(4):
        for k in range(4):
            if k != i:
                L[:, i] *= (u - nodes[k]) / (nodes[i] - nodes[k])
    ph = np.exp(2j * np.pi * x[:, None, None] * (nodes[None, None, :] - u[None, :, None]))
    return np.real(np.einsum("fui,ui,u->f", ph, L, w))


def _fit_zero_phase(W: np.ndarray, target: np.ndarray, weight: np.ndarray, half: int) -> np.ndarray:
    """Symmetric taps ``h_(-half..half)`` whose response ``h_0 + 2 sum_k h_k cos(k W)`` fits
    ``target`` in weighted least squares over the grid ``W`` (rad/sample)."""
    k = np.arange(half + 1)
    A = np.cos(np.outer(W, k))
    A[:, 1:] *= 2.0
    a = np.linalg.lstsq(A * weight[:, None], target * weight, rcond=None)[0]
    return np.concatenate([a[:0:-1], a])


@lru_cache(maxsize=32)
def _design(readout: ReadoutModel, rate_hz: float) -> _Design:
    """The band, the equaliser and the differentiators of ``readout`` at the navigation rate
    ``rate_hz`` (module docstring)."""
    top = FIR_PASS * rate_hz
    if not readout.physics:
        return _Design(np.full(3, top), None, None, None)
    W = np.linspace(0.0, np.pi, _GRID)
    f = W * rate_hz / (2.0 * np.pi)
    H = readout.stripping_gain(f)
    band = np.empty(3)
    for j in range(3):
        low = f[H[:, j] < STRIPPING_MIN_GAIN]
        band[j] = min(top, low[0] if len(low) else math.inf, FLEXURE_MAX_RATIO * readout.f_n_hz[j])
    eq = None
    if readout.stripping != "pickoff_subtraction":
        inside = W[:, None] <= (2.0 * np.pi * band / rate_hz)[None, :]
        free = ~inside & (W[:, None] < (2.0 * np.pi * (band / rate_hz + TRANSITION))[None, :])
        target = np.where(inside, 1.0 / np.maximum(H, STRIPPING_MIN_GAIN), 1.0)
        weight = np.where(inside, 1.0, np.where(free, 0.0, 0.01))
        eq = np.array([_fit_zero_phase(W, target[:, j], weight[:, j], EQUALISER_HALF) for j in range(3)])
    diffs = []
    for j in range(3):
        f_pass = band[j] / rate_hz
        shape = readout.flexure_gain(np.linspace(1e-4, f_pass, 200) * rate_hz)[:, j]
        diffs.append(
            design_differentiator(
                FIR_HALF_LENGTH,
                f_pass,
                min(f_pass + DIFFERENTIATOR_TRANSITION, 0.5),
                shape,
            )
        )
    poly = []
    for j in range(3):
        W_in = np.linspace(0.0, 2.0 * np.pi * band[j] / rate_hz, 300)
        W_out = np.linspace(W_in[-1], np.pi, 200)
        F_in = readout.flexure_gain(W_in * rate_hz / (2.0 * np.pi))[:, j]
        rows = np.vstack(
            [
                np.vander(np.sin(W_in / 2.0) ** 2, FLEXURE_DEGREE + 1, increasing=True),
                0.01 * np.vander(np.sin(W_out / 2.0) ** 2, FLEXURE_DEGREE + 1, increasing=True),
            ]
        )
        poly.append(np.linalg.lstsq(rows, np.concatenate([F_in, np.full(len(W_out), 0.01 * F_in[-1])]), rcond=None)[0])
    return _Design(band, eq, np.array(diffs), np.array(poly))
