"""The simulated record of a scenario: its IMU data, amplified if asked, and its aiding.

``simulate`` streams the catalogue trajectory in chunks through the
:class:`~ins_sim.sensors.triad.SensorTriad` (model mode on the navigation grid, physics mode on
the counter grid) up to ``MARGIN_INTERVALS`` past the free-inertial window. Amplified variants
then scale the true dynamic error: ``dtheta += (a - 1)(1 + eps_j) dyn_j``, ``dyn *= a``,
``K_true *= a`` (model mode only; the model gyro adds ``(1 + eps) dyn`` before counting, so this
equals a gyro with ``a`` times the coefficients except for the pulse-quantization pattern).
``simulate_aiding`` draws the calibration window's measurements from the trajectory's exact
truth (:func:`compensation.measurements.simulate`). Randomness:
``SeedSequence(scenario.seed).spawn(2)`` -> sensors, aiding.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from tqdm import tqdm

from compensation.compensator import LOOK_AHEAD_INTERVALS
from compensation.measurements import AidingSource, Measurement
from compensation.measurements import simulate as simulate_measurements
from ins_sim.core.earth import EarthModel
from ins_sim.core.imu_data import ImuData
from ins_sim.core.nav_state import NavState
from ins_sim.sensors.triad import SensorTriad
from trajectories import Trajectory

from .scenario import Scenario, ScenarioError

#: intervals simulated past the free-inertial window and kept on both sides of it, so that
#: its compensated output is interior (:data:`compensation.compensator.LOOK_AHEAD_INTERVALS`)
MARGIN_INTERVALS = LOOK_AHEAD_INTERVALS


def _seeds(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    s_sens, s_aid = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(s_sens), np.random.default_rng(s_aid)


def trajectory_of(sc: Scenario):
    return Trajectory.from_toml(sc.trajectory_path)


def simulate_imu(sc: Scenario, progress: bool = False, traj=None) -> ImuData:
    """Stage 1: the IMU record ``[0, sc.end_s]`` (plus ``MARGIN_INTERVALS`` if the trajectory
    lasts long enough) of the scenario, amplified if asked."""
    return simulate(sc, progress, traj)[0]


def simulate(sc: Scenario, progress: bool = False, traj=None) -> tuple[ImuData, np.ndarray]:
    """:func:`simulate_imu` and the gyro rate error ``(dtheta - dtheta_true)/dt`` (N', 3) of the
    whole Allan record ``[0, max(end, sc.allan_record_s)]``: past the IMU record the sensors
    keep running (same streams) and only that error is kept (24 bytes per sample)."""
    traj = traj or trajectory_of(sc)
    cfg = sc.sensor_config()
    rng, _ = _seeds(sc.seed)
    triad = SensorTriad(cfg, rng)
    grid = cfg.nav_rate_hz if cfg.mode == "model" else cfg.counter_rate_hz
    # physics mode: the strippers release each interval triad.latency_intervals late (their
    # filters need later counts), so the motion runs that much further (the scenario's margin,
    # Scenario.record_margin_s, guarantees the trajectory lasts that long)
    lag_s = triad.latency_intervals / cfg.nav_rate_hz
    t_keep = sc.end_s + MARGIN_INTERVALS / cfg.nav_rate_hz + lag_s
    n_keep = math.floor(t_keep * cfg.nav_rate_hz + 1e-9)
    t_end = max(t_keep, min(traj.duration_s, (sc.allan_record_s or 0.0) + lag_s))
    chunks = traj.iter_motion(grid, chunk_s=10.0, t_end=t_end)
    if progress:
        chunks = tqdm(
            chunks, total=math.ceil(t_end / 10.0 - 1e-9), desc=f"{sc.name}: simulate", unit="chunk", leave=False
        )
    eps = np.array([g.scale_factor_error_ppm * 1e-6 for g in cfg.gyros])
    kept, errors, n = [], [], 0
    for ch in chunks:
        d = triad.process(ch)
        if not d.n_intervals:  # physics mode: all held back by the strippers' latency
            continue
        dth = d.dtheta_b + (sc.amplification - 1.0) * (1.0 + eps) * d.dyn_error if sc.amplified else d.dtheta_b
        errors.append((dth - d.dtheta_true_b) / d.dt)  # the operations of amplify(), then the error
        if n < n_keep:
            kept.append(d.slice(0, min(d.n_intervals, n_keep - n)))
        n += d.n_intervals
    imu = ImuData.concatenate(kept)
    meta = dict(imu.metadata)
    meta["scenario"] = sc.to_dict()
    imu = replace(imu, metadata=meta)
    return (amplify(imu, sc.amplification) if sc.amplified else imu), np.concatenate(errors)


def amplify(imu: ImuData, factor: float) -> ImuData:
    """Scale the true dynamic error by ``factor`` (module docstring, stage 1)."""
    eps = np.asarray(imu.metadata["sensor_truth"]["gyro_scale_factor_error"], dtype=float)
    meta = dict(imu.metadata)
    truth = dict(meta["sensor_truth"])
    truth["K_full"] = (np.asarray(truth["K_full"]) * factor).tolist()
    meta["sensor_truth"] = truth
    meta["amplification"] = factor
    return replace(
        imu,
        dtheta_b=imu.dtheta_b + (factor - 1.0) * (1.0 + eps) * imu.dyn_error,
        dyn_error=imu.dyn_error * factor,
        K_true=imu.K_true * factor,
        metadata=meta,
    )


def index_of(imu: ImuData, t: float) -> int:
    """Grid index of time ``t`` (must lie on the grid to 1e-6 of an interval)."""
    k = (t - imu.t[0]) / imu.dt
    if abs(k - round(k)) > 1e-6 or not 0 <= round(k) <= imu.n_intervals:
        raise ScenarioError(f"time {t} s is not on the IMU grid [{imu.t[0]}, {imu.t[-1]}] s step {imu.dt} s")
    return round(k)


def calibration_window(sc: Scenario, imu: ImuData) -> tuple[ImuData, int]:
    """The estimators' record and the index of its first interval in ``imu``: the calibration
    window of ``sc`` with ``MARGIN_INTERVALS`` of IMU data (no aiding) past its end, so that
    the regressor look-ahead reaches the window's last measurement."""
    k0, k1 = index_of(imu, sc.calibration_start_s), index_of(imu, sc.calibration_end_s)
    return imu.slice(k0, min(imu.n_intervals, k1 + MARGIN_INTERVALS)), k0


def true_state(imu: ImuData, k: int) -> NavState:
    return NavState(imu.t[k], imu.pos[k], imu.v_n[k], imu.C_nb[k])


def truth_function(traj, earth: EarthModel):
    """``t -> (pos, v_n, C_nb, omega_nb_b)`` from the exact trajectory."""

    def truth(t):
        tr = traj.evaluate(np.asarray(t, dtype=float), 1)
        w_in_n = earth.omega_ie_n(tr.pos) + earth.omega_en_n(tr.pos, tr.v_n)
        w_nb_b = tr.omega[0] - np.einsum("nji,nj->ni", tr.C_nb, w_in_n)
        return tr.pos, tr.v_n, tr.C_nb, w_nb_b

    return truth


def simulate_aiding(sc: Scenario, traj, earth: EarthModel) -> list[Measurement]:
    """Stage 2: the calibration window's measurements."""
    _, rng = _seeds(sc.seed)
    sources = [
        AidingSource(
            a.kind,
            a.rate_hz,
            a.sigma,
            start_s=sc.calibration_start_s,
            end_s=sc.calibration_end_s,
            offset_s=a.offset_s,
            lever_arm_b=a.lever_arm_m,
        )
        for a in sc.aiding
    ]
    return simulate_measurements(sources, truth_function(traj, earth), sc.calibration_end_s, earth, rng)
