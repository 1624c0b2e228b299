"""Where the dynamic error matters: free-inertial navigation error over a grid of vibration
frequency x amplitude, raw against compensated, for one unit.

Each grid point is a short record of one vibration kind (:data:`KINDS`) on a static base at
45 deg N: ``single_axis`` (angular vibration about body x), ``coning`` (body y and z in
quadrature: classical coning about x) and ``sculling`` (angular vibration about x with linear
vibration along y in phase, lever arm 0.1 m down). The amplitude is the angular acceleration
amplitude ``A`` (rad/s^2) of each vibrating axis; the angle amplitude is ``A / W^2``
(``W = 2 pi f``). The unit's model-mode sensors produce the record; it is navigated free
inertial from the true state over the steady part of the vibration with the raw increments,
with the true coefficients applied (``true_K``) and with coefficients from a calibration
(``lab_K``, when given), each through the same compensator
(:func:`compensation.compensator.compensate_dynamic_error`), so the variants differ only in K.

Closed form (docs/physics.md §4.2): a tone's rigid dynamic error is the frequency-dependent
scale factor ``s = -K1 W^2`` of the measured rate, so under coning of half-angle ``theta`` at
``W`` the computed coning rotation ``theta^2 W / 2`` about the cone axis is wrong by
``(s_y + s_z) theta^2 W / 2`` (:func:`coning_drift_closed_form`): the raw-minus-true-K
attitude drift the map measures where ``theta`` is small and ``f`` well inside the regressors'
band.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from compensation.compensator import compensate_dynamic_error
from compensation.regressors import FIR_PASS
from ins_sim.core.imu_data import ImuData
from ins_sim.sensors.config import TriadConfig
from ins_sim.sensors.triad import SensorTriad
from ins_sim.strapdown.free_inertial import navigate_record
from trajectories import Trajectory, parse_spec

from .montecarlo import SPAWN

KINDS = ("single_axis", "coning", "sculling")
#: vibration fade-in/out and the steady margin kept clear of it, s
RAMP_S = 1.0
#: lever arm of the sculling kind (body axes, m) and its linear vibration amplitude, m/s^2
SCULLING_LEVER_ARM_M = (0.0, 0.0, 0.1)
SCULLING_LINEAR_M_PER_S2 = 9.80665
#: largest angle amplitude the motion spec allows for coning and sculling, deg
MAX_ANGLE_DEG = 10.0


class MapError(ValueError):
    """A map request is invalid (the CLI exits with code 2)."""


@dataclass(frozen=True)
class MapGrid:
    """The grid: ``kind``, frequencies (Hz) x angular-acceleration amplitudes (rad/s^2), the
    steady record length ``duration_s`` per point and the IMU rate ``nav_rate_hz``."""

    kind: str
    frequencies_hz: tuple[float, ...]
    amplitudes_rad_per_s2: tuple[float, ...]
    duration_s: float = 20.0
    nav_rate_hz: float = 1000.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise MapError(f"kind = {self.kind!r}: allowed kinds are {', '.join(KINDS)}")
        if not self.frequencies_hz or not self.amplitudes_rad_per_s2:
            raise MapError(
                f"the grid has no points ({len(self.frequencies_hz)} frequencies x "
                f"{len(self.amplitudes_rad_per_s2)} amplitudes): give at least one of each"
            )
        nyquist = 0.5 * self.nav_rate_hz
        for f in self.frequencies_hz:
            if not (math.isfinite(f) and 0.0 < f < nyquist):
                raise MapError(
                    f"frequency {f!r} Hz: allowed range is (0, {nyquist:g}) Hz, below the Nyquist frequency "
                    f"of the {self.nav_rate_hz:g} Hz IMU"
                )
        for a in self.amplitudes_rad_per_s2:
            if not (math.isfinite(a) and a > 0.0):
                raise MapError(f"amplitude {a!r} rad/s^2: must be finite and > 0")
        if self.kind != "single_axis":
            worst = max(self.amplitudes_rad_per_s2) / (2.0 * math.pi * min(self.frequencies_hz)) ** 2
            if math.degrees(worst) > MAX_ANGLE_DEG:
                raise MapError(
                    f"amplitude {max(self.amplitudes_rad_per_s2):g} rad/s^2 at {min(self.frequencies_hz):g} Hz is an "
                    f"angle of {math.degrees(worst):.3g} deg: {self.kind} allows at most {MAX_ANGLE_DEG:g} deg"
                )
        if not (math.isfinite(self.duration_s) and 1.0 <= self.duration_s <= 3600.0):
            raise MapError(f"duration_s = {self.duration_s!r}: allowed range is [1, 3600] s")

    def in_band(self, f_hz: float) -> bool:
        """Whether ``f_hz`` lies inside the regressors' band (``FIR_PASS`` of the IMU rate)."""
        return f_hz <= FIR_PASS * self.nav_rate_hz


def motion_spec(kind: str, f_hz: float, accel_rad_per_s2: float, duration_s: float) -> dict:
    """The motion spec (a parsed-TOML table) of one grid point: ``duration_s`` of steady
    vibration between fades of :data:`RAMP_S`, plus :data:`RAMP_S` of rest either side."""
    w = 2.0 * math.pi * f_hz
    angle_deg = math.degrees(accel_rad_per_s2 / w**2)
    length = duration_s + 4.0 * RAMP_S
    vib: dict
    if kind == "single_axis":
        vib = {
            "kind": "angular_vibration",
            "axis": "x",
            "tones": [{"frequency_hz": f_hz, "accel_amplitude_rad_per_s2": accel_rad_per_s2}],
        }
    elif kind == "coning":
        vib = {"kind": "coning", "axis": "x", "half_angle_deg": angle_deg, "frequency_hz": f_hz}
    else:
        vib = {
            "kind": "sculling",
            "frequency_hz": f_hz,
            "angular_amplitude_deg": angle_deg,
            "angular_axis": "x",
            "linear_accel_amplitude_m_per_s2": SCULLING_LINEAR_M_PER_S2,
            "linear_axis": "y",
            "phase_deg": 0.0,
        }
    vib.update({"start_s": RAMP_S, "duration_s": duration_s + 2.0 * RAMP_S, "ramp_s": RAMP_S})
    return {
        "name": f"map-{kind}-{f_hz:g}Hz-{accel_rad_per_s2:g}",
        "earth": "wgs84",
        "lever_arm_m": list(SCULLING_LEVER_ARM_M) if kind == "sculling" else [0.0, 0.0, 0.0],
        "initial": {"lat_deg": 45.0, "height_m": 0.0},
        "segment": [{"kind": "hold", "duration_s": length}],
        "overlay": [vib],
    }


def coning_drift_closed_form(K1_s2: Sequence[float], f_hz: float, half_angle_rad: float) -> float:
    """``(s_y + s_z) theta^2 W / 2`` rad/s with ``s_j = -K1_j W^2`` (module docstring): the error
    of the coning rotation about x that the dynamic error of gyros y and z causes."""
    w = 2.0 * math.pi * f_hz
    s = -np.asarray(K1_s2, dtype=float) * w**2
    return float((s[1] + s[2]) * 0.5 * half_angle_rad**2 * w)


@dataclass(frozen=True)
class PointResult:
    """One grid point: per variant the free-inertial errors (RMS and final of position, m, and
    attitude, rad) and the attitude drift rate vector (rad/s, NED) over the steady window."""

    f_hz: float
    accel_rad_per_s2: float
    errors: dict[str, dict[str, float]]
    drift_n: dict[str, np.ndarray]


def run_point(
    grid: MapGrid, cfg: TriadConfig, f_hz: float, accel: float, K_lab: np.ndarray | None, seed: int
) -> PointResult:
    """Simulate, compensate and navigate one grid point (module docstring)."""
    traj = Trajectory(parse_spec(motion_spec(grid.kind, f_hz, accel, grid.duration_s), "<map>"))
    triad = SensorTriad(cfg, np.random.default_rng(seed))
    imu = ImuData.concatenate(triad.process(c) for c in traj.iter_motion(grid.nav_rate_hz, chunk_s=10.0))
    kind = imu.metadata["dynamic_error_model"]
    variants: dict[str, np.ndarray] = {"raw": imu.dtheta_b}
    if kind != "none":
        variants["true_K"] = compensate_dynamic_error(kind, imu.dtheta_b, imu.dt, imu.K_true)
        if K_lab is not None:
            variants["lab_K"] = compensate_dynamic_error(kind, imu.dtheta_b, imu.dt, K_lab)
    k0 = round(3.0 * RAMP_S / imu.dt)
    n = round(grid.duration_s / imu.dt)
    free = imu.slice(k0, k0 + n)
    errors, drift = {}, {}
    for name, dtheta in variants.items():
        e = navigate_record(free, dtheta[k0 : k0 + n], free.dv_b, traj.earth, "three-sample")
        errors[name] = e.summary()
        drift[name] = (e.phi_n[-1] - e.phi_n[0]) / (e.t[-1] - e.t[0])
    return PointResult(f_hz, accel, errors, drift)


def run_map(
    grid: MapGrid,
    cfg: TriadConfig,
    K_lab: np.ndarray | None = None,
    seed: int = 0,
    jobs: int = 1,
    on_done: Callable[[PointResult], None] | None = None,
) -> list[PointResult]:
    """Every grid point (frequencies outer, amplitudes inner), ``jobs`` worker processes."""
    if cfg.mode != "model":
        raise MapError(f"the map runs the model-mode sensors; got triad.mode = {cfg.mode!r}")
    if abs(cfg.nav_rate_hz - grid.nav_rate_hz) > 1e-9 * grid.nav_rate_hz:
        raise MapError(f"triad.nav_rate_hz = {cfg.nav_rate_hz:g} Hz must equal the grid's {grid.nav_rate_hz:g} Hz")
    points = [(f, a) for f in grid.frequencies_hz for a in grid.amplitudes_rad_per_s2]
    out: list[PointResult] = []
    if jobs <= 1:
        for f, a in points:
            out.append(run_point(grid, cfg, f, a, K_lab, seed))
            if on_done:
                on_done(out[-1])
        return out
    with ProcessPoolExecutor(jobs, mp_context=SPAWN) as pool:
        futs = [pool.submit(run_point, grid, cfg, f, a, K_lab, seed) for f, a in points]
        for fut in futs:
            out.append(fut.result())
            if on_done:
                on_done(out[-1])
    return out
