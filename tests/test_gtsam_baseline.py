"""The batch smoother against a plain gtsam 4.3 graph of ``CombinedImuFactor`` + ``GPSFactorArm``
+ priors solved by Levenberg-Marquardt (``benchmarks/bench_gtsam_baseline.py``: the record, the
graph, the frames and the modelling differences with their sizes), on 60 s of the flat-Earth
drive at 200 Hz, navigation-grade sensors in model mode without dynamic error (the smoother with
``dynamic_error=None``, ``gyro_errors="none"``), one 2 cm GNSS fix per 1 s keyframe on a 1.2 m
lever arm.

Agreement: ``max |smoother - gtsam| / sigma`` per block (attitude, velocity, position at the 61
keyframes; gyro and accelerometer biases at the last), sigma the smoother's marginal one. The
tolerances follow the modelling differences, largest first:

- ``"plain"`` IMU input, default smoother (coning ``"two-sample"``): below :data:`TOL_PLAIN`.
  Measured 0.19 (attitude; 0.08 accelerometer bias), the same on seeds 0-4 (a deterministic
  modelling difference, not noise): gtsam's tangent preintegration integrates the rotation by
  Euler steps in the tangent space, an ``O(|theta| |omega dt|^2)`` error per sample in the banked
  turns. At the true states, with the record's exact increments, a 1 s rotation increment of this
  input is off by up to 2.0 sigma (whitened by the preintegration covariance), the smoother's by
  3e-4 sigma.
- ``"exact"`` input (the rates that make gtsam's Euler steps land on the exact rotation), default
  smoother: below :data:`TOL_CONING`. Measured 0.042: the smoother's coning/sculling terms of the
  three previous samples, which the plain graph has not (without them the smoother's rotation
  increment at the true states is off by 0.22 sigma).
- ``"exact"`` input, smoother with ``coning="none"`` converged to ``rel_tolerance = 1e-12``: the
  same estimator, below :data:`TOL_SAME`. Measured 0.0010-0.0027 on seeds 0-4: the position step
  ``dR (dtheta x dv) dt / 12`` per sample (0.09 sigma of a 1 s position increment at most), the
  CombinedImuFactor's in-interval bias random walk and gtsam's first-order bias correction.

Marginal sigmas agree within :data:`TOL_SIGMA_RATIO` (measured 0.27%, on the vertical
accelerometer bias: the CombinedImuFactor propagates the bias random walk into the navigation
covariance within each interval, the smoother does not; with a 1e-9 m/s^2/sqrt(s) random walk the
difference vanishes), and the final costs agree. Both solutions are close to the truth. The
comparison can fail: a gravity wrong by 2e-5 m/s^2 (2 ug) or an accelerometer noise density
doubled in the plain graph breaks the ``"exact"`` agreement, the gravity error by the predicted
amount (a vertical specific-force offset the estimate puts into the vertical accelerometer bias,
``b_az(gtsam) = b_az + dg`` for a level body, 0.72 sigma here).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_gtsam_baseline.py"
_spec = importlib.util.spec_from_file_location("bench_gtsam_baseline", _PATH)
assert _spec is not None and _spec.loader is not None
bgb = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("bench_gtsam_baseline", bgb)  # dataclasses look their module up
_spec.loader.exec_module(bgb)

#: max |smoother - gtsam| / sigma for each level of agreement (module docstring).
TOL_PLAIN = 0.3
TOL_CONING = 0.1
TOL_SAME = 0.01
#: |sigma_gtsam / sigma_smoother - 1|, every keyframe and component.
TOL_SIGMA_RATIO = 0.01
#: |chi2_gtsam / chi2_smoother - 1| of the same estimator (measured 2.6e-5).
TOL_CHI2_SAME = 2e-4
#: Estimate-minus-truth over the smoother's reported sigma: largest and RMS per block, both solvers.
TRUTH_MAX_Z, TRUTH_RMS_Z = 5.0, 2.0


def _assert_agrees(ag, tol: float) -> None:
    """Every block's ``max |smoother - gtsam| / sigma`` below ``tol``."""
    worst = {k: round(v[0], 5) for k, v in ag.summary().items()}
    assert all(v < tol for v in worst.values()), f"max |smoother - gtsam| / sigma above {tol}: {worst}"


@pytest.fixture(scope="module")
def rec():
    return bgb.make_record(60.0, rate_hz=200.0, keyframe_s=1.0, gnss_sigma_m=0.02, seed=0)


@pytest.fixture(scope="module")
def kf(rec):
    return bgb.keyframes(rec)


@pytest.fixture(scope="module")
def smoothers(rec):
    """The default K-free smoother and the same estimator as the exact plain graph."""
    return {
        "default": bgb.run_smoother(rec, bgb.smoother_config(rec)),
        "same": bgb.run_smoother(rec, bgb.smoother_config(rec, coning="none", rel_tolerance=1e-12, max_iterations=50)),
    }


@pytest.fixture(scope="module")
def graphs(rec, kf):
    return {inputs: bgb.run_gtsam(rec, kf, inputs) for inputs in ("plain", "exact")}


def test_same_keyframes_and_graph_structure(rec, kf, smoothers, graphs):
    """Both solve on the keyframes every 1 s; the plain graph holds one CombinedImuFactor per
    interval, one GPSFactorArm per keyframe and three priors; the record is K-free."""
    M = len(kf) - 1
    assert M == 60 and rec.imu.K_true.shape == (3, 0)
    for sm in smoothers.values():
        np.testing.assert_array_equal(sm.keyframes, kf)
        assert sm.result.K_hat.shape == (3, 0)
    assert len(rec.measurements) == M + 1
    for gt in graphs.values():
        assert gt.n_factors == M + (M + 1) + 3


@pytest.mark.parametrize(
    "inputs, smoother, tol",
    [
        pytest.param("exact", "same", TOL_SAME, id="exact-input-same-estimator"),
        pytest.param("exact", "default", TOL_CONING, id="exact-input-smoother-coning"),
        pytest.param("plain", "default", TOL_PLAIN, id="plain-input-smoother-coning"),
    ],
)
def test_states_and_biases_agree_in_sigma_units(rec, smoothers, graphs, inputs, smoother, tol):
    """Navigation states at every keyframe and the biases at the last agree with the plain
    graph within the level's tolerance (module docstring)."""
    _assert_agrees(bgb.compare(rec, smoothers[smoother], graphs[inputs]), tol)


def test_marginal_sigmas_and_costs_agree(rec, smoothers, graphs):
    """gtsam's QR marginals mapped to the smoother's tangent equal the smoother's within 1% at every
    keyframe and component, for both inputs; the final chi2 of the same estimator agrees to 2e-4."""
    for inputs in ("plain", "exact"):
        ratio = bgb.compare(rec, smoothers["default"], graphs[inputs]).sigma_ratio
        assert ratio.shape == (len(smoothers["default"].keyframes), 15)
        assert np.max(np.abs(ratio - 1.0)) < TOL_SIGMA_RATIO, (ratio.min(axis=0), ratio.max(axis=0))
    same = smoothers["same"].result.chi2
    assert abs(graphs["exact"].chi2 / same - 1.0) < TOL_CHI2_SAME, (graphs["exact"].chi2, same)


def test_both_solutions_are_close_to_the_truth(rec, smoothers, graphs):
    """Estimate minus truth over the smoother's reported sigma (``nav_sigma`` at the keyframes,
    ``sensor_sigma`` of the biases at the last one, against the turn-on biases plus the
    accelerometer Gauss-Markov state): largest below 5, RMS per block below 2, for both."""
    z = bgb.truth_z(rec, smoothers["default"], graphs["plain"])
    for name, zz in z.items():
        nav, bias = zz[:-1], zz[-1, :6]
        assert np.all(np.isfinite(nav)) and np.all(np.isfinite(bias))
        assert np.abs(nav).max() < TRUTH_MAX_Z and np.abs(bias).max() < TRUTH_MAX_Z, (name, nav.max(), bias)
        rms = np.sqrt(np.mean(nav.reshape(len(nav), 3, 3) ** 2, axis=(0, 2)))  # attitude, velocity, position
        assert np.all(rms < TRUTH_RMS_Z), (name, rms)


def test_wrong_gravity_in_the_plain_graph_fails_the_agreement(rec, kf, smoothers):
    """Gravity 2e-5 m/s^2 too large in the plain graph: the agreement with the same estimator
    fails, by the predicted shift of the vertical accelerometer bias, ``-dg / sigma(b_az)``
    (within 5%)."""
    dg = 2e-5
    gt = bgb.run_gtsam(rec, kf, "exact", gravity_m_per_s2=bgb.GRAVITY_M_PER_S2 + dg, marginals=False)
    ag = bgb.compare(rec, smoothers["same"], gt)
    with pytest.raises(AssertionError, match="above"):
        _assert_agrees(ag, TOL_SAME)
    predicted = -dg / smoothers["same"].result.sensor_sigma["accel_bias_m_per_s2"][2]
    assert abs(ag.z_bias[5] / predicted - 1.0) < 0.05, (ag.z_bias[5], predicted)


def test_doubled_accelerometer_noise_in_the_plain_graph_fails_the_agreement(rec, kf, smoothers):
    """The accelerometer noise density doubled in the plain graph (its velocity and position
    information from the IMU a quarter of the smoother's): the agreement with the same estimator
    fails (measured 0.30 sigma on the velocities; a 10% error already gives 0.022)."""
    gt = bgb.run_gtsam(rec, kf, "exact", vrw_scale=2.0, marginals=False)
    with pytest.raises(AssertionError, match="above"):
        _assert_agrees(bgb.compare(rec, smoothers["same"], gt), TOL_SAME)
