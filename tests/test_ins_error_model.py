"""The linearised INS error model against finite differences of the nonlinear mechanization
equations (an independent computation: no shared code beyond the Earth model)."""

import numpy as np
import pytest

from compensation.ins_error_model import N_NAV, nav_error_matrix, ned_delta, retract_position, sensor_input_matrices
from ins_sim.core import earth as E
from ins_sim.core.metrics import position_error_n
from ins_sim.core.rotations import attitude_error_n, euler_to_dcm, rotvec_to_dcm, skew


def _deriv(earth, C, v, pos, w_b, f_b):
    """Continuous-time mechanization: C' = C[w x] - [w_in x]C, v' = C f - (2 w_ie + w_en) x v + g."""
    w_ie, w_en = earth.omega_ie_n(pos), earth.omega_en_n(pos, v)
    return w_ie + w_en, v, C @ f_b - np.cross(2 * w_ie + w_en, v) + earth.gravity_n(pos), earth.position_rate(pos, v)


def _step(earth, C, v, pos, w_b, f_b, h):
    w_in, _, vdot, pdot = _deriv(earth, C, v, pos, w_b, f_b)
    return rotvec_to_dcm(-h * w_in) @ C @ rotvec_to_dcm(h * w_b), v + h * vdot, pos + h * pdot


def _apply(earth, C, v, pos, e):
    """The estimated state whose error w.r.t. (C, v, pos) is e = [phi, dv, dr]."""
    C_est = rotvec_to_dcm(-e[:3]) @ C
    if isinstance(earth, E.FlatEarth):
        return C_est, v + e[3:6], pos + e[6:9]
    return C_est, v + e[3:6], E.ned_to_lla(e[6:9], pos)


def _error(earth, Ce, ve, pe, Ct, vt, pt):
    return np.concatenate([attitude_error_n(Ce, Ct), ve - vt, position_error_n(pe, pt, earth)])


def _edot(earth, state, e, d_w, d_f, h=1e-2):
    C, v, pos, w_b, f_b = state
    Ce, ve, pe = _apply(earth, C, v, pos, e)
    out = []
    for s in (h, -h):
        t_next = _step(earth, C, v, pos, w_b, f_b, s)
        e_next = _step(earth, Ce, ve, pe, w_b + d_w, f_b + d_f, s)
        out.append(_error(earth, *e_next, *t_next))
    return (out[0] - out[1]) / (2 * h)


STATES = [
    (
        E.WGS84,
        euler_to_dcm(np.array([0.1, -0.05, 2.0])),
        np.array([60.0, -35.0, 2.0]),
        np.array([np.radians(52.0), 0.3, 800.0]),
        np.array([0.02, -0.01, 0.05]),
        np.array([1.5, -0.8, -9.9]),
    ),
    (
        E.WGS84,
        euler_to_dcm(np.array([-0.4, 0.2, -1.0])),
        np.array([-200.0, 150.0, -10.0]),
        np.array([np.radians(-30.0), 2.0, 1e4]),
        np.array([-0.3, 0.2, 0.1]),
        np.array([-3.0, 4.0, -12.0]),
    ),
    (
        E.FlatEarth(9.81),
        euler_to_dcm(np.array([0.3, 0.1, 0.5])),
        np.array([5.0, 1.0, 0.0]),
        np.array([10.0, -5.0, -3.0]),
        np.array([0.1, 0.2, -0.3]),
        np.array([0.0, 0.5, -9.81]),
    ),
]


@pytest.mark.parametrize("k", range(len(STATES)))
def test_error_matrix_columns_match_nonlinear_differences(k):
    earth, C, v, pos, w_b, f_b = STATES[k]
    F = nav_error_matrix(earth, pos, v, C, f_b)
    scales = np.array([1e-4] * 3 + [0.1] * 3 + [100.0] * 3)  # rad, m/s, m (ECEF round-off ~1e-9 m)
    for j in range(N_NAV):
        u = np.zeros(N_NAV)
        u[j] = scales[j]
        col = (_edot(earth, (C, v, pos, w_b, f_b), u, 0, 0) - _edot(earth, (C, v, pos, w_b, f_b), -u, 0, 0)) / 2
        expected = F[:, j] * scales[j]
        # each block of the column to 1e-4 of the largest response (or to round-off)
        tol = 1e-4 * np.abs(col).max() + 1e-15
        assert np.abs(col - expected).max() <= tol, (k, j, col, expected)


def test_sensor_error_inputs_match_nonlinear_differences():
    earth, C, v, pos, w_b, f_b = STATES[0]
    G_g, G_a = sensor_input_matrices(C)
    z = np.zeros(N_NAV)
    base = _edot(earth, (C, v, pos, w_b, f_b), z, 0.0, 0.0)
    dw = np.array([1e-6, -2e-6, 3e-6])
    df = np.array([1e-4, 2e-4, -1e-4])
    assert np.allclose(_edot(earth, (C, v, pos, w_b, f_b), z, dw, 0.0) - base, G_g @ dw, rtol=1e-4, atol=1e-15)
    assert np.allclose(_edot(earth, (C, v, pos, w_b, f_b), z, 0.0, df) - base, G_a @ df, rtol=1e-4, atol=1e-15)
    assert np.allclose(G_g[:3], -C) and np.allclose(skew(np.ones(3)), -skew(np.ones(3)).T)


def test_position_retraction_and_ned_delta_are_the_error_convention():
    """``retract_position`` moves a position by NED metres and ``ned_delta`` measures them back:
    on WGS-84 to second order in ``d/R`` (below 1e-6 m for the metre-level steps of the EKF's
    feedback), agreeing as well with ``position_error_n`` (the metrics' convention, estimate minus
    truth); exactly on the flat Earth; one position or many at once alike."""
    rng = np.random.default_rng(2)
    lat, lon = np.radians(rng.uniform(-60, 60, 4)), np.radians(rng.uniform(-180, 180, 4))
    pos = np.column_stack([lat, lon, rng.uniform(0, 1e3, 4)])
    d = rng.normal(0.0, 1.0, (4, 3))
    moved = retract_position(E.WGS84, pos, d)
    assert np.abs(ned_delta(E.WGS84, moved, pos) - d).max() < 1e-6
    assert np.abs(position_error_n(moved, pos, E.WGS84) - d).max() < 1e-6
    for k in range(4):
        np.testing.assert_array_equal(retract_position(E.WGS84, pos[k], d[k]), moved[k])
    flat = E.FlatEarth()
    assert np.array_equal(ned_delta(flat, retract_position(flat, pos, d), pos), (pos + d) - pos)
