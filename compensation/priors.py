"""What the estimators know of the sensors before a record: noise densities, quantization,
zero-mean prior sigmas of every estimated state, the gyro geometry (SI units).

:class:`EstimatorPriors` is shared by the EKF and the batch smoother
(:mod:`compensation.config`), so both see the same priors. :meth:`EstimatorPriors.from_sensor_config`
derives them from a unit's specification (:class:`ins_sim.sensors.config.TriadConfig`); why
each prior has the form it has: see docs/decisions.md D26-D29.

Every value is checked on construction; a bad one raises :class:`OptionError` naming the
field, the value and what is allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from numbers import Real
from typing import Any

import numpy as np

from ins_sim.core.units import ARCSEC, DEG_PER_H, DEG_PER_SQRT_H, M_PER_S_PER_SQRT_H, UG
from ins_sim.sensors.config import AccelConfig, GyroConfig, TriadConfig
from ins_sim.sensors.dynamic_error import IDENTIFIABLE_NAMES
from ins_sim.sensors.geometry import NOMINAL_GYRO_AXES

from .readout import IDEAL, ReadoutModel

#: Flexible dynamic-error models (their coefficients after K1 scale with the bending, :meth:`EstimatorPriors.k_sigma`).
FLEXIBLE_MODELS = ("flexible_corrected", "flexible_printed")


class OptionError(ValueError):
    """An estimator option or prior is invalid: ``field`` of ``owner`` is ``value``, ``allowed`` says what may be."""

    def __init__(self, owner: str, field: str, value: Any, allowed: str):
        super().__init__(f"{owner}.{field} = {value!r}: {allowed}")
        self.owner, self.field, self.value, self.allowed = owner, field, value, allowed


def check_number(owner: str, name: str, value: Any, lo: float, hi: float = math.inf, lo_open: bool = True) -> float:
    """``value`` as a float if it is a real number (not a bool) in the range ``(lo, hi]`` (``[lo, hi]``
    unless ``lo_open``), else :class:`OptionError`."""
    ok = isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(float(value))
    x = float(value) if ok else math.nan
    if not (ok and (x > lo if lo_open else x >= lo) and x <= hi):
        rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
        raise OptionError(owner, name, value, f"must be a finite number in {rng}")
    return x


def check_integer(owner: str, name: str, value: Any, lo: int, hi: int) -> int:
    """``value`` if it is an integer (not a bool) in ``[lo, hi]``, else :class:`OptionError`."""
    if not (isinstance(value, (int, np.integer)) and not isinstance(value, bool) and lo <= int(value) <= hi):
        raise OptionError(owner, name, value, f"must be an integer in [{lo}, {hi}]")
    return int(value)


def check_choice(owner: str, name: str, value: Any, allowed) -> Any:
    """``value`` if it is one of ``allowed``, else :class:`OptionError`."""
    if value not in allowed:
        raise OptionError(owner, name, value, f"allowed: {', '.join(map(repr, allowed))}")
    return value


def n_coefficients(kind: str | None) -> int:
    """Identifiable coefficients per gyro of a dynamic-error model (0 for ``None``)."""
    return 0 if kind is None else len(IDENTIFIABLE_NAMES[kind])


def _table(owner: str, name: str, value: Any, shape: tuple[int, ...], what: str, scalar: bool = True) -> tuple:
    """``value`` (a nested sequence of ``shape``, or with ``scalar`` one number for all) as (nested)
    tuples of floats, each finite and > 0; else :class:`OptionError` saying ``what`` is allowed."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        v = np.full(1, np.nan)
    if (
        isinstance(value, bool)
        or v.shape not in (((),) if scalar else ()) + (shape,)
        or not np.all(np.isfinite(v) & (v > 0.0))
    ):
        raise OptionError(owner, name, value, f"must be {what}, each finite and > 0")
    full = np.broadcast_to(v, shape)
    return tuple(full.tolist()) if len(shape) == 1 else tuple(tuple(row) for row in full.tolist())


@dataclass(frozen=True)
class EstimatorPriors:
    """Noise densities, quantization, prior sigmas (zero-mean priors) and gyro geometry.

    Noise: angle and velocity random walk, gyro and accelerometer bias random walk (per
    sqrt(s)). Quantization: one gyro pulse ``gyro_quantum_rad``, one accelerometer pulse
    ``accel_quantum_m_per_s`` (the smoother's velocity measurements; 0: not modelled).
    Initial sigmas: attitude, velocity, position, gyro bias; accelerometer bias per body axis
    (one number or three); gyro error matrix ``M`` per entry (one number or a 3x3 table, row:
    gyro, column: body axis; the estimated entries are those of ``gyro_errors``). K: ``sigma_K0_s2``
    for K1, ``sigma_K0_cross_s2`` for the rigid cross terms K2, K3 (None: ``sigma_K0_s2``),
    ``flexible_bending = (compliance_s2, lag_s)`` for the flexible models' further coefficients
    (:meth:`k_sigma`). ``gyro_axes_b``: each gyro's input, output and spin axes (body frame).
    ``readout``: the chain from the case motion to the output (:mod:`compensation.readout`),
    set from the sensor configuration, not by an option table.
    """

    arw_rad_per_sqrt_s: float = 1e-6
    vrw_m_per_s_per_sqrt_s: float = 1e-4
    gyro_bias_rw_rad_per_s_per_sqrt_s: float = 1e-11
    accel_bias_rw_m_per_s2_per_sqrt_s: float = 1e-7
    gyro_quantum_rad: float = 0.0
    accel_quantum_m_per_s: float = 0.0
    sigma_attitude0_rad: float = 1e-4
    sigma_velocity0_m_per_s: float = 0.01
    sigma_position0_m: float = 0.1
    sigma_gyro_bias0_rad_per_s: float = 1e-7
    sigma_accel_bias0_m_per_s2: float | tuple[float, ...] = 1e-3
    sigma_gyro_matrix0: float | tuple[tuple[float, ...], ...] = 1e-4
    sigma_K0_s2: float = 1e-6
    sigma_K0_cross_s2: float | None = None
    flexible_bending: tuple[float, float] | None = None
    gyro_axes_b: tuple = NOMINAL_GYRO_AXES
    readout: ReadoutModel = IDEAL

    def __post_init__(self) -> None:
        own = type(self).__name__
        for name in (
            "arw_rad_per_sqrt_s",
            "vrw_m_per_s_per_sqrt_s",
            "gyro_bias_rw_rad_per_s_per_sqrt_s",
            "accel_bias_rw_m_per_s2_per_sqrt_s",
            "gyro_quantum_rad",
            "accel_quantum_m_per_s",
        ):
            self._set(name, check_number(own, name, getattr(self, name), 0.0, lo_open=False))
        for name in (
            "sigma_attitude0_rad",
            "sigma_velocity0_m_per_s",
            "sigma_position0_m",
            "sigma_gyro_bias0_rad_per_s",
            "sigma_K0_s2",
        ):
            self._set(name, check_number(own, name, getattr(self, name), 0.0))
        if self.sigma_K0_cross_s2 is not None:
            self._set("sigma_K0_cross_s2", check_number(own, "sigma_K0_cross_s2", self.sigma_K0_cross_s2, 0.0))
        what = "a number or three numbers (body x, y, z)"
        self._set(
            "sigma_accel_bias0_m_per_s2",
            _table(own, "sigma_accel_bias0_m_per_s2", self.sigma_accel_bias0_m_per_s2, (3,), what),
        )
        what = "a number or a 3x3 table (rows: gyros x, y, z; columns: body axes)"
        self._set("sigma_gyro_matrix0", _table(own, "sigma_gyro_matrix0", self.sigma_gyro_matrix0, (3, 3), what))
        if self.flexible_bending is not None:
            what = "None or (compliance_s2, lag_s)"
            self._set(
                "flexible_bending", _table(own, "flexible_bending", self.flexible_bending, (2,), what, scalar=False)
            )
        try:
            axes = np.asarray(self.gyro_axes_b, dtype=float)
        except (TypeError, ValueError):
            axes = np.full(1, np.nan)
        if axes.shape != (3, 3, 3) or not np.all(np.isfinite(axes)):
            raise OptionError(
                own, "gyro_axes_b", self.gyro_axes_b, "must be 3 gyros x (input, output, spin) x 3 body components"
            )
        self._set("gyro_axes_b", tuple(tuple(tuple(row) for row in a) for a in axes.tolist()))
        if not isinstance(self.readout, ReadoutModel):
            raise OptionError(own, "readout", self.readout, "must be a ReadoutModel (from the sensor configuration)")

    def _set(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)

    @classmethod
    def names(cls) -> frozenset[str]:
        """The field names a scenario's ``[ekf]`` / ``[smoother]`` table may override (all but
        ``readout``, which the sensor configuration sets)."""
        return frozenset(f.name for f in fields(cls)) - {"readout"}

    def gyro_matrix_sigma(self, pairs) -> np.ndarray:
        """Prior sigmas of the gyro error matrix entries ``pairs`` (``(i, j)`` each)."""
        table = np.asarray(self.sigma_gyro_matrix0, dtype=float)
        return np.array([table[i, j] for i, j in pairs], dtype=float)

    def k_sigma(self, kind: str | None) -> np.ndarray:
        """Prior 1-sigma ``(p,)`` of each identifiable coefficient of one gyro under model ``kind``:
        ``sigma_K0_s2`` for all, except the rigid model's K2, K3 (``K2 = theta_s K1``, ``K3 =
        -theta_o K1``, docs/physics.md §3), which get ``sigma_K0_cross_s2`` when given, and, with
        ``flexible_bending = (c, tau)``, the flexible models' coefficients after K1
        (:func:`ins_sim.sensors.dynamic_error.flexible_coefficients`: ``K2 = K3 = K1 (k_s - k_o)``,
        ``K5, K6 ~ K1 k tau``): ``K2=K3`` (printed: ``K2+K6``, ``K3+K5``) ``sigma_K0_s2 c``,
        ``K5``, ``K6`` (printed: ``K4``) ``sigma_K0_s2 c tau``. See docs/decisions.md D26, D27."""
        sig = np.full(n_coefficients(kind), self.sigma_K0_s2)
        if kind == "rigid" and self.sigma_K0_cross_s2 is not None:
            sig[1:] = self.sigma_K0_cross_s2
        elif kind in FLEXIBLE_MODELS and self.flexible_bending is not None:
            c, tau = self.flexible_bending
            sig[1:3] = self.sigma_K0_s2 * c
            sig[3 if kind == "flexible_printed" else 2 :] = self.sigma_K0_s2 * c * tau
        return sig

    @classmethod
    def from_sensor_config(cls, cfg: TriadConfig, amplification: float = 1.0) -> EstimatorPriors:
        """The priors of a unit from its specification ``cfg`` (``amplification``: the factor a
        scenario's amplified variant scales the true K by).

        - noise densities: the largest ARW and VRW of the triad (floors 1e-9 rad/sqrt(s),
          1e-6 m/s/sqrt(s)); accelerometer bias random walk: the short-term density of the
          Gauss-Markov bias instability, ``sigma sqrt(2 / tau)`` (floor 1e-7); gyro quantum: the
          largest pulse;
        - gyro bias: the largest turn-on repeatability (floor 1e-4 deg/h); accelerometer bias
          per axis: :func:`accel_bias_like_ug` (floor 1 ug); gyro error matrix per entry:
          :func:`gyro_matrix_magnitude`;
        - K, prior mean 0: K1 sigma 3 x the largest nominal ``1/omega_nat^2`` of the triad's
          flexures (docs/physics.md §2.1) times ``amplification``; the rigid cross terms the
          triad's largest dither-axis misalignment ``|theta|`` (floor 1") times that (eq 35,
          :func:`ins_sim.sensors.dynamic_error.rigid_coefficients`); the flexible models'
          bending scale: the largest compliance ``1/omega_b^2`` and lag ``2 xi_b / omega_b`` of
          the triad's bending modes.

        - the readout chain (:meth:`compensation.readout.ReadoutModel.from_sensor_config`).

        The initial navigation sigmas and the gyro bias random walk keep their defaults, the
        accelerometer quantum stays 0. See docs/decisions.md D26-D29.
        """
        g = max(cfg.gyros, key=lambda x: x.arw_deg_per_sqrt_h)
        a = max(cfg.accels, key=lambda x: x.vrw_m_per_s_per_sqrt_h)
        sigma_k1 = 3.0 * amplification * max(1.0 / (2.0 * math.pi * x.natural_frequency_hz) ** 2 for x in cfg.gyros)
        theta_rad = max(max(abs(t) for x in cfg.gyros for t in x.dither_axis_misalignment_arcsec), 1.0) * ARCSEC
        modes = [(x.bending_natural_frequency_o_hz, x.bending_damping_ratio_o) for x in cfg.gyros] + [
            (x.bending_natural_frequency_s_hz, x.bending_damping_ratio_s) for x in cfg.gyros
        ]
        return cls(
            arw_rad_per_sqrt_s=max(g.arw_deg_per_sqrt_h * DEG_PER_SQRT_H, 1e-9),
            vrw_m_per_s_per_sqrt_s=max(a.vrw_m_per_s_per_sqrt_h * M_PER_S_PER_SQRT_H, 1e-6),
            accel_bias_rw_m_per_s2_per_sqrt_s=max(
                max(x.bias_instability_ug * UG * math.sqrt(2.0 / x.bias_correlation_time_s) for x in cfg.accels), 1e-7
            ),
            gyro_quantum_rad=max(x.scale_factor_arcsec_per_pulse for x in cfg.gyros) * ARCSEC,
            sigma_gyro_bias0_rad_per_s=max(max(x.bias_repeatability_deg_per_h for x in cfg.gyros), 1e-4) * DEG_PER_H,
            sigma_accel_bias0_m_per_s2=tuple(max(accel_bias_like_ug(x, i), 1.0) * UG for i, x in enumerate(cfg.accels)),
            sigma_gyro_matrix0=gyro_matrix_magnitude(cfg.gyros),
            sigma_K0_s2=sigma_k1,
            sigma_K0_cross_s2=theta_rad * sigma_k1,
            flexible_bending=(
                max(1.0 / (2.0 * math.pi * f) ** 2 for f, _ in modes),
                max(2.0 * xi / (2.0 * math.pi * f) for f, xi in modes),
            ),
            readout=ReadoutModel.from_sensor_config(cfg),
        )


def accel_bias_like_ug(a: AccelConfig, axis: int) -> float:
    """1-sigma (ug) of what the estimated bias of the accelerometer on body axis ``axis``
    absorbs: the turn-on draw, the bias instability and, under gravity along body z, the part
    of ``g`` its scale-factor error ``eps`` and misalignment rotation ``m`` put on it,
    ``eps (e . z) + ((m x e) . z)`` for its axis ``e``."""
    e = np.eye(3)[axis]
    m = np.asarray(a.axis_misalignment_arcsec) * ARCSEC
    along_g = a.scale_factor_error_ppm * e[2] + 1e6 * np.cross(m, e)[2]
    return math.sqrt(a.bias_repeatability_ug**2 + a.bias_instability_ug**2 + along_g**2)


def gyro_matrix_magnitude(gyros: tuple[GyroConfig, ...]) -> tuple[tuple[float, ...], ...]:
    """3x3 magnitudes of the gyro error matrix ``M`` (row: gyro ``i``, column: body axis;
    ``omega_out_i = omega_i + sum_j M_ij omega_j``): ``|eps_i|`` on the diagonal, ``|(m_i x e_i)_j|``
    off it (gyro ``i``'s axis ``e_i`` turned by its misalignment rotation ``m_i``), at least 0.1 ppm."""
    rows = []
    for i, g in enumerate(gyros):
        row = np.abs(np.cross(np.asarray(g.axis_misalignment_arcsec) * ARCSEC, np.eye(3)[i]))
        row[i] = abs(g.scale_factor_error_ppm) * 1e-6
        rows.append(tuple(float(x) for x in np.maximum(row, 1e-7)))
    return tuple(rows)
