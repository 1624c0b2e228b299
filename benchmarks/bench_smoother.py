"""Batch-smoother wall time vs record length: 200 Hz navigation-grade IMU, GNSS position and
velocity at 1 Hz, 1 s keyframes, on the field-isolator drive (40 min, with vibration on
isolators) extended by a final straight hold to the longest requested length. Prints the
wall time of ``BatchSmoother.run`` (record simulation excluded), IMU samples/s, seconds per
minute of record and that ratio against the shortest record (linearity).

    python benchmarks/bench_smoother.py [--minutes 10 20 40 60] [--gyro-errors scale_factor|full|none]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from compensation.config import SmootherConfig
from compensation.measurements import AidingSource, simulate
from compensation.priors import EstimatorPriors
from compensation.smoother import BatchSmoother
from ins_sim.core import earth as E
from ins_sim.core.imu_data import ImuData
from ins_sim.core.nav_state import NavState
from ins_sim.core.units import UG
from ins_sim.sensors.config import load_sensor_config
from ins_sim.sensors.triad import SensorTriad
from trajectories import Trajectory, catalogue_path


def record(traj: Trajectory, minutes: float, gyro_errors: str, seed: int = 0):
    cfg = load_sensor_config("navigation-grade", overrides={"triad.nav_rate_hz": 200.0})
    tri = SensorTriad(cfg, np.random.default_rng(seed))
    imu = ImuData.concatenate([tri.process(c) for c in traj.iter_motion(200.0, 60.0, 60.0 * minutes)])

    def truth(t):
        tr = traj.evaluate(np.asarray(t), 0)
        return tr.pos, tr.v_n, tr.C_nb, tr.omega[0]

    srcs = [AidingSource("gnss_position", 1.0, 0.5), AidingSource("gnss_velocity", 1.0, 0.02)]
    meas = simulate(srcs, truth, imu.t[-1], E.WGS84, np.random.default_rng(100 + seed))
    g, a = cfg.gyros[0], cfg.accels[0]
    priors = EstimatorPriors(
        arw_rad_per_sqrt_s=g.arw_rad_per_sqrt_s,
        vrw_m_per_s_per_sqrt_s=a.vrw_m_per_s_per_sqrt_h / 60.0,
        gyro_quantum_rad=g.scale_factor_rad_per_pulse,
        accel_quantum_m_per_s=a.quantum_m_per_s,
        accel_bias_rw_m_per_s2_per_sqrt_s=a.bias_instability_ug * UG * np.sqrt(2.0 / a.bias_correlation_time_s),
    )
    sc = SmootherConfig(priors=priors, keyframe_interval_s=1.0, gyro_errors=gyro_errors)
    return imu, meas, sc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, nargs="+", default=[10.0, 20.0, 40.0, 60.0])
    ap.add_argument("--gyro-errors", default="scale_factor", help="SmootherConfig.gyro_errors")
    args = ap.parse_args()
    text = catalogue_path("field-isolator").read_text()
    extra = max(args.minutes) * 60.0 - Trajectory.from_toml(text).duration_s
    if extra > 0:
        text += f'\n[[segment]]\nkind = "hold"\nduration_s = {extra + 1.0}\n'
    traj = Trajectory.from_toml(text)
    rows = []
    print(
        f"{'minutes':>8} {'wall s':>8} {'IMU samples/s':>14} {'s per min':>10} {'vs shortest':>11} "
        f"{'GN iters':>8} {'chi2/dof':>8}"
    )
    for minutes in args.minutes:
        imu, meas, sc = record(traj, minutes, args.gyro_errors)
        sm = BatchSmoother(sc, E.WGS84)
        init = NavState(imu.t[0], imu.pos[0], imu.v_n[0], imu.C_nb[0])
        t0 = time.perf_counter()
        res = sm.run(imu, meas, init)
        wall = time.perf_counter() - t0
        rows.append(wall / minutes)
        print(
            f"{minutes:8.0f} {wall:8.2f} {imu.n_intervals / wall:14.0f} {wall / minutes:10.3f} "
            f"{wall / minutes / rows[0]:11.2f} "
            f"{len(sm.cost_history) - 1:8d} {res.chi2 / res.dof:8.3f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
