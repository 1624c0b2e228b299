"""The report a person reads first: the study's headline (:mod:`ins_sim.app.study`) on one page —
the table of reductions with their confidence intervals, the bar chart of the reductions with CI
whiskers per environment and mode, the error map when one was made, and a legend defining every
column — then the detail of each environment; plus the console table (120 columns)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ins_sim.core.atomic import atomic_open, atomic_write_text

from .statistics import SCORES
from .study import MODES

#: the estimated and true modes whose reductions the headline shows
REDUCED_MODES = tuple(m for m in MODES if m != "raw")
LEGEND = (
    "Each environment is navigated free-inertial (after its calibration window) by a population of realistic "
    "units (one per seed). RMS: the median over the seeds of the window's RMS error, with its 95% bootstrap "
    "interval in brackets. Reduction: the median over the seeds of 1 - RMS(compensated) / RMS(raw), with its 95% "
    "interval; given only where the dynamic error is significant (the true-K reduction's interval lies beyond ±1%), "
    "'n.s.' otherwise; 'n.d.': the estimator determined no coefficient to 3 sigma in any run, so nothing was "
    "applied; negative: the compensation makes navigation worse. Modes: lab-calibrated K (the unit's K "
    "from its lab calibration), online EKF K and smoother K (estimated in the environment's own calibration "
    "window), true K (the floor of what compensation can do). Only coefficients determined to 3 sigma are applied."
)


def _interval(r: Mapping[str, Any] | None, scale: float = 1.0, fmt: str = ".3g", ci: bool = True) -> str:
    """``median [low, high]`` of a :func:`~ins_sim.app.study.median_ci` result (the median alone
    without ``ci``), ``—`` where undefined."""
    if not r or r.get("median") is None:
        return "—"
    text = format(r["median"] * scale, fmt)
    if ci and r.get("ci95"):
        lo, hi = (x * scale for x in r["ci95"])
        text += f" [{lo:{fmt}}, {hi:{fmt}}]"
    return text


def _reduction(r: Mapping[str, Any] | None, interval: bool = True) -> str:
    """A reduction in percent (its interval too if ``interval``), ``n.s.`` where the dynamic
    error is not significant, ``n.d.`` where the estimator determined no coefficient (nothing
    applied), ``—`` where the mode has no result."""
    if not r or r.get("missing"):
        return "—"
    if r.get("nothing_applied"):
        return "n.d."
    if not r["significant"] and not r["worse_than_raw"]:
        return "n.s."
    return (_interval(r, 100.0, ".0f") if interval else f"{100 * r['median']:.0f}") + "%"


def headline_rows(study: Mapping[str, Any], stress: bool = False) -> list[list[str]]:
    """Rows of the headline table: environment, raw RMS (position, attitude), then per mode the
    attitude and position reductions."""
    rows = []
    for env in study["environments"]:
        if env["stress"] != stress:
            continue
        raw = env["metrics"].get("raw") or {}
        row = [
            env["title"],
            str(len(env["seeds"])),
            _interval(raw.get("pos_rms_m")),
            _interval(raw.get("att_rms_arcsec")),
        ]
        for m in REDUCED_MODES:
            red = env["reduction"].get(m, {})
            row += [_reduction(red.get("att_rms_arcsec")), _reduction(red.get("pos_rms_m"))]
        rows.append(row)
    return rows


def headline_columns() -> list[str]:
    cols = ["environment", "seeds", "pos RMS raw m", "att RMS raw arcsec"]
    for m in REDUCED_MODES:
        cols += [f"att reduction, {MODES[m]}", f"pos reduction, {MODES[m]}"]
    return cols


def markdown_table(columns: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    return "\n".join(
        ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)] + ["| " + " | ".join(r) + " |" for r in rows]
    )


def console_table(study: Mapping[str, Any]) -> str:
    """The attitude and position reductions per environment and mode (medians, ``n.s.`` where not
    significant), within 120 columns, one row per environment by its scenario name (an amplified
    variant with its factor); the intervals are in ``study.json`` and the report."""
    short = {"lab_K": "lab", "ekf_K": "EKF", "smoother_K": "smoother", "true_K": "true"}
    head = ["environment", 'att raw "', "pos raw m"] + [f"att {short[m]}" for m in REDUCED_MODES]
    head += [f"pos {short[m]}" for m in REDUCED_MODES]
    body = []
    for env in study["environments"]:
        raw = env["metrics"].get("raw") or {}
        red = env["reduction"]
        title = env["scenario"].removesuffix("-amplified") + (f" x{env['amplification']:g}" if env["stress"] else "")
        body.append(
            [
                title,
                _interval(raw.get("att_rms_arcsec"), fmt=".3g", ci=False),
                _interval(raw.get("pos_rms_m"), ci=False),
            ]
            + [_reduction(red.get(m, {}).get("att_rms_arcsec"), interval=False) for m in REDUCED_MODES]
            + [_reduction(red.get(m, {}).get("pos_rms_m"), interval=False) for m in REDUCED_MODES]
        )
    w = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    lines = [" ".join(h.rjust(w[i]) if i else h.ljust(w[i]) for i, h in enumerate(head))]
    lines.append("-" * len(lines[0]))
    lines += [" ".join(c.rjust(w[i]) if i else c.ljust(w[i]) for i, c in enumerate(b)) for b in body]
    return "\n".join(lines)


def reduction_chart(study: Mapping[str, Any], path: Path, stress: bool = False) -> Path:
    """Bar chart of the attitude and position reductions per environment and mode, with the 95%
    intervals as whiskers; environments where the dynamic error is not significant are shaded."""
    envs = [e for e in study["environments"] if e["stress"] == stress]
    fig, axes = plt.subplots(1, 2, figsize=(13, 0.55 * len(envs) + 2.2), sharey=True)
    y = np.arange(len(envs))
    h = 0.8 / len(REDUCED_MODES)
    for ax, (q, title) in zip(axes, (("att_rms_arcsec", "attitude"), ("pos_rms_m", "position")), strict=True):
        for k, m in enumerate(REDUCED_MODES):
            med, lo, hi = [], [], []
            for e in envs:
                r = e["reduction"].get(m, {}).get(q) or {}
                ok = r.get("median") is not None
                med.append(100 * r["median"] if ok else np.nan)
                ci = r.get("ci95") or [r.get("median"), r.get("median")]
                lo.append(100 * (r["median"] - ci[0]) if ok else 0.0)
                hi.append(100 * (ci[1] - r["median"]) if ok else 0.0)
            ax.barh(y + (k - 1.5) * h, med, h, xerr=[lo, hi], capsize=2, label=MODES[m], color=f"C{k}")
        for i, e in enumerate(envs):
            r = e["reduction"].get("true_K", {}).get(q) or {}
            if not r.get("significant"):
                ax.axhspan(i - 0.45, i + 0.45, color="0.92", zorder=0)
                ax.text(
                    0.5,
                    i,
                    "not significant",
                    transform=ax.get_yaxis_transform(),
                    ha="center",
                    va="center",
                    color="0.4",
                    fontsize=8,
                )
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_xlabel(f"{title} RMS reduction against raw, % (median and 95% interval over seeds)")
        ax.set_xlim(-100, 105)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(y, [e["title"] for e in envs])
    axes[0].invert_yaxis()
    axes[1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, title="compensation")
    fig.suptitle(
        "Dynamic-error compensation, " + ("estimator stress test (amplified K)" if stress else "realistic units")
    )
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=100)
    plt.close(fig)
    return path


def _environment_section(env: Mapping[str, Any]) -> list[str]:
    out = [f"### {env['title']} (`{env['scenario']}`, {env['sensor_mode']} mode)", "", env["conclusion"], ""]
    cols = ["mode"] + [f"{q.replace('_', ' ')} median [95%]" for q in SCORES] + ["reduction att", "reduction pos"]
    rows = []
    for m, title in MODES.items():
        r = env["metrics"].get(m)
        if r is None:
            rows.append([title, "—", "—", "—", "—"])
            continue
        red = env["reduction"].get(m, {})
        rows.append(
            [title]
            + [_interval(r[q]) for q in SCORES]
            + [_reduction(red.get("att_rms_arcsec")), _reduction(red.get("pos_rms_m"))]
            if m != "raw"
            else [title] + [_interval(r[q]) for q in SCORES] + ["", ""]
        )
    out += [markdown_table(cols, rows), ""]
    for name, st in env["estimators"].items():
        rel, obs = st.get("K1_rel_error_median"), st.get("K1_sigma_over_K_median")
        if rel:
            out.append(
                f"- {name}: K1 error median (x/y/z) "
                + "/".join(f"{100 * v:.2g}%" for v in rel)
                + ", sigma(K1)/|K1| "
                + "/".join(f"{100 * v:.2g}%" for v in obs)
                + f"; determined K1 within 3 sigma: {st.get('determined_within_3sigma')}"
            )
        if st.get("failed"):
            out.append(f"- {name} failed in {len(st['failed'])} of {st['runs']} runs: {st['failed'][0]}")
    if env["failed"]:
        out.append(f"- {len(env['failed'])} runs failed: {env['failed'][0]['message']}")
    return out + [""]


def write_study_report(study: Mapping[str, Any], out_dir: Path, map_png: str | None = None) -> Path:
    """``out_dir/report.md`` with ``reductions.png`` (and ``reductions-stress.png``) beside it."""
    out_dir.mkdir(parents=True, exist_ok=True)
    parts = ["# How much the dithered RLGs' dynamic error costs, and how much compensation removes", ""]
    parts += [f"- {e['conclusion']}" for e in study["environments"] if not e["stress"]]
    parts += ["", "## Realistic units", "", markdown_table(headline_columns(), headline_rows(study)), ""]
    parts += [f"![reductions]({reduction_chart(study, out_dir / 'reductions.png').name})", ""]
    if map_png:
        parts += [
            "Where the dynamic error matters: coning vibration over frequency x angular-acceleration amplitude for "
            "the first unit's preset, 5 s free inertial per point (one unit, one noise draw shared by the variants; "
            "`ins-sim map` gives the full grid and the single-axis and sculling kinds).",
            "",
            f"![map]({map_png})",
            "",
        ]
    parts += ["**Legend.** " + LEGEND, ""]
    if any(e["stress"] for e in study["environments"]):
        parts += [
            "## Estimator stress test (amplified K)",
            "",
            "The true dynamic error is amplified (each scenario's factor) so that the estimators are exercised "
            "where realistic coefficients are below what the aiding resolves. These gains are not a realistic benefit.",
            "",
            markdown_table(headline_columns(), headline_rows(study, stress=True)),
            "",
            f"![stress]({reduction_chart(study, out_dir / 'reductions-stress.png', stress=True).name})",
            "",
        ]
    parts += ["## Per environment", ""]
    for env in study["environments"]:
        parts += _environment_section(env)
    labs = study.get("lab_calibrations", [])
    if labs:
        parts += [
            "## Lab calibrations",
            "",
            markdown_table(
                ["preset", "seed", "K from", "status"],
                [[str(x["preset"]), str(x["seed"]), x["K_source"], str(x["status"])] for x in labs],
            ),
            "",
        ]
    path = out_dir / "report.md"
    atomic_write_text(path, "\n".join(parts))
    return path
