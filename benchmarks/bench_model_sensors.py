"""Model-mode triad throughput (navigation-rate samples per second, trajectory excluded).

Builds closed-form vibration chunks at 200 Hz once, then times ``SensorTriad.process`` over
them (streaming, state carried). One "sample" is one navigation interval of the whole triad
(3 gyros + 3 accelerometers). Target: >= 5 M samples/s.

With the navigation-grade preset each sample draws 9 normals (3 ARW, 3 VRW, 3 Gauss-Markov),
about 15 ns each with numpy's PCG64 ziggurat: that alone bounds one thread at ~7 M/s; the six
sensors run on ``threads`` threads (noise draws and JIT kernels release the GIL).

    python benchmarks/bench_model_sensors.py [--samples N] [--chunk N] [--repeat N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ins_sim.core.motion import MotionChunk
from ins_sim.sensors.config import load_sensor_config
from ins_sim.sensors.triad import SensorTriad


def vibration_chunks(n_total: int, chunk: int, dt: float):
    amp = np.array([0.3, 0.2, 0.25])
    w = 2 * np.pi * np.array([7.0, 11.0, 13.0])
    out = []
    for start in range(0, n_total, chunk):
        n = min(chunk, n_total - start)
        t = (start + np.arange(n + 1)) * dt
        arg = w * t[:, None]
        z = np.zeros((n + 1, 3))
        out.append(
            MotionChunk(
                t=t,
                pos=z,
                v_n=z,
                C_nb=np.broadcast_to(np.eye(3), (n + 1, 3, 3)),
                omega_ib_b=amp * np.sin(arg),
                omega_dot_ib_b=amp * w * np.cos(arg),
                omega_ddot_ib_b=-amp * w**2 * np.sin(arg),
                omega_dddot_ib_b=-amp * w**3 * np.cos(arg),
                f_b=z + [0.0, 0.0, -9.8],
                dtheta_b=(amp / w) * (np.cos(arg[:-1]) - np.cos(arg[1:])),
                dv_b=np.tile([0.0, 0.0, -9.8 * dt], (n, 1)),
            )
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2_000_000)
    ap.add_argument("--chunk", type=int, default=200_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    chunks = vibration_chunks(args.samples, args.chunk, 1 / 200)
    print(f"model-mode triad, {args.samples} samples at 200 Hz in chunks of {args.chunk} (best of {args.repeat})")
    for threads in (2, 1):
        for kind in ("rigid", "flexible_corrected", "flexible_printed", "none"):
            cfg = load_sensor_config("navigation-grade", overrides={"gyro.dynamic_error_model": kind})
            SensorTriad(cfg, np.random.default_rng(0), threads=threads).process(chunks[0])  # JIT warm-up
            best = np.inf
            for r in range(args.repeat):
                tri = SensorTriad(cfg, np.random.default_rng(r), threads=threads)
                t0 = time.perf_counter()
                for c in chunks:
                    tri.process(c)
                best = min(best, time.perf_counter() - t0)
            rate = args.samples / best
            verdict = "ok" if rate >= 5e6 else "MISSED"
            print(
                f"  navigation-grade  threads={threads}  {kind:20s} {rate / 1e6:6.2f} M samples/s  ({best:.3f} s)"
                f"  target 5 M/s: {verdict}"
            )


if __name__ == "__main__":
    main()
