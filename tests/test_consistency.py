"""EKF consistency over seeds on the shipped scenarios, with the statistics
of :mod:`ins_sim.app.consistency`: per-epoch attitude NEES and per-kind NIS averaged over
seeds against the chi-square band of that average, NEES of the determined K. Reduced in CI
(4 seeds: ``lab-calibration``'s quick window, the first 300 s of ``field-isolator``);
``INS_SIM_FULL=1``: 30 seeds, full windows (``benchmarks/ekf_consistency.py`` prints the
same statistics)."""

from __future__ import annotations

import functools
import os

import pytest

from ins_sim.app.consistency import run_seeds, summarise

FULL = os.environ.get("INS_SIM_FULL") == "1"


def _inside(stat: dict) -> bool:
    lo, hi = stat["band"]
    return lo <= stat["mean"] <= hi


@functools.cache
def _lab_runs() -> tuple[dict, ...]:
    return tuple(run_seeds("lab-calibration", range(30) if FULL else range(4), quick=not FULL, jobs=2))


def _lab_summary(covariance_scale: float = 1.0) -> dict:
    return summarise(list(_lab_runs()), covariance_scale)


@pytest.mark.slow
def test_lab_calibration_is_consistent_over_seeds():
    """No seed diverges; the mean over epochs of the seed-averaged attitude NEES and attitude
    NIS inside their 95% bands, at least 90% of the NIS epochs inside (95% when consistent);
    the NEES of the determined K inside its band, and K1 of the vibrated gyro x determined."""
    s = _lab_summary()
    assert not s["failed"], s["failed"]
    for stat in (s["nees_attitude"], s["nis"]["attitude"]):
        assert _inside(stat), stat
    assert s["nis"]["attitude"]["fraction_in_band"] >= 0.9, s["nis"]["attitude"]
    _assert_k(s, "K1_x")


@pytest.mark.slow
@pytest.mark.xfail(
    FULL,
    strict=True,
    reason="known limit: at full size (30 seeds, 180 s) the pooled attitude NEES is 2.77 against the band "
    "[2.97, 3.03] of its 20277 effective samples: 8% conservative, the down axis (see the test below)",
)
def test_lab_calibration_pooled_attitude_nees_inside_its_band():
    """The attitude NEES pooled over seeds and epochs (against the band of its effective samples)
    inside its 95% band."""
    stat = _lab_summary()["nees_attitude_pooled"]
    assert _inside(stat), stat


@pytest.mark.slow
@pytest.mark.parametrize("scale", [0.5, 2.0])
def test_a_covariance_off_by_two_fails_the_reduced_nees_check(scale):
    """The same seeds scored as if the filter had reported ``scale P``: the pooled attitude NEES
    (mean over seeds and epochs against the band of its effective samples) leaves its band, so
    the reduced check above can fail."""
    assert not _inside(_lab_summary(scale)["nees_attitude_pooled"])


@pytest.mark.slow
@pytest.mark.xfail(
    FULL,
    strict=True,
    reason="known limit: at full size 88.9% of the 17999 epochs' seed-averaged "
    "attitude NEES inside the 95% band (mean 2.77, inside; 8.6% below, 2.5% above). Per axis over 12 "
    "seeds the down axis is conservative (z^2 0.66-0.71 while the Earth-rate gyro z is not vibrated, "
    "0.93 when it is; north and east 0.91-1.02): the sawtooth remainder of the slowly turning gyro "
    "against the white q^2/12",
)
def test_lab_calibration_attitude_nees_inside_on_90_percent_of_epochs():
    """At least 90% of the epochs' seed-averaged attitude NEES inside its 95% band."""
    stat = _lab_summary()["nees_attitude"]
    assert stat["fraction_in_band"] >= 0.9, stat


def _assert_k(s: dict, *names: str) -> None:
    k = s["K"]
    assert set(names) <= set(k["determined"]), k["determined"]
    lo, hi = k["nees_band"]
    assert lo <= k["nees_determined_mean"] <= hi, k


@pytest.mark.slow
def test_gnss_aided_field_isolator_is_consistent_over_units():
    """field-isolator x10 (GNSS position + velocity at 1 Hz with a lever arm, full gyro matrix),
    a population of units (``unit_population``: the preset's scale factors and misalignments
    drawn per seed, the truth a draw from the filter's priors): no seed diverges; the attitude
    NEES and each NIS inside their 95% bands (mean over epochs) and at least 90% of the epochs
    inside; all three K1 determined and their NEES inside its band. Full size: 30 seeds of
    30 min (``benchmarks/ekf_consistency.py field-isolator-amplified --unit-population``).
    Reduced: the first 300 s (its first minute is conservative: the widened start covariance)."""
    s = summarise(
        run_seeds(
            "field-isolator-amplified",
            range(30) if FULL else range(4),
            unit_population=True,
            jobs=2,
            calibration_s=None if FULL else 300.0,
        )
    )
    assert not s["failed"], s["failed"]
    for stat in (s["nees_attitude"], *s["nis"].values()):
        assert _inside(stat) and stat["fraction_in_band"] >= 0.9, stat
    assert _inside(s["nees_attitude_pooled"]), s["nees_attitude_pooled"]
    assert set(s["nis"]) == {"gnss_position", "gnss_velocity"}
    _assert_k(s, "K1_x", "K1_y", "K1_z")
