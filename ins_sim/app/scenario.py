"""Benchmark scenarios: TOML -> frozen, validated :class:`Scenario`.

A scenario is a trajectory (of the catalogue, or a motion spec file), a sensor configuration (preset + dotted
overrides, model or physics mode, navigation rate), an aiding plan (a calibration window
with aiding sources, then a free-inertial window), the estimators to run and a seed.
Layout (every key carries its unit)::

    name = "lab-calibration"
    description = "..."
    trajectory = "lab-calibration"      # catalogue name, or a motion spec file "my-motion.toml"
    seed = 1
    coning = "two-sample"               # strapdown coning correction
    estimators = ["ekf", "smoother"]    # stages, see estimation.run_estimator

    [sensors]
    preset = "navigation-grade"         # or a path to a sensor TOML
    mode = "model"                      # or "physics"
    nav_rate_hz = 1000.0
    overrides = { "gyro.arw_deg_per_sqrt_h" = 0.003 }   # dotted keys of the sensor config

    [calibration]                       # the window [start_s, start_s + duration_s]
    start_s = 0.0
    duration_s = 180.0
    [[calibration.aiding]]
    kind = "attitude"                   # a kind of compensation.measurements.MODELS
    rate_hz = 100.0
    sigma_arcsec = 0.1                  # the kind's sigma key: attitude sigma_arcsec; gnss_position,
                                        # barometer sigma_m; gnss_velocity, zupt sigma_m_per_s
    lever_arm_m = [0.0, 0.0, 0.0]       # the kinds with a lever arm (gnss; antenna in body axes)

    [free_inertial]                     # starts where the calibration ends
    duration_s = 60.0

    [ekf]                               # EkfConfig options and EstimatorPriors overrides (compensation.config,
                                        # compensation.priors); its priors and gyro_errors apply to both
    [smoother]                          # SmootherConfig options and the smoother's own prior overrides
    [amplified]
    factor = 100.0                      # the "<name>-amplified" variant: true K scaled by this
    allan_record_s = 7200.0             # optional: the sensors run on to here for the Allan
                                        # deviation (only the gyro error is kept past the windows)
    [quick]                             # what ``bench --quick`` shortens (drops allan_record_s)
    calibration_duration_s = 20.0
    free_inertial_duration_s = 10.0
    nav_rate_hz = 400.0
    aiding_rate_hz = 10.0               # caps every aiding rate

Variants. ``load_scenario("NAME-amplified")`` is scenario ``NAME`` with ``amplification =
[amplified].factor``: the runner scales the gyros' true dynamic error (model mode) by this
factor, so K is observable where realistic coefficients are below what aiding resolves.
The factor is 100 where the motion allows it and lower where it does not: the rigid error of
a tone at ``f`` is ``a (f/f_n)^2`` times the motion itself, so with ``a (f/f_n)^2`` near or
above 1 the gyro output is dominated by its own dynamic error and regressors formed from the
measured output (the only honest ones) no longer converge; each file keeps
``a (f_max/f_n)^2 <~ 0.3`` (f_n = 380 Hz, the lowest navigation-grade dither frequency).
(The sensor configuration cannot do it: K1 = -1/omega_nat^2 would need natural frequencies
of 38-52 Hz, below ``GYRO_RANGES['natural_frequency_hz']`` = [50, 5000] Hz and closer than
``MIN_DITHER_SEPARATION_HZ``.) ``quick=True`` applies ``[quick]``.

Schema (:mod:`ins_sim.core.schema`). :class:`ScenarioTable` is the file's table: one model per
sub-table, each range written once as a constrained type; an aiding source is one model per
kind of :data:`compensation.measurements.MODELS` (its ``sigma_key`` in its unit, ``lever_arm_m``
only where the kind takes one), a union discriminated on ``kind``. Rules between fields:
``offset_s < 1/rate_hz``; the windows and ``allan_record_s`` inside the trajectory; each aiding
source gives at least one measurement in the calibration window; ``[ekf]`` / ``[smoother]``
accepted by ``EkfConfig`` / ``SmootherConfig.with_options`` (with the scenario's ``coning``);
``name`` does not end in ``-amplified``; an amplified scenario needs ``sensors.mode = "model"``;
the sensor part (preset, overrides, nav rate) is a valid sensor configuration; the navigation
rate is at least twice the motion's highest frequency (:data:`NAV_RATE_FRACTION`). A preset path
and a trajectory path (``*.toml``) are relative to the scenario file.

:meth:`Scenario.to_dict` writes the table plus ``amplification`` (the variant's factor, 1 for
the base); :func:`scenario_from_record` reads it back, variant included.

Every mistake (unknown key, wrong type, NaN, out of range, windows outside the trajectory)
raises :class:`ScenarioError` naming the file, the field path (``calibration.aiding[0].sigma_m``),
the value and what is allowed.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal, Self, Union

from pydantic import (
    Field,
    PlainValidator,
    TypeAdapter,
    ValidationError,
    ValidationInfo,
    create_model,
    field_validator,
    model_validator,
)

import trajectories as T
from compensation.compensator import LOOK_AHEAD_INTERVALS
from compensation.config import EkfConfig, EstimatorConfig, SmootherConfig
from compensation.measurements import MODELS, MeasurementModel
from compensation.priors import EstimatorPriors, OptionError
from ins_sim.core.schema import Choice, Loc, Range, Schema, SchemaError, Text, Vector, dotted, field_error, table_error
from ins_sim.sensors.config import MODES, TRIAD_RANGES, TriadConfig, load_sensor_config, unit_draw
from ins_sim.sensors.triad import readout_latency_s
from ins_sim.strapdown.mechanization import CONING_SAMPLES
from trajectories.program import compile_spec

AMPLIFIED_SUFFIX = "-amplified"
ESTIMATOR_NAMES = ("ekf", "smoother")
#: The key a batch adds to a record (:meth:`Scenario.to_dict`): the file it came from.
_SOURCE_KEY = "_source"


class ScenarioError(SchemaError):
    """A scenario file or name is invalid (the CLI exits with code 2); each line names the
    file, the field path, the value and the rule."""


# --- constrained types: each range once --------------------------------------------------

Duration = Annotated[float, Range(0.0, 1e7, lo_open=True)]
StartTime = Annotated[float, Range(0.0, 1e7)]
NavRate = Annotated[float, TRIAD_RANGES["nav_rate_hz"]]
AidingRate = Annotated[float, Range(0.0, 1e4, lo_open=True)]
#: A noise sigma in its key's unit (m, m/s, arcsec).
Sigma = Annotated[float, Range(0.0, 1e6, lo_open=True)]
Offset = Annotated[float, Range(0.0, 1e6)]
LeverArm = Annotated[tuple[float, float, float], Vector(3, Range(-100.0, 100.0))]
#: An amplification of the true dynamic error (module docstring, "Variants").
Factor = Annotated[float, Range(1.0, 1e4)]
Seed = Annotated[int, Range(0, math.inf)]
_SEED = TypeAdapter(Seed)  # Scenario.with_seed


def _base_name(value: Any) -> str:
    """A scenario's own name: the suffix names its variant."""
    if not isinstance(value, str) or not value or value.endswith(AMPLIFIED_SUFFIX):
        raise field_error(f"a non-empty string not ending in {AMPLIFIED_SUFFIX!r} (reserved for variants)")
    return value


def trajectory_path(name_or_path: str) -> Path:
    """The motion spec of a scenario's ``trajectory``: a catalogue name or a ``*.toml`` path."""
    return Path(name_or_path) if name_or_path.endswith(".toml") else T.catalogue_path(name_or_path)


def _trajectory(value: Any, info: ValidationInfo) -> str:
    """A trajectory of the catalogue (``trajectories/catalogue/*.toml``), or a motion spec file
    (``*.toml``, relative to the scenario file) that is valid; a file becomes its absolute path."""
    catalogue = T.names()
    if isinstance(value, str) and value in catalogue:
        return value
    if not isinstance(value, str) or not value.endswith(".toml"):
        raise field_error(f"a catalogue trajectory ({', '.join(catalogue)}) or a motion spec file *.toml")
    source = str((info.context or {}).get("source", "<dict>"))
    p = Path(value)
    if not p.is_absolute() and source != "<dict>":
        p = Path(source).parent / p
    if not p.is_file():
        raise field_error(f"an existing motion spec file (not found: {str(p)!r})")
    try:
        T.load_spec(p)
    except (T.SpecError, OSError) as exc:
        raise field_error(f"a valid motion spec file: {exc}") from None
    return str(p.resolve())


def _estimators(value: Any) -> tuple[str, ...]:
    """Distinct stages of :data:`ESTIMATOR_NAMES`, in the order given."""
    known = isinstance(value, list | tuple) and all(e in ESTIMATOR_NAMES for e in value)
    if not known or len(set(value)) != len(value):
        raise field_error(f"a list of distinct names from {ESTIMATOR_NAMES}")
    return tuple(value)


class _Table(Schema):
    """A table of a scenario file: errors are :class:`ScenarioError` naming the file (the
    ``source`` of the validation context)."""

    error = ScenarioError

    @classmethod
    def _locate(cls, loc: Loc, context: Mapping[str, Any]) -> tuple[str, str]:
        """``("calibration", "aiding", 0, "attitude", "sigma_arcsec")`` -> ``(source,
        "calibration.aiding[0].sigma_arcsec")``: the union's kind tag after an index dropped."""
        path = tuple(p for i, p in enumerate(loc) if not (i and isinstance(loc[i - 1], int) and p in MODELS))
        return str(context.get("source", "<dict>")), dotted(path)


# --- aiding: one model per registered kind ------------------------------------------------


class AidingSpec(_Table):
    """One aiding source of the calibration window: ``kind`` (:data:`MODELS`), ``rate_hz``,
    the first measurement ``offset_s`` after the window start (``< 1/rate_hz``), the noise
    sigma under the kind's ``sigma_key`` in that key's unit (:attr:`sigma` in SI) and, for the
    kinds that take one, ``lever_arm_m`` (body axes)."""

    kind: str
    rate_hz: AidingRate
    offset_s: Offset = 0.0

    @property
    def sigma(self) -> float:
        """The noise sigma in SI: m, m/s or rad."""
        model = MODELS[self.kind]
        return float(getattr(self, model.sigma_key)) * model.sigma_to_si

    @model_validator(mode="after")
    def _offset_within_one_period(self) -> Self:
        """``offset_s < 1/rate_hz``: the first measurement is within one period of the start."""
        if self.offset_s >= 1.0 / self.rate_hz:
            raise field_error(f"must be < 1/rate_hz = {1.0 / self.rate_hz:g} s", loc=("offset_s",), value=self.offset_s)
        return self


class _LeverArmAiding(AidingSpec):
    """A kind with a lever arm (antenna position in body axes, m; default zero)."""

    lever_arm_m: LeverArm = (0.0, 0.0, 0.0)


class _NoLeverArmAiding(AidingSpec):
    """A kind without a lever arm (the key is refused; the arm is zero)."""

    lever_arm_m: ClassVar[tuple[float, float, float]] = (0.0, 0.0, 0.0)


def _aiding_model(model: type[MeasurementModel]) -> type[AidingSpec]:
    """The aiding model of one kind: ``kind`` its tag, its ``sigma_key`` required."""
    base: type[AidingSpec] = _LeverArmAiding if model.lever_arm else _NoLeverArmAiding
    fields: dict[str, Any] = {"kind": (Literal[model.kind], ...), model.sigma_key: (Sigma, ...)}
    return create_model(f"{model.__name__}Aiding", __base__=base, __doc__=AidingSpec.__doc__, **fields)


if TYPE_CHECKING:
    Aiding = _LeverArmAiding | _NoLeverArmAiding
else:
    # the union of the models made from the registry (built at run time, hence Union[...])
    _KINDS = tuple(_aiding_model(m) for m in MODELS.values())
    Aiding = Annotated[Union[_KINDS], Field(discriminator="kind")]  # noqa: UP007


# --- the tables ---------------------------------------------------------------------------


class SensorsTable(_Table):
    """``[sensors]``: a preset name or a sensor TOML path, the mode, the navigation rate and
    dotted overrides of the sensor configuration (:mod:`ins_sim.sensors.config`)."""

    preset: Text
    mode: Annotated[str, Choice(MODES)] = "model"
    nav_rate_hz: NavRate = 200.0
    overrides: dict[str, Any] = Field(default_factory=dict)


class CalibrationTable(_Table):
    """``[calibration]``: the window ``[start_s, start_s + duration_s]`` and its aiding."""

    start_s: StartTime = 0.0
    duration_s: Duration
    aiding: tuple[Aiding, ...] = ()


class FreeInertialTable(_Table):
    """``[free_inertial]``: the window after the calibration."""

    duration_s: Duration


class AmplifiedTable(_Table):
    """``[amplified]``: the factor of the ``NAME-amplified`` variant."""

    factor: Factor = 100.0


class QuickTable(_Table):
    """``[quick]``: what ``bench --quick`` shortens; an absent key keeps the scenario's value."""

    calibration_duration_s: Duration | None = None
    free_inertial_duration_s: Duration | None = None
    nav_rate_hz: NavRate | None = None
    aiding_rate_hz: AidingRate | None = None


_ESTIMATOR_CONFIGS: dict[str, type[EstimatorConfig]] = {"ekf": EkfConfig, "smoother": SmootherConfig}


class ScenarioTable(_Table):
    """A scenario file (module docstring); validate with ``ScenarioTable.parse(d, {"source": file})``."""

    name: Annotated[str, PlainValidator(_base_name)]
    description: Text = ""
    trajectory: Annotated[str, PlainValidator(_trajectory)]
    seed: Seed = 0
    coning: Annotated[str, Choice(tuple(CONING_SAMPLES))] = "two-sample"
    estimators: Annotated[tuple[str, ...], PlainValidator(_estimators)] = ("ekf",)
    sensors: SensorsTable
    calibration: CalibrationTable
    free_inertial: FreeInertialTable
    ekf: dict[str, Any] = Field(default_factory=dict)
    smoother: dict[str, Any] = Field(default_factory=dict)
    amplified: AmplifiedTable = AmplifiedTable()
    amplification: Factor = 1.0
    allan_record_s: Duration | None = None
    quick: QuickTable = QuickTable()

    @field_validator("ekf", "smoother")
    @classmethod
    def _estimator_options(cls, options: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        """The estimator's config class accepts the table (``with_options`` on default priors)."""
        coning = info.data.get("coning")
        if coning is None:  # its own error is reported
            return options
        try:
            _ESTIMATOR_CONFIGS[str(info.field_name)].with_options(EstimatorPriors(), options, coning=coning)
        except OptionError as exc:
            raise field_error(exc.allowed, loc=(exc.field,), value=exc.value) from None
        return options

    @model_validator(mode="after")
    def _windows_inside_the_trajectory(self) -> Self:
        """Both windows and ``allan_record_s`` end by the trajectory's end; each aiding source
        gives at least one measurement in the calibration window."""
        duration = T.load_spec(trajectory_path(self.trajectory)).duration_s
        if self.allan_record_s is not None and self.allan_record_s > duration + 1e-9:
            raise field_error(
                f"must not exceed the trajectory's {duration:g} s", loc=("allan_record_s",), value=self.allan_record_s
            )
        cal = self.calibration
        end = cal.start_s + cal.duration_s + self.free_inertial.duration_s
        if end > duration + 1e-9:
            raise table_error(
                f"calibration [{cal.start_s:g}, {cal.start_s + cal.duration_s:g}] s + free_inertial "
                f"{self.free_inertial.duration_s:g} s ends at {end:g} s, after the end of trajectory "
                f"{self.trajectory!r} ({duration:g} s)"
            )
        for i, a in enumerate(cal.aiding):
            if a.rate_hz * cal.duration_s < 1.0:
                raise field_error(
                    f"gives no {a.kind} measurement in the {cal.duration_s:g} s calibration window "
                    "(rate_hz * calibration.duration_s must be >= 1)",
                    loc=("calibration", "aiding", i, "rate_hz"),
                    value=a.rate_hz,
                )
        return self


# --- the scenario -------------------------------------------------------------------------


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (module docstring), flat: the table's values with the preset path
    resolved and the variant applied. Times in s, rates in Hz; aiding sigmas in SI
    (:attr:`AidingSpec.sigma`). Build it with :func:`load_scenario`, :func:`scenario_from_dict`
    or :func:`scenario_from_record`; ``dataclasses.replace`` gives a changed copy (not
    re-validated)."""

    name: str
    description: str
    trajectory: str
    seed: int
    coning: str
    estimators: tuple[str, ...]
    sensor_preset: str
    sensor_mode: str
    nav_rate_hz: float
    sensor_overrides: Mapping[str, Any]
    calibration_start_s: float
    calibration_duration_s: float
    aiding: tuple[Aiding, ...]
    free_inertial_duration_s: float
    ekf_options: Mapping[str, Any]
    smoother_options: Mapping[str, Any]
    amplification: float
    amplified_factor: float
    quick: Mapping[str, float]
    allan_record_s: float | None
    source: str

    @property
    def calibration_end_s(self) -> float:
        return self.calibration_start_s + self.calibration_duration_s

    @property
    def end_s(self) -> float:
        return self.calibration_end_s + self.free_inertial_duration_s

    @property
    def amplified(self) -> bool:
        return self.amplification != 1.0

    @property
    def trajectory_path(self) -> Path:
        """The motion spec file of :attr:`trajectory` (:func:`trajectory_path`)."""
        return trajectory_path(self.trajectory)

    def sensor_config(self) -> TriadConfig:
        """The validated :class:`~ins_sim.sensors.config.TriadConfig` of this scenario (a
        missing preset file is a :class:`ScenarioError` too)."""
        ov = {**dict(self.sensor_overrides), "triad.mode": self.sensor_mode, "triad.nav_rate_hz": self.nav_rate_hz}
        try:
            return load_sensor_config(self.sensor_preset, ov)
        except (ValueError, OSError) as exc:
            raise ScenarioError(f"{self.source}: [sensors]: {exc}") from None

    def with_unit_draw(self, rng) -> Scenario:
        """This scenario with another unit of its sensor preset's population
        (:func:`ins_sim.sensors.config.unit_draw`); the estimators should still be tuned from
        the nominal scenario, whose specification they know."""
        return replace(
            self,
            sensor_overrides=MappingProxyType({**dict(self.sensor_overrides), **unit_draw(self.sensor_config(), rng)}),
        )

    def record_margin_s(self) -> float:
        """How far the record must extend past the free-inertial window: the compensated output's
        look-ahead (:data:`compensation.compensator.LOOK_AHEAD_INTERVALS`) plus the physics mode's
        readout latency (:func:`ins_sim.sensors.triad.readout_latency_s`), s."""
        return LOOK_AHEAD_INTERVALS / self.nav_rate_hz + readout_latency_s(self.sensor_config())

    def amplified_variant(self) -> Scenario:
        """``NAME-amplified``: this scenario with the analytic dynamic error times its
        ``[amplified] factor`` (module docstring; model mode only)."""
        out = replace(self, name=self.name + AMPLIFIED_SUFFIX, amplification=self.amplified_factor)
        _check_variant(out)
        return out

    def with_sensor_mode(self, mode: str) -> Scenario:
        """This scenario with the sensors in ``mode`` (``"model"`` or ``"physics"``), validated as a
        file with that mode is (the sensor part, the variant, the record's margin)."""
        out = replace(self, sensor_mode=mode)
        out.sensor_config()
        _check_variant(out)
        _check_margin(out)
        return out

    def with_seed(self, seed: int) -> Scenario:
        """This scenario with ``seed`` (an integer >= 0, as the file's ``seed``)."""
        try:
            return replace(self, seed=_SEED.validate_python(seed))
        except ValidationError as exc:
            raise ScenarioError.from_validation_error(exc, lambda loc: ("", "seed")) from None

    def to_dict(self) -> dict:
        """Plain dict (JSON friendly): the scenario table plus ``amplification``; the inverse
        is :func:`scenario_from_record`."""
        return {
            "name": self.name,
            "description": self.description,
            "trajectory": self.trajectory,
            "seed": self.seed,
            "coning": self.coning,
            "estimators": list(self.estimators),
            "sensors": {
                "preset": self.sensor_preset,
                "mode": self.sensor_mode,
                "nav_rate_hz": self.nav_rate_hz,
                "overrides": dict(self.sensor_overrides),
            },
            "calibration": {
                "start_s": self.calibration_start_s,
                "duration_s": self.calibration_duration_s,
                "aiding": [a.model_dump(mode="json") for a in self.aiding],
            },
            "free_inertial": {"duration_s": self.free_inertial_duration_s},
            "ekf": dict(self.ekf_options),
            "smoother": dict(self.smoother_options),
            "amplified": {"factor": self.amplified_factor},
            "amplification": self.amplification,
            "quick": dict(self.quick),
            **({"allan_record_s": self.allan_record_s} if self.allan_record_s is not None else {}),
        }


def _scenario(table: ScenarioTable, source: str) -> Scenario:
    """The flat scenario of a validated table; a relative preset path is taken from the file's directory."""
    preset = table.sensors.preset
    if preset.endswith(".toml") and not Path(preset).is_absolute() and source != "<dict>":
        preset = str((Path(source).parent / preset).resolve())
    return Scenario(
        name=table.name,
        description=table.description,
        trajectory=table.trajectory,
        seed=table.seed,
        coning=table.coning,
        estimators=table.estimators,
        sensor_preset=preset,
        sensor_mode=table.sensors.mode,
        nav_rate_hz=table.sensors.nav_rate_hz,
        sensor_overrides=MappingProxyType(table.sensors.overrides),
        calibration_start_s=table.calibration.start_s,
        calibration_duration_s=table.calibration.duration_s,
        aiding=table.calibration.aiding,
        free_inertial_duration_s=table.free_inertial.duration_s,
        ekf_options=MappingProxyType(table.ekf),
        smoother_options=MappingProxyType(table.smoother),
        amplification=table.amplification,
        amplified_factor=table.amplified.factor,
        quick=MappingProxyType(table.quick.model_dump(exclude_none=True)),
        allan_record_s=table.allan_record_s,
        source=source,
    )


def _validated(d: Any, source: str) -> Scenario:
    """The table ``d`` validated (fields, rules between them, the sensor part, the record's
    margin) as a scenario."""
    sc = _scenario(ScenarioTable.parse(d, context={"source": source}), source)
    sc.sensor_config()  # validates the sensor part (preset, overrides, rate) now, with the file named
    _check_margin(sc)
    _check_nav_rate(sc)
    return sc


def _check_margin(sc: Scenario) -> None:
    """The trajectory lasts past the free-inertial window by the record's margin
    (:meth:`Scenario.record_margin_s`): no scored interval is compensated from edge values."""
    duration = T.load_spec(sc.trajectory_path).duration_s
    margin = sc.record_margin_s()
    if sc.end_s + margin > duration + 1e-9:
        raise ScenarioError(
            f"{sc.source}: free_inertial.duration_s = {sc.free_inertial_duration_s:g} is not allowed: the scored "
            f"window ends at {sc.end_s:g} s and the record must go on {1e3 * margin:.0f} ms past it (the compensated "
            f"output's look-ahead and the readout latency), but trajectory {sc.trajectory!r} ends at {duration:g} s"
        )


#: The navigation rate must be at least ``1 / NAV_RATE_FRACTION`` times the motion's highest
#: frequency (:meth:`trajectories.program.Program.f_max_hz` over the record): the Nyquist rate of
#: the navigation grid. Below it the increments sample the motion too coarsely for the coning and
#: sculling algorithms' low-order model of the rates over an update (a 20 Hz motion navigated at
#: 10 Hz drifts hundreds of metres in seconds) and for the regressors' differentiator.
NAV_RATE_FRACTION = 0.5


def _check_nav_rate(sc: Scenario) -> None:
    """The motion's highest frequency is at most :data:`NAV_RATE_FRACTION` of the navigation rate."""
    f_max = compile_spec(T.load_spec(sc.trajectory_path)).f_max_hz(0.0, sc.end_s + sc.record_margin_s())
    if f_max > NAV_RATE_FRACTION * sc.nav_rate_hz:
        raise ScenarioError(
            f"{sc.source}: sensors.nav_rate_hz = {sc.nav_rate_hz:g} is not allowed: trajectory {sc.trajectory!r} "
            f"moves at up to {f_max:g} Hz, so the navigation rate must be at least {f_max / NAV_RATE_FRACTION:g} Hz "
            "(twice the motion's highest frequency: the Nyquist rate of the navigation grid)"
        )


def _check_variant(sc: Scenario) -> None:
    """An amplified scenario scales the analytic dynamic error: it needs model mode."""
    if sc.amplified and sc.sensor_mode != "model":
        raise ScenarioError(
            f"{sc.source}: the amplified variant needs sensors.mode = 'model' (it scales the "
            f"analytic dynamic error); got {sc.sensor_mode!r}"
        )


def scenario_from_dict(d: Mapping[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a parsed scenario table (module docstring) into a :class:`Scenario`."""
    sc = _validated(d, source)
    _check_variant(sc)
    return sc


def scenario_from_record(record: Mapping[str, Any], source: str) -> Scenario:
    """The scenario of a record (:meth:`Scenario.to_dict`, as the IMU files and the batch
    workers carry it), variant included: the table is validated as a file is (``amplification``
    in its range too) under the name without ``-amplified``, then the recorded name is
    restored. The variant's need for model mode is the loader's rule and is not applied again:
    a record may be of a scenario changed after loading (``bench --sensor-mode physics`` on a
    variant). A ``_source`` key (the file a batch read) is ignored; ``source`` names the
    record in messages."""
    if not isinstance(record, Mapping):
        raise ScenarioError.at("expected a table", where=source, value=record)
    name = record.get("name")
    table = {k: v for k, v in record.items() if k != _SOURCE_KEY}
    if isinstance(name, str):
        table["name"] = name.removesuffix(AMPLIFIED_SUFFIX)
    sc = _validated(table, source)
    return replace(sc, name=record["name"])


def apply_quick(sc: Scenario) -> Scenario:
    """The shortened scenario of ``[quick]`` (windows, nav rate, aiding rates capped)."""
    q = sc.quick
    cap = q.get("aiding_rate_hz", math.inf)
    out = replace(
        sc,
        calibration_duration_s=q.get("calibration_duration_s", sc.calibration_duration_s),
        free_inertial_duration_s=q.get("free_inertial_duration_s", sc.free_inertial_duration_s),
        nav_rate_hz=q.get("nav_rate_hz", sc.nav_rate_hz),
        aiding=tuple(a if a.rate_hz <= cap else a.replace(rate_hz=cap, offset_s=0.0) for a in sc.aiding),
        allan_record_s=None,
    )
    out.sensor_config()
    _check_margin(out)
    _check_nav_rate(out)
    return out


def _dir() -> Path:
    return Path(str(resources.files("ins_sim") / "scenarios"))


def base_names() -> list[str]:
    """Names of the shipped scenario files."""
    return sorted(p.stem for p in _dir().glob("*.toml"))


def names() -> list[str]:
    """Every shipped scenario and its amplified variant (``NAME``, ``NAME-amplified``)."""
    return [v for n in base_names() for v in (n, n + AMPLIFIED_SUFFIX)]


def load_scenario(name_or_path: str | Path, quick: bool = False) -> Scenario:
    """A shipped scenario by name (``"lab-calibration"``, ``"lab-calibration-amplified"``) or a TOML path."""
    text = str(name_or_path)
    amplified = text.endswith(AMPLIFIED_SUFFIX)
    base = text[: -len(AMPLIFIED_SUFFIX)] if amplified else text
    p = Path(base)
    if p.suffix != ".toml":
        p = _dir() / f"{base}.toml"
        if not p.is_file():
            raise ScenarioError(f"no scenario named {text!r}; known: {', '.join(names())}")
    elif not p.is_file():
        raise ScenarioError(f"scenario file {str(p)!r} not found")
    try:
        with open(p, "rb") as fh:
            d = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML: {exc}") from None
    sc = scenario_from_dict(d, str(p))
    if amplified:
        sc = sc.amplified_variant()
    return apply_quick(sc) if quick else sc
