"""Aiding measurements and their streams: :class:`Measurement` (one value with its covariance),
:class:`AidingSource` (a stream of one kind) and :func:`simulate` (noisy measurements from
truth). Measurement times need not fall on IMU samples (the models carry the state over the
remainder, :mod:`compensation.measurements.base`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ins_sim.core import earth as E

from .registry import MODELS, model_of


@dataclass(frozen=True)
class Measurement:
    """One aiding measurement: ``kind``, time ``t`` s, value ``z`` (the model's ``z_shape``),
    covariance ``R`` (``dim x dim``, the residual's units) and, for kinds that take one, the
    lever arm ``lever_arm_b`` (body frame, m)."""

    kind: str
    t: float
    z: np.ndarray
    R: np.ndarray
    lever_arm_b: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        model = model_of(self.kind, "Measurement.kind")
        if not np.isfinite(self.t):
            raise ValueError(f"Measurement.t = {self.t!r}: must be finite")
        where = f"{self.kind} measurement at t = {self.t} s"
        z = np.asarray(self.z, dtype=float)
        if z.shape != model.z_shape:
            raise ValueError(f"{where}: z has shape {z.shape}, expected {model.z_shape}")
        if not np.all(np.isfinite(z)):
            raise ValueError(f"{where}: z = {z.tolist()} has NaN or inf")
        R = np.asarray(self.R, dtype=float)
        d = model.dim
        if R.shape != (d, d) or not np.all(np.isfinite(R)):
            raise ValueError(f"{where}: R must be a finite {d}x{d} matrix")
        if (
            not np.allclose(R, R.T, rtol=0.0, atol=1e-12 * np.abs(R).max())
            or np.linalg.eigvalsh(0.5 * (R + R.T)).min() <= 0.0
        ):
            raise ValueError(f"{where}: R = {R.tolist()} is not symmetric positive definite")
        lever = np.asarray(self.lever_arm_b, dtype=float)
        if lever.shape != (3,) or not np.all(np.isfinite(lever)) or (np.any(lever) and not model.lever_arm):
            allowed = "three finite numbers" if model.lever_arm else "zero (the model takes no lever arm)"
            raise ValueError(f"{where}: lever_arm_b = {lever.tolist()} must be {allowed}")


@dataclass(frozen=True)
class AidingSource:
    """A stream of one kind: ``rate_hz`` from ``start_s`` (first epoch ``start_s + offset_s``)
    to ``end_s``, white noise of standard deviation ``sigma`` per residual axis (SI: m, m/s or
    rad), lever arm ``lever_arm_b`` for the kinds that take one."""

    kind: str
    rate_hz: float
    sigma: float
    start_s: float = 0.0
    end_s: float = np.inf
    offset_s: float = 0.0
    lever_arm_b: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        model = model_of(self.kind, "AidingSource.kind")
        if not (np.isfinite(self.rate_hz) and 0.0 < self.rate_hz <= 1e4):
            raise ValueError(f"AidingSource({self.kind}).rate_hz = {self.rate_hz!r}: must be in (0, 1e4]")
        if not (np.isfinite(self.sigma) and self.sigma > 0.0):
            raise ValueError(f"AidingSource({self.kind}).sigma = {self.sigma!r}: must be finite and > 0")
        if not (self.end_s > self.start_s >= 0.0):
            raise ValueError(f"AidingSource({self.kind}): need 0 <= start_s < end_s, got {self.start_s}, {self.end_s}")
        if not 0.0 <= self.offset_s < 1.0 / self.rate_hz:
            raise ValueError(f"AidingSource({self.kind}).offset_s = {self.offset_s!r}: must be in [0, 1/rate_hz)")
        if any(self.lever_arm_b) and not model.lever_arm:
            raise ValueError(
                f"AidingSource({self.kind}).lever_arm_b = {self.lever_arm_b!r}: the model takes no lever arm"
            )

    def times(self, t_end: float) -> np.ndarray:
        end = min(self.end_s, t_end)
        n = int(np.floor((end - self.start_s - self.offset_s) * self.rate_hz + 1e-9)) + 1
        return self.start_s + self.offset_s + np.arange(max(n, 0)) / self.rate_hz


#: ``truth(t) -> (pos, v_n, C_nb, omega_nb_b)`` at the times ``t`` (n,)
TruthFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]


def simulate(
    sources: list[AidingSource], truth: TruthFn, t_end: float, earth: E.EarthModel, rng: np.random.Generator
) -> list[Measurement]:
    """Noisy measurements of each source up to ``t_end``, time-ordered: per source, white noise
    ``(n, dim)`` drawn from ``rng`` and the model's ``simulate`` of the truth at its times."""
    out: list[Measurement] = []
    for src in sources:
        t = src.times(t_end)
        if len(t) == 0:
            continue
        model = MODELS[src.kind]
        pos, v_n, C_nb, omega_nb_b = truth(t)
        l_b = np.asarray(src.lever_arm_b, dtype=float)
        noise = rng.normal(0.0, src.sigma, (len(t), model.dim))
        R = np.eye(model.dim) * src.sigma**2
        z = model.simulate(earth, pos, v_n, C_nb, omega_nb_b, l_b, noise)
        out.extend(Measurement(src.kind, float(tk), zk, R, l_b) for tk, zk in zip(t, z, strict=True))
    out.sort(key=lambda m: m.t)
    return out
