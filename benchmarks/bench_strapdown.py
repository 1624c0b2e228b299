"""Strapdown throughput in samples/s: numba path (warm) over 1 h at 200 Hz, python path shorter.

Run: ``python benchmarks/bench_strapdown.py [--hours H] [--python-samples N]``.
Target: >= 2 M samples/s for the numba path on WGS-84 with two-sample coning.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ins_sim.core.earth import WGS84, FlatEarth
from ins_sim.core.nav_state import NavState
from ins_sim.core.rotations import euler_to_dcm
from ins_sim.strapdown.mechanization import CONING_SAMPLES, Strapdown

RATE_HZ = 200.0


def _increments(n: int, dt: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Manoeuvre-like increments: slowly wandering rates (~0.1 rad/s), forces around -g."""
    rng = np.random.default_rng(seed)
    w = 0.1 * np.sin(np.outer(np.arange(n) * dt, [0.011, 0.017, 0.023]) + rng.uniform(0, 6, 3))
    f = np.array([0.3, -0.2, -9.8]) + 0.5 * rng.normal(size=(n, 3))
    return w * dt, f * dt


def _throughput(backend: str, earth, coning: str, dtheta, dv, dt: float, repeats: int) -> float:
    s0 = NavState(
        0.0,
        np.array([0.7, 0.2, 300.0]) if earth is WGS84 else np.zeros(3),
        np.array([100.0, 10.0, 0.0]),
        euler_to_dcm(np.array([0.0, 0.0, 0.3])),
    )
    best = np.inf
    for _ in range(repeats):
        sd = Strapdown(s0, dt, earth, coning, backend)
        t0 = time.perf_counter()
        sd.run(dtheta, dv)
        best = min(best, time.perf_counter() - t0)
    return len(dtheta) / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--python-samples", type=int, default=6000)
    args = ap.parse_args()
    dt = 1.0 / RATE_HZ
    n = round(args.hours * 3600 * RATE_HZ)
    n -= n % 6
    dtheta, dv = _increments(n, dt)
    n_py = args.python_samples - args.python_samples % 6
    print(f"strapdown throughput, {RATE_HZ:.0f} Hz, numba: {n} samples ({args.hours:g} h), python: {n_py} samples")
    print(f"{'earth':6s} {'coning':13s} {'numba [M/s]':>12s} {'python [k/s]':>13s} {'ratio':>7s}")
    for earth in (WGS84, FlatEarth()):
        for coning in CONING_SAMPLES:
            _throughput("numba", earth, coning, dtheta[:600], dv[:600], dt, 1)  # compile / load cache
            nb = _throughput("numba", earth, coning, dtheta, dv, dt, 3)
            py = _throughput("python", earth, coning, dtheta[:n_py], dv[:n_py], dt, 1)
            print(f"{earth.kind:6s} {coning:13s} {nb / 1e6:12.2f} {py / 1e3:13.1f} {nb / py:7.0f}")


if __name__ == "__main__":
    main()
