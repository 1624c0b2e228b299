"""The IMU: three dithered RLGs and three accelerometers, MotionChunk in, ImuData out.

Geometry. Gyro ``j`` has nominal (i, o, s) axes ``(x, y, z)``, ``(y, z, x)``, ``(z, x, y)`` for
``j = x, y, z`` (right-handed, cyclic). Its actual axes are the nominal ones rotated by the
small rotation vector ``axis_misalignment_arcsec`` (body axes): the rows of
``gyro_axes_b[j] = N_j @ C_j^T``, ``C_j = exp([m_j x])``, are the unit vectors i, o, s in body
axes. Accelerometer ``j``'s sensitive axis is ``C_j e_j`` likewise. Every gyro sees the case
motion in its own axes, ``omega_ios = gyro_axes_b[j] @ omega_ib_b`` (and the same for its
derivatives and the exact increments; the axes are fixed in the body).

Modes. ``"model"``: the chunk must be on the navigation grid (``nav_rate_hz``); each gyro is a
:class:`~ins_sim.sensors.gyro_model.ModelGyro` read out as ``gyro_readout`` says. ``"physics"``: the chunk
must be on the counter grid (``counter_rate_hz``, whole navigation intervals); each gyro is a
:class:`PhysicsGyro` (``RlgPhysics`` + the configured dither stripper of
``ins_sim.sensors.stripping``, decimating to the navigation rate); the accelerometers run on
the navigation-rate sums of the exact increments. ``K_true`` is the analytic model's
coefficients from the same physical parameters in both modes.

Physics-mode alignment. The strippers output the increment over each navigation interval
aligned with it (no delay) but release it with a latency (a linear-phase FIR needs the counts
up to half its span after the epoch; ``stripping`` docs). The triad holds the truth (grid
points, exact increments, true flexure increments) of the intervals whose gyro outputs are not
yet released, and emits each interval, with its accelerometer outputs, once all three gyros
have released it: every :class:`ImuData` chunk is consistent (increments, accelerometers and
truth over the same intervals, the time tags of a real IMU that delays its accelerometer
channel to match the gyros), the first chunk is shorter by the latency (``latency_intervals``), and the
intervals of the last ``latency_intervals`` of the motion are never emitted (they need counts
after its end).

Randomness: six child Generators are spawned from the one passed in (gyro x, y, z, accel
x, y, z), so each sensor consumes its own stream in interval order and chunked runs equal the
one-shot run bit for bit. The seed (``SeedSequence`` entropy and spawn key of the Generator)
is recorded in the metadata.
"""

from __future__ import annotations

import importlib.metadata
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ins_sim.core.imu_data import ImuData
from ins_sim.core.motion import MotionChunk
from ins_sim.core.units import ARCSEC, DEG_PER_H
from ins_sim.sensors import dynamic_error as de
from ins_sim.sensors.accelerometer import Accelerometer
from ins_sim.sensors.config import GyroConfig, TriadConfig
from ins_sim.sensors.geometry import accel_axes_b, gyro_axes_b, project_ios
from ins_sim.sensors.gyro_model import ModelGyro, dynamic_coefficients
from ins_sim.sensors.rlg_physics import RlgPhysics, RlgPhysicsParams
from ins_sim.sensors.stream_pool import block_edges, run_streams
from ins_sim.sensors.stripping import make_stripper

#: grid-point truth an ImuData carries (held with the pending intervals in physics mode)
_POINT_FIELDS = ("t", "pos", "v_n", "C_nb")

#: Physics mode: time blocks per gyro and chunk for the load-balanced threading (3 gyros on 2
#: threads: 2 blocks give a makespan of 1.5 gyro-chunks instead of 2).
PHYSICS_BLOCKS = 2


def _seed_record(rng: np.random.Generator) -> dict:
    ss = rng.bit_generator.seed_seq
    return {
        "entropy": getattr(ss, "entropy", None),
        "spawn_key": list(getattr(ss, "spawn_key", ())),
        "n_children_spawned": getattr(ss, "n_children_spawned", None),
        "bit_generator": type(rng.bit_generator).__name__,
    }


def _versions() -> dict:
    try:
        ins = importlib.metadata.version("ins-sim")
    except importlib.metadata.PackageNotFoundError:
        ins = "unknown"
    return {"ins_sim": ins, "numpy": np.__version__}


#: the gyro configuration's fields that the physics gyro takes as they are (same name and unit)
_SHARED_GYRO_FIELDS = tuple(
    sorted((set(GyroConfig.model_fields) & set(RlgPhysicsParams.model_fields)) - {"bias_deg_per_h"})
)


def physics_params(cfg: GyroConfig, counter_rate_hz: float, bias_deg_per_h: float) -> RlgPhysicsParams:
    """The physics gyro's parameters from a :class:`GyroConfig` (bias given: fixed + turn-on).

    Bending is enabled for the flexible dynamic-error models; the rigid misalignment
    ``dither_axis_misalignment_arcsec`` always applies.
    """
    th_o, th_s = (x * ARCSEC for x in cfg.dither_axis_misalignment_arcsec)
    return RlgPhysicsParams(
        **{name: getattr(cfg, name) for name in _SHARED_GYRO_FIELDS},
        misalignment_o_rad=th_o,
        misalignment_s_rad=th_s,
        bending_enabled=cfg.dynamic_error_model.startswith("flexible"),
        bias_deg_per_h=bias_deg_per_h,
        counter_rate_hz=counter_rate_hz,
    )


def readout_latency_s(cfg: TriadConfig) -> float:
    """The longest time after an output epoch at which its increment is released: the physics
    mode's strippers' ``latency_s`` (:mod:`ins_sim.sensors.stripping`); 0 in model mode."""
    if cfg.mode == "model":
        return 0.0
    params = [physics_params(g, cfg.counter_rate_hz, g.bias_deg_per_h) for g in cfg.gyros]
    return max(make_stripper(cfg.stripping, p, cfg.nav_rate_hz).latency_s for p in params)


class PhysicsGyro:
    """One physics-level gyro and its dither stripper: counter-grid motion in, nav-rate out.

    The turn-on bias is drawn from ``rng`` first (like :class:`ModelGyro`), then ``rng`` is
    handed to :class:`RlgPhysics`.
    """

    def __init__(self, cfg: GyroConfig, triad: TriadConfig, rng: np.random.Generator):
        bias_deg_per_h = cfg.bias_deg_per_h + cfg.bias_repeatability_deg_per_h * rng.standard_normal()
        self.bias_rad_per_s = bias_deg_per_h * DEG_PER_H
        self.scale_factor_error = cfg.scale_factor_error_ppm * 1e-6
        self.params = physics_params(cfg, triad.counter_rate_hz, bias_deg_per_h)
        self.rlg = RlgPhysics(self.params, rng)
        self.stripper = make_stripper(triad.stripping, self.params, triad.nav_rate_hz)
        self.decimation = triad.decimation

    def process(self, omega_ios: np.ndarray, omega_dot_ios: np.ndarray, dtheta_ios: np.ndarray):
        """Returns ``(dtheta (K',), flexure (K,))``: the stripped nav-rate increments released by
        this call (aligned with their intervals, released with the stripper's latency, so ``K'``
        may differ from ``K``) and the increments of the true case-driven flexure angle over the
        ``K`` nav intervals of this call."""
        counts = self.rlg.process(omega_ios, omega_dot_ios, dtheta_ios)
        out = self.stripper.process(counts)
        return out.dtheta_rad, np.diff(counts.flexure_dynamic_rad[:: self.decimation])


class SensorTriad:
    """Streaming IMU. ``process(chunk)`` -> :class:`ImuData` for that chunk.

    Parameters
    ----------
    config : TriadConfig
    rng : numpy.random.Generator (its seed is recorded; the triad spawns its streams from it)
    threads : model mode runs the six independent sensors on this many threads (their noise
        draws and JIT kernels release the GIL); physics mode runs the three gyros on them,
        load-balanced by :func:`~ins_sim.sensors.stream_pool.run_streams` (each gyro's chunk in
        ``PHYSICS_BLOCKS`` time blocks, a split that does not depend on ``threads``); the output
        does not depend on it.
    """

    def __init__(self, config: TriadConfig, rng: np.random.Generator, threads: int = 2):
        if not (isinstance(threads, int) and threads >= 1):
            raise ValueError(f"threads = {threads!r} must be an integer >= 1")
        self.config = config
        self._threads = threads
        self._pool = ThreadPoolExecutor(max_workers=threads) if threads > 1 else None
        seed = _seed_record(rng)
        streams = rng.spawn(6)
        self.gyro_axes_b = gyro_axes_b(np.array([g.axis_misalignment_arcsec for g in config.gyros]) * ARCSEC)
        self.accel_axes_b = accel_axes_b(np.array([a.axis_misalignment_arcsec for a in config.accels]) * ARCSEC)
        self.accels = [
            Accelerometer(c, s, ax) for c, s, ax in zip(config.accels, streams[3:], self.accel_axes_b, strict=True)
        ]
        self.kind = config.gyros[0].dynamic_error_model
        self.gyros: list[ModelGyro] | list[PhysicsGyro]
        if config.mode == "model":
            self.gyros = [
                ModelGyro(c, s, ax, config.gyro_readout)
                for c, s, ax in zip(config.gyros, streams[:3], self.gyro_axes_b, strict=True)
            ]
            self._grid_dt = 1.0 / config.nav_rate_hz
        else:
            self.gyros = [PhysicsGyro(c, config, s) for c, s in zip(config.gyros, streams[:3], strict=True)]
            self._grid_dt = 1.0 / config.counter_rate_hz
            self._pending_gyro = [np.empty(0) for _ in range(3)]
            self._pending_truth: tuple[dict[str, np.ndarray], dict[str, np.ndarray]] | None = None
        self.K_full = np.array([dynamic_coefficients(c) for c in config.gyros])
        self.K_true = (
            np.zeros((3, 0))
            if self.kind == "none"
            else np.array([de.to_identifiable(self.kind, k) for k in self.K_full])
        )
        self.metadata = {
            "config": config.to_dict(),
            "seed": seed,
            "versions": _versions(),
            "mode": config.mode,
            "dynamic_error_model": self.kind,
            "K_names": [] if self.kind == "none" else list(de.IDENTIFIABLE_NAMES[self.kind]),
            "sensor_truth": {
                "gyro_bias_rad_per_s": [g.bias_rad_per_s for g in self.gyros],
                "gyro_scale_factor_error": [g.scale_factor_error for g in self.gyros],
                "K_full": self.K_full.tolist(),
                "gyro_axes_b": self.gyro_axes_b.tolist(),
                "accel_bias_m_per_s2": [a.bias_m_per_s2 for a in self.accels],
                "accel_scale_factor_error": [a.scale_factor_error for a in self.accels],
                "accel_axes_b": self.accel_axes_b.tolist(),
            },
        }

    def _check_grid(self, chunk: MotionChunk) -> None:
        dt = chunk.dt
        # the spacing of two grid times far from 0 carries their rounding (ulp(2400 s) = 4.5e-13 s,
        # 4.5e-9 of a 10 kHz interval)
        tol = 1e-9 * self._grid_dt + 4.0 * float(np.spacing(np.abs(chunk.t[:2]).max()))
        if abs(dt - self._grid_dt) > tol:
            rate = "nav_rate_hz" if self.config.mode == "model" else "counter_rate_hz"
            raise ValueError(
                f"MotionChunk spacing dt = {dt!r} s does not match triad.{rate} = {1.0 / self._grid_dt:g} Hz "
                f"required in {self.config.mode!r} mode"
            )

    def _model_sensors(self, chunk: MotionChunk):
        """Model mode: ``(dtheta (N, 3), dv (N, 3), truth)``; the truth is the chunk's, with the
        analytic dynamic error as ``dyn`` (keys as :meth:`_physics_gyros`)."""
        n = chunk.n_intervals
        dtheta = np.empty((n, 3))
        dyn = np.empty((n, 3))
        dv = np.empty((n, 3))

        def gyro(j):
            out = self.gyros[j].process(
                chunk.dtheta_b, chunk.omega_dot_ib_b, chunk.omega_ddot_ib_b, chunk.omega_dddot_ib_b, chunk.dt
            )
            dtheta[:, j] = out.dtheta_rad
            dyn[:, j] = out.dyn_error

        def accel(j):
            dv[:, j] = self.accels[j].process(chunk.dv_b, chunk.dt)

        jobs = [(gyro, j) for j in range(3)] + [(accel, j) for j in range(3)]
        if self._pool is None:
            for f, j in jobs:
                f(j)
        else:
            for fut in [self._pool.submit(f, j) for f, j in jobs]:
                fut.result()
        truth = {f: getattr(chunk, f) for f in _POINT_FIELDS}
        truth.update({"dtheta_b": chunk.dtheta_b, "dv_b": chunk.dv_b, "dyn": dyn})
        return dtheta, dv, truth

    def _physics_gyros(self, chunk: MotionChunk):
        """Physics mode: ``(dtheta (m, 3), truth)`` on the nav grid for the ``m`` intervals now
        released by all three gyros (module docstring, "Physics-mode alignment"). ``truth``: the
        grid points ``t, pos, v_n, C_nb`` (m + 1) and the per-interval ``dtheta_b, dv_b`` (the
        chunk decimated: every ``D``-th point, increments summed over ``D``) and ``dyn`` (true
        flexure increments), held until released."""
        d = self.config.decimation
        n = chunk.n_intervals
        if n % d:
            raise ValueError(
                f"physics mode needs whole navigation intervals per chunk: n_intervals = {n} is not a "
                f"multiple of counter_rate_hz / nav_rate_hz = {d}"
            )
        k = n // d
        dyn = np.empty((k, 3))
        motion = [
            [
                project_ios(axes, chunk.omega_ib_b),
                project_ios(axes, chunk.omega_dot_ib_b),
                project_ios(axes, chunk.dtheta_b),
            ]
            for axes in self.gyro_axes_b
        ]

        def job(j):
            om, od, dth = motion[j]

            def run(i0, i1):
                return self.gyros[j].process(om[i0 : i1 + 1], od[i0 : i1 + 1], dth[i0:i1])

            return run

        edges = block_edges(n, PHYSICS_BLOCKS, d)
        results = run_streams(self._pool, self._threads, [job(j) for j in range(3)], edges)
        for j, blocks in enumerate(results):
            dyn[:, j] = np.concatenate([b[1] for b in blocks])
            self._pending_gyro[j] = np.concatenate([self._pending_gyro[j]] + [b[0] for b in blocks])
        pts = {f: getattr(chunk, f)[d::d] for f in _POINT_FIELDS}
        sums = {
            "dtheta_b": chunk.dtheta_b.reshape(k, d, 3).sum(axis=1),
            "dv_b": chunk.dv_b.reshape(k, d, 3).sum(axis=1),
            "dyn": dyn,
        }
        if self._pending_truth is None:  # first chunk: its first grid point
            self._pending_truth = (
                {f: getattr(chunk, f)[:1] for f in _POINT_FIELDS},
                {f: np.empty((0, 3)) for f in sums},
            )
        p_pts, p_sums = self._pending_truth
        p_pts = {f: np.concatenate([p_pts[f], pts[f]]) for f in _POINT_FIELDS}
        p_sums = {f: np.concatenate([p_sums[f], sums[f]]) for f in sums}
        # emit the intervals every gyro has released (in order: gyro outputs start at interval 0)
        m = min(len(q) for q in self._pending_gyro)
        dtheta = np.stack([q[:m] for q in self._pending_gyro], axis=1)
        self._pending_gyro = [q[m:] for q in self._pending_gyro]
        truth = {f: p_pts[f][: m + 1] for f in _POINT_FIELDS}
        truth.update({f: p_sums[f][:m] for f in sums})
        self._pending_truth = ({f: p_pts[f][m:] for f in _POINT_FIELDS}, {f: p_sums[f][m:] for f in sums})
        return dtheta, truth

    @property
    def latency_intervals(self) -> int:
        """Physics mode: the most navigation intervals an output is held back (the strippers'
        ``latency_s`` rounded up to whole intervals); 0 in model mode."""
        return int(np.ceil(readout_latency_s(self.config) * self.config.nav_rate_hz - 1e-9))

    def process(self, chunk: MotionChunk) -> ImuData:
        """Sensor output for one chunk (state carried to the next one). In physics mode the
        output holds the intervals released by the strippers so far (module docstring: it lags
        the chunk by up to ``latency_intervals``, and may be empty); ``dyn_error`` is then the
        true case-driven flexure increment, in model mode the analytic one."""
        self._check_grid(chunk)
        if self.config.mode == "model":
            dtheta, dv, truth = self._model_sensors(chunk)
        else:  # physics
            dtheta, truth = self._physics_gyros(chunk)
            nav_dt = 1.0 / self.config.nav_rate_hz
            dv = np.stack(
                [a.process(truth["dv_b"], nav_dt) if len(dtheta) else np.empty(0) for a in self.accels], axis=1
            )
        return ImuData(
            t=truth["t"],
            dtheta_b=dtheta,
            dv_b=dv,
            pos=truth["pos"],
            v_n=truth["v_n"],
            C_nb=truth["C_nb"],
            dtheta_true_b=truth["dtheta_b"],
            dv_true_b=truth["dv_b"],
            dyn_error=truth["dyn"],
            K_true=self.K_true,
            metadata=self.metadata,
        )
