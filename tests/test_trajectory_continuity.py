"""Continuity guarantees: omega, omega_dot and omega_ddot are continuous across every segment
boundary and ramp knot; omega_dddot is bounded. Chunked evaluation equals one-shot."""

import itertools

import numpy as np
import pytest

from trajectories import Trajectory, names


def _boundaries(traj):
    """Segment and overlay ends, path ramp knots and vibration envelope knots."""
    bounds = set(traj.program.knots.tolist())
    for seg in traj.spec.segments + traj.spec.overlays:
        bounds |= {seg.start_s, seg.end_s}
    for term in traj.program.rotations + traj.program.offsets:
        ramp = getattr(term, "ramp_s", 0.0)
        if ramp:
            bounds |= {term.window.start + ramp, term.window.end - ramp}
        for r in getattr(term, "ramps", ()):
            bounds |= {r.t0, r.t0 + r.duration}
    return sorted(b for b in bounds if 0.0 < b < traj.duration_s)


@pytest.mark.parametrize("name", [n for n in names() if n not in ("static",)])
def test_rate_acceleration_and_jerk_continuous_at_boundaries(name):
    """A jump shows as a one-sided difference that does not shrink with the offset; a
    continuous function's difference shrinks ~linearly (here: by >= 5x for a 10x smaller offset)."""
    traj = Trajectory.from_catalogue(name)
    b = np.array(_boundaries(traj))
    assert len(b) > 0
    steps = []
    for eps in (1e-6, 1e-7):
        lo = traj.evaluate(b - eps, 3).omega
        hi = traj.evaluate(b + eps, 3).omega
        steps.append([np.abs(hi[k] - lo[k]).max(axis=-1) for k in range(4)])
    for k in range(3):
        scale = np.abs(traj.evaluate(b, 3).omega[k]).max() + 1e-9
        big, small = steps[0][k], steps[1][k]
        ok = (small < 1e-9 * scale) | (small < big / 5.0)
        assert np.all(ok), (name, k, b[~ok], big[~ok], small[~ok])
    assert all(np.all(np.isfinite(s[3])) for s in steps)


def test_chunked_iteration_matches_one_shot():
    traj = Trajectory.from_catalogue("sculling-lever-arm")
    chunks = list(traj.iter_motion(rate_hz=200.0, chunk_s=0.37, t_end=2.0))
    whole = traj.motion(0.0, 400, 1.0 / 200.0)
    for a, b in itertools.pairwise(chunks):
        assert a.t[-1] == b.t[0]
    t = np.concatenate([chunks[0].t] + [c.t[1:] for c in chunks[1:]])
    dth = np.concatenate([c.dtheta_b for c in chunks])
    w3 = np.concatenate([chunks[0].omega_dddot_ib_b] + [c.omega_dddot_ib_b[1:] for c in chunks[1:]])
    assert np.array_equal(t, whole.t)
    assert np.allclose(dth, whole.dtheta_b, rtol=1e-14, atol=1e-18)
    assert np.allclose(w3, whole.omega_dddot_ib_b, rtol=1e-12, atol=1e-9)
    assert sum(c.n_intervals for c in chunks) == 400


def test_rejects_times_outside_and_bad_rates():
    traj = Trajectory.from_catalogue("coning")
    with pytest.raises(ValueError, match="outside"):
        traj.evaluate(np.array([traj.duration_s + 1.0]))
    with pytest.raises(ValueError, match="rate_hz"):
        next(traj.iter_motion(rate_hz=-1.0))
    with pytest.raises(ValueError, match="t_end"):
        next(traj.iter_motion(rate_hz=100.0, t_end=1e9))
