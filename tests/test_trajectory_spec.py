"""Motion specs: every catalogue entry loads; bad specs give errors naming segment, field and rule."""

import math
import tomllib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from trajectories import SpecError, catalogue_path, listing, names, parse_spec
from trajectories.spec import SEGMENT_KINDS, VIBRATION_KINDS

EXPECTED = {
    "static",
    "accel-ramps",
    "vibration-sweep",
    "coning",
    "inphase-vibration",
    "quadrature-vibration",
    "sculling-lever-arm",
    "lab-calibration",
    "field-isolator",
    "missile",
}

GOOD = {
    "earth": "wgs84",
    "initial": {"lat_deg": 30.0, "speed_m_per_s": 10.0},
    "segment": [
        {"kind": "hold", "duration_s": 5.0},
        {"kind": "turn", "duration_s": 10.0, "heading_change_deg": 45.0},
        {
            "kind": "angular_vibration",
            "duration_s": 4.0,
            "axis": "y",
            "tones": [{"frequency_hz": 10.0, "amplitude_deg": 0.1}],
        },
    ],
}


def test_catalogue_has_every_scenario_motion_with_a_description():
    assert EXPECTED <= set(names())
    for name, desc, dur in listing():
        assert desc and "\n" not in desc and dur > 0.0
        spec = parse_spec(tomllib.loads(catalogue_path(name).read_text()), name)
        assert spec.name == name


def _with(path, value):
    import copy

    data = copy.deepcopy(GOOD)
    node = data
    for key in path[:-1]:
        node = node[key]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


_DELETE = object()

BAD = [
    (("segment", 0, "kind"), "hover", r"segment 1: field 'kind' = 'hover' is invalid: must be one of 'hold', "),
    (("segment", 0, "kind"), _DELETE, r"^spec.toml segment 1: missing required field 'kind'$"),
    (("segment", 0), 5, r"^spec.toml segment 1: expected a table, got 5$"),
    (
        ("segment", 0, "duration_s"),
        -1.0,
        r"segment 1 \(hold\): field 'duration_s' = -1.0 is invalid: allowed range is \(0, 1e\+06\]",
    ),
    (
        ("segment", 1, "duration_s"),
        math.nan,
        r"segment 2 \(turn\): field 'duration_s' = nan is invalid: must be finite",
    ),
    (("segment", 1, "heading_change_deg"), _DELETE, r"segment 2 \(turn\): missing required field 'heading_change_deg'"),
    (
        ("segment", 1, "heading_chnage_deg"),
        3.0,
        r"segment 2 \(turn\): field 'heading_chnage_deg' = 3.0 is invalid: unknown key; allowed keys are \[",
    ),
    (
        ("segment", 1, "start_s"),
        3.0,
        r"segment 2 \(turn\): field 'start_s' = 3.0 is invalid: only allowed in \[\[overlay\]\] entries",
    ),
    (("segment", 2, "axis"), "w", r"segment 3 \(angular_vibration\): field 'axis' = 'w' is invalid"),
    (("segment", 2, "axis"), [0, 0, 0], r"field 'axis' = \[0, 0, 0\] is invalid: must be a non-zero vector"),
    (
        ("segment", 2, "axis"),
        [0, "a", 0],
        r"\(angular_vibration\): field 'axis\[1\]' = 'a' is invalid: expected a number",
    ),
    (("segment", 2, "tones"), [], r"field 'tones' = \[\] is invalid: must be a non-empty list"),
    (("segment", 2, "tones"), [{"frequency_hz": 10.0}], r"tone 1: give exactly one amplitude field"),
    (
        ("segment", 2, "tones"),
        [{"frequency_hz": 10.0, "amplitude_deg": 0.1}, {"frequency_hz": 0.0, "amplitude_deg": 0.1}],
        r"\(angular_vibration\) tone 2: field 'frequency_hz' = 0.0 is invalid: allowed range is \(0, 5000\]",
    ),
    (("segment", 2, "ramp_s"), 3.0, r"field 'ramp_s' = 3.0 is invalid: must be <= duration_s / 2 = 2.0"),
    (("segment", 1, "duration_s"), "10", r"field 'duration_s' = '10' is invalid: expected a number"),
    (("initial", "lat_deg"), 95.0, r"\[initial\]: field 'lat_deg' = 95.0 is invalid: allowed range is \[-89, 89\]"),
    (("initial", "north_m"), 10.0, r"\[initial\]: field 'north_m' = 10.0 is invalid: applies to earth = 'flat'"),
    (("initial", "speed_m_per_s"), 0.0, r"segment 2 \(turn\): needs a forward speed > 0"),
    (("earth",), "moon", r"^spec.toml: field 'earth' = 'moon' is invalid: must be one of \('wgs84', 'flat'\)$"),
    (("colour",), "red", r"^spec.toml: field 'colour' = 'red' is invalid: unknown key; allowed keys are \["),
    (("segment",), [], r"^spec.toml: needs at least one \[\[segment\]\]$"),
]


@pytest.mark.parametrize("path,value,message", BAD)
def test_bad_specs_are_named_clearly(path, value, message):
    with pytest.raises(SpecError, match=message):
        parse_spec(_with(path, value), "spec.toml")


def test_good_spec_parses():
    spec = parse_spec(GOOD, "spec.toml")
    assert spec.duration_s == 19.0 and spec.segments[2].tones[0].amplitude == pytest.approx(math.radians(0.1))


_NUMERIC = sorted(
    (kind, name)
    for kind, model in SEGMENT_KINDS.items()
    for name, info in model.model_fields.items()
    if info.annotation is float and info.is_required()
)
_BASELINE = {
    "axis": "x",
    "tones": [{"frequency_hz": 5.0, "accel_amplitude_rad_per_s2": 1.0}],
    "quantity": "angular",
}


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(_NUMERIC), st.sampled_from([math.nan, math.inf, -math.inf, -1e30, 1e30, "x", True, None]))
def test_any_required_number_rejects_garbage(kind_field, bad):
    """For every kind and each of its required numeric fields, a non-finite, absurd or
    non-numeric value is refused with a message naming the field."""
    kind, fld = kind_field
    seg = {"kind": kind}
    for f, info in SEGMENT_KINDS[kind].model_fields.items():
        if info.is_required() and f != "kind":
            seg[f] = _BASELINE.get(f, 1.0)
    if kind == "linear_vibration":
        seg["tones"] = [{"frequency_hz": 5.0, "accel_amplitude_m_per_s2": 1.0}]
    seg["duration_s"] = 10.0
    if kind in ("climb",):
        seg["flight_path_deg"] = 1.0
    if kind == "descend":
        seg["flight_path_deg"] = -1.0
    if kind == "random_angular_vibration":
        seg["f_max_hz"] = 2.0
    if kind == "random_vibration":
        seg["psd_rad2_per_s4_per_hz"] = [[1.0, 1.0], [2.0, 1.0]]
    data = {"initial": {"speed_m_per_s": 50.0}, "segment": [seg]}
    parse_spec(data, "ok.toml")  # the baseline is valid
    seg[fld] = bad
    if bad is None:
        del seg[fld]
    try:
        parse_spec(data, "bad.toml")
    except SpecError as exc:
        named = f"field '{fld}' = {bad!r} is invalid" if bad is not None else f"missing required field '{fld}'"
        assert named in str(exc) and str(exc).startswith(f"bad.toml segment 1 ({kind}): "), str(exc)
    else:
        # only finite in-range numbers may pass; none of the garbage values is one of them
        pytest.fail(f"{kind}.{fld} = {bad!r} was accepted")


def test_segment_kinds_are_a_discriminated_union():
    """``kind`` picks the model: an unknown kind lists the allowed ones, a field of another
    kind is an unknown key of this one, an overlay must be a vibration kind."""
    base = {"initial": {"speed_m_per_s": 10.0}}
    with pytest.raises(SpecError) as exc:
        parse_spec({**base, "segment": [{"kind": "spin", "duration_s": 1.0}]}, "k.toml")
    for kind in SEGMENT_KINDS:
        assert f"'{kind}'" in str(exc.value)
    with pytest.raises(
        SpecError, match=r"segment 1 \(hold\): field 'heading_change_deg' = 5.0 is invalid: unknown key"
    ):
        parse_spec({**base, "segment": [{"kind": "hold", "duration_s": 1.0, "heading_change_deg": 5.0}]}, "k.toml")
    with pytest.raises(SpecError) as exc:
        parse_spec({**base, "segment": [GOOD["segment"][0]], "overlay": [{"kind": "turn", "duration_s": 1.0}]}, "k")
    assert str(exc.value).startswith("k overlay 1: field 'kind' = 'turn' is invalid: must be one of ")
    assert all(f"'{kind}'" in str(exc.value) for kind in VIBRATION_KINDS) and "'hold'" not in str(exc.value)
    assert VIBRATION_KINDS < set(SEGMENT_KINDS)


def test_timeline_and_si_values():
    """Segments run one after another, overlays start at their ``start_s`` and must end by the
    last segment's end; axes are unit 3-tuples; tone amplitudes are SI."""
    spec = parse_spec(
        {
            **GOOD,
            "overlay": [
                {
                    "kind": "angular_vibration",
                    "start_s": 2.0,
                    "duration_s": 8.0,
                    "axis": [0.0, 3.0, 4.0],
                    "tones": [{"frequency_hz": 10.0, "rate_amplitude_deg_per_s": 2.0}],
                }
            ],
        },
        "spec.toml",
    )
    assert [(s.start_s, s.end_s, s.index) for s in spec.segments] == [(0.0, 5.0, 0), (5.0, 15.0, 1), (15.0, 19.0, 2)]
    assert (
        spec.segments[1].where == "spec.toml segment 2 (turn)"
        and spec.overlays[0].where == "spec.toml overlay 1 (angular_vibration)"
    )
    ov = spec.overlays[0]
    assert (ov.start_s, ov.end_s, ov.axis, spec.segments[2].axis) == (2.0, 10.0, (0.0, 0.6, 0.8), (0.0, 1.0, 0.0))
    assert ov.tones[0].amplitude == pytest.approx(math.radians(2.0) / (2 * math.pi * 10.0))
    assert spec.name == "spec" and spec.initial.lat_deg == 30.0 and spec.initial.height_m == 0.0
    late = {**GOOD, "overlay": [{**GOOD["segment"][2], "start_s": 16.0}]}
    with pytest.raises(
        SpecError, match=r"overlay 1 \(angular_vibration\): field 'duration_s' = 4.0 is invalid: overlay must end"
    ):
        parse_spec(late, "spec.toml")
