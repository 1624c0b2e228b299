"""Throughput of the physics-level RLG: three gyros (380/440/520 Hz) at 10 kHz, with stripping.

Feeds each gyro synthetic motion (a sum of sinusoids per axis with analytic rate, acceleration
and exact increments), streams it in chunks, strips the dither to 200 Hz and prints gyro-samples/s
and the extrapolated wall time for one hour of a triad (3 x 36 M = 108 M gyro-samples).
Gyros run in a thread pool (the numba kernels release the GIL), load-balanced by
:func:`ins_sim.sensors.stream_pool.run_streams`: each gyro's chunk is split into ``--pieces`` time
blocks (the split does not depend on ``--threads``, so the output is the same for any thread count).

    python benchmarks/bench_rlg_physics.py [--seconds 60] [--threads 2] [--lock-in 0.05]
        [--stripper fir] [--chunk 20000] [--pieces 2] [--bending]
"""

from __future__ import annotations

import argparse
import os
import resource
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ins_sim.sensors.rlg_physics import RlgPhysics, RlgPhysicsParams
from ins_sim.sensors.stream_pool import block_edges, run_streams
from ins_sim.sensors.stripping import make_stripper

HOUR_GYRO_SAMPLES = 3 * 3600 * 10_000


def synthetic_motion(i0: int, n: int, h: float, amps, freqs):
    """Rate, acceleration (n+1, 3) and exact increments (n, 3) of sum_j a_j sin(2 pi f_j t + j)."""
    t = (i0 + np.arange(n + 1)) * h
    om = np.zeros((n + 1, 3))
    od = np.zeros((n + 1, 3))
    dth = np.zeros((n, 3))
    for ax in range(3):
        for j, (a, f) in enumerate(zip(amps[ax], freqs[ax], strict=True)):
            w = 2 * np.pi * f
            arg = w * t + j
            om[:, ax] += a * np.sin(arg)
            od[:, ax] += a * w * np.cos(arg)
            c = np.cos(arg)
            dth[:, ax] += a / w * (c[:-1] - c[1:])
    return om, od, dth


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per gyro")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--chunk", type=int, default=20_000, help="counter intervals per chunk")
    ap.add_argument("--lock-in", type=float, default=0.0, help="lock-in rate deg/s (0: off)")
    ap.add_argument("--stripper", default="fir")
    ap.add_argument("--pieces", type=int, default=2, help="time blocks per gyro and chunk (load balance)")
    ap.add_argument("--bending", action="store_true")
    args = ap.parse_args()

    params = [
        RlgPhysicsParams(
            natural_frequency_hz=f,
            q_factor=150.0,
            dither_amplitude_arcsec=250.0,
            dither_noise_fraction=0.02,
            misalignment_o_rad=1e-4,
            misalignment_s_rad=-1e-4,
            bending_enabled=args.bending,
            scale_factor_error_ppm=2.0,
            bias_deg_per_h=0.003,
            arw_deg_per_sqrt_h=0.003,
            lock_in_deg_per_s=args.lock_in,
        )
        for f in (380.0, 440.0, 520.0)
    ]
    rng = np.random.default_rng(2026)
    gyros = [RlgPhysics(p, g) for p, g in zip(params, rng.spawn(3), strict=True)]
    strippers = [make_stripper(args.stripper, p) for p in params]
    h = params[0].dt_s
    amps = [[0.05, 0.02], [0.03, 0.01], [0.04, 0.015]]
    freqs = [[3.1, 27.0], [5.3, 41.0], [2.2, 63.0]]
    n_total = int(args.seconds / h)

    # warm-up (JIT compile / cache load) outside the timing
    om, od, dth = synthetic_motion(0, 100, h, amps, freqs)
    for p in params:
        w = RlgPhysics(p, np.random.default_rng(0))
        make_stripper(args.stripper, p).process(w.process(om, od, dth))

    def job(k, om, od, dth):
        def run(i0, i1):
            return strippers[k].process(gyros[k].process(om[i0 : i1 + 1], od[i0 : i1 + 1], dth[i0:i1]))

        return run

    t_motion = 0.0
    t_sensor = 0.0
    cpu_sensor = 0.0
    n_out = 0
    with ThreadPoolExecutor(max_workers=max(1, args.threads)) as pool:
        i = 0
        while i < n_total:
            n = min(args.chunk, n_total - i)
            t0 = time.perf_counter()
            om, od, dth = synthetic_motion(i, n, h, amps, freqs)
            t1 = time.perf_counter()
            c1 = time.process_time()
            edges = block_edges(n, args.pieces, strippers[0].decimation)
            outs = run_streams(pool, args.threads, [job(k, om, od, dth) for k in range(3)], edges)
            t2 = time.perf_counter()
            cpu_sensor += time.process_time() - c1
            t_motion += t1 - t0
            t_sensor += t2 - t1
            n_out += sum(len(q.dtheta_rad) for q in outs[0])
            i += n
    samples = 3 * n_total
    rate = samples / t_sensor
    print(
        f"physics RLG triad: lock-in {args.lock_in} deg/s, stripper {args.stripper}, bending {args.bending}, "
        f"threads {args.threads}, chunk {args.chunk}, pieces {args.pieces}"
    )
    print(f"  {samples:,} gyro-samples ({args.seconds:g} s x 3 gyros at 10 kHz), {n_out} outputs per gyro")
    print(
        f"  sensor + stripping: {t_sensor:.2f} s -> {rate / 1e6:.2f} M gyro-samples/s; "
        f"1 h triad (108 M) extrapolated: {HOUR_GYRO_SAMPLES / rate:.1f} s (target <= 20 s)"
    )
    print(
        f"  sensor CPU time (all threads): {cpu_sensor:.2f} s = {cpu_sensor / t_sensor:.2f} cores busy on average; "
        f"at {args.threads} fully used cores: {HOUR_GYRO_SAMPLES / samples * cpu_sensor / max(1, args.threads):.1f} s "
        f"per 1 h triad"
    )
    print(f"  synthetic motion (not part of the sensor): {t_motion:.2f} s")
    print(
        f"  peak RSS: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB; "
        f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} (wall figures need a quiet machine)"
    )


if __name__ == "__main__":
    main()
