"""Sensor configuration: frozen pydantic models, TOML presets, validation at the edge.

TOML layout (units in the key names; see ``ins_sim/presets/navigation-grade.toml``)::

    name = "navigation-grade"
    [triad]    mode, nav_rate_hz, counter_rate_hz, stripping, gyro_readout
    [gyro]     keys shared by the three gyros
    [gyro.x]   per-gyro overrides (also [gyro.y], [gyro.z]); same keys as [gyro]
    [accel]    keys shared by the three accelerometers
    [accel.x]  per-accelerometer overrides

Every numeric field has an allowed closed range, written once on the field and collected in
``GYRO_RANGES``, ``ACCEL_RANGES``, ``TRIAD_RANGES``; the physics gyro's parameters
(:class:`~ins_sim.sensors.rlg_physics.RlgPhysicsParams`) use the same ranges. A value outside
its range, an unknown key or a wrong type raises :class:`~ins_sim.core.schema.SchemaError` (a
ValueError) that names the field, the value and the allowed range. Cross-field rules
(``TriadConfig``): the three gyros share one ``dynamic_error_model``; the three dither
frequencies must be distinct and free of the intermodulation ``2 f_a - f_b = f_c``
(docs/physics.md §7.2) by at least ``MIN_DITHER_SEPARATION_HZ``; the counter rate must put the
first ``DITHER_HARMONICS_BELOW_NYQUIST`` dither harmonics below its Nyquist frequency
(``counter_rate_hz >= 2 * 4 * max f_d``), be at least ``MIN_COUNTER_RATE_HZ`` (4.5 kHz,
docs/physics.md §7.2; the physics gyro's own floor) and be an integer multiple of the
navigation rate.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, ClassVar, Self

from pydantic import ValidationInfo, field_validator, model_validator

from ins_sim.core.schema import (
    Choice,
    Loc,
    Range,
    Schema,
    SchemaError,
    Text,
    Vector,
    dotted,
    field_error,
    ranges,
)
from ins_sim.core.units import ARCSEC, DEG_PER_SQRT_H
from ins_sim.sensors.dynamic_error import KINDS as _DYN_KINDS

AXES = ("x", "y", "z")
DYNAMIC_ERROR_MODELS = ("none",) + _DYN_KINDS
MODES = ("model", "physics")
STRIPPING_METHODS = ("whole_period", "fir", "pickoff_subtraction")  # ins_sim.sensors.stripping
GYRO_READOUTS = ("carried", "randomised")  # model mode: ins_sim.sensors.gyro_model
MIN_DITHER_SEPARATION_HZ = 10.0
DITHER_HARMONICS_BELOW_NYQUIST = 4
#: Minimum counter rate, Hz (docs/physics.md §7.2: keeps dither harmonics to ~4x 520 Hz below Nyquist).
MIN_COUNTER_RATE_HZ = 4500.0


class _Sensor(Schema):
    """One sensor's table; error paths start with its TOML section."""

    section: ClassVar[str]

    @classmethod
    def _locate(cls, loc: Loc, context: Mapping[str, Any]) -> tuple[str, str]:
        return "", dotted((cls.section, *loc))


class GyroConfig(_Sensor):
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

    section = "gyro"

    natural_frequency_hz: Annotated[float, Range(50.0, 5000.0)] = 440.0
    q_factor: Annotated[float, Range(5.0, 10000.0)] = 150.0
    dither_amplitude_arcsec: Annotated[float, Range(0.0, 3600.0)] = 250.0
    scale_factor_arcsec_per_pulse: Annotated[float, Range(0.01, 100.0)] = 2.42
    scale_factor_error_ppm: Annotated[float, Range(-1e5, 1e5)] = 0.0
    bias_deg_per_h: Annotated[float, Range(-3600.0, 3600.0)] = 0.0
    bias_repeatability_deg_per_h: Annotated[float, Range(0.0, 3600.0)] = 0.0
    arw_deg_per_sqrt_h: Annotated[float, Range(0.0, 100.0)] = 0.0
    lock_in_deg_per_s: Annotated[float, Range(0.0, 10.0)] = 0.0
    axis_misalignment_arcsec: Annotated[tuple[float, float, float], Vector(3, Range(-3600.0, 3600.0))] = (0.0, 0.0, 0.0)
    dither_axis_misalignment_arcsec: Annotated[tuple[float, float], Vector(2, Range(-2000.0, 2000.0))] = (0.0, 0.0)
    dynamic_error_model: Annotated[str, Choice(DYNAMIC_ERROR_MODELS)] = "rigid"
    dither_noise_fraction: Annotated[float, Range(0.0, 0.5)] = 0.0
    bending_natural_frequency_o_hz: Annotated[float, Range(20.0, 1e5)] = 2000.0
    bending_natural_frequency_s_hz: Annotated[float, Range(20.0, 1e5)] = 2000.0
    bending_damping_ratio_o: Annotated[float, Range(1e-4, 0.99)] = 0.05
    bending_damping_ratio_s: Annotated[float, Range(1e-4, 0.99)] = 0.05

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


class AccelConfig(_Sensor):
    """One accelerometer. Bias instability is a first-order Gauss-Markov process with
    steady-state 1-sigma ``bias_instability_ug`` and correlation time
    ``bias_correlation_time_s``; ``quantum_m_per_s = 0`` disables quantization."""

    section = "accel"

    bias_ug: Annotated[float, Range(-1e5, 1e5)] = 0.0
    bias_repeatability_ug: Annotated[float, Range(0.0, 1e5)] = 0.0
    scale_factor_error_ppm: Annotated[float, Range(-1e5, 1e5)] = 0.0
    vrw_m_per_s_per_sqrt_h: Annotated[float, Range(0.0, 10.0)] = 0.0
    bias_instability_ug: Annotated[float, Range(0.0, 1e5)] = 0.0
    bias_correlation_time_s: Annotated[float, Range(1e-3, 1e7)] = 300.0
    quantum_m_per_s: Annotated[float, Range(0.0, 1.0)] = 0.0
    axis_misalignment_arcsec: Annotated[tuple[float, float, float], Vector(3, Range(-3600.0, 3600.0))] = (0.0, 0.0, 0.0)


_SECTIONS = {"gyros": "gyro", "accels": "accel"}


class TriadConfig(Schema):
    """Three gyros on body x, y, z (nominal (i,o,s) = (x,y,z), (y,z,x), (z,x,y)) and three
    accelerometers on x, y, z; output at ``nav_rate_hz``; physics mode counts at
    ``counter_rate_hz`` and strips the dither with ``stripping``; model mode reads the
    gyros out with ``gyro_readout`` (:mod:`ins_sim.sensors.gyro_model`: ``"carried"``, the
    remainder of whole dither periods; ``"randomised"``, the dither-subtracted readout whose
    remainder is white). Physics mode takes the readout from its stripping, so
    ``gyro_readout`` must keep its default there. Cross-field rules: module docstring."""

    name: Text = "custom"
    gyros: tuple[GyroConfig, GyroConfig, GyroConfig] = (
        GyroConfig(natural_frequency_hz=380.0),
        GyroConfig(natural_frequency_hz=440.0),
        GyroConfig(natural_frequency_hz=520.0),
    )
    accels: tuple[AccelConfig, AccelConfig, AccelConfig] = (AccelConfig(), AccelConfig(), AccelConfig())
    mode: Annotated[str, Choice(MODES)] = "model"
    nav_rate_hz: Annotated[float, Range(1.0, 10000.0)] = 200.0
    counter_rate_hz: Annotated[float, Range(100.0, 1e6)] = 10000.0
    stripping: Annotated[str, Choice(STRIPPING_METHODS)] = "fir"
    gyro_readout: Annotated[str, Choice(GYRO_READOUTS)] = "carried"

    @classmethod
    def _locate(cls, loc: Loc, context: Mapping[str, Any]) -> tuple[str, str]:
        """``("gyros", 1, "q_factor")`` -> ``gyro.y.q_factor``; triad fields -> ``triad.<field>``."""
        if loc and loc[0] in _SECTIONS:
            section, rest = _SECTIONS[str(loc[0])], loc[1:]
            if rest and isinstance(rest[0], int):
                return "", dotted((section, AXES[rest[0]], *rest[1:]))
            return "", section
        return "", dotted(loc if loc[:1] == ("name",) else ("triad", *loc))

    @field_validator("gyros", "accels", mode="before")
    @classmethod
    def _three(cls, value: Any, info: ValidationInfo) -> Any:
        if not isinstance(value, list | tuple) or len(value) != 3:
            kind = "GyroConfig" if info.field_name == "gyros" else "AccelConfig"
            raise field_error(f"expected three {kind} (x, y, z)")
        return value

    @model_validator(mode="after")
    def _cross_field_rules(self) -> Self:
        if self.mode == "physics" and self.gyro_readout != GYRO_READOUTS[0]:
            raise field_error(
                f"model mode only; physics mode reads out through triad.stripping (keep {GYRO_READOUTS[0]!r})",
                loc=("gyro_readout",),
                value=self.gyro_readout,
            )
        models = [g.dynamic_error_model for g in self.gyros]
        for b in (1, 2):
            if models[b] != models[0]:
                raise field_error(
                    f"the three gyros must share one dynamic error model (gyro.x has {models[0]!r})",
                    loc=("gyros", b, "dynamic_error_model"),
                    value=models[b],
                )
        f = [g.natural_frequency_hz for g in self.gyros]
        for a in range(3):
            for b in range(a + 1, 3):
                if abs(f[a] - f[b]) < MIN_DITHER_SEPARATION_HZ:
                    raise field_error(
                        f"dither frequencies must differ by >= {MIN_DITHER_SEPARATION_HZ} Hz "
                        f"(gyro.{AXES[a]} has {f[a]} Hz)",
                        loc=("gyros", b, "natural_frequency_hz"),
                        value=f[b],
                    )
        for a in range(3):
            for b in range(3):
                c = 3 - a - b
                if a != b and abs(2 * f[a] - f[b] - f[c]) < MIN_DITHER_SEPARATION_HZ:
                    raise field_error(
                        f"intermodulation 2 f_{AXES[a]} - f_{AXES[b]} = {2 * f[a] - f[b]} Hz lies within "
                        f"{MIN_DITHER_SEPARATION_HZ} Hz of f_{AXES[c]} (docs/physics.md §7.2)",
                        loc=("gyros", c, "natural_frequency_hz"),
                        value=f[c],
                    )
        need = max(MIN_COUNTER_RATE_HZ, 2.0 * DITHER_HARMONICS_BELOW_NYQUIST * max(f))
        if self.counter_rate_hz < need:
            raise field_error(
                f"must be >= {need:g} Hz: the first {DITHER_HARMONICS_BELOW_NYQUIST} harmonics of the "
                f"{max(f):g} Hz dither must lie below the Nyquist frequency (counts alias otherwise), "
                f"and the physics gyro needs >= {MIN_COUNTER_RATE_HZ:g} Hz (docs/physics.md §7.2)",
                loc=("counter_rate_hz",),
                value=self.counter_rate_hz,
            )
        ratio = self.counter_rate_hz / self.nav_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise field_error(
                f"must be an integer multiple of triad.nav_rate_hz = {self.nav_rate_hz:g} Hz",
                loc=("counter_rate_hz",),
                value=self.counter_rate_hz,
            )
        return self

    @property
    def decimation(self) -> int:
        """Counter samples per navigation interval."""
        return round(self.counter_rate_hz / self.nav_rate_hz)

    def to_dict(self) -> dict:
        """Plain nested dict (JSON/TOML friendly) in the TOML layout, the exact values of every field."""
        return {
            "name": self.name,
            "triad": self.model_dump(mode="json", include=_TRIAD_KEYS),
            "gyro": {ax: g.model_dump(mode="json") for ax, g in zip(AXES, self.gyros, strict=True)},
            "accel": {ax: a.model_dump(mode="json") for ax, a in zip(AXES, self.accels, strict=True)},
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TriadConfig:
        """Inverse of :meth:`to_dict`; also accepts the TOML layout (shared + per-axis tables)."""
        return _build(d)


GYRO_RANGES = ranges(GyroConfig)
ACCEL_RANGES = ranges(AccelConfig)
TRIAD_RANGES = ranges(TriadConfig)

_TRIAD_KEYS = set(TriadConfig.model_fields) - {"name", "gyros", "accels"}


def _fail(field: str, value: Any, rule: str) -> SchemaError:
    return SchemaError.at(rule, field=field, value=value)


def _per_axis(section: str, table: Any, keys: set[str]) -> list[dict]:
    """``[section]`` shared keys merged under each ``[section.<axis>]`` table, for x, y, z."""
    if not isinstance(table, Mapping):
        raise _fail(section, table, "expected a table")
    shared = {}
    per: dict[str, dict] = {ax: {} for ax in AXES}
    for k, v in table.items():
        if k in AXES:
            if not isinstance(v, Mapping):
                raise _fail(f"{section}.{k}", v, "expected a table of per-axis keys")
            for kk, vv in v.items():
                if kk not in keys:
                    raise _fail(f"{section}.{k}.{kk}", vv, f"unknown key; allowed keys are {sorted(keys)}")
                per[k][kk] = vv
        elif k in keys:
            shared[k] = v
        else:
            raise _fail(f"{section}.{k}", v, f"unknown key; allowed keys are {sorted(keys)} and tables {AXES}")
    return [{**shared, **per[ax]} for ax in AXES]


def _build(d: Mapping[str, Any]) -> TriadConfig:
    for k in d:
        if k not in ("name", "triad", "gyro", "accel"):
            raise _fail(k, d[k], "unknown top-level key; allowed: name, [triad], [gyro], [accel]")
    triad = d.get("triad", {})
    if not isinstance(triad, Mapping):
        raise _fail("triad", triad, "expected a table")
    for k, v in triad.items():
        if k not in _TRIAD_KEYS:
            raise _fail(f"triad.{k}", v, f"unknown key; allowed keys are {sorted(_TRIAD_KEYS)}")
    return TriadConfig.parse(
        {
            **{k: d[k] for k in ("name",) if k in d},
            **triad,
            "gyros": _per_axis("gyro", d.get("gyro", {}), set(GyroConfig.model_fields)),
            "accels": _per_axis("accel", d.get("accel", {}), set(AccelConfig.model_fields)),
        }
    )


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
    the spread the estimators' priors give these constants (``EstimatorPriors.from_sensor_config``). A Monte Carlo
    over seeds of a single unit samples noise and turn-on draws only, so a constant the data
    cannot separate from a state (an accelerometer scale factor under gravity looks like a
    bias) is the same deterministic offset in every seed; over units the truth is a draw from
    the priors, as a NEES test assumes (Bar-Shalom, Li & Kirubarajan 2001, §5.4).
    ``rng``: a ``numpy.random.Generator``; draws in the order gyro x, y, z, accel x, y, z."""
    out: dict[str, Any] = {}
    for kind, sensors in (("gyro", cfg.gyros), ("accel", cfg.accels)):
        for ax, c in zip(AXES, sensors, strict=True):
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
