"""PNG plots of one run, from the arrays of its ``timeseries.npz`` (keys as in
:func:`ins_sim.app.runner._timeseries`, ``/`` separated)."""

from __future__ import annotations

from pathlib import Path

import allantools
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from scipy.stats import chi2

from ins_sim.core.atomic import atomic_open

_STYLE = {
    "raw": ("k", "-"),
    "true_K": ("g", "--"),
    "true_dyn": ("0.6", ":"),
    "ekf_K": ("b", "-"),
    "ekf_full": ("b", ":"),
    "smoother_K": ("r", "-"),
    "smoother_full": ("r", ":"),
}


def _save(fig, path: Path, rect: tuple[float, float, float, float] = (0, 0, 1, 1)) -> Path:
    fig.tight_layout(rect=rect)
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=90)
    plt.close(fig)
    return path


def _envelope(t: np.ndarray, y: np.ndarray, bins: int = 400) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per time bin (``bins`` over the record) its mid time, minimum and maximum of ``y``: an
    oscillation faster than a bin is drawn as its band instead of a solid smear."""
    if len(t) <= 2 * bins:
        return t, y, y
    edges = np.linspace(0, len(t), bins + 1).astype(int)
    mid = t[(edges[:-1] + edges[1:]) // 2]
    lo = np.minimum.reduceat(y, edges[:-1])
    hi = np.maximum.reduceat(y, edges[:-1])
    return mid, lo, hi


def _legend_outside(ax, **kw) -> None:
    """The legend right of the axes, off the data."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0.0, **kw)


def free_inertial_plot(a: dict, title: str, path: Path) -> Path:
    """Position, velocity and attitude error norms over the free-inertial window, per variant, on
    a log scale; each curve is its envelope over 400 time bins (:func:`_envelope`: the upper
    line the maximum, the shade down to the minimum)."""
    fig, ax = plt.subplots(3, 1, figsize=(8.5, 7.5), sharex=True)
    names = sorted({k.split("/")[1] for k in a if k.startswith("free/")})
    for n in names:
        t = a[f"free/{n}/t"]
        c, ls = _STYLE.get(n, (None, "-"))
        for axis, key, scale in ((ax[0], "dpos_n", 1.0), (ax[1], "dv_n", 1.0), (ax[2], "phi_n", 206264.806)):
            tm, lo, hi = _envelope(t - t[0], np.linalg.norm(a[f"free/{n}/{key}"], axis=1) * scale)
            (line,) = axis.plot(tm, hi, color=c, ls=ls, lw=1.0, label=n)
            if lo is not hi:
                axis.fill_between(tm, lo, hi, color=line.get_color(), alpha=0.12, lw=0)
    for axis, lab in zip(ax, ("position error, m", "velocity error, m/s", "attitude error, arcsec"), strict=True):
        axis.set_ylabel(lab)
        axis.set_yscale("log")
        axis.grid(which="both", alpha=0.3)
    _legend_outside(ax[0], title="variant")
    ax[0].set_title(f"{title}: free-inertial error (envelope, log scale)")
    ax[2].set_xlabel("time since start of the free-inertial window, s")
    return _save(fig, path)


def k_convergence_plot(a: dict, names: list[str], title: str, path: Path) -> Path | None:
    """EKF K history with ±3σ bands per gyro (columns) and coefficient (rows); smoother K̂ ± σ
    as a point with an error bar at the end."""
    if "ekf/K_history" not in a or a["ekf/K_history"].size == 0:
        return None
    K = a["ekf/K_history"]
    S = a["ekf/K_history_sigma"]
    t = a["ekf/K_history_t"]
    Kt = a["K_true"]
    p = K.shape[2]
    fig, ax = plt.subplots(p, 3, figsize=(11, 2.3 * p + 0.8), sharex=True, squeeze=False)
    for i in range(p):
        name = names[i] if i < len(names) else f"K{i + 1}"
        for j in range(3):
            x = ax[i, j]
            x.fill_between(t, K[:, j, i] - 3 * S[:, j, i], K[:, j, i] + 3 * S[:, j, i], color="b", alpha=0.2)
            x.plot(t, K[:, j, i], "b", lw=1, label="EKF estimate ±3σ")
            x.axhline(Kt[j, i], color="g", ls="--", label="truth")
            if "smoother/K_hat" in a and a["smoother/K_hat"].size:
                x.errorbar(
                    [t[-1]],
                    [a["smoother/K_hat"][j, i]],
                    yerr=[a["smoother/K_sigma"][j, i]],
                    fmt="ro",
                    label="smoother ±σ",
                )
            x.set_title(f"gyro {'xyz'[j]}, {name}", fontsize=8)
            x.tick_params(labelsize=7)
            if j == 0:
                x.set_ylabel(f"{name}, s²", fontsize=8)
            if i == p - 1:
                x.set_xlabel("time, s", fontsize=8)
    handles, labels = ax[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper right", ncol=3, fontsize=7)
    fig.suptitle(f"{title}: K convergence", fontsize=9, x=0.02, ha="left")
    return _save(fig, path, rect=(0, 0, 1, 0.96))


def dynamic_error_plot(a: dict, title: str, path: Path) -> Path | None:
    """True dynamic error per interval (sensor mode) vs the analytic model on measured regressors."""
    if "dyn/t" not in a:
        return None
    fig, ax = plt.subplots(3, 1, figsize=(8.5, 6), sharex=True)
    t = a["dyn/t"]
    for j in range(3):
        ax[j].plot(t, a["dyn/truth"][:, j], "k", lw=1.2, label="truth (sensor mode)")
        ax[j].plot(t, a["dyn/model_true_K"][:, j], "g--", lw=1, label="model, K true, measured r")
        for name, c in (("ekf", "b"), ("smoother", "r")):
            if f"dyn/model_{name}" in a:
                ax[j].plot(t, a[f"dyn/model_{name}"][:, j], c, lw=0.8, ls=":", label=f"model, K̂ {name}")
        ax[j].set_ylabel(f"gyro {'xyz'[j]}, rad")
        ax[j].grid(alpha=0.3)
    _legend_outside(ax[0])
    ax[0].set_title(f"{title}: gyro dynamic error per interval")
    ax[2].set_xlabel("time, s")
    return _save(fig, path)


def allan_plot(a: dict, title: str, path: Path) -> Path | None:
    """Overlapping Allan deviation (allantools) of each gyro's rate error."""

    err = a["allan/rate_error"]
    rate = float(a["allan/rate_hz"])
    if len(err) < 100:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    for j in range(3):
        taus, adev, _, _ = allantools.oadev(
            err[:, j] * (180.0 / np.pi) * 3600.0, rate=rate, data_type="freq", taus="octave"
        )
        ax.loglog(taus, adev, label=f"gyro {'xyz'[j]}")
    ax.set_xlabel("averaging time τ, s")
    ax.set_ylabel("Allan deviation, °/h")
    ax.grid(which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(f"{title}: gyro rate error")
    return _save(fig, path)


def nees_nis_plot(a: dict, title: str, path: Path) -> Path | None:
    """Attitude NEES over time with the χ²(3) 95% band, and the NIS of each aiding kind."""
    if "ekf/nees_attitude" not in a:
        return None
    fig, ax = plt.subplots(2, 1, figsize=(8.5, 5.5))
    lo, hi = chi2.ppf([0.025, 0.975], 3)
    ax[0].semilogy(a["ekf/nees_t"], np.maximum(a["ekf/nees_attitude"], 1e-6), "b.", ms=2)
    ax[0].axhspan(lo, hi, color="g", alpha=0.15, label="χ²(3) 95%")
    ax[0].set_ylabel("attitude NEES")
    ax[0].set_xlabel("time, s")
    _legend_outside(ax[0])
    for k in sorted(x for x in a if x.startswith("ekf/nis/")):
        v = a[k]
        if v.size:
            ax[1].semilogy(np.maximum(v, 1e-6), ".", ms=2, label=k.split("/")[-1])
    ax[1].axhspan(lo, hi, color="g", alpha=0.15)
    ax[1].set_ylabel("NIS (accepted)")
    ax[1].set_xlabel("measurement number")
    _legend_outside(ax[1])
    ax[0].set_title(f"{title}: EKF consistency")
    return _save(fig, path)


def run_plots(a: dict, summary: dict, out: Path) -> list[Path]:
    """Every plot of one run into ``out``; returns the files written."""
    title = f"{summary['scenario']} (seed {summary['seed']})"
    names = summary["metrics"].get("K_names", [])
    made = [
        free_inertial_plot(a, title, out / "free_inertial.png"),
        k_convergence_plot(a, names, title, out / "k_convergence.png"),
        dynamic_error_plot(a, title, out / "dynamic_error.png"),
        allan_plot(a, title, out / "allan.png"),
        nees_nis_plot(a, title, out / "nees_nis.png"),
    ]
    return [p for p in made if p is not None]
