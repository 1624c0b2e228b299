"""Motion specifications: TOML -> validated, frozen pydantic models.

A spec has a header (``name``, ``description``, ``earth``, ``gravity_m_per_s2``, optional
``lever_arm_m``), an ``[initial]`` table and two lists of tables: ``[[segment]]`` entries run
one after another, ``[[overlay]]`` entries (vibration kinds only) are superimposed on them
from ``start_s``. Every key carries its unit. Each segment kind is one model
(:data:`SEGMENT_KINDS`); a segment is their union discriminated on ``kind``.

Rules between fields: ``ramp_s`` and ``jerk_time_s`` at most half the segment's
``duration_s``; ``f_max_hz > f_min_hz``; an angular tone gives exactly one amplitude (angle,
rate or acceleration), converted to SI (rad, or m/s^2 for a linear tone); a random vibration's
PSD table is the one of its ``quantity``, at least 2 breakpoints with strictly increasing
frequencies and positive levels (:class:`RandomVibration`); ``start_s`` only in
overlays, which must end by the last segment's end; ``[initial]`` takes ``lat_deg``/``lon_deg``
on ``earth = "wgs84"`` and ``north_m``/``east_m`` on ``"flat"``; the speed never goes negative
and turns, climbs and descents need forward speed.

Any mistake (an unknown kind or key, a missing field, a value of the wrong type, NaN, a value
out of range, a broken rule) raises :class:`SpecError` naming the source, the segment
(``segment 3 (turn)``, ``overlay 1 (coning)``, ``tone 2``), the field, the value and what is
allowed. Nothing is clipped or guessed. The README's trajectory section documents the kinds
with the continuity each guarantees.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, Self, get_args

from pydantic import (
    AfterValidator,
    BeforeValidator,
    Field,
    PrivateAttr,
    ValidationInfo,
    WrapValidator,
    field_validator,
    model_validator,
)
from pydantic_core.core_schema import ValidatorFunctionWrapHandler

from ins_sim.core.schema import (
    FINITE,
    Choice,
    Loc,
    Range,
    Schema,
    SchemaError,
    Text,
    Vector,
    Vector3,
    dotted,
    field_error,
    table_error,
)
from ins_sim.core.units import STANDARD_GRAVITY


class SpecError(SchemaError):
    """A motion spec is invalid; the message names where, which field, the value and the rule."""

    VALUE = "field '{field}' = {value!r} is invalid: {rule}"
    MISSING = "missing required field '{field}'"


# --- constrained types: each range once --------------------------------------------------

Duration = Annotated[float, Range(0.0, 1e6, lo_open=True)]
Positive = Annotated[float, Range(0.0, math.inf, lo_open=True)]
FrequencyHz = Annotated[float, Range(0.0, 5000.0, lo_open=True)]
AngleDeg = Annotated[float, Range(-360.0, 360.0)]
SmallAngleDeg = Annotated[float, Range(0.0, 10.0, lo_open=True)]
SpeedChange = Annotated[float, Range(0.0, 3000.0, lo_open=True)]

AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
EARTH_MODELS = ("wgs84", "flat")


def _unit_axis(value: Any, handler: ValidatorFunctionWrapHandler) -> tuple[float, float, float]:
    if isinstance(value, str) and value in AXES:
        return AXES[value]
    if not isinstance(value, list | tuple):
        raise field_error("must be 'x', 'y', 'z' or a list of 3 numbers")
    v = handler(value)
    n = math.sqrt(sum(c * c for c in v))
    if n < 1e-9:
        raise field_error("must be a non-zero vector")
    return (v[0] / n, v[1] / n, v[2] / n)


#: A body axis: ``"x"``, ``"y"``, ``"z"`` or a non-zero 3-vector, normalised to a unit 3-tuple.
Axis = Annotated[tuple[float, float, float], Vector(3), WrapValidator(_unit_axis)]


def _non_empty(value: Any) -> Any:
    if isinstance(value, list | tuple) and not value:
        raise field_error("must be a non-empty list of tables")
    return value


class _SpecTable(Schema):
    """A table of a motion spec: errors are :class:`SpecError`, placed by segment and tone."""

    error = SpecError

    @classmethod
    def _locate(cls, loc: Loc, context: Mapping[str, Any]) -> tuple[str, str]:
        """``("segment", 2, "angular_vibration", "tones", 0, "amplitude_deg")`` ->
        ``("spec.toml segment 3 (angular_vibration) tone 1", "amplitude_deg")``."""
        where, rest = str(context.get("source", "<spec>")), list(loc)
        if rest[:1] == ["initial"] and len(rest) > 1:
            where, rest = f"{where} [initial]", rest[1:]
        elif rest[:1] in (["segment"], ["overlay"]) and len(rest) > 1 and isinstance(rest[1], int):
            where, rest = f"{where} {rest[0]} {rest[1] + 1}", rest[2:]
            if rest and rest[0] in SEGMENT_KINDS:
                where, rest = f"{where} ({rest[0]})", rest[1:]
            if rest[:1] == ["tones"] and len(rest) > 1 and isinstance(rest[1], int):
                where, rest = f"{where} tone {rest[1] + 1}", rest[2:]
        return where, dotted(tuple(rest))


# --- tones -------------------------------------------------------------------------------


class _Tone(_SpecTable):
    frequency_hz: FrequencyHz
    phase_deg: AngleDeg = 0.0

    @property
    def phase_rad(self) -> float:
        return math.radians(self.phase_deg)


#: Angular tone amplitude fields and their conversion ``(value, omega) -> angle amplitude, rad``.
_ANGLE_AMPLITUDE_RAD: dict[str, Callable[[float, float], float]] = {
    "amplitude_deg": lambda a, w: math.radians(a),
    "rate_amplitude_deg_per_s": lambda a, w: math.radians(a) / w,
    "accel_amplitude_rad_per_s2": lambda a, w: a / w**2,
}


class AngularTone(_Tone):
    """One tone of an angular vibration; exactly one amplitude field, as angle, rate or
    angular acceleration."""

    amplitude_deg: Positive | None = None
    rate_amplitude_deg_per_s: Positive | None = None
    accel_amplitude_rad_per_s2: Positive | None = None

    @model_validator(mode="after")
    def _one_amplitude(self) -> Self:
        given = [k for k in _ANGLE_AMPLITUDE_RAD if getattr(self, k) is not None]
        if len(given) != 1:
            raise table_error(
                f"give exactly one amplitude field of {', '.join(_ANGLE_AMPLITUDE_RAD)}; got {given or 'none'}"
            )
        return self

    @property
    def amplitude(self) -> float:
        """Angle amplitude, rad."""
        key = next(k for k in _ANGLE_AMPLITUDE_RAD if getattr(self, k) is not None)
        return _ANGLE_AMPLITUDE_RAD[key](getattr(self, key), 2.0 * math.pi * self.frequency_hz)


class LinearTone(_Tone):
    """One tone of a linear vibration: its acceleration amplitude."""

    accel_amplitude_m_per_s2: Positive

    @property
    def amplitude(self) -> float:
        """Acceleration amplitude, m/s^2."""
        return self.accel_amplitude_m_per_s2


# --- segment kinds -----------------------------------------------------------------------


def _at_most_half(key: str, value: float | None, duration_s: float) -> None:
    if value is not None and 2.0 * value > duration_s:
        raise field_error(f"must be <= duration_s / 2 = {duration_s / 2}", loc=(key,), value=value)


class _Segment(_SpecTable):
    """Fields of every kind. ``start_s`` is given in ``[[overlay]]`` entries only; for a
    ``[[segment]]`` it is the end of the previous one. ``index`` and ``where`` (for messages)
    are set by :class:`MotionSpec`."""

    kind: str
    duration_s: Duration
    start_s: Annotated[float, Range(0.0, math.inf)] = 0.0
    _index: int = PrivateAttr(0)
    _where: str = PrivateAttr("")

    @property
    def index(self) -> int:
        return self._index

    @property
    def where(self) -> str:
        return self._where

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def placed(self, index: int, where: str, start_s: float) -> Self:
        out = self.model_copy(update={"start_s": start_s})
        out._index, out._where = index, where
        return out


class _Ramped(_Segment):
    """``ramp_s``: the envelope (or spin-up) ramp; None: the kind's default."""

    ramp_s: Positive | None = None

    @model_validator(mode="after")
    def _ramp_fits(self) -> Self:
        _at_most_half("ramp_s", self.ramp_s, self.duration_s)
        return self


class Hold(_Segment):
    kind: Literal["hold"]


class Accelerate(_Segment):
    kind: Literal["accelerate"]
    delta_speed_m_per_s: SpeedChange


class Decelerate(_Segment):
    kind: Literal["decelerate"]
    delta_speed_m_per_s: SpeedChange


class Turn(_Ramped):
    kind: Literal["turn"]
    heading_change_deg: Annotated[float, Range(-3600.0, 3600.0)]


class Climb(_Segment):
    kind: Literal["climb"]
    flight_path_deg: Annotated[float, Range(0.0, 60.0)]


class Descend(_Segment):
    kind: Literal["descend"]
    flight_path_deg: Annotated[float, Range(-60.0, 0.0)]


class Rate(_Ramped):
    kind: Literal["rate"]
    axis: Axis
    rate_deg_per_s: Annotated[float, Range(-1e5, 1e5)]


class AngularAcceleration(_Segment):
    kind: Literal["angular_acceleration"]
    axis: Axis
    accel_rad_per_s2: Annotated[float, Range(-1e6, 1e6)]
    jerk_time_s: Positive | None = None

    @model_validator(mode="after")
    def _jerk_fits(self) -> Self:
        _at_most_half("jerk_time_s", self.jerk_time_s, self.duration_s)
        return self


class AngularVibration(_Ramped):
    kind: Literal["angular_vibration"]
    axis: Axis
    tones: Annotated[tuple[AngularTone, ...], BeforeValidator(_non_empty)]


class Coning(_Ramped):
    kind: Literal["coning"]
    half_angle_deg: SmallAngleDeg
    frequency_hz: FrequencyHz
    axis: Axis = AXES["x"]


class Sculling(_Ramped):
    kind: Literal["sculling"]
    frequency_hz: FrequencyHz
    angular_amplitude_deg: SmallAngleDeg
    angular_axis: Axis = AXES["x"]
    linear_accel_amplitude_m_per_s2: Annotated[float, Range(0.0, 2000.0, lo_open=True)]
    linear_axis: Axis = AXES["y"]
    phase_deg: AngleDeg = 0.0


class LinearVibration(_Ramped):
    kind: Literal["linear_vibration"]
    axis: Axis
    tones: Annotated[tuple[LinearTone, ...], BeforeValidator(_non_empty)]


# --- random vibration --------------------------------------------------------------------

#: Tones per octave of a ``random_vibration`` band when ``n_tones`` is not given.
TONES_PER_OCTAVE = 50

ToneCount = Annotated[int, Range(1, 5000)]
Seed = Annotated[int, Range(0, 2**63 - 1)]
AngularPsdLevel = Annotated[float, Range(0.0, 1e8, lo_open=True)]  # (rad/s^2)^2/Hz
LinearPsdLevel = Annotated[float, Range(0.0, 1e4, lo_open=True)]  # g^2/Hz
#: PSD breakpoints ``((f_hz, level), ...)``, frequencies strictly increasing.
PsdTable = tuple[tuple[float, float], ...]


def _breakpoint(value: Any) -> Any:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise field_error("expected a breakpoint [f_hz, level]")
    return value


def _at_least_two(value: Any) -> Any:
    if not isinstance(value, list | tuple) or len(value) < 2:
        raise field_error("expected a list of at least 2 breakpoints [[f_hz, level], ...]")
    return value


def _increasing(table: PsdTable) -> PsdTable:
    for i in range(1, len(table)):
        if table[i][0] <= table[i - 1][0]:
            raise field_error(
                f"breakpoint frequencies must increase strictly (the previous breakpoint is at {table[i - 1][0]:g} Hz)",
                loc=(i, 0),
                value=table[i][0],
            )
    return table


_BREAKPOINT = BeforeValidator(_breakpoint)
_AT_LEAST_TWO, _INCREASING = BeforeValidator(_at_least_two), AfterValidator(_increasing)
AngularPsdTable = Annotated[
    tuple[Annotated[tuple[FrequencyHz, AngularPsdLevel], _BREAKPOINT], ...], _AT_LEAST_TWO, _INCREASING
]
LinearPsdTable = Annotated[
    tuple[Annotated[tuple[FrequencyHz, LinearPsdLevel], _BREAKPOINT], ...], _AT_LEAST_TWO, _INCREASING
]

#: ``quantity`` of a ``random_vibration`` -> its PSD key, the key's unit and the factor to SI.
_PSD_KEYS = {
    "angular": ("psd_rad2_per_s4_per_hz", "(rad/s^2)^2/Hz", 1.0),
    "linear": ("psd_g2_per_hz", "g^2/Hz", STANDARD_GRAVITY**2),
}


class _RandomVibration(_Ramped):
    """Random vibration about or along ``axis``: tones with random phases from ``seed`` whose
    amplitudes realise the acceleration PSD ``accel_psd`` on ``tone_count`` frequency bins,
    equal in ``log f`` or in ``f`` (``spacing``; :func:`.program.psd_tones`)."""

    axis: Axis
    seed: Seed = 0
    spacing: ClassVar[Literal["log", "linear"]] = "log"


class RandomVibration(_RandomVibration):
    """Random vibration as vibration specifications give it (MIL-STD-810H Method 514.8,
    IEC 60068-2-64): a table of breakpoints ``[f_hz, level]`` of the one-sided acceleration
    PSD, interpolated log-log between breakpoints (a straight line on log-log axes:
    ``S = S_i (f / f_i)^m`` with ``m = log(S_(i+1) / S_i) / log(f_(i+1) / f_i)``, so +3 dB/oct
    is ``m = 1`` and -6 dB/oct ``m = -2``); the band runs from the first breakpoint to the last.

    ``quantity = "angular"``: angular acceleration about ``axis``, levels in
    ``psd_rad2_per_s4_per_hz``; ``"linear"``: acceleration along ``axis`` (path-body axes),
    levels in ``psd_g2_per_hz`` (``g = STANDARD_GRAVITY``). ``n_tones`` log-spaced tones, by
    default ``TONES_PER_OCTAVE`` per octave of the band and at least ``TONES_PER_OCTAVE``."""

    kind: Literal["random_vibration"]
    quantity: Annotated[str, Choice(tuple(_PSD_KEYS))]
    psd_rad2_per_s4_per_hz: AngularPsdTable | None = None
    psd_g2_per_hz: LinearPsdTable | None = None
    n_tones: ToneCount | None = None

    @model_validator(mode="before")
    @classmethod
    def _table_of_the_quantity(cls, data: Any) -> Any:
        quantity = data.get("quantity") if isinstance(data, Mapping) else None
        if not isinstance(quantity, str) or quantity not in _PSD_KEYS:
            return data  # the field's own validation reports it
        key, unit, _ = _PSD_KEYS[quantity]
        for other, (other_key, _, _) in _PSD_KEYS.items():
            if other != quantity and other_key in data:
                raise field_error(
                    f"applies to quantity = '{other}'; quantity = '{quantity}' takes {key}",
                    loc=(other_key,),
                    value=data[other_key],
                )
        if key not in data:
            rule = f"quantity = '{quantity}': PSD breakpoints [[f_hz, level in {unit}], ...]"
            raise table_error(f"missing required field '{key}' ({rule})")
        return data

    @property
    def accel_psd(self) -> PsdTable:
        """The breakpoints with levels in SI: (rad/s^2)^2/Hz, or (m/s^2)^2/Hz if linear."""
        key, _, to_si = _PSD_KEYS[self.quantity]
        return tuple((f, level * to_si) for f, level in getattr(self, key))

    @property
    def tone_count(self) -> int:
        """``n_tones``, by default ``TONES_PER_OCTAVE`` per octave (at least ``TONES_PER_OCTAVE``)."""
        if self.n_tones is not None:
            return self.n_tones
        (f_lo, _), *_, (f_hi, _) = self.accel_psd
        return math.ceil(TONES_PER_OCTAVE * max(1.0, math.log2(f_hi / f_lo)))


class RandomAngularVibration(_RandomVibration):
    """A flat angular-acceleration PSD ``accel_psd_rad2_per_s4_per_hz`` from ``f_min_hz`` to
    ``f_max_hz``: the two-breakpoint table of an angular ``random_vibration``, on ``n_tones``
    bins of equal width."""

    kind: Literal["random_angular_vibration"]
    f_min_hz: FrequencyHz
    f_max_hz: FrequencyHz
    accel_psd_rad2_per_s4_per_hz: AngularPsdLevel
    n_tones: ToneCount = 200
    quantity: ClassVar[str] = "angular"
    spacing: ClassVar[Literal["log", "linear"]] = "linear"

    @model_validator(mode="after")
    def _band(self) -> Self:
        if self.f_max_hz <= self.f_min_hz:
            raise field_error(f"must be > f_min_hz = {self.f_min_hz}", loc=("f_max_hz",), value=self.f_max_hz)
        return self

    @property
    def accel_psd(self) -> PsdTable:
        level = self.accel_psd_rad2_per_s4_per_hz
        return ((self.f_min_hz, level), (self.f_max_hz, level))

    @property
    def tone_count(self) -> int:
        return self.n_tones


#: The kinds allowed in ``[[overlay]]`` (they change no path variable).
Vibration = AngularVibration | Coning | Sculling | LinearVibration | RandomVibration | RandomAngularVibration
Segment = Annotated[
    Hold | Accelerate | Decelerate | Turn | Climb | Descend | Rate | AngularAcceleration | Vibration,
    Field(discriminator="kind"),
]
Overlay = Annotated[Vibration, Field(discriminator="kind")]


def _kinds(union: Any) -> dict[str, type[_Segment]]:
    return {get_args(m.model_fields["kind"].annotation)[0]: m for m in get_args(union)}


#: Segment kind -> its model (fields, units and defaults).
SEGMENT_KINDS = _kinds(get_args(Segment)[0])
VIBRATION_KINDS = frozenset(_kinds(Vibration))


# --- the spec ----------------------------------------------------------------------------


class Initial(_SpecTable):
    """The ``[initial]`` table: position (``lat_deg``/``lon_deg`` on WGS-84, ``north_m``/
    ``east_m`` on a flat Earth), path speed, heading and flight-path angle, sensor mount."""

    lat_deg: Annotated[float, Range(-89.0, 89.0)] = 0.0
    lon_deg: Annotated[float, Range(-180.0, 180.0)] = 0.0
    north_m: Annotated[float, FINITE] = 0.0
    east_m: Annotated[float, FINITE] = 0.0
    height_m: Annotated[float, Range(-1e4, 1e5)] = 0.0
    speed_m_per_s: Annotated[float, Range(0.0, 3000.0)] = 0.0
    heading_deg: AngleDeg = 0.0
    flight_path_deg: Annotated[float, Range(-60.0, 60.0)] = 0.0
    mount_rpy_deg: Vector3 = (0.0, 0.0, 0.0)


#: ``[initial]`` position keys of the other Earth model.
_OTHER_EARTH_KEYS = {
    "wgs84": (("north_m", "east_m"), "applies to earth = 'flat'; on wgs84 use lat_deg/lon_deg"),
    "flat": (("lat_deg", "lon_deg"), "applies to earth = 'wgs84'; on a flat Earth use north_m/east_m"),
}


def _source(info: ValidationInfo) -> str:
    return str((info.context or {}).get("source", "<spec>"))


class MotionSpec(_SpecTable):
    """A validated motion spec (module docstring)."""

    name: Text
    description: Text = ""
    earth: Annotated[str, Choice(EARTH_MODELS)] = "wgs84"
    gravity_m_per_s2: Annotated[float, Range(0.0, 100.0)] = 9.81
    lever_arm_m: Vector3 = (0.0, 0.0, 0.0)
    initial: Initial = Initial()
    segments: tuple[Segment, ...] = Field(alias="segment")
    overlays: tuple[Overlay, ...] = Field(default=(), alias="overlay")

    @property
    def duration_s(self) -> float:
        return self.segments[-1].end_s

    @field_validator("segments")
    @classmethod
    def _one_after_another(cls, segments: tuple[Segment, ...], info: ValidationInfo) -> tuple[Segment, ...]:
        if not segments:
            raise table_error("needs at least one [[segment]]")
        out: list[Segment] = []
        for i, seg in enumerate(segments):
            if "start_s" in seg.model_fields_set:
                raise field_error(
                    "only allowed in [[overlay]] entries", loc=(i, seg.kind, "start_s"), value=seg.start_s
                )
            out.append(seg.placed(i, f"{_source(info)} segment {i + 1} ({seg.kind})", out[-1].end_s if out else 0.0))
        return tuple(out)

    @field_validator("overlays")
    @classmethod
    def _within_the_segments(cls, overlays: tuple[Overlay, ...], info: ValidationInfo) -> tuple[Overlay, ...]:
        out = tuple(
            seg.placed(i, f"{_source(info)} overlay {i + 1} ({seg.kind})", seg.start_s)
            for i, seg in enumerate(overlays)
        )
        segments = info.data.get("segments")
        t_end = segments[-1].end_s if segments else math.inf  # no valid segments: their errors are reported
        for i, seg in enumerate(out):
            if seg.end_s > t_end + 1e-9:
                raise field_error(
                    f"overlay must end by the last segment's end, {t_end} s (start_s + duration_s <= {t_end})",
                    loc=(i, seg.kind, "duration_s"),
                    value=seg.duration_s,
                )
        return out

    @model_validator(mode="after")
    def _initial_and_speeds(self) -> Self:
        keys, rule = _OTHER_EARTH_KEYS[self.earth]
        for key in keys:
            if key in self.initial.model_fields_set:
                raise field_error(rule, loc=("initial", key), value=getattr(self.initial, key))
        v = self.initial.speed_m_per_s
        for i, seg in enumerate(self.segments):
            if isinstance(seg, Accelerate):
                v += seg.delta_speed_m_per_s
            elif isinstance(seg, Decelerate):
                if seg.delta_speed_m_per_s > v + 1e-12:
                    raise field_error(
                        f"must be <= the speed at the segment start, {v} m/s",
                        loc=("segment", i, seg.kind, "delta_speed_m_per_s"),
                        value=seg.delta_speed_m_per_s,
                    )
                v -= seg.delta_speed_m_per_s
            elif isinstance(seg, Turn | Climb | Descend) and v <= 0.0:
                raise table_error(
                    f"needs a forward speed > 0 at its start (speed is {v} m/s); "
                    "use a 'rate' segment to rotate a stationary body",
                    loc=("segment", i, seg.kind),
                )
        return self


# --- reading -----------------------------------------------------------------------------


def parse_spec(data: Mapping[str, Any], source: str = "<spec>") -> MotionSpec:
    """Validate a spec given as a dict (the result of reading TOML); ``source`` names it in
    messages and gives the default ``name`` (its stem)."""
    if not isinstance(data, Mapping):
        raise SpecError(f"{source}: a spec must be a table")
    return MotionSpec.parse({"name": Path(source).stem, **data}, context={"source": source})


def load_spec(path_or_text: str | Path) -> MotionSpec:
    """Read and validate a TOML spec from a file path, or from TOML text if it is not a path."""
    p = Path(path_or_text) if not isinstance(path_or_text, Path) else path_or_text
    text, source = None, "<text>"
    try:
        if isinstance(path_or_text, Path) or (len(str(path_or_text)) < 4096 and p.suffix == ".toml"):
            text, source = p.read_text(), p.name
    except FileNotFoundError as exc:
        raise SpecError(f"spec file not found: {p}") from exc
    if text is None:
        text = str(path_or_text)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{source}: not valid TOML: {exc}") from exc
    return parse_spec(data, source)
