"""Dither stripping: from the RLG up/down counts on the counter grid to navigation-rate increments.

Three streaming methods, selectable by name through :func:`make_stripper`:

``"whole_period"``
    Read the cumulative count at the zero crossings of the dither pickoff (twice per dither
    period, the same dither phase up to sign: the dither angle is zero there, so the reading
    holds no dither), and interpolate those readings linearly in time to ``t_n - tau`` with
    ``tau = 1/(2 f_d)``, the smallest delay for which both bracketing crossings are already
    known at ``t_n`` (it differs between gyros of different f_d: 1.32 / 1.14 / 0.96 ms for
    380 / 440 / 520 Hz, a delay mismatch that makes pseudo-coning, PHYSICS.md §2.6c). Handles
    the non-integer ``f_counter / f_d`` exactly: crossing times are
    interpolated between grid points, where the dither angle is linear to second order (its
    curvature ``-omega_d^2 theta`` vanishes at ``theta = 0``).
``"fir"``
    Linear-phase equiripple FIR low-pass (Parks-McClellan) applied to the cumulative count and
    evaluated at the output epochs (decimation): pass band 0-50 Hz, a deep stop band
    ``f_d +- 25 Hz`` (weight 300), a second stop band from ``1.8 f_d`` to Nyquist (weight 1).
    Group delay ``(L - 1)/2`` counter intervals (2.5 ms for the default 51 taps at 10 kHz, the
    same for every gyro). Default design at 10 kHz for f_d = 380 / 440 / 520 Hz: attenuation at
    f_d 117 / 102 / 106 dB, >= 75 dB over f_d +- 25 Hz, 32-38 dB at 2 f_d; pass-band loss
    0.1 dB at 20 Hz, 0.3-0.6 dB at 50 Hz, 1.3-2.6 dB at 100 Hz (it differs between the gyros:
    an axis-to-axis gain mismatch at vibration frequencies). Content between ~100 Hz and the
    stop band aliases on decimation to 200 Hz.
``"pickoff_subtraction"``
    Subtract the pickoff angle, scaled from rad to pulses by the nominal scale factor, from the
    cumulative count, then decimate (read the difference at the output epochs). No filter, no
    delay; its dither residual is the pickoff scale mismatch (here the scale-factor error,
    ``SFE x amplitude``).

Every method outputs increments over ``[t_{n-1}, t_n]`` at ``t_n = n D h`` (``D`` counter
intervals per output, ``h`` the counter step) and is characterised by ``delay_s``: the output
approximates the true increment over ``[t_{n-1} - delay_s, t_n - delay_s]``. Delay and dither
attenuation are exposed as properties. None of them removes the low-frequency flexure deflection
``-omega_dot/omega_n^2`` (PHYSICS.md §3): that is the dynamic error.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy import signal

from .rlg_physics import RlgCounts, RlgPhysicsParams


@dataclass(frozen=True)
class StrippedIncrements:
    """``epoch_index`` (K,) int64 global counter index of each output epoch ``t_n``;
    ``dtheta_rad`` (K,) stripped increment over ``[t_{n-1}, t_n]`` (rad, nominal scale factor)."""

    epoch_index: np.ndarray
    dtheta_rad: np.ndarray


class _Stripper:
    """Shared bookkeeping: global index, cumulative count, output epochs."""

    name = ""

    def __init__(self, params: RlgPhysicsParams, output_rate_hz: float):
        if not isinstance(params, RlgPhysicsParams):
            raise ValueError(f"params must be RlgPhysicsParams, got {type(params).__name__}")
        ratio = params.counter_rate_hz / output_rate_hz if output_rate_hz > 0 else np.inf
        if not (np.isfinite(ratio) and ratio >= 2 and abs(ratio - round(ratio)) < 1e-9):
            raise ValueError(
                f"output_rate_hz = {output_rate_hz!r} must divide counter_rate_hz = "
                f"{params.counter_rate_hz} into an integer >= 2")
        self.params = params
        self.output_rate_hz = float(output_rate_hz)
        self.decimation = int(round(ratio))
        self._h = params.dt_s
        self._sf = params.scale_factor_rad_per_pulse
        self._index = 0          # global index of the last grid point seen
        self._count = 0          # cumulative count at that point (int64 exact)
        self._started = False

    @property
    def delay_s(self) -> float:
        raise NotImplementedError

    def _cumulative(self, counts: RlgCounts) -> np.ndarray:
        if counts.start_index != self._index:
            raise ValueError(f"chunk starts at counter index {counts.start_index}, expected {self._index}")
        c = np.empty(len(counts.pulses) + 1, dtype=np.int64)
        c[0] = self._count
        np.cumsum(counts.pulses, out=c[1:])
        c[1:] += self._count
        return c

    def _epochs(self, m: int) -> np.ndarray:
        """Global indices of the output epochs in ``(index, index + m]``."""
        d = self.decimation
        first = (self._index // d + 1) * d
        return np.arange(first, self._index + m + 1, d, dtype=np.int64)

    def _advance(self, c: np.ndarray):
        self._index += len(c) - 1
        self._count = int(c[-1])


class WholePeriodStripper(_Stripper):
    """Readings at the pickoff zero crossings, linearly interpolated to ``t_n - 1/(2 f_d)``.

    Start-up: before two crossings bracket the query time the readings are extrapolated
    linearly from the first two; the first output is a start-up value.
    """

    name = "whole_period"

    def __init__(self, params: RlgPhysicsParams, output_rate_hz: float = 200.0):
        super().__init__(params, output_rate_hz)
        if params.dither_amplitude_arcsec <= 0.0:
            raise ValueError("whole_period stripping needs dither_amplitude_arcsec > 0 (no crossings)")
        self._ct = np.empty(0)   # crossing times (in counter-index units), recent ones only
        self._cc = np.empty(0)   # cumulative count at the crossings
        self._last_pick = 0.0
        self._prev = None        # stripped cumulative value at the previous epoch

    @property
    def delay_s(self) -> float:
        """``1/(2 f_d)``: half a dither period (PHYSICS.md §3, 'one-period boxcar ~ T_d/2')."""
        return 0.5 / self.params.natural_frequency_hz

    @property
    def dither_attenuation(self) -> float:
        """Sampling at the dither zero crossings nulls the dither exactly (gain 0); the residual is
        the crossing-interpolation error, below ``A |x1 x2 (x1 + x2)|/6`` with ``|x| <= omega_d h``."""
        return 0.0

    def _value_at(self, q: np.ndarray) -> np.ndarray:
        t, c = self._ct, self._cc
        if len(t) < 2:
            raise ValueError("whole_period stripping needs at least two dither crossings before the "
                             "first output epoch")
        j = np.clip(np.searchsorted(t, q) - 1, 0, len(t) - 2)
        return c[j] + (c[j + 1] - c[j]) * (q - t[j]) / (t[j + 1] - t[j])

    def process(self, counts: RlgCounts) -> StrippedIncrements:
        c = self._cumulative(counts)
        p = np.asarray(counts.pickoff_rad, dtype=np.float64)
        p0, p1 = p[:-1], p[1:]
        k = np.flatnonzero((p0 == 0.0) | (p0 * p1 < 0.0))
        alpha = p0[k] / (p0[k] - p1[k])
        alpha[p0[k] == 0.0] = 0.0
        t_new = self._index + k + alpha
        c_new = c[k] + alpha * (c[k + 1] - c[k])
        self._ct = np.concatenate([self._ct, t_new])
        self._cc = np.concatenate([self._cc, c_new])
        epochs = self._epochs(len(c) - 1)
        tau = self.delay_s / self._h
        out = np.empty(len(epochs))
        if len(epochs):
            vals = self._value_at(epochs - tau)
            if self._prev is None:
                self._prev = float(self._value_at(np.array([-tau]))[0])
            out[0] = vals[0] - self._prev
            out[1:] = np.diff(vals)
            self._prev = float(vals[-1])
            # keep only the crossings that later queries can still need
            keep = max(0, np.searchsorted(self._ct, epochs[-1] - tau) - 2)
            self._ct = self._ct[keep:]
            self._cc = self._cc[keep:]
        self._advance(c)
        return StrippedIncrements(epochs, out * self._sf)


class FirStripper(_Stripper):
    """Equiripple linear-phase FIR on the cumulative count, evaluated at the output epochs.

    The filter has unit DC gain; ``taps`` must be odd. Start-up: the history before the first
    point is taken as the first cumulative count (no rotation, no dither before t0), so the
    first ``taps / decimation`` outputs carry a start-up transient.
    """

    name = "fir"

    def __init__(self, params: RlgPhysicsParams, output_rate_hz: float = 200.0, taps: int = 51,
                 passband_hz: float = 50.0, notch_half_width_hz: float = 25.0):
        super().__init__(params, output_rate_hz)
        fs = params.counter_rate_hz
        fd = params.natural_frequency_hz
        if not (isinstance(taps, (int, np.integer)) and taps % 2 == 1 and 11 <= taps <= 4001):
            raise ValueError(f"taps = {taps!r} must be an odd integer in [11, 4001]")
        if not (0.0 < passband_hz < fd - notch_half_width_hz - 20.0 and notch_half_width_hz > 0.0):
            raise ValueError(f"passband_hz = {passband_hz!r} must lie in (0, f_d - notch_half_width_hz"
                             f" - 20) = (0, {fd - notch_half_width_hz - 20.0}) Hz")
        bands = [0.0, passband_hz, fd - notch_half_width_hz, fd + notch_half_width_hz]
        desired = [1.0, 0.0]
        weight = [1.0, 300.0]
        if 1.8 * fd < 0.5 * fs - 10.0:
            bands += [1.8 * fd, 0.5 * fs]
            desired.append(0.0)
            weight.append(1.0)
        h = signal.remez(int(taps), bands, desired, weight=weight, fs=fs, maxiter=100)
        self.taps = h / h.sum()
        self.passband_hz = passband_hz
        att = self.attenuation_db(np.array([fd]))[0]
        if att < 60.0:
            raise ValueError(f"FIR design for f_d = {fd} Hz with {taps} taps reaches only {att:.1f} dB "
                             f"at f_d (need >= 60 dB); use more taps")
        self._hist = None  # last taps-1 cumulative counts (float)
        self._prev = None

    @property
    def delay_s(self) -> float:
        """Group delay of the linear-phase FIR, ``(L - 1)/2`` counter intervals."""
        return 0.5 * (len(self.taps) - 1) * self._h

    def attenuation_db(self, f_hz: np.ndarray) -> np.ndarray:
        """Stop-band attenuation ``-20 log10 |H(f)|`` of the taps at frequencies ``f_hz``."""
        _, hf = signal.freqz(self.taps, worN=np.asarray(f_hz, dtype=float), fs=self.params.counter_rate_hz)
        return -20.0 * np.log10(np.abs(hf))

    @property
    def dither_attenuation(self) -> float:
        """``|H(f_d)|`` of the filter (amplitude gain left on the dither)."""
        return float(10.0 ** (-self.attenuation_db(np.array([self.params.natural_frequency_hz]))[0] / 20.0))

    def process(self, counts: RlgCounts) -> StrippedIncrements:
        c = self._cumulative(counts)
        n = len(self.taps)
        if self._hist is None:
            self._hist = np.full(n - 1, float(c[0]))
            self._prev = float(c[0])
        x = np.concatenate([self._hist, c[1:].astype(np.float64)])
        epochs = self._epochs(len(c) - 1)
        # x[j] holds the cumulative count at global index (index + 1 - (n - 1) + j)
        ends = epochs - (self._index + 1 - (n - 1))
        win = sliding_window_view(x, n)[ends - (n - 1)]
        vals = win @ self.taps[::-1]
        out = np.empty(len(epochs))
        if len(epochs):
            out[0] = vals[0] - self._prev
            out[1:] = np.diff(vals)
            self._prev = float(vals[-1])
        self._hist = x[len(x) - (n - 1):].copy()
        self._advance(c)
        return StrippedIncrements(epochs, out * self._sf)


class PickoffSubtractionStripper(_Stripper):
    """Cumulative count minus ``gain x pickoff / SF``, read at the output epochs."""

    name = "pickoff_subtraction"

    def __init__(self, params: RlgPhysicsParams, output_rate_hz: float = 200.0, gain: float = 1.0):
        super().__init__(params, output_rate_hz)
        if not (np.isfinite(gain) and 0.5 <= gain <= 2.0):
            raise ValueError(f"gain = {gain!r} is outside the allowed range [0.5, 2.0]")
        self.gain = float(gain)
        self._prev = None

    @property
    def delay_s(self) -> float:
        """No filter: the increments are exact up to quantization and the dither residual."""
        return 0.0

    @property
    def dither_attenuation(self) -> float:
        """Residual dither gain ``|1 - gain / (1 + SFE)|`` (pickoff taken as exact in rad)."""
        return abs(1.0 - self.gain / (1.0 + 1e-6 * self.params.scale_factor_error_ppm))

    def process(self, counts: RlgCounts) -> StrippedIncrements:
        c = self._cumulative(counts)
        d = c.astype(np.float64) - self.gain * np.asarray(counts.pickoff_rad) / self._sf
        if self._prev is None:
            self._prev = float(d[0])
        epochs = self._epochs(len(c) - 1)
        vals = d[epochs - self._index]
        out = np.empty(len(epochs))
        if len(epochs):
            out[0] = vals[0] - self._prev
            out[1:] = np.diff(vals)
            self._prev = float(vals[-1])
        self._advance(c)
        return StrippedIncrements(epochs, out * self._sf)


STRIPPERS = {cls.name: cls for cls in (WholePeriodStripper, FirStripper, PickoffSubtractionStripper)}


def make_stripper(name: str, params: RlgPhysicsParams, output_rate_hz: float = 200.0, **options):
    """Build a stripper by name: ``"whole_period"``, ``"fir"`` or ``"pickoff_subtraction"``."""
    if name not in STRIPPERS:
        raise ValueError(f"stripping method {name!r} is unknown; choose one of {sorted(STRIPPERS)}")
    return STRIPPERS[name](params, output_rate_hz, **options)
