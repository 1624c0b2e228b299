"""EKF consistency over seeds on the shipped scenarios (issue 4 acceptance), with the statistics
of :mod:`ins_sim.experiment.consistency`: per-epoch attitude NEES and per-kind NIS averaged over
seeds against the chi-square band of that average, NEES of the determined K. Reduced in CI
(``lab-calibration``'s quick window, 4 seeds); ``INS_SIM_FULL=1``: 30 seeds, full windows (the
GNSS-aided ``field-isolator`` runs in ``benchmarks/ekf_consistency.py``: 30 seeds of 30 min)."""
from __future__ import annotations

import os

import pytest

from ins_sim.experiment.consistency import run

FULL = os.environ.get("INS_SIM_FULL") == "1"


def _inside(stat: dict) -> bool:
    lo, hi = stat["band"]
    return lo <= stat["mean"] <= hi


@pytest.mark.slow
def test_lab_calibration_is_consistent_over_seeds():
    """No seed diverges; the mean over epochs of the seed-averaged attitude NEES and attitude
    NIS inside their 95% bands and at least 90% of the epochs inside (95% when consistent);
    the NEES of the determined K inside its band, and K1 of the vibrated gyro x determined."""
    s = run("lab-calibration", range(30) if FULL else range(4), quick=not FULL, jobs=2)
    assert not s["failed"], s["failed"]
    for stat in (s["nees_attitude"], s["nis"]["attitude"]):
        assert _inside(stat) and stat["fraction_in_band"] >= 0.9, stat
    k = s["K"]
    assert "K1_x" in k["determined"]
    lo, hi = k["nees_band"]
    assert lo <= k["nees_determined_mean"] <= hi, k
