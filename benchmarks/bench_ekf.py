"""Throughput of the augmented EKF: IMU samples/s for a GNSS-aided record.

    python benchmarks/bench_ekf.py [--seconds 600] [--rate-hz 200] [--gnss-hz 1] [--steps 20 40 100]
                                   [--lever-arm-m X Y Z]

Simulates ``field-isolator`` with the navigation-grade preset in model mode (not timed), then
times the filter (rigid K: 27 states with scale factors, 33 with the full gyro matrix) for
each propagation step length. Prints samples/s, the ratio to the 100 k/s target and the ratio
of the filter's wall time to that of the free-inertial strapdown alone on the same record (the
in-run reference: the EKF's cost in units of the navigation it wraps, two-sample coning, numba,
warm; best of 3). With a
GNSS lever arm the updates also interpolate the compensated body rate and its Jacobian
(:mod:`compensation.body_rate`).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from compensation.config import EkfConfig
from compensation.ekf import AugmentedEkf
from compensation.measurements import AidingSource, simulate
from compensation.priors import EstimatorPriors
from ins_sim.core import earth as E
from ins_sim.core.imu_data import ImuData
from ins_sim.core.nav_state import NavState
from ins_sim.core.units import ARCSEC, DEG_PER_SQRT_H
from ins_sim.sensors.config import load_sensor_config
from ins_sim.sensors.triad import SensorTriad
from ins_sim.strapdown.mechanization import Strapdown
from trajectories import Trajectory


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--rate-hz", type=float, default=200.0)
    ap.add_argument("--gnss-hz", type=float, default=1.0)
    ap.add_argument("--steps", type=int, nargs="+", default=[20, 40, 100])
    ap.add_argument(
        "--lever-arm-m",
        type=float,
        nargs=3,
        default=[0.0, 0.0, 0.0],
        metavar=("X", "Y", "Z"),
        help="GNSS antenna lever arm in the body frame, m",
    )
    args = ap.parse_args()
    cfg = load_sensor_config("navigation-grade", overrides={"triad.nav_rate_hz": args.rate_hz})
    traj = Trajectory.from_catalogue("field-isolator")
    imu = ImuData.concatenate(
        [
            SensorTriad(cfg, np.random.default_rng(0)).process(c)
            for c in traj.iter_motion(args.rate_hz, chunk_s=20.0, t_end=args.seconds)
        ]
    )

    def truth(t):
        tr = traj.evaluate(np.asarray(t), 0)
        return tr.pos, tr.v_n, tr.C_nb, tr.omega[0]

    arm = tuple(args.lever_arm_m)
    sources = [
        AidingSource("gnss_position", args.gnss_hz, 0.5, offset_s=0.37 / args.gnss_hz, lever_arm_b=arm),
        AidingSource("gnss_velocity", args.gnss_hz, 0.02, offset_s=0.37 / args.gnss_hz, lever_arm_b=arm),
    ]
    ms = simulate(sources, truth, args.seconds, E.WGS84, np.random.default_rng(1))
    g = cfg.gyros[0]
    priors = EstimatorPriors(
        sigma_attitude0_rad=1e-3,
        sigma_velocity0_m_per_s=0.1,
        sigma_position0_m=1.0,
        arw_rad_per_sqrt_s=g.arw_deg_per_sqrt_h * DEG_PER_SQRT_H,
        gyro_quantum_rad=g.scale_factor_arcsec_per_pulse * ARCSEC,
    )
    init = NavState(0.0, imu.pos[0], imu.v_n[0], imu.C_nb[0])
    Strapdown(init, imu.dt, E.WGS84, "two-sample").run(imu.dtheta_b[:2], imu.dv_b[:2])  # compiled
    ref_walls = []
    for _ in range(3):
        t0 = time.perf_counter()
        Strapdown(init, imu.dt, E.WGS84, "two-sample").run(imu.dtheta_b, imu.dv_b)
        ref_walls.append(time.perf_counter() - t0)
    ref = min(ref_walls)
    print(
        f"record: {imu.n_intervals} IMU samples at {args.rate_hz:g} Hz, {len(ms)} GNSS measurements, "
        f"lever arm {arm} m; "
        f"reference (strapdown alone): {ref:.3f} s, {imu.n_intervals / ref / 1e6:.2f} M samples/s"
    )
    for gyro_errors in ("scale_factor", "full"):
        for steps in args.steps:
            ekf = AugmentedEkf(
                EkfConfig(priors=priors, dynamic_error="rigid", gyro_errors=gyro_errors, propagation_samples=steps),
                E.WGS84,
            )
            t0 = time.perf_counter()
            ekf.run(imu, ms, init)
            wall = time.perf_counter() - t0
            rate = imu.n_intervals / wall
            print(
                f"{ekf.n:3d} states, step {steps:4d} samples: {wall:7.2f} s, {rate / 1e3:8.1f} k samples/s "
                f"({rate / 1e5:.2f} x the 100 k/s target; {wall / ref:.0f} x the strapdown alone)"
            )


if __name__ == "__main__":
    main()
