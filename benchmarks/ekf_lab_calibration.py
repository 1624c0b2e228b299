"""EKF on the full lab-calibration scenario: K1 of every gyro against truth, over seeds.

    python benchmarks/ekf_lab_calibration.py [--seeds 0 1 2] [--seconds 240]

Navigation-grade preset (model mode, 1 kHz, with its misalignments, ARW and 2.42" pulses),
0.1" attitude reference at 100 Hz and zero-velocity updates at 10 Hz; the EKF estimates the
full gyro error matrix and rigid K from measured regressors. Prints per seed the K1 relative
errors and z-scores, sigma(K1)/|K1|, mean NIS per aiding kind, attitude NEES, NEES(K) and
the gated fraction.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from compensation import aiding
from compensation.ekf import AugmentedEkf, EkfConfig
from ins_sim import earth as E
from ins_sim.imu_data import ImuData
from ins_sim.sensors.config import ARCSEC, DEG_PER_SQRT_H, load_sensor_config
from ins_sim.sensors.triad import SensorTriad
from ins_sim.strapdown import NavState
from trajectories import Trajectory

RATE = 1000.0


def run(seed: int, seconds: float) -> str:
    cfg = load_sensor_config("navigation-grade", overrides={"triad.nav_rate_hz": RATE})
    traj = Trajectory.from_catalogue("lab-calibration")
    t0 = time.perf_counter()
    imu = ImuData.concatenate([SensorTriad(cfg, np.random.default_rng(seed)).process(c)
                               for c in traj.iter_motion(RATE, chunk_s=5.0, t_end=seconds)])

    def truth(t):
        tr = traj.evaluate(np.asarray(t), 0)
        return tr.pos, tr.v_n, tr.C_nb, tr.omega[0]

    ms = aiding.simulate([aiding.AidingSource("attitude", 100.0, 0.1 * ARCSEC), aiding.AidingSource("zupt", 10.0, 1e-3)],
                         truth, seconds, E.WGS84, np.random.default_rng(1000 + seed))
    g = cfg.gyros[0]
    ekf = AugmentedEkf(EkfConfig(dynamic_error="rigid", gyro_errors="full",
                                 arw_rad_per_sqrt_s=g.arw_deg_per_sqrt_h * DEG_PER_SQRT_H,
                                 gyro_quantum_rad=g.scale_factor_arcsec_per_pulse * ARCSEC,
                                 sigma_gyro_bias0_rad_per_s=3 * 0.005 * np.pi / 180 / 3600), E.WGS84)
    t1 = time.perf_counter()
    res = ekf.run(imu, ms, NavState(0.0, imu.pos[0], imu.v_n[0], imu.C_nb[0]))
    t2 = time.perf_counter()
    rel = (res.K_hat[:, 0] - res.K_true[:, 0]) / np.abs(res.K_true[:, 0])
    z = (res.K_hat[:, 0] - res.K_true[:, 0]) / res.K_sigma[:, 0]
    n_att = sum(m.kind == "attitude" for m in ms)
    return (f"seed {seed}: simulate {t1 - t0:.0f} s, EKF {t2 - t1:.0f} s; K1 error x/y/z {np.round(rel * 100, 3)} %, "
            f"z {np.round(z, 2)}, sigma/|K1| {np.round(res.K_sigma[:, 0] / np.abs(res.K_true[:, 0]) * 100, 3)} %; "
            f"NIS attitude {res.nis['attitude'].mean():.2f}, zupt {res.nis['zupt'].mean():.2f}; "
            f"attitude NEES {res.nees_attitude.mean():.2f}; NEES(K) {res.nees_K():.1f} (9 dof); "
            f"gated {len(res.rejected)}/{n_att}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--seconds", type=float, default=240.0)
    args = ap.parse_args()
    for seed in args.seeds:
        print(run(seed, args.seconds), flush=True)


if __name__ == "__main__":
    main()
