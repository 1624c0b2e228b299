"""Estimator designs: the EKF's (:class:`EkfConfig`) and the batch smoother's
(:class:`SmootherConfig`) options, each with its :class:`~compensation.priors.EstimatorPriors`.

Shared design (:class:`EstimatorConfig`):

- ``dynamic_error``: None (no K states) or a model kind of :mod:`ins_sim.sensors.dynamic_error`,
  whose identifiable set is estimated;
- ``gyro_errors``: the estimated entries of the gyro error matrix (:data:`GYRO_ERRORS`):
  ``"scale_factor"`` the diagonal, ``"full"`` plus the six axis misalignments, ``"none"``;
- ``coning``: the strapdown's coning/sculling algorithm
  (:data:`ins_sim.strapdown.mechanization.CONING_SAMPLES`). The EKF navigates with it; the
  smoother's preintegration adds its own coning/sculling terms (three previous samples,
  :mod:`compensation._smoother_preint`) unless it is ``"none"``.

Every value is checked on construction (:class:`~compensation.priors.OptionError`);
:meth:`EstimatorConfig.with_options` applies a scenario's ``[ekf]`` / ``[smoother]`` table.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, Self

from ins_sim.sensors.dynamic_error import IDENTIFIABLE_NAMES
from ins_sim.strapdown.mechanization import CONING_SAMPLES

from .priors import EstimatorPriors, OptionError, check_choice, check_integer, check_number

#: IMU samples per EKF propagation step when ``propagation_samples`` is None (rounded up to whole coning groups).
STEP_SAMPLES = 20
#: Gyro error matrix entries ``(i, j)`` (row: gyro, column: body axis) estimated for each ``gyro_errors`` option.
GYRO_ERRORS: dict[str, tuple[tuple[int, int], ...]] = {
    "none": (),
    "scale_factor": ((0, 0), (1, 1), (2, 2)),
    "full": ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)),
}


#: Shared design keys a scenario's option tables may not set, and where they come from: the
#: estimators model the sensors' dynamic error and navigate with the strapdown's algorithm.
SET_BY_SCENARIO: dict[str, str] = {
    "dynamic_error": "set by the sensors' dynamic_error_model, not by an option table",
    "coning": "set by the scenario's top-level coning (the free-inertial strapdown uses it too)",
}


@dataclass(frozen=True)
class EstimatorConfig:
    """The design both estimators share (module docstring) and their priors."""

    priors: EstimatorPriors = field(default_factory=EstimatorPriors)
    dynamic_error: str | None = "rigid"
    gyro_errors: str = "scale_factor"
    coning: str = "two-sample"

    def __post_init__(self) -> None:
        own = type(self).__name__
        if not isinstance(self.priors, EstimatorPriors):
            raise OptionError(own, "priors", self.priors, "must be an EstimatorPriors")
        if self.dynamic_error is not None:
            check_choice(own, "dynamic_error", self.dynamic_error, tuple(IDENTIFIABLE_NAMES))
        check_choice(own, "gyro_errors", self.gyro_errors, tuple(GYRO_ERRORS))
        check_choice(own, "coning", self.coning, tuple(CONING_SAMPLES))

    @classmethod
    def own_options(cls) -> frozenset[str]:
        """The option names of this design (its fields but ``priors``)."""
        return frozenset(f.name for f in fields(cls)) - {"priors"}

    @classmethod
    def shared_options(cls, options: Mapping[str, Any]) -> dict[str, Any]:
        """The part of an option table that concerns both estimators: the shared design and the priors."""
        keys = (EstimatorConfig.own_options() - SET_BY_SCENARIO.keys()) | EstimatorPriors.names()
        return {k: v for k, v in options.items() if k in keys}

    @classmethod
    def with_options(cls, priors: EstimatorPriors, options: Mapping[str, Any], **design: Any) -> Self:
        """This design from the fields ``design`` and ``priors``, then ``options`` (a scenario table:
        this design's fields and overrides of the priors' fields) on top. An unknown key, a key of
        :data:`SET_BY_SCENARIO` or an invalid value raises :class:`~compensation.priors.OptionError`."""
        own, prior_keys = cls.own_options() - SET_BY_SCENARIO.keys(), EstimatorPriors.names()
        for k, v in options.items():
            if k in SET_BY_SCENARIO:
                raise OptionError(cls.__name__, k, v, SET_BY_SCENARIO[k])
            if k not in own | prior_keys:
                raise OptionError(cls.__name__, k, v, f"unknown key; allowed keys are {sorted(own | prior_keys)}")
        overrides = {k: v for k, v in options.items() if k in prior_keys}
        return cls(
            priors=replace(priors, **overrides) if overrides else priors,
            **{**design, **{k: v for k, v in options.items() if k in own}},
        )


@dataclass(frozen=True)
class EkfConfig(EstimatorConfig):
    """The EKF's design (:mod:`compensation.ekf`): ``propagation_samples`` IMU samples per
    covariance propagation step (a multiple of the coning group; None: :data:`STEP_SAMPLES`
    rounded up to whole groups, :attr:`step_samples`); ``quantization_memory_s``, how
    long a gyro's output must stand still for its quantization remainder to leave the attitude
    updates' ``R``; the innovation gate at the chi-square quantile ``gate_probability``,
    ``inflate_after_rejections`` rejections in a row before the navigation covariance is
    inflated to admit the next innovation (:mod:`compensation.ekf`), and
    ``max_consecutive_rejections`` before the run stops; the iterated update of a large K
    correction (``max_relinearizations`` at most, when the compensation kernel changes by more
    than ``relinearization_threshold``)."""

    propagation_samples: int | None = None
    quantization_memory_s: float = 1.0
    gate_probability: float = 0.999999
    inflate_after_rejections: int = 10
    max_consecutive_rejections: int = 50
    max_relinearizations: int = 4
    relinearization_threshold: float = 1e-2

    def __post_init__(self) -> None:
        super().__post_init__()
        own = type(self).__name__
        n = CONING_SAMPLES[self.coning]
        steps = self.propagation_samples
        if steps is not None and (check_integer(own, "propagation_samples", steps, 1, 10**6) % n):
            raise OptionError(
                own,
                "propagation_samples",
                steps,
                f"must be None or a positive multiple of {n} (samples per {self.coning} update)",
            )
        check_number(own, "quantization_memory_s", self.quantization_memory_s, 0.0)
        check_number(own, "gate_probability", self.gate_probability, 0.5, 1.0 - 1e-15)
        check_integer(own, "max_consecutive_rejections", self.max_consecutive_rejections, 1, 10**9)
        check_integer(own, "inflate_after_rejections", self.inflate_after_rejections, 1, 10**9)
        check_integer(own, "max_relinearizations", self.max_relinearizations, 0, 20)
        check_number(own, "relinearization_threshold", self.relinearization_threshold, 0.0)

    @property
    def step_samples(self) -> int:
        """IMU samples per propagation step (``propagation_samples`` or its default)."""
        n = CONING_SAMPLES[self.coning]
        return self.propagation_samples if self.propagation_samples is not None else n * -(-STEP_SAMPLES // n)


@dataclass(frozen=True)
class SmootherConfig(EstimatorConfig):
    """The batch smoother's design (:mod:`compensation.smoother`): keyframes every
    ``keyframe_interval_s``; Gauss-Newton for at most ``max_iterations`` until the cost falls by
    less than ``rel_tolerance``. Its factors are whitened by the noise densities of the priors,
    which must therefore be > 0."""

    keyframe_interval_s: float = 1.0
    max_iterations: int = 15
    rel_tolerance: float = 1e-7

    def __post_init__(self) -> None:
        super().__post_init__()
        own = type(self).__name__
        check_number(own, "keyframe_interval_s", self.keyframe_interval_s, 0.0, 10.0)
        check_integer(own, "max_iterations", self.max_iterations, 1, 100)
        check_number(own, "rel_tolerance", self.rel_tolerance, 0.0, 1.0 - 1e-15)
        for name in (
            "arw_rad_per_sqrt_s",
            "vrw_m_per_s_per_sqrt_s",
            "gyro_bias_rw_rad_per_s_per_sqrt_s",
            "accel_bias_rw_m_per_s2_per_sqrt_s",
        ):
            v = getattr(self.priors, name)
            if not v > 0.0:
                raise OptionError(
                    "EstimatorPriors", name, v, "must be > 0 for the smoother (its factors are whitened by it)"
                )
