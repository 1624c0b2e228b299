"""Monte Carlo over seeds: one run per seed, each stored as it comes back, resumable, local or on Dask.

Layout of a batch directory::

    batch.json                  # fingerprint, seeds, status of every run (from the seed folders)
    seed-000042/summary.json    # a finished run (written last by output.write_run)
    seed-000042/error.json      # a failed run: the message (retried on resume)

Who writes what. Every path is resolved in this process, the client. A worker (``workers=0``:
this process; a local ``ProcessPoolExecutor`` of ``workers`` spawned processes, default the CPU
count; or a Dask distributed cluster when ``scheduler`` is an address ``tcp://host:8786`` or a
``distributed.Client``) receives the scenario's record (:meth:`Scenario.to_dict`) and a seed and
returns the run's summary and arrays; it writes nothing, so a worker's machine and folder do not
matter. The client writes each seed folder (:func:`~ins_sim.app.output.write_run`, atomic) as
the results come back, then ``batch.json`` from what is on disk. A run is a pure function of
(scenario, seed): the same seed gives bit-identical metrics whichever executor ran it.

Fingerprint. ``batch.json`` stores what the results depend on: the scenario's record, the
options (``quick``, ``plots``) and the ins-sim version. A rerun into the same folder resumes
(skips the seeds whose ``summary.json`` exists) only with the same fingerprint; any difference
raises :class:`BatchError` naming the folder and each field that differs (results of two
batches are never mixed).

Interruption. On SIGINT, or SIGTERM (which the command line turns into ``KeyboardInterrupt``),
the local pool's processes are terminated (the runs in progress are lost: nothing of theirs is
on disk) and the Dask futures cancelled; the finished seeds are on disk and ``batch.json`` is
rewritten from them, so a rerun resumes. The pool's workers ignore SIGINT (a terminal sends it
to the whole process group; the client decides). Temporary files left by a killed client are
swept at the next run (:func:`~ins_sim.app.output.sweep_stale_temp`).

Scheduler. An address is probed before the client connects: a TCP connection and a Dask
``identity`` exchange, each bounded by ``connect_timeout_s``; a closed port, a server that is
not Dask (an HTTP server answers garbage to the Dask handshake, or nothing) or a Dask worker
raise :class:`SchedulerError` within that time.
"""

from __future__ import annotations

import asyncio
import importlib.metadata
import json
import multiprocessing
import os
import signal
import socket
import time
import uuid
import warnings
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ins_sim.core.atomic import atomic_write_text

from .output import dumps, number, sweep_stale_temp, write_run
from .runner import RunResult, run_scenario
from .scenario import Scenario, scenario_from_record

#: Worker processes are spawned, not forked: forking a process whose OpenMP/TBB runtime
#: (numba, gtsam) is already running is unsafe and aborts ("fork() called from a process
#: already using GNU OpenMP").
SPAWN = multiprocessing.get_context("spawn")
#: Default bound on reaching a Dask scheduler (TCP connection, then the Dask handshake), s.
DEFAULT_CONNECT_TIMEOUT_S = 10.0


class BatchError(ValueError):
    """A batch folder cannot take this batch: it holds another one (fingerprint) or is not a
    batch folder (the command line exits with code 2)."""


class SchedulerError(ValueError):
    """The Dask scheduler address is not reachable or not a Dask scheduler within the connect
    timeout (the command line exits with code 2)."""


def run_dir(batch_dir: Path, seed: int) -> Path:
    return Path(batch_dir) / f"seed-{seed:06d}"


def one_run(scenario: dict, seed: int) -> dict:
    """Worker: run ``scenario`` (its ``to_dict``) with ``seed``; writes nothing. Returns
    ``{"seed", "status", "summary", "arrays"}``, or for a failing run (never raises)
    ``{"seed", "status": "failed", "message"}``."""
    try:
        sc = scenario_from_record(scenario, scenario.get("_source", "<batch>")).with_seed(seed)
        res = run_scenario(sc)
        return {"seed": seed, "status": res.summary["status"], "summary": res.summary, "arrays": res.arrays}
    except Exception as exc:  # reported, the batch goes on
        return {"seed": seed, "status": "failed", "message": f"{type(exc).__name__}: {exc}"}


def store_run(rec: dict, out_dir: str | Path, plots: bool = True) -> dict:
    """Client: write a worker's result (:func:`one_run`) into ``out_dir``: the run
    (:func:`~ins_sim.app.output.write_run`, then a stale ``error.json`` removed) or
    ``error.json``. Returns the record without its summary and arrays."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    brief = {k: rec[k] for k in ("seed", "status", "message") if k in rec}
    if rec["status"] == "failed":
        atomic_write_text(out / "error.json", dumps({"seed": rec["seed"], "message": rec["message"]}))
        return brief
    write_run(RunResult(rec["summary"], rec["arrays"]), out, plots=plots)
    if (out / "error.json").exists():
        os.unlink(out / "error.json")
    return brief


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def local_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` spawned processes that ignore SIGINT (module docstring); end it
    with ``shutdown`` or, on an interruption, :func:`stop_pool`."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=SPAWN, initializer=_ignore_sigint)


def stop_pool(pool: ProcessPoolExecutor) -> None:
    """Terminate the pool's processes now (their tasks in progress are lost) and shut it down."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # no public terminate before Python 3.14
    for p in procs:
        p.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.join(timeout=5.0)
        if p.is_alive():
            p.kill()


@dataclass
class BatchResult:
    batch_dir: Path
    done: list[int]
    failed: dict[int, str]
    skipped: list[int]

    @property
    def ok(self) -> bool:
        return not self.failed


def ins_sim_version() -> str:
    try:
        return importlib.metadata.version("ins-sim")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def fingerprint(sc: Scenario, options: Mapping[str, Any]) -> dict:
    """What a batch's results depend on (module docstring), as strict JSON reads it back."""
    return json.loads(dumps({"scenario": sc.to_dict(), "options": dict(options), "ins_sim_version": ins_sim_version()}))


def _differences(old: Any, new: Any, path: str = "") -> list[str]:
    """Dotted paths where two JSON values differ, with both values."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for k in sorted(set(old) | set(new)):
            p = f"{path}.{k}" if path else str(k)
            if k not in old or k not in new:
                out.append(f"{p}: {old.get(k, '(absent)')!r} in the batch, {new.get(k, '(absent)')!r} now")
            else:
                out += _differences(old[k], new[k], p)
        return out
    return [] if old == new else [f"{path}: {old!r} in the batch, {new!r} now"]


def _check_fingerprint(batch: Path, old: dict | None, new: dict) -> None:
    if old is None:
        if any(batch.glob("seed-*")):
            raise BatchError(f"{batch}: holds seed folders but no batch.json (not a batch of ins-sim montecarlo)")
        return
    stored = old.get("fingerprint")
    if stored is None:
        raise BatchError(f"{batch}: batch.json has no fingerprint (not written by this ins-sim): use another folder")
    diffs = _differences(stored, new)
    if diffs:
        more = f"; and {len(diffs) - 8} more" if len(diffs) > 8 else ""
        raise BatchError(
            f"{batch} holds another batch, so its results would be mixed with this one's: "
            + "; ".join(diffs[:8])
            + more
            + ". Rerun with the batch's own scenario and options to resume it, or use another --out folder"
        )


def run_batch(
    sc: Scenario,
    seeds: Iterable[int],
    batch_dir: str | Path,
    workers: int | None = None,
    scheduler=None,
    plots: bool = True,
    on_done: Callable[[dict], None] | None = None,
    options: Mapping[str, Any] | None = None,
    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
) -> BatchResult:
    """Run ``sc`` for every seed not finished yet in ``batch_dir`` (module docstring).
    ``options`` (e.g. ``{"quick": True}``) join ``plots`` in the fingerprint; ``on_done(record)``
    is called in this process after each run is stored (progress bars)."""
    started = time.time()
    batch = Path(batch_dir).resolve()
    if batch.exists() and not batch.is_dir():
        raise BatchError(f"{batch}: exists and is not a folder")
    seeds = [int(s) for s in seeds]
    if len(set(seeds)) != len(seeds):
        raise ValueError("run_batch: seeds must be distinct")
    fp = fingerprint(sc, {"plots": plots, **(options or {})})
    old = _read_batch(batch)
    _check_fingerprint(batch, old, fp)
    batch.mkdir(parents=True, exist_ok=True)
    sweep_stale_temp(batch, started)
    spec = {**sc.to_dict(), "_source": sc.source}
    all_seeds = sorted(set(seeds) | set(old.get("seeds", []) if old else []))
    runs = {str(s): _status(batch, s) for s in all_seeds}
    state: dict[str, Any] = {"fingerprint": fp, "seeds": all_seeds, "runs": runs}
    _write_batch(batch, state)
    skipped = [s for s in seeds if state["runs"][str(s)]["status"] not in ("failed", "pending")]
    todo = [s for s in seeds if s not in skipped]
    done: list[int] = []
    failed: dict[int, str] = {}

    def record(rec: dict) -> None:
        seed = rec["seed"]
        brief = store_run(rec, run_dir(batch, seed), plots)
        state["runs"][str(seed)] = _status(batch, seed)
        _write_batch(batch, state)
        (failed.__setitem__(seed, brief["message"]) if brief["status"] == "failed" else done.append(seed))
        if on_done:
            on_done(brief)

    try:
        if todo and scheduler is not None:
            _run_dask(scheduler, spec, todo, record, connect_timeout_s)
        elif todo and workers == 0:
            for s in todo:
                record(one_run(spec, s))
        elif todo:
            _run_pool(workers or os.cpu_count() or 1, spec, todo, record)
    finally:  # interrupted or not: batch.json says what is on disk
        state["runs"] = {str(s): _status(batch, s) for s in all_seeds}
        _write_batch(batch, state)
    return BatchResult(batch, done, failed, skipped)


def in_pool(workers: int, calls: list[tuple], on_done: Callable[[int, Future], None]) -> None:
    """``fn(*args)`` for each ``(fn, *args)`` of ``calls`` in a :func:`local_pool`;
    ``on_done(index, future)`` in this process as each completes. Interrupted (an exception,
    ``KeyboardInterrupt``): the pool is stopped (:func:`stop_pool`) and the exception goes on."""
    pool = local_pool(workers)
    try:
        futs: dict[Future, int] = {pool.submit(c[0], *c[1:]): i for i, c in enumerate(calls)}
        for f in as_completed(futs):
            on_done(futs[f], f)
    except BaseException:
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def _run_pool(workers: int, spec: dict, seeds: list[int], record: Callable[[dict], None]) -> None:
    in_pool(workers, [(one_run, spec, s) for s in seeds], lambda i, f: record(_result(f, seeds[i])))


def _result(f: Any, seed: int) -> dict:
    """A future's record; a task that died with its worker is a failed run."""
    try:
        return f.result()
    except Exception as exc:
        return {"seed": seed, "status": "failed", "message": f"worker lost: {type(exc).__name__}: {exc}"}


def probe_scheduler(address: str, timeout_s: float) -> dict:
    """The ``identity`` of the Dask scheduler at ``address`` (module docstring), or
    :class:`SchedulerError` within about ``timeout_s`` (twice at most: connection, handshake)."""
    from distributed.comm import connect, parse_address
    from distributed.comm.addressing import parse_host_port

    where = f"scheduler address (--scheduler) {address}"
    scheme, loc = parse_address(address)
    if scheme == "tcp":
        try:
            host, port = parse_host_port(loc)
            socket.create_connection((host, port), timeout=timeout_s).close()
        except (OSError, ValueError) as exc:
            raise SchedulerError(
                f"{where} is not reachable within {timeout_s:g} s ({type(exc).__name__}: {exc}); "
                "start one with 'dask scheduler' or check the address"
            ) from None

    async def identity() -> Any:
        comm = await connect(address, timeout=timeout_s)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    async def bounded() -> Any:
        return await asyncio.wait_for(identity(), timeout_s)

    try:
        ident = asyncio.run(bounded())
    except Exception as exc:  # MemoryError too: a non-Dask answer read as a frame length
        raise SchedulerError(
            f"{where} did not answer as a Dask scheduler within {timeout_s:g} s "
            f"({type(exc).__name__}{': ' + str(exc) if str(exc) else ''}): is it another server?"
        ) from None
    if not isinstance(ident, dict) or ident.get("type") != "Scheduler":
        kind = ident.get("type") if isinstance(ident, dict) else type(ident).__name__
        raise SchedulerError(f"{where} is a Dask {kind}, not a scheduler")
    return ident


def _run_dask(
    scheduler, spec: dict, seeds: list[int], record: Callable[[dict], None], connect_timeout_s: float
) -> None:
    from distributed import Client
    from distributed import as_completed as d_completed

    if isinstance(scheduler, Client):
        client, own = scheduler, False
    else:
        if isinstance(scheduler, str):
            probe_scheduler(scheduler, connect_timeout_s)
        try:
            client, own = Client(scheduler, timeout=connect_timeout_s), True
        except Exception as exc:
            raise SchedulerError(f"scheduler address (--scheduler) {scheduler}: {type(exc).__name__}: {exc}") from None
    tag = uuid.uuid4().hex[:8]
    futs = []
    try:
        futs = [client.submit(one_run, spec, s, key=f"ins-sim-seed-{s:06d}-{tag}", pure=False) for s in seeds]
        by_key = {f.key: s for f, s in zip(futs, seeds, strict=True)}
        for f in d_completed(futs):
            record(_result(f, by_key[f.key]))
            f.release()
    except BaseException:
        client.cancel(futs)
        raise
    finally:
        if own:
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
    if not p.is_file():
        return None
    try:
        out = json.loads(p.read_text())
    except ValueError as exc:
        raise BatchError(f"{p}: not JSON ({exc})") from None
    if not isinstance(out, dict):
        raise BatchError(f"{p}: not a batch file (a JSON {type(out).__name__})")
    return out


def _write_batch(batch: Path, state: dict) -> None:
    atomic_write_text(batch / "batch.json", dumps(state))


def load_summaries(batch_dir: str | Path) -> dict[int, dict]:
    """``seed -> summary`` of the finished runs of a batch."""
    out = {}
    for p in sorted(Path(batch_dir).glob("seed-*/summary.json")):
        s = json.loads(p.read_text())
        out[int(s["seed"])] = s
    return out


def _numbers(x: Any) -> np.ndarray:
    """A JSON number or nested list as floats (``null``, an undefined number, as NaN)."""
    if isinstance(x, list):
        return np.array([_numbers(v) for v in x], dtype=float)
    return np.array(number(x))


def _nan_stat(fn: Callable, x: np.ndarray) -> np.ndarray:
    """``fn(x, axis=0)`` over the defined values (NaN where none is: ``null`` in JSON)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return fn(x, axis=0)


def aggregate(batch_dir: str | Path) -> dict:
    """Statistics over the finished runs: per estimator the median K relative error and the std
    of K error/σ of every coefficient, the fraction of |K error/σ| within 2, the mean NEES_K, and
    per free-inertial variant the median final errors. A value undefined in a run (``null``) is
    left out of its statistic; one undefined in every run is ``null``."""
    runs = load_summaries(batch_dir)
    out: dict = {"n_runs": len(runs), "seeds": sorted(runs)}
    if not runs:
        return out
    ests: dict = {}
    for s in runs.values():
        for name, e in s["metrics"]["estimators"].items():
            if e["status"] == "ok" and e["K_hat"]:
                d = ests.setdefault(name, {"rel": [], "z": [], "nees_K": []})
                d["rel"].append(_numbers(e["K_relative_error"]))
                d["z"].append(_numbers(e["K_error_over_sigma"]))
                d["nees_K"].append(number(e["nees_K"]))
    for name, d in ests.items():
        rel, z = np.array(d["rel"]), np.array(d["z"])
        zf = np.abs(z[np.isfinite(z)])
        out[name] = {
            "K_relative_error_median": _nan_stat(np.nanmedian, rel).tolist(),
            "K_error_over_sigma_std": _nan_stat(np.nanstd, z).tolist(),
            "fraction_within_2sigma": float(np.mean(zf <= 2.0)) if zf.size else float("nan"),
            "nees_K_mean": float(_nan_stat(np.nanmean, np.array(d["nees_K"]))),
            "n": len(d["nees_K"]),
        }
    fi: dict = {}
    for s in runs.values():
        for v, e in s["metrics"]["free_inertial"]["errors"].items():
            d = fi.setdefault(v, {"position_m_final": [], "attitude_rad_final": [], "velocity_m_per_s_final": []})
            for q in d:
                d[q].append(number(e[q]))
    out["free_inertial_median"] = {
        v: {q: float(_nan_stat(np.nanmedian, np.array(x))) for q, x in d.items()} for v, d in fi.items()
    }
    return out
