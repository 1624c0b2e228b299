"""Motion specs: every catalogue entry loads; bad specs give errors naming segment, field and rule."""

import math
import tomllib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from trajectories import SpecError, catalogue_path, listing, names, parse_spec
from trajectories.spec import SEGMENT_FIELDS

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
    (("segment", 0, "kind"), "hover", r"segment 1: field 'kind' = 'hover' is invalid: allowed kinds"),
    (
        ("segment", 0, "duration_s"),
        -1.0,
        r"segment 1 \(hold\): field 'duration_s' = -1.0 is invalid: must be in \(0.0, 1000000.0\]",
    ),
    (
        ("segment", 1, "duration_s"),
        math.nan,
        r"segment 2 \(turn\): field 'duration_s' = nan is invalid: must be finite",
    ),
    (("segment", 1, "heading_change_deg"), _DELETE, r"segment 2 \(turn\): missing required field 'heading_change_deg'"),
    (("segment", 1, "heading_chnage_deg"), 3.0, r"segment 2 \(turn\): unknown field 'heading_chnage_deg'"),
    (("segment", 2, "axis"), "w", r"segment 3 \(angular_vibration\): field 'axis' = 'w' is invalid"),
    (("segment", 2, "axis"), [0, 0, 0], r"field 'axis' = \[0, 0, 0\] is invalid: must be a non-zero vector"),
    (("segment", 2, "tones"), [], r"field 'tones' = \[\] is invalid: must be a non-empty list"),
    (("segment", 2, "tones"), [{"frequency_hz": 10.0}], r"tone 1: give exactly one amplitude field"),
    (("segment", 2, "ramp_s"), 3.0, r"field 'ramp_s' = 3.0 is invalid: must be <= duration_s / 2 = 2.0"),
    (("segment", 1, "duration_s"), "10", r"field 'duration_s' = '10' is invalid: must be a number"),
    (("initial", "lat_deg"), 95.0, r"\[initial\]: field 'lat_deg' = 95.0 is invalid: must be in \[-89.0, 89.0\]"),
    (("initial", "speed_m_per_s"), 0.0, r"segment 2 \(turn\): needs a forward speed > 0"),
    (("earth",), "moon", r"field 'earth' = 'moon' is invalid"),
    (("segment",), [], r"needs at least one \[\[segment\]\]"),
]


@pytest.mark.parametrize("path,value,message", BAD)
def test_bad_specs_are_named_clearly(path, value, message):
    with pytest.raises(SpecError, match=message):
        parse_spec(_with(path, value), "spec.toml")


def test_good_spec_parses():
    spec = parse_spec(GOOD, "spec.toml")
    assert spec.duration_s == 19.0 and spec.segments[2].tones[0].amplitude == pytest.approx(math.radians(0.1))


_NUMERIC = sorted(
    {
        (k, f)
        for k, fields in SEGMENT_FIELDS.items()
        for f, spec in fields.items()
        if spec.kind == "float" and spec.required
    }
)


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(_NUMERIC), st.sampled_from([math.nan, math.inf, -math.inf, -1e30, 1e30, "x", True, None]))
def test_any_required_number_rejects_garbage(kind_field, bad):
    """For every kind and each of its required numeric fields, a non-finite, absurd or
    non-numeric value is refused with a message naming the field."""
    kind, fld = kind_field
    seg = {"kind": kind}
    for f, spec in SEGMENT_FIELDS[kind].items():
        if spec.required:
            seg[f] = {
                "float": 1.0,
                "axis": "x",
                "tones": [
                    {"frequency_hz": 5.0, "accel_amplitude_rad_per_s2": 1.0}
                    if kind != "linear_vibration"
                    else {"frequency_hz": 5.0, "accel_amplitude_m_per_s2": 1.0}
                ],
            }[spec.kind]
    seg["duration_s"] = 10.0
    if kind in ("climb",):
        seg["flight_path_deg"] = 1.0
    if kind == "descend":
        seg["flight_path_deg"] = -1.0
    if kind == "random_angular_vibration":
        seg["f_max_hz"] = 2.0
    data = {"initial": {"speed_m_per_s": 50.0}, "segment": [seg]}
    parse_spec(data, "ok.toml")  # the baseline is valid
    seg[fld] = bad
    if bad is None:
        del seg[fld]
    try:
        parse_spec(data, "bad.toml")
    except SpecError as exc:
        assert f"'{fld}'" in str(exc) and "bad.toml segment 1" in str(exc)
    else:
        # only finite in-range numbers may pass; none of the garbage values is one of them
        pytest.fail(f"{kind}.{fld} = {bad!r} was accepted")
