"""Application layer: navigate catalogue trajectories and tabulate the navigation errors.

This is the only place (with :mod:`ins_sim.cli`) that knows both ``trajectories`` and the
base of ``ins_sim``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

from tqdm import tqdm

from trajectories import Trajectory

from .earth import earth_from_name
from .navigation import navigate_chunks

#: ``(trajectory, IMU rate Hz, seconds navigated or None for all)`` of the quick benchmark.
QUICK = (("benign-manoeuvres", 200.0, None), ("sculling-lever-arm", 200.0, 20.0), ("coning", 200.0, 40.0))


@dataclass(frozen=True)
class NavRun:
    """One navigation run and its error summary."""

    trajectory: str
    rate_hz: float
    coning: str
    summary: dict
    wall_s: float


def run_ideal(name: str, rate_hz: float, t_end: float | None, coning: str = "two-sample",
              progress: bool = False) -> NavRun:
    """Error-free IMU on a catalogue trajectory → strapdown → errors against truth."""
    traj = Trajectory.from_catalogue(name)
    earth = earth_from_name(traj.spec.earth, traj.spec.gravity_m_per_s2)
    t_end = traj.duration_s if t_end is None else min(t_end, traj.duration_s)
    t0 = time.perf_counter()
    chunks = traj.iter_motion(rate_hz, chunk_s=10.0, t_end=t_end)
    if progress:
        chunks = tqdm(chunks, total=int(-(-t_end // 10.0)), desc=name, unit="chunk", leave=False)
    err = navigate_chunks(chunks, earth, coning)
    return NavRun(name, rate_hz, coning, err.summary(), time.perf_counter() - t0)


def format_table(runs: list[NavRun]) -> str:
    """A plain-text table of the runs' final and maximum errors."""
    head = f"{'trajectory':22s} {'rate Hz':>8s} {'coning':>12s} {'T s':>7s} {'pos max m':>11s} {'pos final m':>11s} " \
           f"{'vel max m/s':>11s} {'att max rad':>11s} {'wall s':>7s}"
    lines = [head, "-" * len(head)]
    for r in runs:
        s = r.summary
        lines.append(f"{r.trajectory:22s} {r.rate_hz:8.0f} {r.coning:>12s} {s['duration_s']:7.1f} "
                     f"{s['position_m_max']:11.3e} {s['position_m_final']:11.3e} {s['velocity_m_per_s_max']:11.3e} "
                     f"{s['attitude_rad_max']:11.3e} {r.wall_s:7.2f}")
    return "\n".join(lines)
