"""Motion specifications: TOML → validated, frozen segment descriptions.

A spec has a header (``name``, ``description``, ``earth``, optional ``lever_arm_m``), an
``[initial]`` table and two lists of tables: ``[[segment]]`` entries run one after another,
``[[overlay]]`` entries (vibration kinds only) are superimposed on them from ``start_s``.
Every key carries its unit. Any mistake — an unknown kind or key, a missing field, a value
of the wrong type, NaN, a value out of range — raises :class:`SpecError` naming the segment,
the field, the value and what is allowed. Nothing is clipped or guessed.

The segment kinds, their fields and defaults are listed in :data:`SEGMENT_FIELDS`; the
README's trajectory section documents them with the continuity each guarantees.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class SpecError(ValueError):
    """A motion spec is invalid; the message names where, which field, the value and the rule."""


# --- field checks ----------------------------------------------------------------------

Check = Callable[[Any], str | None]  # returns None if fine, else the allowed range as text


def _positive(v: float) -> str | None:
    return None if v > 0.0 else "must be > 0"


def _non_negative(v: float) -> str | None:
    return None if v >= 0.0 else "must be >= 0"


def _between(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False) -> Check:
    def check(v: float) -> str | None:
        ok_lo = v > lo if lo_open else v >= lo
        ok_hi = v < hi if hi_open else v <= hi
        if ok_lo and ok_hi:
            return None
        return f"must be in {'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"

    return check


def _any(v: float) -> str | None:
    return None


@dataclass(frozen=True)
class Field:
    """One allowed key: its kind (``float``, ``int``, ``axis``, ``vec3``, ``tones``, ``table``),
    its check, and its default (``REQUIRED`` if it has none)."""

    kind: str
    check: Check = _any
    default: Any = None
    required: bool = False


def _req(kind: str, check: Check = _any) -> Field:
    return Field(kind, check, None, True)


def _opt(kind: str, default: Any, check: Check = _any) -> Field:
    return Field(kind, check, default, False)


_DURATION = _req("float", _between(0.0, 1e6, lo_open=True))
_RAMP = _opt("float", None, _positive)  # None: the kind's default

#: Allowed fields per segment kind.
SEGMENT_FIELDS: dict[str, dict[str, Field]] = {
    "hold": {"duration_s": _DURATION},
    "accelerate": {"duration_s": _DURATION, "delta_speed_m_per_s": _req("float", _between(0.0, 3000.0, lo_open=True))},
    "decelerate": {"duration_s": _DURATION, "delta_speed_m_per_s": _req("float", _between(0.0, 3000.0, lo_open=True))},
    "turn": {
        "duration_s": _DURATION,
        "heading_change_deg": _req("float", _between(-3600.0, 3600.0)),
        "ramp_s": _RAMP,
    },
    "climb": {"duration_s": _DURATION, "flight_path_deg": _req("float", _between(0.0, 60.0))},
    "descend": {"duration_s": _DURATION, "flight_path_deg": _req("float", _between(-60.0, 0.0))},
    "rate": {
        "duration_s": _DURATION,
        "axis": _req("axis"),
        "rate_deg_per_s": _req("float", _between(-1e5, 1e5)),
        "ramp_s": _RAMP,
    },
    "angular_acceleration": {
        "duration_s": _DURATION,
        "axis": _req("axis"),
        "accel_rad_per_s2": _req("float", _between(-1e6, 1e6)),
        "jerk_time_s": _opt("float", None, _positive),
    },
    "angular_vibration": {
        "duration_s": _DURATION,
        "axis": _req("axis"),
        "tones": _req("tones"),
        "ramp_s": _RAMP,
    },
    "coning": {
        "duration_s": _DURATION,
        "half_angle_deg": _req("float", _between(0.0, 10.0, lo_open=True)),
        "frequency_hz": _req("float", _between(0.0, 5000.0, lo_open=True)),
        "axis": _opt("axis", "x"),
        "ramp_s": _RAMP,
    },
    "sculling": {
        "duration_s": _DURATION,
        "frequency_hz": _req("float", _between(0.0, 5000.0, lo_open=True)),
        "angular_amplitude_deg": _req("float", _between(0.0, 10.0, lo_open=True)),
        "angular_axis": _opt("axis", "x"),
        "linear_accel_amplitude_m_per_s2": _req("float", _between(0.0, 2000.0, lo_open=True)),
        "linear_axis": _opt("axis", "y"),
        "phase_deg": _opt("float", 0.0, _between(-360.0, 360.0)),
        "ramp_s": _RAMP,
    },
    "linear_vibration": {
        "duration_s": _DURATION,
        "axis": _req("axis"),
        "tones": _req("tones"),
        "ramp_s": _RAMP,
    },
    "random_angular_vibration": {
        "duration_s": _DURATION,
        "axis": _req("axis"),
        "f_min_hz": _req("float", _between(0.0, 5000.0, lo_open=True)),
        "f_max_hz": _req("float", _between(0.0, 5000.0, lo_open=True)),
        "accel_psd_rad2_per_s4_per_hz": _req("float", _between(0.0, 1e8, lo_open=True)),
        "n_tones": _opt("int", 200, _between(1, 5000)),
        "seed": _opt("int", 0, _between(0, 2**63 - 1)),
        "ramp_s": _RAMP,
    },
}

#: Kinds allowed in ``[[overlay]]`` (they change no path variable).
VIBRATION_KINDS = frozenset({"angular_vibration", "coning", "sculling", "linear_vibration", "random_angular_vibration"})

TONE_FIELDS: dict[str, Field] = {
    "frequency_hz": _req("float", _between(0.0, 5000.0, lo_open=True)),
    "amplitude_deg": _opt("float", None, _positive),
    "rate_amplitude_deg_per_s": _opt("float", None, _positive),
    "accel_amplitude_rad_per_s2": _opt("float", None, _positive),
    "accel_amplitude_m_per_s2": _opt("float", None, _positive),
    "phase_deg": _opt("float", 0.0, _between(-360.0, 360.0)),
}

INITIAL_FIELDS: dict[str, Field] = {
    "lat_deg": _opt("float", 0.0, _between(-89.0, 89.0)),
    "lon_deg": _opt("float", 0.0, _between(-180.0, 180.0)),
    "north_m": _opt("float", 0.0),
    "east_m": _opt("float", 0.0),
    "height_m": _opt("float", 0.0, _between(-1e4, 1e5)),
    "speed_m_per_s": _opt("float", 0.0, _between(0.0, 3000.0)),
    "heading_deg": _opt("float", 0.0, _between(-360.0, 360.0)),
    "flight_path_deg": _opt("float", 0.0, _between(-60.0, 60.0)),
    "mount_rpy_deg": _opt("vec3", (0.0, 0.0, 0.0)),
}

HEADER_FIELDS = {"name", "description", "earth", "gravity_m_per_s2", "lever_arm_m", "initial", "segment", "overlay"}

_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


# --- parsed spec -----------------------------------------------------------------------


@dataclass(frozen=True)
class Tone:
    frequency_hz: float
    amplitude: float  # SI: rad for angular tones, m/s^2 for linear tones (acceleration)
    phase_rad: float


@dataclass(frozen=True)
class Segment:
    """One validated segment: its kind, its index in the spec and its fields (SI-free, as given)."""

    kind: str
    index: int
    where: str  # "segment 3" or "overlay 1", for messages
    values: dict
    start_s: float
    tones: tuple[Tone, ...] = ()

    @property
    def duration_s(self) -> float:
        return float(self.values["duration_s"])

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s


@dataclass(frozen=True)
class MotionSpec:
    """A validated motion spec (see the module docstring)."""

    name: str
    description: str
    earth: str
    gravity_m_per_s2: float
    lever_arm_m: tuple[float, float, float]
    initial: dict
    segments: tuple[Segment, ...]
    overlays: tuple[Segment, ...] = field(default=())

    @property
    def duration_s(self) -> float:
        return self.segments[-1].end_s if self.segments else 0.0


# --- parsing ---------------------------------------------------------------------------


def _fail(where: str, key: str, value: Any, rule: str) -> SpecError:
    return SpecError(f"{where}: field '{key}' = {value!r} is invalid: {rule}")


def _number(where: str, key: str, value: Any, kind: str) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(where, key, value, f"must be a number ({kind})")
    if kind == "int" and not isinstance(value, int):
        raise _fail(where, key, value, "must be an integer")
    if not math.isfinite(value):
        raise _fail(where, key, value, "must be finite (no NaN or inf)")
    return value


def _vec3(where: str, key: str, value: Any) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise _fail(where, key, value, "must be a list of 3 numbers")
    return tuple(float(_number(where, f"{key}[{i}]", v, "float")) for i, v in enumerate(value))


def _axis(where: str, key: str, value: Any) -> tuple[float, float, float]:
    if isinstance(value, str):
        if value not in _AXES:
            raise _fail(where, key, value, "must be 'x', 'y', 'z' or a list of 3 numbers")
        return _AXES[value]
    v = _vec3(where, key, value)
    n = math.sqrt(sum(c * c for c in v))
    if n < 1e-9:
        raise _fail(where, key, value, "must be a non-zero vector")
    return tuple(c / n for c in v)


def _check_table(where: str, table: Any, fields: dict[str, Field]) -> dict:
    if not isinstance(table, dict):
        raise SpecError(f"{where}: must be a table, got {table!r}")
    unknown = sorted(set(table) - set(fields) - {"kind", "start_s"})
    if unknown:
        raise SpecError(f"{where}: unknown field '{unknown[0]}'; allowed fields: {', '.join(sorted(fields))}")
    out = {}
    for key, f in fields.items():
        if key not in table:
            if f.required:
                raise SpecError(f"{where}: missing required field '{key}'")
            out[key] = _AXES[f.default] if f.kind == "axis" else f.default
            continue
        value = table[key]
        if f.kind in ("float", "int"):
            value = _number(where, key, value, f.kind)
        elif f.kind == "vec3":
            value = _vec3(where, key, value)
        elif f.kind == "axis":
            value = _axis(where, key, value)
        if f.kind in ("float", "int"):
            rule = f.check(value)
            if rule is not None:
                raise _fail(where, key, value, rule)
        out[key] = value
    return out


def _tones(where: str, raw: Any, linear: bool) -> tuple[Tone, ...]:
    if not isinstance(raw, list) or not raw:
        raise _fail(where, "tones", raw, "must be a non-empty list of tables")
    amp_keys = (
        ("accel_amplitude_m_per_s2",)
        if linear
        else ("amplitude_deg", "rate_amplitude_deg_per_s", "accel_amplitude_rad_per_s2")
    )
    out = []
    for i, t in enumerate(raw):
        tw = f"{where} tone {i + 1}"
        fields = {k: v for k, v in TONE_FIELDS.items() if k in amp_keys or k in ("frequency_hz", "phase_deg")}
        vals = _check_table(tw, t, fields)
        given = [k for k in amp_keys if vals[k] is not None]
        if len(given) != 1:
            raise SpecError(f"{tw}: give exactly one amplitude field of {', '.join(amp_keys)}; got {given or 'none'}")
        w = 2.0 * math.pi * vals["frequency_hz"]
        k = given[0]
        amp = {
            "amplitude_deg": lambda a: math.radians(a),
            "rate_amplitude_deg_per_s": lambda a: math.radians(a) / w,
            "accel_amplitude_rad_per_s2": lambda a: a / w**2,
            "accel_amplitude_m_per_s2": lambda a: a,
        }[k](vals[k])
        out.append(Tone(vals["frequency_hz"], amp, math.radians(vals["phase_deg"])))
    return tuple(out)


def _segment(where: str, index: int, raw: Any, start_s: float) -> Segment:
    if not isinstance(raw, dict):
        raise SpecError(f"{where}: must be a table, got {raw!r}")
    kind = raw.get("kind")
    if kind not in SEGMENT_FIELDS:
        raise SpecError(
            f"{where}: field 'kind' = {kind!r} is invalid: allowed kinds: {', '.join(sorted(SEGMENT_FIELDS))}"
        )
    where = f"{where} ({kind})"
    vals = _check_table(where, raw, SEGMENT_FIELDS[kind])
    tones: tuple[Tone, ...] = ()
    if "tones" in vals:
        tones = _tones(where, vals["tones"], linear=(kind == "linear_vibration"))
    dur = vals["duration_s"]
    ramp = vals.get("ramp_s", vals.get("jerk_time_s"))
    if ramp is not None:
        if 2.0 * ramp > dur:
            key = "ramp_s" if "ramp_s" in vals else "jerk_time_s"
            raise _fail(where, key, ramp, f"must be <= duration_s / 2 = {dur / 2}")
    if kind == "random_angular_vibration" and vals["f_max_hz"] <= vals["f_min_hz"]:
        raise _fail(where, "f_max_hz", vals["f_max_hz"], f"must be > f_min_hz = {vals['f_min_hz']}")
    return Segment(kind, index, where, vals, start_s, tones)


def parse_spec(data: dict, source: str = "<spec>") -> MotionSpec:
    """Validate a spec given as a dict (the result of reading TOML)."""
    if not isinstance(data, dict):
        raise SpecError(f"{source}: a spec must be a table")
    unknown = sorted(set(data) - HEADER_FIELDS)
    if unknown:
        raise SpecError(
            f"{source}: unknown top-level field '{unknown[0]}'; allowed: {', '.join(sorted(HEADER_FIELDS))}"
        )
    earth = data.get("earth", "wgs84")
    if earth not in ("wgs84", "flat"):
        raise _fail(source, "earth", earth, "allowed values are 'wgs84' and 'flat'")
    g = _number(source, "gravity_m_per_s2", data.get("gravity_m_per_s2", 9.81), "float")
    if not 0.0 <= g <= 100.0:
        raise _fail(source, "gravity_m_per_s2", g, "must be in [0, 100]")
    lever = _vec3(source, "lever_arm_m", data.get("lever_arm_m", [0.0, 0.0, 0.0]))
    initial = _check_table(f"{source} [initial]", data.get("initial", {}), INITIAL_FIELDS)
    raw_init = data.get("initial", {})
    if earth == "wgs84" and ({"north_m", "east_m"} & set(raw_init)):
        raise SpecError(f"{source} [initial]: north_m/east_m apply to earth = 'flat'; on wgs84 use lat_deg/lon_deg")
    if earth == "flat" and ({"lat_deg", "lon_deg"} & set(raw_init)):
        raise SpecError(
            f"{source} [initial]: lat_deg/lon_deg apply to earth = 'wgs84'; on a flat Earth use north_m/east_m"
        )

    raw_segments = data.get("segment", [])
    if not isinstance(raw_segments, list) or not raw_segments:
        raise SpecError(f"{source}: needs at least one [[segment]]")
    segments = []
    t = 0.0
    for i, raw in enumerate(raw_segments):
        if isinstance(raw, dict) and "start_s" in raw:
            raise SpecError(f"{source} segment {i + 1}: 'start_s' is only allowed in [[overlay]] entries")
        seg = _segment(f"{source} segment {i + 1}", i, raw, t)
        segments.append(seg)
        t = seg.end_s
    overlays = []
    for i, raw in enumerate(data.get("overlay", [])):
        where = f"{source} overlay {i + 1}"
        if not isinstance(raw, dict) or raw.get("kind") not in VIBRATION_KINDS:
            kind = raw.get("kind") if isinstance(raw, dict) else raw
            raise SpecError(
                f"{where}: field 'kind' = {kind!r} is invalid: overlays must be one of {', '.join(sorted(VIBRATION_KINDS))}"
            )
        start = _number(where, "start_s", raw.get("start_s", 0.0), "float")
        if start < 0.0:
            raise _fail(where, "start_s", start, "must be >= 0")
        seg = _segment(where, i, raw, float(start))
        if seg.end_s > t + 1e-9:
            raise _fail(
                seg.where,
                "duration_s",
                seg.duration_s,
                f"overlay must end by the last segment's end, {t} s (start_s + duration_s <= {t})",
            )
        overlays.append(seg)
    _check_speed(source, initial, segments)
    return MotionSpec(
        name=str(data.get("name", Path(source).stem)),
        description=str(data.get("description", "")),
        earth=earth,
        gravity_m_per_s2=float(g),
        lever_arm_m=lever,
        initial=initial,
        segments=tuple(segments),
        overlays=tuple(overlays),
    )


def _check_speed(source: str, initial: dict, segments: list[Segment]) -> None:
    """Speeds never go negative; turns and climbs need forward speed."""
    v = initial["speed_m_per_s"]
    for seg in segments:
        if seg.kind == "accelerate":
            v += seg.values["delta_speed_m_per_s"]
        elif seg.kind == "decelerate":
            v -= seg.values["delta_speed_m_per_s"]
            if v < -1e-12:
                raise _fail(
                    seg.where,
                    "delta_speed_m_per_s",
                    seg.values["delta_speed_m_per_s"],
                    f"must be <= the speed at the segment start, {v + seg.values['delta_speed_m_per_s']} m/s",
                )
        elif seg.kind in ("turn", "climb", "descend") and v <= 0.0:
            raise SpecError(
                f"{seg.where}: needs a forward speed > 0 at its start (speed is {v} m/s); "
                "use a 'rate' segment to rotate a stationary body"
            )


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
