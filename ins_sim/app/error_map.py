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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.colors import LogNorm

from compensation.compensator import compensate_dynamic_error
from compensation.regressors import FIR_PASS
from ins_sim.core.atomic import atomic_open
from ins_sim.core.imu_data import ImuData
from ins_sim.sensors.config import TriadConfig
from ins_sim.sensors.triad import SensorTriad
from ins_sim.strapdown.free_inertial import navigate_record
from trajectories import Trajectory, parse_spec

from .montecarlo import in_pool
from .statistics import SCORES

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
    """One grid point: per variant the free-inertial errors (:meth:`ins_sim.core.metrics.NavErrors.summary`)
    and the attitude drift rate vector (rad/s, NED: the least-squares slope of ``phi_n`` over the
    steady window)."""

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
        drift[name] = np.polyfit(e.t - e.t[0], e.phi_n, 1)[0]  # least-squares slope: the bounded part averages out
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
    results: dict[int, PointResult] = {}

    def record(i: int, r: PointResult) -> None:
        results[i] = r
        if on_done:
            on_done(r)

    if jobs <= 1:
        for i, (f, a) in enumerate(points):
            record(i, run_point(grid, cfg, f, a, K_lab, seed))
    else:
        calls = [(run_point, grid, cfg, f, a, K_lab, seed) for f, a in points]
        in_pool(jobs, calls, lambda i, fut: record(i, fut.result()))
    return [results[i] for i in range(len(points))]


def map_arrays(grid: MapGrid, points: Sequence[PointResult]) -> dict[str, np.ndarray]:
    """Per variant and quantity the (frequencies x amplitudes) array of RMS errors
    (``"<variant>/att_rms_arcsec"``, ``"<variant>/pos_rms_m"``) and the cone-axis attitude drift
    difference raw minus true K (``"drift_raw_minus_true_K_rad_per_s"``, body x in NED: the cone
    axis is level along north)."""
    shape = (len(grid.frequencies_hz), len(grid.amplitudes_rad_per_s2))
    index = {(p.f_hz, p.accel_rad_per_s2): p for p in points}
    out: dict[str, np.ndarray] = {}
    for v in sorted({v for p in points for v in p.errors}):
        for q, (key, f, _) in SCORES.items():
            a = np.full(shape, np.nan)
            for i, fr in enumerate(grid.frequencies_hz):
                for j, am in enumerate(grid.amplitudes_rad_per_s2):
                    e = index[(fr, am)].errors.get(v)
                    a[i, j] = e[key] * f if e else np.nan
            out[f"{v}/{q}"] = a
    d = np.full(shape, np.nan)
    for i, fr in enumerate(grid.frequencies_hz):
        for j, am in enumerate(grid.amplitudes_rad_per_s2):
            p = index[(fr, am)]
            if "true_K" in p.drift_n:
                d[i, j] = float(np.linalg.norm(p.drift_n["raw"] - p.drift_n["true_K"]))
    out["drift_raw_minus_true_K_rad_per_s"] = d
    return out


def map_entry(grid: MapGrid, arrays: Mapping[str, np.ndarray]) -> dict:
    """The JSON entry of one map: the grid, which frequencies are in the regressors' band and
    every array of :func:`map_arrays` (``null`` where undefined)."""
    return {
        "kind": grid.kind,
        "frequencies_hz": list(grid.frequencies_hz),
        "amplitudes_rad_per_s2": list(grid.amplitudes_rad_per_s2),
        "duration_s": grid.duration_s,
        "nav_rate_hz": grid.nav_rate_hz,
        "in_band": [grid.in_band(x) for x in grid.frequencies_hz],
        **{k: v.tolist() for k, v in arrays.items()},
    }


#: the study report's overview map: coning, 5-150 Hz x 5-100 rad/s^2, 5 s per point
OVERVIEW_FREQUENCIES_HZ = (5.0, 10.0, 20.0, 40.0, 80.0, 150.0)
OVERVIEW_AMPLITUDES = (5.0, 20.0, 50.0, 100.0)
OVERVIEW_DURATION_S = 5.0


def overview_map(cfg: TriadConfig, K_lab: np.ndarray | None, jobs: int = 1) -> tuple[MapGrid, dict[str, np.ndarray]]:
    """The coarse coning map (:data:`OVERVIEW_FREQUENCIES_HZ` x :data:`OVERVIEW_AMPLITUDES`) the
    study report shows for its unit."""
    grid = MapGrid("coning", OVERVIEW_FREQUENCIES_HZ, OVERVIEW_AMPLITUDES, OVERVIEW_DURATION_S, cfg.nav_rate_hz)
    return grid, map_arrays(grid, run_map(grid, cfg, K_lab, jobs=jobs))


def plot_map(grid: MapGrid, arrays: Mapping[str, np.ndarray], path: Path) -> Path:
    """Heat maps over frequency x amplitude (log-log axes): per quantity (attitude, position) the
    raw RMS error and what the dynamic error adds to it, ``1 - RMS(true K)/RMS(raw)`` (the share
    the true coefficients remove), and the share a lab calibration's K removes; points above the
    regressors' band are hatched."""
    f = np.asarray(grid.frequencies_hz)
    a = np.asarray(grid.amplitudes_rad_per_s2)
    has_lab = "lab_K/att_rms_arcsec" in arrays
    cols = 3 if has_lab else 2
    fig, axes = plt.subplots(2, cols, figsize=(4.6 * cols, 7.5), squeeze=False)
    for r, (q, label) in enumerate((("att_rms_arcsec", "attitude RMS, arcsec"), ("pos_rms_m", "position RMS, m"))):
        raw = arrays[f"raw/{q}"]
        panels = [(raw, f"raw {label}", "log")]
        panels.append((1.0 - arrays[f"true_K/{q}"] / raw, "share of it the true K removes", "share"))
        if has_lab:
            panels.append((1.0 - arrays[f"lab_K/{q}"] / raw, "share a lab-calibrated K removes", "share"))
        for c, (z, title, kind) in enumerate(panels):
            ax = axes[r, c]
            if kind == "log":
                m = ax.pcolormesh(f, a, z.T, shading="nearest", norm=LogNorm(vmin=np.nanmin(z), vmax=np.nanmax(z)))
            else:
                m = ax.pcolormesh(f, a, z.T, shading="nearest", cmap="RdBu", vmin=-1.0, vmax=1.0)
            fig.colorbar(m, ax=ax)
            out_band = f > FIR_PASS * grid.nav_rate_hz
            if out_band.any():
                ax.axvspan(FIR_PASS * grid.nav_rate_hz, f.max(), facecolor="none", hatch="//", edgecolor="0.5")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("vibration frequency, Hz")
            ax.set_ylabel("angular acceleration amplitude, rad/s²")
            ax.set_title(title, fontsize=9)
    fig.suptitle(f"{grid.kind} vibration, {grid.duration_s:g} s free inertial at {grid.nav_rate_hz:g} Hz (one unit)")
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=100)
    plt.close(fig)
    return path


def map_table(grid: MapGrid, arrays: Mapping[str, np.ndarray], quantity: str = "att_rms_arcsec") -> str:
    """Fixed-width table (120 columns for the default 8 amplitudes): per frequency (rows) and
    amplitude (columns) ``raw/true K[/lab K]`` of ``quantity``, two significant digits; a
    frequency beyond the regressors' band is starred."""
    variants = [v for v in ("raw", "true_K", "lab_K") if f"{v}/{quantity}" in arrays]
    rows = [["f Hz \\ A rad/s²"] + [f"{x:.3g}" for x in grid.amplitudes_rad_per_s2]]
    for i, fr in enumerate(grid.frequencies_hz):
        cells = [
            "/".join(f"{arrays[f'{v}/{quantity}'][i, j]:.2g}" for v in variants)
            for j in range(len(grid.amplitudes_rad_per_s2))
        ]
        rows.append([f"{fr:.3g}{'' if grid.in_band(fr) else ' *'}", *cells])
    w = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    lines = [" ".join(c.rjust(w[k]) if k else c.ljust(w[k]) for k, c in enumerate(r)) for r in rows]
    note = f"{grid.kind}, {quantity}: {' / '.join(variants)}"
    if not all(grid.in_band(f) for f in grid.frequencies_hz):
        note += " (* beyond the regressors' band)"
    return "\n".join([note, lines[0], "-" * len(lines[0]), *lines[1:]])
