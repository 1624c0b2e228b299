"""Earth model and rotation utilities against published values and closed forms."""

import numpy as np
import pytest

from ins_sim.core import earth as E
from ins_sim.core import rotations as R
from ins_sim.core.nav_state import NavState
from ins_sim.strapdown.mechanization import integrate


def test_wgs84_normal_gravity_published_values():
    # NIMA TR8350.2 table 3.4: equator and pole values, Somigliana's constant k and m.
    assert E.normal_gravity(0.0, 0.0) == pytest.approx(9.7803253359, abs=1e-10)
    assert E.normal_gravity(np.pi / 2, 0.0) == pytest.approx(9.8321849378, abs=1e-9)
    assert E.SOMIGLIANA_K == pytest.approx(0.00193185265241, rel=1e-10)
    assert E.M_RATIO == pytest.approx(0.00344978650684, rel=1e-8)
    # free-air gradient ~ -3.086e-6 s^-2 near the surface
    grad = (E.normal_gravity(np.radians(45.0), 100.0) - E.normal_gravity(np.radians(45.0), 0.0)) / 100.0
    assert grad == pytest.approx(-3.086e-6, rel=2e-3)


def test_radii_and_ecef_closed_forms():
    r_m, r_n = E.principal_radii(np.array([0.0, np.pi / 2]))
    assert r_n[0] == pytest.approx(E.A) and r_m[0] == pytest.approx(E.A * (1 - E.E2))
    assert r_n[1] == pytest.approx(E.A / np.sqrt(1 - E.E2)) and r_m[1] == pytest.approx(r_n[1])
    assert np.allclose(E.lla_to_ecef([0.0, 0.0, 0.0]), [E.A, 0, 0], atol=1e-9)
    assert np.allclose(E.lla_to_ecef([np.pi / 2, 0.3, 0.0]), [0, 0, E.B], atol=1e-9)


def test_ecef_lla_round_trip_from_centre_to_orbit():
    rng = np.random.default_rng(1)
    lla = np.column_stack([rng.uniform(-1.55, 1.55, 500), rng.uniform(-np.pi, np.pi, 500), rng.uniform(-5e3, 4e7, 500)])
    back = E.ecef_to_lla(E.lla_to_ecef(lla))
    assert np.abs(back[:, :2] - lla[:, :2]).max() < 1e-14
    assert np.abs(back[:, 2] - lla[:, 2]).max() < 1e-7  # m, at up to 4e7 m


def test_ned_offsets_match_radii_to_first_order():
    o = np.array([np.radians(40.0), np.radians(10.0), 500.0])
    r_m, r_n = E.principal_radii(o[0])
    p = o + np.array([1e-6, 2e-6, 3.0])
    ned = E.lla_to_ned(p, o)
    assert ned[0] == pytest.approx(1e-6 * (r_m + 500.0), rel=1e-5)
    assert ned[1] == pytest.approx(2e-6 * (r_n + 500.0) * np.cos(o[0]), rel=1e-5)
    assert ned[2] == pytest.approx(-3.0, abs=1e-4)
    assert np.allclose(E.ned_to_lla(ned, o), p, rtol=0, atol=1e-12)


def test_flat_earth_validation_and_rates():
    with pytest.raises(ValueError, match="gravity_m_per_s2"):
        E.FlatEarth(float("nan"))
    with pytest.raises(ValueError, match="allowed values"):
        E.earth_from_name("round")
    f = E.FlatEarth(9.8)
    assert np.all(f.omega_ie_n(np.zeros(3)) == 0) and f.gravity_n(np.zeros((2, 3)))[1, 2] == 9.8


def test_schuler_period_of_the_free_inertial_strapdown():
    """A 1 cm/s north velocity error on a static system at the equator (no Coriolis coupling
    into the east and vertical channels) oscillates with the Schuler period 2 pi sqrt(R_M/g)
    (84.3 min); the period from the zero crossings of v_N over two periods agrees to 1e-6.
    (At 45 deg the unstable vertical channel, fed through Coriolis, shifts it by ~0.5%.)"""
    lat = 0.0
    dt = 0.05
    n = int(2.0 * 5100 / dt)
    w_b = E.WGS84.omega_ie_n(np.array([lat, 0.0, 0.0]))
    f_b = -E.WGS84.gravity_n(np.array([lat, 0.0, 0.0]))
    sol = integrate(
        NavState(0.0, [lat, 0.0, 0.0], [0.01, 0.0, 0.0], np.eye(3)),
        np.tile(w_b * dt, (n, 1)),
        np.tile(f_b * dt, (n, 1)),
        dt,
        E.WGS84,
        "two-sample",
    )
    vn = sol.v_n[:, 0]
    s = np.sign(vn)
    idx = np.nonzero(s[1:] != s[:-1])[0]
    t_cross = sol.t[idx] - vn[idx] * (sol.t[idx + 1] - sol.t[idx]) / (vn[idx + 1] - vn[idx])
    period = 2.0 * np.mean(np.diff(t_cross))
    r_m, _ = E.principal_radii(lat)
    expected = 2 * np.pi * np.sqrt(r_m / E.normal_gravity(lat, 0.0))
    assert len(t_cross) >= 3
    assert period == pytest.approx(expected, rel=1e-6)


def test_rotation_round_trips_and_conventions():
    rng = np.random.default_rng(2)
    rpy = np.column_stack([rng.uniform(-3, 3, 50), rng.uniform(-1.5, 1.5, 50), rng.uniform(-3, 3, 50)])
    C = R.euler_to_dcm(rpy)
    assert np.allclose(np.einsum("nij,nkj->nik", C, C), np.eye(3), atol=1e-15)
    assert np.allclose(R.dcm_to_euler(C), rpy, atol=1e-12)
    assert np.allclose(R.quat_to_dcm(R.dcm_to_quat(C)), C, atol=1e-15)
    phi = rng.normal(size=(50, 3))
    assert np.allclose(R.dcm_to_rotvec(R.rotvec_to_dcm(phi * 0.5)), phi * 0.5, atol=1e-13)
    assert np.allclose(R.quat_to_dcm(R.rotvec_to_quat(phi)), R.rotvec_to_dcm(phi), atol=1e-14)
    tiny = phi * 1e-9  # series branch
    assert np.allclose(R.rotvec_to_dcm(tiny), np.eye(3) + R.skew(tiny), atol=1e-17)
    # z-y-x: a pure yaw of 90 deg maps body x to north-east... east
    assert np.allclose(R.euler_to_dcm([0, 0, np.pi / 2]) @ [1, 0, 0], [0, 1, 0], atol=1e-16)
    # Hamilton product composes like DCMs
    q1, q2 = R.rotvec_to_quat(phi[0]), R.rotvec_to_quat(phi[1])
    assert np.allclose(
        R.quat_to_dcm(R.quat_multiply(q1, q2)), R.rotvec_to_dcm(phi[0]) @ R.rotvec_to_dcm(phi[1]), atol=1e-14
    )
    assert np.allclose(R.vee(R.skew(phi)), phi)


def test_attitude_error_convention():
    """C_est = (I - [phi x]) C_true for a small phi returns phi (the documented phi-angle)."""
    C_true = R.euler_to_dcm([0.3, -0.2, 1.1])
    phi = np.array([1e-5, -2e-5, 3e-5])
    C_est = R.rotvec_to_dcm(-phi) @ C_true
    assert np.allclose(R.attitude_error_n(C_est, C_true), phi, atol=1e-15)
    assert np.allclose(R.attitude_error_n((np.eye(3) - R.skew(phi)) @ C_true, C_true), phi, rtol=1e-4)
