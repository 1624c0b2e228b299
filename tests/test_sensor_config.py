"""Sensor configuration: presets, overrides, table-driven validation with clear messages."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from ins_sim.sensors.config import (
    GYRO_RANGES,
    UNIT_CONSTANTS,
    GyroConfig,
    TriadConfig,
    available_presets,
    load_sensor_config,
    unit_draw,
)
from ins_sim.sensors.rlg_physics import RlgPhysicsParams


def test_presets_load_and_round_trip():
    names = available_presets()
    assert {"navigation-grade", "tactical-grade"} <= set(names)
    for name in names:
        cfg = load_sensor_config(name)
        assert cfg.name == name
        assert TriadConfig.from_dict(cfg.to_dict()) == cfg
    nav = load_sensor_config("navigation-grade")
    assert [g.natural_frequency_hz for g in nav.gyros] == [380.0, 440.0, 520.0]
    assert nav.gyros[0].scale_factor_arcsec_per_pulse == 2.42
    assert nav.gyros[0].q_factor == 150.0
    assert nav.nav_rate_hz == 200.0 and nav.counter_rate_hz == 10000.0 and nav.decimation == 50
    assert nav.gyros[1].dither_axis_misalignment_arcsec == (-10.0, 20.0)


def test_overrides_dotted_and_nested(tmp_path):
    cfg = load_sensor_config(
        "navigation-grade", overrides={"gyro.arw_deg_per_sqrt_h": 0.01, "gyro": {"y": {"q_factor": 99.0}}}
    )
    assert all(g.arw_deg_per_sqrt_h == 0.01 for g in cfg.gyros)
    assert [g.q_factor for g in cfg.gyros] == [150.0, 99.0, 150.0]
    p = tmp_path / "mine.toml"
    p.write_text('name = "mine"\n[gyro.x]\nnatural_frequency_hz = 400.0\n[gyro.z]\nnatural_frequency_hz = 500.0\n')
    mine = load_sensor_config(p)
    assert mine.name == "mine" and mine.gyros[0].natural_frequency_hz == 400.0
    assert mine.gyros[1] == GyroConfig()  # defaults elsewhere


def test_unit_draw_samples_the_population_of_the_preset():
    """Other units of a preset: each per-unit constant drawn N(0, |preset value|), the rest of
    the configuration untouched, reproducible from the generator; over 4000 units the mean and
    spread of each constant match (5 standard errors), a zero constant stays zero."""
    nav = load_sensor_config("navigation-grade")
    a = unit_draw(nav, np.random.default_rng(4))
    assert a == unit_draw(nav, np.random.default_rng(4)) and a != unit_draw(nav, np.random.default_rng(5))
    unit = load_sensor_config("navigation-grade", a)
    for nominal, drawn in zip(nav.gyros + nav.accels, unit.gyros + unit.accels, strict=True):
        assert drawn.replace(**{k: getattr(nominal, k) for k in UNIT_CONSTANTS}) == nominal
    assert unit.accels[2].scale_factor_error_ppm == a["accel.z.scale_factor_error_ppm"] != 50.0
    n = 4000
    rng = np.random.default_rng(6)
    draws = [unit_draw(nav, rng) for _ in range(n)]
    for key, nominal in (
        ("accel.z.scale_factor_error_ppm", [50.0]),
        ("gyro.x.scale_factor_error_ppm", [2.0]),
        ("gyro.x.axis_misalignment_arcsec", [3.0, -5.0, 4.0]),
        ("accel.x.axis_misalignment_arcsec", [0.0, 4.0, -3.0]),
    ):
        x = np.array([np.atleast_1d(d[key]) for d in draws])
        sigma = np.abs(nominal)
        assert np.all(np.abs(x.mean(axis=0)) <= 5.0 * sigma / np.sqrt(n)), (key, x.mean(axis=0))
        assert np.all(np.abs(x.std(axis=0) - sigma) <= 5.0 * sigma / np.sqrt(2.0 * n)), (key, x.std(axis=0))


def test_frozen_and_replace_validates():
    cfg = load_sensor_config("navigation-grade")
    with pytest.raises(ValidationError, match="frozen"):
        cfg.nav_rate_hz = 100.0
    assert cfg.replace(nav_rate_hz=100.0).decimation == 100
    with pytest.raises(ValueError, match=r"triad\.nav_rate_hz = 0\.5 is not allowed: allowed range is \[1, 10000\]"):
        cfg.replace(nav_rate_hz=0.5)


BAD: list[tuple[dict[str, Any], list[str]]] = [
    # (overrides, substrings the message must contain)
    ({"gyro.q_factor": -1.0}, ["gyro.x.q_factor", "-1.0", "[5, 10000]"]),
    ({"gyro.y.natural_frequency_hz": 20.0}, ["gyro.y.natural_frequency_hz", "20.0", "[50, 5000]"]),
    ({"gyro.z.arw_deg_per_sqrt_h": math.nan}, ["gyro.z.arw_deg_per_sqrt_h", "nan", "[0, 100]"]),
    ({"gyro.q_factor": "high"}, ["gyro.x.q_factor", "'high'", "expected a number"]),
    ({"gyro.q_factor": True}, ["gyro.x.q_factor", "True", "expected a number"]),
    ({"gyro.x.axis_misalignment_arcsec": [1.0, 2.0]}, ["gyro.x.axis_misalignment_arcsec", "list of 3"]),
    (
        {"gyro.x.dither_axis_misalignment_arcsec": [1.0, 5000.0]},
        ["gyro.x.dither_axis_misalignment_arcsec[1]", "5000.0", "[-2000, 2000]"],
    ),
    ({"gyro.dynamic_error_model": "eq45"}, ["gyro.x.dynamic_error_model", "'eq45'", "rigid"]),
    ({"gyro.y.dynamic_error_model": "flexible_printed"}, ["gyro.y.dynamic_error_model", "share one"]),
    ({"gyro.qfactor": 100.0}, ["gyro.qfactor", "unknown key", "q_factor"]),
    ({"gyro.w": {"q_factor": 1.0}}, ["gyro.w", "unknown key"]),
    ({"accel.vrw_m_per_s_per_sqrt_h": -0.1}, ["accel.x.vrw_m_per_s_per_sqrt_h", "-0.1", "[0, 10]"]),
    ({"accel.y.bias_correlation_time_s": 0.0}, ["accel.y.bias_correlation_time_s", "0.0"]),
    ({"triad.mode": "fast"}, ["triad.mode", "'fast'", "model", "physics"]),
    ({"triad.stripping": "magic"}, ["triad.stripping", "'magic'", "whole_period"]),
    ({"triad.gyro_readout": "sync"}, ["triad.gyro_readout", "'sync'", "carried", "randomised"]),
    (
        {"triad.mode": "physics", "triad.gyro_readout": "randomised"},
        ["triad.gyro_readout", "'randomised'", "model mode only"],
    ),
    ({"triad.nav_rate_hz": 300.0}, ["triad.counter_rate_hz", "integer multiple", "300"]),
    (
        {"triad.counter_rate_hz": 3000.0},
        ["triad.counter_rate_hz", "3000.0", ">= 4500", "harmonics", "520 Hz dither", "Nyquist"],
    ),
    (
        {"triad.counter_rate_hz": 6000.0, "gyro.z.natural_frequency_hz": 900.0},
        ["triad.counter_rate_hz", "6000.0", ">= 7200", "900 Hz dither"],
    ),
    ({"gyro.y.natural_frequency_hz": 385.0}, ["gyro.y.natural_frequency_hz", "385.0", "differ by >= 10"]),
    (
        {"gyro.z.natural_frequency_hz": 500.0},
        ["gyro.z.natural_frequency_hz", "500.0", "intermodulation", "2 f_y - f_x"],
    ),
    ({"triad.speed": 1.0}, ["triad.speed", "unknown key"]),
    ({"colour": "red"}, ["colour", "unknown top-level key"]),
]


@pytest.mark.parametrize("overrides, parts", BAD, ids=[next(iter(o)) for o, _ in BAD])
def test_invalid_values_are_refused_with_clear_message(overrides, parts):
    with pytest.raises(ValueError) as exc:
        load_sensor_config("navigation-grade", overrides=overrides)
    msg = str(exc.value)
    for p in parts:
        assert p in msg, (p, msg)


def test_counter_rate_rule_scales_with_dither_frequency():
    # 4600 Hz is enough for a 520 Hz dither (needs 4500), not for 600 Hz (needs 8 x 600).
    load_sensor_config("navigation-grade", overrides={"triad.counter_rate_hz": 4600.0})
    with pytest.raises(ValueError, match=r">= 4800 Hz.*600 Hz dither"):
        load_sensor_config(
            "navigation-grade", overrides={"triad.counter_rate_hz": 4600.0, "gyro.z.natural_frequency_hz": 600.0}
        )


def test_unknown_preset():
    with pytest.raises(ValueError, match="navigation-grade"):
        load_sensor_config("space-grade")


def test_direct_construction_validates():
    with pytest.raises(ValueError, match=r"gyro\.q_factor = 0"):
        GyroConfig(q_factor=0)
    with pytest.raises(ValueError, match="expected three GyroConfig"):
        TriadConfig(gyros=(GyroConfig(),))


@pytest.mark.parametrize(
    "field, value, allowed",
    [
        ("natural_frequency_hz", 20.0, "[50, 5000]"),
        ("natural_frequency_hz", 6000.0, "[50, 5000]"),
        ("bias_deg_per_h", 5000.0, "[-3600, 3600]"),
        ("q_factor", 4.0, "[5, 10000]"),
    ],
)
def test_each_range_is_defined_once(field, value, allowed):
    """The configuration and the physics gyro refuse the same out-of-range value with the same
    allowed range: both read it from the one definition on GyroConfig."""
    assert str(GYRO_RANGES[field]) == allowed
    assert RlgPhysicsParams.model_fields[field].metadata == [GYRO_RANGES[field]]
    for build in (GyroConfig, RlgPhysicsParams):
        with pytest.raises(ValueError) as exc:
            build(**{field: value})
        assert f"{field} = {value!r} is not allowed: allowed range is {allowed}" in str(exc.value)
