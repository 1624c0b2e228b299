"""What the format modules share: the error type, number text that round-trips float64, the
text-table reader, and the grid of a record read from stamped samples."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ins_sim.core.imu_data import ImuData

#: ``%.17g`` prints every float64 so that it reads back bit-identically.
FLOAT = "%.17g"


class FormatError(ValueError):
    """A file of another program's format cannot be read: the message names the file, the line or
    field, the value and the rule (the command line exits with code 2)."""


def read_table(path: Path, min_columns: int, what: str, comment: str = "#") -> np.ndarray:
    """The numbers of a text table: one row a line, columns separated by spaces, tabs or commas
    (as KF-GINS's loader splits them); blank lines and lines starting with ``comment`` skipped;
    at least ``min_columns`` columns a row (the first ``min_columns`` kept), every value finite."""
    if not path.is_file():
        raise FormatError(f"{path}: {what} not found")
    rows = []
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise FormatError(f"{path}: {what} is not a text file") from None
    for i, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s.startswith(comment):
            continue
        cells = s.replace(",", " ").replace("\t", " ").split()
        if len(cells) < min_columns:
            raise FormatError(f"{path}:{i}: {len(cells)} columns, expected at least {min_columns} ({what})")
        try:
            row = [float(c) for c in cells[:min_columns]]
        except ValueError:
            raise FormatError(f"{path}:{i}: {s[:60]!r} is not {min_columns} numbers ({what})") from None
        bad = [c for c, v in zip(cells, row, strict=False) if not np.isfinite(v)]
        if bad:
            raise FormatError(f"{path}:{i}: value {bad[0]!r} is not finite ({what})")
        rows.append(row)
    if len(rows) < 2:
        raise FormatError(f"{path}: {len(rows)} data rows, a record needs at least 2 ({what})")
    return np.array(rows, dtype=float)


def grid_from_ends(path: Path, t_end: np.ndarray) -> np.ndarray:
    """The grid ``t_0 .. t_N`` of ``N`` samples stamped at the end of their interval:
    ``t_0 = t_1 - (t_2 - t_1)`` (no sample has it); the stamps must increase."""
    d = np.diff(t_end)
    if not np.all(d > 0):
        k = int(np.flatnonzero(~(d > 0))[0])
        raise FormatError(
            f"{path}: the times do not increase at sample {k + 1}: {float(t_end[k])!r} then {float(t_end[k + 1])!r} s"
        )
    return np.concatenate([[t_end[0] - d[0]], t_end])


def write_lines(fh, rows: np.ndarray, fmt: str = FLOAT, delimiter: str = " ") -> None:
    """Rows of numbers, each printed with ``fmt`` (round-trips float64 by default)."""
    np.savetxt(fh, rows, fmt=fmt, delimiter=delimiter)


def rates_of(imu: ImuData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(stamps ns, angular rate, specific force)`` of a record as a rate format stores it: each
    interval stamped at its end (integer ns) with its mean rates ``dtheta / dt``, ``dv / dt``."""
    return np.rint(imu.t[1:] * 1e9).astype(np.int64), imu.dtheta_b / imu.dt, imu.dv_b / imu.dt


def record_from_rates(path: Path, stamps_ns: np.ndarray, w: np.ndarray, a: np.ndarray, meta: dict[str, Any]) -> ImuData:
    """The record (without truth) of samples stamped at their interval's end with mean rates:
    ``dt = (stamp_N - stamp_1) / (N - 1)``, ``t_0 = t_1 - dt``, increments ``rate * dt``."""
    s = np.asarray(stamps_ns)
    if len(s) < 2:
        raise FormatError(f"{path}: {len(s)} samples, a record needs at least 2")
    d = np.diff(s)
    if not np.all(d > 0):
        k = int(np.flatnonzero(~(d > 0))[0])
        raise FormatError(
            f"{path}: the time stamps do not increase at sample {k + 2}: {s[k]:.0f} then {s[k + 1]:.0f} ns"
        )
    dt = float(s[-1] - s[0]) / (len(s) - 1) / 1e9
    t_end = s / 1e9
    t = np.concatenate([[t_end[0] - dt], t_end])
    try:
        return ImuData.from_increments(t, np.asarray(w) * dt, np.asarray(a) * dt, meta)
    except ValueError as exc:
        raise FormatError(f"{path}: {exc}") from None
