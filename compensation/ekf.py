"""Closed-loop (feedback) error-state EKF with the dynamic-error coefficients as states.

Built on ``filterpy.kalman.KalmanFilter``: ``predict(F=Phi, Q=Q)`` with the transition and
process noise below, ``update(z, R, H)`` with our Jacobian (filterpy applies the Joseph form
``(I-KH)P(I-KH)^T + KRK^T``, so the covariance stays symmetric positive definite).

State (errors of the current estimates; names in :attr:`AugmentedEkf.state_names`):

- ``phi_n (3), dv_n (3), dr_n (3)``: navigation error, estimate minus truth
  (:mod:`compensation.ins_error_model`);
- ``b_g (3)`` rad/s, ``b_a (3)`` m/s^2: residual gyro/accelerometer biases;
- gyro error matrix entries ``M_ij`` (``gyro_errors``): ``"scale_factor"`` (the diagonal:
  needed to separate K1 from scale factor, PHYSICS.md §5), ``"full"`` (plus the six axis
  misalignments: a lab calibration needs them, 5″ of misalignment under 0.06 rad of
  vibration is 0.3″ of attitude), or ``"none"``;
- ``K (3p)``: residual dynamic-error coefficients of the three gyros in the identifiable set
  of the chosen model (``dynamic_error``), or none;
Gyro quantization (``gyro_quantum_rad > 0``, ``q``): the integrated output of each gyro is
off by a bounded remainder, uniform over one pulse once the gyro's angle has moved. The
remainder is not a state: the attitude updates carry it in ``R`` as ``C_nb diag(v) C_nb^T``
and the reported attitude covariance includes it, with ``v_j = q^2/12`` while gyro ``j``'s
output (body axis ``j``, nominal geometry) has moved by half a pulse or more within the last
``quantization_memory_s`` (or the record is younger than that: an Earth-rate gyro sweeps a
pulse in 0.23 s before its output shows it), and 0 once it has stood still that long (a
standing remainder is an attitude offset the updates absorb). The remainder of a slowly
turning gyro is a sawtooth, and that of one hovering at a pulse boundary toggles by a whole
pulse: neither is renewed at every update, nor absorbed (it sits in ``R``, and against it
the filter's attitude follows the reference only slowly). An earlier moment match counted
only the part swept since the previous update (``q^2 p(1-p)``, ``p`` = range / q): on a lab
calibration the Earth-rate axis then had R of about (0.43")^2 against an actual remainder
variance of (0.7")^2 = q^2/12 (NIS 3 on that axis alone), a gyro hovering at a boundary
gave runs of 2.3" innovations, 50 rejections in a row, and on a table at rest the attitude
updates were gated from 0.1 s on. Treating it as white ``q^2/12`` on every axis at all
times left the NIS at 2.2 instead of 3 (a gyro at rest has no remainder left to see).

Regressor noise: the compensator applies K̂ to regressors estimated from the quantized output,
injecting ``K̂ n_w1`` into each gyro's angle (bounded: the rigid regressors telescope to
``w1``); attitude updates add its covariance to ``R`` and the reported attitude sigmas include
it (:meth:`AugmentedEkf._injected_attitude_cov`), for the axes whose output moved within the
differentiator's window (the output of a gyro at rest is constant and so is its ``w1``).
Left out, it put the lab calibration's attitude NIS near 5 and let unobservable coefficients
wander until the filter diverged.

Sensor states are scaled internally (``STATE_SCALES``) so the covariance stays well
conditioned (K ~ 1e-7 s^2 next to positions ~ 1 m).

The compensator (:func:`compensate`): ``dtheta_c = (I + M)^-1 (dtheta_m - b_g dt - R K)``,
``dv_c = dv_m - b_a dt``. Regressors ``R`` (:mod:`compensation.regressors`) are recomputed
for every propagation step from increments already compensated with the current ``K``: the
gyro output contains the dynamic error itself, ``omega (1 + (f/f_n)^2)`` for a tone, so
regressors from raw output overstate ``omega_dot`` by the weighted ``(f/f_n)^2`` (4.7% on the
lab-calibration tones, 28% with K x100 at 20 Hz) and bias K by as much. Rigid model: the exact
fixed point through the inverse filter (:func:`~compensation.fixed_point.rigid_compensation_kernel`)
for every K̂, and the transition and measurement Jacobians use the sensitivity form ``R_eff``
of :func:`~compensation.fixed_point.compensated_regressors` (the compensated output moves with
K by ``R / (1 + |K| (2 pi f)^2)`` for a tone, not by ``R``). Switching from raw to compensated
regressors once K was known to 10%, as an earlier version did, changed the meaning of the K
state mid-run by 22% at K x100 and the jump was absorbed by the cross-axis coefficients.

Propagation over a step of ``M`` IMU samples (``propagation_samples``): navigation block
``Phi = I + F T + (F T)^2 / 2`` with ``F`` (:func:`~compensation.ins_error_model.nav_error_matrix`)
at the step's middle epoch and mean specific force; sensor columns accumulated sample by
sample, the velocity response mirroring the strapdown's sculling terms
(``compensation._ekf_kernels.sensor_columns``); process noise ``Q = diag(q) T`` from angle
and velocity random walk and bias random walks (first order in ``T``).

Measurements (:mod:`compensation.aiding`) are applied at the last coning-group epoch at or
before their time and extrapolated over the remainder; measurements in the last
``FIR_HALF_LENGTH`` samples (beyond the regressor look-ahead) are listed in ``rejected``
with NIS NaN and logged. Innovation gating at the chi-square
quantile ``gate_probability`` (3 dof), rejections logged (``logging`` and the result's
``rejected``). A non-finite or non-positive covariance diagonal, or
``max_consecutive_rejections`` rejections in a row, stops the run with
:class:`FilterDivergence` saying why.
"""

from __future__ import annotations

import copy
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
from ins_sim.core.rotations import rotvec_to_dcm3
from ins_sim.sensors.geometry import NOMINAL_GYRO_AXES
from ins_sim.strapdown.mechanization import CONING_SAMPLES, Strapdown

from . import aiding, body_rate
from ._ekf_kernels import propagate_step
from .fixed_point import compensated_regressors
from .ins_error_model import N_NAV
from .regressors import FIR_HALF_LENGTH, FIR_PASS, gyro_regressors, rate_derivatives, w1_noise_variance
from .results import EstimationResult

log = logging.getLogger(__name__)

#: The fixed-point regressors' linearisation point ``K_lin`` moves to K̂ once the remainder of
#: the first-order expansion of :func:`compensate` could reach this fraction of the output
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
#: Gyro error matrix entries estimated for each ``gyro_errors`` option.
GYRO_ERRORS = {
    "none": (),
    "scale_factor": ((0, 0), (1, 1), (2, 2)),
    "full": ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)),
}


class FilterDivergence(RuntimeError):
    """The filter's covariance or innovations say its estimate can no longer be trusted."""


@dataclass(frozen=True)
class EkfConfig:
    """Filter design (SI units). ``dynamic_error``: ``None`` (no K states) or a model kind of
    :mod:`ins_sim.sensors.dynamic_error`; its identifiable set is estimated. Priors:
    ``sigma_accel_bias0_m_per_s2`` one number or three (body x, y, z, :func:`per_axis_sigma`),
    ``sigma_gyro_matrix0`` one number or a 3x3 table (row: gyro, column: body axis) of which
    the ``gyro_errors`` entries are used (:func:`gyro_matrix_sigma`)."""

    dynamic_error: str | None = "rigid"
    gyro_errors: str = "scale_factor"
    coning: str = "two-sample"
    propagation_samples: int = 20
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
    quantization_memory_s: float = 1.0
    gate_probability: float = 0.999999
    max_consecutive_rejections: int = 50
    max_relinearizations: int = 4
    relinearization_threshold: float = 1e-2
    gyro_axes_b: tuple = NOMINAL_GYRO_AXES

    def __post_init__(self) -> None:
        if self.coning not in CONING_SAMPLES:
            raise ValueError(f"EkfConfig.coning = {self.coning!r}: allowed {', '.join(CONING_SAMPLES)}")
        if self.gyro_errors not in GYRO_ERRORS:
            raise ValueError(f"EkfConfig.gyro_errors = {self.gyro_errors!r}: allowed {', '.join(GYRO_ERRORS)}")
        n = CONING_SAMPLES[self.coning]
        if not (
            isinstance(self.propagation_samples, int)
            and self.propagation_samples >= n
            and self.propagation_samples % n == 0
        ):
            raise ValueError(
                f"EkfConfig.propagation_samples = {self.propagation_samples!r}: must be a positive "
                f"multiple of {n} (samples per {self.coning} update)"
            )
        object.__setattr__(
            self,
            "sigma_accel_bias0_m_per_s2",
            per_axis_sigma("EkfConfig", "sigma_accel_bias0_m_per_s2", self.sigma_accel_bias0_m_per_s2),
        )
        gyro_matrix_sigma("EkfConfig", self.sigma_gyro_matrix0, ())
        for name in (
            "sigma_attitude0_rad",
            "sigma_velocity0_m_per_s",
            "sigma_position0_m",
            "sigma_gyro_bias0_rad_per_s",
            "sigma_K0_s2",
        ):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0.0):
                raise ValueError(f"EkfConfig.{name} = {v!r}: must be finite and > 0")
        for name in (
            "arw_rad_per_sqrt_s",
            "vrw_m_per_s_per_sqrt_s",
            "gyro_bias_rw_rad_per_s_per_sqrt_s",
            "accel_bias_rw_m_per_s2_per_sqrt_s",
            "gyro_quantum_rad",
        ):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0.0):
                raise ValueError(f"EkfConfig.{name} = {v!r}: must be finite and >= 0")
        check_flexible_bending("EkfConfig", self.flexible_bending)
        if not (np.isfinite(self.quantization_memory_s) and self.quantization_memory_s > 0.0):
            raise ValueError(
                f"EkfConfig.quantization_memory_s = {self.quantization_memory_s!r}: must be finite and > 0"
            )
        if self.sigma_K0_cross_s2 is not None and not (
            np.isfinite(self.sigma_K0_cross_s2) and self.sigma_K0_cross_s2 > 0.0
        ):
            raise ValueError(
                f"EkfConfig.sigma_K0_cross_s2 = {self.sigma_K0_cross_s2!r}: must be finite and > 0, or None"
            )
        if not (isinstance(self.max_relinearizations, int) and 0 <= self.max_relinearizations <= 20):
            raise ValueError(
                f"EkfConfig.max_relinearizations = {self.max_relinearizations!r}: must be an integer in [0, 20]"
            )
        if not (np.isfinite(self.relinearization_threshold) and self.relinearization_threshold > 0.0):
            raise ValueError(
                f"EkfConfig.relinearization_threshold = {self.relinearization_threshold!r}: must be finite and > 0"
            )
        if not 0.5 < self.gate_probability < 1.0:
            raise ValueError(f"EkfConfig.gate_probability = {self.gate_probability!r}: must be in (0.5, 1)")


def _band_w2(dt: float) -> float:
    """``(2 pi f)^2`` at the top of the regressors' band, ``f = FIR_PASS / dt`` (rad/s)^2: where
    a K change moves the compensation kernel most within the band."""
    return (2.0 * np.pi * FIR_PASS / dt) ** 2


def per_axis_sigma(owner: str, name: str, value) -> tuple[float, float, float]:
    """A prior sigma given for all three body axes at once (a number) or per axis (three
    numbers), each finite and > 0, as a tuple of three floats."""
    v = np.asarray(value, dtype=float) if np.ndim(value) <= 1 else None
    if v is None or v.shape not in ((), (3,)) or not np.all(np.isfinite(v) & (v > 0.0)):
        raise ValueError(
            f"{owner}.{name} = {value!r}: must be a number or three numbers (body x, y, z), each finite and > 0"
        )
    return tuple(float(x) for x in np.broadcast_to(v, (3,)))


def gyro_matrix_sigma(owner: str, value, pairs) -> np.ndarray:
    """Prior sigmas of the gyro error matrix entries ``pairs`` (``(i, j)`` each), from
    ``sigma_gyro_matrix0``: one number for every entry or a 3x3 table, each finite and > 0."""
    v = np.asarray(value, dtype=float) if np.ndim(value) <= 2 else None
    if v is None or v.shape not in ((), (3, 3)) or not np.all(np.isfinite(v) & (v > 0.0)):
        raise ValueError(
            f"{owner}.sigma_gyro_matrix0 = {value!r}: must be a number or a 3x3 table (rows: gyros "
            f"x, y, z; columns: body axes), each finite and > 0"
        )
    table = np.broadcast_to(v, (3, 3))
    return np.array([table[i, j] for i, j in pairs])


def check_flexible_bending(owner: str, bending) -> None:
    """``flexible_bending``: None or ``(compliance_s2, lag_s)``, both finite and > 0."""
    if bending is not None and not (
        np.shape(bending) == (2,) and np.all(np.isfinite(bending)) and np.all(np.asarray(bending) > 0.0)
    ):
        raise ValueError(
            f"{owner}.flexible_bending = {bending!r}: must be None or (compliance_s2, lag_s), both finite and > 0"
        )


def _offset(earth: E.EarthModel, pos: np.ndarray, d_n: np.ndarray) -> np.ndarray:
    """``pos`` moved by the small NED vector ``d_n`` (first order in ``d_n/R``: exact to 1e-7 m
    for the metre-level corrections of a feedback step)."""
    if isinstance(earth, E.FlatEarth):
        return pos + d_n
    r_m, r_n = E.principal_radii(pos[0])
    h = pos[2]
    return pos + np.array([d_n[0] / (r_m + h), d_n[1] / ((r_n + h) * np.cos(pos[0])), -d_n[2]])


def n_coefficients(kind: str | None) -> int:
    """Identifiable coefficients per gyro of a dynamic-error model (0 for ``None``)."""
    from ins_sim.sensors.dynamic_error import IDENTIFIABLE_NAMES

    return 0 if kind is None else len(IDENTIFIABLE_NAMES[kind])


def k_prior_sigma(
    kind: str | None, sigma_K1: float, sigma_cross: float | None, bending: tuple[float, float] | None = None
) -> np.ndarray:
    """Prior 1-sigma of each identifiable coefficient of one gyro: ``sigma_K1`` for all, except
    the rigid model's K2, K3 (the dither-axis misalignment terms, ``K2 ~ theta K1`` with
    ``theta`` ~20": PHYSICS.md §3), which get ``sigma_cross`` when given. A prior 10x K1 on
    them let a K x100 filter's first updates put them where the compensation filter has no
    inverse, with attitude swings of degrees.

    Flexible models, with ``bending = (c, tau)`` (the largest bending compliance ``1/omega_b^2``,
    s^2, and lag ``2 xi_b / omega_b``, s, of the triad): their coefficients after K1 carry
    other units (:func:`ins_sim.sensors.dynamic_error.flexible_coefficients`: ``K2 = K3 =
    K1 (k_s - k_o)``, ``K5, K6 ~ K1 k tau``), so ``K2=K3`` (printed: ``K2+K6``, ``K3+K5``) get
    ``sigma_K1 c`` and ``K5``, ``K6`` (printed: ``K4``) ``sigma_K1 c tau``. ``sigma_K1`` on them
    (s^2 on coefficients of order 1e-16 s^4 and 1e-20 s^5) made the missile filter's attitude
    sigma 18-45 rad after 0.1 s, and its first lever-arm update turned the attitude by 51 deg."""
    p = n_coefficients(kind)
    sig = np.full(p, float(sigma_K1))
    if kind == "rigid" and sigma_cross is not None:
        sig[1:] = sigma_cross
    elif kind in ("flexible_corrected", "flexible_printed") and bending is not None:
        c, tau = bending
        sig[1:3] = sigma_K1 * c
        sig[3 if kind == "flexible_printed" else 2 :] = sigma_K1 * c * tau
    return sig


def output_range(dtheta: np.ndarray, before: int, after: int) -> np.ndarray:
    """``(N+1, 3)``: at each epoch ``k``, the range (max - min) of each axis's integrated output
    over the epochs ``k - before .. k + after`` (cut at the record's ends)."""
    angle = np.concatenate([np.zeros((1, 3)), np.cumsum(np.asarray(dtheta, dtype=float), axis=0)])
    size = before + after + 1
    # scipy's window for output k starts at k - size // 2 - origin; mode "nearest" repeats the end
    # epochs, which leaves the range of the part inside the record
    kw = {"size": size, "axis": 0, "mode": "nearest", "origin": before - size // 2}
    return maximum_filter1d(angle, **kw) - minimum_filter1d(angle, **kw)


def compensate(
    dtheta: np.ndarray,
    dv: np.ndarray,
    dt: float,
    b_g: np.ndarray,
    b_a: np.ndarray,
    M: np.ndarray,
    K: np.ndarray,
    R: np.ndarray | None,
    R_eff: np.ndarray | None = None,
    K_lin: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The compensator: ``((I + M)^-1 (dtheta - b_g dt - R K), dv - b_a dt)`` (module docstring).

    ``M`` is the 3x3 gyro error matrix, ``R`` ``(N, 3, p)`` and ``K`` ``(3, p)``; R/K may be empty.
    With ``R_eff`` and ``K_lin``: ``R`` are the fixed-point regressors for ``K_lin`` and
    ``R_eff`` their sensitivity form (:func:`~compensation.fixed_point.compensated_regressors`);
    the dynamic term is then the first-order expansion of ``R(K) K`` about ``K_lin``,
    ``R K_lin + R_eff (K - K_lin) = R K + (R_eff - R)(K - K_lin)`` (``d(R(K) K)/dK = R_eff``), the
    fixed point for ``K`` up to ``(|K - K_lin| (2 pi f)^2)^2``.
    """
    dyn = np.einsum("njp,jp->nj", R, K) if R is not None and K.size else 0.0
    if R_eff is not None and K.size:
        dyn = dyn + np.einsum("njp,jp->nj", R_eff - R, K - K_lin)
    return (dtheta - b_g * dt - dyn) @ np.linalg.inv(np.eye(3) + M).T, dv - b_a * dt


@dataclass(frozen=True)
class _Nav:
    """Navigation state at an epoch (internal: no validation on the hot path)."""

    t: float
    pos: np.ndarray
    v_n: np.ndarray
    C_nb: np.ndarray


@dataclass
class _Run:
    """Mutable state of one filtering run."""

    kf: KalmanFilter
    sd: Strapdown
    b_g: np.ndarray
    b_a: np.ndarray
    M: np.ndarray
    K: np.ndarray
    state: _Nav
    k: int = 0
    last_acc: np.ndarray = field(default_factory=lambda: np.zeros(3))
    consecutive: int = 0
    imu: ImuData | None = None
    R_given: np.ndarray | None = None
    K_regressors: np.ndarray | None = None
    R_cache: tuple | None = None
    R_raw: np.ndarray | None = None
    moving: np.ndarray | None = None
    busy: np.ndarray | None = None
    idx: list = field(default_factory=list)
    pos: list = field(default_factory=list)
    v: list = field(default_factory=list)
    C: list = field(default_factory=list)
    P_nav: list = field(default_factory=list)
    v_extra: list = field(default_factory=list)
    K_t: list = field(default_factory=list)
    K_hist: list = field(default_factory=list)
    K_sigma: list = field(default_factory=list)
    nis: dict = field(default_factory=lambda: {kind: [] for kind in aiding.KINDS})
    rejected: list = field(default_factory=list)


#: ``_Run`` fields an update interval changes: lists (truncated on restore) and small values (copied)
_RUN_LISTS = ("idx", "pos", "v", "C", "P_nav", "v_extra", "K_t", "K_hist", "K_sigma", "rejected")
_RUN_SMALL = ("b_g", "b_a", "M", "K", "K_regressors", "R_cache", "state", "k", "last_acc", "consecutive")


class AugmentedEkf:
    """The augmented EKF (module docstring). ``run`` processes one record."""

    def __init__(self, config: EkfConfig, earth: E.EarthModel):
        from ins_sim.sensors.dynamic_error import IDENTIFIABLE_NAMES

        self.config = config
        self.earth = earth
        self.p = n_coefficients(config.dynamic_error)
        self.m_pairs = np.array(GYRO_ERRORS[config.gyro_errors], dtype=np.int64).reshape(-1, 2)
        names = [f"phi_{a}" for a in "NED"] + [f"dv_{a}" for a in "NED"] + [f"dr_{a}" for a in "NED"]
        names += [f"b_g_{a}" for a in "xyz"] + [f"b_a_{a}" for a in "xyz"]
        names += [f"M_{'xyz'[i]}{'xyz'[j]}" for i, j in self.m_pairs]
        if self.p:
            names += [f"{k}_{a}" for a in "xyz" for k in IDENTIFIABLE_NAMES[config.dynamic_error]]
        self.state_names = tuple(names)
        self.n = len(names)
        i = N_NAV
        self.sl_bg, self.sl_ba = slice(i, i + 3), slice(i + 3, i + 6)
        i += 6
        self.sl_M = slice(i, i + len(self.m_pairs))
        self.sl_K = slice(self.sl_M.stop, self.sl_M.stop + 3 * self.p)
        self.n_sensor_cols = self.n - N_NAV
        scales = np.ones(self.n)
        scales[self.sl_bg] = STATE_SCALES["b_g"]
        scales[self.sl_ba] = STATE_SCALES["b_a"]
        scales[self.sl_M] = STATE_SCALES["M"]
        scales[self.sl_K] = STATE_SCALES["K"]
        self.scales = scales
        self._gate = chi2.ppf(config.gate_probability, 3)
        self.axes = np.asarray(config.gyro_axes_b, dtype=float)
        self._axes2 = self.axes**2
        self._w1_var = 0.0  # set per record (depends on its interval): w1_noise_variance
        self._Q: dict[float, np.ndarray] = {}

    # ----------------------------------------------------------------------------------
    def _initial_covariance(self) -> np.ndarray:
        c = self.config
        sig = (
            np.concatenate(
                [
                    np.full(3, c.sigma_attitude0_rad),
                    np.full(3, c.sigma_velocity0_m_per_s),
                    np.full(3, c.sigma_position0_m),
                    np.full(3, c.sigma_gyro_bias0_rad_per_s),
                    np.asarray(c.sigma_accel_bias0_m_per_s2),
                    gyro_matrix_sigma("EkfConfig", c.sigma_gyro_matrix0, self.m_pairs),
                    np.tile(k_prior_sigma(c.dynamic_error, c.sigma_K0_s2, c.sigma_K0_cross_s2, c.flexible_bending), 3),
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
        c = self.config
        q = np.zeros(self.n)
        q[0:3] = c.arw_rad_per_sqrt_s**2
        q[3:6] = c.vrw_m_per_s_per_sqrt_s**2
        q[self.sl_bg] = c.gyro_bias_rw_rad_per_s_per_sqrt_s**2
        q[self.sl_ba] = c.accel_bias_rw_m_per_s2_per_sqrt_s**2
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
        measurements: list[aiding.Measurement],
        initial: NavState,
        regressors: np.ndarray | None = None,
    ) -> EstimationResult:
        """Filter the record ``imu`` with ``measurements`` from ``initial``.

        ``regressors`` (N, 3, p) replaces the ones estimated from the compensated output
        (ablation with truth regressors). Raises ValueError for measurements out of time
        order or outside the record, :class:`FilterDivergence` if the filter diverges.
        """
        t_start = time.perf_counter()
        c = self.config
        dt = imu.dt
        N = imu.n_intervals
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

        kf = KalmanFilter(dim_x=self.n, dim_z=3)
        kf.x = np.zeros((self.n, 1))
        kf.P = self._initial_covariance()
        run = _Run(
            kf,
            Strapdown(initial, dt, self.earth, c.coning),
            np.zeros(3),
            np.zeros(3),
            np.zeros((3, 3)),
            np.zeros((3, self.p)),
            _Nav(initial.t, initial.pos, initial.v_n, initial.C_nb),
        )
        run.imu = imu
        run.R_given = regressors
        # which outputs moved (by half a pulse) lately: their quantization remainder is in the
        # attitude error (module docstring); and within the regressor differentiator's window:
        # their w1 carries quantization noise
        W, half_pulse = max(1, round(c.quantization_memory_s / dt)), 0.5 * c.gyro_quantum_rad
        run.moving = output_range(imu.dtheta_b, W, 0) >= half_pulse
        run.moving[:W] = True  # no history yet: the remainder may be drifting unseen
        run.busy = output_range(imu.dtheta_b, FIR_HALF_LENGTH, FIR_HALF_LENGTH) >= half_pulse
        self._w1_var = w1_noise_variance(dt, c.gyro_quantum_rad, c.arw_rad_per_sqrt_s) if regressors is None else 0.0
        estimated = bool(self.p) and regressors is None  # regressors from the measured output
        if estimated:
            w = rate_derivatives(imu.dtheta_b, dt)
            run.R_raw = gyro_regressors(c.dynamic_error, self.axes, *w, dt)
            kf.P[0:3, 0:3] += self._start_attitude_cov(w[0][: START_INTERVALS + FIR_HALF_LENGTH + 1], initial.C_nb)
        self._record(run)
        # the regressor estimate looks ahead FIR_HALF_LENGTH samples: the filter ends that early
        usable = N - (FIR_HALF_LENGTH + 1 if estimated else 0)
        k_end = usable - (usable % group)
        epochs = np.floor((times - imu.t[0]) / dt / group + 1e-9).astype(int) * group
        k_start = START_INTERVALS if estimated else 0
        for m, epoch in zip(measurements, epochs):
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
            snap = self._snapshot(run) if self.p and c.max_relinearizations and self._may_relinearize(run, dt) else None
            self._propagate(run, imu, int(epoch))
            x_K = self._update(run, m)
            for _ in range(c.max_relinearizations if snap is not None else 0):
                if x_K is None or not self._nonlinear(run, x_K, dt):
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
        c = self.config
        sig = k_prior_sigma(c.dynamic_error, c.sigma_K0_s2, c.sigma_K0_cross_s2, c.flexible_bending)
        out = np.zeros((3, 3))
        for j in range(3):
            peak = np.abs(w1_b @ self.axes[j].T).max(axis=0)  # (3,): input, output, spin
            u = C_nb @ self.axes[j][0]
            out += np.sum((sig[:3] * peak) ** 2) * np.outer(u, u)
        return out

    def _k_sigma(self, P: np.ndarray) -> np.ndarray:
        """``(3, p)``: the 1-sigma of the K states in ``P`` (physical units, s^2 for K1)."""
        return np.sqrt(np.diag(P)[self.sl_K]).reshape(3, self.p) * STATE_SCALES["K"]

    def _nonlinear(self, run: _Run, x_K: np.ndarray, dt: float) -> bool:
        """Whether a K correction calls for relinearising: it changes the compensated
        regressors noticeably, ``|dK1| (2 pi f)^2`` (the relative change of the compensation
        kernel at the top of the regressors' band, ``f = FIR_PASS / dt``) above
        ``relinearization_threshold``, and it is larger than the posterior sigma of that K1 (the
        large first corrections, not the steady trickle of later updates)."""
        big = np.abs(x_K[:, 0]) > self._k_sigma(run.kf.P)[:, 0]
        return bool(np.any(big & (np.abs(x_K[:, 0]) * _band_w2(dt) > self.config.relinearization_threshold)))

    def _may_relinearize(self, run: _Run, dt: float) -> bool:
        """Whether the next update can pass the kernel-change test of :meth:`_nonlinear` (else no
        snapshot is needed). An accepted update's K correction ``x = P H^T S^-1 dz`` obeys
        ``x_i^2 <= NIS (sigma_i^2 - sigma_i,post^2) < gate sigma_i^2`` (Cauchy-Schwarz), and K
        has no process noise, so the current sigma bounds it."""
        sig = self._k_sigma(run.kf.P)[:, 0]
        return bool(np.any(np.sqrt(self._gate) * sig * _band_w2(dt) > self.config.relinearization_threshold))

    def _snapshot(self, run: _Run) -> dict:
        """What an update interval changes in ``run`` (for the iterated update)."""
        lists = {k: len(getattr(run, k)) for k in _RUN_LISTS}
        return {
            "x": run.kf.x.copy(),
            "P": run.kf.P.copy(),
            "sd": run.sd.copy(),
            "small": {k: copy.copy(getattr(run, k)) for k in _RUN_SMALL},
            "lists": lists,
            "nis": {k: len(v) for k, v in run.nis.items()},
        }

    def _restore(self, run: _Run, snap: dict) -> None:
        run.kf.x, run.kf.P = snap["x"].copy(), snap["P"].copy()
        run.sd = snap["sd"].copy()
        for k, v in snap["small"].items():
            setattr(run, k, copy.copy(v))
        for k, n in snap["lists"].items():
            del getattr(run, k)[n:]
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
        :func:`compensate` expands the fixed point with. Rigid: the exact fixed point, with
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
        kind, dt, K = self.config.dynamic_error, imu.dt, run.K.copy()
        sig = self._k_sigma(run.kf.P)
        if kind == "rigid":
            # the compensation filter exists for K1 <= 0 only (the flexure lags): an undetermined
            # gyro's K1 estimate that wanders above 0 is taken as 0 for its regressors
            K[:, 0] = np.minimum(K[:, 0], 0.0)
        else:
            K = np.where(sig[:, :1] < 0.1 * np.abs(K[:, :1]), K, 0.0)
        if not np.any(K):
            R = run.R_raw[start:stop]
            return R, R, zero
        if (
            run.K_regressors is None
            or run.K_regressors.shape != K.shape
            or np.max(_band_w2(dt) * (K - run.K_regressors) ** 2 / sig) > REGRESSOR_LINEARISATION_TOL
        ):
            run.K_regressors = K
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
            R, R_eff = compensated_regressors(kind, self.axes, imu.dtheta_b[lo:hi], dt, K)
        except ValueError as exc:  # a rigid K1 of the unphysical sign has no inverse: raw regressors
            log.warning("EKF: %s; regressors from the raw output", exc)
            R = run.R_raw[start:stop]
            return R, R, zero
        run.R_cache = (K, start, R[start - lo : end - lo], R_eff[start - lo : end - lo])
        return R[start - lo : stop - lo], R_eff[start - lo : stop - lo], K

    def _propagate(self, run: _Run, imu: ImuData, target: int) -> None:
        """Strapdown and covariance propagation from ``run.k`` to the IMU epoch ``target``
        (:func:`~compensation._ekf_kernels.propagate_step`, then filterpy's ``predict``)."""
        c, dt = self.config, imu.dt
        while run.k < target:
            m_end = min(run.k + c.propagation_samples, target)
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
            t_end = imu.t[0] + m_end * dt
            self._check(run.kf, t_end)
            run.state = _Nav(t_end, pos, v_n, C_nb)
            run.k = m_end
            self._record(run)

    def _update(self, run: _Run, m: aiding.Measurement) -> np.ndarray | None:
        """Gate, update, feed back (module docstring); the K correction applied (None if gated)."""
        c, kf, st = self.config, run.kf, run.state
        tau = m.t - st.t
        if m.kind == "attitude":  # carried from the epoch by the mean rate over tau
            omega_b, D, var_omega = self._rate_at(run, m.t, since=st.t)
        elif m.kind != "zupt" and np.any(m.lever_arm_b):
            omega_b, D, var_omega = self._rate_at(run, m.t)
        else:  # the model does not use the rate (no lever arm): rate_jacobian is zero
            omega_b, D, var_omega = np.zeros(3), np.zeros((3, self.n - N_NAV)), 0.0
        dz, H_nav = aiding.predict(m, self.earth, st.pos, st.v_n, st.C_nb, omega_b, run.last_acc, tau)
        J = aiding.rate_jacobian(m, st.C_nb, omega_b, tau)
        H = np.zeros((3, self.n))
        H[:, :N_NAV] = H_nav
        H[:, N_NAV:] = J @ D * self.scales[N_NAV:]
        Rm = m.R + var_omega * (J @ J.T)
        if m.kind == "attitude" and self.p:
            Rm = Rm + self._injected_attitude_cov(run, st.C_nb)
        if m.kind == "attitude" and c.gyro_quantum_rad > 0.0:
            Rm = Rm + st.C_nb @ np.diag(self._remainder_var(run)) @ st.C_nb.T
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
                    f"beyond what the covariance allows"
                )
            return None
        run.consecutive = 0
        run.nis[m.kind].append(q)
        kf.update(dz.reshape(3, 1), R=Rm, H=H)
        self._check(kf, m.t)
        # feedback: the true state is the estimate minus the estimated error
        x = kf.x.ravel() * self.scales
        pos = _offset(self.earth, st.pos, -x[6:9])
        run.sd.correct(x[0:3], x[3:6], pos)
        run.state = _Nav(st.t, pos, st.v_n - x[3:6], rotvec_to_dcm3(x[0:3]) @ st.C_nb)
        run.b_g = run.b_g + x[self.sl_bg]
        run.b_a = run.b_a + x[self.sl_ba]
        for q_i, (i, j) in enumerate(self.m_pairs):
            run.M[i, j] += x[self.sl_M][q_i]
        if self.p:
            run.K = run.K + x[self.sl_K].reshape(3, self.p)
            run.K_t.append(m.t)
            run.K_hist.append(run.K.copy())
            run.K_sigma.append(self._k_sigma(kf.P))
        kf.x = np.zeros((self.n, 1))
        for lst in (run.idx, run.pos, run.v, run.C, run.P_nav, run.v_extra):
            lst.pop()
        self._record(run)
        return x[self.sl_K].reshape(3, self.p) if self.p else None

    def _rate_at(self, run: _Run, t: float, since: float | None = None) -> tuple[np.ndarray, np.ndarray, float]:
        """Compensated body rate at ``t`` (:mod:`compensation.body_rate`: band-limited interpolation
        of the compensated increments around ``t``), or with ``since`` (an epoch) the mean rate
        from ``since`` to ``t`` (:func:`~compensation.body_rate.mean_rate_weights`: an attitude
        measurement between epochs is predicted with the angle turned, not the rate at its
        time times ``tau``, which is off by ``omega_dot tau^2 / 2``: 580" at 100 rad/s^2 over
        7.5 ms), its sensitivity ``D``
        to the sensor states (columns of ``b_g, b_a, M, K``; ``b_a`` zero) and the variance of
        each axis from quantization and angle random walk. The lever-arm velocity needs it:
        under vibration the rate changes by ``omega_dot dt`` within an interval and carries
        the dynamic error ``K1 omega''``."""
        imu, dt, c = run.imu, run.sd.dt, self.config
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
            body_rate.noise_variance(a, dt, c.gyro_quantum_rad, c.arw_rad_per_sqrt_s, skip),
        )

    def _injected_attitude_cov(self, run: _Run, C_nb: np.ndarray) -> np.ndarray:
        """Attitude covariance of the regressor noise the compensator injects: gyro ``j``'s
        output gets ``sum_q K_jq n_w1(axis q)`` with ``n_w1`` the noise of the ``w1`` estimate
        (:func:`~compensation.regressors.w1_noise_variance`; the rigid regressors telescope to
        ``w1``, so the injected angle is bounded and white-like from update to update). In NED:
        ``C_nb diag(v) C_nb^T`` with ``v`` from :meth:`_injected_variance`."""
        return C_nb @ np.diag(self._injected_variance(run)) @ C_nb.T

    def _injected_variance(self, run: _Run) -> np.ndarray:
        """``v_j = var(n_w1) sum_q K_jq^2 m_jq``, ``m_jq`` 1 if the output about axis ``q`` of gyro
        ``j`` moved by half a pulse within the differentiator's window around the epoch, 0
        otherwise: the ``w1`` of a constant output is noiseless (counted on every axis, the lab
        calibration's resting gyro had 0.16" of noise in R that it did not have, per-axis NIS
        0.3, and an Earth-rate gyro with one pulse per 230 samples up to 1.3" under a wandering
        unexcited K1)."""
        moved = self._axes2 @ run.busy[run.k]  # (3, 3): gyro j's i, o, s axes
        if self.config.dynamic_error != "rigid":  # products of several axes' derivatives
            moved = np.repeat(moved.max(axis=1, keepdims=True), self.p, axis=1)
        return self._w1_var * np.sum(run.K**2 * moved, axis=1)

    def _remainder_var(self, run: _Run) -> np.ndarray:
        """Variance (rad^2) of each gyro's quantization remainder in the attitude error at the
        current epoch: ``q^2/12`` for the gyros whose output moved within
        ``quantization_memory_s``, 0 for those at rest that long (module docstring)."""
        return self.config.gyro_quantum_rad**2 / 12.0 * run.moving[run.k]

    def _record(self, run: _Run) -> None:
        """Append the state at the current epoch and what its reported attitude covariance needs
        (:meth:`_attitude_covariance`)."""
        st = run.state
        run.idx.append(run.k)
        run.pos.append(st.pos)
        run.v.append(st.v_n)
        run.C.append(st.C_nb)
        run.P_nav.append(run.kf.P[:N_NAV, :N_NAV].copy())
        # the actual attitude error also holds the quantization remainders of the gyros that moved
        v = self._remainder_var(run)
        if self.p:
            v = v + self._injected_variance(run)
        run.v_extra.append(v)

    def _attitude_covariance(self, run: _Run) -> np.ndarray:
        """``(n, 3, 3)``: the reported attitude covariance at each recorded epoch, the filter's
        ``P_phi`` plus ``C_nb diag(v) C_nb^T`` with ``v`` the per-gyro variance of the
        quantization remainders and of the regressor noise the compensator injects
        (:meth:`_injected_attitude_cov`)."""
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
            K_history=np.array(run.K_hist).reshape(-1, 3, self.p),
            K_history_sigma=np.array(run.K_sigma).reshape(-1, 3, self.p),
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
