"""Statistics of one run: K estimates against truth with their normalised errors and
consistency (NEES, NIS against chi-square bands), the observability regime, and the
free-inertial errors with their reduction against raw navigation."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.stats import bootstrap, chi2

from compensation.measurements import MODELS
from ins_sim.core.metrics import NavErrors

#: observability thresholds on sigma(K) / |K|
REGIME_STRONG, REGIME_WEAK = 0.1, 1.0


def chi2_band(dof: float, n: int = 1, p: float = 0.95) -> list[float]:
    """Two-sided ``p`` band of the mean of ``n`` chi-square(``dof``) variables."""
    lo, hi = chi2.ppf([(1 - p) / 2, (1 + p) / 2], dof * n)
    return [float(lo / n), float(hi / n)]


def estimator_metrics(res) -> dict:
    """K̂ ± σ vs truth, K NEES, attitude NEES and NIS summaries of one EstimationResult."""
    K_sig = res.K_sigma
    err = res.K_hat - res.K_true
    out = {
        "K_hat": res.K_hat.tolist(),
        "K_sigma": K_sig.tolist(),
        "K_true": res.K_true.tolist(),
        "K_error_over_sigma": (err / np.where(K_sig > 0, K_sig, np.nan)).tolist() if res.K_hat.size else [],
        "K_relative_error": (err / np.where(res.K_true != 0, np.abs(res.K_true), np.nan)).tolist()
        if res.K_hat.size
        else [],
        "nees_K": res.nees_K(),
        "nees_K_dof": int(res.K_hat.size),
        "nees_K_band95": chi2_band(res.K_hat.size) if res.K_hat.size else [],
        "sensor_hat": {k: np.asarray(v).tolist() for k, v in res.sensor_hat.items()},
        "sensor_sigma": {k: np.asarray(v).tolist() for k, v in res.sensor_sigma.items()},
        "rejected": len(res.rejected),
        "chi2": res.chi2,
        "dof": res.dof,
    }
    nees = np.asarray(res.nees_attitude, dtype=float)
    nees = nees[np.isfinite(nees)]
    if nees.size:
        lo, hi = chi2_band(3)
        out["nees_attitude_mean"] = float(nees.mean())
        out["nees_attitude_mean_band95"] = chi2_band(3, nees.size)
        out["nees_attitude_fraction_in_band95"] = float(np.mean((nees >= lo) & (nees <= hi)))
    out["nis"] = {}
    for kind, v in res.nis.items():
        v = np.asarray(v, dtype=float)
        if v.size:
            band = chi2_band(MODELS[kind].dim, v.size)
            out["nis"][kind] = {"mean": float(v.mean()), "n": int(v.size), "mean_band95": band}
    return out


def observability(res) -> dict:
    """Per gyro and coefficient: ``sigma / |K|`` (``K`` the truth where known, else the estimate)
    and its label, ``strong`` below :data:`REGIME_STRONG`, ``weak`` below :data:`REGIME_WEAK`,
    ``unobservable`` above; the run's regime is the best-determined gyro's K1 label (a window that
    excites one axis determines one gyro's K1; the others' labels stand beside it)."""
    if not res.K_hat.size:
        return {"regime": "no K states", "source": res.method, "per_gyro": []}
    ref = np.where(np.isfinite(res.K_true), res.K_true, res.K_hat)
    ratio = res.K_sigma / np.maximum(np.abs(ref), 1e-300)
    per = [
        {
            "gyro": "xyz"[j],
            "sigma_over_K": [float(r) for r in ratio[j]],
            "label": [regime_label(r) for r in ratio[j]],
        }
        for j in range(3)
    ]
    best = int(np.argmin(ratio[:, 0]))
    return {
        "regime": regime_label(ratio[best, 0]),
        "best_gyro": "xyz"[best],
        "sigma_over_K1": float(ratio[best, 0]),
        "source": res.method,
        "per_gyro": per,
    }


def regime_label(sigma_over_K: float) -> str:
    """``strong`` (< :data:`REGIME_STRONG`), ``weak`` (< :data:`REGIME_WEAK`) or ``unobservable``."""
    return "strong" if sigma_over_K < REGIME_STRONG else "weak" if sigma_over_K < REGIME_WEAK else "unobservable"


#: the free-inertial quantities scored, with the summary keys of :meth:`ins_sim.core.metrics.NavErrors.summary`
QUANTITIES = ("position_m", "velocity_m_per_s", "attitude_rad")
#: rad -> arcsec
ARCSEC_PER_RAD = 180.0 * 3600.0 / math.pi
#: the scores a study and a map report: name -> (NavErrors summary key, factor to the unit, unit)
SCORES: dict[str, tuple[str, float, str]] = {
    "pos_rms_m": ("position_m_rms", 1.0, "m"),
    "att_rms_arcsec": ("attitude_rad_rms", ARCSEC_PER_RAD, "arcsec"),
}


#: bootstrap resamples of every interval (fixed generator: the same runs give the same intervals)
N_RESAMPLES = 2000


def median_ci(x: Sequence[float]) -> dict[str, Any]:
    """``{"median", "ci95", "n"}`` of the finite values of ``x``: the median and its 95% percentile
    bootstrap interval (:func:`scipy.stats.bootstrap`, :data:`N_RESAMPLES` resamples, generator 0;
    None where fewer than two values, the value twice where all are equal)."""
    v = np.asarray([a for a in x if a is not None and math.isfinite(a)], dtype=float)
    if v.size == 0:
        return {"median": None, "ci95": None, "n": 0}
    if v.size < 2 or np.ptp(v) == 0.0:
        return {"median": float(np.median(v)), "ci95": None if v.size < 2 else [float(v[0])] * 2, "n": int(v.size)}
    ci = bootstrap(
        (v,),
        np.median,
        confidence_level=0.95,
        n_resamples=N_RESAMPLES,
        method="percentile",
        rng=np.random.default_rng(0),
    ).confidence_interval
    return {"median": float(np.median(v)), "ci95": [float(ci.low), float(ci.high)], "n": int(v.size)}


def free_inertial_metrics(errs: dict[str, NavErrors]) -> dict:
    """Per variant the RMS, maximum and final (labelled as such) position, velocity and attitude
    errors over the free-inertial window, and each compensated variant's RMS reduction against
    raw, ``1 - comp / raw`` (the significance of a reduction is a matter of several seeds:
    :mod:`ins_sim.app.study`)."""
    out: dict = {"errors": {k: e.summary() for k, e in errs.items()}}
    raw = out["errors"]["raw"]
    out["reduction_rms"] = {
        k: {q: 1.0 - s[f"{q}_rms"] / raw[f"{q}_rms"] if raw[f"{q}_rms"] > 0 else None for q in QUANTITIES}
        for k, s in out["errors"].items()
        if k != "raw"
    }
    return out
