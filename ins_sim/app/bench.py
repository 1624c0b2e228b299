"""Benchmarks: run scenarios end to end and tabulate raw vs compensated free-inertial errors;
and the error-free-IMU navigation check of the strapdown (``run_ideal``).

Part of the application layer (:mod:`ins_sim.app`), which alone knows ``trajectories``,
``compensation`` and the rest of ``ins_sim`` together.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from ins_sim.core.earth import earth_from_name
from ins_sim.strapdown.free_inertial import navigate_chunks
from trajectories import Trajectory

from .montecarlo import in_pool, one_run, store_run
from .output import sweep_stale_temp
from .report import write_report
from .runner import run_scenario
from .scenario import Scenario, load_scenario, scenario_from_record
from .scenario import names as all_names

#: Scenarios of ``ins-sim bench --quick`` (each shortened by its ``[quick]`` table).
QUICK = ("lab-calibration", "sculling-lever-arm-amplified", "field-isolator-amplified")


def run_bench(
    scenarios: list[Scenario],
    out_dir: str | Path | None = None,
    jobs: int = 1,
    on_done: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Run each scenario once (its own seed). With ``out_dir`` every run is written to
    ``out_dir/<scenario>/`` (summary.json, timeseries.npz, plots) and a report to
    ``out_dir/report.md``. A failed run gives ``{"scenario", "status": "failed", "message"}``
    and does not stop the others. Returns the summaries in the order given."""
    results: dict[int, dict] = {}

    def done(i: int, r: dict) -> None:
        results[i] = r
        if on_done:
            on_done(r)

    # longest first, so that the pool does not end on one long run (the results keep the order given)
    order = sorted(range(len(scenarios)), key=lambda i: -expected_cost(scenarios[i]))
    if out_dir is not None:
        started = time.time()
        out = Path(out_dir).resolve()
        out.mkdir(parents=True, exist_ok=True)
        sweep_stale_temp(out, started)
        specs = [({**sc.to_dict(), "_source": sc.source}, sc.seed) for sc in scenarios]

        def store(i: int, rec: dict) -> None:
            name = scenarios[i].name
            done(i, _load(out / name, store_run(rec, out / name, plots=True), name))

        if jobs > 1:
            in_pool(jobs, [(one_run, *specs[i]) for i in order], lambda k, f: store(order[k], f.result()))
        else:
            for i, a in enumerate(specs):
                store(i, one_run(*a))
        write_report(out)
    elif jobs > 1:
        calls = [(_summary_only, scenarios[i].to_dict(), scenarios[i].source) for i in order]
        in_pool(jobs, calls, lambda k, f: done(order[k], f.result()))
    else:
        for i, sc in enumerate(scenarios):
            done(i, _safe(run_scenario, sc))
    return [results[i] for i in range(len(scenarios))]


def expected_cost(sc: Scenario) -> float:
    """A relative run cost for scheduling: IMU samples simulated (nav or counter grid) times
    one plus the number of estimators (each processes the calibration window)."""
    cfg = sc.sensor_config()
    rate = cfg.nav_rate_hz if cfg.mode == "model" else cfg.counter_rate_hz
    return sc.end_s * rate + len(sc.estimators) * sc.calibration_duration_s * cfg.nav_rate_hz


def _safe(fn, sc: Scenario) -> dict:
    try:
        return fn(sc).summary
    except Exception as exc:  # reported in the table; the other scenarios go on
        return {"scenario": sc.name, "seed": sc.seed, "status": "failed", "message": f"{type(exc).__name__}: {exc}"}


def _summary_only(spec: dict, source: str) -> dict:
    try:
        sc = scenario_from_record(spec, source)
    except Exception as exc:
        return {"scenario": spec["name"], "seed": spec["seed"], "status": "failed", "message": str(exc)}
    return _safe(run_scenario, sc)


def _load(run_dir: Path, rec: dict, name: str) -> dict:
    if rec["status"] == "failed":
        return {"scenario": name, "seed": rec["seed"], "status": "failed", "message": rec["message"]}
    return json.loads((run_dir / "summary.json").read_text())


def resolve(names: list[str] | None, quick: bool) -> list[Scenario]:
    """Scenario objects for ``names`` (default: QUICK when ``quick``, else the whole catalogue
    with the amplified variants)."""
    chosen = names or (list(QUICK) if quick else all_names())
    return [load_scenario(n, quick=quick) for n in chosen]


# ------------------------------------------------------------------ error-free IMU check
@dataclass(frozen=True)
class NavRun:
    """One error-free navigation run and its error summary."""

    trajectory: str
    rate_hz: float
    coning: str
    summary: dict
    wall_s: float


def run_ideal(
    name: str, rate_hz: float, t_end: float | None, coning: str = "two-sample", progress: bool = False
) -> NavRun:
    """Error-free IMU on a trajectory (a catalogue name or a motion spec file ``*.toml``) ->
    strapdown -> errors against truth; the run is labelled with the spec's name."""
    traj = Trajectory.from_toml(name) if name.endswith(".toml") else Trajectory.from_catalogue(name)
    name = traj.name
    earth = earth_from_name(traj.spec.earth, traj.spec.gravity_m_per_s2)
    t_end = traj.duration_s if t_end is None else min(t_end, traj.duration_s)
    t0 = time.perf_counter()
    chunks = traj.iter_motion(rate_hz, chunk_s=10.0, t_end=t_end)
    if progress:
        chunks = tqdm(chunks, total=int(-(-t_end // 10.0)), desc=name, unit="chunk", leave=False)
    err = navigate_chunks(chunks, earth, coning)
    return NavRun(name, rate_hz, coning, err.summary(), time.perf_counter() - t0)
