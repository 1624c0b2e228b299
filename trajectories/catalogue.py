"""The benchmark catalogue: the motion of every scenario of docs/scenarios.md, shipped as TOML."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from .spec import MotionSpec, SpecError, load_spec


def _dir() -> Path:
    return Path(str(resources.files("trajectories") / "catalogue"))


def names() -> list[str]:
    """Names of the shipped trajectories, sorted."""
    return sorted(p.stem for p in _dir().glob("*.toml"))


def catalogue_path(name: str) -> Path:
    """Path of a shipped trajectory; unknown names list the known ones."""
    p = _dir() / f"{name}.toml"
    if not p.is_file():
        raise SpecError(f"no trajectory named {name!r} in the catalogue; known: {', '.join(names())}")
    return p


def load(name: str) -> MotionSpec:
    """The validated spec of a shipped trajectory."""
    return load_spec(catalogue_path(name))


def listing() -> list[tuple[str, str, float]]:
    """``(name, one-line description, duration_s)`` for every shipped trajectory."""
    out = []
    for n in names():
        s = load(n)
        out.append((n, s.description, s.duration_s))
    return out
