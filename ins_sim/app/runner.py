"""One scenario run: trajectory -> sensors -> estimators -> free-inertial navigation -> metrics.

Stages (wall time of each recorded in ``summary["wall_s"]``):

1. ``simulate`` -- the catalogue trajectory streamed in chunks through the
   :class:`~ins_sim.sensors.triad.SensorTriad` (model mode on the navigation grid, physics
   mode on the counter grid) up to the end of the free-inertial window. Amplified variants
   then scale the true dynamic error: ``dtheta += (a - 1)(1 + eps_j) dyn_j``,
   ``dyn *= a``, ``K_true *= a`` (model mode only; the model gyro adds ``(1 + eps) dyn``
   before counting, so this equals a gyro with ``a`` times the coefficients except for the
   pulse-quantization pattern).
2. ``aiding`` -- measurements of the calibration window (:func:`compensation.measurements.simulate`)
   from the trajectory's exact truth, with their own random stream.
3. one stage per estimator (``ESTIMATORS``: ``"ekf"``, ``"smoother"``), each
   ``fn(scenario, imu_calibration, measurements, initial_state, earth, priors) -> EstimationResult``
   on the calibration window (plus ``MARGIN_INTERVALS`` of IMU data without aiding, for the
   regressors' look-ahead) from the true initial state, with the priors built once from the
   sensor specification (:func:`estimator_priors`). A stage that raises is reported as
   "failed" with its message; the other stages go on.
4. ``free_inertial`` -- the free-inertial window navigated from the true state at its start
   with: ``raw`` increments; ``true_K`` = ``dtheta - R K_true``; ``<est>_K`` =
   ``dtheta - R K_hat`` (K only: isolates the dynamic-error compensation); ``<est>_full`` =
   :func:`compensation.compensator.compensate` with the estimator's gyro
   and accelerometer biases, gyro scale factors and K_hat; ``true_dyn`` = ``dtheta - dyn``
   (the true dynamic error removed: the floor). ``R`` are the regressors of the free
   window's measured increments compensated for the K applied (:func:`compensation.compensator.output_regressors`:
   the same function of K for ``true_K`` and ``<est>_K``, so only K differs).

Randomness: ``SeedSequence(scenario.seed).spawn(2)`` -> sensors, aiding. The same scenario
and seed give bit-identical ``summary["metrics"]``.
"""

from __future__ import annotations

import importlib.metadata
import json
import math
import os
import platform
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.stats import chi2
from tqdm import tqdm

from compensation.compensator import compensate, output_regressors
from compensation.config import EkfConfig, EstimatorConfig, SmootherConfig
from compensation.ekf import AugmentedEkf
from compensation.measurements import MODELS, AidingSource, Measurement
from compensation.measurements import simulate as simulate_measurements
from compensation.priors import EstimatorPriors, OptionError
from compensation.results import EstimationResult
from compensation.smoother import BatchSmoother
from ins_sim.core.earth import EarthModel
from ins_sim.core.imu_data import ImuData
from ins_sim.core.metrics import NavErrors, nav_errors
from ins_sim.core.nav_state import NavState
from ins_sim.sensors.triad import SensorTriad
from ins_sim.strapdown.mechanization import Strapdown
from trajectories import Trajectory

from .plots import run_plots
from .scenario import Scenario, ScenarioError

#: intervals simulated past the free-inertial window (when the trajectory lasts long enough)
#: and kept on both sides of it, so that its regressors are interior ones: the
#: differentiator of compensation.regressors needs FIR_HALF_LENGTH samples either side and
#: repeats the nearest interior value at a record's ends.
MARGIN_INTERVALS = 64
#: regime thresholds on the median over the three gyros of sigma(K1) / |K1_true|
REGIME_STRONG, REGIME_WEAK = 0.1, 1.0


# ---------------------------------------------------------------------------- simulate
def _seeds(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    s_sens, s_aid = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(s_sens), np.random.default_rng(s_aid)


def trajectory_of(sc: Scenario):
    return Trajectory.from_catalogue(sc.trajectory)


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
    # filters need later counts), so simulate that much further where the trajectory allows;
    # where it ends first, the record ends that much before it (run_scenario clips the window)
    lag_s = triad.latency_intervals / cfg.nav_rate_hz
    t_keep = min(traj.duration_s, sc.end_s + MARGIN_INTERVALS / cfg.nav_rate_hz + lag_s)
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
    imu = ImuData(
        **{
            k: getattr(imu, k)
            for k in (
                "t",
                "dtheta_b",
                "dv_b",
                "pos",
                "v_n",
                "C_nb",
                "dtheta_true_b",
                "dv_true_b",
                "dyn_error",
                "K_true",
            )
        },
        metadata=meta,
    )
    return (amplify(imu, sc.amplification) if sc.amplified else imu), np.concatenate(errors)


def amplify(imu: ImuData, factor: float) -> ImuData:
    """Scale the true dynamic error by ``factor`` (module docstring, stage 1)."""
    eps = np.asarray(imu.metadata["sensor_truth"]["gyro_scale_factor_error"], dtype=float)
    meta = dict(imu.metadata)
    truth = dict(meta["sensor_truth"])
    truth["K_full"] = (np.asarray(truth["K_full"]) * factor).tolist()
    meta["sensor_truth"] = truth
    meta["amplification"] = factor
    return ImuData(
        t=imu.t,
        dtheta_b=imu.dtheta_b + (factor - 1.0) * (1.0 + eps) * imu.dyn_error,
        dv_b=imu.dv_b,
        pos=imu.pos,
        v_n=imu.v_n,
        C_nb=imu.C_nb,
        dtheta_true_b=imu.dtheta_true_b,
        dv_true_b=imu.dv_true_b,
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


# ---------------------------------------------------------------------------- aiding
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


# ---------------------------------------------------------------------------- estimators
def estimator_priors(sc: Scenario) -> EstimatorPriors:
    """The estimators' priors from the scenario's sensor specification
    (:meth:`~compensation.priors.EstimatorPriors.from_sensor_config`, the K prior times the
    amplification); shared by the EKF and the smoother so both see the same priors."""
    return EstimatorPriors.from_sensor_config(sc.sensor_config(), sc.amplification)


def _configured(sc: Scenario, table: str, cls, priors: EstimatorPriors | None, options, **design):
    """``cls.with_options`` (:class:`compensation.config.EstimatorConfig`) with the priors of ``sc``
    unless given; an invalid option raises :class:`ScenarioError` naming the scenario's table."""
    try:
        return cls.with_options(priors or estimator_priors(sc), options, **design)
    except OptionError as exc:
        raise ScenarioError(f"{sc.source}: [{table}] {exc}") from None


def _design(sc: Scenario, imu: ImuData) -> dict:
    """The shared design the runner chooses: the sensors' dynamic-error model and the scenario's
    coning algorithm."""
    kind = imu.metadata.get("dynamic_error_model", "none")
    return {"dynamic_error": None if kind == "none" else kind, "coning": sc.coning}


def ekf_config(sc: Scenario, imu: ImuData, priors: EstimatorPriors | None = None) -> EkfConfig:
    """:class:`compensation.config.EkfConfig`: the priors and the shared design, then ``[ekf]``."""
    return _configured(sc, "ekf", EkfConfig, priors, sc.ekf_options, **_design(sc, imu))


def smoother_config(sc: Scenario, imu: ImuData, priors: EstimatorPriors | None = None) -> SmootherConfig:
    """:class:`compensation.config.SmootherConfig`: the priors and the shared design, then the
    part of ``[ekf]`` that concerns both estimators (priors, gyro error model: one design for
    both), then ``[smoother]``."""
    options = {**EstimatorConfig.shared_options(sc.ekf_options), **sc.smoother_options}
    return _configured(sc, "smoother", SmootherConfig, priors, options, **_design(sc, imu))


def run_ekf(
    sc: Scenario,
    imu: ImuData,
    measurements: list[Measurement],
    initial: NavState,
    earth: EarthModel,
    priors: EstimatorPriors | None = None,
) -> EstimationResult:
    """The EKF (``compensation.ekf``) with :func:`ekf_config`."""
    return AugmentedEkf(ekf_config(sc, imu, priors), earth).run(imu, measurements, initial)


def run_smoother(
    sc: Scenario,
    imu: ImuData,
    measurements: list[Measurement],
    initial: NavState,
    earth: EarthModel,
    priors: EstimatorPriors | None = None,
) -> EstimationResult:
    """The gtsam batch smoother (``compensation.smoother``) with :func:`smoother_config`."""
    return BatchSmoother(smoother_config(sc, imu, priors), earth).run(imu, measurements, initial)


Estimator = Callable[[Scenario, ImuData, list, NavState, EarthModel, EstimatorPriors], EstimationResult]
ESTIMATORS: dict[str, Estimator] = {"ekf": run_ekf, "smoother": run_smoother}


# ---------------------------------------------------------------------------- free inertial
def navigate(imu: ImuData, dtheta: np.ndarray, dv: np.ndarray, earth: EarthModel, coning: str) -> NavErrors:
    """Free-inertial navigation of ``(dtheta, dv)`` over ``imu``'s grid from its true first
    state; errors against ``imu``'s truth at every update epoch (first epoch included)."""
    sd = Strapdown(true_state(imu, 0), imu.dt, earth, coning)
    sol = sd.run(dtheta, dv)
    idx = np.concatenate([[0], np.rint((sol.t - imu.t[0]) / imu.dt).astype(int)])
    pos = np.concatenate([imu.pos[:1], sol.pos])
    v = np.concatenate([imu.v_n[:1], sol.v_n])
    C = np.concatenate([imu.C_nb[:1], sol.C_nb])
    return nav_errors(imu.t[idx], pos, v, C, imu.pos[idx], imu.v_n[idx], imu.C_nb[idx], earth)


def _gyro_matrix(sensor_hat: dict) -> np.ndarray:
    if "gyro_matrix" in sensor_hat:
        return np.asarray(sensor_hat["gyro_matrix"], dtype=float)
    return np.diag(np.asarray(sensor_hat["gyro_scale_factor"], dtype=float))


def free_inertial_variants(rec: ImuData, k1: int, k2: int, estimates: dict) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The increments of intervals ``k1 .. k2-1`` of ``rec`` navigated in stage 4 (module
    docstring); ``R`` from :func:`compensation.compensator.output_regressors`, computed over the window widened by
    ``MARGIN_INTERVALS`` where the record allows (interior estimates), then cut."""
    a, b = max(0, k1 - MARGIN_INTERVALS), min(rec.n_intervals, k2 + MARGIN_INTERVALS)
    wide = rec.slice(a, b)
    imu = rec.slice(k1, k2)

    kind = imu.metadata.get("dynamic_error_model", "none")
    has_k = kind != "none" and imu.K_true.size > 0
    out = {"raw": (imu.dtheta_b, imu.dv_b)}

    def regressors(K):
        return output_regressors(kind, wide.dtheta_b, wide.dt, K)[k1 - a : k2 - a]

    if has_k:
        out["true_K"] = (imu.dtheta_b - np.einsum("njp,jp->nj", regressors(imu.K_true), imu.K_true), imu.dv_b)
    out["true_dyn"] = (imu.dtheta_b - imu.dyn_error, imu.dv_b)
    for name, res in estimates.items():
        use_k = has_k and res.K_hat.size > 0
        R = regressors(res.K_hat) if use_k else None
        if R is not None:
            out[f"{name}_K"] = (imu.dtheta_b - np.einsum("njp,jp->nj", R, res.K_hat), imu.dv_b)
        s = res.sensor_hat
        out[f"{name}_full"] = compensate(
            imu.dtheta_b,
            imu.dv_b,
            imu.dt,
            np.asarray(s["gyro_bias_rad_per_s"]),
            np.asarray(s["accel_bias_m_per_s2"]),
            _gyro_matrix(s),
            res.K_hat if use_k else np.zeros((3, 0)),
            R,
        )
    return out


# ---------------------------------------------------------------------------- metrics
def _chi2_band(dof: float, n: int = 1, p: float = 0.95) -> list[float]:
    """Two-sided ``p`` band of the mean of ``n`` chi-square(``dof``) variables."""
    lo, hi = chi2.ppf([(1 - p) / 2, (1 + p) / 2], dof * n)
    return [float(lo / n), float(hi / n)]


def estimator_metrics(res) -> dict:
    """K̂ ± σ vs truth, K NEES, attitude NEES and NIS summaries of one EstimationResult."""
    K_sig = res.K_sigma
    err = res.K_hat - res.K_true
    out = {
        "K_hat": res.K_hat.tolist(),
        "K_sigma": K_sig.tolist(),
        "K_true": res.K_true.tolist(),
        "K_error_over_sigma": (err / np.where(K_sig > 0, K_sig, np.nan)).tolist() if res.K_hat.size else [],
        "K_relative_error": (err / np.where(res.K_true != 0, np.abs(res.K_true), np.nan)).tolist()
        if res.K_hat.size
        else [],
        "nees_K": res.nees_K(),
        "nees_K_dof": int(res.K_hat.size),
        "nees_K_band95": _chi2_band(res.K_hat.size) if res.K_hat.size else [],
        "sensor_hat": {k: np.asarray(v).tolist() for k, v in res.sensor_hat.items()},
        "sensor_sigma": {k: np.asarray(v).tolist() for k, v in res.sensor_sigma.items()},
        "rejected": len(res.rejected),
        "chi2": res.chi2,
        "dof": res.dof,
    }
    nees = np.asarray(res.nees_attitude, dtype=float)
    nees = nees[np.isfinite(nees)]
    if nees.size:
        lo, hi = _chi2_band(3)
        out["nees_attitude_mean"] = float(nees.mean())
        out["nees_attitude_mean_band95"] = _chi2_band(3, nees.size)
        out["nees_attitude_fraction_in_band95"] = float(np.mean((nees >= lo) & (nees <= hi)))
    out["nis"] = {}
    for kind, v in res.nis.items():
        v = np.asarray(v, dtype=float)
        if v.size:
            band = _chi2_band(MODELS[kind].dim, v.size)
            out["nis"][kind] = {"mean": float(v.mean()), "n": int(v.size), "mean_band95": band}
    return out


def regime(res) -> dict:
    """Observability regime from ``sigma(K1) / |K1_true|``: per gyro, and overall from the
    median over the three gyros (strong < REGIME_STRONG <= weak < REGIME_WEAK <= unobservable)."""
    if not res.K_hat.size:
        return {"regime": "no K states", "sigma_over_K": float("nan")}

    def name(r):
        return "strong" if r < REGIME_STRONG else "weak" if r < REGIME_WEAK else "unobservable"

    per = res.K_sigma[:, 0] / np.abs(res.K_true[:, 0])
    r = float(np.median(per))
    return {
        "regime": name(r),
        "sigma_over_K": r,
        "source": res.method,
        "per_gyro": [{"gyro": "xyz"[j], "sigma_over_K1": float(per[j]), "regime": name(per[j])} for j in range(3)],
    }


def _gap(raw: float, comp: float, ref: float) -> float:
    """Fraction of the raw-to-reference gap closed by ``comp`` (NaN when there is no gap)."""
    return float((raw - comp) / (raw - ref)) if abs(raw - ref) > 1e-12 * max(abs(raw), 1e-300) else float("nan")


def free_inertial_metrics(errs: dict[str, NavErrors]) -> dict:
    out = {"errors": {k: e.summary() for k, e in errs.items()}}
    raw = out["errors"]["raw"]
    ratios, gaps = {}, {}
    for k, s in out["errors"].items():
        if k == "raw":
            continue
        ratios[k] = {
            q: (raw[f"{q}_final"] / s[f"{q}_final"] if s[f"{q}_final"] > 0 else float("inf"))
            for q in ("position_m", "velocity_m_per_s", "attitude_rad")
        }
        if "true_K" in out["errors"] and k.endswith("_K") and k != "true_K":
            t = out["errors"]["true_K"]
            gaps[k] = {
                q: _gap(raw[f"{q}_final"], s[f"{q}_final"], t[f"{q}_final"])
                for q in ("position_m", "velocity_m_per_s", "attitude_rad")
            }
    out["reduction_ratio_final"] = ratios
    out["gap_closed_vs_true_K"] = gaps
    return out


# ---------------------------------------------------------------------------- the run
@dataclass
class RunResult:
    """One run: ``summary`` (JSON-able) and the arrays of ``timeseries.npz``."""

    summary: dict
    arrays: dict = field(default_factory=dict)
    estimates: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.summary["status"] == "ok"


def versions() -> dict:
    out: dict[str, str | None] = {"python": platform.python_version()}
    for pkg in ("ins-sim", "numpy", "scipy", "numba", "filterpy", "gtsam"):
        try:
            out[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def run_scenario(sc: Scenario, progress: bool = False, imu: ImuData | None = None) -> RunResult:
    """Run every stage of ``sc`` (module docstring). A failing estimator is recorded in
    ``summary["estimators"][name]["status"]`` and the other stages go on; ``status`` is
    ``"ok"`` only if every stage succeeded."""
    wall: dict[str, float] = {}
    t0 = time.perf_counter()
    traj = trajectory_of(sc)
    earth = traj.earth
    if imu is None:
        imu, rate_error = simulate(sc, progress, traj)
    else:
        rate_error = (imu.dtheta_b - imu.dtheta_true_b) / imu.dt
    wall["simulate"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    meas = simulate_aiding(sc, traj, earth)
    wall["aiding"] = time.perf_counter() - t0

    # physics mode: a record whose trajectory ends within the strippers' latency of sc.end_s
    # ends that much early (simulate); the free-inertial window then ends with the record
    t_free_end = min(sc.end_s, float(imu.t[-1]))
    k1, k2 = index_of(imu, sc.calibration_end_s), index_of(imu, t_free_end)
    cal, k0 = calibration_window(sc, imu)
    estimates, est_summary = {}, {}
    priors = estimator_priors(sc)
    for name in sc.estimators:
        t0 = time.perf_counter()
        try:
            res = ESTIMATORS[name](sc, cal, meas, true_state(imu, k0), earth, priors)
            estimates[name] = res
            est_summary[name] = {"status": "ok", **estimator_metrics(res), **{"regime": regime(res)}}
        except Exception as exc:  # recorded, the run goes on with the other stages
            est_summary[name] = {"status": "failed", "message": f"{type(exc).__name__}: {exc}"}
        wall[name] = time.perf_counter() - t0

    t0 = time.perf_counter()
    free = imu.slice(k1, k2)
    variants = free_inertial_variants(imu, k1, k2, estimates)
    errs = {k: navigate(free, dth, dv, earth, sc.coning) for k, (dth, dv) in variants.items()}
    fi = free_inertial_metrics(errs)
    wall["free_inertial"] = time.perf_counter() - t0

    ref = estimates.get("smoother") or estimates.get("ekf")
    status = "ok" if all(e["status"] == "ok" for e in est_summary.values()) else "partial"
    summary = {
        "scenario": sc.name,
        "seed": sc.seed,
        "status": status,
        "config": sc.to_dict(),
        "sensor_config": imu.metadata.get("config"),
        "versions": versions(),
        "metrics": {
            "K_true": imu.K_true.tolist(),
            "K_names": imu.metadata.get("K_names", []),
            "estimators": est_summary,
            "free_inertial": fi,
            "observability": regime(ref) if ref is not None else {"regime": "no estimator result"},
            "n_measurements": {k: sum(m.kind == k for m in meas) for k in {m.kind for m in meas}},
            "n_samples": int(imu.n_intervals),
            "free_inertial_end_s": t_free_end,
        },
        "wall_s": wall,
    }
    arrays = _timeseries(imu, cal, errs, estimates, rate_error)
    return RunResult(summary, arrays, estimates)


def _timeseries(imu: ImuData, cal: ImuData, errs: dict, estimates: dict, rate_error: np.ndarray) -> dict:
    a: dict[str, np.ndarray] = {}
    for k, e in errs.items():
        a[f"free/{k}/t"] = e.t
        a[f"free/{k}/dpos_n"] = e.dpos_n
        a[f"free/{k}/dv_n"] = e.dv_n
        a[f"free/{k}/phi_n"] = e.phi_n
    for name, res in estimates.items():
        a[f"{name}/K_history_t"] = res.K_history_t
        a[f"{name}/K_history"] = res.K_history
        a[f"{name}/K_history_sigma"] = res.K_history_sigma
        a[f"{name}/K_hat"] = res.K_hat
        a[f"{name}/K_sigma"] = res.K_sigma
        a[f"{name}/nees_t"] = res.nav_errors.t
        a[f"{name}/nees_attitude"] = np.asarray(res.nees_attitude, dtype=float)
        for kind, v in res.nis.items():
            a[f"{name}/nis/{kind}"] = np.asarray(v, dtype=float)
    a["K_true"] = imu.K_true
    # dynamic error over 1 s in the middle of the calibration window: truth of the sensor mode
    # vs the analytic model on measured regressors (interior ones: MARGIN_INTERVALS each side)
    kind = imu.metadata.get("dynamic_error_model", "none")
    n = min(cal.n_intervals, max(round(1.0 / cal.dt), 8))
    mid = (cal.n_intervals - n) // 2
    lo, hi = max(0, mid - MARGIN_INTERVALS), min(cal.n_intervals, mid + n + MARGIN_INTERVALS)
    if n >= 4 and hi - lo >= 4 and kind != "none" and imu.K_true.size:
        wide = cal.slice(lo, hi)
        seg = cal.slice(mid, mid + n)
        a["dyn/t"] = seg.t[:-1] + 0.5 * seg.dt
        a["dyn/truth"] = seg.dyn_error
        for name, K in [("true_K", imu.K_true)] + [(k, r.K_hat) for k, r in estimates.items() if r.K_hat.size]:
            R = output_regressors(kind, wide.dtheta_b, wide.dt, K)[mid - lo : mid - lo + n]
            a[f"dyn/model_{name}"] = np.einsum("njp,jp->nj", R, K)
    # gyro error rate for the Allan deviation (whole record)
    a["allan/rate_error"] = rate_error
    a["allan/rate_hz"] = np.array(1.0 / imu.dt)
    return a


# ---------------------------------------------------------------------------- output
def atomic_write_text(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def dumps(obj) -> str:
    return json.dumps(obj, indent=2, sort_keys=True, default=_json_default, allow_nan=True)


def write_run(result: RunResult, out_dir: str | Path, plots: bool = True) -> Path:
    """``out_dir/{timeseries.npz, *.png, summary.json}``; summary.json is written last, so its
    presence marks a finished run (Monte Carlo resume relies on it)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out, prefix=".timeseries.", suffix=".npz.tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez_compressed(fh, **{k.replace("/", "__"): v for k, v in result.arrays.items()})
        os.replace(tmp, out / "timeseries.npz")
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    files = run_plots(result.arrays, result.summary, out) if plots else []
    result.summary["plots"] = [p.name for p in files]
    atomic_write_text(out / "summary.json", dumps(result.summary))
    return out
