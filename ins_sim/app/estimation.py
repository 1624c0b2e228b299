"""The estimators of a scenario: their designs from the sensor specification and the
scenario's option tables, and :func:`run_estimator` (``"ekf"`` or ``"smoother"`` on a record,
from an initial state, with the priors).

Both take the priors built once from the sensor specification (:func:`estimator_priors`,
:meth:`compensation.priors.EstimatorPriors.from_sensor_config`), the sensors' dynamic-error
model and the scenario's coning algorithm; ``[ekf]`` sets the design both share and the EKF's
own options, ``[smoother]`` the smoother's (docs/scenarios.md §1).
"""

from __future__ import annotations

from compensation.config import EkfConfig, EstimatorConfig, SmootherConfig
from compensation.ekf import AugmentedEkf
from compensation.measurements import Measurement
from compensation.priors import EstimatorPriors, OptionError
from compensation.results import EstimationResult
from compensation.smoother import BatchSmoother
from ins_sim.core.earth import EarthModel
from ins_sim.core.imu_data import ImuData
from ins_sim.core.nav_state import NavState

from .scenario import ESTIMATOR_NAMES, Scenario, ScenarioError


def estimator_priors(sc: Scenario) -> EstimatorPriors:
    """The estimators' priors from the scenario's sensor specification
    (:meth:`~compensation.priors.EstimatorPriors.from_sensor_config`, the K prior times the
    amplification); shared by the EKF and the smoother so both see the same priors."""
    return EstimatorPriors.from_sensor_config(sc.sensor_config(), sc.amplification)


def _configured(sc: Scenario, table: str, cls, priors: EstimatorPriors | None, options, **design):
    """``cls.with_options`` (:class:`compensation.config.EstimatorConfig`) with the priors of ``sc``
    unless given; an invalid option raises :class:`ScenarioError` naming the scenario's table."""
    try:
        return cls.with_options(priors or estimator_priors(sc), options, **design)
    except OptionError as exc:
        raise ScenarioError(f"{sc.source}: [{table}] {exc}") from None


def _design(sc: Scenario, imu: ImuData) -> dict:
    """The shared design the runner chooses: the sensors' dynamic-error model and the scenario's
    coning algorithm."""
    kind = imu.metadata.get("dynamic_error_model", "none")
    return {"dynamic_error": None if kind == "none" else kind, "coning": sc.coning}


def ekf_config(sc: Scenario, imu: ImuData, priors: EstimatorPriors | None = None) -> EkfConfig:
    """:class:`compensation.config.EkfConfig`: the priors and the shared design, then ``[ekf]``."""
    return _configured(sc, "ekf", EkfConfig, priors, sc.ekf_options, **_design(sc, imu))


def smoother_config(sc: Scenario, imu: ImuData, priors: EstimatorPriors | None = None) -> SmootherConfig:
    """:class:`compensation.config.SmootherConfig`: the priors and the shared design, then the
    part of ``[ekf]`` that concerns both estimators (priors, gyro error model: one design for
    both), then ``[smoother]``."""
    options = {**EstimatorConfig.shared_options(sc.ekf_options), **sc.smoother_options}
    return _configured(sc, "smoother", SmootherConfig, priors, options, **_design(sc, imu))


def run_estimator(
    name: str,
    sc: Scenario,
    imu: ImuData,
    measurements: list[Measurement],
    initial: NavState,
    earth: EarthModel,
    priors: EstimatorPriors | None = None,
) -> EstimationResult:
    """Estimator ``name`` (``"ekf"``: :mod:`compensation.ekf` with :func:`ekf_config`,
    ``"smoother"``: :mod:`compensation.smoother` with :func:`smoother_config`) on the record
    ``imu`` from ``initial``."""
    if name == "ekf":
        return AugmentedEkf(ekf_config(sc, imu, priors), earth).run(imu, measurements, initial)
    if name == "smoother":
        return BatchSmoother(smoother_config(sc, imu, priors), earth).run(imu, measurements, initial)
    raise ValueError(f"estimator {name!r}: allowed {', '.join(ESTIMATOR_NAMES)}")
