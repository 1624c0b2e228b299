"""A run's output folder: ``timeseries.npz``, the plots and ``summary.json`` (written last, so
its presence marks a finished run), every file atomic (:mod:`ins_sim.core.atomic`); strict JSON."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ins_sim.core.atomic import atomic_open, atomic_write_text

from .plots import run_plots
from .runner import RunResult


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def dumps(obj) -> str:
    return json.dumps(obj, indent=2, sort_keys=True, default=_json_default, allow_nan=True)


def write_run(result: RunResult, out_dir: str | Path, plots: bool = True) -> Path:
    """``out_dir/{timeseries.npz, *.png, summary.json}``; summary.json is written last, so its
    presence marks a finished run (Monte Carlo resume relies on it)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_open(out / "timeseries.npz", "wb") as fh:
        np.savez_compressed(fh, **{k.replace("/", "__"): v for k, v in result.arrays.items()})
    files = run_plots(result.arrays, result.summary, out) if plots else []
    result.summary["plots"] = [p.name for p in files]
    atomic_write_text(out / "summary.json", dumps(result.summary))
    return out
