"""Property-based input validation: mutations of valid motion specs, sensor presets and scenarios
(keys deleted or added, values of the wrong type, out of range, NaN, infinite, strings, nested
garbage) are either accepted or refused with the project's own error naming the file, never
another exception; through the command line a mutated file exits 0 or 2, never 1.

Reproducible: ``derandomize=True`` (examples from a fixed seed), no example database, no
deadline; the example counts are set per test (2400 together, about 15 s here)."""

from __future__ import annotations

import copy
import json
import math
import string
import tomllib
from typing import Any

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import trajectories as T
from ins_sim.app.cli import EXIT_BAD_INPUT, EXIT_OK, main
from ins_sim.app.scenario import ScenarioError, scenario_from_dict
from ins_sim.core.schema import SchemaError
from ins_sim.sensors.config import load_sensor_config, preset_path

from tiny_scenario import tiny_scenario

SETTINGS = {
    "derandomize": True,
    "database": None,
    "deadline": None,
    "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture],
}

SPECS = {n: tomllib.loads(T.catalogue_path(n).read_text()) for n in ("static", "coning", "sculling-lever-arm")}
PRESET = tomllib.loads(preset_path("navigation-grade").read_text())
SCENARIO = tomllib.loads(tiny_scenario("fuzz", 1, aiding=("gnss_position", "gnss_velocity")))

WORD = st.text(alphabet=string.ascii_letters + "_", min_size=1, max_size=8)
NUMBER = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**15), 10**15),
    st.sampled_from([0, -1, 1e-300, 1e300, -0.0, math.nan, math.inf, -math.inf]),
)
SCALAR = st.one_of(st.none(), st.booleans(), NUMBER, st.text(alphabet=string.ascii_letters + " .-_", max_size=10))
GARBAGE = st.recursive(
    SCALAR, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(WORD, inner, max_size=3), max_leaves=6
)


def _paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    out = []
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for k, v in items:
        out.append(prefix + (k,))
        out += _paths(v, prefix + (k,))
    return out


def _at(obj: Any, path: tuple) -> Any:
    for k in path:
        obj = obj[k]
    return obj


@st.composite
def mutated(draw, base: dict) -> dict:
    """``base`` with 1-3 mutations at paths drawn from it."""
    d = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(d)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent, key = _at(d, path[:-1]), path[-1]
        op = draw(st.sampled_from(["delete", "replace", "add", "scale", "stringify"]))
        if op == "delete":
            del parent[key]
        elif op == "replace":
            parent[key] = draw(GARBAGE)
        elif op == "add":
            if isinstance(parent, dict):
                parent[draw(WORD)] = draw(GARBAGE)
            else:
                parent.append(draw(GARBAGE))
        elif op == "scale" and isinstance(parent[key], int | float) and not isinstance(parent[key], bool):
            parent[key] = parent[key] * draw(st.sampled_from([-1, 0, 1e6, -1e9, 1e-12, math.nan, math.inf]))
        elif op == "stringify":
            parent[key] = str(parent[key])
    return d


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)  # inf, -inf and exponents are TOML too
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v if x is not None) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items() if x is not None) + "}"


def to_toml(d: dict) -> str:
    """TOML of a dict (every table inline; a ``None``, which TOML cannot hold, is left out)."""
    return "".join(f"{json.dumps(k)} = {_toml_value(v)}\n" for k, v in d.items() if v is not None)


def _accepted_or_ours(fn, where: str) -> None:
    try:
        fn()
        event("accepted")
    except SchemaError as exc:  # SpecError, ScenarioError and the sensor configuration's are SchemaErrors
        event("refused")
        assert where in str(exc) or not where, f"the message does not name {where!r}: {exc}"


@settings(max_examples=1000, **SETTINGS)
@given(st.sampled_from(sorted(SPECS)).flatmap(lambda n: mutated(SPECS[n])))
def test_mutated_motion_specs_are_accepted_or_refused_with_a_spec_error(spec):
    _accepted_or_ours(lambda: T.parse_spec(spec, "fuzz.toml"), "fuzz.toml")


@settings(max_examples=400, **SETTINGS)
@given(mutated(PRESET))
def test_mutated_sensor_presets_are_accepted_or_refused_with_a_schema_error(tmp_path, preset):
    p = tmp_path / "preset.toml"
    p.write_text(to_toml(preset))
    _accepted_or_ours(lambda: load_sensor_config(p), "")


@settings(max_examples=600, **SETTINGS)
@given(mutated(SCENARIO))
def test_mutated_scenarios_are_accepted_or_refused_with_a_scenario_error(scenario):
    try:
        scenario_from_dict(scenario, "fuzz-scenario.toml")
        event("accepted")
    except ScenarioError as exc:
        event("refused")
        assert "fuzz-scenario.toml" in str(exc), str(exc)


@settings(max_examples=400, **SETTINGS)
@given(
    st.one_of(
        st.tuples(st.just("scenario"), mutated(SCENARIO)),
        st.tuples(st.just("preset"), mutated(PRESET)),
        st.tuples(st.just("spec"), mutated(SPECS["coning"])),
    )
)
def test_mutated_files_exit_0_or_2_through_the_command_line(tmp_path, capsys, case):
    kind, d = case
    f = tmp_path / f"{kind}.toml"
    f.write_text(to_toml(d))
    if kind == "spec":
        argv = ["trajectories", "show", str(f), "--json"]
    elif kind == "preset":
        sc = tmp_path / "uses-preset.toml"
        sc.write_text(to_toml({**SCENARIO, "sensors": {**SCENARIO["sensors"], "preset": str(f)}}))
        argv = ["scenarios", "show", str(sc)]
    else:
        argv = ["scenarios", "show", str(f)]
    code = main(argv)
    event(f"{kind}: exit {code}")
    err = capsys.readouterr().err
    assert code in (EXIT_OK, EXIT_BAD_INPUT), err
    assert "Traceback" not in err


def test_the_toml_writer_round_trips_what_it_can_hold():
    d = {"a": 1, "b": [1.5, math.inf, "x"], "c": {"d": {"e": -0.0}}, "f": [{"g": True}]}
    assert tomllib.loads(to_toml(d)) == d
    assert math.isnan(tomllib.loads(to_toml({"n": math.nan}))["n"])


@pytest.mark.parametrize("base", [SCENARIO, PRESET, *SPECS.values()], ids=["scenario", "preset", *SPECS])
def test_the_unmutated_bases_are_valid(tmp_path, base):
    if base is SCENARIO:
        scenario_from_dict(base, "base.toml")
    elif base is PRESET:
        (tmp_path / "p.toml").write_text(to_toml(base))
        load_sensor_config(tmp_path / "p.toml")
    else:
        T.parse_spec(base, "base.toml")
