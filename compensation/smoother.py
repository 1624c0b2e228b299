"""Batch smoother (gtsam): navigation states, IMU biases, the gyro error matrix (scale factors,
axis misalignments) and the dynamic-error coefficients K over a whole record — the reference
estimate for the EKF.

Variables: a 15-dim keyframe ``X(i) = [C_nb, v_n, pos, b_g, b_a]`` every ``keyframe_interval_s``
(tangent ``[phi_n, dv_n, dr_n, db_g, db_a]``, :mod:`compensation.ins_error_model`) and one
constant ``S = [M_ij, K (3p)]`` (``gyro_errors`` as :data:`compensation.config.GYRO_ERRORS`;
compensator :func:`compensation.compensator.compensate`). Factors (:mod:`compensation._smoother_factors`):
the preintegrated IMU factor between keyframes (:mod:`compensation._smoother_preint`, Forster
et al. 2017, WGS-84 NED with Earth rate, transport rate and Coriolis; sensor Jacobians
accumulated sample by sample with the time-varying regressors) and the bias random walk
``b_j - b_i ~ N(0, q T)``; each aiding measurement (its model of :mod:`compensation.measurements`,
``dim`` whitened rows) on the state at its IMU epoch, with the compensated body rate at its own
time (:mod:`compensation.body_rate`), whose sensor Jacobian enters as ``J_w G_w`` and noise as
``var_w J_w J_w^T``; priors on ``X(0)`` and ``S`` from :class:`~compensation.priors.EstimatorPriors`,
the EKF's initial sigmas.

Quantization: keyframes hold the integrated attitude and velocity, so each measurement of an
integrated output carries a white ``q^2/12`` per axis (``quantization_variance`` of its model:
``q_g`` for an attitude, ``q_a`` for a velocity) and an attitude reference, with estimated
regressors, the injected regressor noise ``var(w1) sum_q K_jq^2`` per gyro axis
(:func:`compensation.readout.injected_noise_variance`; ``K`` held per Gauss-Newton run). The
reported sigmas include the same terms.

Solver: Gauss-Newton driven from Python (numba re-preintegration of the whole record, whitened
``gtsam.JacobianFactor`` s, sequential QR elimination ``gtsam.EliminateQR`` in the chain order
``X(0) .. X(M), S``; a step that raises the cost is halved; stop at ``rel_tolerance``); the
preintegration noise covariance computed once, at the initial estimate; marginals from the same
QR factors (:mod:`compensation._smoother_marginals`); variables scaled by :data:`SCALES`.

Measured regressors: after the first solution, for the gyros whose K1 it determines to 10%
(physical sign), the fixed point ``R = r(y - R K)``
(:func:`compensation.fixed_point.compensated_regressors`) linearised about that ``K*`` with the
sensitivity form ``R_eff``: the factors see ``y - (R - R_eff) K*`` and ``R_eff``. Solve and
recompute until K moves by less than 0.05 sigma (:data:`MAX_REGRESSOR_PASSES`).

Record edges (estimated regressors only): one start-edge rotation per gyro, a sensor column
spread over the first ``L = FIR_HALF_LENGTH`` intervals with prior ``sigma_K0`` times the RMS of
the regressors' ``L``-interval sums (floor :data:`EDGE_SIGMA_FLOOR_RAD`), absorbs the
uncompensated ``K (w1(t_L) - w1(t_0))``; the keyframes end ``L`` intervals before the record's
end and later measurements are listed in ``rejected`` (NIS NaN).

Output: :class:`compensation.results.EstimationResult` (``method="smoother"``) with the final
cost ``chi2``, ``dof = rows - variables`` and the post-fit ``nis[kind]``, whose expectation is
``dim_k - tr(A_k (A^T A)^-1 A_k^T)`` (slightly below the measurement's dimension). Design
rationale: see docs/decisions.md D31-D35.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import gtsam
import numpy as np

from ins_sim.core import earth as E
from ins_sim.core.imu_data import ImuData
from ins_sim.core.metrics import nav_errors, position_error_n
from ins_sim.core.nav_state import NavSolution, NavState
from ins_sim.core.rotations import attitude_error_n, rotvec_to_dcm
from ins_sim.sensors.dynamic_error import IDENTIFIABLE_NAMES

from . import body_rate
from ._smoother_factors import body_rates, imu_factors, imu_predict, measurement_factors
from ._smoother_marginals import chain_marginals
from ._smoother_preint import preintegrate
from .config import GYRO_ERRORS, SmootherConfig
from .fixed_point import compensated_regressors
from .ins_error_model import retract_position
from .measurements import MODELS, Measurement
from .readout import equalised, injected_noise_variance
from .regressors import FIR_HALF_LENGTH, measured_regressors
from .results import EstimationResult

#: Solve / recompute passes of the regressor fixed point (measured regressors).
MAX_REGRESSOR_PASSES = 4

#: Internal scale of each tangent component (variable = physical value / scale).
SCALES = {"phi": 1e-6, "v": 1e-4, "r": 1e-2, "b_g": 1e-9, "b_a": 1e-5, "M": 1e-6, "K": 1e-9, "edge": 1e-6}

#: Floor of the edge rotations' prior sigma (rad), for records without dynamics.
EDGE_SIGMA_FLOOR_RAD = 1e-9


@dataclass
class _State:
    """The current estimate: the keyframes' navigation states ``nav`` (M+1 epochs at the keyframe
    times), their biases ``bg``, ``ba`` (M+1, 3), and the constant sensor parameters ``m`` (the
    estimated entries of the gyro error matrix, in the order of ``m_pairs``) and ``K`` (3, pi:
    each gyro's coefficients, then its edge rotation)."""

    nav: NavSolution
    bg: np.ndarray
    ba: np.ndarray
    m: np.ndarray
    K: np.ndarray


@dataclass
class _Linear:
    """One linearisation: the gtsam graph, its cost and row count, the whitened aiding
    residuals (``dim`` rows per measurement, in measurement order)."""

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
        self.axes = np.asarray(config.priors.gyro_axes_b, dtype=float)
        self.x_scale = np.repeat([SCALES["phi"], SCALES["v"], SCALES["r"], SCALES["b_g"], SCALES["b_a"]], 3)
        self._set_edges(0)
        #: preintegration noise covariance at the keyframe intervals, computed once per run
        self._S_cov: np.ndarray | None = None
        names = [f"M_{'xyz'[i]}{'xyz'[j]}" for i, j in self.m_pairs]
        if self.kind is not None:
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
        sig_k = self.config.priors.k_sigma(self.kind)
        return E_, np.sqrt(ms @ sig_k**2 + EDGE_SIGMA_FLOOR_RAD**2)[:, None]

    def _keyframes(self, n: int, dt: float) -> np.ndarray:
        step = max(1, round(self.config.keyframe_interval_s / dt))
        kf = np.arange(0, n + 1, step)
        if kf[-1] != n:
            kf = np.append(kf, n) if n - kf[-1] >= max(1, step // 2) or len(kf) == 1 else np.append(kf[:-1], n)
        return kf

    def _queries(self, kf: np.ndarray, meas: list[Measurement], t0: float, dt: float, n: int):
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
        c, pr = self.config, self.config.priors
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
            pr.arw_rad_per_sqrt_s**2 * dt,
            pr.vrw_m_per_s_per_sqrt_s**2 * dt,
            with_cov,
            c.coning != "none",
        )

    def _linearise(self, st: _State, pre) -> _Linear:
        pr, nav = self.config.priors, st.nav
        dR, dV, dP, V1, P1, J, S = pre
        e = self._imu_q
        if self._S_cov is None:
            self._S_cov = S[e].copy()
        imu_pre = (dR[e], dV[e], dP[e], V1[e], P1[e], J[e], self._S_cov)
        sig_rw = np.concatenate(
            [np.full(3, pr.gyro_bias_rw_rad_per_s_per_sqrt_s), np.full(3, pr.accel_bias_rw_m_per_s2_per_sqrt_s)]
        )
        Ai, Aj, As, r, Bi, Bj = imu_factors(self.earth, nav.pos, nav.v_n, nav.C_nb, self._T, imu_pre, sig_rw)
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
        # aiding, vectorised per kind into the rows of each measurement, then one factor per keyframe
        n_rows = self._n_rows
        rm = np.zeros(0)
        if n_rows:
            Ax = np.empty((n_rows, 15))
            Am = np.empty((n_rows, self.n_s))
            rm = np.empty(n_rows)
            Mg = self.gyro_matrix(st.m)
            K = st.K if self.pi else np.zeros((3, 0))
            for g in self._by_kind.values():
                q, i, k = self._meas_q[g["idx"]], self._i_m[g["idx"]], np.minimum(self._k_m[g["idx"]], self._N - 1)
                w = g["window"]
                w_b, G_w = body_rates(self._dtheta[w], self._R[w], g["taps"], self._dt, st.bg[i], Mg, self.m_pairs, K)
                f_b = self._dv[k] / self._dt - st.ba[i]
                ax, am, r_ = measurement_factors(
                    g["model"],
                    self.earth,
                    g["z"],
                    g["R"],
                    g["lever"],
                    g["dt_m"],
                    nav.pos[i],
                    nav.v_n[i],
                    nav.C_nb[i],
                    (dR[q], dV[q], dP[q], V1[q], P1[q], J[q]),
                    g["tau"],
                    w_b,
                    G_w,
                    g["var_w"],
                    f_b,
                )
                m_rows = g["rows"]
                Ax[m_rows] = ax.reshape(len(m_rows), 15)
                Am[m_rows] = am.reshape(len(m_rows), self.n_s)
                rm[m_rows] = r_.reshape(len(m_rows))
            cost += float(np.sum(rm**2))
            rows += n_rows
            for i, sel in self._meas_factors:
                A1 = Ax[sel] * xs
                rr = rm[sel]
                model = gtsam.noiseModel.Unit.Create(len(rr))
                if self.n_s:
                    graph.add(gtsam.JacobianFactor(_X(i), A1, _S, Am[sel] * ss, -rr, model))
                else:
                    graph.add(gtsam.JacobianFactor(_X(i), A1, -rr, model))
        # priors
        r0 = (
            np.concatenate(
                [
                    attitude_error_n(nav.C_nb[0], self._init.C_nb),
                    nav.v_n[0] - self._init.v_n,
                    position_error_n(nav.pos[0], self._init.pos, self.earth),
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
        M1 = len(st.nav)
        d = np.stack([delta.at(_X(i)) for i in range(M1)]) * self.x_scale * step
        U, _, Vt = np.linalg.svd(rotvec_to_dcm(-d[:, 0:3]) @ st.nav.C_nb)
        nav = NavSolution(st.nav.t, retract_position(self.earth, st.nav.pos, d[:, 6:9]), st.nav.v_n + d[:, 3:6], U @ Vt)
        m, K = st.m, st.K
        if self.n_s:
            ds = delta.at(_S) * self.s_scale * step
            m = st.m + ds[: self.n_m]
            if self.pi:
                K = st.K + ds[self.n_m :].reshape(3, self.pi)
        return _State(nav, st.bg + d[:, 9:12], st.ba + d[:, 12:15], m, K)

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
        measurements: list[Measurement],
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
        pr = self.config.priors
        dt, N = imu.dt, imu.n_intervals
        imu = equalised(imu, pr.readout)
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
        if self.kind is not None:
            R = (
                measured_regressors(self.kind, self.axes, imu.dtheta_b, dt, pr.readout.differentiators(dt))
                if regressors is None
                else regressors
            )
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
        self._measurement_layout(imu.t[0], dt, N)
        self._unit = {n: gtsam.noiseModel.Unit.Create(n) for n in (15, self.n_s) if n}
        self._sig_x0 = np.concatenate(
            [
                np.repeat(
                    [
                        pr.sigma_attitude0_rad,
                        pr.sigma_velocity0_m_per_s,
                        pr.sigma_position0_m,
                        pr.sigma_gyro_bias0_rad_per_s,
                    ],
                    3,
                ),
                pr.sigma_accel_bias0_m_per_s2,
            ]
        )
        sig_k = np.tile(pr.k_sigma(self.kind), (3, 1))
        self._sig_s0 = np.concatenate([pr.gyro_matrix_sigma(self.m_pairs), np.hstack([sig_k, sig_edge]).ravel()])
        self._init = initial
        self._S_cov = None
        ordering = gtsam.Ordering()
        for i in range(M + 1):
            ordering.push_back(_X(i))
        if self.n_s:
            ordering.push_back(_S)
        self._ordering = ordering

        st = self._initial_state(initial, imu.t[self._kf])
        self._w1_var = (
            injected_noise_variance(pr.readout, dt, pr.gyro_quantum_rad, pr.arw_rad_per_sqrt_s)
            if self.n_edge
            else np.zeros(3)
        )
        self._set_injected(st.K)
        st, lin, history = self._gauss_newton(st)
        if self.kind is not None and regressors is None:
            # regressors of the output compensated for its own dynamic error (module docstring)
            for _ in range(MAX_REGRESSOR_PASSES):
                bt, _ = self._solve(lin)
                sig = self._result(imu, st, lin, bt, 0.0).K_sigma
                K_now = st.K[:, : self.p]
                det = (sig[:, 0] < 0.1 * np.abs(K_now[:, 0])) & (K_now[:, 0] < 0.0)
                K_use = np.where(det[:, None], K_now, 0.0)
                if not np.any(K_use):
                    break
                R_fix, R_eff = compensated_regressors(self.kind, self.axes, imu.dtheta_b, dt, K_use, pr.readout)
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
        """Each measurement's covariance ``R``: its own plus, for an attitude reference (a
        gyro-quantized ``z = C_nb``), the injected regressor noise of the coefficients ``K`` in
        the measured attitude's gyro axes. Held through one Gauss-Newton run (so its cost is a
        fixed least-squares problem)."""
        v = self._injected_variance(K)
        for g in self._by_kind.values():
            g["R"] = g["R0"]
            if g["model"].quantized_by == "gyro" and np.any(v):
                g["R"] = g["R0"] + np.einsum("nij,j,nkj->nik", g["z"], v, g["z"])

    def _measurement_layout(self, t0: float, dt: float, n: int) -> None:
        """Per kind (``_by_kind``) the measurements' data, rate windows and residual rows, and
        per keyframe (``_meas_factors``) the rows of the measurements that hang on it
        (``dim`` rows per measurement, in measurement order)."""
        pr = self.config.priors
        dims = np.array([MODELS[m.kind].dim for m in self._meas], dtype=np.int64)
        row0 = np.cumsum(dims) - dims
        self._n_rows = int(dims.sum())
        self._by_kind = {}
        for kind, model in MODELS.items():
            idx = np.array([j for j, m in enumerate(self._meas) if m.kind == kind], dtype=np.int64)
            if len(idx) == 0:
                continue
            ms = [self._meas[j] for j in idx]
            # attitude: carried from the IMU epoch at or before its time by the mean rate since
            # then (the angle turned), not by the rate at its time
            since = self._k_m[idx] if model.mean_rate else None
            first, taps, skip = self._rate_windows(np.array([m.t for m in ms]), t0, dt, n, since)
            self._by_kind[kind] = {
                "model": model,
                "window": first[:, None] + np.arange(taps.shape[1]),
                "taps": taps,
                "var_w": np.array(
                    [
                        body_rate.noise_variance(a, dt, pr.gyro_quantum_rad, pr.arw_rad_per_sqrt_s, sk)
                        for a, sk in zip(taps, skip, strict=True)
                    ]
                ),
                "idx": idx,
                "rows": (row0[idx][:, None] + np.arange(model.dim)).ravel(),
                "z": np.array([m.z for m in ms], dtype=float),
                "R0": np.array([m.R for m in ms], dtype=float)
                + np.eye(model.dim) * model.quantization_variance(pr.gyro_quantum_rad, pr.accel_quantum_m_per_s),
                "lever": np.array([m.lever_arm_b for m in ms], dtype=float),
                "dt_m": np.array([m.t for m in ms]) - self._t[self._k_m[idx]],
                "tau": (self._k_m[idx] - self._kf[self._i_m[idx]]) * dt,
            }
        # rows sorted by keyframe (stable: measurement order, then row order within a measurement)
        row_meas = np.repeat(np.arange(len(dims)), dims)
        order = np.argsort(self._i_m[row_meas], kind="stable")
        kf_of_row = self._i_m[row_meas[order]]
        cuts = np.nonzero(np.diff(kf_of_row))[0] + 1
        self._meas_factors = [
            (int(kf_of_row[sel[0]]), order[sel]) for sel in np.split(np.arange(len(order)), cuts) if len(sel)
        ]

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
            taps, skip = zip(
                *(body_rate.mean_rate_since(f, x, e, dt) for (f, x), e in zip(loc, since, strict=True)), strict=True
            )
        return first, np.array(taps).reshape(len(t), 2 * body_rate.HALF + 1), skip

    def _initial_state(self, initial: NavState, t_kf: np.ndarray) -> _State:
        """Dead reckoning through the preintegrated intervals with zero sensor corrections
        (keyframes at the times ``t_kf``)."""
        M1 = len(t_kf)
        z3 = np.zeros((M1, 3))
        nav = NavSolution(
            t_kf,
            np.tile(np.asarray(initial.pos, float), (M1, 1)),
            np.tile(np.asarray(initial.v_n, float), (M1, 1)),
            np.tile(np.asarray(initial.C_nb, float), (M1, 1, 1)),
        )
        st = _State(nav, z3.copy(), z3.copy(), np.zeros(self.n_m), np.zeros((3, self.pi)))
        dR, dV, dP, V1, P1, _, _ = self._preintegrate(st, with_cov=False)
        e = self._imu_q
        for i in range(M1 - 1):
            q = e[i]
            nav.pos[i + 1], nav.v_n[i + 1], nav.C_nb[i + 1] = imu_predict(
                self.earth, nav.pos[i], nav.v_n[i], nav.C_nb[i], dR[q], dV[q], dP[q], V1[q], P1[q], self._T[i]
            )
        return st

    def _result(self, imu: ImuData, st: _State, lin: _Linear, bt, wall: float) -> EstimationResult:
        pr, nav = self.config.priors, st.nav
        M1 = len(nav)
        kf = self._kf
        errs = nav_errors(nav.t, nav.pos, nav.v_n, nav.C_nb, imu.pos[kf], imu.v_n[kf], imu.C_nb[kf], self.earth)
        quant = np.concatenate(
            [np.full(3, pr.gyro_quantum_rad**2 / 12.0), np.full(3, pr.accel_quantum_m_per_s**2 / 12.0), np.zeros(3)]
        )
        dims = {_X(i): 15 for i in range(M1)}
        dims[_S] = self.n_s
        P_x, P_s = chain_marginals(bt, [_X(i) for i in range(M1)], _S if self.n_s else None, dims)
        P_x = P_x * np.outer(self.x_scale, self.x_scale)
        P_s = P_s * np.outer(self.s_scale, self.s_scale)
        P_nav = P_x[:, :9, :9] + np.diag(quant)
        P_nav[:, 0:3, 0:3] += np.einsum("nij,j,nkj->nik", nav.C_nb, self._injected_variance(st.K), nav.C_nb)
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
            nis={
                kind: np.sum(lin.meas_r[g["rows"]].reshape(len(g["idx"]), -1) ** 2, axis=1)
                for kind, g in self._by_kind.items()
            },
            nees_attitude=nees,
            rejected=list(self._rejected),
            chi2=lin.cost,
            dof=float(lin.rows - n_vars),
            wall_s=wall,
        )
