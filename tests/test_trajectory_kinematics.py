"""The trajectory generator's truth against independent computations.

- Body-rate derivatives against finite differences of the generator's own rate, checking the
  convergence order (error ratio when the step halves) rather than a fixed tolerance.
- Increments against adaptive quadrature (scipy ``quad``) of its rates.
- Velocity, specific force and body rate against finite differences of the position and
  attitude in the Earth-fixed frame (ECEF): a different formulation from the NED/transport
  -rate one the generator uses.
- Classical coning against its closed-form body rate.
- Jets against closed-form derivatives.
"""

from math import factorial

import numpy as np
import pytest
from scipy.integrate import quad_vec

from ins_sim.core import earth as E
from ins_sim.core.rotations import dcm_to_rotvec
from trajectories import Trajectory
from trajectories import jet as J
from trajectories.jet import Jet

TIMES = {
    "benign-manoeuvres": [25.3, 41.7, 77.2, 150.05],
    "sculling-lever-arm": [5.3, 12.71, 60.02],
    "missile": [2.1, 3.3, 6.7, 12.9],
    "field-isolator": [91.3, 105.2, 1500.7],
    "lab-calibration": [10.3, 75.5, 200.2],
    "accel-ramps": [1.005, 1.3, 2.9, 4.61],
    "coning": [5.2, 25.7, 45.1, 70.3],
}


@pytest.fixture(scope="module")
def trajs():
    return {name: Trajectory.from_catalogue(name) for name in TIMES}


def test_jet_matches_closed_form_derivatives():
    t = np.linspace(0.1, 2.0, 7)
    u = Jet.from_derivatives([t**2, 2 * t, 2 * np.ones_like(t), 0 * t, 0 * t])  # u = t^2
    s, _c = J.sin_cos(u)
    # d/dt sin(t^2) = 2t cos(t^2); d2 = 2 cos - 4t^2 sin; d3 = -12 t sin - 8 t^3 cos
    assert np.allclose(s.derivative(1), 2 * t * np.cos(t**2), rtol=1e-13)
    assert np.allclose(s.derivative(2), 2 * np.cos(t**2) - 4 * t**2 * np.sin(t**2), rtol=1e-12)
    assert np.allclose(s.derivative(3), -12 * t * np.sin(t**2) - 8 * t**3 * np.cos(t**2), rtol=1e-12)
    q = (u + 1.0).reciprocal()  # 1/(1+t^2)
    assert np.allclose(q.derivative(1), -2 * t / (1 + t**2) ** 2, rtol=1e-13)
    a = J.arctan(u)  # d/dt atan(t^2) = 2t/(1+t^4)
    assert np.allclose(a.derivative(1), 2 * t / (1 + t**4), rtol=1e-13)
    assert np.allclose(a.derivative(2), (2 - 6 * t**4) / (1 + t**4) ** 2, rtol=1e-12)
    r = J.sqrt(u + 1.0)  # d2/dt2 sqrt(1+t^2) = (1+t^2)^-3/2
    assert np.allclose(r.derivative(2), (1 + t**2) ** -1.5, rtol=1e-12)
    assert factorial(4) * s.c[4] == pytest.approx(s.derivative(4))


@pytest.mark.parametrize("name", list(TIMES))
def test_rate_derivatives_converge_to_finite_differences(trajs, name):
    """Central differences of omega (and of omega_dot) approach the analytic derivatives at
    second order: halving the step cuts the error by ~4 until round-off dominates."""
    traj = trajs[name]
    t = np.array(TIMES[name])
    exact = traj.evaluate(t, omega_order=3).omega
    scale = [max(np.abs(e).max(), 1e-12) for e in exact]
    # steps well inside the asymptotic range of the fastest term (w_max h <= 0.05)
    h0 = min(4e-4, 0.05 / (2 * np.pi * traj.program.f_max_hz(0.0, traj.duration_s)))
    for k in (1, 2, 3):
        errs = []
        for h in (h0, h0 / 2):
            lo = traj.evaluate(t - h, omega_order=3).omega[k - 1]
            hi = traj.evaluate(t + h, omega_order=3).omega[k - 1]
            errs.append(np.abs((hi - lo) / (2 * h) - exact[k]).max() / scale[k])
        # either already at round-off, or converging at second order
        assert errs[1] < 1e-8 or 3.0 < errs[0] / errs[1] < 5.0, (name, k, errs)
        assert errs[1] < 1e-2, (name, k, errs)


@pytest.mark.parametrize(
    "name", ["benign-manoeuvres", "sculling-lever-arm", "field-isolator", "missile", "accel-ramps"]
)
def test_increments_match_adaptive_quadrature(trajs, name):
    traj = trajs[name]
    dt = 0.005
    for t0 in TIMES[name][:2]:
        grid = t0 + dt * np.arange(3)
        dtheta, dv = traj.increments(grid)

        def rates(s):
            tr = traj.evaluate(np.array([s]), 0)
            return np.concatenate([tr.omega[0][0], tr.f_b[0]])

        # relative to the size of the integrand over the interval (cancellation near zero
        # crossings); the floor is the round-off of evaluating the rate itself (quad and a
        # 40-point Gauss rule disagree with each other by ~1e-12 of it on field-isolator)
        tr = traj.evaluate(grid, 0)
        w_scale = dt * np.abs(tr.omega[0]).max()
        f_scale = dt * np.abs(tr.f_b).max()
        for i in range(2):
            ref = quad_vec(rates, grid[i], grid[i + 1], epsabs=1e-18, epsrel=1e-13, norm="max")[0]
            assert np.abs(dtheta[i] - ref[:3]).max() <= 5e-12 * w_scale + 1e-18
            assert np.abs(dv[i] - ref[3:]).max() <= 5e-12 * f_scale


@pytest.mark.parametrize("name", ["benign-manoeuvres", "sculling-lever-arm", "missile", "field-isolator"])
def test_velocity_force_rate_against_ecef_differences(trajs, name):
    """v_n, f_b and omega_ib_b from 4th-order differences of r_e(t) and C_eb(t), with the
    Earth-fixed equations f_e = r_e'' + 2 W x r_e' - g_e, omega_ib = omega_eb + C_be W."""
    traj = trajs[name]
    t = np.array(TIMES[name][:3])
    w_max = 2 * np.pi * traj.program.f_max_hz(0.0, traj.duration_s)
    # positions: 1e-2 s unless the sensor point vibrates (then w h = 0.1); attitude: w h <= 0.1
    h_pos = 1e-2 if not traj.program.offsets else 0.1 / w_max
    h_att = min(1e-2, 0.1 / w_max)
    for h in (h_pos, h_att):
        ts = (t[:, None] + h * np.arange(-2, 3)[None, :]).ravel()
        p = traj.evaluate(ts, 0)
        r = E.lla_to_ecef(p.pos).reshape(len(t), 5, 3)
        r = r - r[:, 2:3]  # difference relative to the centre point: less round-off
        v_e = (-r[:, 4] + 8 * r[:, 3] - 8 * r[:, 1] + r[:, 0]) / (12 * h)
        a_e = (-r[:, 4] + 16 * r[:, 3] - 30 * r[:, 2] + 16 * r[:, 1] - r[:, 0]) / (12 * h * h)
        tr = traj.evaluate(t, 0)
        C_en = E.C_en(tr.pos[:, 0], tr.pos[:, 1])
        W = np.array([0.0, 0.0, E.RATE])
        v_n = np.einsum("nji,nj->ni", C_en, v_e)
        g_e = np.einsum("nij,nj->ni", C_en, E.WGS84.gravity_n(tr.pos))
        C_eb = np.einsum("nij,njk->nik", C_en, tr.C_nb)
        f_b = np.einsum("nji,nj->ni", C_eb, a_e + 2 * np.cross(W, v_e) - g_e)
        Ce = np.einsum("nij,njk->nik", E.C_en(p.pos[:, 0], p.pos[:, 1]), p.C_nb).reshape(len(t), 5, 3, 3)
        # 4th-order central difference of the rotation: rotation vectors over +-h and +-2h
        d1 = dcm_to_rotvec(np.einsum("nji,njk->nik", Ce[:, 1], Ce[:, 3])) / (2 * h)
        d2 = dcm_to_rotvec(np.einsum("nji,njk->nik", Ce[:, 0], Ce[:, 4])) / (4 * h)
        w_eb_mid_frame = (4 * d1 - d2) / 3  # expressed in the body frame at the midpoints (= t)
        w_ib = w_eb_mid_frame + np.einsum("nji,j->ni", C_eb, W)
        wscale = max(np.abs(tr.omega[0]).max(), 1e-4)
        if h == h_pos:
            # 4th-order truncation ~(w h)^4/30 ~ 3e-6 relative, plus ECEF round-off ~1e-9 m / h^2
            ev = np.abs(v_n - tr.v_n).max()
            ef = np.abs(f_b - tr.f_b).max() / np.abs(tr.f_b).max()
            assert ev < 1e-5 and ef < 1e-4, (name, h, ev, ef)
        if h == h_att:
            ew = np.abs(w_ib - tr.omega[0]).max() / wscale
            assert ew < 1e-5, (name, h, ew)


def test_classical_coning_matches_closed_form():
    """C(t) = rot(u(t), a), u = (0, cos Wt, sin Wt): omega = (-2W sin^2(a/2), -W sin a sin Wt, W sin a cos Wt)."""
    traj = Trajectory.from_toml(
        'earth = "flat"\n[[segment]]\nkind = "coning"\nduration_s = 10.0\n'
        "half_angle_deg = 2.0\nfrequency_hz = 3.0\nramp_s = 1.0\n"
    )
    t = np.linspace(1.5, 8.5, 50)
    w = traj.evaluate(t, 1).omega
    a, W = np.radians(2.0), 2 * np.pi * 3.0
    closed = np.stack(
        [np.full_like(t, -2 * W * np.sin(a / 2) ** 2), -W * np.sin(a) * np.sin(W * t), W * np.sin(a) * np.cos(W * t)],
        axis=-1,
    )
    assert np.abs(w[0] - closed).max() < 1e-13
    dclosed = np.stack([0 * t, -(W**2) * np.sin(a) * np.cos(W * t), -(W**2) * np.sin(a) * np.sin(W * t)], axis=-1)
    assert np.abs(w[1] - dclosed).max() < 1e-11


def test_static_flat_and_wgs84_truth():
    flat = Trajectory.from_toml(
        'earth = "flat"\ngravity_m_per_s2 = 9.8\n[[segment]]\nkind = "hold"\nduration_s = 5.0\n'
    )
    tr = flat.evaluate(np.linspace(0, 5, 11))
    assert np.all(tr.omega[0] == 0.0) and np.allclose(tr.f_b, [0, 0, -9.8], atol=1e-15)
    wgs = Trajectory.from_catalogue("static")
    tr = wgs.evaluate(np.array([0.0, 3600.0]))
    lat = np.radians(45.0)
    assert np.allclose(tr.omega[0], [E.RATE * np.cos(lat), 0.0, -E.RATE * np.sin(lat)], atol=1e-18)
    assert np.allclose(tr.f_b, [0.0, 0.0, -E.normal_gravity(lat, 0.0)], atol=1e-13)
    assert np.allclose(tr.pos, [lat, 0.0, 0.0], atol=1e-13)
