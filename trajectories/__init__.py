"""Strapdown trajectory generator: motion specs (TOML) → exact kinematic truth.

``Trajectory`` evaluates position, velocity, attitude, body rate with its derivatives,
specific force and exact IMU increments at any times, chunk by chunk; ``catalogue`` ships
the motions of the benchmark scenarios.
"""

from .catalogue import catalogue_path, listing, names
from .spec import MotionSpec, SpecError, load_spec, parse_spec
from .trajectory import Trajectory, Truth

__all__ = [
    "MotionSpec",
    "SpecError",
    "Trajectory",
    "Truth",
    "catalogue_path",
    "listing",
    "load_spec",
    "names",
    "parse_spec",
]
