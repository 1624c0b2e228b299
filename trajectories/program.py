"""Compile a validated :class:`~trajectories.spec.MotionSpec` into closed-form motion terms.

The motion is the composition of

- a **path**: speed ``V(t)``, path heading ``chi(t)`` and flight-path angle ``gamma(t)``,
  each a sum of smoothstep ramps (turns ramp the *rate* of heading, so ``chi`` is a sum of
  smoothstep integrals); the bank of a coordinated turn is ``atan(V chi' / g0)``;
- a chain of **body rotations** after the path attitude and the constant mount rotation:
  rate-table spins and angular vibrations about fixed body axes, and classical coning;
- **linear offsets** of the sensor point: linear vibration in the path-body frame and the
  lever arm (rotated by the full attitude).

Vibrations are sums of tones; a random vibration's tones realise its acceleration PSD
(:func:`psd_tones`), so random motion is as exact as tonal motion.

Continuity: every term is C3 in time (smoothstep ramps, smoothstep envelopes), so the body
rate is C2, angular acceleration C1, angular jerk continuous and its derivative bounded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np

from ins_sim.core.rotations import euler_to_dcm, skew
from ins_sim.core.units import STANDARD_GRAVITY

from . import jet as J
from .jet import Jet
from .profiles import _AFTER, _INSIDE, RAMP_TABLE, envelope, smoothstep, tones
from .spec import (
    Accelerate,
    AngularAcceleration,
    AngularVibration,
    Climb,
    Coning,
    Decelerate,
    Descend,
    Hold,
    LinearVibration,
    MotionSpec,
    PsdTable,
    RandomAngularVibration,
    RandomVibration,
    Rate,
    Sculling,
    Turn,
    Vibration,
)

#: Nominal gravity used only to set the bank angle of coordinated turns, m/s^2.
G0_BANK = STANDARD_GRAVITY


@dataclass(frozen=True)
class Ramp:
    """``delta * S((t - t0)/T)`` integrated ``n_int`` times (0: step, 1: ramp, 2: parabola)."""

    t0: float
    duration: float
    delta: float
    n_int: int = 0

    def jet(self, t: np.ndarray, order: int) -> Jet:
        if float(t.max()) <= self.t0:  # not started anywhere in t
            return Jet.constant(0.0, order, t.shape)
        return smoothstep(t, self.t0, self.duration, order, self.n_int) * self.delta

    def value(self, t: float) -> float:
        """Scalar value at one time (fast path for the ODE right-hand side)."""
        u = (t - self.t0) / self.duration
        if u <= 0.0:
            return 0.0
        coef = _INSIDE_LISTS[self.n_int] if u < 1.0 else _AFTER_LISTS[self.n_int]
        acc = 0.0
        for a in reversed(coef):  # Horner
            acc = acc * u + a
        return self.delta * acc * self.duration**self.n_int


_INSIDE_LISTS = [list(c) for c in _INSIDE]
_AFTER_LISTS = [list(c) for c in _AFTER]


def _sum_ramps(base: float, ramps: list[Ramp], t: np.ndarray, order: int) -> Jet:
    out = Jet.constant(base, order, t.shape)
    for r in ramps:
        out = out + r.jet(t, order)
    return out


@dataclass(frozen=True)
class Window:
    """An active time window with the highest frequency of the term (for quadrature)."""

    start: float
    end: float
    f_max_hz: float

    def overlaps(self, t_lo: float, t_hi: float) -> bool:
        return self.end > t_lo and self.start < t_hi


@dataclass(frozen=True)
class AxisRotation:
    """Rotation by ``beta(t)`` about the fixed unit body axis ``axis`` (Rodrigues).

    ``beta`` is either ramped rate (``ramps``, integrated smoothsteps) or an enveloped sum of
    tones. ``R = I + sin(beta) K + (1 - cos(beta)) K^2``, ``K = [axis x]``.
    """

    axis: np.ndarray
    window: Window
    ramps: tuple[Ramp, ...] = ()
    tone_f: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tone_a: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tone_p: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ramp_s: float = 0.0
    net_rate: float = 0.0
    merged_from: AxisRotation | None = field(default=None, compare=False, repr=False)

    def angle(self, t: np.ndarray, order: int, split: tuple[np.ndarray, np.ndarray] | None = None) -> Jet:
        """The angle jet; ``split = (t_base, tau)`` passes the tone phases as
        ``t = t_base + tau`` (:func:`.profiles.tones`)."""
        if self.ramps:
            return _sum_ramps(0.0, list(self.ramps), t, order)
        env = envelope(t, self.window.start, self.window.end, self.ramp_s, order)
        return env * tones(t, self.tone_f, self.tone_a, self.tone_p, order, split)

    def matrix(self, t: np.ndarray, order: int, split: tuple[np.ndarray, np.ndarray] | None = None) -> Jet:
        s, c = J.sin_cos(self.angle(t, order, split))
        k = skew(self.axis)
        k2 = k @ k
        out = s.c[..., None, None] * k - c.c[..., None, None] * k2
        out[0] += np.eye(3) + k2
        return Jet(out)


@dataclass(frozen=True)
class ConingRotation:
    """Classical coning: rotation by ``alpha(t)`` about ``u(t) = cos(wt) e2 + sin(wt) e3``.

    ``(e1, e2, e3)`` are the columns of ``frame`` with ``e1`` the cone axis; the body's ``e1``
    axis sweeps a cone of half-angle ``alpha`` around it. ``alpha`` fades in and out with a
    smoothstep envelope.
    """

    frame: np.ndarray
    half_angle_rad: float
    frequency_hz: float
    window: Window
    ramp_s: float

    def matrix(self, t: np.ndarray, order: int, split: tuple[np.ndarray, np.ndarray] | None = None) -> Jet:
        """``split`` is accepted for the interface of :class:`AxisRotation` and not used: the
        cone phase ``w t`` is evaluated at ``t``."""
        w = 2.0 * math.pi * self.frequency_hz
        alpha = envelope(t, self.window.start, self.window.end, self.ramp_s, order) * self.half_angle_rad
        sa, ca = J.sin_cos(alpha)
        phase = Jet.constant(0.0, order, t.shape)
        phase.c[0] = w * t
        if order >= 1:
            phase.c[1] = w
        su, cu = J.sin_cos(phase)
        e2, e3 = self.frame[:, 1], self.frame[:, 2]
        u = Jet(cu.c[..., None] * e2 + su.c[..., None] * e3)  # (P+1, N, 3)
        k = Jet(skew(u.c))  # linear in u, so coefficient-wise
        k2 = u[..., :, None] * u[..., None, :] - np.eye(3)  # [u x]^2 = u u^T - I for |u| = 1
        return sa[..., None, None] * k + (1.0 - ca)[..., None, None] * k2 + np.eye(3)


@dataclass(frozen=True)
class LinearOffset:
    """Sensor displacement ``axis * E(t) * sum_j -(a_j / w_j^2) sin(w_j t + p_j)`` in path-body axes.

    ``a_j`` are acceleration amplitudes (m/s^2): in the steady part of the envelope the
    displacement's second derivative is ``sum_j a_j sin(w_j t + p_j)``.
    """

    axis: np.ndarray
    window: Window
    tone_f: np.ndarray
    tone_a: np.ndarray
    tone_p: np.ndarray
    ramp_s: float

    @property
    def tone_amplitude_m(self) -> np.ndarray:
        """Displacement amplitudes ``-a_j / w_j^2``."""
        return -self.tone_a / (2.0 * math.pi * self.tone_f) ** 2

    def displacement(self, t: np.ndarray, order: int, split: tuple[np.ndarray, np.ndarray] | None = None) -> Jet:
        env = envelope(t, self.window.start, self.window.end, self.ramp_s, order)
        s = env * tones(t, self.tone_f, self.tone_amplitude_m, self.tone_p, order, split)
        return s[..., None] * self.axis


Rotation = AxisRotation | ConingRotation


@dataclass(frozen=True)
class Program:
    """The compiled motion: path ramps, rotation chain, offsets and where each is active."""

    earth: str
    gravity_m_per_s2: float
    duration_s: float
    pos0: np.ndarray
    speed0: float
    heading0: float
    fpa0: float
    speed_ramps: tuple[Ramp, ...]
    heading_ramps: tuple[Ramp, ...]
    fpa_ramps: tuple[Ramp, ...]
    C_mount: np.ndarray
    rotations: tuple[Rotation, ...]
    offsets: tuple[LinearOffset, ...]
    lever_arm_b: np.ndarray
    path_windows: tuple[Window, ...]
    knots: np.ndarray

    def path(self, t: np.ndarray, order: int) -> tuple[Jet, Jet, Jet]:
        """Speed, path heading and flight-path angle jets."""
        v = _sum_ramps(self.speed0, list(self.speed_ramps), t, order)
        chi = _sum_ramps(self.heading0, list(self.heading_ramps), t, order)
        gamma = _sum_ramps(self.fpa0, list(self.fpa_ramps), t, order)
        return v, chi, gamma

    def path_values(self, t: float) -> tuple[float, float, float]:
        """Speed, path heading and flight-path angle at one time."""
        return (
            self.speed0 + sum(r.value(t) for r in self.speed_ramps),
            self.heading0 + sum(r.value(t) for r in self.heading_ramps),
            self.fpa0 + sum(r.value(t) for r in self.fpa_ramps),
        )

    @cached_property
    def _ramp_rows(self) -> np.ndarray:
        """All path ramps as rows ``(q, t0, duration, delta, n_int)``."""
        rows = [
            (q, r.t0, r.duration, r.delta, r.n_int)
            for q, ramps in enumerate((self.speed_ramps, self.heading_ramps, self.fpa_ramps))
            for r in ramps
        ]
        return np.array(rows, dtype=float).reshape(-1, 5)

    def path_table(self, t_lo: float, t_hi: float) -> tuple[np.ndarray, np.ndarray]:
        """The path on ``[t_lo, t_hi]`` for the compiled evaluator: ``(base, ramps)``.

        ``base[q]`` (``q`` = speed, heading, flight-path angle) holds Taylor coefficients in
        ``t - t_lo`` of the initial value plus every ramp already finished at ``t_lo``
        (beyond its end a ramp is a polynomial of degree ``n_int <= 2``, so three
        coefficients are exact); ``ramps`` rows ``(q, t0, duration, delta, n_int)`` are the
        ramps that are not finished at ``t_lo`` and start before ``t_hi``.
        """
        rows = self._ramp_rows
        base = np.zeros((3, 3))
        base[:, 0] = (self.speed0, self.heading0, self.fpa0)
        q, t0, dur, delta, n_int = rows.T
        done = t0 + dur <= t_lo
        if np.any(done):
            n_i = n_int[done].astype(int)
            u = (t_lo - t0[done]) / dur[done]
            tab = RAMP_TABLE[1, n_i, :3, :3]  # (n, k, j): after-polynomials, degree <= 2
            poly = tab[..., 0] + u[:, None] * (tab[..., 1] + u[:, None] * tab[..., 2])
            coef = (delta[done] * dur[done] ** n_i)[:, None] * poly / dur[done][:, None] ** np.arange(3)
            np.add.at(base, q[done].astype(int), coef)
        return base, np.ascontiguousarray(rows[~done & (t0 < t_hi)])

    @cached_property
    def profile_knots(self) -> np.ndarray:
        """Every time where a term switches polynomial piece (ramp starts and ends, envelope
        corners): the points where the fourth derivative of a C3 profile may jump."""
        knots = (
            set(self.knots.tolist()) | set(self._ramp_rows[:, 1]) | set(self._ramp_rows[:, 1] + self._ramp_rows[:, 2])
        )
        for term in self.rotations + self.offsets:
            for r in getattr(term, "ramps", ()):
                knots |= {r.t0, r.t0 + r.duration}
            ramp = getattr(term, "ramp_s", 0.0)
            if ramp:
                w = term.window
                knots |= {w.start, w.start + ramp, w.end - ramp, w.end}
        return np.array(sorted(k for k in knots if math.isfinite(k)))

    @cached_property
    def _window_table(self) -> np.ndarray:
        """Rows ``(start, end, f_max_hz)`` of every term's active window."""
        windows = [r.window for r in self.rotations] + [o.window for o in self.offsets] + list(self.path_windows)
        return np.array([(w.start, w.end, w.f_max_hz) for w in windows], dtype=float).reshape(-1, 3)

    def f_max_hz(self, t_lo: float, t_hi: float) -> float:
        """Highest frequency content of the terms active in ``[t_lo, t_hi]`` (for quadrature)."""
        w = self._window_table
        active = (w[:, 1] > t_lo) & (w[:, 0] < t_hi)  # Window.overlaps
        return float(w[active, 2].max()) if np.any(active) else 0.0


def _cone_frame(axis: np.ndarray) -> np.ndarray:
    """Right-handed frame with the cone axis first; cyclic for the body axes."""
    a = np.asarray(axis, dtype=float)
    for i in range(3):
        if abs(a[i] - 1.0) < 1e-15:
            return np.eye(3)[:, [i, (i + 1) % 3, (i + 2) % 3]]
    ref = np.eye(3)[int(np.argmin(np.abs(a)))]
    e2 = np.cross(a, ref)
    e2 /= np.linalg.norm(e2)
    return np.column_stack([a, e2, np.cross(a, e2)])


def _vib_ramp(seg: Vibration, f_low: float) -> float:
    if seg.ramp_s is not None:
        return seg.ramp_s
    return min(seg.duration_s / 4.0, max(0.05, 3.0 / f_low))


def _tone_arrays(seg: AngularVibration | LinearVibration) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (
        np.array([t.frequency_hz for t in seg.tones]),
        np.array([t.amplitude for t in seg.tones]),
        np.array([t.phase_rad for t in seg.tones]),
    )


def psd_level(psd: PsdTable, f: np.ndarray) -> np.ndarray:
    """The level at ``f`` of the PSD breakpoints ``psd`` interpolated log-log
    (:class:`~.spec.RandomVibration`): ``S_i (f / f_i)^m_i`` on ``[f_i, f_(i+1)]``,
    ``m_i = log(S_(i+1) / S_i) / log(f_(i+1) / f_i)``; the end segments extend beyond the band."""
    fb, sb = np.array(psd, dtype=float).T
    i = np.clip(np.searchsorted(fb, f, side="right") - 1, 0, len(fb) - 2)
    slope = np.log(sb[i + 1] / sb[i]) / np.log(fb[i + 1] / fb[i])
    return sb[i] * (f / fb[i]) ** slope


def psd_tones(
    psd: PsdTable, n: int, seed: int, spacing: Literal["log", "linear"]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frequencies (Hz), acceleration amplitudes and phases (rad) of ``n`` tones
    ``a_k sin(2 pi f_k t + p_k)`` realising the one-sided acceleration PSD ``psd`` over its
    band, first to last breakpoint.

    The band is cut into ``n`` bins of equal ratio (``spacing = "log"``) or equal width
    (``"linear"``); tone ``k`` sits at a random point of bin ``k`` (uniform in ``log f`` or in
    ``f``), so the tones share no common period. Its power ``a_k^2 / 2`` is the PSD's over the bin,
    ``a_k = sqrt(2 S(f_k) df_k)`` with ``df_k`` the bin width, and its phase is uniform in
    ``[0, 2 pi)``: the positions, then the phases, are drawn from
    ``numpy.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    f_lo, f_hi = psd[0][0], psd[-1][0]
    x = np.arange(n) + rng.uniform(0.0, 1.0, n)
    if spacing == "log":
        ratio = f_hi / f_lo
        f = f_lo * ratio ** (x / n)
        width = np.diff(f_lo * ratio ** (np.arange(n + 1) / n))
    else:
        df = (f_hi - f_lo) / n
        f, width = f_lo + x * df, np.full(n, df)
    amp = np.sqrt(2.0 * psd_level(psd, f) * width)
    return f, amp, rng.uniform(0.0, 2.0 * math.pi, n)


def _vibration_terms(seg: Vibration) -> tuple[list[Rotation], list[LinearOffset]]:
    t0, t1 = seg.start_s, seg.end_s
    if isinstance(seg, AngularVibration):
        f, a, p = _tone_arrays(seg)
        ramp = _vib_ramp(seg, f.min())
        return [
            AxisRotation(np.array(seg.axis), Window(t0, t1, f.max()), tone_f=f, tone_a=a, tone_p=p, ramp_s=ramp)
        ], []
    if isinstance(seg, LinearVibration):
        f, a, p = _tone_arrays(seg)
        ramp = _vib_ramp(seg, f.min())
        return [], [LinearOffset(np.array(seg.axis), Window(t0, t1, f.max()), f, a, p, ramp)]
    if isinstance(seg, Coning):
        f_hz = seg.frequency_hz
        ramp = _vib_ramp(seg, f_hz)
        return [
            ConingRotation(
                _cone_frame(np.array(seg.axis)), math.radians(seg.half_angle_deg), f_hz, Window(t0, t1, f_hz), ramp
            )
        ], []
    if isinstance(seg, Sculling):
        f_hz = seg.frequency_hz
        ramp = _vib_ramp(seg, f_hz)
        win = Window(t0, t1, f_hz)
        rot = AxisRotation(
            np.array(seg.angular_axis),
            win,
            tone_f=np.array([f_hz]),
            tone_a=np.array([math.radians(seg.angular_amplitude_deg)]),
            tone_p=np.zeros(1),
            ramp_s=ramp,
        )
        off = LinearOffset(
            np.array(seg.linear_axis),
            win,
            np.array([f_hz]),
            np.array([seg.linear_accel_amplitude_m_per_s2]),
            np.array([math.radians(seg.phase_deg)]),
            ramp,
        )
        return [rot], [off]
    if isinstance(seg, RandomVibration | RandomAngularVibration):
        f, a, p = psd_tones(seg.accel_psd, seg.tone_count, seg.seed, seg.spacing)
        win, ramp = Window(t0, t1, seg.accel_psd[-1][0]), _vib_ramp(seg, seg.accel_psd[0][0])
        if seg.quantity == "linear":
            return [], [LinearOffset(np.array(seg.axis), win, f, a, p, ramp)]
        a_angle = a / (2.0 * math.pi * f) ** 2
        return [AxisRotation(np.array(seg.axis), win, tone_f=f, tone_a=a_angle, tone_p=p, ramp_s=ramp)], []
    raise AssertionError(seg.kind)


def _spin(seg: Rate | AngularAcceleration, previous: Rotation | None) -> AxisRotation:
    """Rate-table motion about a body axis: a ``rate`` segment (spin up, hold, spin down) or an
    ``angular_acceleration`` segment (smoothstep-ramped acceleration plateau). Consecutive
    spins about the same axis merge into one rotation whose angle sums their ramps."""
    t0, t1, dur = seg.start_s, seg.end_s, seg.duration_s
    axis = np.array(seg.axis)
    ramps: tuple[Ramp, ...]
    if isinstance(seg, Rate):
        ramp = seg.ramp_s if seg.ramp_s is not None else min(1.0, dur / 4.0)
        rate = math.radians(seg.rate_deg_per_s)
        ramps = (Ramp(t0, ramp, rate, n_int=1), Ramp(t1 - ramp, ramp, -rate, n_int=1))
        peak, net = abs(rate), 0.0
    else:
        ramp = seg.jerk_time_s if seg.jerk_time_s is not None else min(0.1, dur / 4.0)
        acc = seg.accel_rad_per_s2
        ramps = (Ramp(t0, ramp, acc, n_int=2), Ramp(t1 - ramp, ramp, -acc, n_int=2))
        net = acc * (dur - ramp)
        peak = abs(net)
    start, merged = t0, None
    if isinstance(previous, AxisRotation) and previous.ramps and np.allclose(previous.axis, axis):
        ramps = previous.ramps + ramps
        net += previous.net_rate
        peak = max(peak + abs(previous.net_rate), previous.window.f_max_hz * 2 * math.pi)
        start, merged = previous.window.start, previous
    end = t1 if abs(net) < 1e-12 else math.inf
    win = Window(start, end, max(1.0 / ramp, peak / (2 * math.pi)))
    return AxisRotation(axis, win, ramps=ramps, net_rate=net, merged_from=merged)


def compile_spec(spec: MotionSpec) -> Program:
    """Turn a validated spec into closed-form terms (see the module docstring)."""
    ini = spec.initial
    if spec.earth == "wgs84":
        pos0 = np.array([math.radians(ini.lat_deg), math.radians(ini.lon_deg), ini.height_m])
    else:
        pos0 = np.array([ini.north_m, ini.east_m, -ini.height_m])
    speed_r: list[Ramp] = []
    head_r: list[Ramp] = []
    fpa_r: list[Ramp] = []
    rots: list[Rotation] = []
    offs: list[LinearOffset] = []
    windows: list[Window] = []
    knots = {0.0, spec.duration_s}
    fpa = math.radians(ini.flight_path_deg)
    for seg in spec.segments:
        t0, t1, dur = seg.start_s, seg.end_s, seg.duration_s
        if isinstance(seg, Accelerate | Decelerate):
            sign = 1.0 if isinstance(seg, Accelerate) else -1.0
            speed_r.append(Ramp(t0, dur, sign * seg.delta_speed_m_per_s))
            windows.append(Window(t0, t1, 1.0 / dur))
            knots |= {t0, t1}
        elif isinstance(seg, Turn):
            ramp = seg.ramp_s if seg.ramp_s is not None else min(2.0, dur / 4.0)
            rate = math.radians(seg.heading_change_deg) / (dur - ramp)
            head_r += [Ramp(t0, ramp, rate, n_int=1), Ramp(t1 - ramp, ramp, -rate, n_int=1)]
            windows.append(Window(t0, t1, 1.0 / ramp))
            knots |= {t0, t0 + ramp, t1 - ramp, t1}
        elif isinstance(seg, Climb | Descend):
            target = math.radians(seg.flight_path_deg)
            fpa_r.append(Ramp(t0, dur, target - fpa))
            fpa = target
            windows.append(Window(t0, t1, 1.0 / dur))
            knots |= {t0, t1}
        elif isinstance(seg, Rate | AngularAcceleration):
            spin = _spin(seg, rots[-1] if rots else None)
            if spin.merged_from is not None:
                del rots[-1]
            rots.append(spin)
        elif not isinstance(seg, Hold):
            r, o = _vibration_terms(seg)
            rots += r
            offs += o
    for seg in spec.overlays:
        r, o = _vibration_terms(seg)
        rots += r
        offs += o
    return Program(
        earth=spec.earth,
        gravity_m_per_s2=spec.gravity_m_per_s2,
        duration_s=spec.duration_s,
        pos0=pos0,
        speed0=ini.speed_m_per_s,
        heading0=math.radians(ini.heading_deg),
        fpa0=math.radians(ini.flight_path_deg),
        speed_ramps=tuple(speed_r),
        heading_ramps=tuple(head_r),
        fpa_ramps=tuple(fpa_r),
        C_mount=euler_to_dcm(np.radians(ini.mount_rpy_deg)),
        rotations=tuple(rots),
        offsets=tuple(offs),
        lever_arm_b=np.array(spec.lever_arm_m),
        path_windows=tuple(windows),
        knots=np.array(sorted(knots)),
    )
