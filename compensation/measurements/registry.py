"""The one list of the aiding kinds: adding a sensor is one model class and one entry here."""

from __future__ import annotations

from .attitude import Attitude
from .barometer import Barometer
from .base import MeasurementModel
from .gnss_position import GnssPosition
from .gnss_velocity import GnssVelocity
from .zupt import Zupt

#: ``kind -> model`` of every aiding kind
MODELS: dict[str, type[MeasurementModel]] = {m.kind: m for m in (GnssPosition, GnssVelocity, Attitude, Zupt, Barometer)}


def model_of(kind: str, owner: str = "kind") -> type[MeasurementModel]:
    """The model of ``kind``; ValueError naming ``owner`` and the allowed kinds if there is none."""
    try:
        return MODELS[kind]
    except (KeyError, TypeError):
        raise ValueError(f"{owner} = {kind!r}: allowed kinds are {', '.join(MODELS)}") from None
