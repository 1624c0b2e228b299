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
3. one stage per estimator (:func:`~ins_sim.app.estimation.run_estimator`: ``"ekf"``, ``"smoother"``), each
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
import platform
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from compensation.compensator import compensate, output_regressors
from compensation.priors import EstimatorPriors
from compensation.readout import IDEAL, ReadoutModel, regressor_snr
from ins_sim.core.imu_data import ImuData
from ins_sim.strapdown.free_inertial import navigate_record

from .estimation import estimator_priors, run_estimator
from .scenario import Scenario, ScenarioError
from .simulation import (
    MARGIN_INTERVALS,
    calibration_window,
    index_of,
    simulate,
    simulate_aiding,
    trajectory_of,
    true_state,
)
from .statistics import estimator_metrics, free_inertial_metrics, observability

#: an estimated coefficient is applied where it stands this many sigmas from zero
APPLY_N_SIGMA = 3.0
#: ... and its gyro's regressor stands at least this far above its noise
#: (:func:`compensation.readout.regressor_snr`)
MIN_REGRESSOR_SNR = 1.0


def determined_K(K_hat: np.ndarray, K_sigma: np.ndarray, regressor_snr=None) -> np.ndarray:
    """The coefficients a deployed compensator applies: each estimate that stands more than
    :data:`APPLY_N_SIGMA` of its own sigma from zero, zero for the others (an undetermined
    coefficient is the estimator's noise: applied, it adds error; a unit's calibration report
    gives the same rule with its sigmas), and none of a gyro whose ``regressor_snr`` (per gyro,
    of the calibration record) is below :data:`MIN_REGRESSOR_SNR`: its regressor is its own
    readout noise and its K biased by it. See docs/decisions.md D45."""
    K_hat = np.asarray(K_hat, dtype=float)
    K = np.where(np.abs(K_hat) > APPLY_N_SIGMA * np.asarray(K_sigma, dtype=float), K_hat, 0.0)
    if regressor_snr is not None and K.size:
        K = np.where((np.asarray(regressor_snr, dtype=float) >= MIN_REGRESSOR_SNR)[:, None], K, 0.0)
    return K


def _gyro_matrix(sensor_hat: dict) -> np.ndarray:
    if "gyro_matrix" in sensor_hat:
        return np.asarray(sensor_hat["gyro_matrix"], dtype=float)
    return np.diag(np.asarray(sensor_hat["gyro_scale_factor"], dtype=float))


def free_inertial_variants(
    rec: ImuData,
    k1: int,
    k2: int,
    estimates: dict,
    applied_K: Mapping[str, np.ndarray] | None = None,
    readout: ReadoutModel = IDEAL,
    regressor_snr: np.ndarray | None = None,
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The increments of intervals ``k1 .. k2-1`` of ``rec`` navigated in stage 4 (module
    docstring), and ``<name>_K`` for each coefficient set of ``applied_K`` (e.g. ``{"lab": K}``,
    coefficients estimated elsewhere); ``R`` from :func:`compensation.compensator.output_regressors`,
    computed over the window widened by ``MARGIN_INTERVALS`` (interior estimates), then cut. With a
    physics ``readout`` (the estimators', :mod:`compensation.readout`) the K-compensated
    variants are the equalised output minus ``R K`` of its own regressors, as the estimators
    model it; ``raw`` stays the output as it is. An estimate applies :func:`determined_K` of its
    coefficients (with the calibration record's ``regressor_snr``)."""
    a, b = max(0, k1 - MARGIN_INTERVALS), min(rec.n_intervals, k2 + MARGIN_INTERVALS)
    wide = rec.slice(a, b)
    imu = rec.slice(k1, k2)
    y_wide = readout.equalise(wide.dtheta_b, wide.dt)
    y = y_wide[k1 - a : k2 - a]

    kind = imu.metadata.get("dynamic_error_model", "none")
    has_k = kind != "none" and imu.K_true.size > 0
    out = {"raw": (imu.dtheta_b, imu.dv_b)}

    def regressors(K):
        return output_regressors(kind, y_wide, wide.dt, K, readout)[k1 - a : k2 - a]

    if has_k:
        out["true_K"] = (y - np.einsum("njp,jp->nj", regressors(imu.K_true), imu.K_true), imu.dv_b)
    out["true_dyn"] = (imu.dtheta_b - imu.dyn_error, imu.dv_b)
    for name, K in (applied_K or {}).items():
        if has_k:
            out[f"{name}_K"] = (y - np.einsum("njp,jp->nj", regressors(K), K), imu.dv_b)
    for name, res in estimates.items():
        use_k = has_k and res.K_hat.size > 0
        K = determined_K(res.K_hat, res.K_sigma, regressor_snr) if use_k else res.K_hat
        R = regressors(K) if use_k else None
        if R is not None:
            out[f"{name}_K"] = (y - np.einsum("njp,jp->nj", R, K), imu.dv_b)
        s = res.sensor_hat
        out[f"{name}_full"] = compensate(
            y,
            imu.dv_b,
            imu.dt,
            np.asarray(s["gyro_bias_rad_per_s"]),
            np.asarray(s["accel_bias_m_per_s2"]),
            _gyro_matrix(s),
            K if use_k else np.zeros((3, 0)),
            R,
        )
    return out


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


def run_scenario(
    sc: Scenario,
    progress: bool = False,
    imu: ImuData | None = None,
    priors: EstimatorPriors | None = None,
    applied_K: Mapping[str, np.ndarray] | None = None,
) -> RunResult:
    """Run every stage of ``sc`` (module docstring). ``priors``: the estimators' priors (default:
    from ``sc``'s own sensor specification; a unit drawn from a population keeps its nominal
    scenario's); ``applied_K``: further coefficient sets compensated in the free-inertial window
    (:func:`free_inertial_variants`). A failing estimator is recorded in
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

    margin_end = sc.end_s + MARGIN_INTERVALS * imu.dt
    if imu.t[-1] < margin_end - 1e-9 * imu.dt:
        raise ScenarioError(
            f"{sc.source}: the IMU record ends at {imu.t[-1]:g} s, before the free-inertial window's end "
            f"{sc.end_s:g} s plus the compensated output's look-ahead ({MARGIN_INTERVALS} intervals): {margin_end:g} s"
        )
    k1, k2 = index_of(imu, sc.calibration_end_s), index_of(imu, sc.end_s)
    cal, k0 = calibration_window(sc, imu)
    estimates, est_summary = {}, {}
    priors = priors or estimator_priors(sc)
    snr = regressor_snr(cal.dtheta_b, cal.dt, priors.readout, priors.gyro_quantum_rad, priors.arw_rad_per_sqrt_s)
    for name in sc.estimators:
        t0 = time.perf_counter()
        try:
            res = run_estimator(name, sc, cal, meas, true_state(imu, k0), earth, priors)
            estimates[name] = res
            est_summary[name] = {
                "status": "ok",
                **estimator_metrics(res),
                "observability": observability(res),
                "regressor_snr": snr.tolist(),
            }
        except Exception as exc:  # recorded, the run goes on with the other stages
            est_summary[name] = {"status": "failed", "message": f"{type(exc).__name__}: {exc}"}
        wall[name] = time.perf_counter() - t0

    t0 = time.perf_counter()
    free = imu.slice(k1, k2)
    variants = free_inertial_variants(imu, k1, k2, estimates, applied_K, priors.readout, snr)
    errs = {k: navigate_record(free, dth, dv, earth, sc.coning) for k, (dth, dv) in variants.items()}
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
            "observability": observability(ref) if ref is not None else {"regime": "no estimator result"},
            "n_measurements": {k: sum(m.kind == k for m in meas) for k in {m.kind for m in meas}},
            "n_samples": int(imu.n_intervals),
            # the free-inertial motion's angular-acceleration power beyond the estimators' band, per gyro
            "band_excess": priors.readout.band_excess(free.dtheta_true_b, free.dt).tolist() if free.has_truth else None,
            "band_hz": priors.readout.band_hz(1.0 / imu.dt).tolist(),
            "free_inertial_end_s": sc.end_s,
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
