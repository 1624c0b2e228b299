"""Aiding measurements for the EKF and the batch smoother: the measurement-model protocol
(:class:`~compensation.measurements.base.MeasurementModel`), one model per kind
(:data:`~compensation.measurements.registry.MODELS`), and the measurement streams
(:mod:`compensation.measurements.aiding`)."""

from __future__ import annotations

from .aiding import AidingSource, Measurement, TruthFn, simulate
from .base import MeasurementModel
from .registry import MODELS, model_of

__all__ = ["MODELS", "AidingSource", "Measurement", "MeasurementModel", "TruthFn", "model_of", "simulate"]
