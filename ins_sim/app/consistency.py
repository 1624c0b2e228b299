"""EKF consistency over Monte Carlo seeds on a shipped scenario.

Run by ``benchmarks/ekf_consistency.py`` (the full counts) and by ``tests/test_consistency.py``
(reduced in CI). Each seed runs the scenario's own sensors, aiding and EKF
(:mod:`ins_sim.app.runner` stages 1-3) on its calibration window, from the true initial
state perturbed by a draw from the filter's prior (:func:`perturbed_initial`). Following
Bar-Shalom, Li & Kirubarajan (2001, §5.4), at every filter epoch the attitude NEES is averaged
over the N seeds and compared with the two-sided 95% band of ``chi2(3N)/N``; the same for the
NIS of each aiding kind at every measurement index (``chi2(dim N)/N``, ``dim`` the kind's
residual dimension); the summary gives the mean over epochs and the fraction of epochs inside the
band (about 95% when the filter is consistent). K: NEES of the
*determined* coefficients (posterior sigma below a tenth of its prior's: the data, not the
prior, set them; the true coefficients are not draws from the prior, so undetermined ones carry
no test) against the band of the mean of N ``chi2(d)``; and per coefficient the mean and spread
of ``(K_hat - K_true)/sigma`` over seeds (0 and 1 when consistent) and the relative error.

The per-epoch band is wide for a few seeds (4 seeds: a seed-averaged NEES of 3 may be off by a
factor 2 either way and still sit inside it), so the attitude NEES is also pooled
(:func:`pooled_test`): its mean over seeds and epochs against the band of ``chi2(3 n)/n`` for
``n`` the effective number of independent samples, the epochs over their integrated
autocorrelation time. ``covariance_scale`` (:func:`summarise`)
scores the same runs as if the filter had reported ``c P``: the NEES divided by ``c``.

By default every seed simulates the same unit (the preset's per-unit constants: scale factors,
axis misalignments) and draws only noise and turn-on errors. ``unit_population`` draws the unit
per seed as well (:meth:`Scenario.with_unit_draw`, seeded ``[seed, 11]``), the EKF still tuned
from the nominal scenario: the test the NEES statistics assume, where the truth is a draw from
the filter's prior. Where a per-unit constant is confounded with a state (sculling: the
accelerometer z scale factor under gravity looks like a z bias, and a K1x error rectifies into a
vertical specific force), the single unit puts the same offset into every seed, and the
fixed-unit statistics measure that conditional bias.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from scipy.stats import chi2

from compensation.ekf import FilterDivergence
from compensation.measurements import MODELS
from ins_sim.core import earth as E
from ins_sim.core.nav_state import NavState
from ins_sim.core.rotations import rotvec_to_dcm

from . import estimation, simulation
from .montecarlo import in_pool
from .scenario import load_scenario
from .statistics import chi2_band


def perturbed_initial(true, cfg, earth, rng: np.random.Generator):
    """The filter's initial state: the true one with attitude, velocity and position errors drawn
    from its prior (``x_0 ~ N(x_hat_0, P_0)``: a NEES test needs the truth to be a draw from
    the filter's prior; started from the true state, an unobservable heading keeps its prior
    sigma against a zero error and the attitude NEES reads 0.5 on a consistent filter)."""
    phi = rng.normal(0.0, cfg.priors.sigma_attitude0_rad, 3)
    dv = rng.normal(0.0, cfg.priors.sigma_velocity0_m_per_s, 3)
    dr = rng.normal(0.0, cfg.priors.sigma_position0_m, 3)
    pos = E.ned_to_lla(dr, true.pos) if isinstance(earth, E.Wgs84) else true.pos + dr
    return NavState(true.t, pos, true.v_n + dv, rotvec_to_dcm(-phi) @ true.C_nb)


def run_seed(args: tuple[str, bool, int, bool, float | None]) -> dict:
    """The EKF stage of one seed: per-epoch attitude NEES, per-kind NIS and K statistics.
    ``args``: scenario name, quick windows, seed, unit population, and a calibration window
    length that replaces the scenario's (None: the scenario's own)."""
    name, quick, seed, unit_population, calibration_s = args
    sc = load_scenario(name, quick=quick).with_seed(seed)
    if calibration_s is not None:  # only the calibration window is simulated past its margin
        sc = replace(sc, calibration_duration_s=float(calibration_s), free_inertial_duration_s=1.0)
    unit = sc.with_unit_draw(np.random.default_rng([seed, 11])) if unit_population else sc
    traj = simulation.trajectory_of(sc)
    imu, _ = simulation.simulate(unit, False, traj)
    ms = simulation.simulate_aiding(sc, traj, traj.earth)
    cal, k0 = simulation.calibration_window(sc, imu)
    cfg = estimation.ekf_config(sc, cal)
    t0 = time.perf_counter()
    try:
        initial = perturbed_initial(simulation.true_state(imu, k0), cfg, traj.earth, np.random.default_rng([seed, 7]))
        res = estimation.run_estimator("ekf", sc, cal, ms, initial, traj.earth)
    except FilterDivergence as exc:  # reported, the other seeds go on
        return {"seed": seed, "failed": str(exc)}
    wall = time.perf_counter() - t0
    return {
        "seed": seed,
        "wall_s": wall,
        "n_samples": cal.n_intervals,
        "sigma_K0": np.tile(cfg.priors.k_sigma(cfg.dynamic_error), 3).tolist(),
        "nees_attitude": np.asarray(res.nees_attitude, dtype=float).tolist(),
        "nis": {k: np.asarray(v, dtype=float).tolist() for k, v in res.nis.items() if len(v)},
        "K_hat": res.K_hat.tolist(),
        "K_true": res.K_true.tolist(),
        "K_cov": res.K_cov.tolist(),
        "K_names": list(res.state_names[-res.K_hat.size :]) if res.K_hat.size else [],
        "rejected": sum(np.isfinite(r[2]) for r in res.rejected),
    }  # gated (NaN: outside the usable record)


def epoch_test(series: list[list[float]], dof: int) -> dict:
    """Average over seeds at each epoch (truncated to the shortest run), against the band."""
    m = min(len(s) for s in series)
    a = np.array([s[:m] for s in series])
    ok = np.isfinite(a).all(axis=0)
    avg = a[:, ok].mean(axis=0)
    lo, hi = chi2_band(dof, len(series))
    return {
        "epochs": int(avg.size),
        "mean": float(avg.mean()),
        "band": [lo, hi],
        "fraction_in_band": float(np.mean((avg >= lo) & (avg <= hi))),
    }


def correlation_time(a: np.ndarray) -> float:
    """Integrated autocorrelation time (epochs) of the rows of ``a`` (seeds x epochs, finite),
    autocorrelation pooled over seeds: ``tau = 1 + 2 sum_(l >= 1) rho(l)``, summed while
    ``rho(l)`` is positive (Geyer's initial positive sequence, 1992), so that ``n / tau`` of ``n``
    epochs count as independent samples of their mean."""
    x = a - a.mean()
    var = float(np.mean(x * x))
    tau = 1.0
    for lag in range(1, a.shape[1]):
        rho = float(np.mean(x[:, lag:] * x[:, :-lag])) / var if var > 0.0 else 0.0
        if rho <= 0.0:
            break
        tau += 2.0 * rho
    return tau


def pooled_test(series: list[list[float]], dof: int) -> dict:
    """The NEES pooled over seeds and epochs (module docstring): its ``mean``, the
    ``correlation_epochs`` (:func:`correlation_time`), the ``effective_samples`` ``n / tau`` and
    the 95% ``band`` of ``chi2(dof n_eff)/n_eff``."""
    m = min(len(s) for s in series)
    a = np.array([s[:m] for s in series], dtype=float)
    a = a[:, np.isfinite(a).all(axis=0)]
    tau = correlation_time(a)
    n_eff = a.size / tau
    lo, hi = chi2.ppf([0.025, 0.975], dof * n_eff) / n_eff
    return {
        "correlation_epochs": tau,
        "effective_samples": n_eff,
        "mean": float(a.mean()),
        "band": [float(lo), float(hi)],
    }


def summarise(all_runs: list[dict], covariance_scale: float = 1.0) -> dict:
    """The statistics of the seeds ``all_runs`` (:func:`run_seed`; module docstring), the NEES
    of attitude and K as if the filter had reported ``covariance_scale`` times its covariance."""
    failed = [{"seed": r["seed"], "message": r["failed"]} for r in all_runs if "failed" in r]
    runs = [r for r in all_runs if "failed" not in r]
    n = len(runs)
    c = float(covariance_scale)
    nees = [(np.asarray(r["nees_attitude"], dtype=float) / c).tolist() for r in runs]
    out = {
        "seeds": n,
        "failed": failed,
        "wall_s_mean": float(np.mean([r["wall_s"] for r in runs])),
        "samples_per_s": float(np.sum([r["n_samples"] for r in runs]) / np.sum([r["wall_s"] for r in runs])),
        "rejected_total": int(sum(r["rejected"] for r in runs)),
        "nees_attitude": epoch_test(nees, 3),
        "nees_attitude_pooled": pooled_test(nees, 3),
        "nis": {k: epoch_test([r["nis"][k] for r in runs], MODELS[k].dim) for k in runs[0]["nis"]},
    }
    K_hat = np.array([np.ravel(r["K_hat"]) for r in runs])
    K_true = np.array([np.ravel(r["K_true"]) for r in runs])
    cov = c * np.array([r["K_cov"] for r in runs])
    sig = np.sqrt(np.einsum("nii->ni", cov))
    if K_hat.size:
        det = np.all(sig < 0.1 * np.array(runs[0]["sigma_K0"]), axis=0)  # determined in every seed
        idx = np.nonzero(det)[0]
        nees = [
            float(e @ np.linalg.solve(c[np.ix_(idx, idx)], e))
            for e, c in zip((K_hat - K_true)[:, idx], cov, strict=True)
        ]
        z = (K_hat - K_true) / sig
        rel = (K_hat - K_true) / np.where(K_true != 0, np.abs(K_true), np.nan)
        out["K"] = {
            "determined": [runs[0]["K_names"][i] for i in idx],
            "nees_determined_mean": float(np.mean(nees)) if idx.size else float("nan"),
            "nees_band": chi2_band(int(idx.size), n) if idx.size else [],
            "per_coefficient": [
                {
                    "name": runs[0]["K_names"][i],
                    "determined": bool(det[i]),
                    "z_mean": float(z[:, i].mean()),
                    "z_std": float(z[:, i].std(ddof=1)) if n > 1 else float("nan"),
                    "rel_err_median": float(np.median(rel[:, i])),
                    "rel_err_max_abs": float(np.max(np.abs(rel[:, i]))),
                    "sigma_over_K": float(np.median(sig[:, i] / np.abs(K_true[:, i]))),
                }
                for i in range(K_hat.shape[1])
            ],
            "fraction_within_3sigma": float(np.mean(np.abs(z[:, idx]) < 3.0)) if idx.size else float("nan"),
        }
    return out


def report(name: str, s: dict) -> str:
    lines = [f"{name}: FAILED seed {f['seed']}: {f['message']}" for f in s["failed"]]
    lines += [
        f"{name}: {s['seeds']} seeds, EKF {s['wall_s_mean']:.1f} s per seed "
        f"({s['samples_per_s'] / 1e3:.0f} k IMU samples/s), {s['rejected_total']} measurements gated in all"
    ]
    a = s["nees_attitude"]
    lines.append(
        f"  attitude NEES (seed average per epoch): mean {a['mean']:.2f}, 95% band "
        f"[{a['band'][0]:.2f}, {a['band'][1]:.2f}], {100 * a['fraction_in_band']:.0f}% of {a['epochs']} epochs inside"
    )
    p = s["nees_attitude_pooled"]
    lines.append(
        f"  attitude NEES pooled over seeds and epochs: mean {p['mean']:.2f}, {p['effective_samples']:.0f} "
        f"effective samples (correlation {p['correlation_epochs']:.1f} epochs), 95% band "
        f"[{p['band'][0]:.2f}, {p['band'][1]:.2f}]"
    )
    for k, v in s["nis"].items():
        lines.append(
            f"  NIS {k}: mean {v['mean']:.2f}, band [{v['band'][0]:.2f}, {v['band'][1]:.2f}], "
            f"{100 * v['fraction_in_band']:.0f}% of {v['epochs']} epochs inside"
        )
    if "K" in s:
        k = s["K"]
        lines.append(
            f"  K determined in every seed: {', '.join(k['determined']) or 'none'}; NEES mean "
            f"{k['nees_determined_mean']:.2f}, band {np.round(k['nees_band'], 2).tolist()}; "
            f"{100 * k['fraction_within_3sigma']:.0f}% of pairs within 3 sigma"
        )
        lines.append("  coefficient   z mean  z std  rel err median  rel err max  sigma/|K|")
        for c in k["per_coefficient"]:
            if c["determined"]:
                lines.append(
                    f"  {c['name']:<12} {c['z_mean']:7.2f} {c['z_std']:6.2f} {100 * c['rel_err_median']:13.2f}% "
                    f"{100 * c['rel_err_max_abs']:10.2f}% {100 * c['sigma_over_K']:8.2f}%"
                )
    return "\n".join(lines)


def run_seeds(
    name: str,
    seeds,
    quick: bool = False,
    unit_population: bool = False,
    jobs: int = 1,
    calibration_s: float | None = None,
) -> list[dict]:
    """:func:`run_seed` over ``seeds``, in seed order (``jobs`` worker processes:
    :func:`ins_sim.app.montecarlo.in_pool`)."""
    args = [(name, quick, int(s), unit_population, calibration_s) for s in seeds]
    if jobs <= 1:
        return [run_seed(a) for a in args]
    out: list[dict] = [{} for _ in args]

    def done(i: int, fut) -> None:
        out[i] = fut.result()

    in_pool(jobs, [(run_seed, a) for a in args], done)
    return out
