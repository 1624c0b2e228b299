"""Sensor configuration: frozen dataclasses, TOML presets, validation at the edge.

TOML layout (units in the key names; see ``ins_sim/presets/navigation-grade.toml``)::

    name = "navigation-grade"
    [triad]    mode, nav_rate_hz, counter_rate_hz, stripping, gyro_readout
    [gyro]     keys shared by the three gyros
    [gyro.x]   per-gyro overrides (also [gyro.y], [gyro.z]); same keys as [gyro]
    [accel]    keys shared by the three accelerometers
    [accel.x]  per-accelerometer overrides

Every numeric field has an allowed closed range (``GYRO_RANGES``, ``ACCEL_RANGES``,
``TRIAD_RANGES``); a value outside it, an unknown key or a wrong type raises ValueError that
names the field, the value and the allowed range. Cross-field rules (``TriadConfig``):
the three gyros share one ``dynamic_error_model``; the three dither frequencies must be distinct and free of the intermodulation
``2 f_a - f_b = f_c`` (PHYSICS.md 3) by at least ``MIN_DITHER_SEPARATION_HZ``; the counter
rate must put the first ``DITHER_HARMONICS_BELOW_NYQUIST`` dither harmonics below its Nyquist
frequency (``counter_rate_hz >= 2 * 4 * max f_d``), be at least the physics gyro's
``MIN_COUNTER_RATE_HZ`` (4.5 kHz, PHYSICS.md 3) and be an integer multiple of the
navigation rate.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

from ins_sim.core.units import ARCSEC, DEG_PER_SQRT_H
from ins_sim.sensors.dynamic_error import KINDS as _DYN_KINDS
from ins_sim.sensors.rlg_physics import MIN_COUNTER_RATE_HZ

AXES = ("x", "y", "z")
DYNAMIC_ERROR_MODELS = ("none",) + _DYN_KINDS
MODES = ("model", "physics")
STRIPPING_METHODS = ("whole_period", "fir", "pickoff_subtraction")  # ins_sim.sensors.stripping
GYRO_READOUTS = ("carried", "randomised")  # model mode: ins_sim.sensors.gyro_model
MIN_DITHER_SEPARATION_HZ = 10.0
DITHER_HARMONICS_BELOW_NYQUIST = 4


# field: (low, high), inclusive.
GYRO_RANGES: dict[str, tuple[float, float]] = {
    "natural_frequency_hz": (50.0, 5000.0),
    "q_factor": (5.0, 10000.0),
    "dither_amplitude_arcsec": (0.0, 3600.0),
    "scale_factor_arcsec_per_pulse": (0.01, 100.0),
    "scale_factor_error_ppm": (-1e5, 1e5),
    "bias_deg_per_h": (-3600.0, 3600.0),
    "bias_repeatability_deg_per_h": (0.0, 3600.0),
    "arw_deg_per_sqrt_h": (0.0, 100.0),
    "lock_in_deg_per_s": (0.0, 10.0),
    "axis_misalignment_arcsec": (-3600.0, 3600.0),
    "dither_axis_misalignment_arcsec": (-2000.0, 2000.0),
    "dither_noise_fraction": (0.0, 0.5),
    "bending_natural_frequency_o_hz": (20.0, 1e5),
    "bending_natural_frequency_s_hz": (20.0, 1e5),
    "bending_damping_ratio_o": (1e-4, 0.99),
    "bending_damping_ratio_s": (1e-4, 0.99),
}
ACCEL_RANGES: dict[str, tuple[float, float]] = {
    "bias_ug": (-1e5, 1e5),
    "bias_repeatability_ug": (0.0, 1e5),
    "scale_factor_error_ppm": (-1e5, 1e5),
    "vrw_m_per_s_per_sqrt_h": (0.0, 10.0),
    "bias_instability_ug": (0.0, 1e5),
    "bias_correlation_time_s": (1e-3, 1e7),
    "quantum_m_per_s": (0.0, 1.0),
    "axis_misalignment_arcsec": (-3600.0, 3600.0),
}
TRIAD_RANGES: dict[str, tuple[float, float]] = {
    "nav_rate_hz": (1.0, 10000.0),
    "counter_rate_hz": (100.0, 1e6),
}


def _fail(field: str, value: Any, allowed: str) -> None:
    raise ValueError(f"{field} = {value!r} is not allowed: {allowed}")


def _check_number(prefix: str, name: str, value: Any, rng: tuple[float, float]) -> float:
    field = f"{prefix}.{name}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(field, value, f"expected a number in [{rng[0]:g}, {rng[1]:g}]")
    v = float(value)
    if not (math.isfinite(v) and rng[0] <= v <= rng[1]):
        _fail(field, value, f"allowed range is [{rng[0]:g}, {rng[1]:g}]")
    return v


def _check_vector(prefix: str, name: str, value: Any, n: int, rng: tuple[float, float]) -> tuple[float, ...]:
    field = f"{prefix}.{name}"
    if not isinstance(value, (list, tuple)) or len(value) != n:
        _fail(field, value, f"expected a list of {n} numbers, each in [{rng[0]:g}, {rng[1]:g}]")
    return tuple(_check_number(prefix, f"{name}[{k}]", v, rng) for k, v in enumerate(value))


def _check_choice(field: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        _fail(field, value, f"must be one of {choices}")
    return value


@dataclass(frozen=True)
class GyroConfig:
    """One dithered RLG (engineering units as in the key names).

    ``axis_misalignment_arcsec`` is the small rotation vector (about body x, y, z) that turns
    the gyro's nominal (i, o, s) triad into its actual one; ``dither_axis_misalignment_arcsec``
    is ``(theta_o, theta_s)`` of eq (33)-(35). The dither is driven at the flexure natural
    frequency ``natural_frequency_hz``. ``bias_repeatability_deg_per_h`` is the 1-sigma of a
    turn-on bias drawn once per run and added to ``bias_deg_per_h``.

    Bending of the dither axis about O and S (eq 37) is a damped mode per axis with
    quasi-static compliance ``1/omega_b^2`` (the paper's ``J_o/B``); it is active when
    ``dynamic_error_model`` is one of the flexible models (model mode: the analytic eq 45;
    physics mode: the bending oscillators of ``rlg_physics``). ``dither_noise_fraction``
    (physics mode only) is the random-dither drive noise of ``RlgPhysicsParams``.
    """

    natural_frequency_hz: float = 440.0
    q_factor: float = 150.0
    dither_amplitude_arcsec: float = 250.0
    scale_factor_arcsec_per_pulse: float = 2.42
    scale_factor_error_ppm: float = 0.0
    bias_deg_per_h: float = 0.0
    bias_repeatability_deg_per_h: float = 0.0
    arw_deg_per_sqrt_h: float = 0.0
    lock_in_deg_per_s: float = 0.0
    axis_misalignment_arcsec: tuple[float, float, float] = (0.0, 0.0, 0.0)
    dither_axis_misalignment_arcsec: tuple[float, float] = (0.0, 0.0)
    dynamic_error_model: str = "rigid"
    dither_noise_fraction: float = 0.0
    bending_natural_frequency_o_hz: float = 2000.0
    bending_natural_frequency_s_hz: float = 2000.0
    bending_damping_ratio_o: float = 0.05
    bending_damping_ratio_s: float = 0.05

    def __post_init__(self) -> None:
        self.validate("gyro")

    def validate(self, prefix: str) -> None:
        for name, rng in GYRO_RANGES.items():
            value = getattr(self, name)
            if name == "axis_misalignment_arcsec":
                object.__setattr__(self, name, _check_vector(prefix, name, value, 3, rng))
            elif name == "dither_axis_misalignment_arcsec":
                object.__setattr__(self, name, _check_vector(prefix, name, value, 2, rng))
            else:
                object.__setattr__(self, name, _check_number(prefix, name, value, rng))
        _check_choice(f"{prefix}.dynamic_error_model", self.dynamic_error_model, DYNAMIC_ERROR_MODELS)

    # SI views
    @property
    def natural_frequency_rad_per_s(self) -> float:
        return 2.0 * math.pi * self.natural_frequency_hz

    @property
    def scale_factor_rad_per_pulse(self) -> float:
        return self.scale_factor_arcsec_per_pulse * ARCSEC

    @property
    def bending_compliance_s2(self) -> tuple[float, float]:
        """Quasi-static bending ``(c_o, c_s) = 1/omega_b^2`` about O and S, s^2."""
        return (
            1.0 / (2.0 * math.pi * self.bending_natural_frequency_o_hz) ** 2,
            1.0 / (2.0 * math.pi * self.bending_natural_frequency_s_hz) ** 2,
        )

    @property
    def arw_rad_per_sqrt_s(self) -> float:
        return self.arw_deg_per_sqrt_h * DEG_PER_SQRT_H


@dataclass(frozen=True)
class AccelConfig:
    """One accelerometer. Bias instability is a first-order Gauss-Markov process with
    steady-state 1-sigma ``bias_instability_ug`` and correlation time
    ``bias_correlation_time_s``; ``quantum_m_per_s = 0`` disables quantization."""

    bias_ug: float = 0.0
    bias_repeatability_ug: float = 0.0
    scale_factor_error_ppm: float = 0.0
    vrw_m_per_s_per_sqrt_h: float = 0.0
    bias_instability_ug: float = 0.0
    bias_correlation_time_s: float = 300.0
    quantum_m_per_s: float = 0.0
    axis_misalignment_arcsec: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        self.validate("accel")

    def validate(self, prefix: str) -> None:
        for name, rng in ACCEL_RANGES.items():
            value = getattr(self, name)
            if name == "axis_misalignment_arcsec":
                object.__setattr__(self, name, _check_vector(prefix, name, value, 3, rng))
            else:
                object.__setattr__(self, name, _check_number(prefix, name, value, rng))


@dataclass(frozen=True)
class TriadConfig:
    """Three gyros on body x, y, z (nominal (i,o,s) = (x,y,z), (y,z,x), (z,x,y)) and three
    accelerometers on x, y, z; output at ``nav_rate_hz``; physics mode counts at
    ``counter_rate_hz`` and strips the dither with ``stripping``; model mode reads the
    gyros out with ``gyro_readout`` (:mod:`ins_sim.sensors.gyro_model`: ``"carried"``, the
    remainder of whole dither periods; ``"randomised"``, the dither-subtracted readout whose
    remainder is white). Physics mode takes the readout from its stripping, so
    ``gyro_readout`` must keep its default there."""

    name: str = "custom"
    gyros: tuple[GyroConfig, GyroConfig, GyroConfig] = (
        GyroConfig(natural_frequency_hz=380.0),
        GyroConfig(natural_frequency_hz=440.0),
        GyroConfig(natural_frequency_hz=520.0),
    )
    accels: tuple[AccelConfig, AccelConfig, AccelConfig] = (AccelConfig(), AccelConfig(), AccelConfig())
    mode: str = "model"
    nav_rate_hz: float = 200.0
    counter_rate_hz: float = 10000.0
    stripping: str = "fir"
    gyro_readout: str = "carried"

    def __post_init__(self) -> None:
        if len(self.gyros) != 3 or not all(isinstance(g, GyroConfig) for g in self.gyros):
            _fail("gyro", self.gyros, "expected three GyroConfig (x, y, z)")
        if len(self.accels) != 3 or not all(isinstance(a, AccelConfig) for a in self.accels):
            _fail("accel", self.accels, "expected three AccelConfig (x, y, z)")
        object.__setattr__(self, "gyros", tuple(self.gyros))
        object.__setattr__(self, "accels", tuple(self.accels))
        for name, rng in TRIAD_RANGES.items():
            object.__setattr__(self, name, _check_number("triad", name, getattr(self, name), rng))
        _check_choice("triad.mode", self.mode, MODES)
        _check_choice("triad.stripping", self.stripping, STRIPPING_METHODS)
        _check_choice("triad.gyro_readout", self.gyro_readout, GYRO_READOUTS)
        if self.mode == "physics" and self.gyro_readout != GYRO_READOUTS[0]:
            _fail(
                "triad.gyro_readout",
                self.gyro_readout,
                f"model mode only; physics mode reads out through triad.stripping (keep {GYRO_READOUTS[0]!r})",
            )
        models = [g.dynamic_error_model for g in self.gyros]
        for ax, m in zip(AXES[1:], models[1:]):
            if m != models[0]:
                _fail(
                    f"gyro.{ax}.dynamic_error_model",
                    m,
                    f"the three gyros must share one dynamic error model (gyro.x has {models[0]!r})",
                )
        f = [g.natural_frequency_hz for g in self.gyros]
        for a in range(3):
            for b in range(a + 1, 3):
                if abs(f[a] - f[b]) < MIN_DITHER_SEPARATION_HZ:
                    _fail(
                        f"gyro.{AXES[b]}.natural_frequency_hz",
                        f[b],
                        f"dither frequencies must differ by >= {MIN_DITHER_SEPARATION_HZ} Hz "
                        f"(gyro.{AXES[a]} has {f[a]} Hz)",
                    )
        for a in range(3):
            for b in range(3):
                c = 3 - a - b
                if a != b and abs(2 * f[a] - f[b] - f[c]) < MIN_DITHER_SEPARATION_HZ:
                    _fail(
                        f"gyro.{AXES[c]}.natural_frequency_hz",
                        f[c],
                        f"intermodulation 2 f_{AXES[a]} - f_{AXES[b]} = {2 * f[a] - f[b]} Hz lies within "
                        f"{MIN_DITHER_SEPARATION_HZ} Hz of f_{AXES[c]} (PHYSICS.md 3)",
                    )
        need = max(MIN_COUNTER_RATE_HZ, 2.0 * DITHER_HARMONICS_BELOW_NYQUIST * max(f))
        if self.counter_rate_hz < need:
            _fail(
                "triad.counter_rate_hz",
                self.counter_rate_hz,
                f"must be >= {need:g} Hz: the first {DITHER_HARMONICS_BELOW_NYQUIST} harmonics of the "
                f"{max(f):g} Hz dither must lie below the Nyquist frequency (counts alias otherwise), "
                f"and the physics gyro needs >= {MIN_COUNTER_RATE_HZ:g} Hz (PHYSICS.md 3)",
            )
        ratio = self.counter_rate_hz / self.nav_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            _fail(
                "triad.counter_rate_hz",
                self.counter_rate_hz,
                f"must be an integer multiple of triad.nav_rate_hz = {self.nav_rate_hz:g} Hz",
            )

    @property
    def decimation(self) -> int:
        """Counter samples per navigation interval."""
        return round(self.counter_rate_hz / self.nav_rate_hz)

    def to_dict(self) -> dict:
        """Plain nested dict (JSON/TOML friendly), the exact values of every field."""
        return {
            "name": self.name,
            "triad": {
                "mode": self.mode,
                "nav_rate_hz": self.nav_rate_hz,
                "counter_rate_hz": self.counter_rate_hz,
                "stripping": self.stripping,
                "gyro_readout": self.gyro_readout,
            },
            "gyro": {ax: _plain(dataclasses.asdict(g)) for ax, g in zip(AXES, self.gyros)},
            "accel": {ax: _plain(dataclasses.asdict(a)) for ax, a in zip(AXES, self.accels)},
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TriadConfig:
        """Inverse of :meth:`to_dict`; also accepts the TOML layout (shared + per-axis tables)."""
        return _build(d)


def _plain(d: dict) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


_GYRO_KEYS = {f.name for f in fields(GyroConfig)}
_ACCEL_KEYS = {f.name for f in fields(AccelConfig)}
_TRIAD_KEYS = {"mode", "nav_rate_hz", "counter_rate_hz", "stripping", "gyro_readout"}


def _per_axis(section: str, table: Mapping[str, Any], keys: set[str]) -> list[dict]:
    if not isinstance(table, Mapping):
        _fail(section, table, "expected a table")
    shared = {}
    per = {ax: {} for ax in AXES}
    for k, v in table.items():
        if k in AXES:
            if not isinstance(v, Mapping):
                _fail(f"{section}.{k}", v, "expected a table of per-axis keys")
            for kk, vv in v.items():
                if kk not in keys:
                    _fail(f"{section}.{k}.{kk}", vv, f"unknown key; allowed keys are {sorted(keys)}")
                per[k][kk] = vv
        elif k in keys:
            shared[k] = v
        else:
            _fail(f"{section}.{k}", v, f"unknown key; allowed keys are {sorted(keys)} and tables {AXES}")
    return [{**shared, **per[ax]} for ax in AXES]


def _make(cls, prefix: str, kw: dict):
    obj = object.__new__(cls)
    defaults = {f.name: f.default for f in fields(cls)}
    for k, v in {**defaults, **kw}.items():
        object.__setattr__(obj, k, v)
    obj.validate(prefix)
    return obj


def _build(d: Mapping[str, Any]) -> TriadConfig:
    for k in d:
        if k not in ("name", "triad", "gyro", "accel"):
            _fail(k, d[k], "unknown top-level key; allowed: name, [triad], [gyro], [accel]")
    triad = d.get("triad", {})
    for k, v in triad.items():
        if k not in _TRIAD_KEYS:
            _fail(f"triad.{k}", v, f"unknown key; allowed keys are {sorted(_TRIAD_KEYS)}")
    gyros = tuple(
        _make(GyroConfig, f"gyro.{ax}", kw) for ax, kw in zip(AXES, _per_axis("gyro", d.get("gyro", {}), _GYRO_KEYS))
    )
    accels = tuple(
        _make(AccelConfig, f"accel.{ax}", kw)
        for ax, kw in zip(AXES, _per_axis("accel", d.get("accel", {}), _ACCEL_KEYS))
    )
    name = d.get("name", "custom")
    if not isinstance(name, str):
        _fail("name", name, "expected a string")
    return TriadConfig(name=name, gyros=gyros, accels=accels, **triad)


def _merge(base: dict, override: Mapping[str, Any]) -> dict:
    out = dict(base)
    for k, v in override.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def _nest(overrides: Mapping[str, Any]) -> dict:
    """Dotted keys (``"gyro.x.q_factor"``) -> nested dicts; nested dicts pass through."""
    out: dict = {}
    for key, v in overrides.items():
        parts = key.split(".")
        nested = _nest(v) if isinstance(v, Mapping) else v
        for p in reversed(parts[1:]):
            nested = {p: nested}
        out = _merge(out, {parts[0]: nested})
    return out


def preset_path(name: str) -> Path:
    """Path of the packaged preset ``ins_sim/presets/<name>.toml``."""
    return Path(str(resources.files("ins_sim") / "presets" / f"{name}.toml"))


def available_presets() -> list[str]:
    return sorted(p.stem for p in Path(str(resources.files("ins_sim") / "presets")).glob("*.toml"))


#: Per-unit constants of a preset: the values of one unit; :func:`unit_draw` draws other units.
UNIT_CONSTANTS = ("scale_factor_error_ppm", "axis_misalignment_arcsec")


def unit_draw(cfg: TriadConfig, rng) -> dict[str, Any]:
    """Dotted overrides (for :func:`load_sensor_config`) that make ``cfg`` another unit of its
    population: each per-unit constant of each gyro and accelerometer (:data:`UNIT_CONSTANTS`)
    replaced by a normal draw of zero mean with the magnitude of ``cfg``'s value as its sigma,
    the spread the estimators' priors give these constants (``runner.tuning``). A Monte Carlo
    over seeds of a single unit samples noise and turn-on draws only, so a constant the data
    cannot separate from a state (an accelerometer scale factor under gravity looks like a
    bias) is the same deterministic offset in every seed; over units the truth is a draw from
    the priors, as a NEES test assumes (Bar-Shalom, Li & Kirubarajan 2001, §5.4).
    ``rng``: a ``numpy.random.Generator``; draws in the order gyro x, y, z, accel x, y, z."""
    out: dict[str, Any] = {}
    for kind, sensors in (("gyro", cfg.gyros), ("accel", cfg.accels)):
        for ax, c in zip(AXES, sensors):
            for name in UNIT_CONSTANTS:
                v = getattr(c, name)
                draw = [float(rng.normal(0.0, abs(x))) for x in (v if isinstance(v, tuple) else (v,))]
                out[f"{kind}.{ax}.{name}"] = draw if isinstance(v, tuple) else draw[0]
    return out


def load_sensor_config(name_or_path: str | Path, overrides: Mapping[str, Any] | None = None) -> TriadConfig:
    """Load a preset by name (``"navigation-grade"``) or a TOML file by path, apply
    ``overrides`` (nested dict or dotted keys such as ``{"gyro.arw_deg_per_sqrt_h": 0.0}``;
    a shared key overrides the shared value, per-axis tables still win) and validate."""
    p = Path(name_or_path)
    if not p.suffix:
        p = preset_path(str(name_or_path))
        if not p.exists():
            raise ValueError(f"sensor preset {str(name_or_path)!r} not found; available: {available_presets()}")
    with open(p, "rb") as fh:
        d = tomllib.load(fh)
    if overrides:
        d = _merge(d, _nest(overrides))
    return _build(d)
