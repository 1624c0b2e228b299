"""A run's output folder and the one JSON serializer of every writer.

A run's folder: ``timeseries.npz``, the plots and ``summary.json`` (written last, so its
presence marks a finished run), every file atomic (:mod:`ins_sim.core.atomic`: a hidden
temporary file ``.<name>.<8 random characters>.tmp`` replaced into place; the permissions
honour the umask).

:func:`dumps` is strict JSON (RFC 8259): NaN and infinities, which JSON cannot represent, are
written ``null`` (a number that is undefined: an error over a zero truth, a mean of nothing);
numpy scalars and arrays become numbers and lists. Readers take ``null`` for such a number
(:func:`number`). :func:`sweep_stale_temp` removes the temporary files an interrupted writer
left behind (a killed process cannot run its cleanup), at the start of the next run.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from ins_sim.core.atomic import atomic_open, atomic_write_text

from .plots import run_plots
from .runner import RunResult

#: The temporary names of :func:`ins_sim.core.atomic.atomic_open`: ``tempfile.mkstemp`` with
#: prefix ``.<name>.`` and suffix ``.tmp`` (8 characters of ``[a-z0-9_]`` between them).
TEMP_PATTERN = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp$")


def _strict(o: Any) -> Any:
    """``o`` with every non-finite float ``None`` and numpy values as Python ones."""
    if isinstance(o, float | np.floating):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _strict(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_strict(v) for v in o]
    if isinstance(o, np.ndarray):
        return _strict(o.tolist())
    if isinstance(o, np.generic):
        return o.item()
    return o


def dumps(obj: Any) -> str:
    """Strict, indented, key-sorted JSON of ``obj`` (module docstring: NaN and inf as ``null``)."""
    return json.dumps(_strict(obj), indent=2, sort_keys=True, allow_nan=False)


def number(x: Any) -> float:
    """A JSON number as read back: ``null`` (an undefined number) is NaN."""
    return math.nan if x is None else float(x)


def sweep_stale_temp(folder: str | Path, before: float) -> list[Path]:
    """Remove the atomic writer's temporary files (:data:`TEMP_PATTERN`) in ``folder`` and its
    subfolders one level down whose modification time is before ``before`` (a ``time.time()``
    value: the start of this run, so that a write in progress of another run is left alone);
    returns the files removed."""
    root = Path(folder)
    if not root.is_dir():
        return []
    removed = []
    for d in [root, *(p for p in root.iterdir() if p.is_dir())]:
        for p in d.iterdir():
            try:
                if TEMP_PATTERN.match(p.name) and p.is_file() and p.stat().st_mtime < before:
                    os.unlink(p)
                    removed.append(p)
            except FileNotFoundError:  # removed by another run meanwhile
                continue
    return removed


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
