"""The batch smoother against a plain gtsam 4.3 graph on the same K-free, GNSS-position-aided
record: navigation states at the keyframes and the biases, differences in units of the
smoother's marginal sigmas, and the wall time of both solvers.

Record: a flat-Earth drive (:func:`drive_spec`: starts from rest, accelerations to 10 m/s, banked
turns of 120 deg, a 3 deg climb, repeated every 50 s), the navigation-grade triad in model mode
without dynamic error, scale-factor errors or axis misalignments (:func:`sensor_config`: the
turn-on biases, ARW, VRW, the accelerometer Gauss-Markov bias and both quantizers remain), one
GNSS antenna fix per keyframe on the lever arm :data:`LEVER_ARM_B`. The smoother runs with
``dynamic_error=None``, ``gyro_errors="none"`` on ``FlatEarth(9.81)``: its variables are then the
15-dim keyframe states only, as the plain graph's, and its IMU factor has no Earth or transport
rate and a constant gravity (:mod:`compensation._smoother_factors` with ``omega_in = W = 0``), the
physics of gtsam's navigation frame.

The plain graph (:func:`run_gtsam`): per keyframe ``X(i)`` (``gtsam.Pose3``: ``R = C_nb``,
``t = p_n`` NED metres), ``V(i)`` (``v_n``) and ``B(i)`` (``imuBias.ConstantBias``,
``[b_a, b_g]``); one ``CombinedImuFactor`` per interval, all from one
``PreintegrationCombinedParams.MakeSharedD(g)`` (navigation frame NED, ``n_gravity = [0, 0, g]``,
the flat Earth's constant gravity, no Earth or transport rate: the flat Earth has none), with
``gyroscopeCovariance = ARW^2 I``, ``accelerometerCovariance = VRW^2 I``, ``integrationCovariance
= 0``, ``biasOmegaCovariance``, ``biasAccCovariance`` the bias random-walk densities squared, the
ComponentWise error chart (the smoother's residual is component-wise too); ``GPSFactorArm``
(``t + R l_b``, the smoother's ``pos + C_nb l_b``); priors on ``X(0)``, ``V(0)``, ``B(0)`` with
the smoother's prior sigmas (isotropic attitude and position sigmas, so the body-frame tangent of
``Pose3`` and the smoother's NED one give the same prior to first order). Dead-reckoned initial
values, Levenberg-Marquardt with ``MULTIFRONTAL_QR``; marginals from a multifrontal QR
elimination at the solution, mapped to the smoother's tangent (``phi_n = -C_nb dtheta_b``,
``dr_n = C_nb dt_b``).

IMU input (:func:`gtsam_inputs`). gtsam takes rates held constant over a sample and integrates
``dV += dR f dt`` with the rotation at the sample's start; the record holds increments. Over a
sample with constant rate and force the velocity increment in the start frame is
``int Exp(omega tau) f dtau = dv + dtheta x dv / 2 + O(dt^3)`` (the rotation during the sample;
velocity rotation compensation of Savage, JGCD 21(2), 1998, part 2), which the smoother's
preintegration applies (:mod:`compensation._smoother_preint`), so ``"plain"`` feeds
``omega_ib_b = dtheta / dt``, ``f_ib_b = (dv + dtheta x dv / 2) / dt``. ``"raw"`` leaves the term
out (``f = dv / dt``): a bias-like ``(omega x f) dt / 2`` per unit time, 4.1 sigma of the
accelerometer biases and 7.0 sigma of the velocities on the 60 s record. Remaining modelling
differences of ``"plain"``, measured on the record of seed 0 over 60 s (over 600 s in parentheses):

- gtsam's default (tangent) preintegration, the one ``CombinedImuFactor`` takes, integrates the
  rotation by Euler steps ``theta += Jr(theta)^-1 omega dt`` in the tangent space (gtsam
  ``TangentPreintegration::UpdatePreintegrated``), whose error per sample is the second-order
  Baker-Campbell-Hausdorff term ``O(|theta| |omega dt|^2)`` when ``theta`` and ``omega`` do not
  commute; the smoother's product ``dR Exp(dtheta)`` is exact for piecewise-constant rates. At the
  true states, with the record's exact increments, a 1 s rotation increment is off by up to 2.0
  sigma (whitened by the preintegration covariance) in the banked turns; on the estimates 0.19
  sigma of the attitude (0.50). ``"exact"`` removes it: the rate of each sample is chosen so that
  the Euler step lands on the exact rotation, ``omega = Jr(theta_k) (theta_{k+1} - theta_k) / dt``
  with ``theta_k = Log(prod_{m<k} Exp(dtheta_m))`` from the keyframe;
- the smoother's coning/sculling terms of the three previous samples (``coning`` not ``"none"``),
  which the plain graph has not: 0.042 sigma (0.09, gyro bias). They are the better model: at the
  true states the smoother's 1 s rotation increment is off by 3e-4 sigma with them, 0.22 without;
- gtsam's position step ``dP += dV dt + dR f dt^2 / 2`` is ``dR (dv / 2 + dtheta x dv / 4) dt``
  against the smoother's ``dR (dv / 2 + dtheta x dv / 6) dt``: ``dR (dtheta x dv) dt / 12`` per
  sample, 0.09 sigma of a 1 s position increment at most; the CombinedImuFactor's covariance adds
  the bias random walk inside the interval (2.7e-4 of the velocity variance; it makes gtsam's
  marginal sigma of the vertical accelerometer bias 0.27% (0.56%) smaller), the smoother
  re-preintegrates at each bias where gtsam corrects to first order, and the smoother attaches the
  fix at the last keyframe to the one before through its preintegration: together 0.0023 sigma
  (0.003) with ``"exact"`` against the smoother with ``coning="none"``.

Agreement (:func:`compare`): estimate-minus-truth errors of both at the keyframes (``phi_n``
rad, ``dv_n`` m/s, ``dr_n`` m), their difference over the smoother's marginal sigma from its QR
Bayes net (its reported ``nav_sigma`` less the white quantization terms it adds to attitude and
velocity); the biases at the last keyframe (the smoother reports only those) over its
``sensor_sigma``; and the ratio of gtsam's marginal sigmas to the smoother's.

    python benchmarks/bench_gtsam_baseline.py [--seconds 60 600] [--rate-hz 200] [--keyframe-s 1.0]
        [--gnss-sigma-m 0.02] [--seed 0] [--inputs plain|exact|raw] [--coning two-sample|none] [--repeat 1]

prints, per record length, the IMU samples, keyframes, factors (the smoother's linear factors /
the plain graph's), the wall times (the smoother's ``run``, which includes its preintegration and
marginals; gtsam's preintegration with graph building, LM and marginals), their ratios, the
Gauss-Newton steps / LM iterations and both final costs, then the agreement statistics.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X
from scipy.spatial.transform import Rotation

from compensation._smoother_marginals import chain_marginals
from compensation.config import SmootherConfig
from compensation.measurements import AidingSource, Measurement, simulate
from compensation.priors import EstimatorPriors
from compensation.results import EstimationResult
from compensation.smoother import BatchSmoother
from ins_sim.core import earth as E
from ins_sim.core.imu_data import ImuData
from ins_sim.core.metrics import nav_errors
from ins_sim.core.nav_state import NavState
from ins_sim.sensors.config import TriadConfig, load_sensor_config
from ins_sim.sensors.triad import SensorTriad
from trajectories import Trajectory
from trajectories.spec import parse_spec

#: Gravity of the flat Earth, m/s^2 (both models: the trajectory's, the smoother's, gtsam's ``n_gravity``).
GRAVITY_M_PER_S2 = 9.81
#: GNSS antenna lever arm in the body frame, m.
LEVER_ARM_B = (0.5, -0.3, -1.0)
#: IMU inputs of the plain graph (module docstring).
INPUTS = ("plain", "exact", "raw")
#: Column blocks of the 15-dim keyframe tangent ``[phi_n, dv_n, dr_n, b_g, b_a]``.
BLOCKS = {
    "attitude": slice(0, 3),
    "velocity": slice(3, 6),
    "position": slice(6, 9),
    "gyro_bias": slice(9, 12),
    "accel_bias": slice(12, 15),
}

#: One cycle of the drive: (segment, seconds); the speed is back to 0 at its end.
_CYCLE = (
    ({"kind": "accelerate", "delta_speed_m_per_s": 10.0}, 8.0),
    ({"kind": "turn", "heading_change_deg": 120.0}, 10.0),
    ({"kind": "climb", "flight_path_deg": 3.0}, 5.0),
    ({"kind": "climb", "flight_path_deg": 0.0}, 5.0),
    ({"kind": "turn", "heading_change_deg": -120.0}, 10.0),
    ({"kind": "decelerate", "delta_speed_m_per_s": 10.0}, 8.0),
    ({"kind": "hold"}, 4.0),
)


def drive_spec(seconds: float) -> dict:
    """Flat-Earth motion spec of ``seconds`` (>= 10): a 4 s hold, then :data:`_CYCLE` repeated,
    the last cycle cut short by a hold (speed 0 between cycles, so any cut is a valid spec)."""
    if seconds < 10.0:
        raise ValueError(f"seconds = {seconds}: the drive needs at least 10 s")
    segs: list[dict] = [{"kind": "hold", "duration_s": 4.0}]
    t = 4.0
    cycle_s = sum(d for _, d in _CYCLE)
    while t + cycle_s <= seconds:
        segs += [{**s, "duration_s": d} for s, d in _CYCLE]
        t += cycle_s
    if seconds - t > 1e-9:
        segs.append({"kind": "hold", "duration_s": seconds - t})
    return {
        "name": "gtsam-baseline-drive",
        "earth": "flat",
        "gravity_m_per_s2": GRAVITY_M_PER_S2,
        "initial": {"heading_deg": 30.0},
        "segment": segs,
    }


def sensor_config(rate_hz: float) -> TriadConfig:
    """Navigation-grade triad in model mode at ``rate_hz``, K-free: no dynamic error, and no gyro or
    accelerometer scale-factor errors or axis misalignments (neither estimator models them here)."""
    ov: dict = {"triad.nav_rate_hz": rate_hz, "triad.mode": "model"}
    for ax in "xyz":
        ov[f"gyro.{ax}.dynamic_error_model"] = "none"
        for sensor in ("gyro", "accel"):
            ov[f"{sensor}.{ax}.scale_factor_error_ppm"] = 0.0
            ov[f"{sensor}.{ax}.axis_misalignment_arcsec"] = [0.0, 0.0, 0.0]
    return load_sensor_config("navigation-grade", overrides=ov)


@dataclass(frozen=True)
class Record:
    """One simulated record: the IMU output with its truth, the GNSS fixes (one per keyframe), the
    priors of both estimators (:meth:`EstimatorPriors.from_sensor_config`), the Earth model, the
    prior mean of the first keyframe (the true state) and the true biases at the end of the
    record ``[b_g (rad/s), b_a (m/s^2)]`` (turn-on draws plus the accelerometer Gauss-Markov state)."""

    imu: ImuData
    measurements: list[Measurement]
    priors: EstimatorPriors
    earth: E.FlatEarth
    initial: NavState
    bias_true_end: np.ndarray
    keyframe_s: float


def make_record(
    seconds: float = 60.0, rate_hz: float = 200.0, keyframe_s: float = 1.0, gnss_sigma_m: float = 0.02, seed: int = 0
) -> Record:
    """Simulate the drive (:func:`drive_spec`) with the sensors of :func:`sensor_config` (seed
    ``seed``) and one GNSS fix of ``gnss_sigma_m`` per axis every ``keyframe_s`` (seed ``seed + 1000``).
    ``seconds`` must be a whole number of keyframes, ``keyframe_s`` a whole number of IMU samples."""
    step = round(keyframe_s * rate_hz)
    n = round(seconds * rate_hz)
    if abs(step - keyframe_s * rate_hz) > 1e-9 or abs(n - seconds * rate_hz) > 1e-6 or n % step:
        raise ValueError(f"seconds = {seconds}, keyframe_s = {keyframe_s} at {rate_hz} Hz: need whole keyframes")
    traj = Trajectory(parse_spec(drive_spec(seconds), "gtsam-baseline-drive"))
    cfg = sensor_config(rate_hz)
    tri = SensorTriad(cfg, np.random.default_rng(seed))
    imu = ImuData.concatenate([tri.process(c) for c in traj.iter_motion(rate_hz, 10.0, seconds)])
    earth = E.FlatEarth(GRAVITY_M_PER_S2)

    def truth(t):
        tr = traj.evaluate(np.asarray(t), 0)
        return tr.pos, tr.v_n, tr.C_nb, tr.omega[0]

    src = AidingSource("gnss_position", 1.0 / keyframe_s, gnss_sigma_m, lever_arm_b=LEVER_ARM_B)
    meas = simulate([src], truth, imu.t[-1], earth, np.random.default_rng(seed + 1000))
    st = imu.metadata["sensor_truth"]
    b_a = np.asarray(st["accel_bias_m_per_s2"]) + np.array([a.gm_state for a in tri.accels])
    return Record(
        imu=imu,
        measurements=meas,
        priors=EstimatorPriors.from_sensor_config(cfg),
        earth=earth,
        initial=NavState(imu.t[0], imu.pos[0], imu.v_n[0], imu.C_nb[0]),
        bias_true_end=np.concatenate([np.asarray(st["gyro_bias_rad_per_s"]), b_a]),
        keyframe_s=keyframe_s,
    )


def keyframes(rec: Record) -> np.ndarray:
    """Keyframe sample indices ``0, step, .., N`` (the record is a whole number of keyframes)."""
    step = round(rec.keyframe_s / rec.imu.dt)
    return np.arange(0, rec.imu.n_intervals + 1, step, dtype=np.int64)


# ----------------------------------------------------------------------------- the project's smoother
def smoother_config(rec: Record, **options) -> SmootherConfig:
    """The K-free smoother design (``dynamic_error=None``, ``gyro_errors="none"``) with the record's
    priors and keyframes; ``options``: further :class:`SmootherConfig` fields (``coning``,
    ``rel_tolerance``, ...)."""
    return SmootherConfig(
        priors=rec.priors, dynamic_error=None, gyro_errors="none", keyframe_interval_s=rec.keyframe_s, **options
    )


@dataclass(frozen=True)
class SmootherRun:
    """The smoother's result, its marginal sigmas at the keyframes ``(M+1, 15)`` in the tangent
    ``[phi_n, dv_n, dr_n, b_g, b_a]`` (from its QR Bayes net, without the quantization terms of
    ``nav_sigma``), its keyframe indices, the wall time of ``run``, its linear factor count and its
    accepted Gauss-Newton steps."""

    result: EstimationResult
    sigma: np.ndarray
    keyframes: np.ndarray
    wall_s: float
    n_factors: int
    gn_steps: int


def run_smoother(rec: Record, config: SmootherConfig) -> SmootherRun:
    """``BatchSmoother(config).run`` on the record, timed, with its marginal sigmas."""
    sm = BatchSmoother(config, rec.earth)
    t0 = time.perf_counter()
    res = sm.run(rec.imu, rec.measurements, rec.initial)
    wall = time.perf_counter() - t0
    keys = [gtsam.symbol("x", i) for i in range(len(sm.keyframe_indices))]
    P, _ = chain_marginals(sm.last_bayes_net, keys, None, dict.fromkeys(keys, 15))
    P = P * np.outer(sm.x_scale, sm.x_scale)
    sigma = np.sqrt(np.diagonal(P, axis1=1, axis2=2))
    return SmootherRun(res, sigma, sm.keyframe_indices.copy(), wall, sm.last_graph.size(), len(sm.cost_history) - 1)


# ----------------------------------------------------------------------------- the plain gtsam graph
def _right_jacobian(theta: np.ndarray) -> np.ndarray:
    """``Jr(theta) = I - (1 - cos a)/a^2 [theta x] + (a - sin a)/a^3 [theta x]^2`` (``a = |theta|``;
    Forster et al., IEEE T-RO 33(1), 2017, eq (8)) for ``theta`` (n, 3); series below 1e-4 rad."""
    a = np.linalg.norm(theta, axis=1)
    small = a < 1e-4
    a_safe = np.where(small, 1.0, a)
    c2 = np.where(small, 0.5 - a**2 / 24.0, (1.0 - np.cos(a_safe)) / a_safe**2)
    c3 = np.where(small, 1.0 / 6.0 - a**2 / 120.0, (a_safe - np.sin(a_safe)) / a_safe**3)
    S = np.zeros((len(theta), 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -theta[:, 2], theta[:, 1], -theta[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = theta[:, 2], -theta[:, 1], theta[:, 0]
    return np.eye(3) - c2[:, None, None] * S + c3[:, None, None] * (S @ S)


def gtsam_inputs(imu: ImuData, kf: np.ndarray, inputs: str = "plain") -> tuple[np.ndarray, np.ndarray]:
    """Per-sample ``(omega_ib_b (N, 3) rad/s, f_ib_b (N, 3) m/s^2)`` for
    ``integrateMeasurement`` from the increments (module docstring): ``"plain"``
    ``(dtheta / dt, (dv + dtheta x dv / 2) / dt)``; ``"exact"`` the same force and, per keyframe
    interval ``kf[i] .. kf[i+1]``, the rates whose tangent-space Euler steps
    ``theta_{k+1} = theta_k + Jr(theta_k)^-1 omega_k dt`` reproduce ``theta_k = Log(prod Exp(dtheta))``;
    ``"raw"`` ``(dtheta / dt, dv / dt)``."""
    if inputs not in INPUTS:
        raise ValueError(f"inputs = {inputs!r}: allowed {INPUTS}")
    dt = imu.dt
    dth, dv = np.asarray(imu.dtheta_b, dtype=float), np.asarray(imu.dv_b, dtype=float)
    omega_ib_b = dth / dt
    f_ib_b = dv / dt if inputs == "raw" else (dv + 0.5 * np.cross(dth, dv)) / dt
    if inputs == "exact":
        start, end = kf[:-1], kf[1:]
        C = np.tile(np.eye(3), (len(start), 1, 1))  # dR of each interval so far
        theta = np.zeros((len(start), 3))
        for j in range(int(np.max(end - start))):  # all intervals at once, sample j of each
            on = start + j < end
            k = (start + j)[on]
            C[on] = C[on] @ Rotation.from_rotvec(dth[k]).as_matrix()
            theta_next = Rotation.from_matrix(C[on]).as_rotvec()
            omega_ib_b[k] = np.einsum("nij,nj->ni", _right_jacobian(theta[on]), theta_next - theta[on]) / dt
            theta[on] = theta_next
    return omega_ib_b, f_ib_b


def combined_params(
    priors: EstimatorPriors, gravity_m_per_s2: float, vrw_scale: float = 1.0
) -> gtsam.PreintegrationCombinedParams:
    """One ``PreintegrationCombinedParams`` for every interval (module docstring); ``vrw_scale``
    scales the accelerometer noise density (a deliberately wrong model)."""
    p = gtsam.PreintegrationCombinedParams.MakeSharedD(gravity_m_per_s2)
    p.setGyroscopeCovariance(np.eye(3) * priors.arw_rad_per_sqrt_s**2)
    p.setAccelerometerCovariance(np.eye(3) * (vrw_scale * priors.vrw_m_per_s_per_sqrt_s) ** 2)
    p.setIntegrationCovariance(np.zeros((3, 3)))
    p.setBiasOmegaCovariance(np.eye(3) * priors.gyro_bias_rw_rad_per_s_per_sqrt_s**2)
    p.setBiasAccCovariance(np.eye(3) * priors.accel_bias_rw_m_per_s2_per_sqrt_s**2)
    p.setImuFactorErrorMode(gtsam.ImuFactorErrorMode.ComponentWise)
    return p


@dataclass(frozen=True)
class GtsamRun:
    """The plain graph's solution at the keyframes: ``C_nb`` (M+1, 3, 3), ``pos`` NED m, ``v_n``,
    ``bias`` ``[b_g, b_a]`` (M+1, 6), marginal sigmas ``(M+1, 15)`` in the smoother's tangent (empty
    without marginals), the final ``chi2 = 2 error``, factor count, LM iterations and the wall
    times of preintegration with graph building, of LM and of the marginals."""

    C_nb: np.ndarray
    pos: np.ndarray
    v_n: np.ndarray
    bias: np.ndarray
    sigma: np.ndarray
    chi2: float
    n_factors: int
    iterations: int
    build_s: float
    lm_s: float
    marginals_s: float
    graph: gtsam.NonlinearFactorGraph = field(repr=False)
    values: gtsam.Values = field(repr=False)


def _marginal_sigmas(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, n_kf: int) -> np.ndarray:
    """Marginal sigmas ``(n_kf, 15)`` ``[phi_n, dv_n, dr_n, b_g, b_a]`` from a multifrontal QR
    elimination of the graph linearised at ``values`` (``marginalFactor`` with ``EliminateQR``:
    the marginal conditional ``R``, covariance ``(R^T R)^-1``); the Pose3 blocks turned into NED
    with ``C_nb`` (``P_n = C_nb P_b C_nb^T``), the bias order ``[b_a, b_g]`` swapped."""
    gfg = graph.linearize(values)
    bt = gfg.eliminateMultifrontal(gtsam.Ordering.ColamdGaussianFactorGraph(gfg), gtsam.EliminateQR)

    def cov(key: int) -> np.ndarray:
        c = bt.marginalFactor(key, gtsam.EliminateQR)
        R = np.asarray(c.R())
        model = c.get_model()
        if model is not None:
            R = R / np.asarray(model.sigmas())[:, None]
        R_inv = np.linalg.inv(R)
        return R_inv @ R_inv.T

    out = np.empty((n_kf, 15))
    for i in range(n_kf):
        C = values.atPose3(X(i)).rotation().matrix()
        P = cov(X(i))
        out[i, 0:3] = np.sqrt(np.diag(C @ P[:3, :3] @ C.T))
        out[i, 6:9] = np.sqrt(np.diag(C @ P[3:, 3:] @ C.T))
        out[i, 3:6] = np.sqrt(np.diag(cov(V(i))))
        sb = np.sqrt(np.diag(cov(B(i))))
        out[i, 9:12], out[i, 12:15] = sb[3:], sb[:3]
    return out


def run_gtsam(
    rec: Record,
    kf: np.ndarray,
    inputs: str = "plain",
    gravity_m_per_s2: float = GRAVITY_M_PER_S2,
    vrw_scale: float = 1.0,
    marginals: bool = True,
) -> GtsamRun:
    """Build and solve the plain graph (module docstring) on the keyframes ``kf``; ``inputs`` of
    :func:`gtsam_inputs`, ``gravity_m_per_s2`` and ``vrw_scale`` of :func:`combined_params`."""
    imu, pr = rec.imu, rec.priors
    t0 = time.perf_counter()
    params = combined_params(pr, gravity_m_per_s2, vrw_scale)
    omega_ib_b, f_ib_b = gtsam_inputs(imu, kf, inputs)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    nav = gtsam.NavState(gtsam.Rot3(rec.initial.C_nb), np.asarray(rec.initial.pos), np.asarray(rec.initial.v_n))
    zero = gtsam.imuBias.ConstantBias()
    sig_pose = np.r_[np.full(3, pr.sigma_attitude0_rad), np.full(3, pr.sigma_position0_m)]
    sig_bias = np.r_[np.asarray(pr.sigma_accel_bias0_m_per_s2), np.full(3, pr.sigma_gyro_bias0_rad_per_s)]
    graph.add(gtsam.PriorFactorPose3(X(0), nav.pose(), gtsam.noiseModel.Diagonal.Sigmas(sig_pose)))
    graph.add(
        gtsam.PriorFactorVector(V(0), nav.velocity(), gtsam.noiseModel.Isotropic.Sigma(3, pr.sigma_velocity0_m_per_s))
    )
    graph.add(gtsam.PriorFactorConstantBias(B(0), zero, gtsam.noiseModel.Diagonal.Sigmas(sig_bias)))
    values.insert(X(0), nav.pose())
    values.insert(V(0), nav.velocity())
    values.insert(B(0), zero)
    for i in range(len(kf) - 1):
        pim = gtsam.PreintegratedCombinedMeasurements(params, zero)
        for k in range(kf[i], kf[i + 1]):
            pim.integrateMeasurement(f_ib_b[k], omega_ib_b[k], imu.dt)
        graph.add(gtsam.CombinedImuFactor(X(i), V(i), X(i + 1), V(i + 1), B(i), B(i + 1), pim))
        nav = pim.predict(nav, zero)  # dead reckoning: the initial values
        values.insert(X(i + 1), nav.pose())
        values.insert(V(i + 1), nav.velocity())
        values.insert(B(i + 1), zero)
    t_kf = imu.t[kf]
    for m in rec.measurements:
        i = int(np.argmin(np.abs(t_kf - m.t)))
        if abs(t_kf[i] - m.t) > 1e-6 * imu.dt:
            raise ValueError(f"GNSS fix at t = {m.t} s is not on a keyframe")
        noise = gtsam.noiseModel.Gaussian.Covariance(np.asarray(m.R, dtype=float))
        graph.add(gtsam.GPSFactorArm(X(i), np.asarray(m.z, dtype=float), np.asarray(m.lever_arm_b), noise))
    t1 = time.perf_counter()
    lm = gtsam.LevenbergMarquardtParams()
    lm.setLinearSolverType("MULTIFRONTAL_QR")
    lm.setRelativeErrorTol(1e-12)
    lm.setAbsoluteErrorTol(1e-12)
    lm.setMaxIterations(100)
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, lm)
    sol = opt.optimize()
    t2 = time.perf_counter()
    sigma = _marginal_sigmas(graph, sol, len(kf)) if marginals else np.zeros((0, 15))
    t3 = time.perf_counter()
    n = len(kf)
    bias = [sol.atConstantBias(B(i)) for i in range(n)]
    return GtsamRun(
        C_nb=np.array([sol.atPose3(X(i)).rotation().matrix() for i in range(n)]),
        pos=np.array([sol.atPose3(X(i)).translation() for i in range(n)]),
        v_n=np.array([sol.atVector(V(i)) for i in range(n)]),
        bias=np.array([np.r_[b.gyroscope(), b.accelerometer()] for b in bias]),
        sigma=sigma,
        chi2=2.0 * graph.error(sol),
        n_factors=graph.size(),
        iterations=opt.iterations(),
        build_s=t1 - t0,
        lm_s=t2 - t1,
        marginals_s=t3 - t2,
        graph=graph,
        values=sol,
    )


# ----------------------------------------------------------------------------- comparison
@dataclass(frozen=True)
class Agreement:
    """``z_nav`` (M+1, 9): (smoother - gtsam) navigation state over the smoother's marginal sigma
    (``[phi_n, dv_n, dr_n]``, through the estimate-minus-truth errors of both); ``z_bias`` (6,):
    the same for ``[b_g, b_a]`` at the last keyframe; ``sigma_ratio`` (M+1, 15): gtsam's marginal
    sigma over the smoother's (empty without gtsam marginals)."""

    z_nav: np.ndarray
    z_bias: np.ndarray
    sigma_ratio: np.ndarray

    def block(self, name: str) -> np.ndarray:
        """The normalised differences of one of :data:`BLOCKS` (navigation: all keyframes)."""
        s = BLOCKS[name]
        return self.z_nav[:, s] if s.stop <= 9 else self.z_bias[s.start - 9 : s.stop - 9]

    def summary(self) -> dict[str, tuple[float, float]]:
        """``{block: (max |z|, RMS z)}`` for :data:`BLOCKS`."""
        return {k: (float(np.abs(self.block(k)).max()), float(np.sqrt(np.mean(self.block(k) ** 2)))) for k in BLOCKS}


def compare(rec: Record, sm: SmootherRun, gt: GtsamRun) -> Agreement:
    """Normalised differences of the two solutions (module docstring, agreement)."""
    imu, kf = rec.imu, sm.keyframes
    e_gt = nav_errors(imu.t[kf], gt.pos, gt.v_n, gt.C_nb, imu.pos[kf], imu.v_n[kf], imu.C_nb[kf], rec.earth)
    e_sm = sm.result.nav_errors
    d = np.concatenate([e_sm.phi_n - e_gt.phi_n, e_sm.dv_n - e_gt.dv_n, e_sm.dpos_n - e_gt.dpos_n], axis=1)
    hat, sig = sm.result.sensor_hat, sm.result.sensor_sigma
    b_sm = np.r_[hat["gyro_bias_rad_per_s"], hat["accel_bias_m_per_s2"]]
    s_b = np.r_[sig["gyro_bias_rad_per_s"], sig["accel_bias_m_per_s2"]]
    ratio = gt.sigma / sm.sigma if len(gt.sigma) else np.zeros((0, 15))
    return Agreement(d / sm.sigma[:, :9], (b_sm - gt.bias[-1]) / s_b, ratio)


def truth_z(rec: Record, sm: SmootherRun, gt: GtsamRun) -> dict[str, np.ndarray]:
    """Estimate-minus-truth over the smoother's reported sigmas (``nav_sigma``, ``sensor_sigma``)
    for both solutions: ``{"smoother": z, "gtsam": z}``, ``z`` (M+2, 9) with the keyframes'
    navigation errors and, as a last row, ``[b_g, b_a]`` at the last keyframe in columns 0..5
    (the rest NaN)."""
    imu, kf, res = rec.imu, sm.keyframes, sm.result
    e_gt = nav_errors(imu.t[kf], gt.pos, gt.v_n, gt.C_nb, imu.pos[kf], imu.v_n[kf], imu.C_nb[kf], rec.earth)
    s_b = np.r_[res.sensor_sigma["gyro_bias_rad_per_s"], res.sensor_sigma["accel_bias_m_per_s2"]]
    b_sm = np.r_[res.sensor_hat["gyro_bias_rad_per_s"], res.sensor_hat["accel_bias_m_per_s2"]]
    out = {}
    for name, e, b in (("smoother", res.nav_errors, b_sm), ("gtsam", e_gt, gt.bias[-1])):
        z = np.full((len(kf) + 1, 9), np.nan)
        z[:-1] = np.concatenate([e.phi_n, e.dv_n, e.dpos_n], axis=1) / res.nav_sigma
        z[-1, :6] = (b - rec.bias_true_end) / s_b
        out[name] = z
    return out


# ----------------------------------------------------------------------------- main
def _wall(run: SmootherRun | GtsamRun) -> float:
    """Wall time of one solver run (gtsam: preintegration and graph, LM, marginals)."""
    return run.wall_s if isinstance(run, SmootherRun) else run.build_s + run.lm_s + run.marginals_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, nargs="+", default=[60.0, 600.0], help="record lengths, s")
    ap.add_argument("--rate-hz", type=float, default=200.0, help="IMU rate")
    ap.add_argument("--keyframe-s", type=float, default=1.0, help="keyframe interval (one GNSS fix per keyframe)")
    ap.add_argument("--gnss-sigma-m", type=float, default=0.02, help="GNSS position sigma per axis")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--inputs", choices=INPUTS, default="plain", help="IMU input of the plain graph")
    ap.add_argument("--coning", default="two-sample", help="SmootherConfig.coning")
    ap.add_argument("--repeat", type=int, default=1, help="runs per solver; the fastest is reported")
    args = ap.parse_args()
    # compile or load the numba kernels outside the timed runs
    warm = make_record(10.0, args.rate_hz, args.keyframe_s, args.gnss_sigma_m, args.seed)
    run_smoother(warm, smoother_config(warm, coning=args.coning))
    print(f"plain graph inputs {args.inputs!r}, smoother coning {args.coning!r}; wall times in s")
    print(
        f"{'record s':>8} {'samples':>8} {'keyframes':>9} {'factors sm/gt':>13} {'smoother':>9} {'gt build':>9} "
        f"{'gt LM':>7} {'gt marg':>8} {'gt total':>9} {'sm/gt total':>11} {'sm/gt LM':>9} {'GN/LM it':>8} "
        f"{'chi2 sm':>9} {'chi2 gt':>9}"
    )
    rows = []
    for seconds in args.seconds:
        rec = make_record(seconds, args.rate_hz, args.keyframe_s, args.gnss_sigma_m, args.seed)
        sm = min((run_smoother(rec, smoother_config(rec, coning=args.coning)) for _ in range(args.repeat)), key=_wall)
        gt = min((run_gtsam(rec, keyframes(rec), args.inputs) for _ in range(args.repeat)), key=_wall)
        rows.append((seconds, compare(rec, sm, gt)))
        total = gt.build_s + gt.lm_s + gt.marginals_s
        its = f"{sm.gn_steps}/{gt.iterations}"
        print(
            f"{seconds:8.0f} {rec.imu.n_intervals:8d} {len(sm.keyframes):9d} {f'{sm.n_factors}/{gt.n_factors}':>13} "
            f"{sm.wall_s:9.3f} {gt.build_s:9.3f} {gt.lm_s:7.3f} {gt.marginals_s:8.3f} {total:9.3f} "
            f"{sm.wall_s / total:11.2f} {sm.wall_s / gt.lm_s:9.2f} {its:>8} {sm.result.chi2:9.2f} {gt.chi2:9.2f}",
            flush=True,
        )
    print("\nagreement |smoother - gtsam| / sigma_smoother, max / RMS (navigation: all keyframes; biases: the last)")
    print(f"{'record s':>8} " + " ".join(f"{k:>17}" for k in BLOCKS) + f" {'sigma gt/sm':>15}")
    for seconds, ag in rows:
        s = ag.summary()
        ratio = f"{ag.sigma_ratio.min():.4f}-{ag.sigma_ratio.max():.4f}"
        cells = " ".join(f"{f'{s[k][0]:.4f}/{s[k][1]:.4f}':>17}" for k in BLOCKS)
        print(f"{seconds:8.0f} {cells} {ratio:>15}")


if __name__ == "__main__":
    main()
