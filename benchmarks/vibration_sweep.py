"""Vibration sweep: physics-mode dynamic error of the dithered RLG vs the paper's analytic model.

For each frequency ``f`` (log spaced 2-200 Hz) and
each body axis, the body vibrates about that axis at a constant angular-acceleration amplitude
(100 rad/s^2) with smoothstep envelopes (``trajectories``); the three gyros of the
navigation-grade preset (f_n = 380 / 440 / 520 Hz, Q = 150) run at the 10 kHz counter rate with
every other error off (ARW, lock-in, bias, scale-factor error, drive noise zero; the smallest
quantum the config allows, 0.01 arcsec). On the steady part (after the fade-in ramp and ``SETTLE_TAU``
flexure time constants, before the fade-out) a least-squares fit at the known frequency gives the
complex amplitude (phasor) of

- the case angle about the gyro input axis ``phi_i`` (cumulative exact increments),
- the physics flexure truth ``theta`` (``RlgCounts.flexure_dynamic_rad``, counter grid),
- the analytic model's integrated error ``K . omega_dot`` (``dynamic_error.increment_error`` of the
  rigid eq (35) with the triad's ``K_full``, counter grid),
- end to end: the triad's stripped output minus the ideal increment (physics mode,
  ``pickoff_subtraction`` stripping, navigation rate, fitted on increments; undefined where the
  vibration has whole periods per navigation interval, ``f = k f_nav``).

The gain error is the phasor ratio ``G = Z_error / Z_phi``.

Closed forms (docs/physics.md §2.3–2.5, ``r = f/f_n``): the flexure ``theta'' + 2 xi w_n theta' + w_n^2
theta = -omega_dot`` driven by ``phi = Re(Phi e^{jWt})`` has ``theta = G_exact phi`` with

    G_exact = r^2 / (1 - r^2 + 2 j xi r)                 (transmissibility form of the (f/f_n)^2 law)

and the analytic model, the quasi-static expansion ``theta ~ -omega_dot/w_n^2`` (its output-rate
error ``K1 omega_ddot``, eq 35 with ``K1 = -cos theta_o cos theta_s / w_n^2``), gives
``G_model = r^2 cos theta_o cos theta_s``. Their ratio ``R = 1 / (1 - r^2 + 2 j xi r)`` leaves
``|R - 1| <= 5%`` at ``r ~ sqrt(0.05/1.05) = 0.218`` (:func:`predicted_departure_hz` solves it
exactly). The physics is solved exactly for an input linear between counter samples (first-order
hold, ``flexure.py``); the hold passes a tone at ``sinc^2(f h)`` (triangle hold, Franklin, Powell &
Workman 3rd ed. 6.3.2), so the counter-grid closed form is ``sinc^2(f h) G_exact`` (1.3e-3 at 200 Hz).

    python benchmarks/vibration_sweep.py --out results/vibration-sweep [--points 12] [--quick]

writes ``sweep.png``, ``sweep.json`` and the results section ``benchmarks/vibration_sweep.md``
(atomically), and prints the table.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from ins_sim.app.output import dumps
from ins_sim.core.atomic import atomic_write_text
from ins_sim.sensors import dynamic_error as de
from ins_sim.sensors.config import TriadConfig, load_sensor_config
from ins_sim.sensors.geometry import project_ios
from ins_sim.sensors.rlg_physics import RlgPhysics
from ins_sim.sensors.triad import SensorTriad, physics_params
from trajectories import Trajectory, parse_spec

REPO = Path(__file__).resolve().parents[1]
AXES = ("x", "y", "z")
ACCEL_AMPLITUDE_RAD_S2 = 100.0
AGREE_TOL = 0.05
#: Fit window starts this many flexure time constants ``2Q/w_n`` (of the slowest gyro) after the
#: fade-in; the start-up ringing excited by the envelope decays as ``exp(-t/tau)``.
SETTLE_TAU = 6.0
PRESET = "navigation-grade"


def ideal_overrides() -> dict:
    """Config overrides that leave only the dynamic error: no ARW, lock-in, bias, scale-factor
    error or drive noise, the smallest quantum allowed, physics mode, pickoff subtraction."""
    o = {
        "triad.mode": "physics",
        "triad.stripping": "pickoff_subtraction",
        "gyro.arw_deg_per_sqrt_h": 0.0,
        "gyro.lock_in_deg_per_s": 0.0,
        "gyro.bias_deg_per_h": 0.0,
        "gyro.bias_repeatability_deg_per_h": 0.0,
        "gyro.dither_noise_fraction": 0.0,
        "gyro.scale_factor_arcsec_per_pulse": 0.01,
    }
    for ax in AXES:  # the preset sets these per axis, and per-axis tables win over shared keys
        o[f"gyro.{ax}.scale_factor_error_ppm"] = 0.0
    return o


def sweep_config(preset: str = PRESET) -> TriadConfig:
    return load_sensor_config(preset, overrides=ideal_overrides())


# ------------------------------------------------------------------------------ closed forms


def closed_form_gain(f_hz, f_n_hz: float, zeta: float, h_s: float | None = None):
    """``G_exact = r^2 / (1 - r^2 + 2 j zeta r)``; times the FOH factor ``sinc^2(f h)`` if ``h_s``."""
    r = np.asarray(f_hz, dtype=float) / f_n_hz
    g = r**2 / (1.0 - r**2 + 2j * zeta * r)
    if h_s is not None:
        g = g * np.sinc(np.asarray(f_hz, dtype=float) * h_s) ** 2
    return g


def closed_form_ratio(f_hz, f_n_hz: float, zeta: float, h_s: float | None = None):
    """Exact second-order response over its quasi-static expansion, ``1 / (1 - r^2 + 2 j zeta r)``
    (times ``sinc^2(f h)`` if ``h_s``: the counter-grid physics over the exact analytic model)."""
    r = np.asarray(f_hz, dtype=float) / f_n_hz
    g = 1.0 / (1.0 - r**2 + 2j * zeta * r)
    if h_s is not None:
        g = g * np.sinc(np.asarray(f_hz, dtype=float) * h_s) ** 2
    return g


def predicted_departure_hz(f_n_hz: float, zeta: float, tol: float = AGREE_TOL, h_s: float | None = None) -> float:
    """Lowest ``f`` with ``|closed_form_ratio - 1| = tol`` (``r ~ sqrt(tol/(1+tol))`` for small zeta)."""
    return brentq(
        lambda f: abs(closed_form_ratio(f, f_n_hz, zeta, h_s) - 1.0) - tol, 1e-6 * f_n_hz, 0.9 * f_n_hz, xtol=1e-12
    )


# ------------------------------------------------------------------------------ fitting


def fit_phasor(t: np.ndarray, y: np.ndarray, f_hz: float) -> complex:
    """Least squares ``y ~ Re(Z e^{j 2 pi f t}) + c``; returns ``Z`` (same units as ``y``)."""
    w = 2.0 * math.pi * f_hz
    a = np.column_stack([np.cos(w * t), -np.sin(w * t), np.ones_like(t)])
    coef = np.linalg.lstsq(a, y, rcond=None)[0]
    return complex(coef[0], coef[1])


def fit_increment_phasor(t: np.ndarray, dy: np.ndarray, f_hz: float) -> complex:
    """Least squares on increments over ``[t_k, t_k+1]``: ``dy_k ~ Re(Z (e^{jWt_k+1} - e^{jWt_k})) + c``."""
    w = 2.0 * math.pi * f_hz
    c, s = np.cos(w * t), np.sin(w * t)
    a = np.column_stack([np.diff(c), -np.diff(s), np.ones(len(dy))])
    coef = np.linalg.lstsq(a, dy, rcond=None)[0]
    return complex(coef[0], coef[1])


# ------------------------------------------------------------------------------ one run


@dataclass(frozen=True)
class Timing:
    ramp_s: float
    fit_start_s: float
    fit_end_s: float
    duration_s: float


def timing(f_hz: float, settle_s: float, min_window_s: float = 0.5, min_cycles: int = 4) -> Timing:
    """Fade ramps of ``max(0.05, 3/f)`` s, settling time, a fit window of whole cycles (at least
    ``min_cycles`` and ``min_window_s``); the duration is rounded up to 10 ms (whole nav intervals)."""
    ramp = max(0.05, 3.0 / f_hz)
    cycles = max(min_cycles, math.ceil(min_window_s * f_hz))
    start = ramp + settle_s
    end = start + cycles / f_hz
    duration = math.ceil((end + ramp) * 100.0 - 1e-9) / 100.0
    return Timing(ramp, start, end, duration)


def vibration_trajectory(axis: str, f_hz: float, tm: Timing, accel: float = ACCEL_AMPLITUDE_RAD_S2) -> Trajectory:
    spec = {
        "name": f"sweep-{axis}-{f_hz:g}",
        "description": "single-axis angular vibration at constant angular-acceleration amplitude",
        "earth": "flat",
        "initial": {},
        "segment": [
            {
                "kind": "angular_vibration",
                "axis": axis,
                "duration_s": tm.duration_s,
                "ramp_s": tm.ramp_s,
                "tones": [{"frequency_hz": f_hz, "accel_amplitude_rad_per_s2": accel}],
            }
        ],
    }
    return Trajectory(parse_spec(spec, source=spec["name"]))


def settle_s(cfg: TriadConfig) -> float:
    return SETTLE_TAU * max(2.0 * g.q_factor / g.natural_frequency_rad_per_s for g in cfg.gyros)


def run_point(cfg: TriadConfig, axis: str, f_hz: float, seed: int = 0, chunk_s: float = 1.0) -> dict:
    """Vibrate about body ``axis`` at ``f_hz``; gains of each gyro relative to its input-axis angle.

    Returns ``{"physics", "analytic", "end_to_end"}``: complex (3,) arrays (gyro x, y, z);
    ``"input_phasor"`` (3,) the fitted input-axis angle phasors and ``"body_phasor"`` the phasor of
    the angle about the body ``axis`` (rad).
    """
    tm = timing(f_hz, settle_s(cfg))
    traj = vibration_trajectory(axis, f_hz, tm)
    rng = np.random.default_rng(seed)
    triad = SensorTriad(cfg, rng, threads=1)
    axes = triad.gyro_axes_b
    rlgs = [
        RlgPhysics(physics_params(g, cfg.counter_rate_hz, 0.0), r) for g, r in zip(cfg.gyros, rng.spawn(3), strict=True)
    ]
    K = triad.K_full
    h = 1.0 / cfg.counter_rate_hz
    b = AXES.index(axis)
    t, phi, theta, model, body = [], [], [], [], []
    nav_t, out_minus_ideal, ideal = [], [], []
    for k, ch in enumerate(traj.iter_motion(cfg.counter_rate_hz, chunk_s=chunk_s)):
        first = 0 if k == 0 else 1  # chunks share their boundary point
        t.append(ch.t[first:])
        ph, th, mo = np.empty((ch.n_intervals, 3)), np.empty((len(ch.t), 3)), np.empty((ch.n_intervals, 3))
        for j in range(3):
            w = [
                project_ios(axes[j], v)
                for v in (ch.omega_ib_b, ch.omega_dot_ib_b, ch.omega_ddot_ib_b, ch.omega_dddot_ib_b)
            ]
            dth = project_ios(axes[j], ch.dtheta_b)
            th[:, j] = rlgs[j].process(w[0], w[1], dth).flexure_dynamic_rad
            ph[:, j] = dth[:, 0]
            mo[:, j] = de.increment_error(triad.kind, K[j], w[1], w[2], w[3], h)
        if k == 0:
            phi.append(np.zeros((1, 3)))
            model.append(np.zeros((1, 3)))
        phi.append(ph)
        model.append(mo)
        body.append(ch.dtheta_b[:, b])
        theta.append(th[first:])
        imu = triad.process(ch)
        nav_t.append(imu.t if k == 0 else imu.t[1:])
        ide = np.stack([axes[j][0] @ imu.dtheta_true_b.T for j in range(3)], axis=1)
        ideal.append(ide)
        out_minus_ideal.append(imu.dtheta_b - ide)
    t = np.concatenate(t)
    phi = np.cumsum(np.concatenate(phi), axis=0)
    body = np.cumsum(np.concatenate([np.zeros(1)] + body))
    model = np.cumsum(np.concatenate(model), axis=0)
    theta = np.concatenate(theta)
    nav_t = np.concatenate(nav_t)
    ideal = np.concatenate(ideal)
    omi = np.concatenate(out_minus_ideal)
    sel = (t >= tm.fit_start_s) & (t <= tm.fit_end_s)
    ts = t[sel]
    nsel = (nav_t >= tm.fit_start_s) & (nav_t <= tm.fit_end_s)
    nsel_i = nsel[:-1] & nsel[1:]  # intervals with both ends in the window
    # navigation increments of a tone vanish when each interval holds whole periods (f = k f_nav)
    k_nav = round(f_hz / cfg.nav_rate_hz)
    nav_ok = k_nav == 0 or abs(f_hz / cfg.nav_rate_hz - k_nav) > 0.02
    res = {k: np.empty(3, dtype=complex) for k in ("physics", "analytic", "end_to_end", "input_phasor")}
    res["body_phasor"] = fit_phasor(ts, body[sel], f_hz)
    for j in range(3):
        z_in = fit_phasor(ts, phi[sel, j], f_hz)
        res["input_phasor"][j] = z_in
        res["physics"][j] = fit_phasor(ts, theta[sel, j], f_hz) / z_in
        res["analytic"][j] = fit_phasor(ts, model[sel, j], f_hz) / z_in
        if nav_ok:
            tn = nav_t[np.flatnonzero(nsel)[0] : np.flatnonzero(nsel)[-1] + 1]
            res["end_to_end"][j] = fit_increment_phasor(tn, omi[nsel_i, j], f_hz) / fit_increment_phasor(
                tn, ideal[nsel_i, j], f_hz
            )
        else:
            res["end_to_end"][j] = complex("nan")
    return res


# ------------------------------------------------------------------------------ sweep


def run_sweep(cfg: TriadConfig, freqs_hz, progress=None) -> dict:
    """Main-axis gains (gyro j vibrated about its own input axis, body axis j) and the cross-axis
    gains of the x-axis runs (gyro y sees it on its s axis, gyro z on its o axis), relative to the
    body-axis angle for the cross axes."""
    out = {"f_hz": [float(f) for f in freqs_hz], "main": {}, "cross_x": {}}
    for j, ax in enumerate(AXES):
        rows = []
        for f in freqs_hz:
            r = run_point(cfg, ax, float(f))
            rows.append({k: r[k][j] for k in ("physics", "analytic", "end_to_end")})
            if ax == "x":
                out["cross_x"].setdefault("runs", []).append(r)
            if progress:
                progress(f"  gyro {ax} f = {f:7.2f} Hz: |G_phys| = {abs(r['physics'][j]):.4e}")
        out["main"][ax] = rows
    return out


def departure_from_table(f, rel):
    """Where the measured ``|R - 1|`` first crosses ``AGREE_TOL``: log-log interpolation between
    the bracketing sweep points (``|R - 1| ~ r^2/(1 - r^2)`` is close to a power law)."""
    f = np.asarray(f)
    rel = np.asarray(rel)
    above = np.flatnonzero(rel > AGREE_TOL)
    if len(above) == 0 or above[0] == 0:
        return float("nan")
    i = above[0]
    x0, x1 = np.log(f[i - 1]), np.log(f[i])
    y0, y1 = np.log(rel[i - 1]), np.log(rel[i])
    return float(np.exp(x0 + (np.log(AGREE_TOL) - y0) * (x1 - x0) / (y1 - y0)))


def refine_departure(cfg: TriadConfig, j: int, f_lo: float, f_hi: float, iters: int = 3) -> float:
    """Secant on ``log|R - 1| = log tol`` in ``log f`` from the bracketing sweep points, each step a
    new measured run (gyro ``j`` about its own axis)."""

    def meas(f):
        r = run_point(cfg, AXES[j], f)
        return math.log(abs(r["physics"][j] / r["analytic"][j] - 1.0)) - math.log(AGREE_TOL)

    a, b = math.log(f_lo), math.log(f_hi)
    fa, fb = meas(f_lo), meas(f_hi)
    for _ in range(iters):
        c = b - fb * (b - a) / (fb - fa)
        a, fa, b, fb = b, fb, c, meas(math.exp(c))
    return math.exp(b)


def summarise(cfg: TriadConfig, sweep: dict, refine: bool = True) -> dict:
    f = np.array(sweep["f_hz"])
    h = 1.0 / cfg.counter_rate_hz
    gyros = {}
    for j, ax in enumerate(AXES):
        g = cfg.gyros[j]
        zeta = 0.5 / g.q_factor
        rows = sweep["main"][ax]
        gp = np.array([r["physics"] for r in rows])
        ga = np.array([r["analytic"] for r in rows])
        ge = np.array([r["end_to_end"] for r in rows])
        ratio = gp / ga
        rel = np.abs(ratio - 1.0)
        pred = predicted_departure_hz(g.natural_frequency_hz, zeta)
        meas = departure_from_table(f, rel)
        if refine and np.isfinite(meas):
            i = int(np.flatnonzero(rel > AGREE_TOL)[0])
            meas_refined = refine_departure(cfg, j, float(f[i - 1]), float(f[i]))
        else:
            meas_refined = float("nan")
        gyros[ax] = {
            "f_n_hz": g.natural_frequency_hz,
            "zeta": zeta,
            "physics": gp,
            "analytic": ga,
            "end_to_end": ge,
            "law": (f / g.natural_frequency_hz) ** 2,
            "closed_form": closed_form_gain(f, g.natural_frequency_hz, zeta),
            "closed_form_foh": closed_form_gain(f, g.natural_frequency_hz, zeta, h),
            "ratio": ratio,
            "ratio_closed_form": closed_form_ratio(f, g.natural_frequency_hz, zeta),
            "ratio_closed_form_foh": closed_form_ratio(f, g.natural_frequency_hz, zeta, h),
            "agree": rel <= AGREE_TOL,
            "departure_predicted_hz": pred,
            "departure_predicted_foh_hz": predicted_departure_hz(g.natural_frequency_hz, zeta, h_s=h),
            "departure_interpolated_hz": meas,
            "departure_measured_hz": meas_refined,
        }
    cross = []
    for j, io in ((1, "s"), (2, "o")):
        runs = sweep["cross_x"]["runs"]
        to_body = np.array([r["input_phasor"][j] / r["body_phasor"] for r in runs])
        gp = np.array([r["physics"][j] for r in runs]) * to_body
        ga = np.array([r["analytic"][j] for r in runs]) * to_body
        zeta = 0.5 / cfg.gyros[j].q_factor
        cross.append(
            {
                "gyro": AXES[j],
                "axis": io,
                "physics": gp,
                "analytic": ga,
                "ratio": gp / ga,
                "ratio_closed_form": closed_form_ratio(f, cfg.gyros[j].natural_frequency_hz, zeta, h),
            }
        )
    return {"f_hz": f, "gyros": gyros, "cross": cross}


# ------------------------------------------------------------------------------ output


def markdown(cfg: TriadConfig, s: dict, command: str) -> str:
    f = s["f_hz"]
    lines = [
        "# Vibration sweep: physics mode vs the analytic dynamic-error model",
        "",
        f"Generated by `{command}` (method and closed forms in the",
        "docstring of `benchmarks/vibration_sweep.py`). Preset "
        f"`{cfg.name}` with ARW, lock-in, bias, scale-factor error and drive noise off, quantum "
        f"{cfg.gyros[0].scale_factor_arcsec_per_pulse:g} arcsec, counter rate {cfg.counter_rate_hz:g} Hz, "
        f"single-axis angular vibration at {ACCEL_AMPLITUDE_RAD_S2:g} rad/s^2 about each gyro's input axis, "
        "least-squares phasor fit on the steady part.",
        "",
        "Gain error `G` = (error phasor) / (input-axis angle phasor). Physics: flexure truth on the counter "
        "grid. Analytic: the rigid eq (35) model `K1 omega_ddot` (`K1 = -cos(theta_o)cos(theta_s)/w_n^2`). "
        "Closed form: `G = r^2/(1 - r^2 + 2j xi r)`, `r = f/f_n`; ratio physics/analytic "
        "`R = 1/(1 - r^2 + 2j xi r)`. Verdict on the complex ratio: `|R - 1| <= 5%`. "
        "End to end: triad output (pickoff subtraction, 200 Hz) minus ideal, fitted on increments "
        "(undefined at f = 200 Hz, where every navigation interval holds whole periods).",
        "",
    ]
    for ax, g in s["gyros"].items():
        lines += [
            f"## Gyro {ax}: f_n = {g['f_n_hz']:g} Hz, Q = {0.5 / g['zeta']:g}",
            "",
            "| f (Hz) | f/f_n | \\|G\\| physics | \\|G\\| analytic | (f/f_n)^2 | \\|G\\| closed form | "
            "\\|physics / closed form (FOH) − 1\\| | \\|R\\| measured | \\|R\\| closed form (FOH) | "
            "arg R (mrad) meas / closed | "
            "\\|G\\| end to end | verdict |",
            "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|:---|",
        ]
        for i, fi in enumerate(f):
            gp, ga, ge = g["physics"][i], g["analytic"][i], g["end_to_end"][i]
            rr, rc = g["ratio"][i], g["ratio_closed_form_foh"][i]
            e2e = "n/a" if not np.isfinite(ge) else f"{abs(ge):.4e}"
            lines.append(
                f"| {fi:.2f} | {fi / g['f_n_hz']:.4f} | {abs(gp):.4e} | {abs(ga):.4e} | {g['law'][i]:.4e} | "
                f"{abs(g['closed_form'][i]):.4e} | {abs(gp / g['closed_form_foh'][i] - 1.0):.1e} | "
                f"{abs(rr):.4f} | {abs(rc):.4f} | {1e3 * np.angle(rr):+.3f} / {1e3 * np.angle(rc):+.3f} | {e2e} | "
                f"{'agree within 5%' if g['agree'][i] else 'part'} |"
            )
        lines += [
            "",
            f"Departure (|R − 1| = 5%): closed-form prediction {g['departure_predicted_hz']:.2f} Hz "
            f"(r = {g['departure_predicted_hz'] / g['f_n_hz']:.4f}; {g['departure_predicted_foh_hz']:.2f} Hz with the "
            f"counter-grid FOH factor); measured {g['departure_interpolated_hz']:.2f} Hz "
            "by log-log interpolation of the sweep"
            + (
                f", {g['departure_measured_hz']:.2f} Hz after secant refinement with extra runs."
                if np.isfinite(g["departure_measured_hz"])
                else "."
            ),
            "",
        ]
    lines += [
        "## Cross axis (x-axis runs; gain relative to the body-x angle)",
        "",
        "The rigid misalignment and the gyro axis misalignment put a small part of the x vibration on the "
        "dither axes of gyros y (x is its s axis) and z (x is its o axis); both models carry it through the "
        "same flexure, so the ratio follows the same closed form.",
        "",
        "| f (Hz) | "
        + " | ".join(f"\\|G\\| physics gyro {c['gyro']} ({c['axis']}) | \\|R\\| meas / closed" for c in s["cross"])
        + " |",
        "|---:|" + "---:|---:|" * len(s["cross"]),
    ]
    for i, fi in enumerate(f):
        cells = [
            f"{abs(c['physics'][i]):.3e} | {abs(c['ratio'][i]):.4f} / {abs(c['ratio_closed_form'][i]):.4f}"
            for c in s["cross"]
        ]
        lines.append(f"| {fi:.2f} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Where they part and why",
        "",
        "The analytic model is the quasi-static expansion `theta ~ -omega_dot/w_n^2 + 2 xi omega_ddot/w_n^3` of the "
        "flexure (docs/physics.md §2.3): the first term of `r^2 (1 + r^2 + r^4 + ...)`. It follows the physics to "
        "`r^2/(1 - r^2) ~ r^2` relative, so they agree within 5% up to about 0.22 f_n and part above, the physics "
        "gain growing towards the flexure resonance (|R| = 1/|1 - r^2 + 2j xi r|); the phase difference "
        "`-2 xi r/(1 - r^2)` stays below a few mrad (Q = 150). The measured departure frequencies match the "
        "closed-form ones above; below them the physics follows the (f/f_n)^2 law "
        "(its deviation from the law is the closed-form `1/(1 - r^2)` factor, column 'physics / closed form − 1' "
        "being the residual against the exact transfer function, the sinc^2(f h) first-order-hold factor of the "
        "counter-grid solution included in it: up to -1.3e-3 at 200 Hz).",
        "",
        "![gain error vs frequency](../results/vibration-sweep/sweep.png) (the PNG is written to the output folder.)",
        "",
    ]
    return "\n".join(lines)


def plot(s: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = s["f_hz"]
    fd = np.geomspace(f[0], f[-1], 400)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 8), sharex=True)
    colors = dict(zip(AXES, ("C0", "C1", "C2"), strict=True))
    for ax, g in s["gyros"].items():
        c = colors[ax]
        zeta = g["zeta"]
        a1.loglog(f, np.abs(g["physics"]), "o", color=c, label=f"physics, gyro {ax} (f_n {g['f_n_hz']:g} Hz)")
        a1.loglog(f, np.abs(g["analytic"]), "x", color=c, ms=8, label=f"analytic K1·ω̈, gyro {ax}")
        first = ax == "x"  # one legend entry per kind of curve
        curves = (
            (a1.loglog, closed_form_gain(fd, g["f_n_hz"], zeta), "-", "closed form r²/(1−r²+2jξr)"),
            (a1.loglog, (fd / g["f_n_hz"]) ** 2, ":", "(f/f_n)²"),
            (a2.semilogx, closed_form_ratio(fd, g["f_n_hz"], zeta), "-", "closed form 1/|1−r²+2jξr|"),
        )
        for draw, y, ls, label in curves:
            draw(fd, np.abs(y), ls, color=c, lw=1, label=label if first else None)
        a2.semilogx(f, np.abs(g["ratio"]), "o", color=c, label=f"measured, gyro {ax}")
        a2.axvline(g["departure_predicted_hz"], color=c, ls="--", lw=0.8)
    a2.axhspan(1 - AGREE_TOL, 1 + AGREE_TOL, color="0.9", label="±5%")
    a1.set_ylabel("|gain error| (error / input angle)")
    a1.set_title("Dithered RLG dynamic error, single-axis angular vibration at 100 rad/s²")
    a1.grid(True, which="both", alpha=0.3)
    a1.legend(fontsize=7)
    a2.set_ylabel("|physics / analytic|")
    a2.set_xlabel("vibration frequency (Hz)")
    a2.grid(True, which="both", alpha=0.3)
    a2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _jsonable(s: dict) -> dict:
    def conv(v):
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        if isinstance(v, np.ndarray):
            if np.iscomplexobj(v):
                return {"re": v.real.tolist(), "im": v.imag.tolist()}
            return v.tolist()
        if isinstance(v, (np.floating, np.bool_)):
            return v.item()
        return v

    return conv(s)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=REPO / "results" / "vibration-sweep", help="output folder")
    p.add_argument("--points", type=int, default=12, help="log-spaced frequencies 2-200 Hz")
    p.add_argument(
        "--md",
        type=Path,
        default=REPO / "benchmarks" / "vibration_sweep.md",
        help="results section (Markdown) to write",
    )
    p.add_argument("--no-refine", action="store_true", help="skip the extra runs that pin the departure")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    if a.points < 3:
        p.error("--points must be >= 3")
    cfg = sweep_config()
    freqs = np.geomspace(2.0, 200.0, a.points)
    say = (lambda m: None) if a.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    sweep = run_sweep(cfg, freqs, progress=say)
    s = summarise(cfg, sweep, refine=not a.no_refine)
    a.out.mkdir(parents=True, exist_ok=True)
    plot(s, a.out / "sweep.png")
    a.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(a.out / "sweep.json", dumps(_jsonable(s)))
    command = "python benchmarks/vibration_sweep.py " + " ".join(argv if argv is not None else sys.argv[1:])
    md = markdown(cfg, s, command.strip())
    atomic_write_text(a.md, md + "\n")
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
