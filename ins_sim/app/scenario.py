"""Benchmark scenarios: TOML -> frozen, validated :class:`Scenario`.

A scenario is a trajectory of the catalogue, a sensor configuration (preset + dotted
overrides, model or physics mode, navigation rate), an aiding plan (a calibration window
with aiding sources, then a free-inertial window), the estimators to run and a seed.
Layout (every key carries its unit)::

    name = "lab-calibration"
    description = "..."
    trajectory = "lab-calibration"      # catalogue name
    seed = 1
    coning = "two-sample"               # strapdown coning correction
    estimators = ["ekf", "smoother"]    # stages, see runner.ESTIMATORS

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

Every mistake (unknown key, wrong type, NaN, out of range, windows outside the trajectory)
raises :class:`ScenarioError` naming the file, the field, the value and what is allowed.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

# --- estimator side: the aiding kinds and the [ekf] / [smoother] options are the estimators'
from compensation.config import EkfConfig, SmootherConfig
from compensation.measurements import MODELS
from compensation.priors import EstimatorPriors, OptionError

# ---

AMPLIFIED_SUFFIX = "-amplified"
ESTIMATOR_NAMES = ("ekf", "smoother")
CONING = ("none", "two-sample", "three-sample")
MODES = ("model", "physics")


class ScenarioError(ValueError):
    """A scenario file or name is invalid (the CLI exits with code 2)."""


def _fail(src: str, fld: str, value: Any, allowed: str) -> None:
    raise ScenarioError(f"{src}: {fld} = {value!r} is not allowed: {allowed}")


def _number(src: str, fld: str, v: Any, lo: float, hi: float, lo_open: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        _fail(src, fld, v, f"expected a number in {'(' if lo_open else '['}{lo:g}, {hi:g}]")
    x = float(v)
    if not (math.isfinite(x) and (x > lo if lo_open else x >= lo) and x <= hi):
        _fail(src, fld, v, f"allowed range is {'(' if lo_open else '['}{lo:g}, {hi:g}]")
    return x


def _keys(src: str, where: str, table: Any, allowed: set[str], required: set[str] = frozenset()) -> Mapping:
    if not isinstance(table, Mapping):
        _fail(src, where or "top level", table, "expected a table")
    for k in table:
        if k not in allowed:
            _fail(
                src, f"{where + '.' if where else ''}{k}", table[k], f"unknown key; allowed keys are {sorted(allowed)}"
            )
    for k in required:
        if k not in table:
            raise ScenarioError(f"{src}: missing required field {where + '.' if where else ''}{k}")
    return table


@dataclass(frozen=True)
class AidingSpec:
    """One aiding source of the calibration window (SI: sigma in m, m/s or rad)."""

    kind: str
    rate_hz: float
    sigma: float
    lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    offset_s: float = 0.0


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (module docstring). Times in s, rates in Hz."""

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
    aiding: tuple[AidingSpec, ...]
    free_inertial_duration_s: float
    ekf_options: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    smoother_options: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    amplification: float = 1.0
    amplified_factor: float = 100.0
    quick: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    allan_record_s: float | None = None
    source: str = "<dict>"

    @property
    def calibration_end_s(self) -> float:
        return self.calibration_start_s + self.calibration_duration_s

    @property
    def end_s(self) -> float:
        return self.calibration_end_s + self.free_inertial_duration_s

    @property
    def amplified(self) -> bool:
        return self.amplification != 1.0

    def sensor_config(self):
        """The validated :class:`~ins_sim.sensors.config.TriadConfig` of this scenario."""
        from ins_sim.sensors.config import load_sensor_config

        ov = {**dict(self.sensor_overrides), "triad.mode": self.sensor_mode, "triad.nav_rate_hz": self.nav_rate_hz}
        try:
            return load_sensor_config(self.sensor_preset, ov)
        except ValueError as exc:
            raise ScenarioError(f"{self.source}: [sensors]: {exc}") from None

    def with_unit_draw(self, rng) -> Scenario:
        """This scenario with another unit of its sensor preset's population
        (:func:`ins_sim.sensors.config.unit_draw`); the estimators should still be tuned from
        the nominal scenario, whose specification they know."""
        from ins_sim.sensors.config import unit_draw

        return replace(
            self,
            sensor_overrides=MappingProxyType({**dict(self.sensor_overrides), **unit_draw(self.sensor_config(), rng)}),
        )

    def with_seed(self, seed: int) -> Scenario:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ScenarioError(f"seed = {seed!r}: must be an integer >= 0")
        return replace(self, seed=seed)

    def to_dict(self) -> dict:
        """Plain dict (JSON friendly), enough to rebuild the scenario with :func:`scenario_from_dict`."""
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
                "aiding": [_aiding_dict(a) for a in self.aiding],
            },
            "free_inertial": {"duration_s": self.free_inertial_duration_s},
            "ekf": dict(self.ekf_options),
            "smoother": dict(self.smoother_options),
            "amplified": {"factor": self.amplified_factor},
            "amplification": self.amplification,
            "quick": dict(self.quick),
            **({"allan_record_s": self.allan_record_s} if self.allan_record_s is not None else {}),
        }


def _aiding_dict(a: AidingSpec) -> dict:
    model = MODELS[a.kind]
    d = {"kind": a.kind, "rate_hz": a.rate_hz, model.sigma_key: a.sigma / model.sigma_to_si, "offset_s": a.offset_s}
    if model.lever_arm:
        d["lever_arm_m"] = list(a.lever_arm_m)
    return d


def _aiding(src: str, i: int, d: Any) -> AidingSpec:
    where = f"calibration.aiding[{i}]"
    if not isinstance(d, Mapping) or d.get("kind") not in MODELS:
        _fail(src, f"{where}.kind", d.get("kind") if isinstance(d, Mapping) else d, f"must be one of {tuple(MODELS)}")
    kind = d["kind"]
    model = MODELS[kind]
    sk = model.sigma_key
    allowed = {"kind", "rate_hz", sk, "offset_s"} | ({"lever_arm_m"} if model.lever_arm else set())
    _keys(src, where, d, allowed, {"rate_hz", sk})
    rate = _number(src, f"{where}.rate_hz", d["rate_hz"], 0.0, 1e4, lo_open=True)
    sig = _number(src, f"{where}.{sk}", d[sk], 0.0, 1e6, lo_open=True) * model.sigma_to_si
    off = _number(src, f"{where}.offset_s", d.get("offset_s", 0.0), 0.0, 1e6)
    if off >= 1.0 / rate:
        _fail(src, f"{where}.offset_s", off, f"must be < 1/rate_hz = {1.0 / rate:g} s")
    lev = d.get("lever_arm_m", [0.0, 0.0, 0.0])
    if not isinstance(lev, (list, tuple)) or len(lev) != 3:
        _fail(src, f"{where}.lever_arm_m", lev, "expected a list of 3 numbers (m, body axes)")
    lev = tuple(_number(src, f"{where}.lever_arm_m[{k}]", v, -100.0, 100.0) for k, v in enumerate(lev))
    return AidingSpec(kind, rate, sig, lev, off)


_TOP = {
    "name",
    "description",
    "trajectory",
    "seed",
    "coning",
    "estimators",
    "sensors",
    "calibration",
    "free_inertial",
    "ekf",
    "smoother",
    "amplified",
    "quick",
    "amplification",
    "allan_record_s",
}
_QUICK = {"calibration_duration_s", "free_inertial_duration_s", "nav_rate_hz", "aiding_rate_hz"}


def scenario_from_dict(d: Mapping[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a parsed scenario table (module docstring) into a :class:`Scenario`."""
    import trajectories as T

    src = source
    _keys(src, "", d, _TOP, {"name", "trajectory", "sensors", "calibration", "free_inertial"})
    name = d["name"]
    if not isinstance(name, str) or not name or name.endswith(AMPLIFIED_SUFFIX):
        _fail(src, "name", name, f"a non-empty string not ending in {AMPLIFIED_SUFFIX!r} (reserved for variants)")
    desc = d.get("description", "")
    if not isinstance(desc, str):
        _fail(src, "description", desc, "expected a string")
    traj = d["trajectory"]
    if not isinstance(traj, str) or traj not in T.names():
        _fail(src, "trajectory", traj, f"a catalogue trajectory: {', '.join(T.names())}")
    seed = d.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        _fail(src, "seed", seed, "an integer >= 0")
    coning = d.get("coning", "two-sample")
    if coning not in CONING:
        _fail(src, "coning", coning, f"one of {CONING}")
    est = d.get("estimators", ["ekf"])
    if not isinstance(est, list) or any(e not in ESTIMATOR_NAMES for e in est) or len(set(est)) != len(est):
        _fail(src, "estimators", est, f"a list of distinct names from {ESTIMATOR_NAMES}")
    sens = _keys(src, "sensors", d["sensors"], {"preset", "mode", "nav_rate_hz", "overrides"}, {"preset"})
    preset = sens["preset"]
    if not isinstance(preset, str):
        _fail(src, "sensors.preset", preset, "a preset name or a path to a sensor TOML")
    if preset.endswith(".toml") and not Path(preset).is_absolute():
        preset = str((Path(source).parent / preset).resolve()) if source != "<dict>" else preset
    mode = sens.get("mode", "model")
    if mode not in MODES:
        _fail(src, "sensors.mode", mode, f"one of {MODES}")
    rate = _number(src, "sensors.nav_rate_hz", sens.get("nav_rate_hz", 200.0), 1.0, 1e4)
    ov = sens.get("overrides", {})
    if not isinstance(ov, Mapping):
        _fail(src, "sensors.overrides", ov, "a table of dotted sensor-config keys")
    cal = _keys(src, "calibration", d["calibration"], {"start_s", "duration_s", "aiding"}, {"duration_s"})
    c0 = _number(src, "calibration.start_s", cal.get("start_s", 0.0), 0.0, 1e7)
    cd = _number(src, "calibration.duration_s", cal["duration_s"], 0.0, 1e7, lo_open=True)
    aid = cal.get("aiding", [])
    if not isinstance(aid, list):
        _fail(src, "calibration.aiding", aid, "an array of tables [[calibration.aiding]]")
    aiding = tuple(_aiding(src, i, a) for i, a in enumerate(aid))
    fi = _keys(src, "free_inertial", d["free_inertial"], {"duration_s"}, {"duration_s"})
    fd = _number(src, "free_inertial.duration_s", fi["duration_s"], 0.0, 1e7, lo_open=True)
    # --- estimator options: validated now by the estimators' config classes
    for key, config in (("ekf", EkfConfig), ("smoother", SmootherConfig)):
        if not isinstance(d.get(key, {}), Mapping):
            _fail(src, key, d.get(key), "a table of options")
        try:
            config.with_options(EstimatorPriors(), d.get(key, {}), coning=coning)
        except OptionError as exc:
            _fail(src, f"{key}.{exc.field}", exc.value, exc.allowed)
    ekf = dict(d.get("ekf", {}))
    # ---
    amp = _keys(src, "amplified", d.get("amplified", {}), {"factor"})
    factor = _number(src, "amplified.factor", amp.get("factor", 100.0), 1.0, 1e4)
    amplification = _number(src, "amplification", d.get("amplification", 1.0), 1.0, 1e4)
    allan = d.get("allan_record_s")
    if allan is not None:
        allan = _number(src, "allan_record_s", allan, 0.0, 1e7, lo_open=True)
    quick = dict(_keys(src, "quick", d.get("quick", {}), _QUICK))
    for k, v in quick.items():
        quick[k] = _number(src, f"quick.{k}", v, 0.0, 1e7, lo_open=True)
    sc = Scenario(
        name=name,
        description=desc,
        trajectory=traj,
        seed=seed,
        coning=coning,
        estimators=tuple(est),
        sensor_preset=preset,
        sensor_mode=mode,
        nav_rate_hz=rate,
        sensor_overrides=MappingProxyType(dict(ov)),
        calibration_start_s=c0,
        calibration_duration_s=cd,
        aiding=aiding,
        free_inertial_duration_s=fd,
        ekf_options=MappingProxyType(ekf),
        smoother_options=MappingProxyType(dict(d.get("smoother", {}))),
        amplification=amplification,
        amplified_factor=factor,
        quick=MappingProxyType(quick),
        allan_record_s=allan,
        source=src,
    )
    _check_windows(sc, T.load_spec(T.catalogue_path(traj)).duration_s)
    sc.sensor_config()  # validates the sensor part (preset, overrides, rate) now, with the file named
    return sc


def _check_windows(sc: Scenario, duration_s: float) -> None:
    if sc.allan_record_s is not None and sc.allan_record_s > duration_s + 1e-9:
        _fail(sc.source, "allan_record_s", sc.allan_record_s, f"must not exceed the trajectory's {duration_s:g} s")
    if sc.end_s > duration_s + 1e-9:
        raise ScenarioError(
            f"{sc.source}: calibration [{sc.calibration_start_s:g}, {sc.calibration_end_s:g}] s + free_inertial "
            f"{sc.free_inertial_duration_s:g} s ends at {sc.end_s:g} s, after the end of trajectory "
            f"{sc.trajectory!r} ({duration_s:g} s)"
        )
    for a in sc.aiding:
        if a.rate_hz * sc.calibration_duration_s < 1.0:
            raise ScenarioError(
                f"{sc.source}: aiding {a.kind} at {a.rate_hz:g} Hz gives no measurement in the "
                f"{sc.calibration_duration_s:g} s calibration window"
            )
    if sc.amplification != 1.0 and sc.sensor_mode != "model":
        raise ScenarioError(
            f"{sc.source}: the amplified variant needs sensors.mode = 'model' (it scales the "
            f"analytic dynamic error); got {sc.sensor_mode!r}"
        )


def apply_quick(sc: Scenario) -> Scenario:
    """The shortened scenario of ``[quick]`` (windows, nav rate, aiding rates capped)."""
    q = sc.quick
    cap = q.get("aiding_rate_hz", math.inf)
    aid = tuple(
        replace(a, rate_hz=min(a.rate_hz, cap), offset_s=a.offset_s if a.rate_hz <= cap else 0.0) for a in sc.aiding
    )
    out = replace(
        sc,
        calibration_duration_s=q.get("calibration_duration_s", sc.calibration_duration_s),
        free_inertial_duration_s=q.get("free_inertial_duration_s", sc.free_inertial_duration_s),
        nav_rate_hz=q.get("nav_rate_hz", sc.nav_rate_hz),
        aiding=aid,
        allan_record_s=None,
    )
    out.sensor_config()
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
        sc = replace(sc, name=sc.name + AMPLIFIED_SUFFIX, amplification=sc.amplified_factor)
        _check_windows(sc, float("inf"))
    return apply_quick(sc) if quick else sc
