"""``ImuData``: the triad's output stream (increments) with the truth needed to evaluate it.

A chunk covers the grid points ``t_0 .. t_N`` and the ``N`` intervals between them, like
:class:`ins_sim.core.motion.MotionChunk`; consecutive chunks share their boundary point.

File format (``.npz``, written by :meth:`ImuData.save`, read by :meth:`ImuData.load`;
``numpy.load(path, allow_pickle=False)`` reads it too). Arrays, SI units, float64:

=================  ============  ====================================================
key                shape         meaning
=================  ============  ====================================================
``t``              (N+1,)        grid times, s (finite, increasing, uniform)
``dtheta_b``       (N, 3)        measured angle increments, rad (gyro x, y, z outputs)
``dv_b``           (N, 3)        measured velocity increments, m/s (accel x, y, z)
``pos``            (N+1, 3)      true position (lla rad, rad, m, or flat-Earth NED m)
``v_n``            (N+1, 3)      true velocity, NED, m/s
``C_nb``           (N+1, 3, 3)   true attitude
``dtheta_true_b``  (N, 3)        exact body-frame angle increments, rad
``dv_true_b``      (N, 3)        exact body-frame velocity increments, m/s
``dyn_error``      (N, 3)        true dynamic error of each gyro per interval, rad
                                 (model mode: the analytic model's; physics mode:
                                 the increment of the case-driven flexure angle)
``K_true``         (3, p)        true dynamic-error coefficients per gyro, identifiable set
``metadata_json``  ()            UTF-8 JSON string: ``format`` ("ins-sim-imu"),
                                 ``format_version``, ``config`` (sensor config dict),
                                 ``seed``, ``versions``, ``dynamic_error_model``,
                                 ``K_names``, ``sensor_truth`` (turn-on biases ...) and
                                 anything else the producer adds
=================  ============  ====================================================

A record without truth (a recorded or externally simulated IMU stream,
:meth:`ImuData.from_increments`) has ``metadata["truth"] = false``; its file holds ``t``,
``dtheta_b``, ``dv_b`` and ``K_true`` (3, 0) only, and in memory the truth arrays have their
shapes and are NaN (read-only broadcasts, no memory). :attr:`ImuData.has_truth` tells which.
Format version 3 (truth optional); version 2 files (truth always present) are read too.

Every record is checked when it is built: float arrays of the shapes above, ``t`` finite,
strictly increasing and uniform (each step within :data:`UNIFORM_TOLERANCE` of an interval of
the first), measured increments finite. :meth:`ImuData.load` raises :class:`ImuDataError`
naming the file, the array, the value and the rule for every mistake (not an archive, a
truncated one, a missing array, a wrong dtype or shape, a bad value).

The file is written to a temporary name in the target directory and moved into place with
``os.replace``, so a reader never sees a partial file.
"""

from __future__ import annotations

import itertools
import json
import zipfile
import zlib
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import atomic_open
from .grid import UniformGrid

FORMAT = "ins-sim-imu"
FORMAT_VERSION = 3
#: Versions :meth:`ImuData.load` reads (2: truth always present; 3: truth optional).
READABLE_VERSIONS = (2, 3)
#: A grid step may differ from the first by this fraction of it (round-off of ``t0 + k dt``).
UNIFORM_TOLERANCE = 1e-6
_POINT_KEYS = ("t", "pos", "v_n", "C_nb")
_INTERVAL_KEYS = ("dtheta_b", "dv_b", "dtheta_true_b", "dv_true_b", "dyn_error")
#: The truth arrays: all present or all absent in a file.
TRUTH_KEYS = ("pos", "v_n", "C_nb", "dtheta_true_b", "dv_true_b", "dyn_error")
_ARRAY_KEYS = ("t", "dtheta_b", "dv_b", *TRUTH_KEYS, "K_true")


class ImuDataError(ValueError):
    """An IMU record or file is invalid: the message names the file (when read from one), the
    array, the value and the rule."""


def _shape_rule(key: str, n: int) -> tuple[int | None, ...]:
    """The documented shape of array ``key`` of a record of ``n`` intervals (None: any size)."""
    if key == "t":
        return (n + 1,)
    if key == "C_nb":
        return (n + 1, 3, 3)
    if key == "K_true":
        return (3, None)
    return (n + 1, 3) if key in _POINT_KEYS else (n, 3)


def _check_array(key: str, x: np.ndarray, n: int) -> None:
    """Float dtype and the documented shape of one array."""
    if x.dtype.kind != "f":
        raise ImuDataError(
            f"{key} has dtype {x.dtype} ({x.dtype.kind!r} kind), expected a floating-point array (float64); "
            "complex, integer, string and object arrays are refused"
        )
    rule = _shape_rule(key, n)
    if x.ndim != len(rule) or any(r is not None and s != r for s, r in zip(x.shape, rule, strict=True)):
        want = "(" + ", ".join("p" if r is None else str(r) for r in rule) + ("," if len(rule) == 1 else "") + ")"
        raise ImuDataError(f"{key} has shape {x.shape}, expected {want} for {n} intervals")


def _check_grid(t: np.ndarray) -> None:
    """``t`` finite, strictly increasing and uniform (one pass over the steps when it is; the
    first offending point is located only on failure)."""
    if not np.isfinite(t.sum()):  # a non-finite point makes the sum non-finite
        bad = np.flatnonzero(~np.isfinite(t))
        if bad.size:
            raise ImuDataError(f"t[{bad[0]}] = {float(t[bad[0]])!r} is not finite")
    if len(t) < 2:
        return
    d = np.diff(t)
    step = d[0]
    if not d.min() > 0:
        k = int(np.flatnonzero(~(d > 0))[0])
        raise ImuDataError(
            f"t is not strictly increasing: t[{k}] = {float(t[k])!r} s, t[{k + 1}] = {float(t[k + 1])!r} s"
        )
    d -= step
    if max(d.max(), -d.min()) > UNIFORM_TOLERANCE * step:
        off = np.abs(d) > UNIFORM_TOLERANCE * step
        k = int(np.flatnonzero(off)[0])
        raise ImuDataError(
            f"t is not uniform: step {k} is {float(d[k] + step)!r} s, the first is {float(step)!r} s (allowed: "
            f"within {UNIFORM_TOLERANCE:g} of a step)"
        )


def _check_finite(key: str, x: np.ndarray) -> None:
    """Every value of ``x`` finite (the sum first: a non-finite value makes it non-finite; the
    values are searched only then)."""
    if np.isfinite(x.sum()):
        return
    bad = np.argwhere(~np.isfinite(x))
    if bad.size:
        i = tuple(int(v) for v in bad[0])
        raise ImuDataError(
            f"{key}[{', '.join(map(str, i))}] = {float(x[i])!r} is not finite ({len(bad)} values not finite)"
        )


@dataclass(frozen=True)
class ImuData(UniformGrid):
    """Measured increments plus truth; see the module docstring for shapes and units."""

    t: np.ndarray
    dtheta_b: np.ndarray
    dv_b: np.ndarray
    pos: np.ndarray
    v_n: np.ndarray
    C_nb: np.ndarray
    dtheta_true_b: np.ndarray
    dv_true_b: np.ndarray
    dyn_error: np.ndarray
    K_true: np.ndarray
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = np.asarray(self.t)
        if t.ndim != 1 or len(t) < 1:
            raise ImuDataError(f"t has shape {t.shape}, expected (N+1,) with at least one grid point")
        n = len(t) - 1
        for k in _ARRAY_KEYS:
            _check_array(k, np.asarray(getattr(self, k)), n)
        _check_grid(t)
        _check_finite("dtheta_b", np.asarray(self.dtheta_b))
        _check_finite("dv_b", np.asarray(self.dv_b))

    @classmethod
    def from_increments(
        cls, t: np.ndarray, dtheta_b: np.ndarray, dv_b: np.ndarray, metadata: Mapping[str, Any] | None = None
    ) -> ImuData:
        """A record without truth (module docstring): measured increments on the grid ``t``."""
        n = len(np.asarray(t)) - 1
        nan = np.float64(np.nan)

        def none(*shape: int) -> np.ndarray:
            return np.broadcast_to(nan, shape)

        return cls(
            t=np.asarray(t),
            dtheta_b=np.asarray(dtheta_b),
            dv_b=np.asarray(dv_b),
            pos=none(n + 1, 3),
            v_n=none(n + 1, 3),
            C_nb=none(n + 1, 3, 3),
            dtheta_true_b=none(n, 3),
            dv_true_b=none(n, 3),
            dyn_error=none(n, 3),
            K_true=np.zeros((3, 0)),
            metadata={**(metadata or {}), "truth": False},
        )

    @property
    def has_truth(self) -> bool:
        """False for a record without truth (:meth:`from_increments`): its truth arrays are NaN."""
        return self.metadata.get("truth", True) is not False

    def slice(self, start: int, stop: int) -> ImuData:
        """Intervals ``start .. stop-1`` (grid points ``start .. stop``), as views."""
        if not 0 <= start < stop <= self.n_intervals:
            raise ValueError(f"slice [{start}, {stop}) is outside [0, {self.n_intervals})")
        kw = {k: getattr(self, k)[start : stop + 1] for k in _POINT_KEYS}
        kw.update({k: getattr(self, k)[start:stop] for k in _INTERVAL_KEYS})
        return replace(self, **kw)

    def iter_chunks(self, n_intervals: int) -> Iterator[ImuData]:
        """Consecutive chunks of ``n_intervals`` intervals (the last one may be shorter)."""
        if n_intervals < 1:
            raise ValueError(f"n_intervals = {n_intervals} must be >= 1")
        for start in range(0, self.n_intervals, n_intervals):
            yield self.slice(start, min(start + n_intervals, self.n_intervals))

    @staticmethod
    def concatenate(chunks: Iterable[ImuData]) -> ImuData:
        """Join consecutive chunks (each starting at the previous one's last grid point);
        the metadata and ``K_true`` of the first chunk are kept."""
        chunks = list(chunks)
        if not chunks:
            raise ValueError("ImuData.concatenate needs at least one chunk")
        for a, b in itertools.pairwise(chunks):
            if b.t[0] != a.t[-1]:
                raise ValueError(
                    f"chunks are not consecutive: one ends at t={a.t[-1]!r}, the next starts at t={b.t[0]!r}"
                )
        kw: dict[str, Any] = {
            k: np.concatenate([getattr(chunks[0], k)] + [getattr(c, k)[1:] for c in chunks[1:]]) for k in _POINT_KEYS
        }
        kw.update({k: np.concatenate([getattr(c, k) for c in chunks]) for k in _INTERVAL_KEYS})
        return replace(chunks[0], **kw)

    def save(self, path: str | Path) -> Path:
        """Write the documented ``.npz`` atomically (:func:`~ins_sim.core.atomic.atomic_open`);
        a record without truth is written without its truth arrays. The metadata must be strict
        JSON (no NaN: ``ValueError``)."""
        path = Path(path)
        meta = {**self.metadata, "format": FORMAT, "format_version": FORMAT_VERSION}
        skip = {"metadata", *(() if self.has_truth else TRUTH_KEYS)}
        arrays: dict[str, Any] = {f.name: np.asarray(getattr(self, f.name)) for f in fields(self) if f.name not in skip}
        arrays["metadata_json"] = np.array(json.dumps(meta, sort_keys=True, allow_nan=False))
        with atomic_open(path, "wb") as fh:
            np.savez(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> ImuData:
        """Read a file written by :meth:`save` (format tag and version, then every array checked
        as the module docstring says); :class:`ImuDataError` names the file in every message."""
        path = Path(path)
        try:
            z = np.load(path, allow_pickle=False)
        except FileNotFoundError:
            raise ImuDataError(f"{path}: IMU data file not found") from None
        except (zipfile.BadZipFile, EOFError, OSError, ValueError) as exc:
            reason = _reason(exc)
            raise ImuDataError(f"{path}: not an ins-sim IMU data file (no readable .npz archive: {reason})") from None
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise ImuDataError(f"{path}: not an ins-sim IMU data file (a single .npy array, not an .npz archive)")
        with z:
            meta = _metadata(path, z)
            missing = [k for k in TRUTH_KEYS if k not in z.files]
            if missing and len(missing) != len(TRUTH_KEYS):
                raise ImuDataError(
                    f"{path}: the truth arrays are all present or all absent; missing: {', '.join(missing)}"
                )
            kw = {k: _array(path, z, k) for k in _ARRAY_KEYS if k in z.files}
        for k in ("t", "dtheta_b", "dv_b"):
            if k not in kw:
                raise ImuDataError(f"{path}: not an ins-sim IMU data file (no array {k!r})")
        try:
            if missing:
                return cls.from_increments(kw["t"], kw["dtheta_b"], kw["dv_b"], meta)
            if "K_true" not in kw:
                raise ImuDataError("no array 'K_true' (a file with truth has one, (3, 0) without a model)")
            return cls(metadata=meta, **kw)
        except ValueError as exc:
            raise ImuDataError(f"{path}: {exc}") from None


def _reason(exc: BaseException) -> str:
    """A read error in the file's terms (numpy's advice about pickles does not apply to it)."""
    if isinstance(exc, ValueError) and "pickle" in str(exc):
        return "its content is neither a zip archive nor a .npy array"
    if isinstance(exc, EOFError) or not str(exc):
        return "the file is empty or truncated"
    return f"{type(exc).__name__}: {exc}"


def _metadata(path: Path, z: Any) -> dict:
    """The ``metadata_json`` of an open archive, format tag and version checked and removed."""
    if "metadata_json" not in z.files:
        raise ImuDataError(f"{path}: not an ins-sim IMU data file (no metadata_json: not written by ImuData.save)")
    raw = _array(path, z, "metadata_json", kind="U")
    try:
        meta = json.loads(str(raw))
    except ValueError as exc:
        raise ImuDataError(f"{path}: metadata_json is not JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise ImuDataError(f"{path}: metadata_json is a {type(meta).__name__}, expected a JSON object")
    fmt, version = meta.pop("format", None), meta.pop("format_version", None)
    if fmt != FORMAT or version not in READABLE_VERSIONS:
        raise ImuDataError(
            f"{path}: format={fmt!r} version={version!r}, expected {FORMAT!r} version "
            f"{' or '.join(map(str, READABLE_VERSIONS))}"
        )
    return meta


def _array(path: Path, z: Any, key: str, kind: str = "f") -> np.ndarray:
    """Array ``key`` of an open archive; a damaged member or another dtype kind is refused."""
    try:
        x = z[key]
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError) as exc:
        raise ImuDataError(f"{path}: array {key!r} cannot be read ({_reason(exc)})") from None
    if kind == "U" and x.dtype.kind != "U":
        raise ImuDataError(f"{path}: metadata_json has dtype {x.dtype}, expected a string")
    return x
