"""Closed-loop (feedback) error-state EKF with the dynamic-error coefficients as states.

Built on ``filterpy.kalman.KalmanFilter`` (``predict`` with our transition and process noise,
``update`` with our Jacobian: filterpy applies the Joseph form ``(I-KH)P(I-KH)^T + KRK^T``).

State (errors of the current estimates; names in :attr:`AugmentedEkf.state_names`):
``phi_n (3), dv_n (3), dr_n (3)`` — navigation error, estimate minus truth
(:mod:`compensation.ins_error_model`); ``b_g (3)`` rad/s and ``b_a (3)`` m/s^2 — residual
gyro/accelerometer biases; ``s_g (3)`` — residual gyro scale-factor errors (optional,
needed to separate K1 from scale factor, PHYSICS.md §5); ``K (3p)`` — residual dynamic-error
coefficients of the three gyros in the identifiable set of the chosen model (optional).
Sensor states are scaled internally (``STATE_SCALES``) so the covariance stays well
conditioned (K ~ 1e-7 s^2 next to positions ~ 1 m).

Measured-increment compensation (the compensator, :func:`compensate`):
``dtheta_c = (dtheta_m - b_g dt - R K) / (1 + s_g)``, ``dv_c = dv_m - b_a dt``, with the
regressors ``R`` estimated from the measured increments (:mod:`compensation.regressors`).

Propagation over a step of ``M`` IMU samples (``propagation_samples``): navigation block
``Phi = I + F T + (F T)^2 / 2`` with ``F`` (:func:`~compensation.ins_error_model.nav_error_matrix`)
at the step midpoint and the mean specific force; the sensor columns accumulated sample by
sample (``compensation._ekf_jit.sensor_columns``), so the regressors' and the specific
force's variation inside a step is kept; process noise ``Q`` from angle and velocity random
walk and bias random walks, ``Q = diag(q) T`` (first order, documented choice).

Measurements (:mod:`compensation.aiding`) are applied at the last coning-group epoch at or
before their time, extrapolated over the remainder ``tau``. Innovation gating: a
measurement whose NIS exceeds the chi-square quantile ``gate_probability`` (3 dof) is
rejected and logged. Divergence check: a non-finite or non-positive covariance diagonal, or
``max_consecutive_rejections`` rejections in a row, stops the run with
:class:`FilterDivergence` explaining why.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.stats import chi2

from ins_sim import earth as E
from ins_sim.imu_data import ImuData
from ins_sim.metrics import NavErrors, nav_errors
from ins_sim.rotations import attitude_error_n, rotvec_to_dcm
from ins_sim.strapdown import CONING_SAMPLES, NavState, Strapdown

from . import aiding
from ._ekf_jit import sensor_columns
from .ins_error_model import N_NAV, nav_error_matrix
from .regressors import measured_regressors
from .results import EstimationResult

log = logging.getLogger(__name__)

#: Internal scaling of the sensor states (state = physical value / scale).
STATE_SCALES = {"b_g": 1e-7, "b_a": 1e-4, "s_g": 1e-6, "K": 1e-7}


class FilterDivergence(RuntimeError):
    """The filter's covariance or innovations say its estimate can no longer be trusted."""


@dataclass(frozen=True)
class EkfConfig:
    """Filter design (SI units). ``dynamic_error``: ``None`` (no K states) or a model kind of
    :mod:`ins_sim.sensors.dynamic_error`; its identifiable set is estimated."""

    dynamic_error: str | None = "rigid"
    scale_factor: bool = True
    coning: str = "two-sample"
    propagation_samples: int = 20
    sigma_attitude0_rad: float = 1e-4
    sigma_velocity0_m_per_s: float = 0.01
    sigma_position0_m: float = 0.1
    sigma_gyro_bias0_rad_per_s: float = 1e-7
    sigma_accel_bias0_m_per_s2: float = 1e-3
    sigma_scale_factor0: float = 1e-4
    sigma_K0_s2: float = 1e-6
    arw_rad_per_sqrt_s: float = 1e-6
    vrw_m_per_s_per_sqrt_s: float = 1e-4
    gyro_bias_rw_rad_per_s_per_sqrt_s: float = 1e-11
    accel_bias_rw_m_per_s2_per_sqrt_s: float = 1e-7
    gyro_quantum_rad: float = 0.0
    gate_probability: float = 0.99999
    max_consecutive_rejections: int = 50
    gyro_axes_b: tuple = ((( 1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
                          ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0)),
                          ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)))

    def __post_init__(self) -> None:
        if self.coning not in CONING_SAMPLES:
            raise ValueError(f"EkfConfig.coning = {self.coning!r}: allowed {', '.join(CONING_SAMPLES)}")
        n = CONING_SAMPLES[self.coning]
        if not (isinstance(self.propagation_samples, int) and self.propagation_samples >= n
                and self.propagation_samples % n == 0):
            raise ValueError(f"EkfConfig.propagation_samples = {self.propagation_samples!r}: must be a positive "
                             f"multiple of {n} (samples per {self.coning} update)")
        for name in ("sigma_attitude0_rad", "sigma_velocity0_m_per_s", "sigma_position0_m", "sigma_gyro_bias0_rad_per_s",
                     "sigma_accel_bias0_m_per_s2", "sigma_scale_factor0", "sigma_K0_s2"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0.0):
                raise ValueError(f"EkfConfig.{name} = {v!r}: must be finite and > 0")
        for name in ("arw_rad_per_sqrt_s", "vrw_m_per_s_per_sqrt_s", "gyro_bias_rw_rad_per_s_per_sqrt_s",
                     "accel_bias_rw_m_per_s2_per_sqrt_s", "gyro_quantum_rad"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0.0):
                raise ValueError(f"EkfConfig.{name} = {v!r}: must be finite and >= 0")
        if not 0.5 < self.gate_probability < 1.0:
            raise ValueError(f"EkfConfig.gate_probability = {self.gate_probability!r}: must be in (0.5, 1)")


def n_coefficients(kind: str | None) -> int:
    """Identifiable coefficients per gyro of a dynamic-error model (0 for ``None``)."""
    from ins_sim.sensors.dynamic_error import IDENTIFIABLE_NAMES

    return 0 if kind is None else len(IDENTIFIABLE_NAMES[kind])


def compensate(dtheta: np.ndarray, dv: np.ndarray, dt: float, b_g: np.ndarray, b_a: np.ndarray,
               s_g: np.ndarray, K: np.ndarray, R: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The compensator: ``((dtheta - b_g dt - R K) / (1 + s_g), dv - b_a dt)`` (module docstring).

    ``R`` is ``(N, 3, p)`` and ``K`` is ``(3, p)``; either may be empty.
    """
    dyn = np.einsum("njp,jp->nj", R, K) if R is not None and K.size else 0.0
    return (dtheta - b_g * dt - dyn) / (1.0 + s_g), dv - b_a * dt


@dataclass
class _Run:
    """Mutable state of one filtering run."""

    kf: KalmanFilter
    sd: Strapdown
    b_g: np.ndarray
    b_a: np.ndarray
    s_g: np.ndarray
    K: np.ndarray
    k: int = 0
    last_dtheta: np.ndarray = field(default_factory=lambda: np.zeros(3))
    last_acc: np.ndarray = field(default_factory=lambda: np.zeros(3))
    consecutive: int = 0
    # log
    idx: list = field(default_factory=list)
    pos: list = field(default_factory=list)
    v: list = field(default_factory=list)
    C: list = field(default_factory=list)
    P_nav: list = field(default_factory=list)
    K_t: list = field(default_factory=list)
    K_hist: list = field(default_factory=list)
    K_sigma: list = field(default_factory=list)
    nis: dict = field(default_factory=lambda: {kind: [] for kind in aiding.KINDS})
    rejected: list = field(default_factory=list)

    def record(self, P_scaled_nav: np.ndarray) -> None:
        st = self.sd.state
        self.idx.append(self.k)
        self.pos.append(st.pos)
        self.v.append(st.v_n)
        self.C.append(st.C_nb)
        self.P_nav.append(P_scaled_nav)


class AugmentedEkf:
    """The augmented EKF (module docstring). ``run`` processes one record."""

    def __init__(self, config: EkfConfig, earth: E.EarthModel):
        self.config = config
        self.earth = earth
        self.p = n_coefficients(config.dynamic_error)
        names = [f"phi_{a}" for a in "NED"] + [f"dv_{a}" for a in "NED"] + [f"dr_{a}" for a in "NED"]
        names += [f"b_g_{a}" for a in "xyz"] + [f"b_a_{a}" for a in "xyz"]
        if config.scale_factor:
            names += [f"s_g_{a}" for a in "xyz"]
        if self.p:
            from ins_sim.sensors.dynamic_error import IDENTIFIABLE_NAMES

            names += [f"{k}_{a}" for a in "xyz" for k in IDENTIFIABLE_NAMES[config.dynamic_error]]
        self.state_names = tuple(names)
        self.n = len(names)
        i = N_NAV
        self.sl_bg = slice(i, i + 3)
        self.sl_ba = slice(i + 3, i + 6)
        i += 6
        self.sl_sf = slice(i, i + 3) if config.scale_factor else slice(i, i)
        i = self.sl_sf.stop
        self.sl_K = slice(i, i + 3 * self.p)
        scales = np.ones(self.n)
        scales[self.sl_bg] = STATE_SCALES["b_g"]
        scales[self.sl_ba] = STATE_SCALES["b_a"]
        scales[self.sl_sf] = STATE_SCALES["s_g"]
        scales[self.sl_K] = STATE_SCALES["K"]
        self.scales = scales
        self._gate = chi2.ppf(config.gate_probability, 3)
        self.axes = np.asarray(config.gyro_axes_b, dtype=float)

    # ----------------------------------------------------------------------------------
    def _initial_covariance(self) -> np.ndarray:
        c = self.config
        sig = np.concatenate([
            np.full(3, c.sigma_attitude0_rad), np.full(3, c.sigma_velocity0_m_per_s), np.full(3, c.sigma_position0_m),
            np.full(3, c.sigma_gyro_bias0_rad_per_s), np.full(3, c.sigma_accel_bias0_m_per_s2),
            np.full(self.sl_sf.stop - self.sl_sf.start, c.sigma_scale_factor0), np.full(3 * self.p, c.sigma_K0_s2),
        ]) / self.scales
        return np.diag(sig**2)

    def _process_noise(self, T: float) -> np.ndarray:
        c = self.config
        q = np.zeros(self.n)
        q[0:3] = c.arw_rad_per_sqrt_s**2
        q[3:6] = c.vrw_m_per_s_per_sqrt_s**2
        q[self.sl_bg] = c.gyro_bias_rw_rad_per_s_per_sqrt_s**2
        q[self.sl_ba] = c.accel_bias_rw_m_per_s2_per_sqrt_s**2
        return np.diag(q * T / self.scales**2)

    def _check(self, kf: KalmanFilter, t: float) -> None:
        d = np.diag(kf.P)
        if not np.all(np.isfinite(kf.P)) or np.any(d <= 0.0):
            bad = [self.state_names[i] for i in np.nonzero(~np.isfinite(d) | (d <= 0.0))[0]]
            raise FilterDivergence(f"EKF diverged at t = {t:.3f} s: covariance of {', '.join(bad)} is not positive/finite")

    # ----------------------------------------------------------------------------------
    def run(self, imu: ImuData, measurements: list[aiding.Measurement], initial: NavState,
            regressors: np.ndarray | None = None, log_every: int = 1) -> EstimationResult:
        """Filter the record ``imu`` with ``measurements`` from ``initial``.

        ``regressors`` (N, 3, p) overrides the ones estimated from ``imu.dtheta`` (ablation
        with truth regressors). Raises ValueError for measurements out of time order or
        outside the record, :class:`FilterDivergence` if the filter diverges.
        """
        t_start = time.perf_counter()
        c = self.config
        dt = imu.dt
        N = imu.n_intervals
        group = CONING_SAMPLES[c.coning]
        times = np.array([m.t for m in measurements])
        if len(times) and np.any(np.diff(times) < 0.0):
            k = int(np.nonzero(np.diff(times) < 0.0)[0][0])
            raise ValueError(f"measurements out of time order at index {k + 1}: t = {times[k + 1]} s after {times[k]} s")
        if len(times) and (times[0] < imu.t[0] or times[-1] > imu.t[-1]):
            raise ValueError(f"measurement times [{times[0]}, {times[-1]}] s outside the IMU record [{imu.t[0]}, {imu.t[-1]}] s")
        if self.p:
            R = measured_regressors(c.dynamic_error, self.axes, imu.dtheta, dt) if regressors is None else regressors
            if R.shape != (N, 3, self.p):
                raise ValueError(f"regressors have shape {R.shape}, expected {(N, 3, self.p)}")
        else:
            R = np.zeros((N, 3, 0))

        kf = KalmanFilter(dim_x=self.n, dim_z=3)
        kf.x = np.zeros((self.n, 1))
        kf.P = self._initial_covariance()
        run = _Run(kf, Strapdown(initial, dt, self.earth, c.coning), np.zeros(3), np.zeros(3), np.zeros(3),
                   np.zeros((3, self.p)))
        k_end = N - (N % group)
        run.record(kf.P[:N_NAV, :N_NAV].copy())
        epochs = (np.floor((times - imu.t[0]) / dt / group + 1e-9).astype(int) * group).clip(0, k_end)
        for m, epoch in zip(measurements, epochs):
            self._propagate(run, imu, R, int(epoch))
            self._update(run, m)
        self._propagate(run, imu, R, k_end)
        return self._result(imu, run, time.perf_counter() - t_start)

    def _propagate(self, run: _Run, imu: ImuData, R: np.ndarray, target: int) -> None:
        """Strapdown and covariance propagation from ``run.k`` to the IMU epoch ``target``."""
        c, dt, group = self.config, imu.dt, CONING_SAMPLES[self.config.coning]
        cols = np.arange(N_NAV, self.n)
        while run.k < target:
            m_end = min(run.k + c.propagation_samples, target)
            sl = slice(run.k, m_end)
            dth, dvc = compensate(imu.dtheta[sl], imu.dv[sl], dt, run.b_g, run.b_a, run.s_g, run.K, R[sl])
            before = run.sd.state
            sol = run.sd.run(dth, dvc)
            # attitude during each coning group: the one at its start
            Cs = np.repeat(np.concatenate([before.C_nb[None], sol.C_nb[:-1]]), group, axis=0)
            f_n = np.einsum("nij,nj->ni", Cs, dvc / dt)
            A_phi, A_dv, A_dr = sensor_columns(Cs, f_n, dth, R[sl], dt, c.scale_factor, self.p > 0)
            T = (m_end - run.k) * dt
            mid = len(sol) // 2
            F = nav_error_matrix(self.earth, sol.pos[mid], sol.v_n[mid], sol.C_nb[mid],
                                 sol.C_nb[mid].T @ np.mean(f_n, axis=0))
            FT = F * T
            Phi = np.eye(self.n)
            Phi[:N_NAV, :N_NAV] += FT + 0.5 * FT @ FT
            Phi[0:3, cols] = A_phi * self.scales[cols]
            Phi[3:6, cols] = A_dv * self.scales[cols]
            Phi[6:9, cols] = A_dr * self.scales[cols]
            run.kf.predict(F=Phi, Q=self._process_noise(T))
            self._check(run.kf, float(sol.t[-1]))
            run.last_dtheta = dth[-1]
            run.last_acc = (sol.v_n[-1] - before.v_n) / T
            run.k = m_end
            run.record(run.kf.P[:N_NAV, :N_NAV].copy())

    def _update(self, run: _Run, m: aiding.Measurement) -> None:
        """Gate, update, feed back (module docstring)."""
        c, kf = self.config, run.kf
        st = run.sd.state
        dt = run.sd.dt
        dz, H_nav = aiding.predict(m, self.earth, st.pos, st.v_n, st.C_nb, run.last_dtheta / dt, run.last_acc,
                                   m.t - st.t)
        Rm = m.R.copy()
        if m.kind == "attitude" and c.gyro_quantum_rad > 0.0:
            Rm += np.eye(3) * c.gyro_quantum_rad**2 / 12.0  # the attitude carries one pulse of quantization
        H = np.zeros((3, self.n))
        H[:, :N_NAV] = H_nav
        S = H @ kf.P @ H.T + Rm
        q = float(dz @ np.linalg.solve(S, dz))
        if q > self._gate:
            run.rejected.append((m.t, m.kind, q))
            log.info("EKF: rejected %s measurement at t = %.4f s (NIS %.1f > gate %.1f)", m.kind, m.t, q, self._gate)
            run.consecutive += 1
            if run.consecutive >= c.max_consecutive_rejections:
                raise FilterDivergence(
                    f"EKF stopped at t = {m.t:.3f} s: {run.consecutive} consecutive measurements rejected by the "
                    f"innovation gate (last NIS {q:.3g} > {self._gate:.3g}); the navigation solution has drifted "
                    f"beyond what the covariance allows")
            return
        run.consecutive = 0
        run.nis[m.kind].append(q)
        kf.update(dz.reshape(3, 1), R=Rm, H=H)
        self._check(kf, m.t)
        # feedback: the true state is the estimate minus the estimated error; x returns to zero
        x = kf.x.ravel() * self.scales
        U, _, Vt = np.linalg.svd(rotvec_to_dcm(x[0:3]) @ st.C_nb)
        pos = E.ned_to_lla(-x[6:9], st.pos) if isinstance(self.earth, E.Wgs84) else st.pos - x[6:9]
        run.sd = Strapdown(NavState(st.t, pos, st.v_n - x[3:6], U @ Vt), dt, self.earth, c.coning)
        run.b_g = run.b_g + x[self.sl_bg]
        run.b_a = run.b_a + x[self.sl_ba]
        run.s_g = run.s_g + x[self.sl_sf] if c.scale_factor else run.s_g
        if self.p:
            run.K = run.K + x[self.sl_K].reshape(3, self.p)
            run.K_t.append(m.t)
            run.K_hist.append(run.K.copy())
            run.K_sigma.append(np.sqrt(np.diag(kf.P)[self.sl_K]).reshape(3, self.p) * STATE_SCALES["K"])
        kf.x = np.zeros((self.n, 1))
        run.idx.pop(), run.pos.pop(), run.v.pop(), run.C.pop(), run.P_nav.pop()
        run.record(kf.P[:N_NAV, :N_NAV].copy())

    def _result(self, imu: ImuData, run: _Run, wall: float) -> EstimationResult:
        idx = np.array(run.idx)
        errs: NavErrors = nav_errors(imu.t[idx], np.array(run.pos), np.array(run.v), np.array(run.C),
                                     imu.pos[idx], imu.v_n[idx], imu.C_nb[idx], self.earth)
        P_nav = np.array(run.P_nav)
        nees = np.einsum("ni,nij,nj->n", errs.phi_n, np.linalg.inv(P_nav[:, 0:3, 0:3]), errs.phi_n)
        P = run.kf.P * np.outer(self.scales, self.scales)
        sig = np.sqrt(np.diag(P))
        K_true = np.asarray(imu.K_true, dtype=float)
        if K_true.shape != (3, self.p):
            K_true = np.full((3, self.p), np.nan)
        return EstimationResult(
            method="ekf",
            state_names=self.state_names,
            nav_errors=errs,
            nav_sigma=np.sqrt(np.diagonal(P_nav, axis1=1, axis2=2)),
            K_hat=run.K,
            K_true=K_true,
            K_cov=P[self.sl_K, self.sl_K],
            K_history_t=np.array(run.K_t),
            K_history=np.array(run.K_hist).reshape(-1, 3, self.p),
            K_history_sigma=np.array(run.K_sigma).reshape(-1, 3, self.p),
            sensor_hat={"gyro_bias_rad_s": run.b_g, "accel_bias_m_s2": run.b_a, "gyro_scale_factor": run.s_g},
            sensor_sigma={"gyro_bias_rad_s": sig[self.sl_bg], "accel_bias_m_s2": sig[self.sl_ba],
                          "gyro_scale_factor": sig[self.sl_sf] if self.config.scale_factor else np.zeros(3)},
            nis={k: np.array(v) for k, v in run.nis.items()},
            nees_attitude=nees,
            rejected=run.rejected,
            wall_s=wall,
        )
