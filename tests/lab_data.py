"""Shared test data: rate-table records with their aiding (used by the EKF and smoother tests)."""

import numpy as np

from compensation.measurements import AidingSource, simulate
from ins_sim.core import earth as E
from ins_sim.core.imu_data import ImuData
from ins_sim.core.units import ARCSEC
from ins_sim.sensors.config import load_sensor_config
from ins_sim.sensors.triad import SensorTriad
from trajectories import Trajectory

RATE = 1000.0


def table_record(trajectory: str, seed: int, t_end: float, overrides: dict | None = None, zupt_hz: float | None = None):
    """The first ``t_end`` s of a rate-table ``trajectory`` at 1 kHz (navigation-grade preset,
    model mode): ``(imu, measurements, truth concatenator, sensor config)`` with a 0.1"
    attitude reference at 100 Hz (and zero-velocity updates at ``zupt_hz``)."""
    ov = {"triad.nav_rate_hz": RATE}
    ov.update(overrides or {})
    cfg = load_sensor_config("navigation-grade", overrides=ov)
    traj = Trajectory.from_catalogue(trajectory)
    chunks = list(traj.iter_motion(RATE, chunk_s=5.0, t_end=t_end))
    imu = ImuData.concatenate([SensorTriad(cfg, np.random.default_rng(seed)).process(c) for c in chunks])

    def truth(t):
        tr = traj.evaluate(np.asarray(t), 0)
        return tr.pos, tr.v_n, tr.C_nb, tr.omega[0]

    sources = [AidingSource("attitude", 100.0, 0.1 * ARCSEC)]
    if zupt_hz:
        sources.append(AidingSource("zupt", zupt_hz, 1e-3))
    ms = simulate(sources, truth, t_end, E.WGS84, np.random.default_rng(1000 + seed))
    cat = lambda f: np.concatenate([getattr(chunks[0], f)] + [getattr(c, f)[1:] for c in chunks[1:]])  # noqa: E731
    return imu, ms, cat, cfg


def lab_record(seed: int, t_end: float, overrides: dict | None = None):
    """The first ``t_end`` s of lab-calibration (:func:`table_record`, zero-velocity updates at 10 Hz)."""
    return table_record("lab-calibration", seed, t_end, overrides, zupt_hz=10.0)
