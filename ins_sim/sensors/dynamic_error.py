"""The paper's analytic dynamic-error models of a dithered RLG: regressors x coefficients.

Source: Deng, Wang, Zeng (2017), eq (31)-(45), as restated and checked in
docs/physics.md §2.4 and §3. All quantities are per gyro, in its own
input/output/spin axes ``(i, o, s)``: inputs are ``(N, 3)`` arrays of the case angular
acceleration ``w1 = omega_dot``, jerk ``w2 = omega_ddot`` and snap ``w3 = omega_dddot``
(columns i, o, s).  Three models (``kind``):

``"rigid"`` -- eq (35), rigid dither axis misaligned by ``theta_o, theta_s``::

    dw = K1 w2_i + K2 w2_o + K3 w2_s

``"flexible_printed"`` -- eq (45) exactly as printed (six terms; K2/K6 and K3/K5 share a
regressor)::

    dw = K1 w2_i + K2 w1_s w2_o + K3 w1_o w2_s + K4 w2_o w2_s + K5 w1_o w2_s + K6 w1_s w2_o

``"flexible_corrected"`` -- the exact time derivative of the tilted-axis acceleration
(docs/physics.md §3.3): the K5, K6 terms carry the third derivative::

    dw = K1 w2_i + K2 w1_s w2_o + K3 w1_o w2_s + K4 w2_o w2_s + K5 w1_o w3_s + K6 w1_s w3_o

Units slip and sign convention (docs/physics.md §2.4)
-----------------------------------------------------
The paper's ``J`` is the flexure compliance ``1/omega_nat^2`` (s^2), not an inertia. The sign
is physical: the case acceleration puts the inertial torque ``-J omega_dot`` on the block
(the block lags the case), so the quasi-static deflection is ``theta ~ -omega_dot/omega_nat^2``
and the Sagnac output error is ``theta' ~ -omega_ddot/omega_nat^2``. Hence
``K1 = DITHER_SIGN cos(theta_o) cos(theta_s) / omega_nat^2`` with ``DITHER_SIGN = -1``
(the paper's eq (15) writes ``+J omega_dot``; its K1 has the opposite sign). The same lag
sign applies to the bending of eq (37) (``theta_o = -c_o (w1_o - tau_o w2_o)`` with the
compliance ``c_o > 0``, s^2, the corrected reading of the paper's ``J_o``), with the tilt
angles as right-handed rotations of the dither axis about o and s as in eq (36).

A second slip: eq (34) projects ``w1_i + theta_s w1_o - theta_o w1_s`` but eq (35) gives
``K3 = +J theta_o``. The consistent value, used here, is ``K3 = -K1 theta_o``.

Identifiable parameter sets (docs/physics.md §3.4)
--------------------------------------------------
- rigid: ``(K1, K2, K3)`` itself (three independent regressors).
- flexible_printed: ``(K1, K2+K6, K3+K5, K4)`` on the regressors
  ``(w2_i, w1_s w2_o, w1_o w2_s, w2_o w2_s)``; the 6-column regressor has rank 4.
- flexible_corrected: its six regressors are independent (full column rank) on generic
  motion, but the physics ties the coefficients: ``K3 = K2`` and ``K4 = K5 + K6``. The
  identifiable set used here is the physical one, ``(K1, K2, K5, K6)`` on the four exact
  derivative regressors ``(w2_i, d(w1_o w1_s)/dt, d(w1_o w2_s)/dt, d(w1_s w2_o)/dt)``.

Integrated form
---------------
Every full regressor is written in the basis ``[dP/dt for P in POTENTIALS] + [A, R4]`` with
the potentials ``w1_i, w1_o, w1_s, w1_o w1_s, w1_o w2_s, w1_s w2_o`` and the two
non-derivative terms ``A = w1_s w2_o - w1_o w2_s`` and ``R4 = w2_o w2_s``. The increment over
``[t_k, t_k+1]`` of a derivative term is the exact difference of its potential; ``A`` and
``R4`` are integrated with the end-corrected (Hermite) trapezoid rule
``h/2 (f0 + f1) + h^2/12 (f0' - f1')`` (error ``O(h^5)`` per interval), their derivatives
``A' = w1_s w3_o - w1_o w3_s`` and ``R4' = w3_o w2_s + w2_o w3_s`` being known. For the rigid
and corrected models with tied coefficients the A and R4 weights are exactly zero, so the
integrated error is exactly ``K . Delta(potential)``: bounded, no drift. For the printed
model the quadrature error per interval is about ``(w h)^4 / 720`` relative for a product
term at angular frequency ``w`` (3e-3 for 2 x 20 Hz at 200 Hz); over whole periods of a
periodic motion the end corrections telescope and the trapezoid is exact.

As in the paper, the flexible models leave out the rigid misalignment terms of eq (35).
"""

from __future__ import annotations

import numpy as np

DITHER_SIGN = -1.0
"""Sign of the inertial torque on the dither block and of the bending (block lags case)."""

KINDS = ("rigid", "flexible_printed", "flexible_corrected")

FULL_NAMES = {
    "rigid": ("K1", "K2", "K3"),
    "flexible_printed": ("K1", "K2", "K3", "K4", "K5", "K6"),
    "flexible_corrected": ("K1", "K2", "K3", "K4", "K5", "K6"),
}
IDENTIFIABLE_NAMES = {
    "rigid": ("K1", "K2", "K3"),
    "flexible_printed": ("K1", "K2+K6", "K3+K5", "K4"),
    "flexible_corrected": ("K1", "K2=K3", "K5", "K6"),
}

# Basis columns: 0..5 derivatives of the potentials, 6 = A, 7 = R4.
_N_POT = 6
_N_BASIS = 8
_B = {
    "rigid": np.array(
        [
            [1, 0, 0, 0, 0, 0, 0, 0],  # w2_i = d(w1_i)
            [0, 1, 0, 0, 0, 0, 0, 0],  # w2_o
            [0, 0, 1, 0, 0, 0, 0, 0],  # w2_s
        ],
        dtype=float,
    ),
    "flexible_printed": np.array(
        [
            [1, 0, 0, 0, 0, 0, 0, 0],  # w2_i
            [0, 0, 0, 0.5, 0, 0, 0.5, 0],  # w1_s w2_o = (d(w1_o w1_s) + A)/2
            [0, 0, 0, 0.5, 0, 0, -0.5, 0],  # w1_o w2_s = (d(w1_o w1_s) - A)/2
            [0, 0, 0, 0, 0, 0, 0, 1],  # w2_o w2_s = R4
            [0, 0, 0, 0.5, 0, 0, -0.5, 0],  # K5 on w1_o w2_s (as printed)
            [0, 0, 0, 0.5, 0, 0, 0.5, 0],  # K6 on w1_s w2_o (as printed)
        ],
        dtype=float,
    ),
    "flexible_corrected": np.array(
        [
            [1, 0, 0, 0, 0, 0, 0, 0],
            [0, 0, 0, 0.5, 0, 0, 0.5, 0],
            [0, 0, 0, 0.5, 0, 0, -0.5, 0],
            [0, 0, 0, 0, 0, 0, 0, 1],
            [0, 0, 0, 0, 1, 0, 0, -1],  # w1_o w3_s = d(w1_o w2_s) - R4
            [0, 0, 0, 0, 0, 1, 0, -1],  # w1_s w3_o = d(w1_s w2_o) - R4
        ],
        dtype=float,
    ),
}
# Identifiable -> full coefficient maps (full = T @ identifiable).
_T_ID_TO_FULL = {
    "rigid": np.eye(3),
    # Canonical representative of the printed model: K5 = K6 = 0 (same dw for any split).
    "flexible_printed": np.array(
        [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0]],
        dtype=float,
    ),
    "flexible_corrected": np.array(
        [[1, 0, 0, 0], [0, 1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1], [0, 0, 1, 0], [0, 0, 0, 1]],
        dtype=float,
    ),
}


def _check_kind(kind: str) -> None:
    if kind not in KINDS:
        raise ValueError(f"dynamic error model kind={kind!r} is not one of {KINDS}")


def _as_ios(a: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3) in gyro (i, o, s) axes, got {a.shape}")
    return a


# ---------------------------------------------------------------- coefficients from physics


def rigid_coefficients(natural_frequency_rad_per_s: float, theta_o_rad: float, theta_s_rad: float) -> np.ndarray:
    """Eq (35) with the units slip and the K3 sign fixed: ``(K1, K2, K3)`` in s^2.

    ``K1 = DITHER_SIGN cos(theta_o) cos(theta_s) / omega_nat^2``, ``K2 = K1 theta_s``,
    ``K3 = -K1 theta_o`` (from the projection ``w1_i + theta_s w1_o - theta_o w1_s`` of eq 34).
    """
    if not natural_frequency_rad_per_s > 0:
        raise ValueError(f"natural_frequency_rad_per_s={natural_frequency_rad_per_s} must be > 0")
    k1 = DITHER_SIGN * np.cos(theta_o_rad) * np.cos(theta_s_rad) / natural_frequency_rad_per_s**2
    return np.array([k1, k1 * theta_s_rad, -k1 * theta_o_rad])


def flexible_coefficients(
    natural_frequency_rad_per_s: float,
    compliance_o_s2: float,
    compliance_s_s2: float,
    bending_damping_ratio: float | tuple[float, float],
    bending_natural_frequency_rad_per_s: float | tuple[float, float],
) -> np.ndarray:
    """Eq (45) coefficients ``(K1..K6)`` from physical parameters, units slip fixed.

    Bending (eq 37, 40-41, lag sign): ``theta_o = -c_o (w1_o - tau_o w2_o)``,
    ``theta_s = -c_s (w1_s - tau_s w2_s)``, ``tau = 2 xi1 / omega_bend``, with the compliances
    ``c_o, c_s >= 0`` in s^2 (the paper's ``J_o, J_s``; for a bending mode driven by the
    block's own inertia ``c = 1/omega_bend^2``). The paper has one ``xi1, omega_bend``; a pair
    ``(o, s)`` may be given for each instead. With ``a = DITHER_SIGN/omega_nat^2`` and the
    signed compliances ``k = DITHER_SIGN c``, the exact derivative of
    ``w1_i + theta_s w1_o - theta_o w1_s`` (docs/physics.md §3.3) gives::

        K1 = a, K2 = K3 = a (k_s - k_o), K5 = -a k_s tau_s, K6 = a k_o tau_o, K4 = K5 + K6

    These are the paper's formulas (eq 45 "where" clause) with ``J -> a`` and
    ``J_o, J_s -> k_o, k_s``; the same numbers serve the printed and the corrected form (they
    differ only in the K5, K6 regressors). K4 is computed as ``K5 + K6`` so that the tie
    holds exactly in floating point.
    """
    xi_o, xi_s = np.broadcast_to(np.asarray(bending_damping_ratio, dtype=float), (2,))
    wb_o, wb_s = np.broadcast_to(np.asarray(bending_natural_frequency_rad_per_s, dtype=float), (2,))
    checks = (
        ("natural_frequency_rad_per_s", natural_frequency_rad_per_s, 0.0, False),
        ("bending_natural_frequency_rad_per_s (o)", wb_o, 0.0, False),
        ("bending_natural_frequency_rad_per_s (s)", wb_s, 0.0, False),
        ("compliance_o_s2", compliance_o_s2, 0.0, True),
        ("compliance_s_s2", compliance_s_s2, 0.0, True),
        ("bending_damping_ratio (o)", xi_o, 0.0, True),
        ("bending_damping_ratio (s)", xi_s, 0.0, True),
    )
    for name, val, lo, inclusive in checks:
        if not (val >= lo if inclusive else val > lo) or not np.isfinite(val):
            raise ValueError(f"{name}={val} must be {'>=' if inclusive else '>'} {lo} and finite")
    a = DITHER_SIGN / natural_frequency_rad_per_s**2
    kap_o = DITHER_SIGN * compliance_o_s2
    kap_s = DITHER_SIGN * compliance_s_s2
    tau_o = 2.0 * xi_o / wb_o
    tau_s = 2.0 * xi_s / wb_s
    k2 = a * (kap_s - kap_o)
    k5 = -a * kap_s * tau_s
    k6 = a * kap_o * tau_o
    return np.array([a, k2, k2, k5 + k6, k5, k6])


# ------------------------------------------------------------------- identifiable mapping


def to_identifiable(kind: str, K_full: np.ndarray) -> np.ndarray:
    """Full coefficients -> the identifiable set (see module docstring).

    For ``flexible_corrected`` the full coefficients must satisfy the physical ties
    ``K3 = K2`` and ``K4 = K5 + K6`` (relative 1e-12), otherwise ValueError: an untied
    corrected model is outside the identifiable family used here.
    """
    _check_kind(kind)
    K = np.asarray(K_full, dtype=float)
    if K.shape != (len(FULL_NAMES[kind]),):
        raise ValueError(f"K_full for {kind!r} must have shape ({len(FULL_NAMES[kind])},), got {K.shape}")
    if kind == "rigid":
        return K.copy()
    if kind == "flexible_printed":
        return np.array([K[0], K[1] + K[5], K[2] + K[4], K[3]])
    scale = max(np.max(np.abs(K[1:])), np.finfo(float).tiny)
    if abs(K[2] - K[1]) > 1e-12 * scale or abs(K[3] - K[4] - K[5]) > 1e-12 * scale:
        raise ValueError(
            f"flexible_corrected coefficients K={K.tolist()} violate the physical ties "
            "K3 = K2 and K4 = K5 + K6 (allowed deviation 1e-12 relative)"
        )
    return np.array([K[0], K[1], K[4], K[5]])


def from_identifiable(kind: str, K_id: np.ndarray) -> np.ndarray:
    """Identifiable set -> full coefficients giving the same ``dw`` for every motion.

    For ``flexible_printed`` the split is not unique; the representative returned has
    ``K5 = K6 = 0`` (the sums sit in K2 and K3).
    """
    _check_kind(kind)
    K_id = np.asarray(K_id, dtype=float)
    T = _T_ID_TO_FULL[kind]
    if K_id.shape != (T.shape[1],):
        raise ValueError(f"K_id for {kind!r} must have shape ({T.shape[1]},), got {K_id.shape}")
    if kind == "flexible_corrected":  # explicit, so that K4 == fl(K5 + K6) exactly
        k1, k2, k5, k6 = K_id
        return np.array([k1, k2, k2, k5 + k6, k5, k6])
    return T @ K_id


# ------------------------------------------------------------------------------ regressors


def _basis_rate(w1: np.ndarray, w2: np.ndarray, w3: np.ndarray) -> list[np.ndarray]:
    """The eight basis signals at the grid points (derivatives of potentials, A, R4)."""
    return [
        w2[:, 0],
        w2[:, 1],
        w2[:, 2],
        w2[:, 1] * w1[:, 2] + w1[:, 1] * w2[:, 2],  # d(w1_o w1_s)
        w2[:, 1] * w2[:, 2] + w1[:, 1] * w3[:, 2],  # d(w1_o w2_s)
        w2[:, 2] * w2[:, 1] + w1[:, 2] * w3[:, 1],  # d(w1_s w2_o)
        w1[:, 2] * w2[:, 1] - w1[:, 1] * w2[:, 2],  # A
        w2[:, 1] * w2[:, 2],  # R4
    ]


def _potential(c: int, w1: np.ndarray, w2: np.ndarray | None) -> np.ndarray:
    """Potential ``c`` (0..5): w1_i, w1_o, w1_s, w1_o w1_s, w1_o w2_s, w1_s w2_o."""
    if c < 3:
        return w1[:, c]
    if c == 3:
        return w1[:, 1] * w1[:, 2]
    assert w2 is not None, "potentials 4 and 5 need the second derivative"
    if c == 4:
        return w1[:, 1] * w2[:, 2]
    return w1[:, 2] * w2[:, 1]


def _hermite(f: np.ndarray, fdot: np.ndarray, dt: float) -> np.ndarray:
    """End-corrected trapezoid ``h/2 (f0+f1) + h^2/12 (f0'-f1')`` over each interval."""
    return 0.5 * dt * (f[:-1] + f[1:]) + (dt * dt / 12.0) * (fdot[:-1] - fdot[1:])


def _basis_increment(c: int, w1: np.ndarray, w2: np.ndarray | None, w3: np.ndarray | None, dt: float) -> np.ndarray:
    """Interval integral of basis column ``c`` (exact difference, or Hermite for A and R4)."""
    if c < _N_POT:
        p = _potential(c, w1, w2)
        return p[1:] - p[:-1]
    assert w2 is not None and w3 is not None, "the A and R4 terms need the second and third derivatives"
    if c == 6:
        a = w1[:, 2] * w2[:, 1] - w1[:, 1] * w2[:, 2]
        adot = w1[:, 2] * w3[:, 1] - w1[:, 1] * w3[:, 2]
        return _hermite(a, adot, dt)
    r4 = w2[:, 1] * w2[:, 2]
    r4dot = w3[:, 1] * w2[:, 2] + w2[:, 1] * w3[:, 2]
    return _hermite(r4, r4dot, dt)


def needed_derivatives(kind: str, K_full: np.ndarray) -> int:
    """Highest derivative order of omega (1, 2 or 3) that :func:`increment_error` reads."""
    wts = basis_weights(kind, K_full)
    if np.any(wts[6:] != 0):
        return 3
    if np.any(wts[4:6] != 0):
        return 2
    return 1


def regressors(kind: str, w1: np.ndarray, w2: np.ndarray, w3: np.ndarray) -> np.ndarray:
    """Full regressor matrix ``(N, 3 or 6)`` at the grid points, columns as ``FULL_NAMES``."""
    _check_kind(kind)
    w1, w2, w3 = _as_ios(w1, "w1"), _as_ios(w2, "w2"), _as_ios(w3, "w3")
    basis = np.stack(_basis_rate(w1, w2, w3), axis=1)
    return basis @ _B[kind].T


def identifiable_regressors(kind: str, w1: np.ndarray, w2: np.ndarray, w3: np.ndarray) -> np.ndarray:
    """Regressors of the identifiable set at the grid points, columns as ``IDENTIFIABLE_NAMES``."""
    return regressors(kind, w1, w2, w3) @ _T_ID_TO_FULL[kind]


def increment_regressors(kind: str, w1: np.ndarray, w2: np.ndarray, w3: np.ndarray, dt: float) -> np.ndarray:
    """Interval integrals of the full regressors, ``(N-1, ncols)`` (exact or Hermite, see top)."""
    _check_kind(kind)
    w1, w2, w3 = _as_ios(w1, "w1"), _as_ios(w2, "w2"), _as_ios(w3, "w3")
    B = _B[kind]
    out = np.zeros((len(w1) - 1, B.shape[0]))
    for c in range(_N_BASIS):
        if np.any(B[:, c] != 0):
            out += np.outer(_basis_increment(c, w1, w2, w3, dt), B[:, c])
    return out


def identifiable_increment_regressors(kind: str, w1, w2, w3, dt: float) -> np.ndarray:
    """Interval integrals of the identifiable regressors, ``(N-1, n_id)``."""
    return increment_regressors(kind, w1, w2, w3, dt) @ _T_ID_TO_FULL[kind]


# ---------------------------------------------------------------------------- the error


def rate_error(kind: str, K_full: np.ndarray, w1: np.ndarray, w2: np.ndarray, w3: np.ndarray) -> np.ndarray:
    """Output-rate error ``dw(t)`` (rad/s) at the grid points, ``(N,)``."""
    return regressors(kind, w1, w2, w3) @ np.asarray(K_full, dtype=float)


def basis_weights(kind: str, K_full: np.ndarray) -> np.ndarray:
    """Weights of the eight basis signals, ``B^T K``: potentials first, then A and R4."""
    _check_kind(kind)
    K = np.asarray(K_full, dtype=float)
    if K.shape != (len(FULL_NAMES[kind]),):
        raise ValueError(f"K_full for {kind!r} must have shape ({len(FULL_NAMES[kind])},), got {K.shape}")
    B = _B[kind]
    # Explicit sums (no BLAS), last coefficient first, so that with the ties K3 = K2 and
    # K4 = fl(K5 + K6) the weights of A and R4 come out exactly zero: -K6 - K5 + K4 = 0.
    w = np.zeros(_N_BASIS)
    for c in range(_N_BASIS):
        for j in reversed(range(B.shape[0])):
            if B[j, c] != 0:
                w[c] += B[j, c] * K[j]
    return w


def increment_error(
    kind: str, K_full: np.ndarray, w1: np.ndarray, w2: np.ndarray, w3: np.ndarray, dt: float
) -> np.ndarray:
    """Integrated error over each interval (rad), ``(N-1,)``.

    ``sum_c weight_c * integral(basis_c)``: the potential terms are exact differences; the A
    and R4 terms (present only in the printed model, or an untied corrected one) use the
    Hermite trapezoid. Uses only the two end points of each interval, so it is independent
    of how a record is cut into chunks. ``w2``/``w3`` may be None when the model does not
    read them (see :func:`needed_derivatives`).
    """
    wts = basis_weights(kind, K_full)
    order = needed_derivatives(kind, K_full)
    w1_ios = _as_ios(w1, "w1")
    w2_ios = _as_ios(w2, "w2") if order >= 2 else None
    w3_ios = _as_ios(w3, "w3") if order >= 3 else None
    out = np.zeros(len(w1_ios) - 1)
    for c in range(_N_BASIS):
        if wts[c] != 0.0:
            out += wts[c] * _basis_increment(c, w1_ios, w2_ios, w3_ios, dt)
    return out
