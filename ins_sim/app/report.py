"""Markdown report of a set of runs: one table of all scenarios, then a section per scenario
with its K estimates, free-inertial errors, consistency, timings and plots (PNG files linked
relative to the report, so the folder renders as is)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from ins_sim.core.atomic import atomic_write_text

VARIANTS = ("raw", "ekf_K", "smoother_K", "true_K", "true_dyn")


def _g(x, fmt: str = ".3g") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return format(x, fmt)


def find_runs(root: str | Path) -> list[Path]:
    """Every ``summary.json`` under ``root`` (a run folder, a bench or a batch folder)."""
    root = Path(root)
    return sorted(root.rglob("summary.json")) if root.is_dir() else []


def table_rows(summaries: list[dict]) -> list[dict]:
    """One row per run: final free-inertial position/attitude error per variant, the EKF/smoother
    K1 relative error of the best-determined gyro, the regime, the gap closed and the wall time."""
    rows = []
    for s in summaries:
        m = s["metrics"]
        fe = m["free_inertial"]["errors"]
        row = {
            "scenario": s["scenario"],
            "seed": s["seed"],
            "status": s["status"],
            "regime": m["observability"].get("regime"),
            "amplification": s["config"].get("amplification", 1.0),
            "wall_s": sum(s["wall_s"].values()),
        }
        for v in VARIANTS:
            row[f"pos_final_m/{v}"] = fe[v]["position_m_final"] if v in fe else None
            row[f"att_final_rad/{v}"] = fe[v]["attitude_rad_final"] if v in fe else None
        for e in ("ekf", "smoother"):
            est = m["estimators"].get(e)
            if est and est["status"] == "ok" and est["K_relative_error"]:
                # the best-determined gyro (smallest sigma(K1)/|K1|): a window that excites one
                # axis determines one gyro's K1, and a median would report the others
                rel_sig = [est["K_sigma"][j][0] / max(abs(est["K_true"][j][0]), 1e-30) for j in range(3)]
                row[f"K1_rel_err/{e}"] = abs(est["K_relative_error"][int(np.argmin(rel_sig))][0])
            else:
                row[f"K1_rel_err/{e}"] = None if not est else est["status"]
        g = m["free_inertial"]["gap_closed_vs_true_K"].get("ekf_K", {})
        row["gap_closed_pos/ekf"] = g.get("position_m")
        rows.append(row)
    return rows


def format_table(rows: list[dict], markdown: bool = False) -> str:
    """The comparison table (plain text or Markdown)."""
    cols = [
        ("scenario", "scenario", "s"),
        ("K x", "amplification", "g"),
        ("regime", "regime", "s"),
        ("K1 err EKF", "K1_rel_err/ekf", ".2%"),
        ("K1 err smoother", "K1_rel_err/smoother", ".2%"),
        ("pos raw m", "pos_final_m/raw", ".3g"),
        ("pos EKF-K m", "pos_final_m/ekf_K", ".3g"),
        ("pos smoother-K m", "pos_final_m/smoother_K", ".3g"),
        ("pos true-K m", "pos_final_m/true_K", ".3g"),
        ('att raw "', "att_final_rad/raw", "arcsec"),
        ('att EKF-K "', "att_final_rad/ekf_K", "arcsec"),
        ('att true-K "', "att_final_rad/true_K", "arcsec"),
        ("gap closed EKF", "gap_closed_pos/ekf", ".0%"),
        ("wall s", "wall_s", ".1f"),
    ]

    def cell(r, key, fmt):
        x = r.get(key)
        if isinstance(x, str):
            return x
        if fmt == "arcsec":
            return _g(None if x is None else x * 206264.806, ".3g")
        return _g(x, fmt) if fmt != "s" else str(x)

    body = [[cell(r, k, f) for _, k, f in cols] for r in rows]
    head = [c[0] for c in cols]
    if markdown:
        return "\n".join(
            ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(b) + " |" for b in body]
        )
    w = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)]
    lines = ["  ".join(h.rjust(w[i]) if i else h.ljust(w[i]) for i, h in enumerate(head))]
    lines.append("-" * len(lines[0]))
    lines += ["  ".join(c.rjust(w[i]) if i else c.ljust(w[i]) for i, c in enumerate(b)) for b in body]
    return "\n".join(lines)


def _section(s: dict, run_dir: Path, report_dir: Path) -> str:
    m = s["metrics"]
    out = [f"## {s['scenario']} (seed {s['seed']}, {s['status']})", "", s["config"].get("description", ""), ""]
    out.append(
        f"Observability regime: **{m['observability'].get('regime')}** "
        f"(σ(K1)/|K1| = {_g(m['observability'].get('sigma_over_K'))}, from {m['observability'].get('source')})."
    )
    out.append("")
    names = m.get("K_names", [])
    for e, est in m["estimators"].items():
        out.append(f"### {e}: {est['status']}")
        if est["status"] != "ok":
            out += ["", f"> {est.get('message', '')}", ""]
            continue
        out += ["", "| gyro | coef | K̂ | σ | truth | (K̂−K)/σ |", "|---|---|---|---|---|---|"]
        for j in range(len(est["K_hat"])):
            for i in range(len(est["K_hat"][j])):
                out.append(
                    f"| {'xyz'[j]} | {names[i] if i < len(names) else i} | {_g(est['K_hat'][j][i])} | "
                    f"{_g(est['K_sigma'][j][i])} | {_g(est['K_true'][j][i])} | "
                    f"{_g(est['K_error_over_sigma'][j][i], '.2f')} |"
                )
        out += [
            "",
            f"NEES(K) = {_g(est['nees_K'])} (95% band {[_g(x) for x in est['nees_K_band95']]}, "
            f"{est['nees_K_dof']} dof); mean attitude NEES = {_g(est.get('nees_attitude_mean'))} "
            f"(band {[_g(x) for x in est.get('nees_attitude_mean_band95', [])]}); "
            f"rejected measurements: {est['rejected']}; χ²/dof = {_g(est['chi2'])}/{_g(est['dof'])}.",
            "",
        ]
        for kind, n in est.get("nis", {}).items():
            out.append(f"- NIS {kind}: mean {_g(n['mean'])} over {n['n']} (band {[_g(x) for x in n['mean_band95']]})")
        out.append("")
    out += [
        "### free inertial",
        "",
        "| variant | pos RMS m | pos final m | pos max m | vel final m/s | att final ″ | reduction (pos final) |",
        "|---|---|---|---|---|---|---|",
    ]
    fi = m["free_inertial"]
    for v, e in fi["errors"].items():
        red = fi["reduction_ratio_final"].get(v, {}).get("position_m")
        out.append(
            f"| {v} | {_g(e['position_m_rms'])} | {_g(e['position_m_final'])} | {_g(e['position_m_max'])} | "
            f"{_g(e['velocity_m_per_s_final'])} | {_g(e['attitude_rad_final'] * 206264.806)} | {_g(red)} |"
        )
    gaps = fi["gap_closed_vs_true_K"]
    if gaps:
        out += [
            "",
            "Gap between raw and true-K closed: "
            + "; ".join(
                f"{k}: position {_g(g['position_m'], '.0%')}, attitude {_g(g['attitude_rad'], '.0%')}"
                for k, g in gaps.items()
            ),
        ]
    out += ["", "Wall time: " + ", ".join(f"{k} {v:.2f} s" for k, v in s["wall_s"].items()), ""]
    rel = os.path.relpath(run_dir, report_dir)
    for p in s.get("plots", []):
        out.append(f"![{p}]({Path(rel, p).as_posix()})")
    out.append("")
    return "\n".join(out)


def write_report(root: str | Path, out: str | Path | None = None, title: str = "ins-sim benchmark report") -> Path:
    """``root/report.md`` (or ``out``) for every run under ``root``."""
    runs = find_runs(root)
    if not runs:
        raise FileNotFoundError(f"no run results (summary.json) under {root}")
    out = Path(out) if out else Path(root) / "report.md"
    summaries = [json.loads(p.read_text()) for p in runs]
    parts = [f"# {title}", "", format_table(table_rows(summaries), markdown=True), ""]
    parts += [
        _section(s, p.parent, out.parent.resolve() if out.parent.exists() else out.parent)
        for s, p in zip(summaries, [r.resolve() for r in runs], strict=True)
    ]
    atomic_write_text(out, "\n".join(parts))
    return out
