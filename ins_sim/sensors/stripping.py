"""Dither stripping: from the RLG up/down counts on the counter grid to navigation-rate increments.

Every method outputs the increment over ``[t_{n-1}, t_n]`` at ``t_n = n D h`` (``D`` counter
intervals per output, ``h`` the counter step) *aligned with that interval*: no delay is left
in the output. A linear-phase filter or an interpolation between later dither crossings needs
samples after ``t_n``; the output for ``t_n`` is then released once they have been counted, a
*latency* (``latency_s``, at most that long after ``t_n``): a real IMU time-tags each output at
its validity time ``t_n`` (here: the epoch index of each output). A delay ``tau`` left in the
output would navigate the increment over ``[t_{n-1} - tau, t_n - tau]`` against the truth of
``[t_{n-1}, t_n]`` and leave an attitude error ``tau omega`` (1100" on 1 deg at 20 Hz for the
2.5 ms of a causal 51-tap FIR).

Three streaming methods, selectable by name through :func:`make_stripper`:

``"whole_period"``
    Read the cumulative count at the zero crossings of the dither pickoff (twice per dither
    period, the same dither phase up to sign: the dither angle is zero there, so the reading
    holds no dither), and interpolate those readings in time to ``t_n`` with the cubic
    (Lagrange) polynomial through the two crossings before and the two after ``t_n``
    (latency: up to one dither period, ``1/f_d``). Crossing times are interpolated between grid
    points, where the dither angle is linear to second order (its curvature
    ``-omega_d^2 theta`` vanishes at ``theta = 0``). Pass-band error: the cubic interpolation
    error of a tone at ``f`` sampled every ``T = 1/(2 f_d)``, ``O((2 pi f T)^4)``; linear
    interpolation between the crossings would have ``(2 pi f)^2 T^2/12``, a gain loss that acts
    like an extra ``K1 = 1/(48 f_d^2)``, 0.8 of the flexure's own ``1/omega_nat^2`` (docs/physics.md §2.4).
``"fir"``
    Linear-phase FIR low-pass (:func:`design_fir`) applied to the cumulative count and evaluated
    *centred* on the output epochs (zero phase; latency ``(L - 1)/2`` counter intervals, 10 ms
    for the default span of 20 ms: 201 taps at 10 kHz, 401 at 20 kHz; a design whose gain exceeds
    ``FIR_MAX_GAIN`` anywhere is refused). Constrained least squares: unit DC gain, a maximally
    flat pass band (``H = 1 + O(f^8)``: the 2nd, 4th and 6th moments of the taps vanish), exact
    zeros at 9 frequencies across ``f_d +- 25 Hz``, and weighted least squares elsewhere (pass
    band 0-120 Hz, notch ``f_d +- 25 Hz`` weight 1e6, ``1.8 f_d`` to Nyquist weight 1).
    A pass-band gain error ``1 - |H(f)|`` is an error ``(1 - |H|)/(2 pi f)^2`` on the gyro's
    dynamic-error coefficient ``K1`` (the flexure's ``1/omega_nat^2`` is a gain ``1 - (f/f_n)^2``),
    so it is stated as that ratio. Default design at 10 kHz for f_d = 380 / 440 / 520 Hz:
    ``(1 - |H|)/(2 pi f)^2 / K1`` = 4.0e-5 / 2.4e-5 / 1.0e-5 at 20 Hz, 8.5e-3 / 5.1e-3 / 2.7e-3
    at 50 Hz, 0.32 / 0.21 / 0.19 at 100 Hz and 1.2-4.2 at 150-200 Hz (the filter is not
    transparent there: 13-23% gain loss at 150 Hz); >= 180 dB over
    f_d +- 25 Hz, >= 52 dB from 1.8 f_d. (A 51-tap equiripple design has 4.2 at every frequency
    up to 50 Hz, i.e. it adds four times the flexure's K1: 1.15% at 20 Hz.)
    Content between ~120 Hz and the stop band aliases on decimation.
``"pickoff_subtraction"``
    Subtract the pickoff angle, scaled from rad to pulses by the nominal scale factor, from the
    cumulative count, then decimate (read the difference at the output epochs). No filter, no
    latency; its dither residual is the pickoff scale mismatch (here the scale-factor error,
    ``SFE x amplitude``).

``delay_s`` (0 for all three) is the delay of the output relative to the true increment over
its interval; ``latency_s`` when it is released. None of them removes the low-frequency flexure
deflection ``-omega_dot/omega_nat^2`` (docs/physics.md §5.4): that is the dynamic error.

Start-up: where a method would need counts from before the first point (FIR epochs within half
the filter span of it; whole-period epochs before the second crossing) it takes the
pickoff-referenced reading ``c - pickoff/SF`` at the epoch instead (the pickoff-subtraction
value, exact up to its ``SFE x amplitude`` and the count's remainder): the first increments
are then good to about a pulse. (Padding the history with the first count instead leaves the
dither in the first outputs: ~38" = 16 pulses on every gyro of the navigation-grade triad,
enough for the EKF's gate to reject every measurement.)
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy import signal

from .rlg_physics import RlgCounts, RlgPhysicsParams


@dataclass(frozen=True)
class StrippedIncrements:
    """The outputs released by one ``process`` call (consecutive epochs, continuing the previous
    call's; ``K`` need not equal the chunk's number of epochs: latency, module docstring).
    ``epoch_index`` (K,) int64 global counter index of each output epoch ``t_n``;
    ``dtheta_rad`` (K,) stripped increment over ``[t_{n-1}, t_n]`` (rad, nominal scale factor)."""

    epoch_index: np.ndarray
    dtheta_rad: np.ndarray


#: exact zeros of the FIR across the dither notch (design_fir)
FIR_NOTCH_ZEROS = 9
#: least FIR attenuation over the dither notch: a 100-pulse dither leaves < 1e-3 pulse
FIR_MIN_NOTCH_DB = 100.0
#: FIR span (s) when the design leaves the length to the counter rate: 201 taps at 10 kHz
FIR_SPAN_S = 0.02
#: largest FIR gain at any frequency: beyond it the design amplifies out-of-band motion (201
#: taps at 20 kHz with a 560 Hz dither: 169 at 994 Hz; 401 taps: 1.0)
FIR_MAX_GAIN = 1.05


@dataclass(frozen=True)
class FirDesign:
    """The FIR stripping filter's design choices (:func:`design_fir`): odd length ``taps`` (None:
    a span of :data:`FIR_SPAN_S` at the counter rate, :meth:`length`), the pass band edge
    ``passband_hz``, the notch ``f_d +- notch_half_width_hz`` and the order of flatness at DC
    ``flat_order``."""

    taps: int | None = None
    passband_hz: float = 120.0
    notch_half_width_hz: float = 25.0
    flat_order: int = 3

    def length(self, fs_hz: float) -> int:
        """The number of taps at the counter rate ``fs_hz``: ``taps``, or the odd length spanning
        :data:`FIR_SPAN_S`."""
        return self.taps if self.taps is not None else 2 * round(FIR_SPAN_S * fs_hz / 2.0) + 1


@functools.lru_cache(maxsize=64)
def _design_fir_cached(*args) -> np.ndarray:
    h = _design_fir(*args)
    h.setflags(write=False)
    return h


def design_fir(
    fs_hz: float, fd_hz: float, design: FirDesign = FirDesign(), notch_zeros: int = 9, grid: int = 4001
) -> np.ndarray:
    """Symmetric FIR taps (length ``taps`` of ``design``, odd) for dither stripping: constrained
    least squares.

    With ``M = (taps - 1)/2`` and the zero-phase response ``H(f) = a_0 + 2 sum_k a_k cos(2 pi f k/fs)``
    (``h_{M +- k} = a_k``), the linear equality constraints are ``H(0) = 1``, the vanishing even
    moments ``sum_k k^(2m) h_k = 0`` for ``m = 1..flat_order`` (``H = 1 + O(f^(2 flat_order + 2))``,
    maximally flat at DC; the moments are written in ``k/M`` for conditioning) and ``H = 0`` at
    ``notch_zeros`` equally spaced frequencies over ``f_d +- notch_half_width_hz``. Subject to
    them, the weighted squared error on a ``grid``-point frequency grid is minimised (desired 1 on
    ``[0, passband_hz]`` weight 1, 0 over the notch weight 1e6 and from ``1.8 f_d`` to Nyquist
    weight 1, transition bands weight 1e-3), by the null-space method.
    The designs are cached (a triad builds three, ~0.1-0.2 s each).
    """
    return _design_fir_cached(
        float(fs_hz),
        float(fd_hz),
        int(design.length(fs_hz)),
        float(design.passband_hz),
        float(design.notch_half_width_hz),
        int(design.flat_order),
        int(notch_zeros),
        int(grid),
    ).copy()


def _design_fir(fs_hz, fd_hz, taps, passband_hz, notch_half_width_hz, flat_order, notch_zeros, grid):
    m = (int(taps) - 1) // 2
    k = np.arange(m + 1)

    def rows(f):
        c = np.cos(2.0 * np.pi * np.outer(np.atleast_1d(f), k) / fs_hz)
        c[:, 1:] *= 2.0
        return c

    f = np.linspace(0.0, 0.5 * fs_hz, grid)
    w = np.full(grid, 1e-3)
    d = np.zeros(grid)
    w[f <= passband_hz] = 1.0
    d[f <= passband_hz] = 1.0
    w[f >= 1.8 * fd_hz] = 1.0
    w[np.abs(f - fd_hz) <= notch_half_width_hz] = 1e6
    x = k / m
    g_rows = [rows(0.0)[0]] + [np.r_[0.0, 2.0 * x[1:] ** (2 * j)] for j in range(1, flat_order + 1)]
    g_rows += list(rows(np.linspace(fd_hz - notch_half_width_hz, fd_hz + notch_half_width_hz, notch_zeros)))
    g_mat = np.array(g_rows)
    g_val = np.zeros(len(g_rows))
    g_val[0] = 1.0
    # particular solution and null space of the constraints from the SVD of the small (13, M+1)
    # matrix; the least squares in the null space by its normal equations (condition ~1e3: the
    # constraints remove the ill-conditioned directions), formed with einsum rather than BLAS
    # (a threaded BLAS on a loaded 2-core machine makes the design 30x slower)
    u, s, vt = np.linalg.svd(g_mat)
    a_p = vt[: len(s)].T @ (u.T @ g_val / s)
    null = vt[len(s) :].T
    cn = np.einsum("gk,kn->gn", rows(f), null)
    r = d - rows(f) @ a_p
    wc = cn * w[:, None]
    z = np.linalg.solve(np.einsum("gn,gm->nm", wc, cn), np.einsum("gn,g->n", wc, r))
    a_k = a_p + null @ z
    return np.concatenate([a_k[:0:-1], a_k])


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
                f"{params.counter_rate_hz} into an integer >= 2"
            )
        self.params = params
        self.output_rate_hz = float(output_rate_hz)
        self.decimation = round(ratio)
        self._h = params.dt_s
        self._sf = params.scale_factor_rad_per_pulse
        self._index = 0  # global index of the last grid point seen
        self._count = 0  # cumulative count at that point (int64 exact)
        self._next = 0  # global index of the next epoch whose value is not yet known
        self._prev: float | None = None  # stripped cumulative value at the last released epoch
        self._startup_end = 0  # epochs below this global index take their start-up value
        self._start: dict[int, float] = {}  # start-up epoch -> pickoff-referenced cumulative value

    @property
    def delay_s(self) -> float:
        """Delay of the output relative to the true increment over its interval: 0 (aligned)."""
        return 0.0

    @property
    def latency_s(self) -> float:
        """Longest time after ``t_n`` at which the output for ``t_n`` is released."""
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

    def _release(self, epochs: np.ndarray, vals: np.ndarray) -> StrippedIncrements:
        """Increments between consecutive released epoch values (the value at epoch 0 only starts
        the differences)."""
        if len(epochs) and self._prev is None:
            self._prev = float(vals[0])
            self._next = int(epochs[0]) + self.decimation
            epochs, vals = epochs[1:], vals[1:]
        out = np.empty(len(epochs))
        if len(epochs):
            out[0] = vals[0] - self._prev
            out[1:] = np.diff(vals)
            self._prev = float(vals[-1])
            self._next = int(epochs[-1]) + self.decimation
        return StrippedIncrements(epochs, out * self._sf)

    def _advance(self, c: np.ndarray):
        self._index += len(c) - 1
        self._count = int(c[-1])

    def _note_startup(self, counts: RlgCounts, c: np.ndarray) -> None:
        """Record ``c - pickoff/SF`` at the start-up epochs of this chunk (before ``_advance``)."""
        d = self.decimation
        first = -(-self._index // d) * d
        for e in range(first, min(self._index + len(c) - 1, self._startup_end - 1) + 1, d):
            i = e - self._index
            self._start[e] = float(c[i]) - float(counts.pickoff_rad[i]) / self._sf

    def _startup_values(self, epochs: np.ndarray, vals: np.ndarray, start_up: np.ndarray) -> np.ndarray:
        """``vals`` with the start-up epochs (mask ``start_up``) replaced by their recorded values."""
        if start_up.any():
            vals = vals.copy()
            for i in np.flatnonzero(start_up):
                vals[i] = self._start.pop(int(epochs[i]))
        return vals


def lagrange_cubic(t: np.ndarray, y: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Cubic through ``(t[:, i], y[:, i])``, ``i = 0..3`` (one node set per row), at ``q``."""
    out = np.zeros(len(q))
    for i in range(4):
        w = np.ones(len(q))
        for j in range(4):
            if j != i:
                w *= (q - t[:, j]) / (t[:, i] - t[:, j])
        out += w * y[:, i]
    return out


class WholePeriodStripper(_Stripper):
    """Readings at the pickoff zero crossings, cubic-interpolated to ``t_n`` (module docstring).

    An epoch is released once two crossings after it are known. Start-up: epochs before the
    second crossing take the pickoff-referenced value (module docstring).
    """

    name = "whole_period"

    def __init__(self, params: RlgPhysicsParams, output_rate_hz: float = 200.0):
        super().__init__(params, output_rate_hz)
        if params.dither_amplitude_arcsec <= 0.0:
            raise ValueError("whole_period stripping needs dither_amplitude_arcsec > 0 (no crossings)")
        self._ct = np.empty(0)  # crossing times (in counter-index units), recent ones only
        self._cc = np.empty(0)  # cumulative count at the crossings
        self._first2: float | None = None  # time of the second crossing (start-up ends there)
        # start-up values are recorded up to two dither periods (the second crossing comes
        # within one period unless the pickoff stops, which the drive does not allow)
        self._startup_end = int(np.ceil(2.0 / (params.natural_frequency_hz * self._h)))

    @property
    def latency_s(self) -> float:
        """Two crossings after ``t_n``: one dither period ``1/f_d`` (plus one counter step)."""
        return 1.0 / self.params.natural_frequency_hz + self._h

    @property
    def dither_attenuation(self) -> float:
        """Sampling at the dither zero crossings nulls the dither exactly (gain 0); the residual is
        the crossing-interpolation error, below ``A |x1 x2 (x1 + x2)|/6`` with ``|x| <= omega_d h``."""
        return 0.0

    def process(self, counts: RlgCounts) -> StrippedIncrements:
        c = self._cumulative(counts)
        self._note_startup(counts, c)
        p = np.asarray(counts.pickoff_rad, dtype=np.float64)
        p0, p1 = p[:-1], p[1:]
        k = np.flatnonzero((p0 == 0.0) | (p0 * p1 < 0.0))
        alpha = p0[k] / (p0[k] - p1[k])
        alpha[p0[k] == 0.0] = 0.0
        self._ct = np.concatenate([self._ct, self._index + k + alpha])
        self._cc = np.concatenate([self._cc, c[k] + alpha * (c[k + 1] - c[k])])
        self._advance(c)
        t, cc = self._ct, self._cc
        if len(t) < 4:
            return self._release(np.empty(0, np.int64), np.empty(0))
        # epochs with at least two crossings after them (all crossings up to index are known)
        epochs = np.arange(self._next, int(np.ceil(t[-2])), self.decimation, dtype=np.int64)
        if not len(epochs):
            return self._release(epochs, np.empty(0))
        if self._first2 is None:
            self._first2 = float(t[1])
        j = np.clip(np.searchsorted(t, epochs, side="right") - 2, 0, len(t) - 4)
        nodes = j[:, None] + np.arange(4)
        vals = lagrange_cubic(t[nodes], cc[nodes], epochs.astype(np.float64))
        vals = self._startup_values(epochs, vals, epochs < self._first2)
        out = self._release(epochs, vals)
        # keep only the crossings that later epochs can still need
        keep = max(0, int(np.searchsorted(t, self._next, side="right")) - 3)
        self._ct, self._cc = t[keep:], cc[keep:]
        return out


class FirStripper(_Stripper):
    """Linear-phase FIR (:func:`design_fir`) on the cumulative count, centred on the output epochs.

    The filter has unit DC gain; ``taps`` must be odd. The output for ``t_n`` uses the counts up
    to ``t_n + (taps - 1)/2 h`` and is released then. Start-up: epochs whose window reaches
    before the first point take the pickoff-referenced value (module docstring).
    """

    name = "fir"

    def __init__(self, params: RlgPhysicsParams, output_rate_hz: float = 200.0, design: FirDesign = FirDesign()):
        super().__init__(params, output_rate_hz)
        taps, passband_hz = design.taps, design.passband_hz
        if taps is None:
            taps = design.length(params.counter_rate_hz)
        notch_half_width_hz, flat_order = design.notch_half_width_hz, design.flat_order
        fs = params.counter_rate_hz
        fd = params.natural_frequency_hz
        if not (isinstance(taps, (int, np.integer)) and taps % 2 == 1 and 11 <= taps <= 4001):
            raise ValueError(f"taps = {taps!r} must be an odd integer in [11, 4001]")
        if not (0.0 < passband_hz < fd - notch_half_width_hz - 20.0 and notch_half_width_hz > 0.0):
            raise ValueError(
                f"passband_hz = {passband_hz!r} must lie in (0, f_d - notch_half_width_hz"
                f" - 20) = (0, {fd - notch_half_width_hz - 20.0}) Hz"
            )
        if not (isinstance(flat_order, (int, np.integer)) and 0 <= flat_order <= 4):
            raise ValueError(f"flat_order = {flat_order!r} must be an integer in [0, 4]")
        n_constraints = 1 + flat_order + FIR_NOTCH_ZEROS
        if (taps - 1) // 2 + 1 <= n_constraints:
            raise ValueError(
                f"taps = {taps!r} is too short for the {n_constraints} design constraints "
                f"(need (taps - 1)/2 + 1 > {n_constraints}); use more taps"
            )
        h = design_fir(fs, fd, design, FIR_NOTCH_ZEROS)
        self.taps = h / h.sum()
        self.passband_hz = passband_hz
        att = self.attenuation_db(np.linspace(fd - notch_half_width_hz, fd + notch_half_width_hz, 201)).min()
        if att < FIR_MIN_NOTCH_DB:
            raise ValueError(
                f"FIR design for f_d = {fd} Hz with {taps} taps reaches only {att:.1f} dB over "
                f"f_d +- {notch_half_width_hz} Hz (need >= {FIR_MIN_NOTCH_DB} dB); use more taps"
            )
        gain = float(np.abs(signal.freqz(self.taps, worN=8192, fs=fs)[1]).max())
        if gain > FIR_MAX_GAIN:
            raise ValueError(
                f"FIR design for f_d = {fd} Hz with {taps} taps at {fs} Hz has a gain of {gain:.3g} "
                f"(allowed <= {FIR_MAX_GAIN}: it would amplify out-of-band motion); use more taps"
            )
        self._half = (len(self.taps) - 1) // 2
        self._hist: np.ndarray | None = None  # cumulative counts (float) of global indices index - taps + 2 .. index
        self._startup_end = self._half  # epochs whose window reaches before the first point

    @property
    def latency_s(self) -> float:
        """Half the filter span, ``(L - 1)/2`` counter intervals (its group delay, compensated)."""
        return self._half * self._h

    def attenuation_db(self, f_hz: np.ndarray) -> np.ndarray:
        """Stop-band attenuation ``-20 log10 |H(f)|`` of the taps at frequencies ``f_hz``."""
        _, hf = signal.freqz(self.taps, worN=np.asarray(f_hz, dtype=float), fs=self.params.counter_rate_hz)
        return -20.0 * np.log10(np.abs(hf))

    def k1_equivalent_s2(self, f_hz: np.ndarray) -> np.ndarray:
        """Pass-band gain loss as a dynamic-error coefficient, ``(1 - |H(f)|)/(2 pi f)^2`` (s^2)."""
        f = np.asarray(f_hz, dtype=float)
        _, hf = signal.freqz(self.taps, worN=f, fs=self.params.counter_rate_hz)
        return (1.0 - np.abs(hf)) / (2.0 * np.pi * f) ** 2

    @property
    def dither_attenuation(self) -> float:
        """``|H(f_d)|`` of the filter (amplitude gain left on the dither)."""
        return float(10.0 ** (-self.attenuation_db(np.array([self.params.natural_frequency_hz]))[0] / 20.0))

    def process(self, counts: RlgCounts) -> StrippedIncrements:
        c = self._cumulative(counts)
        self._note_startup(counts, c)
        n = len(self.taps)
        if self._hist is None:
            self._hist = np.full(n - 1, float(c[0]))
        x = np.concatenate([self._hist, c[1:].astype(np.float64)])
        base = self._index + 1 - (n - 1)  # global index of x[0]
        self._advance(c)
        d = self.decimation
        stop = self._index - self._half  # last epoch whose centred window is complete
        epochs = np.arange(self._next, stop + 1, d, dtype=np.int64)
        vals = np.empty(0)
        if len(epochs):
            win = sliding_window_view(x, n)[epochs - self._half - base]
            vals = self._startup_values(epochs, win @ self.taps[::-1], epochs < self._startup_end)
        self._hist = x[len(x) - (n - 1) :].copy()
        return self._release(epochs, vals)


class PickoffSubtractionStripper(_Stripper):
    """Cumulative count minus ``gain x pickoff / SF``, read at the output epochs."""

    name = "pickoff_subtraction"

    def __init__(self, params: RlgPhysicsParams, output_rate_hz: float = 200.0, gain: float = 1.0):
        super().__init__(params, output_rate_hz)
        if not (np.isfinite(gain) and 0.5 <= gain <= 2.0):
            raise ValueError(f"gain = {gain!r} is outside the allowed range [0.5, 2.0]")
        self.gain = float(gain)

    @property
    def latency_s(self) -> float:
        """No filter: each epoch is released when it is counted."""
        return 0.0

    @property
    def dither_attenuation(self) -> float:
        """Residual dither gain ``|1 - gain / (1 + SFE)|`` (pickoff taken as exact in rad)."""
        return abs(1.0 - self.gain / (1.0 + 1e-6 * self.params.scale_factor_error_ppm))

    def process(self, counts: RlgCounts) -> StrippedIncrements:
        c = self._cumulative(counts)
        d = c.astype(np.float64) - self.gain * np.asarray(counts.pickoff_rad) / self._sf
        epochs = self._epochs(len(c) - 1)
        if self._prev is None:
            self._prev = float(d[0])
        vals = d[epochs - self._index]
        self._advance(c)
        return self._release(epochs, vals)


STRIPPERS = {cls.name: cls for cls in (WholePeriodStripper, FirStripper, PickoffSubtractionStripper)}


def make_stripper(name: str, params: RlgPhysicsParams, output_rate_hz: float = 200.0, **options):
    """Build a stripper by name: ``"whole_period"``, ``"fir"`` or ``"pickoff_subtraction"``."""
    if name not in STRIPPERS:
        raise ValueError(f"stripping method {name!r} is unknown; choose one of {sorted(STRIPPERS)}")
    return STRIPPERS[name](params, output_rate_hz, **options)
