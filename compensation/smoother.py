"""Batch smoother (gtsam): navigation states, IMU biases, the gyro error matrix (scale factors,
axis misalignments) and the dynamic-error coefficients K over a whole record — the reference
estimate for the EKF.

Variables: one 15-dim keyframe variable ``X(i) = [C_nb, v_n, pos, b_g, b_a]`` every
``keyframe_interval_s`` (tangent ``[phi_n, dv_n, dr_n, db_g, db_a]``, conventions of
:mod:`compensation.ins_error_model`), and one constant sensor variable ``S = [M_ij, K (3p)]``:
the entries of the gyro error matrix ``M`` that ``gyro_errors`` selects (as the EKF's,
:data:`compensation.ekf.GYRO_ERRORS`: ``"scale_factor"`` the diagonal, ``"full"`` plus the six
axis misalignments, ``"none"``; compensator ``(I + M)^-1 (dtheta - b_g dt - R K)``,
:func:`compensation.ekf.compensate`) and the identifiable set of the configured
dynamic-error model.

Factors (:mod:`compensation._smoother_factors`):

- between consecutive keyframes, the preintegrated IMU factor (:mod:`compensation._smoother_preint`,
  Forster et al. 2017, with the Earth rate, transport rate and Coriolis of WGS-84 NED) whose
  sensor Jacobians are accumulated sample by sample with the time-varying regressors, and the
  bias random walk ``b_j - b_i ~ N(0, q T)``;
- aiding measurements (:mod:`compensation.aiding`: GNSS position with lever arm, GNSS velocity,
  attitude reference, zero velocity) on the state at their IMU epoch, reached from the
  preceding keyframe by a partial preintegration, with the model and Jacobian of
  :func:`aiding.predict`. The body rate those models use (lever-arm velocity, the carry
  from the epoch to the measurement time) is the compensated rate *at the measurement
  time*, interpolated from the window of increments around it (:mod:`compensation.body_rate`)
  with the current ``b_g, M, K``; its sensor Jacobian (the gyro output carries the dynamic
  error ``K1 omega''``, a source of K information through a lever arm) enters the rows as
  ``J_w G_w`` (:func:`aiding.rate_jacobian`, :func:`_smoother_factors.body_rates`) and its
  quantization and angle-random-walk noise as ``var_w J_w J_w^T`` in ``R``;
- priors on ``X(0)`` and ``S`` with the sigmas of the EKF's initial covariance
  (:meth:`SmootherConfig.from_ekf`).

Quantization. The keyframe attitude and velocity are the *integrated* ones, which carry the
gyro and accelerometer quantization error of that instant (bounded, because the sensors carry
their pulse remainders); the preintegration between keyframes then has no quantization
noise, and each attitude measurement carries ``q_g^2/12`` and each velocity measurement
``q_a^2/12`` per axis on top of its own noise (uniform quantization error, one pulse ``q``).
With estimated regressors the compensator also injects the regressors' own quantization
noise, ``K n_w1`` (:func:`compensation.regressors.w1_noise_variance`; 0.16" per gyro at 1 kHz
with K1 = 1.75e-7 s^2, 5% of ``q^2/12``): each attitude measurement carries ``var(w1) sum_q
K_jq^2`` per gyro axis ``j`` as well, with ``K`` held at its value at the start of each
Gauss-Newton run (as the EKF's ``_injected_attitude_cov``). The reported attitude/velocity
sigmas against truth include the same terms.

White remainders are a moment match, right when the readout renews the remainder every
interval: the dither-subtracted readout (``triad.gyro_readout = "randomised"``,
:mod:`ins_sim.sensors.gyro_model`, as the physics gyro's ``pickoff_subtraction`` stripping)
gives chi2/dof 0.97 on ``lab-calibration`` (10 seeds). The counts of whole dither
periods (``"carried"``, the shipped scenarios) keep the remainder while the angle stands
still. A still or slowly turning gyro's remainder is then a sawtooth, and under a *periodic*
excitation sampled by commensurate aiding epochs (integer-Hz tones, period 1 s, 100 Hz
reference) a vibrating gyro's remainders repeat from period to period, decorrelated only by
angle random walk and by the Earth-rate drift per period: the least squares K1 error from
the remainders alone, over random initial remainders, is 0.56 / 2.69 / 0.51 of the white
prediction for x / y / z (y sees no Earth rate: its pattern repeats for ~15 s; x, z drift
0.44 pulse per period, anti-correlating successive periods) and 0.97 / 0.99 / 1.12 with the
tone frequencies scaled by ``1 + 1/sqrt(1000)`` (the period then no multiple of the
reference interval; ``lab-calibration``'s tones are off integer Hz since). A still gyro
with no Earth rate (y, east, on ``lab-calibration``) emits no pulse for seconds: its output
is flat, so its integrated angle error stays constant until a pulse boundary is crossed
(its angle random walk and remainder change together), where the model has angle-random-
walk process noise plus white ``q^2/12``: its whitened attitude residuals have mean square
0.64 / 0.77 in its still segments (1.0 on the vibrating and Earth-rate axes), and chi2/dof
is 0.85: conservative, with K's spread across seeds matching its sigma
(``tests/test_smoother.py``: ``test_lab_calibration_chi2_matches_dof_with_white_remainders``,
``test_lab_calibration_spread_matches_sigma``). Two Gaussian models of the carried
remainders' correlation were tried and left out: the prior sawtooth correlation was
over-confident (chi2/dof up to 1.9: the pulses the output emits tell where a boundary was
crossed, the prior does not), and chains between pulses with an unknown drift, one keyframe
at a time, moved the deficit to the Earth-rate axes (mean square 0.57).

Solver. Gauss-Newton driven from Python: every iteration re-preintegrates the whole record
with the current biases, gyro error matrix and K (numba, linear in the record length), linearises
every factor in numpy, builds a ``gtsam.GaussianFactorGraph`` of whitened
``gtsam.JacobianFactor`` s and solves it by sequential QR elimination (``gtsam.EliminateQR``;
Cholesky fails on these stiff graphs) in the chain ordering ``X(0) .. X(M), S`` (each
conditional holds one keyframe and its parents ``{X(i+1), S}``: linear cost). A step that
raises the cost is halved; the iterations stop when the cost falls by less than
``rel_tolerance`` or the linearised cost at the Gauss-Newton step predicts no more than that.
The preintegration noise covariance is computed once, at the initial estimate (it depends
on the estimate only through small changes of ``dR`` and of the compensated increments). Marginal covariances of ``S`` and of each keyframe come from the
same QR factors (:mod:`compensation._smoother_marginals`; gtsam's ``marginalCovariance``
re-eliminates with Cholesky and fails on these graphs). Variables are scaled internally
(:data:`SCALES`) so that the whitened Jacobian columns are of similar size.

Measured regressors. The gyro output carries the dynamic error itself, so regressors from
the raw output overstate ``omega_dot`` by ``1 + |K1| W^2`` for a tone (28% at 20 Hz with K
x100) and bias K by as much. After the first solution, for the gyros whose K1 it determined
to 10% (with the physical sign), the regressors are the fixed point ``R = r(y - R K)`` of the
output ``y`` (:func:`compensation.fixed_point.compensated_regressors`, exact for the rigid
model), and the compensated increments, which move with K by the sensitivity form
``R_eff`` (``R / (1 + |K1| W^2)`` for a tone), are linearised about that ``K*``:
``y - R K* - R_eff (K - K*) = (y - (R - R_eff) K*) - R_eff K``, which the factors see as
increments and regressors. Solve and recompute alternate until K moves by less than 0.05
sigma (:data:`MAX_REGRESSOR_PASSES`). (A single recompute from the first solution left its
error ``d`` as ``|K1| W^2 d`` in the second, and using ``R`` instead of ``R_eff`` overstates the
information on K by ``(1 + |K1| W^2)^2``: over seeds the K1 errors were 1.6 times those with
truth regressors at the same reported sigma.)

Record edges. Estimated regressors need ``L = FIR_HALF_LENGTH`` samples either side
(:func:`compensation.regressors.rate_derivatives` holds the nearest interior value at a
record's ends), so the dynamic error of the first and last ``L`` intervals is not
compensated. The rigid error telescopes: over the first ``L`` intervals it is ``K (w1(t_L) -
w1(t_0))``, a rotation of everything after ``t_L`` against the first keyframe whose size
needs the record's unmeasured ``omega_dot(t_0)``. With the first keyframe's prior at the
initial state this left a constant attitude offset (-470 urad about x on a sculling x100
record) that the prior and the aiding fought over: the smoothed attitude was worse than the
EKF's. The smoother therefore estimates one *edge rotation* per gyro, a sensor column spread
evenly over the first ``L`` intervals (so the preintegration carries it exactly like K), with
prior sigma ``sigma_K0`` times the RMS over the record of the regressors' sum over ``L``
intervals (what ``K (w1(t_L) - w1(t_0))`` can be a priori; a floor of
:data:`EDGE_SIGMA_FLOOR_RAD` for a still record); the first keyframe keeps its prior. At the
other end the keyframes stop ``L`` intervals before the record's end and measurements after
that are rejected (``rejected``, NIS NaN, as the EKF does): those states are not
compensated, and no measurement constrains them. (Runner records carry
``MARGIN_INTERVALS`` of IMU data past the last measurement, so nothing is lost.) With
truth regressors (``regressors=``) neither applies.

Output: :class:`compensation.results.EstimationResult` with ``method="smoother"``: errors of the
smoothed keyframes against the truth in ``imu`` and their sigmas, ``K_hat`` with covariance,
the final cost ``chi2`` (sum of squared whitened residuals) and its degrees of freedom
``dof = rows - variables``, and ``nis[kind]`` the *post-fit* normalised residual square
``r_k^T R_k^-1 r_k`` of each measurement at the solution. Unlike the EKF's innovations these
are residuals of a fit that used the measurement: with the whitened Jacobian ``A`` of the
whole graph, the residual is ``(I - A (A^T A)^-1 A^T) n``, so
``E[nis_k] = dim_k - tr(A_k (A^T A)^-1 A_k^T)`` (the measurement's influence, its share of
the estimated variables; the influences of all rows sum to the number of variables). With
many measurements per estimated state the mean per kind is slightly below its dimension 3.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import gtsam
import numpy as np

from ins_sim.core import earth as E
from ins_sim.core.imu_data import ImuData
from ins_sim.core.metrics import nav_errors, position_error_n
from ins_sim.core.nav_state import NavState
from ins_sim.core.rotations import attitude_error_n, rotvec_to_dcm
from ins_sim.sensors.dynamic_error import IDENTIFIABLE_NAMES
from ins_sim.sensors.geometry import NOMINAL_GYRO_AXES

from . import aiding, body_rate
from ._smoother_factors import body_rates, imu_factors, imu_predict, measurement_factors, retract_position
from ._smoother_marginals import chain_marginals
from ._smoother_preint import preintegrate
from .ekf import GYRO_ERRORS, EkfConfig, check_flexible_bending, gyro_matrix_sigma, k_prior_sigma, per_axis_sigma
from .fixed_point import compensated_regressors
from .regressors import FIR_HALF_LENGTH, measured_regressors, w1_noise_variance
from .results import EstimationResult

#: Solve / recompute passes of the regressor fixed point (measured regressors).
MAX_REGRESSOR_PASSES = 4

#: Internal scale of each tangent component (variable = physical value / scale).
SCALES = {"phi": 1e-6, "v": 1e-4, "r": 1e-2, "b_g": 1e-9, "b_a": 1e-5, "M": 1e-6, "K": 1e-9, "edge": 1e-6}

#: Floor of the edge rotations' prior sigma (rad), for records without dynamics.
EDGE_SIGMA_FLOOR_RAD = 1e-9


@dataclass(frozen=True)
class SmootherConfig:
    """Smoother design (SI units). ``dynamic_error``: ``None`` (no K) or a model kind; its
    identifiable set is estimated. ``gyro_errors``: the estimated entries of the gyro error
    matrix, as :class:`compensation.ekf.EkfConfig` (priors ``sigma_gyro_matrix0``). Prior
    sigmas mirror :class:`compensation.ekf.EkfConfig`, the K prior included
    (:func:`compensation.ekf.k_prior_sigma`: ``sigma_K0_cross_s2`` for the rigid model's K2, K3,
    ``flexible_bending`` for the flexible models' coefficients after K1)."""

    dynamic_error: str | None = "rigid"
    gyro_errors: str = "scale_factor"
    keyframe_interval_s: float = 1.0
    coning: bool = True
    sigma_attitude0_rad: float = 1e-4
    sigma_velocity0_m_per_s: float = 0.01
    sigma_position0_m: float = 0.1
    sigma_gyro_bias0_rad_per_s: float = 1e-7
    sigma_accel_bias0_m_per_s2: float | tuple[float, float, float] = 1e-3
    sigma_gyro_matrix0: float | tuple = 1e-4
    sigma_K0_s2: float = 1e-6
    sigma_K0_cross_s2: float | None = None
    flexible_bending: tuple[float, float] | None = None
    arw_rad_per_sqrt_s: float = 1e-6
    vrw_m_per_s_per_sqrt_s: float = 1e-4
    gyro_bias_rw_rad_per_s_per_sqrt_s: float = 1e-11
    accel_bias_rw_m_per_s2_per_sqrt_s: float = 1e-7
    gyro_quantum_rad: float = 0.0
    accel_quantum_m_per_s: float = 0.0
    max_iterations: int = 15
    rel_tolerance: float = 1e-7
    gyro_axes_b: tuple = NOMINAL_GYRO_AXES

    def __post_init__(self) -> None:
        if self.dynamic_error is not None and self.dynamic_error not in IDENTIFIABLE_NAMES:
            raise ValueError(
                f"SmootherConfig.dynamic_error = {self.dynamic_error!r}: allowed None or "
                f"{', '.join(IDENTIFIABLE_NAMES)}"
            )
        if self.gyro_errors not in GYRO_ERRORS:
            raise ValueError(f"SmootherConfig.gyro_errors = {self.gyro_errors!r}: allowed {', '.join(GYRO_ERRORS)}")
        if not (np.isfinite(self.keyframe_interval_s) and 0.0 < self.keyframe_interval_s <= 10.0):
            raise ValueError(f"SmootherConfig.keyframe_interval_s = {self.keyframe_interval_s!r}: must be in (0, 10] s")
        object.__setattr__(
            self,
            "sigma_accel_bias0_m_per_s2",
            per_axis_sigma("SmootherConfig", "sigma_accel_bias0_m_per_s2", self.sigma_accel_bias0_m_per_s2),
        )
        gyro_matrix_sigma("SmootherConfig", self.sigma_gyro_matrix0, ())
        for name in (
            "sigma_attitude0_rad",
            "sigma_velocity0_m_per_s",
            "sigma_position0_m",
            "sigma_gyro_bias0_rad_per_s",
            "sigma_K0_s2",
            "arw_rad_per_sqrt_s",
            "vrw_m_per_s_per_sqrt_s",
            "gyro_bias_rw_rad_per_s_per_sqrt_s",
            "accel_bias_rw_m_per_s2_per_sqrt_s",
        ):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0.0):
                raise ValueError(
                    f"SmootherConfig.{name} = {v!r}: must be finite and > 0 (the factors are whitened by it)"
                )
        if self.sigma_K0_cross_s2 is not None and not (
            np.isfinite(self.sigma_K0_cross_s2) and self.sigma_K0_cross_s2 > 0.0
        ):
            raise ValueError(
                f"SmootherConfig.sigma_K0_cross_s2 = {self.sigma_K0_cross_s2!r}: must be finite and > 0, or None"
            )
        check_flexible_bending("SmootherConfig", self.flexible_bending)
        for name in ("gyro_quantum_rad", "accel_quantum_m_per_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0.0):
                raise ValueError(f"SmootherConfig.{name} = {v!r}: must be finite and >= 0")
        if not (isinstance(self.max_iterations, int) and 1 <= self.max_iterations <= 100):
            raise ValueError(f"SmootherConfig.max_iterations = {self.max_iterations!r}: must be an integer in [1, 100]")
        if not 0.0 < self.rel_tolerance < 1.0:
            raise ValueError(f"SmootherConfig.rel_tolerance = {self.rel_tolerance!r}: must be in (0, 1)")

    @classmethod
    def from_ekf(cls, ekf: EkfConfig, **overrides) -> SmootherConfig:
        """The same priors, noise densities, model and gyro axes as an EKF design."""
        names = (
            "dynamic_error",
            "gyro_errors",
            "sigma_attitude0_rad",
            "sigma_velocity0_m_per_s",
            "sigma_position0_m",
            "sigma_gyro_bias0_rad_per_s",
            "sigma_accel_bias0_m_per_s2",
            "sigma_gyro_matrix0",
            "sigma_K0_s2",
            "sigma_K0_cross_s2",
            "flexible_bending",
            "arw_rad_per_sqrt_s",
            "vrw_m_per_s_per_sqrt_s",
            "gyro_bias_rw_rad_per_s_per_sqrt_s",
            "accel_bias_rw_m_per_s2_per_sqrt_s",
            "gyro_quantum_rad",
            "gyro_axes_b",
        )
        return cls(**{**{n: getattr(ekf, n) for n in names}, **overrides})


@dataclass
class _State:
    """The current estimate: keyframes (M+1) and the constant sensor parameters (``m`` the
    estimated entries of the gyro error matrix, in the order of ``m_pairs``)."""

    pos: np.ndarray
    v: np.ndarray
    C: np.ndarray
    bg: np.ndarray
    ba: np.ndarray
    m: np.ndarray
    K: np.ndarray

    def copy(self) -> _State:
        return _State(*(x.copy() for x in (self.pos, self.v, self.C, self.bg, self.ba, self.m, self.K)))


@dataclass
class _Linear:
    """One linearisation: the gtsam graph, its cost and row count, the whitened aiding
    residuals (one row per measurement, in measurement order)."""

    graph: gtsam.GaussianFactorGraph
    cost: float
    rows: int
    meas_r: np.ndarray


def _X(i: int) -> int:
    return gtsam.symbol("x", i)


_S = gtsam.symbol("s", 0)


class BatchSmoother:
    """The batch smoother (module docstring). ``run`` processes one record."""

    def __init__(self, config: SmootherConfig, earth: E.EarthModel):
        self.config = config
        self.earth = earth
        self.kind = config.dynamic_error
        self.p = 0 if self.kind is None else len(IDENTIFIABLE_NAMES[self.kind])
        self.m_pairs = np.array(GYRO_ERRORS[config.gyro_errors], dtype=np.int64).reshape(-1, 2)
        self.n_m = len(self.m_pairs)
        self.axes = np.asarray(config.gyro_axes_b, dtype=float)
        self.x_scale = np.repeat([SCALES["phi"], SCALES["v"], SCALES["r"], SCALES["b_g"], SCALES["b_a"]], 3)
        self._set_edges(0)
        names = [f"M_{'xyz'[i]}{'xyz'[j]}" for i, j in self.m_pairs]
        if self.p:
            names += [f"{k}_{a}" for a in "xyz" for k in IDENTIFIABLE_NAMES[self.kind]]
        self.sensor_names = tuple(names)

    # ------------------------------------------------------------------ setup
    def _set_edges(self, n_edge: int) -> None:
        """Sensor columns per gyro: the ``p`` coefficients, then ``n_edge`` edge rotations
        (module docstring, record edges); ``pi`` columns in all, gyro-major in ``S``."""
        self.n_edge = n_edge
        self.pi = self.p + n_edge
        self.n_s = self.n_m + 3 * self.pi
        per_gyro = np.concatenate([np.full(self.p, SCALES["K"]), np.full(n_edge, SCALES["edge"])])
        self.s_scale = np.concatenate([np.full(self.n_m, SCALES["M"]), np.tile(per_gyro, 3)])
        #: indices in ``S`` of the coefficients K (gyro-major), without the edge columns
        self._k_idx = self.n_m + (np.arange(3)[:, None] * self.pi + np.arange(self.p)[None, :]).ravel()

    def _edge_regressors(self, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The start-edge column ``(N, 3, 1)`` (a rotation spread evenly over the first
        ``FIR_HALF_LENGTH`` intervals) and its prior sigma per gyro ``(3, 1)``: the K prior
        times the RMS over the record of the regressors' sum over as many intervals (module
        docstring, record edges)."""
        N, L = len(R), FIR_HALF_LENGTH
        E_ = np.zeros((N, 3, 1))
        E_[:L, :, 0] = 1.0 / L
        P = np.concatenate([np.zeros((1, 3, self.p)), np.cumsum(R, axis=0)])
        ms = np.mean((P[L:] - P[:-L]) ** 2, axis=0)  # (3, p)
        sig_k = k_prior_sigma(
            self.kind, self.config.sigma_K0_s2, self.config.sigma_K0_cross_s2, self.config.flexible_bending
        )
        return E_, np.sqrt(ms @ sig_k**2 + EDGE_SIGMA_FLOOR_RAD**2)[:, None]

    def _keyframes(self, n: int, dt: float) -> np.ndarray:
        step = max(1, round(self.config.keyframe_interval_s / dt))
        kf = np.arange(0, n + 1, step)
        if kf[-1] != n:
            kf = np.append(kf, n) if n - kf[-1] >= max(1, step // 2) or len(kf) == 1 else np.append(kf[:-1], n)
        return kf

    def _queries(self, kf: np.ndarray, meas: list[aiding.Measurement], t0: float, dt: float, n: int):
        M = len(kf) - 1
        k_m = np.array([int(np.floor((m.t - t0) / dt + 1e-9)) for m in meas], dtype=np.int64).clip(0, n)
        i_m = (np.searchsorted(kf, k_m, side="right") - 1).clip(0, M - 1)
        q_idx = np.concatenate([kf[1:], k_m]).astype(np.int64)
        q_int = np.concatenate([np.arange(M), i_m]).astype(np.int64)
        order = np.lexsort((q_idx, q_int))
        where = np.empty(len(order), dtype=np.int64)
        where[order] = np.arange(len(order))
        return q_idx[order], q_int[order], where[:M], where[M:], k_m, i_m

    # ------------------------------------------------------------------ one linearisation
    def gyro_matrix(self, m: np.ndarray) -> np.ndarray:
        """The 3x3 gyro error matrix with the estimated entries ``m`` (order of ``m_pairs``)."""
        out = np.zeros((3, 3))
        if self.n_m:
            out[self.m_pairs[:, 0], self.m_pairs[:, 1]] = m
        return out

    def _preintegrate(self, st: _State, with_cov: bool):
        c = self.config
        dt = self._dt
        K = st.K if self.pi else np.zeros((3, 0))
        return preintegrate(
            self._dtheta,
            self._dv,
            dt,
            self._R,
            self._kf,
            st.bg[:-1],
            st.ba[:-1],
            self.gyro_matrix(st.m),
            self.m_pairs,
            K,
            self._q_idx,
            self._q_int,
            c.arw_rad_per_sqrt_s**2 * dt,
            c.vrw_m_per_s_per_sqrt_s**2 * dt,
            with_cov,
            c.coning,
        )

    def _linearise(self, st: _State, pre) -> _Linear:
        c = self.config
        dR, dV, dP, V1, P1, J, S = pre
        e = self._imu_q
        if self._S_cov is None:
            self._S_cov = S[e].copy()
        imu_pre = (dR[e], dV[e], dP[e], V1[e], P1[e], J[e], self._S_cov)
        sig_rw = np.concatenate(
            [np.full(3, c.gyro_bias_rw_rad_per_s_per_sqrt_s), np.full(3, c.accel_bias_rw_m_per_s2_per_sqrt_s)]
        )
        Ai, Aj, As, r, Bi, Bj = imu_factors(self.earth, st.pos, st.v, st.C, self._T, imu_pre, sig_rw)
        b = np.concatenate([st.bg, st.ba], axis=1)
        rb = (b[1:] - b[:-1]) / (sig_rw[None, :] * np.sqrt(self._T)[:, None])
        xs, ss = self.x_scale, self.s_scale
        graph = gtsam.GaussianFactorGraph()
        cost = float(np.sum(r**2) + np.sum(rb**2))
        rows = 15 * len(self._T)
        M = len(self._T)
        zero_s = np.zeros((6, self.n_s))
        for i in range(M):
            A1 = np.concatenate([Ai[i], Bi[i]]) * xs
            A2 = np.concatenate([Aj[i], Bj[i]]) * xs
            rr = np.concatenate([r[i], rb[i]])
            if self.n_s:
                A3 = np.concatenate([As[i], zero_s]) * ss
                graph.add(gtsam.JacobianFactor(_X(i), A1, _X(i + 1), A2, _S, A3, -rr, self._unit[15]))
            else:
                graph.add(gtsam.JacobianFactor(_X(i), A1, _X(i + 1), A2, -rr, self._unit[15]))
        # aiding, vectorised per kind, then one factor per keyframe
        n_meas = len(self._meas)
        rm = np.zeros((0, 3))
        if n_meas:
            Ax = np.empty((n_meas, 3, 15))
            Am = np.empty((n_meas, 3, self.n_s))
            rm = np.empty((n_meas, 3))
            Mg = self.gyro_matrix(st.m)
            for kind, g in self._by_kind.items():
                q, i, k = self._meas_q[g["idx"]], self._i_m[g["idx"]], np.minimum(self._k_m[g["idx"]], self._N - 1)
                K = st.K if self.pi else np.zeros((3, 0))
                w = g["window"]
                w_b, G_w = body_rates(self._dtheta[w], self._R[w], g["taps"], self._dt, st.bg[i], Mg, self.m_pairs, K)
                f_b = self._dv[k] / self._dt - st.ba[i]
                ax, am, r_ = measurement_factors(
                    kind,
                    self.earth,
                    g["z"],
                    g["R"],
                    g["lever"],
                    g["dt_m"],
                    st.pos[i],
                    st.v[i],
                    st.C[i],
                    (dR[q], dV[q], dP[q], V1[q], P1[q], J[q]),
                    g["tau"],
                    w_b,
                    G_w,
                    g["var_w"],
                    f_b,
                )
                Ax[g["idx"]], Am[g["idx"]], rm[g["idx"]] = ax, am, r_
            cost += float(np.sum(rm**2))
            rows += 3 * n_meas
            order, starts = self._meas_order, self._meas_starts
            for a, b in itertools.pairwise(starts):
                sel = order[a:b]
                i = int(self._i_m[sel[0]])
                A1 = (Ax[sel] * xs).reshape(-1, 15)
                rr = rm[sel].reshape(-1)
                model = gtsam.noiseModel.Unit.Create(len(rr))
                if self.n_s:
                    graph.add(gtsam.JacobianFactor(_X(i), A1, _S, (Am[sel] * ss).reshape(-1, self.n_s), -rr, model))
                else:
                    graph.add(gtsam.JacobianFactor(_X(i), A1, -rr, model))
        # priors
        r0 = (
            np.concatenate(
                [
                    attitude_error_n(st.C[0], self._init.C_nb),
                    st.v[0] - self._init.v_n,
                    position_error_n(st.pos[0], self._init.pos, self.earth),
                    st.bg[0],
                    st.ba[0],
                ]
            )
            / self._sig_x0
        )
        graph.add(gtsam.JacobianFactor(_X(0), np.diag(xs / self._sig_x0), -r0, self._unit[15]))
        cost += float(r0 @ r0)
        rows += 15
        if self.n_s:
            s_now = np.concatenate([st.m, st.K.ravel()])
            rs = s_now / self._sig_s0
            graph.add(gtsam.JacobianFactor(_S, np.diag(ss / self._sig_s0), -rs, self._unit[self.n_s]))
            cost += float(rs @ rs)
            rows += self.n_s
        return _Linear(graph, cost, rows, rm)

    def _solve(self, lin: _Linear):
        bn = lin.graph.eliminateSequential(self._ordering, gtsam.EliminateQR)
        return bn, bn.optimize()

    def _retract(self, st: _State, delta: gtsam.VectorValues, step: float) -> _State:
        M1 = len(st.pos)
        d = np.stack([delta.at(_X(i)) for i in range(M1)]) * self.x_scale * step
        out = st.copy()
        out.C = rotvec_to_dcm(-d[:, 0:3]) @ st.C
        U, _, Vt = np.linalg.svd(out.C)
        out.C = U @ Vt
        out.v = st.v + d[:, 3:6]
        out.pos = retract_position(self.earth, st.pos, d[:, 6:9])
        out.bg = st.bg + d[:, 9:12]
        out.ba = st.ba + d[:, 12:15]
        if self.n_s:
            ds = delta.at(_S) * self.s_scale * step
            out.m = st.m + ds[: self.n_m]
            if self.pi:
                out.K = st.K + ds[self.n_m :].reshape(3, self.pi)
        return out

    def _gauss_newton(self, st: _State) -> tuple[_State, _Linear, list[float]]:
        """Gauss-Newton with step halving from ``st`` to convergence (``rel_tolerance``)."""
        c = self.config
        pre = self._preintegrate(st, with_cov=self._S_cov is None)
        lin = self._linearise(st, pre)
        history = [lin.cost]
        for _ in range(c.max_iterations):
            _bt, delta = self._solve(lin)
            # converged when the linear model itself predicts no decrease worth a step (gtsam's
            # error is half the squared whitened residual); a line search there only halves
            # down to numerical noise
            if lin.cost - 2.0 * lin.graph.error(delta) <= c.rel_tolerance * max(lin.cost, 1.0):
                break
            step = 1.0
            while True:
                cand = self._retract(st, delta, step)
                pre_c = self._preintegrate(cand, with_cov=False)
                lin_c = self._linearise(cand, pre_c)
                if lin_c.cost <= lin.cost or step < 1e-3:
                    break
                step *= 0.5
            converged = lin.cost - lin_c.cost <= c.rel_tolerance * max(lin.cost, 1.0)
            st, pre, lin = cand, pre_c, lin_c
            history.append(lin.cost)
            if converged:
                break
        return st, lin, history

    # ------------------------------------------------------------------ public
    def run(
        self,
        imu: ImuData,
        measurements: list[aiding.Measurement],
        initial: NavState,
        regressors: np.ndarray | None = None,
    ) -> EstimationResult:
        """Smooth the record ``imu`` with ``measurements``; ``initial`` is the prior mean of the
        first keyframe (the sensor priors are zero-mean). ``regressors`` (N, 3, p) overrides
        the ones estimated from ``imu.dtheta_b`` (ablation with truth regressors). With estimated
        regressors ``sensor_hat`` / ``sensor_sigma`` carry ``"edge_rotation_rad"`` (3,) and
        the measurements after the last keyframe are listed in ``rejected`` (module docstring,
        record edges)."""
        t_start = time.perf_counter()
        c = self.config
        dt, N = imu.dt, imu.n_intervals
        times = np.array([m.t for m in measurements])
        if len(times) and (times.min() < imu.t[0] or times.max() > imu.t[-1]):
            raise ValueError(
                f"measurement times [{times.min()}, {times.max()}] s outside the IMU record [{imu.t[0]}, {imu.t[-1]}] s"
            )
        if abs(initial.t - imu.t[0]) > 1e-9:
            raise ValueError(f"initial.t = {initial.t} s must be the first IMU time {imu.t[0]} s")
        self._dt, self._N, self._t = dt, N, imu.t
        self._dtheta = np.ascontiguousarray(imu.dtheta_b, dtype=float)
        self._dv = np.ascontiguousarray(imu.dv_b, dtype=float)
        if self.p:
            R = measured_regressors(self.kind, self.axes, imu.dtheta_b, dt) if regressors is None else regressors
            if R.shape != (N, 3, self.p):
                raise ValueError(f"regressors have shape {R.shape}, expected {(N, 3, self.p)}")
        else:
            R = np.zeros((N, 3, 0))
        if self.p and regressors is None:  # estimated regressors: edge rotations (module docstring)
            R_edge, sig_edge = self._edge_regressors(R)
            self._set_edges(1)
            R = np.concatenate([R, R_edge], axis=2)
        else:
            R_edge, sig_edge = np.zeros((N, 3, 0)), np.zeros((3, 0))
            self._set_edges(0)
        self._R = np.ascontiguousarray(R, dtype=float)
        # estimated regressors are held over the last FIR_HALF_LENGTH intervals: the keyframes
        # end before them and later measurements are rejected (module docstring, record edges)
        n_est = N - FIR_HALF_LENGTH if self.n_edge else N
        self._kf = self._keyframes(n_est, dt).astype(np.int64)
        M = len(self._kf) - 1
        self._T = np.diff(self._kf) * dt
        t_end = imu.t[n_est] + 1e-9 * dt
        self._meas = [m for m in measurements if m.t <= t_end]
        self._rejected = [(m.t, m.kind, float("nan")) for m in measurements if m.t > t_end]
        self._q_idx, self._q_int, self._imu_q, self._meas_q, self._k_m, self._i_m = self._queries(
            self._kf, self._meas, imu.t[0], dt, N
        )
        self._extra = {
            "attitude": c.gyro_quantum_rad**2 / 12.0,
            "gnss_velocity": c.accel_quantum_m_per_s**2 / 12.0,
            "zupt": c.accel_quantum_m_per_s**2 / 12.0,
            "gnss_position": 0.0,
        }
        self._by_kind = {}
        for kind in aiding.KINDS:
            idx = np.array([n for n, m in enumerate(self._meas) if m.kind == kind], dtype=np.int64)
            if len(idx) == 0:
                continue
            ms = [self._meas[n] for n in idx]
            # attitude: carried from the IMU epoch at or before its time by the mean rate since
            # then (the angle turned), not by the rate at its time
            since = self._k_m[idx] if kind == "attitude" else None
            first, taps, skip = self._rate_windows(np.array([m.t for m in ms]), imu.t[0], dt, N, since)
            window = first[:, None] + np.arange(taps.shape[1])
            self._by_kind[kind] = {
                "window": window,
                "taps": taps,
                "var_w": np.array(
                    [
                        body_rate.noise_variance(a, dt, c.gyro_quantum_rad, c.arw_rad_per_sqrt_s, sk)
                        for a, sk in zip(taps, skip)
                    ]
                ),
                "idx": idx,
                "z": np.array([m.z for m in ms], dtype=float),
                "R0": np.array([m.R for m in ms], dtype=float) + np.eye(3) * self._extra[kind],
                "lever": np.array([m.lever_arm_b for m in ms], dtype=float),
                "dt_m": np.array([m.t for m in ms]) - imu.t[self._k_m[idx]],
                "tau": (self._k_m[idx] - self._kf[self._i_m[idx]]) * dt,
            }
        self._meas_order = np.argsort(self._i_m, kind="stable")
        im_sorted = self._i_m[self._meas_order]
        self._meas_starts = (
            np.concatenate([[0], np.nonzero(np.diff(im_sorted))[0] + 1, [len(im_sorted)]])
            if len(im_sorted)
            else np.zeros(1, dtype=np.int64)
        )
        self._unit = {n: gtsam.noiseModel.Unit.Create(n) for n in (15, self.n_s) if n}
        self._sig_x0 = np.concatenate(
            [
                np.repeat(
                    [
                        c.sigma_attitude0_rad,
                        c.sigma_velocity0_m_per_s,
                        c.sigma_position0_m,
                        c.sigma_gyro_bias0_rad_per_s,
                    ],
                    3,
                ),
                c.sigma_accel_bias0_m_per_s2,
            ]
        )
        sig_k = np.tile(k_prior_sigma(self.kind, c.sigma_K0_s2, c.sigma_K0_cross_s2, c.flexible_bending), (3, 1))
        self._sig_s0 = np.concatenate(
            [
                gyro_matrix_sigma("SmootherConfig", c.sigma_gyro_matrix0, self.m_pairs),
                np.hstack([sig_k, sig_edge]).ravel(),
            ]
        )
        self._init = initial
        self._S_cov = None
        ordering = gtsam.Ordering()
        for i in range(M + 1):
            ordering.push_back(_X(i))
        if self.n_s:
            ordering.push_back(_S)
        self._ordering = ordering

        st = self._initial_state(initial, M)
        self._w1_var = w1_noise_variance(dt, c.gyro_quantum_rad, c.arw_rad_per_sqrt_s) if self.n_edge else 0.0
        self._set_injected(st.K)
        st, lin, history = self._gauss_newton(st)
        if self.p and regressors is None:
            # regressors of the output compensated for its own dynamic error (module docstring)
            for _ in range(MAX_REGRESSOR_PASSES):
                bt, _ = self._solve(lin)
                sig = self._result(imu, st, lin, bt, 0.0).K_sigma
                K_now = st.K[:, : self.p]
                det = (sig[:, 0] < 0.1 * np.abs(K_now[:, 0])) & (K_now[:, 0] < 0.0)
                K_use = np.where(det[:, None], K_now, 0.0)
                if not np.any(K_use):
                    break
                R_fix, R_eff = compensated_regressors(self.kind, self.axes, imu.dtheta_b, dt, K_use)
                self._dtheta = np.ascontiguousarray(imu.dtheta_b - np.einsum("njp,jp->nj", R_fix - R_eff, K_use))
                self._R = np.ascontiguousarray(np.concatenate([R_eff, R_edge], axis=2))
                K_before = K_now.copy()
                self._set_injected(st.K)
                st, lin, more = self._gauss_newton(st)
                history += more
                if np.all(np.abs(st.K[:, : self.p] - K_before) < 0.05 * sig):
                    break
        bt, _ = self._solve(lin)
        #: Diagnostics of the last run: cost per iteration, final linear graph and its QR Bayes net.
        self.cost_history = history
        self.last_graph, self.last_bayes_net, self.keyframe_indices = lin.graph, bt, self._kf.copy()
        return self._result(imu, st, lin, bt, time.perf_counter() - t_start)

    def _injected_variance(self, K: np.ndarray) -> np.ndarray:
        """Per-gyro variance (3,) of the regressor noise that compensating with ``K`` injects
        into the attitude, ``var(w1) sum_q K_jq^2`` (module docstring, quantization)."""
        return self._w1_var * np.sum(K[:, : self.p] ** 2, axis=1)

    def _set_injected(self, K: np.ndarray) -> None:
        """Each measurement's covariance ``R``: its own plus (attitude) the injected regressor
        noise of the coefficients ``K`` in the measured attitude's gyro axes. Held through one
        Gauss-Newton run (so its cost is a fixed least-squares problem)."""
        v = self._injected_variance(K)
        for kind, g in self._by_kind.items():
            g["R"] = g["R0"]
            if kind == "attitude" and np.any(v):
                g["R"] = g["R0"] + np.einsum("nij,j,nkj->nik", g["z"], v, g["z"])

    @staticmethod
    def _rate_windows(
        t: np.ndarray, t0: float, dt: float, n: int, since: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, list]:
        """First interval of each measurement's rate-interpolation window, its taps and the
        window boundary whose remainder the noise variance leaves out (None): the rate at the
        time (:func:`body_rate.locate`, :func:`body_rate.weights`), or with ``since`` (IMU epoch
        indices) the mean rate from that epoch to the time (:func:`body_rate.mean_rate_since`,
        the epoch's own remainder being in the integrated attitude)."""
        loc = [body_rate.locate(float(tk), t0, dt, n) for tk in t]
        first = np.array([f for f, _ in loc], dtype=np.int64)
        if since is None:
            taps = [body_rate.weights(x) for _, x in loc]
            skip = [None] * len(t)
        else:
            taps, skip = zip(*(body_rate.mean_rate_since(f, x, e, dt) for (f, x), e in zip(loc, since)))
        return first, np.array(taps).reshape(len(t), 2 * body_rate.HALF + 1), skip

    def _initial_state(self, initial: NavState, M: int) -> _State:
        """Dead reckoning through the preintegrated intervals with zero sensor corrections."""
        z3 = np.zeros((M + 1, 3))
        st = _State(
            np.tile(np.asarray(initial.pos, float), (M + 1, 1)),
            np.tile(np.asarray(initial.v_n, float), (M + 1, 1)),
            np.tile(np.asarray(initial.C_nb, float), (M + 1, 1, 1)),
            z3.copy(),
            z3.copy(),
            np.zeros(self.n_m),
            np.zeros((3, self.pi)),
        )
        dR, dV, dP, V1, P1, _, _ = self._preintegrate(st, with_cov=False)
        e = self._imu_q
        for i in range(M):
            q = e[i]
            st.pos[i + 1], st.v[i + 1], st.C[i + 1] = imu_predict(
                self.earth, st.pos[i], st.v[i], st.C[i], dR[q], dV[q], dP[q], V1[q], P1[q], self._T[i]
            )
        return st

    def _result(self, imu: ImuData, st: _State, lin: _Linear, bt, wall: float) -> EstimationResult:
        c = self.config
        M1 = len(st.pos)
        kf = self._kf
        errs = nav_errors(imu.t[kf], st.pos, st.v, st.C, imu.pos[kf], imu.v_n[kf], imu.C_nb[kf], self.earth)
        quant = np.concatenate(
            [np.full(3, c.gyro_quantum_rad**2 / 12.0), np.full(3, c.accel_quantum_m_per_s**2 / 12.0), np.zeros(3)]
        )
        dims = {_X(i): 15 for i in range(M1)}
        dims[_S] = self.n_s
        P_x, P_s = chain_marginals(bt, [_X(i) for i in range(M1)], _S if self.n_s else None, dims)
        P_x = P_x * np.outer(self.x_scale, self.x_scale)
        P_s = P_s * np.outer(self.s_scale, self.s_scale)
        P_nav = P_x[:, :9, :9] + np.diag(quant)
        P_nav[:, 0:3, 0:3] += np.einsum("nij,j,nkj->nik", st.C, self._injected_variance(st.K), st.C)
        P_last = P_x[-1]
        nees = np.einsum("ni,nij,nj->n", errs.phi_n, np.linalg.inv(P_nav[:, 0:3, 0:3]), errs.phi_n)
        K_cov = P_s[np.ix_(self._k_idx, self._k_idx)]
        M_hat = self.gyro_matrix(st.m)
        M_sigma = self.gyro_matrix(np.sqrt(np.diag(P_s))[: self.n_m])
        K_true = np.asarray(imu.K_true, dtype=float)
        if K_true.shape != (3, self.p):
            K_true = np.full((3, self.p), np.nan)
        sig_last = np.sqrt(np.diag(P_last))
        names = [f"phi_{a}" for a in "NED"] + [f"dv_{a}" for a in "NED"] + [f"dr_{a}" for a in "NED"]
        names += [f"b_g_{a}" for a in "xyz"] + [f"b_a_{a}" for a in "xyz"]
        sensor_hat = {
            "gyro_bias_rad_per_s": st.bg[-1].copy(),
            "accel_bias_m_per_s2": st.ba[-1].copy(),
            "gyro_scale_factor": np.diag(M_hat).copy(),
            "gyro_matrix": M_hat,
        }
        sensor_sigma = {
            "gyro_bias_rad_per_s": sig_last[9:12],
            "accel_bias_m_per_s2": sig_last[12:15],
            "gyro_scale_factor": np.diag(M_sigma).copy(),
            "gyro_matrix": M_sigma,
        }
        if self.n_edge:  # the start-edge rotation of each gyro (module docstring, record edges)
            sensor_hat["edge_rotation_rad"] = st.K[:, self.p].copy()
            sensor_sigma["edge_rotation_rad"] = np.sqrt(np.diag(P_s)[self.n_m :]).reshape(3, self.pi)[:, self.p].copy()
        n_vars = 15 * M1 + self.n_s
        return EstimationResult(
            method="smoother",
            state_names=tuple(names) + self.sensor_names,
            nav_errors=errs,
            nav_sigma=np.sqrt(np.diagonal(P_nav, axis1=1, axis2=2)),
            K_hat=st.K[:, : self.p].copy(),
            K_true=K_true,
            K_cov=K_cov,
            K_history_t=np.array([imu.t[-1]]),
            K_history=st.K[:, : self.p].copy()[None],
            K_history_sigma=np.sqrt(np.diag(K_cov)).reshape(1, 3, self.p) if self.p else np.zeros((1, 3, 0)),
            sensor_hat=sensor_hat,
            sensor_sigma=sensor_sigma,
            nis={kind: np.sum(lin.meas_r[g["idx"]] ** 2, axis=1) for kind, g in self._by_kind.items()},
            nees_attitude=nees,
            rejected=list(self._rejected),
            chi2=lin.cost,
            dof=float(lin.rows - n_vars),
            wall_s=wall,
        )
