"""Trajectory + exact increment generation throughput in samples/s (target: >= 1 M/s).

Run: ``python benchmarks/bench_trajectory.py [--hours H] [--chunk-s S] [--reference-s R]
[--motion NAME] [--rate-hz F]``.

Scenarios, at ``--rate-hz`` (default 200 Hz), streamed chunk by chunk with :meth:`Trajectory.iter_motion`
(bounded memory):

- ``benign-1h``: the segments of the ``benign-manoeuvres`` catalogue motion repeated to last
  ``--hours`` (accelerations, coordinated turns, climbs and descents on WGS-84);
- ``sculling-lever-arm``: the catalogue vibration scenario over its whole length;
- or, with ``--motion NAME``, that catalogue motion alone over its whole length (capped at
  ``--hours``).

Each line prints the compiled path (numba, warm) with 1 and with all numba threads (the
kernels are ``parallel=True``), the numpy-jet reference path
(``Trajectory._truth_reference`` on the grid and Gauss-Legendre nodes, timed over
the first ``--reference-s`` seconds) and the ratio best-fast / reference. Other processes on
the machine distort the multi-thread figure most; the load average is printed.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

import numba
import numpy as np

from trajectories import Trajectory, catalogue_path

RATE_HZ = 200.0  #: default sample rate, Hz


def benign_spec(hours: float) -> str:
    """``benign-manoeuvres`` with its segment list repeated to cover at least ``hours``."""
    text = Path(catalogue_path("benign-manoeuvres")).read_text()
    head, segs = text.split("[[segment]]", 1)
    one = Trajectory.from_toml(text).duration_s
    reps = max(1, math.ceil(hours * 3600.0 / one))
    head = head.replace('name = "benign-manoeuvres"', 'name = "benign-manoeuvres-repeated"')
    return head + ("[[segment]]" + segs.rstrip() + "\n\n") * reps


def fast_rate(traj: Trajectory, t_end: float, chunk_s: float, rate_hz: float) -> float:
    t0 = time.perf_counter()
    n = sum(c.n_intervals for c in traj.iter_motion(rate_hz, chunk_s=chunk_s, t_end=t_end))
    return n / (time.perf_counter() - t0)


def reference_rate(traj: Trajectory, t_end: float, chunk_s: float, rate_hz: float) -> float:
    """The reference chunk: numpy jets on the grid (omega to 3rd order) + GL nodes."""
    dt, per = 1.0 / rate_hz, round(chunk_s * rate_hz)
    n_total = math.floor(t_end * rate_hz + 1e-9)
    t0 = time.perf_counter()
    k = 0
    while k < n_total:
        n = min(per, n_total - k)
        t = (k + np.arange(n + 1)) * dt
        traj._truth_reference(t, 3)
        traj._increments_gauss(t, traj._w_h(t), reference=True)
        k += n
    return n_total / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--chunk-s", type=float, default=10.0)
    ap.add_argument("--reference-s", type=float, default=60.0)
    ap.add_argument("--motion", default=None, help="a catalogue motion name (ins-sim trajectories)")
    ap.add_argument("--rate-hz", type=float, default=RATE_HZ, help="sample (navigation) rate, Hz")
    args = ap.parse_args()
    if args.motion is not None:
        scenarios = [(args.motion, Trajectory.from_catalogue(args.motion), args.hours * 3600.0)]
    else:
        scenarios = [
            ("benign-1h", Trajectory.from_toml(benign_spec(args.hours)), args.hours * 3600.0),
            ("sculling-lever-arm", Trajectory.from_catalogue("sculling-lever-arm"), None),
        ]
    n_thr = numba.get_num_threads()
    print(
        f"trajectory + increment generation, {args.rate_hz:g} Hz, chunks of {args.chunk_s:g} s, "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cpus"
    )
    print(
        f"{'scenario':20s} {'span [s]':>9s} {'1 thread [k/s]':>15s} {f'{n_thr} threads [k/s]':>16s} "
        f"{'reference [k/s]':>16s} {'ratio':>7s}"
    )
    for name, traj, span in scenarios:
        span = traj.duration_s if span is None else min(span, traj.duration_s)
        fast_rate(traj, min(span, 1.0), args.chunk_s, args.rate_hz)  # compile / load the numba cache
        rates = []
        for threads in (1, n_thr):
            numba.set_num_threads(threads)
            rates.append(fast_rate(traj, span, args.chunk_s, args.rate_hz))
        ref = reference_rate(traj, min(span, args.reference_s), args.chunk_s, args.rate_hz)
        print(
            f"{name:20s} {span:9.0f} {rates[0] / 1e3:15.0f} {rates[1] / 1e3:16.0f} {ref / 1e3:16.1f} "
            f"{max(rates) / ref:7.1f}"
        )


if __name__ == "__main__":
    main()
