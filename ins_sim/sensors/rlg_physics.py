"""Physics-level single-axis mechanically dithered ring laser gyro on the internal counter grid.

Per counter interval ``[t_k, t_{k+1}]`` (default 10 kHz) the gyro, given the case motion in its
own input/output/spin axes (i, o, s), computes:

1. Bending of a flexible dither axis about O and S (paper eq 37, block-lags sign, compliance
   ``1/omega_b^2``), exact FOH oscillators driven by ``-omega_dot_o``, ``-omega_dot_s``.
2. The case angular acceleration about the (misaligned, bent) dither axis (paper eq 33/34 for
   the rigid misalignment, eq 36/42 for the bending)::

       omega_dot_d = omega_dot_i + (theta_s + beta_s) omega_dot_o - (theta_o + beta_o) omega_dot_s

   with ``theta_o, theta_s`` the rigid misalignment (right-handed rotations of the dither axis
   about O and S, so ``d = i + theta_s o - theta_o s``) and ``beta_o, beta_s`` the bending.
   Note: the paper's eq (35) prints ``K3 = +J theta_o`` although its own eq (34) carries
   ``-theta_o omega_dot_s``; we follow eq (33)/(34).
3. The dither flexure ``theta'' + 2 zeta omega_nat theta' + omega_nat^2 theta = drive - omega_dot_d + n``
   (paper eq 15, block-lags sign; see :mod:`ins_sim.sensors.flexure`): closed-form dither
   sinusoid + exact FOH response to ``-omega_dot_d`` + exact ZOH response to the drive noise ``n``.
4. The Sagnac angle of the block about its input axis, tilted by the bending (docs/physics.md §4.4)::

       dpsi_k = (1 + SFE) [dtheta_i + mean(beta_s) dtheta_o - mean(beta_o) dtheta_s
                           + theta_{k+1} - theta_k] + bias h + N sqrt(h) w_k

   (the rigid misalignment does not tilt the input axis, which is the reference; the flexure
   rotation about the dither axis projects on the input axis with ``d.i = 1`` to first order;
   second-order terms ``O(theta^2)`` are neglected). ``N`` is the angle random walk, ``w_k``
   standard normal.
5. The beat phase ``psi = 2 pi (pulses)`` and the Adler equation of lock-in
   ``psi' = a(t) - b sin psi`` (``a = 2 pi x Sagnac rate / SF``, ``b = 2 pi Omega_L / SF``),
   integrated by :func:`count_pulses`, and integer pulse counting ``floor`` with the fractional
   remainder carried (quantization to one pulse).

Steps 1-4 run in one fused numba pass (:func:`physics_kernel`; the dither sinusoid is evaluated
exactly every DITHER_ANCHOR global samples and rotated in between), step 5 in :func:`count_pulses`.
The test suite checks the fused pass against an independent numpy composition of
:class:`~ins_sim.sensors.flexure.DampedOscillator` and :func:`~ins_sim.sensors.flexure.dither_angle`.

All state (bending, flexure, noise streams, lock-in window, remainder) is carried across calls of
:meth:`RlgPhysics.process`, so chunked and one-shot runs are bit-identical for the same seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Self

import numpy as np
from numba import njit
from pydantic import StrictBool, model_validator

from ins_sim.core.schema import Range, Schema, field_error
from ins_sim.core.units import ARCSEC, DEG_PER_H, DEG_PER_SQRT_H

from .config import GYRO_RANGES, MIN_COUNTER_RATE_HZ, TRIAD_RANGES
from .flexure import dither_at, drive_noise_sigma, foh_discretization, quasi_static_state

#: Lock-in integration window: fully integrate the Adler equation where
#: ``|a| < max(LOCKIN_WINDOW_ACC * sqrt(|a'|), LOCKIN_WINDOW_B * b)``; outside, a near-identity
#: (averaging) transform carries the slow part of the lock-in phase (see :func:`count_pulses`).
LOCKIN_WINDOW_ACC = 4.0
LOCKIN_WINDOW_B = 20.0
#: RK4 substep: at most this much free beat phase (rad) per step inside the window. RK4 acts here
#: as Simpson quadrature of the fast ``sin psi`` (relative error ~ step^4/2880 where the phase
#: runs fastest, at the window edges, where the integrand is the small wiggle ``b/a``): 2.5 rad
#: leaves the brute-force comparison at the level of 1.5 rad (dominated by the neglected wiggle);
#: 3 rad starts to add (~1.4x), 4 rad ~3-4x.
LOCKIN_PHASE_STEP = 2.5
#: The RK4 stages of :func:`_rk4_window` take ``exp(i delta)`` by its Taylor polynomial for the
#: offset ``delta`` from an anchor lock-in phase; the anchor is moved (exact rotation) once
#: ``|delta|`` exceeds this (rad), so the relative error of the integrand is below
#: ``delta^4/24 < 3e-7``. A navigation-grade kick is ~0.02 rad: usually no re-anchoring at all.
LOCKIN_ANCHOR_RAD = 0.05

#: The dither sinusoid is evaluated exactly every this many counter intervals (global index).
DITHER_ANCHOR = 64

#: The counter rate must also exceed this multiple of the dither frequency (Nyquist with margin,
#: so that a stripping filter can null the dither fundamental and its crossings are resolved).
MIN_COUNTER_TO_DITHER = 2.2


#: The configuration's range of the rigid dither-axis misalignment, in rad.
_MISALIGNMENT_RAD = GYRO_RANGES["dither_axis_misalignment_arcsec"].scaled(ARCSEC)


class RlgPhysicsParams(Schema):
    """Physical parameters of one dithered RLG (SI inside; units in the field names).

    The dither is driven at the flexure natural frequency; ``dither_amplitude_arcsec`` is the
    peak block angle of the steady-state dither. ``dither_noise_fraction`` is the std of the
    flexure response to a white drive-noise torque relative to that amplitude (random dither:
    it randomises the beat phase at the dither turn-arounds, without which lock-in produces
    dynamic lock-in bands instead of a random walk). Bending about O and S (eq 37) has compliance
    ``1/omega_b^2`` (eq 37 normalised by the inertia: ``J_o/B``).

    Each quantity shared with :class:`~ins_sim.sensors.config.GyroConfig` has its range
    (``GYRO_RANGES``, ``TRIAD_RANGES`` for the counter rate); ``bias_deg_per_h`` is the run's
    bias (fixed + turn-on). The counter rate must be at least ``max(MIN_COUNTER_RATE_HZ,
    MIN_COUNTER_TO_DITHER * natural_frequency_hz)``.
    """

    natural_frequency_hz: Annotated[float, GYRO_RANGES["natural_frequency_hz"]] = 420.0
    q_factor: Annotated[float, GYRO_RANGES["q_factor"]] = 150.0
    dither_amplitude_arcsec: Annotated[float, GYRO_RANGES["dither_amplitude_arcsec"]] = 250.0
    dither_phase_rad: Annotated[float, Range(-2.0 * math.pi, 2.0 * math.pi)] = 0.0
    dither_noise_fraction: Annotated[float, GYRO_RANGES["dither_noise_fraction"]] = 0.0
    misalignment_o_rad: Annotated[float, _MISALIGNMENT_RAD] = 0.0
    misalignment_s_rad: Annotated[float, _MISALIGNMENT_RAD] = 0.0
    bending_enabled: StrictBool = False
    bending_natural_frequency_o_hz: Annotated[float, GYRO_RANGES["bending_natural_frequency_o_hz"]] = 2000.0
    bending_natural_frequency_s_hz: Annotated[float, GYRO_RANGES["bending_natural_frequency_s_hz"]] = 2000.0
    bending_damping_ratio_o: Annotated[float, GYRO_RANGES["bending_damping_ratio_o"]] = 0.05
    bending_damping_ratio_s: Annotated[float, GYRO_RANGES["bending_damping_ratio_s"]] = 0.05
    scale_factor_arcsec_per_pulse: Annotated[float, GYRO_RANGES["scale_factor_arcsec_per_pulse"]] = 2.42
    scale_factor_error_ppm: Annotated[float, GYRO_RANGES["scale_factor_error_ppm"]] = 0.0
    bias_deg_per_h: Annotated[float, GYRO_RANGES["bias_deg_per_h"]] = 0.0
    arw_deg_per_sqrt_h: Annotated[float, GYRO_RANGES["arw_deg_per_sqrt_h"]] = 0.0
    lock_in_deg_per_s: Annotated[float, GYRO_RANGES["lock_in_deg_per_s"]] = 0.0
    counter_rate_hz: Annotated[float, TRIAD_RANGES["counter_rate_hz"]] = 10000.0

    @model_validator(mode="after")
    def _counter_rate_resolves_the_dither(self) -> Self:
        need = max(MIN_COUNTER_RATE_HZ, MIN_COUNTER_TO_DITHER * self.natural_frequency_hz)
        if self.counter_rate_hz < need:
            raise field_error(
                f"too low for natural_frequency_hz = {self.natural_frequency_hz}: need >= "
                f"max({MIN_COUNTER_RATE_HZ}, {MIN_COUNTER_TO_DITHER} x f_d) = {need} Hz (dither below "
                "Nyquist with margin, harmonics resolved, docs/physics.md §7.2)",
                loc=("counter_rate_hz",),
                value=self.counter_rate_hz,
            )
        return self

    @property
    def omega_n_rad_per_s(self) -> float:
        return 2.0 * np.pi * self.natural_frequency_hz

    @property
    def zeta(self) -> float:
        """Damping ratio ``1/(2Q)`` (paper, after eq 10)."""
        return 0.5 / self.q_factor

    @property
    def dt_s(self) -> float:
        return 1.0 / self.counter_rate_hz

    @property
    def k1_s2(self) -> float:
        """Flexure compliance ``1/omega_nat^2`` (the paper's J, docs/physics.md §2.4), s^2."""
        return 1.0 / self.omega_n_rad_per_s**2

    @property
    def bending_compliance_o_s2(self) -> float:
        """Quasi-static bending per angular acceleration about O, ``1/omega_bo^2`` (eq 37), s^2."""
        return 1.0 / (2.0 * np.pi * self.bending_natural_frequency_o_hz) ** 2

    @property
    def bending_compliance_s_s2(self) -> float:
        return 1.0 / (2.0 * np.pi * self.bending_natural_frequency_s_hz) ** 2

    @property
    def scale_factor_rad_per_pulse(self) -> float:
        return self.scale_factor_arcsec_per_pulse * ARCSEC

    @property
    def dither_amplitude_rad(self) -> float:
        return self.dither_amplitude_arcsec * ARCSEC


@dataclass(frozen=True)
class RlgCounts:
    """Output of one chunk (M intervals, M+1 grid points; the first point is shared with the
    previous chunk).

    pulses : (M,) int64 up/down counts per counter interval.
    pickoff_rad : (M+1,) the dither angle seen by the pickoff: the drive-driven part of the
        flexure angle (sinusoid + drive-noise response). A real piezo pickoff is AC-coupled and
        band-passed around f_d, so it does not see the low-frequency dynamic deflection; we
        idealise it as exactly that band.
    flexure_dynamic_rad : (M+1,) flexure angle driven by the case acceleration (truth).
    bending_o_rad, bending_s_rad : (M+1,) dither-axis bending (zeros when disabled).
    sagnac_rad : (M,) Sagnac angle per interval before lock-in and quantization (step 4).
    tilt_rad : (M,) the bent-input-axis term ``mean(beta_s) dtheta_o - mean(beta_o) dtheta_s`` of
        step 4 (truth; zeros when bending is disabled).
    lock_in_rad : (M,) the lock-in contribution to the count per interval (rad).
    start_index : global counter index of the first grid point.
    """

    pulses: np.ndarray
    pickoff_rad: np.ndarray
    flexure_dynamic_rad: np.ndarray
    bending_o_rad: np.ndarray
    bending_s_rad: np.ndarray
    sagnac_rad: np.ndarray
    tilt_rad: np.ndarray
    lock_in_rad: np.ndarray
    start_index: int


@njit(cache=True, nogil=True)
def _near_identity(cos_psi, sin_psi, a, s, b):
    """Fast-oscillating part of the lock-in phase outside the window, to second order:
    ``delta - delta_slow = b (cos psi / a + a' sin psi / a^3)`` (two integrations by parts of
    ``delta' = -b sin psi`` with ``psi' = a``; the residual is ``O(b a'^2 / a^5)``)."""
    return b * (cos_psi / a + s * sin_psi / (a * a * a))


@njit(cache=True, nogil=True)
def _cis_small(d):
    """``(cos d, sin d)``: Taylor (error < d^6/720 < 2e-9 for |d| < 0.1), exact otherwise."""
    if abs(d) < 0.1:
        d2 = d * d
        return 1.0 - 0.5 * d2 * (1.0 - d2 / 12.0), d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0))
    return math.cos(d), math.sin(d)


@njit(cache=True, nogil=True)
def _rk4_window(ur, ui, a_start, s, b, e, dt, n):
    """RK4 of ``e' = -b sin(Phi_f(tau) + e)`` over ``n`` steps of ``dt`` from the window start,
    where the free phase is quadratic, ``Phi_f = Phi_0 + a_start tau + s tau^2 / 2``.

    ``(ur, ui) = exp(i (Phi_0 + e))`` at the start. No transcendental in the loop:
    ``u = exp(i (Phi_f + e_a))``, with ``e_a`` an anchor value of ``e``, follows at the half-step
    nodes the exact recurrence ``u <- u w, w <- w exp(i s (dt/2)^2)`` (the phase step grows
    linearly), and the stage values ``sin(Phi_f + e_a + d) = Im(u) cos d + Re(u) sin d`` use the
    Taylor polynomials of ``cos d, sin d`` to third order in the offset ``d = e - e_a``
    (re-anchored, with an exact rotation of ``u``, when ``|d| > LOCKIN_ANCHOR_RAD``). Returns
    ``e`` and ``exp(i (Phi_f + e))`` at the end.
    """
    hs = 0.5 * dt
    step0 = a_start * hs + 0.5 * s * hs * hs
    wr = math.cos(step0)
    wi = math.sin(step0)
    rr, ri = _cis_small(s * hs * hs)
    d = 0.0
    mb = -b
    for _ in range(n):
        # u0 = u, u1 = u w, u2 = u1 w' (w' = w r), then w <- w r r
        u1r = ur * wr - ui * wi
        u1i = ur * wi + ui * wr
        wr, wi = wr * rr - wi * ri, wr * ri + wi * rr
        u2r = u1r * wr - u1i * wi
        u2i = u1r * wi + u1i * wr
        wr, wi = wr * rr - wi * ri, wr * ri + wi * rr
        d2 = d * d
        f1 = mb * (ui * (1.0 - 0.5 * d2) + ur * d * (1.0 - d2 / 6.0))
        x = d + hs * f1
        x2 = x * x
        f2 = mb * (u1i * (1.0 - 0.5 * x2) + u1r * x * (1.0 - x2 / 6.0))
        x = d + hs * f2
        x2 = x * x
        f3 = mb * (u1i * (1.0 - 0.5 * x2) + u1r * x * (1.0 - x2 / 6.0))
        x = d + dt * f3
        x2 = x * x
        f4 = mb * (u2i * (1.0 - 0.5 * x2) + u2r * x * (1.0 - x2 / 6.0))
        d += dt * (f1 + 2.0 * f2 + 2.0 * f3 + f4) / 6.0
        ur = u2r
        ui = u2i
        if abs(d) > LOCKIN_ANCHOR_RAD:
            c, sn = math.cos(d), math.sin(d)
            ur, ui = ur * c - ui * sn, ur * sn + ui * c
            e += d
            d = 0.0
    c, sn = _cis_small(d)
    return e + d, ur * c - ui * sn, ur * sn + ui * c


@njit(cache=True, nogil=True)
def _inv_rate_interval(a0, a1, h):
    """``int_0^h dt / a(t)`` for ``a`` linear from ``a0`` to ``a1`` of one sign: with the mean rate
    ``a_m`` and ``y = (a1 - a0)/(a1 + a0)`` it is ``(h / a_m) atanh(y) / y``; the series
    ``atanh(y)/y = sum y^(2j)/(2j + 1)`` to ``j = 8`` (relative error < ``y^18/19 < 4e-12`` for
    ``|y| < 0.25``, the common case), else the closed form ``log1p(s h / a0) / s``."""
    inv = 1.0 / (a1 + a0)
    y = (a1 - a0) * inv
    if abs(y) < 0.25:
        y2 = y * y
        f = 1.0 + y2 * (
            1.0 / 3.0
            + y2
            * (
                1.0 / 5.0
                + y2
                * (
                    1.0 / 7.0
                    + y2 * (1.0 / 9.0 + y2 * (1.0 / 11.0 + y2 * (1.0 / 13.0 + y2 * (1.0 / 15.0 + y2 * (1.0 / 17.0)))))
                )
            )
        )
        return 2.0 * h * inv * f
    s = (a1 - a0) / h
    return math.log1p(s * h / a0) / s


@njit(cache=True, nogil=True)
def _inv_rate_integral(a0, s, t1, t2):
    """``int_{t1}^{t2} dt / (a0 + s t)`` for an interval on which ``a`` keeps its sign."""
    a1 = a0 + s * t1
    if s == 0.0:
        return (t2 - t1) / a1
    return math.log1p(s * (t2 - t1) / a1) / s


@njit(cache=True, nogil=True)
def count_pulses(inc, g, b, h, state):
    """Pulse counter with Adler lock-in, fractional remainder carried.

    inc : (M,) free beat increments per interval in pulses (Sagnac angle / SF).
    g : (M+1,) Sagnac rate at the grid points in pulses/s (case rate about the tilted input
        axis plus flexure rate, times 1 + SFE); within interval k the beat rate is taken linear,
        ``a(t) = 2 pi (g_k + (g_{k+1} - g_k)(t - t_k)/h + c_k)`` with the constant ``c_k``
        (bias, noise, hold error) set so that its integral is exactly ``2 pi inc_k``.
    b : 2 pi Omega_L / SF, rad/s of beat phase (0 disables lock-in).
    state : float64[2] = (remainder in [0, 1) pulses, 1.0 if inside a lock-in window else 0.0),
        updated in place.

    Lock-in (Adler): ``psi' = a(t) - b sin psi``. With ``psi = psi_free + delta`` the lock-in
    phase obeys ``delta' = -b sin psi``. Where ``|a|`` is small (the dither turn-arounds, or a
    rate inside the lock-in band) this is integrated by RK4 with at most LOCKIN_PHASE_STEP rad of
    beat phase per step; elsewhere ``delta`` is split into a slow part and the bounded wiggle of
    :func:`_near_identity` (added at the window entry, removed at its exit); the slow part obeys
    the averaged equation ``delta_slow' = -b^2/(2a)`` (second order in ``b``; it reproduces the
    Adler mean beat rate ``sqrt(a^2 - b^2) ~ a - b^2/(2a)`` of a constant rate above lock-in),
    with residuals ``O(b a'/a^3, b^3/a^2)``. The count uses the slow part outside windows (the
    neglected wiggle is below ``b/a`` < 1e-3 pulse). Cost: about
    ``2 LOCKIN_WINDOW_ACC^2 / LOCKIN_PHASE_STEP`` ~ 13 RK4 steps per dither turn-around; about
    0.10 / 0.12 / 0.13 us per counter sample at 380 / 440 / 520 Hz dither (the samples outside the
    windows take the short path: one closed-form ``int dt/a`` (:func:`_inv_rate_interval`) and
    the count). Accuracy: against a brute-force RK4 of the
    Adler equation over whole dither cycles the accumulated lock-in phase agrees to the size of
    the neglected wiggle (~1e-4 pulse after 130 turn-arounds; a window of 3 sqrt(a') instead of
    4 leaves ~3x more, 2 sqrt(a') 15x more).

    Returns (pulses (M,) int64, lock-in contribution (M,) in pulses).
    """
    m = inc.shape[0]
    out = np.empty(m, np.int64)
    lock = np.zeros(m)
    r = state[0]
    inside = state[1] > 0.5
    twopi = 2.0 * math.pi
    inv_twopi = 1.0 / twopi
    inv_h = 1.0 / h
    half_b2 = 0.5 * b * b
    acc2 = LOCKIN_WINDOW_ACC * LOCKIN_WINDOW_ACC
    bw2 = (LOCKIN_WINDOW_B * b) ** 2
    for k in range(m):
        e = 0.0
        if b > 0.0:
            c = inc[k] * inv_h - 0.5 * (g[k] + g[k + 1])
            a0 = twopi * (g[k] + c)
            a1 = twopi * (g[k + 1] + c)
            s = (a1 - a0) * inv_h
            # most samples: the whole interval is outside the window (min |a| >= at, a linear)
            a_min = 0.0 if (a0 > 0.0) != (a1 > 0.0) else min(abs(a0), abs(a1))
            at2 = max(acc2 * abs(s), bw2)
            if a_min * a_min >= at2 and not inside:
                e = -half_b2 * _inv_rate_interval(a0, a1, h)
            else:
                if a_min * a_min >= at2:
                    lo = h
                    hi = h
                else:
                    at = math.sqrt(at2)
                    # in-window sub-interval {tau in [0, h]: |a0 + s tau| < at}
                    if s == 0.0:
                        lo = 0.0 if abs(a0) < at else h
                        hi = h
                    else:
                        t1 = (-at - a0) / s
                        t2 = (at - a0) / s
                        lo = max(0.0, min(t1, t2))
                        hi = min(h, max(t1, t2))
                phi0 = twopi * r
                empty = lo >= hi
                # second-order averaged pull outside the window, delta_slow' = -b^2 / (2 a)
                if empty:
                    e -= half_b2 * _inv_rate_interval(a0, a1, h)
                else:
                    if lo > 0.0:
                        e -= 0.5 * b * b * _inv_rate_integral(a0, s, 0.0, lo)
                    if hi < h:
                        e -= 0.5 * b * b * _inv_rate_integral(a0, s, hi, h)
                if inside and (empty or lo > 0.0):
                    e -= _near_identity(math.cos(phi0 + e), math.sin(phi0 + e), a0, s, b)
                    inside = False
                if not empty:
                    p0 = phi0 + a0 * lo + 0.5 * s * lo * lo
                    ur = math.cos(p0 + e)
                    ui = math.sin(p0 + e)
                    if not inside:
                        jump = _near_identity(ur, ui, a0 + s * lo, s, b)
                        e += jump
                        c_j, s_j = _cis_small(jump)
                        ur, ui = ur * c_j - ui * s_j, ur * s_j + ui * c_j
                        inside = True
                    amax = max(abs(a0 + s * lo), abs(a0 + s * hi), b)
                    n = math.ceil((hi - lo) * amax / LOCKIN_PHASE_STEP)
                    if n < 1:
                        n = 1
                    e, ur, ui = _rk4_window(ur, ui, a0 + s * lo, s, b, e, (hi - lo) / n, n)
                    if hi < h:
                        e -= _near_identity(ur, ui, a0 + s * hi, s, b)
                        inside = False
        dl = e * inv_twopi
        lock[k] = dl
        r += inc[k] + dl
        nk = math.floor(r)
        r -= nk
        out[k] = np.int64(nk)
    state[0] = r
    state[1] = 1.0 if inside else 0.0
    return out, lock


@njit(cache=True, nogil=True)
def _advance(disc, st, u_prev, u_now, w):
    """One step of the exact FOH/ZOH recursion (flexure.py eq 2) for the filter state ``st``."""
    a = st[0]
    b = st[1]
    uk = u_prev + w
    du = u_now - u_prev
    st[0] = disc[0, 0] * a + disc[0, 1] * b + disc[0, 2] * uk + disc[0, 3] * du
    st[1] = disc[1, 0] * a + disc[1, 1] * b + disc[1, 2] * uk + disc[1, 3] * du


@njit(cache=True, nogil=True)
def physics_kernel(om, od, dth, i0, drive_noise, arw, st, disc, cfg, bending, pick, th_dyn, bo, bs, sagnac, tilt, rate):
    """Steps 1-4 of the module docstring over one chunk, fused in one pass.

    om, od (M+1, 3), dth (M, 3): case motion in (i, o, s). drive_noise, arw (M,): ZOH drive-noise
    torque and ARW angle per interval. st (4, 2): states (theta, theta') of the filters
    [flexure dynamic, flexure drive-noise, bending O, bending S] at the first grid point,
    updated in place to the last one. disc (4, 2, 4): ``[Phi | Gamma0 | Gamma1]`` per filter.
    cfg: (cycles per step, dither amplitude, omega_nat, dither phase, theta_o, theta_s, 1 + SFE,
    bias x h, 1/SF). Outputs (written in place): pick, th_dyn, bo, bs (M+1,), sagnac, tilt (M,)
    rad, rate (M+1,) Sagnac rate in pulses/s.
    """
    m = dth.shape[0]
    cyc, amp, wn, phase, mis_o, mis_s, one_sfe, bias_h, inv_sf = (
        cfg[0],
        cfg[1],
        cfg[2],
        cfg[3],
        cfg[4],
        cfg[5],
        cfg[6],
        cfg[7],
        cfg[8],
    )
    u_prev = 0.0
    th_prev = 0.0
    # dither sinusoid: exact (dither_at) at every DITHER_ANCHOR-th global index, rotated by the
    # constant step in between (a few ulp of error; the same operations whatever the chunking)
    rot_c = math.cos(2.0 * math.pi * cyc)
    rot_s = math.sin(2.0 * math.pi * cyc)
    anchor = i0 - i0 % DITHER_ANCHOR
    sn, cs = dither_at(anchor, cyc, 1.0, 1.0, phase)
    for _ in range(i0 - anchor):
        sn, cs = sn * rot_c + cs * rot_s, cs * rot_c - sn * rot_s
    for k in range(m + 1):
        if k > 0:
            if (i0 + k) % DITHER_ANCHOR == 0:
                sn, cs = dither_at(i0 + k, cyc, 1.0, 1.0, phase)
            else:
                sn, cs = sn * rot_c + cs * rot_s, cs * rot_c - sn * rot_s
        if k > 0 and bending:
            _advance(disc[2], st[2], -od[k - 1, 1], -od[k, 1], 0.0)
            _advance(disc[3], st[3], -od[k - 1, 2], -od[k, 2], 0.0)
        b_o = st[2, 0] if bending else 0.0
        b_s = st[3, 0] if bending else 0.0
        # eq (33)/(34) rigid misalignment + eq (36)/(42) bending tilt of the dither axis
        u = -(od[k, 0] + (mis_s + b_s) * od[k, 1] - (mis_o + b_o) * od[k, 2])
        if k > 0:
            _advance(disc[0], st[0], u_prev, u, 0.0)
            _advance(disc[1], st[1], 0.0, 0.0, drive_noise[k - 1])
        u_prev = u
        th_d = amp * sn
        thd_d = amp * wn * cs
        pk = th_d + st[1, 0]
        theta = pk + st[0, 0]
        theta_dot = thd_d + st[1, 1] + st[0, 1]
        pick[k] = pk
        th_dyn[k] = st[0, 0]
        bo[k] = b_o
        bs[k] = b_s
        rate[k] = one_sfe * (om[k, 0] + b_s * om[k, 1] - b_o * om[k, 2] + theta_dot) * inv_sf
        if k > 0:
            tl = 0.5 * (b_s + bs[k - 1]) * dth[k - 1, 1] - 0.5 * (b_o + bo[k - 1]) * dth[k - 1, 2]
            tilt[k - 1] = tl
            sagnac[k - 1] = one_sfe * ((dth[k - 1, 0] + tl) + (theta - th_prev)) + bias_h + arw[k - 1]
        th_prev = theta


class RlgPhysics:
    """Streaming physics-level dithered RLG (see the module docstring for the equations).

    Parameters
    ----------
    params : RlgPhysicsParams
    rng : numpy.random.Generator, the only source of randomness: it draws the initial count
        phase and spawns one child stream per noise source (drive noise, ARW), so each stream is
        consumed sequentially and chunking does not change the draws.
    """

    def __init__(self, params: RlgPhysicsParams, rng: np.random.Generator):
        if not isinstance(params, RlgPhysicsParams):
            raise ValueError(f"params must be RlgPhysicsParams, got {type(params).__name__}")
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        p = params
        self.params = p
        self._rng_drive, self._rng_arw = rng.spawn(2)
        h = p.dt_s
        self._h = h
        self._modes = [
            (p.omega_n_rad_per_s, p.zeta),
            (p.omega_n_rad_per_s, p.zeta),
            (2 * np.pi * p.bending_natural_frequency_o_hz, p.bending_damping_ratio_o),
            (2 * np.pi * p.bending_natural_frequency_s_hz, p.bending_damping_ratio_s),
        ]
        self._disc = np.empty((4, 2, 4))
        for j, (wn, z) in enumerate(self._modes):
            phi, g0, g1 = foh_discretization(wn, z, h)
            self._disc[j] = np.column_stack([phi, g0, g1])
        self._state: np.ndarray | None = None  # (4, 2) filter states at the last grid point
        self._noise_sigma = drive_noise_sigma(
            p.dither_noise_fraction, p.dither_amplitude_rad, p.omega_n_rad_per_s, p.zeta, h
        )
        self._arw_sigma = p.arw_deg_per_sqrt_h * DEG_PER_SQRT_H * math.sqrt(h)
        sf = p.scale_factor_rad_per_pulse
        self._cfg = np.array(
            [
                p.natural_frequency_hz * h,
                p.dither_amplitude_rad,
                p.omega_n_rad_per_s,
                p.dither_phase_rad,
                p.misalignment_o_rad,
                p.misalignment_s_rad,
                1.0 + 1e-6 * p.scale_factor_error_ppm,
                p.bias_deg_per_h * DEG_PER_H * h,
                1.0 / sf,
            ]
        )
        self._beat_b = 2.0 * np.pi * p.lock_in_deg_per_s * np.pi / 180.0 / sf
        # counter state: (fractional remainder, inside-window flag); unknown initial count phase
        self._count_state = np.array([rng.uniform(0.0, 1.0), 0.0])
        self._index = 0

    @property
    def next_index(self) -> int:
        """Global counter index of the first grid point expected in the next chunk."""
        return self._index

    def _initial_state(self, od: np.ndarray) -> np.ndarray:
        """Quasi-static start (flexure.quasi_static_state) for the first chunk's initial motion."""
        p = self.params
        h = self._h
        st = np.zeros((4, 2))
        if p.bending_enabled:
            for j, ax in ((2, 1), (3, 2)):
                st[j] = quasi_static_state(*self._modes[j], -od[0, ax], -(od[1, ax] - od[0, ax]) / h)
        b_o, b_s = st[2, 0], st[3, 0]
        b_o1 = b_o + h * st[2, 1]
        b_s1 = b_s + h * st[3, 1]
        u0 = -(od[0, 0] + (p.misalignment_s_rad + b_s) * od[0, 1] - (p.misalignment_o_rad + b_o) * od[0, 2])
        u1 = -(od[1, 0] + (p.misalignment_s_rad + b_s1) * od[1, 1] - (p.misalignment_o_rad + b_o1) * od[1, 2])
        st[0] = quasi_static_state(*self._modes[0], u0, (u1 - u0) / h)
        return st

    def process(self, omega_ios: np.ndarray, omega_dot_ios: np.ndarray, dtheta_ios: np.ndarray) -> RlgCounts:
        """One chunk on the counter grid: ``omega_ios`` (M+1, 3) rad/s, ``omega_dot_ios`` (M+1, 3)
        rad/s^2 at the grid points, ``dtheta_ios`` (M, 3) rad exact case rotation increments.

        Consecutive chunks share their boundary point (the first point of a chunk is the last of
        the previous one); the filters' state at that point is carried, not recomputed. On the
        first chunk the filters start quasi-static for the initial acceleration and its slope.
        """
        omega = np.ascontiguousarray(omega_ios, dtype=np.float64)
        omega_dot = np.ascontiguousarray(omega_dot_ios, dtype=np.float64)
        dtheta = np.ascontiguousarray(dtheta_ios, dtype=np.float64)
        m = dtheta.shape[0] if dtheta.ndim == 2 else -1
        if m < 1 or dtheta.shape != (m, 3) or omega.shape != (m + 1, 3) or omega_dot.shape != (m + 1, 3):
            raise ValueError(
                f"expected omega_ios (M+1, 3), omega_dot_ios (M+1, 3), dtheta_ios (M, 3) with M >= 1, "
                f"got {omega.shape}, {omega_dot.shape}, {dtheta.shape}"
            )
        if not (np.isfinite(omega).all() and np.isfinite(omega_dot).all() and np.isfinite(dtheta).all()):
            raise ValueError("omega_ios, omega_dot_ios, dtheta_ios must be finite")
        p = self.params
        if self._state is None:
            self._state = self._initial_state(omega_dot)
        drive_noise = (
            self._noise_sigma * self._rng_drive.standard_normal(m) if p.dither_noise_fraction > 0.0 else np.zeros(m)
        )
        arw = self._arw_sigma * self._rng_arw.standard_normal(m) if p.arw_deg_per_sqrt_h > 0.0 else np.zeros(m)
        pick = np.empty(m + 1)
        th_dyn = np.empty(m + 1)
        bo = np.empty(m + 1)
        bs = np.empty(m + 1)
        sagnac = np.empty(m)
        tilt = np.empty(m)
        rate = np.empty(m + 1)
        physics_kernel(
            omega,
            omega_dot,
            dtheta,
            np.int64(self._index),
            drive_noise,
            arw,
            self._state,
            self._disc,
            self._cfg,
            bool(p.bending_enabled),
            pick,
            th_dyn,
            bo,
            bs,
            sagnac,
            tilt,
            rate,
        )
        # 5. lock-in (Adler) and pulse counting with the remainder carried
        sf = p.scale_factor_rad_per_pulse
        pulses, lock = count_pulses(sagnac * self._cfg[8], rate, self._beat_b, self._h, self._count_state)
        counts = RlgCounts(
            pulses=pulses,
            pickoff_rad=pick,
            flexure_dynamic_rad=th_dyn,
            bending_o_rad=bo,
            bending_s_rad=bs,
            sagnac_rad=sagnac,
            tilt_rad=tilt,
            lock_in_rad=lock * sf,
            start_index=self._index,
        )
        self._index += m
        return counts
