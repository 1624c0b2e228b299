"""Closed-loop (feedback) error-state EKF with the dynamic-error coefficients as states.

Built on ``filterpy.kalman.KalmanFilter``: ``predict(F=Phi, Q=Q)`` and ``update(z, R, H)``
(Joseph form ``(I-KH)P(I-KH)^T + KRK^T``). States (estimate minus truth, names in
:attr:`AugmentedEkf.state_names`): ``phi_n, dv_n, dr_n`` (:mod:`compensation.ins_error_model`);
``b_g`` rad/s, ``b_a`` m/s^2; the gyro error matrix entries ``M_ij`` of ``gyro_errors``
(``"scale_factor"``: the diagonal, which separates K1 from scale factor, docs/physics.md §5;
``"full"``: plus the six axis misalignments, which a lab calibration needs: 5″ of misalignment
under 0.06 rad of vibration is 0.3″ of attitude; ``"none"``); the identifiable coefficients
``K`` (3p) of ``dynamic_error``. Sensor states are scaled internally (``STATE_SCALES``).

Compensator (:func:`compensation.compensator.compensate`): ``dtheta_c = (I + M)^-1 (dtheta_m - b_g dt - R K)``,
``dv_c = dv_m - b_a dt``, ``R`` the regressors of the output compensated for its own dynamic
error (:mod:`compensation.fixed_point`; rigid model: the exact fixed point, with the sensitivity
form ``R_eff`` in the Jacobians). Regressors from the raw output would overstate
``omega_dot`` by the weighted ``(f/f_n)^2`` and bias K by as much (4.7% on the lab-calibration
tones, 28% with K x100 at 20 Hz).

Propagation over steps of ``step_samples`` (:class:`~compensation.config.EkfConfig`):
``Phi = I + F T + (F T)^2 / 2`` with ``F`` (:func:`~compensation.ins_error_model.nav_error_matrix`)
at the step's middle epoch and mean specific force, sensor columns accumulated sample by sample
mirroring the strapdown's sculling terms (:mod:`compensation._ekf_kernels`), ``Q = diag(q) T``
(angle/velocity and bias random walks).

Measurements (:mod:`compensation.measurements`, any kind of the registry) are applied at the
last coning-group epoch at or before their time and extrapolated over the remainder; those in
the first ``START_INTERVALS`` or the last ``FIR_HALF_LENGTH`` samples are listed in ``rejected``
(NIS NaN) and logged. Innovations are gated at the chi-square quantile ``gate_probability``
with the measurement's dimension as degrees of freedom. After ``inflate_after_rejections``
rejections in a row the navigation block of ``P`` is scaled by ``NIS / gate`` of the last one
(a principal block scaled by ``>= 1`` keeps ``P`` positive semi-definite), so that an
innovation outside the model (dynamic error beyond the regressors' band) is absorbed with a
logged warning instead of locking the filter out; an innovation more than ``MAX_INFLATION``
times the gate is a gross error (a wrong reference) and is not absorbed. A non-finite or non-positive covariance
diagonal, or ``max_consecutive_rejections`` rejections in a row, raise
:class:`FilterDivergence`.

Measurements of an integrated gyro output (attitude) add to ``R``, and the reported attitude
covariance includes, two per-gyro terms ``C_nb diag(v) C_nb^T``: the quantization remainder (a
moment match: ``v_j = q^2/12`` while gyro ``j``'s output moved by half a pulse or more within
``quantization_memory_s`` or the record is younger than that, 0 at rest), and the regressor
noise ``K n_w1`` the compensator injects (:meth:`AugmentedEkf._injected_variance`), for the
axes whose output moved within the differentiator's window. Design rationale: see
docs/decisions.md D18-D25.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.ndimage import maximum_filter1d, minimum_filter1d
from scipy.stats import chi2

from ins_sim.core import earth as E
from ins_sim.core.imu_data import ImuData
from ins_sim.core.metrics import NavErrors, nav_errors
from ins_sim.core.nav_state import NavState
from ins_sim.core.rotations import rotvec_to_dcm
from ins_sim.sensors.dynamic_error import IDENTIFIABLE_NAMES
from ins_sim.strapdown.mechanization import CONING_SAMPLES, Strapdown

from . import body_rate
from ._ekf_kernels import propagate_step
from .compensator import compensate
from .config import GYRO_ERRORS, EkfConfig
from .fixed_point import compensated_regressors
from .ins_error_model import N_NAV, retract_position
from .measurements import MODELS, Measurement
from .priors import n_coefficients
from .readout import equalised, injected_noise_variance
from .regressors import FIR_HALF_LENGTH, FIR_PASS, measured_regressors, rate_derivatives
from .results import EstimationResult

__all__ = ["AugmentedEkf", "EkfConfig", "FilterDivergence", "output_range"]

log = logging.getLogger(__name__)

#: Largest ``NIS / gate`` a run of rejections may inflate the navigation covariance by (module
#: docstring): the dynamic error beyond the band gives 1.7-3.1 on accel-ramps x100; a reference
#: 10 degrees off against a 0.1 arcsec sigma, ~4e9.
MAX_INFLATION = 100.0

#: The fixed-point regressors' linearisation point ``K_lin`` moves to K̂ once the remainder of
#: the first-order expansion of :func:`~compensation.compensator.compensate` could reach this fraction of the output
#: change one sigma of K makes. For a tone at ``w`` the compensated output is
#: ``dtheta / (1 + |K| w^2)``: the expansion's remainder is below ``w^4 dK^2`` and one sigma
#: moves it by ``w^2 sigma`` (both times ``dtheta / (1 + |K| w^2)^2``), so the test is
#: ``w^2 dK^2 / sigma_K > REGRESSOR_LINEARISATION_TOL`` with ``w`` at the top of the
#: regressors' band.
REGRESSOR_LINEARISATION_TOL = 1e-2
#: Intervals of fixed-point regressors computed ahead and reused while their ``K_lin`` stands.
REGRESSOR_BLOCK = 4000
#: Intervals at a record's start without regressors: the differentiator needs FIR_HALF_LENGTH
#: samples of history and the compensation kernel up to 64 more (K x100 at 400 Hz: 27), and
#: the record pads its start with its first increment. Their dynamic error is left in the
#: attitude (the initial attitude covariance is widened to hold it) and measurements in them
#: are not used, as at the record's end.
START_INTERVALS = 2 * FIR_HALF_LENGTH + 2 + 64
#: Internal scaling of the sensor states (state = physical value / scale).
STATE_SCALES = {"b_g": 1e-7, "b_a": 1e-4, "M": 1e-6, "K": 1e-7}


class FilterDivergence(RuntimeError):
    """The filter's covariance or innovations say its estimate can no longer be trusted."""


def _band_w2(dt: float) -> float:
    """``(2 pi f)^2`` at the top of the regressors' band, ``f = FIR_PASS / dt`` (rad/s)^2: where
    a K change moves the compensation kernel most within the band."""
    return (2.0 * np.pi * FIR_PASS / dt) ** 2


def output_range(dtheta: np.ndarray, before: int, after: int) -> np.ndarray:
    """``(N+1, 3)``: at each epoch ``k``, the range (max - min) of each axis's integrated output
    over the epochs ``k - before .. k + after`` (cut at the record's ends)."""
    angle = np.concatenate([np.zeros((1, 3)), np.cumsum(np.asarray(dtheta, dtype=float), axis=0)])
    size = before + after + 1
    # scipy's window for output k starts at k - size // 2 - origin; mode "nearest" repeats the end
    # epochs, which leaves the range of the part inside the record
    kw = {"size": size, "axis": 0, "mode": "nearest", "origin": before - size // 2}
    return maximum_filter1d(angle, **kw) - minimum_filter1d(angle, **kw)


@dataclass
class _Run:
    """Mutable state of one filtering run: the filter, the strapdown, the sensor estimates, the
    record and what the noise models need (:meth:`AugmentedEkf.run`)."""

    kf: KalmanFilter
    sd: Strapdown
    imu: ImuData
    R_given: np.ndarray | None
    K: np.ndarray
    moving: np.ndarray
    busy_code: np.ndarray
    moved_axes: np.ndarray
    b_g: np.ndarray = field(default_factory=lambda: np.zeros(3))
    b_a: np.ndarray = field(default_factory=lambda: np.zeros(3))
    M: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    k: int = 0
    last_acc: np.ndarray = field(default_factory=lambda: np.zeros(3))
    consecutive: int = 0
    K_regressors: np.ndarray = field(default_factory=lambda: np.zeros((3, 0)))
    K_linearised: np.ndarray | None = None
    raw_regressors: bool = True
    R_cache: tuple | None = None
    R_raw: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 0)))
    idx: list = field(default_factory=list)
    pos: list = field(default_factory=list)
    v: list = field(default_factory=list)
    C: list = field(default_factory=list)
    P_nav: list = field(default_factory=list)
    v_extra: list = field(default_factory=list)
    v_gyro: np.ndarray = field(default_factory=lambda: np.zeros(3))
    K_t: list = field(default_factory=list)
    K_hist: list = field(default_factory=list)
    K_sigma: list = field(default_factory=list)
    nis: dict = field(default_factory=lambda: {kind: [] for kind in MODELS})
    rejected: list = field(default_factory=list)


#: ``_Run`` fields an update interval changes: lists (truncated on restore) and small values
#: (replaced, never changed in place: a snapshot keeps references)
_RUN_LISTS = ("idx", "pos", "v", "C", "P_nav", "v_extra", "K_t", "K_hist", "K_sigma", "rejected")
#: the per-epoch record (:meth:`AugmentedEkf._record`): its last entry is the current state, which an update replaces
_RUN_RECORD = ("idx", "pos", "v", "C", "P_nav", "v_extra")
_RUN_SMALL = (
    "b_g",
    "b_a",
    "M",
    "K",
    "K_regressors",
    "raw_regressors",
    "R_cache",
    "k",
    "last_acc",
    "consecutive",
    "v_gyro",
)


class AugmentedEkf:
    """The augmented EKF (module docstring). ``run`` processes one record."""

    def __init__(self, config: EkfConfig, earth: E.EarthModel):
        self.config = config
        self.earth = earth
        self.p = n_coefficients(config.dynamic_error)
        self.m_pairs = np.array(GYRO_ERRORS[config.gyro_errors], dtype=np.int64).reshape(-1, 2)
        names = [f"phi_{a}" for a in "NED"] + [f"dv_{a}" for a in "NED"] + [f"dr_{a}" for a in "NED"]
        names += [f"b_g_{a}" for a in "xyz"] + [f"b_a_{a}" for a in "xyz"]
        names += [f"M_{'xyz'[i]}{'xyz'[j]}" for i, j in self.m_pairs]
        if config.dynamic_error is not None:
            names += [f"{k}_{a}" for a in "xyz" for k in IDENTIFIABLE_NAMES[config.dynamic_error]]
        self.state_names = tuple(names)
        self.n = len(names)
        i = N_NAV
        self.sl_bg, self.sl_ba = slice(i, i + 3), slice(i + 3, i + 6)
        i += 6
        self.sl_M = slice(i, i + len(self.m_pairs))
        self.sl_K = slice(self.sl_M.stop, self.sl_M.stop + 3 * self.p)
        scales = np.ones(self.n)
        scales[self.sl_bg] = STATE_SCALES["b_g"]
        scales[self.sl_ba] = STATE_SCALES["b_a"]
        scales[self.sl_M] = STATE_SCALES["M"]
        scales[self.sl_K] = STATE_SCALES["K"]
        self.scales = scales
        #: innovation gate per measurement dimension (chi-square quantile, ``dim`` dof)
        self._gate = {d: float(chi2.ppf(config.gate_probability, d)) for d in {m.dim for m in MODELS.values()}}
        self.axes = np.asarray(config.priors.gyro_axes_b, dtype=float)
        self._axes2 = self.axes**2
        self._w1_var = np.zeros(3)  # per gyro, set per record (depends on its interval): injected_noise_variance
        #: ``(omega_b, D, var)`` of :meth:`_rate_at` for a prediction that does not use the rate
        self._no_rate = (np.zeros(3), np.zeros((3, self.n - N_NAV)), 0.0)
        self._Q: dict[float, np.ndarray] = {}

    # ----------------------------------------------------------------------------------
    def _initial_covariance(self) -> np.ndarray:
        pr = self.config.priors
        sig = (
            np.concatenate(
                [
                    np.full(3, pr.sigma_attitude0_rad),
                    np.full(3, pr.sigma_velocity0_m_per_s),
                    np.full(3, pr.sigma_position0_m),
                    np.full(3, pr.sigma_gyro_bias0_rad_per_s),
                    np.asarray(pr.sigma_accel_bias0_m_per_s2),
                    pr.gyro_matrix_sigma(self.m_pairs),
                    np.tile(pr.k_sigma(self.config.dynamic_error), 3),
                ]
            )
            / self.scales
        )
        return np.diag(sig**2)

    def _process_noise(self, T: float) -> np.ndarray:
        """``Q = diag(q) T`` (module docstring), memoised on ``T`` (one or two step lengths a run)."""
        Q = self._Q.get(T)
        if Q is None:
            Q = self._Q[T] = self._process_noise_density() * T
        return Q

    def _process_noise_density(self) -> np.ndarray:
        pr = self.config.priors
        q = np.zeros(self.n)
        q[0:3] = pr.arw_rad_per_sqrt_s**2
        q[3:6] = pr.vrw_m_per_s_per_sqrt_s**2
        q[self.sl_bg] = pr.gyro_bias_rw_rad_per_s_per_sqrt_s**2
        q[self.sl_ba] = pr.accel_bias_rw_m_per_s2_per_sqrt_s**2
        return np.diag(q / self.scales**2)

    def _check(self, kf: KalmanFilter, t: float) -> None:
        d = kf.P.diagonal()
        if not (np.isfinite(kf.P).all() and d.min() > 0.0):
            bad = [self.state_names[i] for i in np.nonzero(~np.isfinite(d) | (d <= 0.0))[0]] or ["off-diagonal entries"]
            raise FilterDivergence(
                f"EKF diverged at t = {t:.3f} s: covariance of {', '.join(bad)} is not positive/finite"
            )

    # ----------------------------------------------------------------------------------
    def run(
        self,
        imu: ImuData,
        measurements: list[Measurement],
        initial: NavState,
        regressors: np.ndarray | None = None,
    ) -> EstimationResult:
        """Filter the record ``imu`` with ``measurements`` from ``initial``.

        ``regressors`` (N, 3, p) replaces the ones estimated from the compensated output
        (ablation with truth regressors). Raises ValueError for measurements out of time
        order or outside the record, :class:`FilterDivergence` if the filter diverges.
        """
        t_start = time.perf_counter()
        c, pr = self.config, self.config.priors
        dt = imu.dt
        N = imu.n_intervals
        imu = equalised(imu, pr.readout)
        group = CONING_SAMPLES[c.coning]
        times = np.array([m.t for m in measurements])
        if len(times) and np.any(np.diff(times) < 0.0):
            k = int(np.nonzero(np.diff(times) < 0.0)[0][0])
            raise ValueError(
                f"measurements out of time order at index {k + 1}: t = {times[k + 1]} s after {times[k]} s"
            )
        if len(times) and (times[0] < imu.t[0] or times[-1] > imu.t[-1]):
            raise ValueError(
                f"measurement times [{times[0]}, {times[-1]}] s outside the IMU record [{imu.t[0]}, {imu.t[-1]}] s"
            )
        if regressors is not None and regressors.shape != (N, 3, self.p):
            raise ValueError(f"regressors have shape {regressors.shape}, expected {(N, 3, self.p)}")
        if self.p and N < 2 * FIR_HALF_LENGTH + 2:
            raise ValueError(
                f"record of {N} samples is too short for the regressor estimate (>= {2 * FIR_HALF_LENGTH + 2})"
            )

        kf = KalmanFilter(dim_x=self.n, dim_z=1)  # each update passes its own H and R
        kf.x = np.zeros((self.n, 1))
        kf.P = self._initial_covariance()
        # which outputs moved (by half a pulse) lately: their quantization remainder is in the
        # attitude error (module docstring); and within the regressor differentiator's window:
        # their w1 carries quantization noise (per epoch, the code of the moved axes' pattern)
        W, half_pulse = max(1, round(c.quantization_memory_s / dt)), 0.5 * pr.gyro_quantum_rad
        moving = output_range(imu.dtheta_b, W, 0) >= half_pulse
        moving[:W] = True  # no history yet: the remainder may be drifting unseen
        busy = output_range(imu.dtheta_b, FIR_HALF_LENGTH, FIR_HALF_LENGTH) >= half_pulse
        patterns = [np.array([code >> b & 1 for b in range(3)], dtype=bool) for code in range(8)]
        run = _Run(
            kf=kf,
            sd=Strapdown(initial, dt, self.earth, c.coning),
            imu=imu,
            R_given=regressors,
            K=np.zeros((3, self.p)),
            moving=moving,
            busy_code=busy @ (1 << np.arange(3)),
            moved_axes=np.stack([self._moved_axes(b) for b in patterns]),
        )
        self._w1_var = np.zeros(3)
        estimated = bool(self.p) and regressors is None  # regressors from the measured output
        if estimated:
            self._w1_var = injected_noise_variance(pr.readout, dt, pr.gyro_quantum_rad, pr.arw_rad_per_sqrt_s)
            run.R_raw = measured_regressors(
                self._dynamic_error(), self.axes, imu.dtheta_b, dt, pr.readout.differentiators(dt)
            )
            # w1 over the start only: its first START_INTERVALS + L + 1 points need L increments beyond
            head = imu.dtheta_b[: START_INTERVALS + 2 * FIR_HALF_LENGTH + 1]
            w1_start = rate_derivatives(head, dt)[0][: START_INTERVALS + FIR_HALF_LENGTH + 1]
            kf.P[0:3, 0:3] += self._start_attitude_cov(w1_start, initial.C_nb)
        self._record(run, initial.pos, initial.v_n, initial.C_nb)
        # the regressor estimate looks ahead FIR_HALF_LENGTH samples: the filter ends that early
        usable = N - (FIR_HALF_LENGTH + 1 if estimated else 0)
        k_end = usable - (usable % group)
        epochs = np.floor((times - imu.t[0]) / dt / group + 1e-9).astype(int) * group
        k_start = START_INTERVALS if estimated else 0
        for m, epoch in zip(measurements, epochs, strict=True):
            if epoch < k_start:
                run.rejected.append((m.t, m.kind, float("nan")))
                log.info(
                    "EKF: %s measurement at t = %.4f s is before the regressors exist (t = %.4f s); not used",
                    m.kind,
                    m.t,
                    imu.t[0] + k_start * dt,
                )
                continue
            if epoch > k_end:
                run.rejected.append((m.t, m.kind, float("nan")))
                log.warning(
                    "EKF: %s measurement at t = %.4f s is after the last epoch the regressor look-ahead "
                    "allows (t = %.4f s); not used",
                    m.kind,
                    m.t,
                    imu.t[0] + k_end * dt,
                )
                continue
            relinearize = self.p and c.max_relinearizations and self._may_relinearize(run, dt, MODELS[m.kind].dim)
            snap = self._snapshot(run) if relinearize else None
            self._propagate(run, imu, int(epoch))
            x_K = self._update(run, m)
            for _ in range(c.max_relinearizations):
                if snap is None or x_K is None or not self._nonlinear(run, x_K, dt):
                    break
                # iterated update (Gauss-Newton): the same interval again, linearised at the new K
                K_lin = run.K.copy()
                self._restore(run, snap)
                run.kf.x[self.sl_K, 0] = (run.K - K_lin).ravel() / STATE_SCALES["K"]
                run.K = K_lin
                self._propagate(run, imu, int(epoch))
                x_K = self._update(run, m)
        self._propagate(run, imu, k_end)
        return self._result(imu, run, time.perf_counter() - t_start)

    def _start_attitude_cov(self, w1_b: np.ndarray, C_nb: np.ndarray) -> np.ndarray:
        """Attitude covariance (NED) of the dynamic error left in the first ``START_INTERVALS``:
        gyro ``j`` turns by ``sum_q K_jq (w1_q(end) - w1_q(0))`` there (``q`` its input, output
        and spin axes; the rigid regressors telescope): per coefficient its prior sigma times the
        largest ``|w1_q|`` seen over the start (``w1_b`` body rate derivatives at its grid
        points), the spread of the difference of two samples of a vibration of that amplitude at
        unknown phases (``var = 2 peak^2 / 2``); the flexible models: the same on their first
        three coefficients."""
        sig = self.config.priors.k_sigma(self.config.dynamic_error)
        out = np.zeros((3, 3))
        for j in range(3):
            peak = np.abs(w1_b @ self.axes[j].T).max(axis=0)  # (3,): input, output, spin
            u = C_nb @ self.axes[j][0]
            out += np.sum((sig[:3] * peak) ** 2) * np.outer(u, u)
        return out

    def _dynamic_error(self) -> str:
        """The dynamic-error model (the paths with K states only)."""
        assert self.config.dynamic_error is not None
        return self.config.dynamic_error

    def _k_sigma(self, P: np.ndarray) -> np.ndarray:
        """``(3, p)``: the 1-sigma of the K states in ``P`` (physical units, s^2 for K1)."""
        return np.sqrt(P.diagonal()[self.sl_K]).reshape(3, self.p) * STATE_SCALES["K"]

    def _nonlinear(self, run: _Run, x_K: np.ndarray, dt: float) -> bool:
        """Whether a K correction calls for relinearising: it changes the compensated
        regressors noticeably, ``|dK1| (2 pi f)^2`` (the relative change of the compensation
        kernel at the top of the regressors' band, ``f = FIR_PASS / dt``) above
        ``relinearization_threshold``, and it is larger than the posterior sigma of that K1 (the
        large first corrections, not the steady trickle of later updates)."""
        big = np.abs(x_K[:, 0]) > self._k_sigma(run.kf.P)[:, 0]
        return bool(np.any(big & (np.abs(x_K[:, 0]) * _band_w2(dt) > self.config.relinearization_threshold)))

    def _may_relinearize(self, run: _Run, dt: float, dim: int) -> bool:
        """Whether the next update (residual dimension ``dim``) can pass the kernel-change test of
        :meth:`_nonlinear` (else no snapshot is needed). An accepted update's K correction
        ``x = P H^T S^-1 dz`` obeys ``x_i^2 <= NIS (sigma_i^2 - sigma_i,post^2) < gate sigma_i^2``
        (Cauchy-Schwarz), and K has no process noise, so the current sigma bounds it."""
        sig = self._k_sigma(run.kf.P)[:, 0]
        return bool(np.any(np.sqrt(self._gate[dim]) * sig * _band_w2(dt) > self.config.relinearization_threshold))

    def _snapshot(self, run: _Run) -> dict:
        """What an update interval changes in ``run`` (for the iterated update; the small values
        and the recorded entries are replaced, never changed in place, so references keep them)."""
        lists = {k: len(getattr(run, k)) for k in _RUN_LISTS}
        return {
            "x": run.kf.x.copy(),
            "P": run.kf.P.copy(),
            "sd": run.sd.copy(),
            "small": {k: getattr(run, k) for k in _RUN_SMALL},
            "lists": lists,
            "last": {k: getattr(run, k)[-1] for k in _RUN_RECORD},
            "nis": {k: len(v) for k, v in run.nis.items()},
        }

    def _restore(self, run: _Run, snap: dict) -> None:
        run.kf.x, run.kf.P = snap["x"].copy(), snap["P"].copy()
        run.sd = snap["sd"].copy()
        for k, v in snap["small"].items():
            setattr(run, k, v)
        for k, n in snap["lists"].items():
            del getattr(run, k)[n:]
        for k, v in snap["last"].items():
            getattr(run, k)[-1] = v
        for k, n in snap["nis"].items():
            del run.nis[k][n:]

    def _regressors(self, run: _Run, imu: ImuData, start: int, stop: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_interior_regressors`, zero over the first ``START_INTERVALS`` of an estimated set."""
        R, R_eff, K_lin = self._interior_regressors(run, imu, start, stop)
        if start < START_INTERVALS and run.R_given is None:
            n0 = min(START_INTERVALS, stop) - start
            R, R_eff = R.copy(), R_eff.copy()
            R[:n0] = 0.0
            R_eff[:n0] = 0.0
        return R, R_eff, K_lin

    def _interior_regressors(
        self, run: _Run, imu: ImuData, start: int, stop: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(R, R_eff, K_lin)`` of intervals ``start..stop-1``
        (:func:`~compensation.fixed_point.compensated_regressors`): the regressors of the
        increments compensated for ``K_lin``, a linearisation point near the current K̂, and
        their sensitivity to K, which the transition and the measurement Jacobians use and
        :func:`~compensation.compensator.compensate` expands the fixed point with. Rigid: the exact fixed point, with
        each gyro's K1 taken as ``min(K1, 0)`` (the inverse filter needs K1 <= 0; the regressors
        then stay continuous in K̂ while an undetermined gyro's estimate wanders about 0);
        ``K_lin`` moves to K̂ once the expansion's remainder could matter
        (``REGRESSOR_LINEARISATION_TOL``).
        Flexible: one fixed-point step, once K1 is known to 10% (the step is not well
        conditioned for a K far from the truth), with ``R_eff = R``."""
        zero = np.zeros((3, self.p))
        if run.R_given is not None:
            R = run.R_given[start:stop]
            return R, R, zero
        dt = imu.dt
        if run.K_linearised is not run.K:  # K-hat changed (its sigma changes only with it)
            self._move_linearisation_point(run, dt)
        if run.raw_regressors:
            R = run.R_raw[start:stop]
            return R, R, zero
        K = run.K_regressors
        c = run.R_cache  # (K_lin, first interval, R, R_eff) of a block computed ahead
        if c is not None and c[0] is K and c[1] <= start and stop <= c[1] + len(c[2]):
            return c[2][start - c[1] : stop - c[1]], c[3][start - c[1] : stop - c[1]], K
        # margins for the differentiator and 64 kernel taps either side (K x100 at 400 Hz
        # needs 27), so that the block's regressors are interior ones
        pad = START_INTERVALS
        end = min(imu.n_intervals, max(stop, start + REGRESSOR_BLOCK))
        lo, hi = max(0, start - pad), min(imu.n_intervals, end + pad)
        try:
            R, R_eff = compensated_regressors(
                self._dynamic_error(), self.axes, imu.dtheta_b[lo:hi], dt, K, self.config.priors.readout
            )
        except ValueError as exc:  # a rigid K1 of the unphysical sign has no inverse: raw regressors
            log.warning("EKF: %s; regressors from the raw output", exc)
            R = run.R_raw[start:stop]
            return R, R, zero
        run.R_cache = (K, start, R[start - lo : end - lo], R_eff[start - lo : end - lo])
        return R[start - lo : stop - lo], R_eff[start - lo : stop - lo], K

    def _move_linearisation_point(self, run: _Run, dt: float) -> None:
        """The regressors' linearisation point ``run.K_regressors`` for the current K̂
        (:meth:`_interior_regressors`), or ``run.raw_regressors`` (no coefficient to compensate
        for yet). Decided again only when K̂ changes: K has no process noise, so its sigma does
        not change between updates."""
        K, sig = run.K.copy(), self._k_sigma(run.kf.P)
        if self.config.dynamic_error == "rigid":
            # the compensation filter exists for K1 <= 0 only (the flexure lags): an undetermined
            # gyro's K1 estimate that wanders above 0 is taken as 0 for its regressors
            K[:, 0] = np.minimum(K[:, 0], 0.0)
        else:
            K = np.where(sig[:, :1] < 0.1 * np.abs(K[:, :1]), K, 0.0)
        run.K_linearised = run.K
        run.raw_regressors = not np.any(K)
        if not run.raw_regressors and (
            run.K_regressors.shape != K.shape
            or np.max(_band_w2(dt) * (K - run.K_regressors) ** 2 / sig) > REGRESSOR_LINEARISATION_TOL
        ):
            run.K_regressors = K

    def _propagate(self, run: _Run, imu: ImuData, target: int) -> None:
        """Strapdown and covariance propagation from ``run.k`` to the IMU epoch ``target``
        (:func:`~compensation._ekf_kernels.propagate_step`, then filterpy's ``predict``)."""
        c, dt = self.config, imu.dt
        while run.k < target:
            m_end = min(run.k + c.step_samples, target)
            sl = slice(run.k, m_end)
            if self.p:
                R, R_eff, K_lin = self._regressors(run, imu, run.k, m_end)
            else:
                R = R_eff = np.zeros((m_end - run.k, 3, 0))
                K_lin = run.K
            Phi, pos, v_n, C_nb, run.last_acc = propagate_step(
                imu.dtheta_b[sl],
                imu.dv_b[sl],
                R,
                R_eff,
                run.K,
                K_lin,
                run.b_g,
                run.b_a,
                run.M,
                dt,
                *run.sd.kernel_state(),
                self.m_pairs,
                self.p > 0,
                self.scales,
            )
            run.sd.advanced(m_end - run.k)
            T = (m_end - run.k) * dt
            run.kf.predict(F=Phi, Q=self._process_noise(T))
            self._check(run.kf, imu.t[0] + m_end * dt)
            run.k = m_end
            self._record(run, pos, v_n, C_nb)

    def _update(self, run: _Run, m: Measurement) -> np.ndarray | None:
        """Gate, update, feed back (module docstring); the K correction applied (None if gated)."""
        c, kf = self.config, run.kf
        st = NavState.unchecked(run.imu.t[0] + run.k * run.sd.dt, run.pos[-1], run.v[-1], run.C[-1])  # the last epoch
        model = MODELS[m.kind]
        tau = m.t - st.t
        if model.mean_rate:  # carried from the epoch by the mean rate over tau
            omega_b, D, var_omega = self._rate_at(run, m.t, since=st.t)
        elif model.lever_arm and np.any(m.lever_arm_b):
            omega_b, D, var_omega = self._rate_at(run, m.t)
        else:  # the prediction does not use the rate: J_w is zero
            omega_b, D, var_omega = self._no_rate
        dz, H_nav, J = (
            a[0]
            for a in model.predict(
                self.earth,
                m.z[None],
                m.lever_arm_b[None],
                st.pos[None],
                st.v_n[None],
                st.C_nb[None],
                omega_b[None],
                run.last_acc[None],
                np.array([tau]),
            )
        )
        H = np.zeros((model.dim, self.n))
        H[:, :N_NAV] = H_nav
        H[:, N_NAV:] = J @ D * self.scales[N_NAV:]
        Rm = m.R + var_omega * (J @ J.T)
        if model.quantized_by == "gyro":  # the gyros' quantization remainders and injected regressor noise
            Rm = Rm + st.C_nb @ np.diag(run.v_gyro) @ st.C_nb.T
        S = H @ kf.P @ H.T + Rm
        q = float(dz @ np.linalg.solve(S, dz))
        gate = self._gate[model.dim]
        if q > gate:
            run.rejected.append((m.t, m.kind, q))
            log.info("EKF: rejected %s measurement at t = %.4f s (NIS %.1f > gate %.1f)", m.kind, m.t, q, gate)
            run.consecutive += 1
            factor = q / gate
            if run.consecutive % c.inflate_after_rejections == 0 and factor <= MAX_INFLATION:
                kf.P[:N_NAV, :N_NAV] *= factor
                log.warning(
                    "EKF: %d %s measurements in a row rejected (last NIS %.3g > gate %.3g) at t = %.4f s: "
                    "navigation covariance inflated %.3g times",
                    run.consecutive,
                    m.kind,
                    q,
                    gate,
                    m.t,
                    factor,
                )
            if run.consecutive >= c.max_consecutive_rejections:
                raise FilterDivergence(
                    f"EKF stopped at t = {m.t:.3f} s: {run.consecutive} consecutive measurements rejected by the "
                    f"innovation gate (last NIS {q:.3g} > {gate:.3g}); the navigation solution has drifted "
                    f"beyond what the covariance allows"
                )
            return None
        run.consecutive = 0
        run.nis[m.kind].append(q)
        kf.update(dz.reshape(model.dim, 1), R=Rm, H=H)
        self._check(kf, m.t)
        # feedback: the true state is the estimate minus the estimated error
        x = kf.x.ravel() * self.scales
        pos = retract_position(self.earth, st.pos, -x[6:9])
        run.sd.correct(x[0:3], x[3:6], pos)
        run.b_g = run.b_g + x[self.sl_bg]
        run.b_a = run.b_a + x[self.sl_ba]
        if len(self.m_pairs):
            run.M = run.M.copy()
            run.M[self.m_pairs[:, 0], self.m_pairs[:, 1]] += x[self.sl_M]
        if self.p:
            run.K = run.K + x[self.sl_K].reshape(3, self.p)
            run.K_t.append(m.t)
            run.K_hist.append(run.K.copy())
            run.K_sigma.append(self._k_sigma(kf.P))
        kf.x = np.zeros((self.n, 1))
        for k in _RUN_RECORD:
            getattr(run, k).pop()
        self._record(run, pos, st.v_n - x[3:6], rotvec_to_dcm(x[0:3]) @ st.C_nb)
        return x[self.sl_K].reshape(3, self.p) if self.p else None

    def _rate_at(self, run: _Run, t: float, since: float | None = None) -> tuple[np.ndarray, np.ndarray, float]:
        """Compensated body rate at ``t`` (:mod:`compensation.body_rate`: band-limited interpolation
        of the compensated increments around ``t``), or with ``since`` (an epoch) the mean rate
        from ``since`` to ``t`` (:func:`~compensation.body_rate.mean_rate_since`: the angle turned,
        for a model with ``mean_rate``); its sensitivity ``D`` to the sensor states (columns of
        ``b_g, b_a, M, K``; ``b_a`` zero) and the variance of each axis from quantization and
        angle random walk. See docs/decisions.md D24, D25."""
        imu, dt, pr = run.imu, run.sd.dt, self.config.priors
        first, x = body_rate.locate(t, imu.t[0], dt, imu.n_intervals)
        if since is None:
            a, skip = body_rate.weights(x), None
        else:
            a, skip = body_rate.mean_rate_since(first, x, round((since - imu.t[0]) / dt), dt)
        sl = slice(first, first + len(a))
        if self.p:
            R, R_eff, K_lin = self._regressors(run, imu, sl.start, sl.stop)
        else:
            R = R_eff = np.zeros((len(a), 3, 0))
            K_lin = run.K
        dth, _ = compensate(imu.dtheta_b[sl], imu.dv_b[sl], dt, run.b_g, run.b_a, run.M, run.K, R, R_eff, K_lin)
        D = body_rate.sensitivity(dth, R_eff, a, dt, self.m_pairs, self.axes[:, 0])
        D = np.concatenate([D[:, :3], np.zeros((3, 3)), D[:, 3:]], axis=1)
        return (
            body_rate.rate(dth, a, dt),
            D,
            body_rate.noise_variance(a, dt, pr.gyro_quantum_rad, pr.arw_rad_per_sqrt_s, skip),
        )

    def _injected_variance(self, run: _Run) -> np.ndarray:
        """Per-gyro angle variance of the regressor noise the compensator injects: gyro ``j``'s
        output gets ``sum_q K_jq n_w1(axis q)``, ``n_w1`` the noise of the ``w1`` estimate
        (:func:`~compensation.regressors.w1_noise_variance`; the rigid regressors telescope to
        ``w1``, so the injected angle is bounded and white-like from update to update), so
        ``v_j = var(n_w1) sum_q K_jq^2 m_jq``, ``m_jq`` 1 if the output about axis ``q`` of gyro
        ``j`` moved by half a pulse within the differentiator's window around the epoch, 0
        otherwise: the ``w1`` of a constant output is noiseless (see docs/decisions.md D21)."""
        return self._w1_var * np.sum(run.K**2 * run.moved_axes[run.busy_code[run.k]], axis=1)

    def _moved_axes(self, busy: np.ndarray) -> np.ndarray:
        """``m_jq`` (3, p) of :meth:`_injected_variance` for the output axes ``busy`` (3,) that moved."""
        moved = self._axes2 @ busy  # (3, 3): gyro j's i, o, s axes
        if self.config.dynamic_error != "rigid":  # products of several axes' derivatives
            moved = np.repeat(moved.max(axis=1, keepdims=True), self.p, axis=1)
        return moved

    def _remainder_var(self, run: _Run) -> np.ndarray:
        """Variance (rad^2) of each gyro's quantization remainder in the attitude error at the
        current epoch: ``q^2/12`` for the gyros whose output moved within
        ``quantization_memory_s``, 0 for those at rest that long (module docstring)."""
        return self.config.priors.gyro_quantum_rad**2 / 12.0 * run.moving[run.k]

    def _record(self, run: _Run, pos: np.ndarray, v_n: np.ndarray, C_nb: np.ndarray) -> None:
        """Append the navigation state at the current epoch (the last entry is the filter's
        current state, which an update reads as a :class:`~ins_sim.core.nav_state.NavState`)
        and what its reported attitude covariance needs (:meth:`_attitude_covariance`);
        ``run.v_gyro``: the per-gyro angle variance at the epoch, which attitude updates add to
        their ``R``."""
        run.idx.append(run.k)
        run.pos.append(pos)
        run.v.append(v_n)
        run.C.append(C_nb)
        run.P_nav.append(run.kf.P[:N_NAV, :N_NAV].copy())
        # the actual attitude error also holds the quantization remainders of the gyros that moved
        v = self._remainder_var(run)
        if self.p:
            v = v + self._injected_variance(run)
        run.v_gyro = v
        run.v_extra.append(v)

    def _attitude_covariance(self, run: _Run) -> np.ndarray:
        """``(n, 3, 3)``: the reported attitude covariance at each recorded epoch, the filter's
        ``P_phi`` plus ``C_nb diag(v) C_nb^T`` with ``v`` the per-gyro variance of the
        quantization remainders and of the regressor noise the compensator injects
        (:meth:`_injected_variance`)."""
        C = np.array(run.C)
        return np.array(run.P_nav)[:, 0:3, 0:3] + np.einsum("nij,nj,nkj->nik", C, np.array(run.v_extra), C)

    def _result(self, imu: ImuData, run: _Run, wall: float) -> EstimationResult:
        idx = np.array(run.idx)
        errs: NavErrors = nav_errors(
            imu.t[idx],
            np.array(run.pos),
            np.array(run.v),
            np.array(run.C),
            imu.pos[idx],
            imu.v_n[idx],
            imu.C_nb[idx],
            self.earth,
        )
        P_att = self._attitude_covariance(run)
        nees = np.einsum("ni,nij,nj->n", errs.phi_n, np.linalg.inv(P_att), errs.phi_n)
        nav_sigma = np.sqrt(
            np.concatenate([np.einsum("nii->ni", P_att), np.einsum("nii->ni", np.array(run.P_nav))[:, 3:N_NAV]], axis=1)
        )
        P = run.kf.P * np.outer(self.scales, self.scales)
        sig = np.sqrt(np.diag(P))
        K_true = np.asarray(imu.K_true, dtype=float)
        if K_true.shape != (3, self.p):
            K_true = np.full((3, self.p), np.nan)
        M_sigma = np.zeros((3, 3))
        for q_i, (i, j) in enumerate(self.m_pairs):
            M_sigma[i, j] = sig[self.sl_M][q_i]
        return EstimationResult(
            method="ekf",
            state_names=self.state_names,
            nav_errors=errs,
            nav_sigma=nav_sigma,
            K_hat=run.K,
            K_true=K_true,
            K_cov=P[self.sl_K, self.sl_K],
            K_history_t=np.array(run.K_t),
            K_history=np.array(run.K_hist).reshape(len(run.K_hist), 3, self.p),
            K_history_sigma=np.array(run.K_sigma).reshape(len(run.K_sigma), 3, self.p),
            sensor_hat={
                "gyro_bias_rad_per_s": run.b_g,
                "accel_bias_m_per_s2": run.b_a,
                "gyro_scale_factor": np.diag(run.M).copy(),
                "gyro_matrix": run.M.copy(),
            },
            sensor_sigma={
                "gyro_bias_rad_per_s": sig[self.sl_bg],
                "accel_bias_m_per_s2": sig[self.sl_ba],
                "gyro_scale_factor": np.diag(M_sigma).copy(),
                "gyro_matrix": M_sigma,
            },
            nis={k: np.array(v) for k, v in run.nis.items()},
            nees_attitude=nees,
            rejected=run.rejected,
            wall_s=wall,
        )
