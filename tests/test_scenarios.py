"""Scenario files: every shipped scenario and variant loads; mistakes are refused clearly;
the runner's amplification and free-inertial pieces against independent computations."""

import json
import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest

from compensation.measurements import MODELS
from ins_sim.app import scenario as S
from ins_sim.app.simulation import amplify
from ins_sim.app.statistics import free_inertial_metrics
from ins_sim.core.imu_data import ImuData
from ins_sim.sensors.config import preset_path
from ins_sim.strapdown.free_inertial import navigate_record as navigate

SCENARIOS_MD = (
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
)


def test_every_scenario_of_the_design_ships_with_an_amplified_variant():
    names = set(S.names())
    for n in SCENARIOS_MD:
        assert n in names and n + S.AMPLIFIED_SUFFIX in names
        base, amp = S.load_scenario(n), S.load_scenario(n + S.AMPLIFIED_SUFFIX)
        assert base.amplification == 1.0 and amp.amplification == base.amplified_factor > 1.0
        assert amp.name == n + S.AMPLIFIED_SUFFIX and amp.trajectory == base.trajectory
        assert base.aiding, f"{n}: a calibration window needs aiding"
        quick = S.load_scenario(n, quick=True)
        assert quick.end_s <= base.end_s and all(
            a.rate_hz <= b.rate_hz for a, b in zip(quick.aiding, base.aiding, strict=True)
        )


def test_units_are_converted_at_the_edge():
    sc = S.load_scenario("lab-calibration")
    att = next(a for a in sc.aiding if a.kind == "attitude")
    assert att.sigma == pytest.approx(0.1 * math.pi / 648000.0)
    d = sc.to_dict()  # round trip through the plain dict (what a worker process receives)
    again = S.scenario_from_dict(d, "roundtrip")
    assert again.aiding == sc.aiding and again.end_s == sc.end_s and again.nav_rate_hz == sc.nav_rate_hz


def _base() -> dict:
    with open(S._dir() / "sculling-lever-arm.toml", "rb") as fh:
        return tomllib.load(fh)


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d.update(trajectory="nope"), "trajectory = 'nope' is not allowed: a catalogue trajectory"),
        (lambda d: d.update(colour="red"), "colour = 'red' is not allowed: unknown key"),
        (
            lambda d: d["calibration"].update(duration_s=-1.0),
            "calibration.duration_s = -1.0 is not allowed: allowed range is (0",
        ),
        (lambda d: d["calibration"].update(duration_s=float("nan")), "calibration.duration_s = nan"),
        (
            lambda d: d["calibration"]["aiding"][0].update(sigma_m=float("nan")),
            "calibration.aiding[0].sigma_m = nan is not allowed: must be finite (no NaN or inf); allowed range is (0",
        ),
        (
            lambda d: d["calibration"]["aiding"][1].update(lever_arm_m=[0.0, 0.0, float("nan")]),
            "calibration.aiding[1].lever_arm_m[2] = nan is not allowed: must be finite",
        ),
        (
            lambda d: d["calibration"]["aiding"][0].update(offset_s=0.1),
            "calibration.aiding[0].offset_s = 0.1 is not allowed: must be < 1/rate_hz = 0.1 s",
        ),
        (
            lambda d: d["calibration"]["aiding"][0].update(rate_hz=0.01),
            "calibration.aiding[0].rate_hz = 0.01 is not allowed: gives no gnss_position measurement in the 60 s",
        ),
        (lambda d: d.update(name="x-amplified"), "name = 'x-amplified' is not allowed: a non-empty string not ending"),
        (
            lambda d: (d.update(amplification=100.0), d["sensors"].update(mode="physics")),
            "the amplified variant needs sensors.mode = 'model'",
        ),
        (
            lambda d: d["free_inertial"].update(duration_s=1000.0),
            "after the end of trajectory 'sculling-lever-arm' (121 s)",
        ),
        (lambda d: d["calibration"]["aiding"][0].update(kind="radar"), "calibration.aiding[0].kind = 'radar'"),
        (
            lambda d: d["calibration"]["aiding"][0].pop("sigma_m"),
            "missing required field calibration.aiding[0].sigma_m",
        ),
        (
            lambda d: d["calibration"]["aiding"][1].update(sigma_arcsec=1.0),
            "calibration.aiding[1].sigma_arcsec = 1.0 is not allowed: unknown key",
        ),
        (lambda d: d.update(estimators=["ekf", "kalman"]), "estimators = ['ekf', 'kalman']"),
        (lambda d: d["sensors"].update(mode="quantum"), "sensors.mode = 'quantum'"),
        (
            lambda d: d["sensors"].update(overrides={"gyro.x.natural_frequency_hz": 38.0}),
            "gyro.x.natural_frequency_hz = 38.0 is not allowed: allowed range is [50, 5000]",
        ),
        (lambda d: d.update(seed=-3), "seed = -3 is not allowed"),
    ],
)
def test_bad_scenarios_are_refused_naming_field_and_value(mutate, message):
    d = _base()
    mutate(d)
    with pytest.raises(S.ScenarioError) as exc:
        S.scenario_from_dict(d, "bad.toml")
    assert message in str(exc.value) and "bad.toml" in str(exc.value)


def _with_aiding(entry: dict) -> dict:
    d = _base()
    d["calibration"]["aiding"] = [entry]
    return d


def _refusal(d: dict) -> str:
    with pytest.raises(S.ScenarioError) as exc:
        S.scenario_from_dict(d, "bad.toml")
    return str(exc.value)


def test_aiding_tables_follow_the_measurement_registry():
    """Each kind of ``compensation.measurements.MODELS`` takes its own sigma key (converted to
    SI) and a lever arm only if its model has one; an unknown kind is refused listing them all."""
    msg = _refusal(_with_aiding({"kind": "radar", "rate_hz": 1.0, "sigma_m": 1.0}))
    assert msg.startswith("bad.toml: calibration.aiding[0].kind = 'radar' is not allowed: must be one of ")
    assert "'barometer'" in msg and all(repr(kind) in msg for kind in MODELS)
    for kind, model in MODELS.items():
        entry = {"kind": kind, "rate_hz": 2.0, model.sigma_key: 3.0}
        aiding = S.scenario_from_dict(_with_aiding(entry), "ok.toml").aiding[0]
        assert aiding.sigma == pytest.approx(3.0 * model.sigma_to_si) and aiding.lever_arm_m == (0.0, 0.0, 0.0)
        other = next(m.sigma_key for m in MODELS.values() if m.sigma_key != model.sigma_key)
        msg = _refusal(_with_aiding({**entry, other: 1.0}))
        assert f"bad.toml: calibration.aiding[0].{other} = 1.0 is not allowed: unknown key" in msg
        lever = {**entry, "lever_arm_m": [0.0, 0.1, 0.0]}
        if model.lever_arm:
            assert S.scenario_from_dict(_with_aiding(lever), "ok.toml").aiding[0].lever_arm_m == (0.0, 0.1, 0.0)
        else:
            msg = _refusal(_with_aiding(lever))
            assert "calibration.aiding[0].lever_arm_m = [0.0, 0.1, 0.0] is not allowed: unknown key" in msg


@pytest.mark.parametrize("name", S.names())
def test_a_record_gives_back_its_scenario(name):
    """``scenario_from_record`` inverts ``Scenario.to_dict`` through JSON (as batch workers and
    IMU files carry it), the variant's name and amplification included, a batch's ``_source``
    key ignored; for the quick form too."""
    for sc in (S.load_scenario(name), S.load_scenario(name, quick=True)):
        record = json.loads(json.dumps({**sc.to_dict(), "_source": sc.source}))
        assert S.scenario_from_record(record, sc.source) == sc


def test_a_record_is_validated_and_keeps_its_variant_as_recorded():
    """The record's table is checked as a file is (the record's source named); its variant is
    the recorded one, also where the scenario was changed after loading (``bench
    --sensor-mode physics`` on a variant), which a scenario file could not say."""
    physics = replace(S.load_scenario("static-amplified"), sensor_mode="physics")
    record = physics.to_dict()
    assert S.scenario_from_record(record, "run.json") == replace(physics, source="run.json")
    with pytest.raises(S.ScenarioError, match=r"^run\.json: the amplified variant needs sensors\.mode = 'model'"):
        S.scenario_from_dict({**record, "name": "static"}, "run.json")
    with pytest.raises(
        S.ScenarioError, match=r"^run\.json: amplification = 0\.5 is not allowed: allowed range is \[1,"
    ):
        S.scenario_from_record({**record, "amplification": 0.5}, "run.json")
    with pytest.raises(S.ScenarioError, match=r"^run\.json: missing required field free_inertial$"):
        S.scenario_from_record({k: v for k, v in record.items() if k != "free_inertial"}, "run.json")


def test_a_preset_path_is_relative_to_the_scenario_file(tmp_path):
    """``sensors.preset = "units/mine.toml"`` is read beside the scenario file; a missing one
    is a ScenarioError naming the scenario file."""
    (tmp_path / "units").mkdir()
    (tmp_path / "units" / "mine.toml").write_text(preset_path("navigation-grade").read_text())
    text = (S._dir() / "static.toml").read_text().replace('preset = "navigation-grade"', 'preset = "units/mine.toml"')
    (tmp_path / "s.toml").write_text(text)
    sc = S.load_scenario(tmp_path / "s.toml")
    assert sc.sensor_preset == str(tmp_path / "units" / "mine.toml")
    assert sc.sensor_config() == S.load_scenario("static").sensor_config()
    (tmp_path / "units" / "mine.toml").unlink()
    with pytest.raises(S.ScenarioError, match=r"s\.toml: \[sensors\]: .*mine\.toml"):
        S.load_scenario(tmp_path / "s.toml")


def test_unknown_names_and_broken_files(tmp_path):
    with pytest.raises(S.ScenarioError, match="no scenario named 'nope'; known: accel-ramps"):
        S.load_scenario("nope")
    bad = tmp_path / "x.toml"
    bad.write_text("name = [")
    with pytest.raises(S.ScenarioError, match="not valid TOML"):
        S.load_scenario(bad)


def _imu(n=40, seed=0) -> ImuData:
    rng = np.random.default_rng(seed)
    t = np.arange(n + 1) * 0.01
    C = np.repeat(np.eye(3)[None], n + 1, axis=0)
    zero3 = np.zeros((n + 1, 3))
    return ImuData(
        t=t,
        dtheta_b=rng.normal(size=(n, 3)),
        dv_b=rng.normal(size=(n, 3)),
        pos=zero3,
        v_n=zero3,
        C_nb=C,
        dtheta_true_b=np.zeros((n, 3)),
        dv_true_b=np.zeros((n, 3)),
        dyn_error=rng.normal(size=(n, 3)),
        K_true=rng.normal(size=(3, 3)),
        metadata={"sensor_truth": {"gyro_scale_factor_error": [1e-3, -2e-3, 0.0], "K_full": [[1.0] * 3] * 3}},
    )


def test_amplification_scales_the_dynamic_error_and_leaves_the_rest():
    imu = _imu()
    amp = amplify(imu, 100.0)
    eps = np.array([1e-3, -2e-3, 0.0])
    # the amplified gyro output minus its dynamic error (through the scale factor) is unchanged
    np.testing.assert_allclose(
        amp.dtheta_b - (1 + eps) * amp.dyn_error, imu.dtheta_b - (1 + eps) * imu.dyn_error, rtol=0, atol=1e-12
    )
    np.testing.assert_array_equal(amp.K_true, imu.K_true * 100.0)
    np.testing.assert_array_equal(amp.dv_b, imu.dv_b)
    assert amp.metadata["amplification"] == 100.0 and np.all(
        np.asarray(amp.metadata["sensor_truth"]["K_full"]) == 100.0
    )


def test_free_inertial_navigation_of_a_constant_gyro_bias_tilts_linearly():
    """Flat Earth, at rest, an x-gyro bias b: closed forms |phi| = b t, |dv| = g b t^2 / 2,
    |dr| = g b t^3 / 6 (small angles; no Schuler feedback on the flat Earth)."""
    from ins_sim.core.earth import FlatEarth

    earth = FlatEarth(9.81)
    n, dt, b = 2000, 0.01, 1e-5
    t = np.arange(n + 1) * dt
    C = np.repeat(np.eye(3)[None], n + 1, axis=0)
    zero = np.zeros((n + 1, 3))
    dv_true = np.tile([0.0, 0.0, -9.81 * dt], (n, 1))  # specific force of a body at rest, NED = body
    imu = ImuData(
        t=t,
        dtheta_b=np.tile([b * dt, 0.0, 0.0], (n, 1)),
        dv_b=dv_true,
        pos=zero,
        v_n=zero,
        C_nb=C,
        dtheta_true_b=np.zeros((n, 3)),
        dv_true_b=dv_true,
        dyn_error=np.zeros((n, 3)),
        K_true=np.zeros((3, 0)),
    )
    e = navigate(imu, imu.dtheta_b, imu.dv_b, earth, "two-sample")
    T = e.t[-1]
    assert np.linalg.norm(e.phi_n[-1]) == pytest.approx(b * T, rel=1e-9)
    assert np.linalg.norm(e.dv_n[-1]) == pytest.approx(0.5 * 9.81 * b * T**2, rel=1e-4)
    assert np.linalg.norm(e.dpos_n[-1]) == pytest.approx(9.81 * b * T**3 / 6, rel=1e-3)
    m = free_inertial_metrics({"raw": e, "true_K": navigate(imu, 0 * imu.dtheta_b, imu.dv_b, earth, "two-sample")})
    assert m["errors"]["true_K"]["attitude_rad_rms"] < 1e-12 < m["errors"]["raw"]["attitude_rad_rms"]
    assert m["reduction_rms"]["true_K"]["attitude_rad"] == pytest.approx(1.0)
    assert m["errors"]["raw"]["attitude_rad_max"] == pytest.approx(m["errors"]["raw"]["attitude_rad_final"])


def test_allan_record_streams_on_with_the_same_sensor_streams(tmp_path):
    """Past the kept record only the gyro error is kept; its first part is bit-identical to
    the kept record's own error (same streams, chunks carried), amplified or not."""
    from ins_sim.app.simulation import MARGIN_INTERVALS, simulate

    p = tmp_path / "a.toml"
    p.write_text("""
name = "allan"
trajectory = "sculling-lever-arm"
allan_record_s = 12.0
[sensors]
preset = "navigation-grade"
nav_rate_hz = 200.0
[calibration]
duration_s = 1.0
[[calibration.aiding]]
kind = "zupt"
rate_hz = 1.0
sigma_m_per_s = 0.1
[free_inertial]
duration_s = 1.0
[amplified]
factor = 100.0
""")
    for name in (str(p), str(p) + S.AMPLIFIED_SUFFIX):
        sc = S.load_scenario(name)
        imu, err = simulate(sc)
        assert imu.n_intervals == 400 + MARGIN_INTERVALS and len(err) == 2400
        np.testing.assert_array_equal(err[: imu.n_intervals], (imu.dtheta_b - imu.dtheta_true_b) / imu.dt)


def test_unit_draw_changes_only_the_per_unit_constants_and_round_trips():
    """``Scenario.with_unit_draw``: another unit of the preset (scale factors and misalignments
    drawn), the scenario's other overrides kept, rebuilt identically from its dict."""
    from ins_sim.sensors.config import UNIT_CONSTANTS

    sc = S.load_scenario("sculling-lever-arm")
    unit = sc.with_unit_draw(np.random.default_rng(3))
    nominal, drawn = sc.sensor_config(), unit.sensor_config()
    assert drawn.nav_rate_hz == nominal.nav_rate_hz == 400.0
    assert drawn.accels[2].scale_factor_error_ppm != nominal.accels[2].scale_factor_error_ppm
    for a, b in zip(nominal.gyros + nominal.accels, drawn.gyros + drawn.accels, strict=True):
        assert {k: v for k, v in vars(a).items() if k not in UNIT_CONSTANTS} == {
            k: v for k, v in vars(b).items() if k not in UNIT_CONSTANTS
        }
    assert S.scenario_from_dict(unit.to_dict()).sensor_config() == drawn
    assert unit.with_seed(5).sensor_config() == drawn


@pytest.mark.parametrize("name", S.base_names())
def test_every_scored_window_has_the_look_ahead_after_it(name):
    """No scored window ends on a transient: for every shipped scenario, its amplified variant,
    its quick form and the physics-mode sensors, the trajectory lasts past the free-inertial
    window by the compensated output's look-ahead and the readout latency."""
    from compensation.compensator import LOOK_AHEAD_INTERVALS
    from trajectories import catalogue_path, load_spec

    for variant in (name, name + S.AMPLIFIED_SUFFIX):
        for quick in (False, True):
            sc = S.load_scenario(variant, quick=quick)
            modes = [sc] if sc.amplified else [sc, sc.with_sensor_mode("physics")]
            for s in modes:
                duration = load_spec(catalogue_path(s.trajectory)).duration_s
                assert s.record_margin_s() >= LOOK_AHEAD_INTERVALS / s.nav_rate_hz
                assert s.end_s + s.record_margin_s() <= duration + 1e-9, (variant, quick, s.sensor_mode)


def test_a_record_is_simulated_past_its_window_and_a_window_without_the_margin_is_refused():
    from compensation.compensator import LOOK_AHEAD_INTERVALS
    from ins_sim.app.simulation import simulate_imu

    sc = S.load_scenario("sculling-lever-arm", quick=True)
    imu = simulate_imu(replace(sc, calibration_duration_s=1.0, free_inertial_duration_s=1.0))
    assert imu.t[-1] >= 2.0 + LOOK_AHEAD_INTERVALS * imu.dt - 1e-9
    d = tomllib.loads((S._dir() / "sculling-lever-arm.toml").read_text())
    d["free_inertial"]["duration_s"] = 61.0  # ends at the trajectory's end (121 s): no look-ahead left
    with pytest.raises(S.ScenarioError, match=r"free_inertial\.duration_s = 61 is not allowed: .*look-ahead"):
        S.scenario_from_dict(d, "sculling.toml")
