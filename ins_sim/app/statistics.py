"""Statistics of one run: K estimates against truth with their normalised errors and
consistency (NEES, NIS against chi-square bands), the observability regime, and the
free-inertial errors with their reduction against raw navigation."""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2

from compensation.measurements import MODELS
from ins_sim.core.metrics import NavErrors

#: regime thresholds on the median over the three gyros of sigma(K1) / |K1_true|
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


def regime(res) -> dict:
    """Observability regime from ``sigma(K1) / |K1_true|``: per gyro, and overall from the
    median over the three gyros (strong < REGIME_STRONG <= weak < REGIME_WEAK <= unobservable)."""
    if not res.K_hat.size:
        return {"regime": "no K states", "sigma_over_K": float("nan")}

    def name(r):
        return "strong" if r < REGIME_STRONG else "weak" if r < REGIME_WEAK else "unobservable"

    per = res.K_sigma[:, 0] / np.abs(res.K_true[:, 0])
    r = float(np.median(per))
    return {
        "regime": name(r),
        "sigma_over_K": r,
        "source": res.method,
        "per_gyro": [{"gyro": "xyz"[j], "sigma_over_K1": float(per[j]), "regime": name(per[j])} for j in range(3)],
    }


def _gap(raw: float, comp: float, ref: float) -> float:
    """Fraction of the raw-to-reference gap closed by ``comp`` (NaN when there is no gap)."""
    return float((raw - comp) / (raw - ref)) if abs(raw - ref) > 1e-12 * max(abs(raw), 1e-300) else float("nan")


def free_inertial_metrics(errs: dict[str, NavErrors]) -> dict:
    out = {"errors": {k: e.summary() for k, e in errs.items()}}
    raw = out["errors"]["raw"]
    ratios, gaps = {}, {}
    for k, s in out["errors"].items():
        if k == "raw":
            continue
        ratios[k] = {
            q: (raw[f"{q}_final"] / s[f"{q}_final"] if s[f"{q}_final"] > 0 else float("inf"))
            for q in ("position_m", "velocity_m_per_s", "attitude_rad")
        }
        if "true_K" in out["errors"] and k.endswith("_K") and k != "true_K":
            t = out["errors"]["true_K"]
            gaps[k] = {
                q: _gap(raw[f"{q}_final"], s[f"{q}_final"], t[f"{q}_final"])
                for q in ("position_m", "velocity_m_per_s", "attitude_rad")
            }
    out["reduction_ratio_final"] = ratios
    out["gap_closed_vs_true_K"] = gaps
    return out
