"""The answer: for a realistic unit in a given environment, how much navigation error the dithered
RLGs' dynamic error costs, and how much of it a lab calibration, the online EKF and the batch
smoother remove — over a population of units and seeds, with confidence intervals.

Each environment is a shipped scenario (:data:`ENVIRONMENTS`; or a user's scenario file). For
seed ``s`` the unit is another draw of the scenario's sensor population
(:meth:`Scenario.with_unit_draw`, generator ``[s, 11]``: scale factors and axis
misalignments), the same unit in every environment that uses its preset. Its lab calibration is
the full ``lab-calibration`` scenario run on that unit (:func:`lab_scenario`; the coefficients its
EKF determines to 3 sigma, the smoother's where the EKF fails; a stress variant applies them
times its amplification, as its truth is). In every
environment the free-inertial window is navigated with the raw increments and compensated
with, in :data:`MODES` order, the lab-calibrated K, the environment's own online EKF K, its
smoother K and the true K, all through the same compensator
(:func:`compensation.compensator.output_regressors`), so the modes differ only in K. The
estimators keep the priors of the nominal scenario (the unit's specification), as a deployed
unit's would.

Statistics over the seeds (:func:`summarise`): the median and the 95% bootstrap confidence
interval (:func:`ins_sim.app.statistics.median_ci`) of the free-inertial RMS position
and attitude errors per mode, and of the paired reduction ``1 - comp / raw`` of the RMS. The
dynamic error is *significant* in an environment, for a quantity, where the true-K reduction's
interval lies beyond ±1% (:data:`PRACTICAL_BAND`); only there are reductions reported, as
numbers. A mode whose interval lies below -1% makes navigation *worse* than raw, and says so. The amplified variants
(``--stress``) are an estimator stress test, reported apart: their gains are not a realistic
benefit.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from compensation.regressors import FIR_PASS
from ins_sim.sensors.config import load_sensor_config
from trajectories import Trajectory, parse_spec

from .estimation import estimator_priors
from .montecarlo import in_pool
from .runner import determined_K, run_scenario
from .scenario import (
    Scenario,
    apply_quick,
    load_scenario,
    scenario_from_dict,
    scenario_from_record,
)
from .statistics import SCORES, median_ci

#: the shipped environments of the study: (title, scenario)
ENVIRONMENTS: tuple[tuple[str, str], ...] = (
    ("lab table", "lab-calibration"),
    ("coning (two-axis quadrature) vibration", "quadrature-vibration"),
    ("two-axis in-phase vibration", "inphase-vibration"),
    ("land vehicle on isolators", "field-isolator"),
    ("sculling with a lever arm", "sculling-lever-arm"),
    ("missile", "missile"),
    ("static", "static"),
)
#: the scenario that calibrates a unit in the lab
LAB_SCENARIO = "lab-calibration"
#: the compensation modes compared on the same data, and their titles
MODES: dict[str, str] = {
    "raw": "raw",
    "lab_K": "lab-calibrated K",
    "ekf_K": "online EKF K",
    "smoother_K": "smoother K",
    "true_K": "true K",
}
#: seeds of a study unless asked, full and quick
DEFAULT_SEEDS, QUICK_SEEDS = 10, 3
#: a reduction is significant where its 95% interval lies beyond this band around zero (a
#: fraction of the raw RMS): an interval that excludes zero by less is no benefit a user can see
PRACTICAL_BAND = 0.01


class StudyError(ValueError):
    """A study request is invalid (the CLI exits with code 2)."""


@dataclass(frozen=True)
class Task:
    """One run of the study: a scenario's record, the seed (which is also the unit's), the
    nominal scenario's record (whose priors the estimators keep) and coefficient sets to apply."""

    record: dict[str, Any]
    seed: int
    nominal: dict[str, Any]
    applied_K: dict[str, list] = field(default_factory=dict)


def _record(sc: Scenario) -> dict[str, Any]:
    return {**sc.to_dict(), "_source": sc.source}


def run_task(task: Task) -> dict[str, Any]:
    """Worker: the task's run, compact (per variant its free-inertial errors, per estimator its
    K with sigma and observability, or the failure); never raises for a failing run."""
    try:
        base = scenario_from_record(task.record, task.record.get("_source", "<study>")).with_seed(task.seed)
        sc = base.with_unit_draw(np.random.default_rng([task.seed, 11]))
        nominal = scenario_from_record(task.nominal, task.nominal.get("_source", "<study>"))
        applied = {k: np.asarray(v, dtype=float) for k, v in task.applied_K.items()}
        res = run_scenario(sc, priors=estimator_priors(nominal), applied_K=applied)
    except Exception as exc:  # reported in the study, the others go on
        return {"scenario": task.record["name"], "seed": task.seed, "status": "failed", "message": f"{exc}"}
    m = res.summary["metrics"]
    est = {
        name: {
            k: e[k]
            for k in ("status", "message", "K_hat", "K_sigma", "K_true", "observability", "regressor_snr")
            if k in e
        }
        for name, e in m["estimators"].items()
    }
    for e in est.values():  # how many coefficients the compensation applies (runner.determined_K)
        if e.get("status") == "ok" and e.get("K_hat"):
            K = determined_K(np.asarray(e["K_hat"]), np.asarray(e["K_sigma"]), e.get("regressor_snr"))
            e["n_applied"] = int(np.count_nonzero(K))
    errors = {v: {q: s[key] * f for q, (key, f, _) in SCORES.items()} for v, s in m["free_inertial"]["errors"].items()}
    return {
        "scenario": res.summary["scenario"],
        "seed": task.seed,
        "status": res.summary["status"],
        "errors": errors,
        "estimators": est,
        "wall_s": float(sum(res.summary["wall_s"].values())),
        "band_excess": m.get("band_excess"),
        "band_hz": m.get("band_hz"),
    }


def lab_K(run: Mapping[str, Any]) -> tuple[list | None, str]:
    """The K a lab calibration gives (its EKF's, else its smoother's; the determined coefficients,
    :func:`ins_sim.app.runner.determined_K`) and where it came from."""
    for name in ("ekf", "smoother"):
        e = run.get("estimators", {}).get(name, {})
        if e.get("status") == "ok" and e.get("K_hat"):
            return determined_K(np.asarray(e["K_hat"]), np.asarray(e["K_sigma"]), e.get("regressor_snr")).tolist(), name
    return None, f"the lab calibration failed ({run.get('message') or 'no estimator result'})"


def lab_scenario(quick: bool = False) -> Scenario:
    """The lab calibration of every study: :data:`LAB_SCENARIO` in full (all three axes; its quick
    form covers only x and would leave y and z to be estimated from noise), with its EKF alone
    when ``quick``."""
    lab = load_scenario(LAB_SCENARIO)
    return replace(lab, estimators=("ekf",)) if quick else lab


def calibrate_in_lab(preset: str, quick: bool = False, seed: int = 0) -> np.ndarray | None:
    """The K (3, p) a lab calibration (:func:`lab_scenario`) gives unit ``seed`` of ``preset`` (a
    preset name or file; the units share the preset's K and differ in scale factors and
    misalignments), its determined coefficients only (:func:`lab_K`); None if it fails."""
    lab = replace(lab_scenario(quick), sensor_preset=preset)
    lab.sensor_config()
    K, _ = lab_K(run_task(Task(_record(lab), seed, _record(lab))))
    return None if K is None else np.asarray(K, dtype=float)


def _map(fn: Callable[[Task], dict], tasks: Sequence[Task], jobs: int, scheduler: Any, on_done) -> list[dict]:
    """``fn`` over ``tasks`` in this process (``jobs`` 1), on a local pool or a Dask cluster; results in order."""
    out: list[dict | None] = [None] * len(tasks)
    if scheduler is not None:
        from distributed import Client
        from distributed import as_completed as d_completed

        client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
        try:
            futs = {client.submit(fn, t, pure=False): i for i, t in enumerate(tasks)}
            for f in d_completed(futs):
                out[futs[f]] = f.result()
                on_done(out[futs[f]])
        finally:
            if client is not scheduler:
                client.close()
    elif jobs <= 1:
        for i, t in enumerate(tasks):
            out[i] = fn(t)
            on_done(out[i])
    else:

        def done(i: int, f: Any) -> None:
            out[i] = f.result()
            on_done(out[i])

        in_pool(jobs, [(fn, t) for t in tasks], done)
    return [r for r in out if r is not None]


#: IMU rates a motion spec's environment may get: the lowest whose regressors' band holds the motion
ENVIRONMENT_RATES_HZ = (200.0, 400.0, 1000.0, 2000.0, 4000.0)
#: the aiding of a motion spec's environment (its calibration window): GNSS position and velocity
ENVIRONMENT_AIDING = (
    {"kind": "gnss_position", "rate_hz": 10.0, "sigma_m": 0.05},
    {"kind": "gnss_velocity", "rate_hz": 10.0, "sigma_m_per_s": 0.01},
)


def environment_scenario(path: str, spec: Mapping[str, Any], preset: str = "navigation-grade") -> Scenario:
    """The default field scenario of a motion spec file (docs/guide.md §2) for a unit of
    ``preset``: the motion at the lowest rate of :data:`ENVIRONMENT_RATES_HZ` whose regressors'
    band (``FIR_PASS`` of the rate) holds its highest frequency ``f_max``, the first half (less
    the last second, the record's margin) aided by :data:`ENVIRONMENT_AIDING`, the second half
    free inertial; its quick form 20 s of each. Its amplified variant's factor keeps
    ``a (f_max / f_n)^2`` at most 0.3 for the unit's lowest dither frequency ``f_n``, within
    [1, 100], one significant digit (docs/decisions.md D38)."""
    traj = Trajectory(parse_spec(dict(spec), path))
    f_max = traj.program.f_max_hz(0.0, traj.duration_s)
    rate = next((r for r in ENVIRONMENT_RATES_HZ if f_max <= FIR_PASS * r), None)
    if rate is None:
        raise StudyError(
            f"{path}: the motion reaches {f_max:g} Hz, beyond the regressors' band at the highest IMU rate "
            f"({FIR_PASS * ENVIRONMENT_RATES_HZ[-1]:g} Hz at {ENVIRONMENT_RATES_HZ[-1]:g} Hz)"
        )
    usable = traj.duration_s - 1.0
    if usable < 4.0:
        raise StudyError(f"{path}: duration {traj.duration_s:g} s: an environment needs at least 5 s of motion")
    half = math.floor(usable / 2.0 * rate) / rate
    f_n = min(g.natural_frequency_hz for g in load_sensor_config(preset).gyros)
    a = min(100.0, max(1.0, 0.3 * (f_n / f_max) ** 2)) if f_max > 0 else 100.0
    factor = float(f"{math.floor(a / 10 ** math.floor(math.log10(a))) * 10 ** math.floor(math.log10(a)):g}")
    table = {
        "name": str(spec.get("name") or Path(path).stem),
        "description": f"{spec.get('description', '')} (motion spec {Path(path).name}, default field scenario)",
        "trajectory": str(Path(path).resolve()),
        "seed": 0,
        "estimators": ["ekf", "smoother"],
        "sensors": {
            "preset": str(Path(preset).resolve()) if preset.endswith(".toml") else preset,
            "mode": "model",
            "nav_rate_hz": rate,
        },
        "calibration": {"duration_s": half, "aiding": [dict(a) for a in ENVIRONMENT_AIDING]},
        "free_inertial": {"duration_s": half},
        "quick": {"calibration_duration_s": min(20.0, half), "free_inertial_duration_s": min(20.0, half)},
        "amplified": {"factor": factor},
    }
    return scenario_from_dict(table, path)


def _environment(name: str, quick: bool, preset: str | None) -> Scenario:
    """A shipped scenario, a scenario file or a motion spec file (:func:`environment_scenario`
    for ``preset``, default navigation-grade)."""
    if name.endswith(".toml") and Path(name).is_file():
        try:
            with open(name, "rb") as fh:
                d = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise StudyError(f"{name}: not valid TOML: {exc}") from None
        if "trajectory" not in d and "segment" in d:
            sc = environment_scenario(name, d, preset or "navigation-grade")
        else:
            sc = scenario_from_dict(d, name)
        return apply_quick(sc) if quick else sc
    return load_scenario(name, quick=quick)


def resolve_environments(
    names: Iterable[str] | None, quick: bool, stress: bool, unit_preset: str | None = None
) -> list[tuple[str, Scenario]]:
    """``(title, scenario)`` of the study's environments: the shipped ones (:data:`ENVIRONMENTS`)
    or the named scenarios / files, each with its amplified variant after the realistic ones when
    ``stress``; a motion spec file becomes its default field scenario (:func:`environment_scenario`)
    for ``unit_preset``."""
    chosen = list(names or [s for _, s in ENVIRONMENTS])
    titles = {s: t for t, s in ENVIRONMENTS}
    out = []
    for n in chosen:
        sc = _environment(n, quick, unit_preset)
        out.append((titles.get(n, sc.name), sc))
    for title, sc in list(out) if stress else []:
        if sc.amplified or sc.amplified_factor == 1.0:  # a variant already, or no factor the motion allows
            continue
        out.append((f"{title} (amplified x{sc.amplified_factor:g})", sc.amplified_variant()))
    return out


def run_study(
    environments: Sequence[tuple[str, Scenario]],
    seeds: Sequence[int],
    jobs: int = 1,
    scheduler: Any = None,
    sensor_mode: str | None = None,
    unit_preset: str | None = None,
    quick: bool = False,
    on_done: Callable[[dict], None] | None = None,
) -> dict[str, Any]:
    """Run the study (module docstring) and return :func:`summarise` of it with the runs."""
    if not seeds:
        raise StudyError("--seeds: the study needs at least one seed")
    if not environments:
        raise StudyError("the study needs at least one environment")

    def prepare(sc: Scenario) -> Scenario:
        if unit_preset is not None:
            sc = replace(sc, sensor_preset=unit_preset)
            sc.sensor_config()
        return sc.with_sensor_mode(sensor_mode) if sensor_mode and not sc.amplified else sc

    envs = [(t, prepare(sc)) for t, sc in environments]
    lab = prepare(lab_scenario(quick))
    presets = sorted({sc.sensor_preset for _, sc in envs})
    done = on_done or (lambda r: None)
    # stage 1: every unit's lab calibration (one per preset and seed)
    labs = {}
    lab_tasks = []
    for preset in presets:
        lab_p = replace(lab, sensor_preset=preset)
        for s in seeds:
            lab_tasks.append(((preset, s), Task(_record(lab_p), s, _record(lab_p))))
    for (key, _), r in zip(lab_tasks, _map(run_task, [t for _, t in lab_tasks], jobs, scheduler, done), strict=True):
        labs[key] = r
    # stage 2: every environment on every unit, with its lab calibration's K; an environment
    # that is the lab calibration itself is its stage-1 run, whose lab-calibrated variant is the
    # variant of the estimator the lab K came from
    tasks, where = [], []
    per_env: list[list[dict]] = [[] for _ in envs]
    for i, (_, sc) in enumerate(envs):
        is_lab = _record(sc) == _record(replace(lab, sensor_preset=sc.sensor_preset))
        for s in seeds:
            K, src = lab_K(labs[(sc.sensor_preset, s)])
            if is_lab:
                per_env[i].append(_as_lab_variant(labs[(sc.sensor_preset, s)], src if K is not None else None))
                continue
            # a stress variant's truth is the unit's K times its factor: so is its lab K
            applied = {"lab": (np.asarray(K) * sc.amplification).tolist()} if K is not None else {}
            tasks.append(Task(_record(sc), s, _record(sc), applied))
            where.append(i)
    runs = _map(run_task, tasks, jobs, scheduler, done)
    for i, r in zip(where, runs, strict=True):
        per_env[i].append(r)
    for runs_i in per_env:
        runs_i.sort(key=lambda r: r["seed"])
    return summarise(envs, per_env, labs, seeds)


def _as_lab_variant(run: dict[str, Any], source: str | None) -> dict[str, Any]:
    """The lab calibration's own run as the lab environment's: its ``lab_K`` variant is the
    ``source`` estimator's (the same coefficients through the same compensator)."""
    if source is None or "errors" not in run:
        return run
    return {**run, "errors": {**run["errors"], "lab_K": run["errors"][f"{source}_K"]}}


# ---------------------------------------------------------------------------- statistics


def _reduction(runs: Sequence[dict], mode: str, q: str) -> list[float]:
    """The paired per-seed reductions ``1 - comp / raw`` of quantity ``q`` for ``mode``."""
    out = []
    for r in runs:
        e = r.get("errors", {})
        if mode in e and "raw" in e and e["raw"][q] > 0:
            out.append(1.0 - e[mode][q] / e["raw"][q])
    return out


def _applied_in(runs: Sequence[dict], mode: str) -> int:
    """In how many runs ``mode`` applied at least one coefficient: an estimator mode only its
    determined ones (:func:`ins_sim.app.runner.determined_K`), so with none it is raw navigation."""
    name = {"ekf_K": "ekf", "smoother_K": "smoother"}.get(mode)
    if name is None:
        return sum(mode in r.get("errors", {}) for r in runs)
    return sum(r.get("estimators", {}).get(name, {}).get("n_applied", 0) > 0 for r in runs)


def summarise(envs: Sequence[tuple[str, Scenario]], per_env: Sequence[Sequence[dict]], labs: Mapping, seeds) -> dict:
    """The study's statistics per environment (module docstring), its conclusions and the runs."""
    out: dict[str, Any] = {
        "seeds": list(seeds),
        "modes": MODES,
        "quantities": {q: u for q, (_, _, u) in SCORES.items()},
    }
    rows = []
    for (title, sc), runs in zip(envs, per_env, strict=True):
        ok = [r for r in runs if r.get("status") != "failed"]
        env: dict[str, Any] = {
            "title": title,
            "scenario": sc.name,
            "amplification": sc.amplification,
            "stress": sc.amplified,
            "sensor_mode": sc.sensor_mode,
            "seeds": [r["seed"] for r in ok],
            "failed": [{"seed": r["seed"], "message": r.get("message")} for r in runs if r.get("status") == "failed"],
            "metrics": {},
            "reduction": {},
            "estimators": _estimator_statistics(ok),
            "runs": [{k: r[k] for k in ("seed", "status", "errors", "wall_s") if k in r} for r in ok],
            "band": _band_statistics(ok),
        }
        for mode in MODES:
            vals = {q: [r["errors"][mode][q] for r in ok if mode in r["errors"]] for q in SCORES}
            if not any(vals.values()):
                env["metrics"][mode] = None
                continue
            env["metrics"][mode] = {q: median_ci(v) for q, v in vals.items()}
        for q in SCORES:
            truth = median_ci(_reduction(ok, "true_K", q))
            significant = truth["ci95"] is not None and (
                truth["ci95"][0] > PRACTICAL_BAND or truth["ci95"][1] < -PRACTICAL_BAND
            )
            for mode in MODES:
                if mode == "raw":
                    continue
                red = median_ci(_reduction(ok, mode, q))
                worse = red["ci95"] is not None and red["ci95"][1] < -PRACTICAL_BAND
                applied = _applied_in(ok, mode)
                env["reduction"].setdefault(mode, {})[q] = {
                    **(red if significant or worse else {"median": None, "ci95": None, "n": red["n"]}),
                    "significant": bool(significant),
                    "worse_than_raw": bool(worse),
                    "missing": red["n"] == 0,
                    "applied_in": applied,
                    "nothing_applied": red["n"] > 0 and applied == 0,
                }
        env["conclusion"] = conclusion(env)
        rows.append(env)
    out["environments"] = rows
    out["lab_calibrations"] = [
        {"preset": p, "seed": s, "K_source": lab_K(r)[1], "K": lab_K(r)[0], "status": r.get("status")}
        for (p, s), r in labs.items()
    ]
    return out


#: Above this fraction of the motion's angular-acceleration power beyond the estimators' band (any gyro,
#: median over the units) the study says that the environment exceeds the band.
BAND_EXCESS_NOTE = 0.1


def _band_statistics(runs: Sequence[dict]) -> dict[str, Any] | None:
    """Median over the runs of each gyro's band excess
    (:meth:`compensation.readout.ReadoutModel.band_excess`) and the band (Hz); None without truth."""
    ex = [r["band_excess"] for r in runs if r.get("band_excess") is not None]
    if not ex:
        return None
    return {"excess_median": np.median(np.asarray(ex, dtype=float), axis=0).tolist(), "band_hz": runs[0].get("band_hz")}


def _estimator_statistics(runs: Sequence[dict]) -> dict[str, Any]:
    """Per estimator: runs that failed, and per gyro the median |K1 error| / |K1| and the median
    ``sigma(K1)/|K1|`` over the seeds, with the fraction of determined K1 within 3 sigma."""
    out: dict[str, Any] = {}
    for name in ("ekf", "smoother"):
        es = [r["estimators"][name] for r in runs if name in r.get("estimators", {})]
        if not es:
            continue
        good = [e for e in es if e.get("status") == "ok" and e.get("K_hat")]
        stats: dict[str, Any] = {"runs": len(es), "failed": [e.get("message") for e in es if e.get("status") != "ok"]}
        if good:
            K, S, T = (np.array([e[k] for e in good], dtype=float)[:, :, 0] for k in ("K_hat", "K_sigma", "K_true"))
            rel, obs = np.abs(K - T) / np.abs(T), S / np.abs(T)
            det = obs < 0.1
            z = np.abs(K - T) / S
            stats["K1_rel_error_median"] = [float(np.median(rel[:, j])) for j in range(3)]
            stats["K1_sigma_over_K_median"] = [float(np.median(obs[:, j])) for j in range(3)]
            stats["determined_within_3sigma"] = float(np.mean(z[det] < 3.0)) if det.any() else None
        out[name] = stats
    return out


def _fmt_pct(r: Mapping[str, Any]) -> str:
    lo, hi = r["ci95"] if r["ci95"] else (r["median"], r["median"])
    return f"{100 * r['median']:.0f}% [{100 * lo:.0f}, {100 * hi:.0f}]"


def conclusion(env: Mapping[str, Any]) -> str:
    """One sentence from the numbers: whether the dynamic error is significant in attitude and in
    position, what each mode removes of it (in how many units it applied anything, where not in
    all; or that it makes navigation worse), over how many seeds."""
    n = len(env["seeds"])
    if not n:
        return f"{env['title']}: no run finished ({len(env['failed'])} failed)."
    raw = env["metrics"].get("raw") or {}
    parts = []
    for q, (_, _, unit) in SCORES.items():
        red = {m: env["reduction"].get(m, {}).get(q) for m in MODES if m != "raw"}
        name = "attitude" if q.startswith("att") else "position"
        base = f"{name} RMS {raw[q]['median']:.3g} {unit}" if raw.get(q) and raw[q]["median"] is not None else name
        worse = [MODES[m] for m, r in red.items() if r and r["worse_than_raw"]]
        if not any(r and r["significant"] for r in red.values()):
            text = f"the dynamic error is not significant in {base}"
        else:
            done = [
                f"{MODES[m]} {_fmt_pct(r)}"
                + (f" (applied in {r['applied_in']} of {r['n']} units)" if r["applied_in"] < r["n"] else "")
                for m, r in red.items()
                if r and not r["missing"] and r["median"] is not None and not r["nothing_applied"]
            ]
            text = f"the dynamic error is significant in {base}: reduction {', '.join(done)}"
            idle = [MODES[m] for m, r in red.items() if r and r["nothing_applied"]]
            if idle:
                text += f" ({' and '.join(idle)}: no coefficient determined to 3 sigma, nothing applied)"
        if worse:
            text += f"; {' and '.join(worse)} make{'s' if len(worse) == 1 else ''} it worse than raw"
        parts.append(text)
    for name, st in env["estimators"].items():
        if st.get("failed"):
            parts.append(f"the {name} failed in {len(st['failed'])} of {st['runs']} runs ({st['failed'][0]})")
    band = env.get("band")
    if band and max(band["excess_median"]) > BAND_EXCESS_NOTE:
        j = int(np.argmax(band["excess_median"]))
        parts.append(
            f"{100 * band['excess_median'][j]:.0f}% of the motion's angular-acceleration power about gyro "
            f"{'xyz'[j]} lies beyond the estimators' band ({band['band_hz'][j]:.0f} Hz), where the dynamic "
            "error is neither estimated nor compensated"
        )
    if env["failed"]:
        parts.append(f"{len(env['failed'])} runs failed ({env['failed'][0]['message']})")
    kind = "estimator stress test (amplified K, not a realistic benefit)" if env["stress"] else "realistic unit"
    return f"{env['title']} ({kind}, {env['sensor_mode']}-mode gyros, {n} seeds): " + "; ".join(parts) + "."
