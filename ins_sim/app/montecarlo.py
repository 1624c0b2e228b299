"""Monte Carlo over seeds: one run per seed, streamed to disk, resumable, local or on Dask.

Layout of a batch directory::

    batch.json                  # scenario, seeds, status of every run (rewritten atomically)
    seed-000042/summary.json    # a finished run (written last by runner.write_run)
    seed-000042/error.json      # a failed run: the message (retried on resume)

Executors: ``workers=0`` runs in this process (debugging, tests); otherwise a local
``concurrent.futures.ProcessPoolExecutor`` with ``workers`` processes (default: the CPU
count); or a Dask distributed cluster when ``scheduler`` is an address (``tcp://host:8786``)
or a ``distributed.Client``/``LocalCluster`` object. Every run writes its own folder from the
worker, atomically, so an interrupted batch keeps what finished; ``run_batch`` skips the seeds
whose ``summary.json`` exists. A run is a pure function of (scenario, seed): the same seed
gives bit-identical metrics whichever executor ran it.
"""

from __future__ import annotations

import json
import multiprocessing
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ins_sim.core.atomic import atomic_write_text

from .output import dumps, write_run
from .runner import run_scenario
from .scenario import Scenario, scenario_from_record

#: Worker processes are spawned, not forked: forking a process whose OpenMP/TBB runtime
#: (numba, gtsam) is already running is unsafe and aborts ("fork() called from a process
#: already using GNU OpenMP").
SPAWN = multiprocessing.get_context("spawn")


def run_dir(batch_dir: Path, seed: int) -> Path:
    return Path(batch_dir) / f"seed-{seed:06d}"


def one_run(scenario: dict, seed: int, out_dir: str, plots: bool = True) -> dict:
    """Worker: run ``scenario`` (its ``to_dict``) with ``seed`` into ``out_dir``; never raises
    for a failing run: returns ``{"seed", "status", "message"?}`` and writes ``error.json``."""
    out = Path(out_dir)
    try:
        sc = scenario_from_record(scenario, scenario.get("_source", "<batch>")).with_seed(seed)
        res = run_scenario(sc)
        write_run(res, out, plots=plots)
        if (out / "error.json").exists():
            os.unlink(out / "error.json")
        return {"seed": seed, "status": res.summary["status"]}
    except Exception as exc:  # reported, the batch goes on
        out.mkdir(parents=True, exist_ok=True)
        msg = f"{type(exc).__name__}: {exc}"
        atomic_write_text(out / "error.json", json.dumps({"seed": seed, "message": msg}))
        return {"seed": seed, "status": "failed", "message": msg}


@dataclass
class BatchResult:
    batch_dir: Path
    done: list[int]
    failed: dict[int, str]
    skipped: list[int]

    @property
    def ok(self) -> bool:
        return not self.failed


def run_batch(
    sc: Scenario,
    seeds: Iterable[int],
    batch_dir: str | Path,
    workers: int | None = None,
    scheduler=None,
    plots: bool = True,
    on_done: Callable[[dict], None] | None = None,
) -> BatchResult:
    """Run ``sc`` for every seed not finished yet in ``batch_dir`` (module docstring).
    ``on_done(record)`` is called in this process after each run (progress bars)."""
    batch = Path(batch_dir)
    batch.mkdir(parents=True, exist_ok=True)
    seeds = [int(s) for s in seeds]
    if len(set(seeds)) != len(seeds):
        raise ValueError("run_batch: seeds must be distinct")
    spec = {**sc.to_dict(), "_source": sc.source}
    old = _read_batch(batch)
    if old and old["scenario"]["name"] != sc.name:
        raise ValueError(f"{batch} holds a batch of scenario {old['scenario']['name']!r}, not {sc.name!r}")
    skipped = [s for s in seeds if (run_dir(batch, s) / "summary.json").is_file()]
    todo = [s for s in seeds if s not in skipped]
    seeds_all = sorted(set(seeds) | set(old.get("seeds", []) if old else []))
    state: dict[str, Any] = {"scenario": spec, "seeds": seeds_all, "runs": {}}
    for s in state["seeds"]:
        state["runs"][str(s)] = _status(batch, s)
    _write_batch(batch, state)
    done: list[int] = []
    failed: dict[int, str] = {}

    def record(r: dict) -> None:
        state["runs"][str(r["seed"])] = {"status": r["status"], **({"message": r["message"]} if "message" in r else {})}
        _write_batch(batch, state)
        (failed.__setitem__(r["seed"], r["message"]) if r["status"] == "failed" else done.append(r["seed"]))
        if on_done:
            on_done(r)

    args = [(spec, s, str(run_dir(batch, s)), plots) for s in todo]
    if not args:
        return BatchResult(batch, done, failed, skipped)
    if scheduler is not None:
        _run_dask(scheduler, args, record)
    elif workers == 0:
        for a in args:
            record(one_run(*a))
    else:
        with ProcessPoolExecutor(max_workers=workers or os.cpu_count(), mp_context=SPAWN) as pool:
            futs = [pool.submit(one_run, *a) for a in args]
            try:
                for f in as_completed(futs):
                    record(f.result())
            except BaseException:
                for f in futs:
                    f.cancel()
                raise
    return BatchResult(batch, done, failed, skipped)


def _run_dask(scheduler, args: list, record: Callable[[dict], None]) -> None:
    from distributed import Client
    from distributed import as_completed as d_completed

    own = isinstance(scheduler, str)
    client = Client(scheduler) if own else (scheduler if isinstance(scheduler, Client) else Client(scheduler))
    try:
        futs = [client.submit(one_run, *a, key=f"ins-sim-{Path(a[2]).name}-{os.getpid()}", pure=False) for a in args]
        for f in d_completed(futs):
            record(f.result())
    finally:
        if own or not isinstance(scheduler, Client):
            client.close()


def _status(batch: Path, seed: int) -> dict:
    d = run_dir(batch, seed)
    if (d / "summary.json").is_file():
        return {"status": json.loads((d / "summary.json").read_text())["status"]}
    if (d / "error.json").is_file():
        return {"status": "failed", "message": json.loads((d / "error.json").read_text())["message"]}
    return {"status": "pending"}


def _read_batch(batch: Path) -> dict | None:
    p = batch / "batch.json"
    return json.loads(p.read_text()) if p.is_file() else None


def _write_batch(batch: Path, state: dict) -> None:
    atomic_write_text(batch / "batch.json", dumps(state))


def load_summaries(batch_dir: str | Path) -> dict[int, dict]:
    """``seed -> summary`` of the finished runs of a batch."""
    out = {}
    for p in sorted(Path(batch_dir).glob("seed-*/summary.json")):
        s = json.loads(p.read_text())
        out[int(s["seed"])] = s
    return out


def aggregate(batch_dir: str | Path) -> dict:
    """Statistics over the finished runs: per estimator the mean/std/median of the K relative
    error and K error/σ of every coefficient, NEES_K, and per free-inertial variant the
    final/RMS error medians."""
    runs = load_summaries(batch_dir)
    out: dict = {"n_runs": len(runs), "seeds": sorted(runs)}
    if not runs:
        return out
    ests: dict = {}
    for s in runs.values():
        for name, e in s["metrics"]["estimators"].items():
            if e["status"] == "ok" and e["K_hat"]:
                d = ests.setdefault(name, {"rel": [], "z": [], "nees_K": []})
                d["rel"].append(np.asarray(e["K_relative_error"], dtype=float))
                d["z"].append(np.asarray(e["K_error_over_sigma"], dtype=float))
                d["nees_K"].append(e["nees_K"])
    for name, d in ests.items():
        rel, z = np.array(d["rel"]), np.array(d["z"])
        out[name] = {
            "K_relative_error_median": np.median(rel, axis=0).tolist(),
            "K_error_over_sigma_std": np.std(z, axis=0).tolist(),
            "fraction_within_2sigma": float(np.mean(np.abs(z) <= 2.0)),
            "nees_K_mean": float(np.mean(d["nees_K"])),
            "n": len(d["nees_K"]),
        }
    fi: dict = {}
    for s in runs.values():
        for v, e in s["metrics"]["free_inertial"]["errors"].items():
            d = fi.setdefault(v, {"position_m_final": [], "attitude_rad_final": [], "velocity_m_per_s_final": []})
            for q in d:
                d[q].append(e[q])
    out["free_inertial_median"] = {v: {q: float(np.median(x)) for q, x in d.items()} for v, d in fi.items()}
    return out
