"""Markdown report of a set of runs: one table of all scenarios, then a section per scenario
with its K estimates, free-inertial errors, consistency, timings and plots (PNG files linked
relative to the report, so the folder renders as is)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from ins_sim.core.atomic import atomic_write_text

from .statistics import ARCSEC_PER_RAD, median_ci

VARIANTS = ("raw", "lab_K", "ekf_K", "smoother_K", "true_K", "true_dyn")


def _g(x, fmt: str = ".3g") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return format(x, fmt)


def _arcsec(x: float | None) -> float | None:
    """Radians to arcsec; None (null in a summary: undefined) stays None."""
    return None if x is None else x * ARCSEC_PER_RAD


def find_runs(root: str | Path) -> list[Path]:
    """Every ``summary.json`` under ``root`` (a run folder, a bench or a batch folder)."""
    root = Path(root)
    return sorted(root.rglob("summary.json")) if root.is_dir() else []


def _observability_cell(obs: dict) -> str:
    """``0.4/50/>100%``: sigma(K1)/|K1| of gyros x, y, z in percent (:func:`statistics.observability`),
    ``>100`` where unobservable."""

    def pct(r: float | None) -> str:
        if r is None:  # undefined (a zero true K), null in the summary
            return "—"
        return ">100" if not r < 1.0 else f"{100 * r:.2g}" if r < 0.1 else f"{100 * r:.0f}"

    per = obs.get("per_gyro") or []
    return "/".join(pct(g["sigma_over_K"][0]) for g in per) + "%" if per else str(obs.get("regime"))


def scenario_label(name: str, amplification: float) -> str:
    """A scenario's name in tables: an amplified variant as its base name and factor (``sculling-lever-arm ×100``)."""
    return name if amplification == 1.0 else f"{name.removesuffix('-amplified')} ×{amplification:g}"


def table_rows(summaries: list[dict]) -> list[dict]:
    """One row per run: the free-inertial RMS position and attitude errors per variant, the
    EKF/smoother K1 relative error of the best-determined gyro (smallest sigma(K1)/|K1|: a window
    that excites one axis determines one gyro's K1), sigma(K1)/|K1| of each gyro, the wall time."""
    rows = []
    for s in summaries:
        m = s["metrics"]
        fe = m["free_inertial"]["errors"]
        row = {
            "scenario": s["scenario"],
            "label": scenario_label(s["scenario"], s["config"].get("amplification", 1.0)),
            "seed": s["seed"],
            "status": s["status"],
            "observability": _observability_cell(m["observability"]),
            "amplification": s["config"].get("amplification", 1.0),
            "wall_s": sum(s["wall_s"].values()),
        }
        for v in VARIANTS:
            row[f"pos_rms_m/{v}"] = fe[v]["position_m_rms"] if v in fe else None
            row[f"att_rms_rad/{v}"] = fe[v]["attitude_rad_rms"] if v in fe else None
        for e in ("ekf", "smoother"):
            est = m["estimators"].get(e)
            if est and est["status"] == "ok" and est["K_relative_error"]:
                best = "xyz".index(est["observability"]["best_gyro"])
                rel = est["K_relative_error"][best][0]
                row[f"K1_rel_err/{e}"] = None if rel is None else abs(rel)
            else:
                row[f"K1_rel_err/{e}"] = None if not est else est["status"]
        rows.append(row)
    return rows


#: the columns of :func:`format_table`: heading, row key, format
TABLE_COLUMNS = (
    ("scenario", "label", "s"),
    ("seed", "seed", "s"),
    ("σ/|K1| xyz", "observability", "s"),
    ("K1 EKF", "K1_rel_err/ekf", ".1%"),
    ("K1 sm.", "K1_rel_err/smoother", ".1%"),
    ("pos raw", "pos_rms_m/raw", ".3g"),
    ("pos EKF", "pos_rms_m/ekf_K", ".3g"),
    ("pos true", "pos_rms_m/true_K", ".3g"),
    ("att raw", "att_rms_rad/raw", "arcsec"),
    ("att EKF", "att_rms_rad/ekf_K", "arcsec"),
    ("att true", "att_rms_rad/true_K", "arcsec"),
    ("wall s", "wall_s", ".0f"),
)
#: what the columns of :func:`format_table` mean
TABLE_LEGEND = (
    "Scenario: an amplified variant (K times the factor: an estimator stress test) as ×factor. "
    "RMS over the free-inertial window of the position error (m) and attitude error (arcsec), navigated "
    "from the true state with raw increments, with the EKF's K (EKF) and with the true K (true); K1 EKF, "
    "K1 sm.: |K1 estimate - truth| / |truth| of the best-determined gyro, EKF and smoother; "
    "σ/|K1| xyz: σ(K1)/|K1| of gyros x/y/z, the estimator's own uncertainty: below 10% the coefficient is "
    "determined, above 100% unobservable."
)


def format_table(rows: list[dict], markdown: bool = False) -> str:
    """The comparison table (plain text, at most 120 columns for the catalogue's names, or Markdown)."""

    def cell(r, key, fmt):
        x = r.get(key)
        if isinstance(x, str):
            return x
        if fmt == "arcsec":
            return _g(_arcsec(x), ".3g")
        return _g(x, fmt) if fmt != "s" else str(x)

    body = [[cell(r, k, f) for _, k, f in TABLE_COLUMNS] for r in rows]
    head = [c[0] for c in TABLE_COLUMNS]
    if markdown:
        return "\n".join(
            ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(b) + " |" for b in body]
        )
    w = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)]
    lines = [" ".join(h.rjust(w[i]) if i else h.ljust(w[i]) for i, h in enumerate(head))]
    lines.append("-" * len(lines[0]))
    lines += [" ".join(c.rjust(w[i]) if i else c.ljust(w[i]) for i, c in enumerate(b)) for b in body]
    return "\n".join(lines)


#: the variants and quantities of the aggregate over seeds
AGGREGATE_VARIANTS = ("raw", "ekf_K", "smoother_K", "true_K")


def aggregate_rows(rows: list[dict]) -> list[list[str]]:
    """Per scenario run over two seeds or more: the number of seeds, and per variant the median
    RMS position and attitude errors with their 95% bootstrap interval
    (:func:`ins_sim.app.statistics.median_ci`)."""
    groups: dict[tuple[str, float], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["amplification"]), []).append(r)
    out = []
    for (name, amp), rs in groups.items():
        if len(rs) < 2:
            continue
        line = [name, f"{amp:g}", str(len(rs))]
        for v in AGGREGATE_VARIANTS:
            for key, scale in ((f"pos_rms_m/{v}", 1.0), (f"att_rms_rad/{v}", ARCSEC_PER_RAD)):
                r = median_ci([x[key] * scale for x in rs if isinstance(x.get(key), float)])
                line.append(_interval(r))
        out.append(line)
    return out


def _interval(r: dict) -> str:
    if r["median"] is None:
        return "—"
    return _g(r["median"]) + (f" [{_g(r['ci95'][0])}, {_g(r['ci95'][1])}]" if r["ci95"] else "")


def _section(s: dict, run_dir: Path, report_dir: Path) -> str:
    m = s["metrics"]
    out = [f"## {s['scenario']} (seed {s['seed']}, {s['status']})", "", s["config"].get("description", ""), ""]
    obs = m["observability"]
    out.append(
        f"Observability: **{obs.get('regime')}** for the best-determined gyro's K1 "
        f"(σ(K1)/|K1| per gyro: {_observability_cell(obs)}, from the {obs.get('source')})."
    )
    out.append("")
    names = m.get("K_names", [])
    for e, est in m["estimators"].items():
        out.append(f"### {e}: {est['status']}")
        if est["status"] != "ok":
            out += ["", f"> {est.get('message', '')}", ""]
            continue
        out += [
            "",
            "| gyro | coef | K̂ | σ | truth | (K̂−K)/σ | σ/|K| | observability |",
            "|---|---|---|---|---|---|---|---|",
        ]
        per = est["observability"]["per_gyro"]
        for j in range(len(est["K_hat"])):
            for i in range(len(est["K_hat"][j])):
                out.append(
                    f"| {'xyz'[j]} | {names[i] if i < len(names) else i} | {_g(est['K_hat'][j][i])} | "
                    f"{_g(est['K_sigma'][j][i])} | {_g(est['K_true'][j][i])} | "
                    f"{_g(est['K_error_over_sigma'][j][i], '.2f')} | {_g(per[j]['sigma_over_K'][i], '.2g')} | "
                    f"{per[j]['label'][i]} |"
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
        "| variant | pos RMS m | pos max m | pos final m | vel RMS m/s | att RMS ″ | att max ″ | att final ″ | "
        "RMS reduction pos / att |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    fi = m["free_inertial"]
    for v, e in fi["errors"].items():
        red = fi["reduction_rms"].get(v, {})
        out.append(
            f"| {v} | {_g(e['position_m_rms'])} | {_g(e['position_m_max'])} | {_g(e['position_m_final'])} | "
            f"{_g(e['velocity_m_per_s_rms'])} | {_g(_arcsec(e['attitude_rad_rms']))} | "
            f"{_g(_arcsec(e['attitude_rad_max']))} | {_g(_arcsec(e['attitude_rad_final']))} | "
            f"{_g(red.get('position_m'), '.1%')} / {_g(red.get('attitude_rad'), '.1%')} |"
        )
    out += [
        "",
        "Over one seed the reductions are not a result: a reduction is significant only against the spread over "
        "seeds and units (`ins-sim study`).",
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
    rows = table_rows(summaries)
    parts = [f"# {title}", "", format_table(rows, markdown=True), "", TABLE_LEGEND, ""]
    agg = aggregate_rows(rows)
    if agg:
        quantities = ("pos RMS m", "att RMS ″")
        head = ["scenario", "K x", "seeds"] + [f"{q} {v}" for v in AGGREGATE_VARIANTS for q in quantities]
        parts += [
            "## Aggregate over seeds",
            "",
            "| " + " | ".join(head) + " |",
            "|" + "---|" * len(head),
            *("| " + " | ".join(r) + " |" for r in agg),
            "",
            "Median over the seeds of the free-inertial RMS error, with its 95% bootstrap interval in brackets.",
            "",
        ]
    parts += [
        _section(s, p.parent, out.parent.resolve() if out.parent.exists() else out.parent)
        for s, p in zip(summaries, [r.resolve() for r in runs], strict=True)
    ]
    atomic_write_text(out, "\n".join(parts))
    return out
