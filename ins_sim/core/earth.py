"""Earth models: WGS-84 ellipsoid with normal gravity, and a flat non-rotating Earth.

Both models expose the same interface so that the strapdown integrator and the trajectory
generator are written once:

``position_rate(pos, v_n)``
    time derivative of the position coordinates (``lla`` for WGS-84, ``p_n`` for flat);
``omega_ie_n(pos)``, ``omega_en_n(pos, v_n)``
    Earth rate and transport rate in the local NED frame, rad/s;
``gravity_n(pos)``
    gravity (gravitation plus centrifugal) in NED, m/s^2.

Position conventions: WGS-84 positions are ``lla = (lat rad, lon rad, height m)``; the
flat Earth uses ``p_n = (north m, east m, down m)`` from an arbitrary origin. Arrays carry
time along axis 0 and the 3 components along the last axis.

Sources: NIMA TR8350.2 (WGS-84 constants, Somigliana normal gravity and its height
expansion, eq 4-1 and 4-3); Titterton & Weston, *Strapdown Inertial Navigation Technology*,
2nd ed., section 3.7 (radii of curvature, transport rate).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: WGS-84 semi-major axis, m.
A = 6378137.0
#: WGS-84 flattening.
F = 1.0 / 298.257223563
#: First eccentricity squared.
E2 = F * (2.0 - F)
#: Semi-minor axis, m.
B = A * (1.0 - F)
#: Earth rotation rate, rad/s.
RATE = 7.292115e-5
#: Earth gravitational constant GM, m^3/s^2.
GM = 3.986004418e14
#: Normal gravity at the equator and at the poles, m/s^2 (TR8350.2 table 3.4).
GAMMA_E = 9.7803253359
GAMMA_P = 9.8321849378
#: Somigliana constant k = (b gamma_p - a gamma_e) / (a gamma_e), as published (TR8350.2 eq 4-1).
SOMIGLIANA_K = 0.00193185265241
#: m = omega^2 a^2 b / GM.
M_RATIO = RATE**2 * A**2 * B / GM


def principal_radii(lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Meridian and prime-vertical radii of curvature ``(R_M, R_N)`` in m at latitude ``lat``.

    ``R_N = a / sqrt(1 - e^2 sin^2 lat)``, ``R_M = R_N (1 - e^2) / (1 - e^2 sin^2 lat)``
    (Titterton & Weston eq 3.83-3.84). Heights are not included.
    """
    sin2 = np.sin(lat) ** 2
    w = 1.0 - E2 * sin2
    r_n = A / np.sqrt(w)
    r_m = r_n * (1.0 - E2) / w
    return r_m, r_n


def normal_gravity(lat: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Magnitude of WGS-84 normal gravity at geodetic latitude ``lat`` and height ``h``, m/s^2.

    Somigliana's closed formula on the ellipsoid,
    ``gamma_0 = gamma_e (1 + k sin^2 lat) / sqrt(1 - e^2 sin^2 lat)``,
    times the second-order height expansion (TR8350.2 eq 4-3)
    ``1 - (2/a)(1 + f + m - 2 f sin^2 lat) h + (3/a^2) h^2``.
    The small north component of gravity off the ellipsoid is neglected.
    """
    sin2 = np.sin(lat) ** 2
    gamma0 = GAMMA_E * (1.0 + SOMIGLIANA_K * sin2) / np.sqrt(1.0 - E2 * sin2)
    return gamma0 * (1.0 - 2.0 / A * (1.0 + F + M_RATIO - 2.0 * F * sin2) * h + 3.0 / A**2 * h**2)


def normal_gravity_gradient(lat: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(d gamma / d lat, d gamma / d h)`` of :func:`normal_gravity` (exact derivatives of its formula)."""
    s, c = np.sin(lat), np.cos(lat)
    w = 1.0 - E2 * s**2
    gamma0 = GAMMA_E * (1.0 + SOMIGLIANA_K * s**2) / np.sqrt(w)
    dgamma0 = GAMMA_E * (2.0 * SOMIGLIANA_K * s * c / np.sqrt(w) + (1.0 + SOMIGLIANA_K * s**2) * E2 * s * c / w**1.5)
    height = 1.0 - 2.0 / A * (1.0 + F + M_RATIO - 2.0 * F * s**2) * h + 3.0 / A**2 * h**2
    dheight_dlat = 8.0 * F * s * c * h / A
    dheight_dh = -2.0 / A * (1.0 + F + M_RATIO - 2.0 * F * s**2) + 6.0 * h / A**2
    return dgamma0 * height + gamma0 * dheight_dlat, gamma0 * dheight_dh


def lla_to_ecef(lla: np.ndarray) -> np.ndarray:
    """Geodetic ``(lat, lon, h)`` to ECEF ``(x, y, z)`` in m (Titterton & Weston eq 3.91)."""
    lla = np.asarray(lla, dtype=float)
    lat, lon, h = lla[..., 0], lla[..., 1], lla[..., 2]
    _, r_n = principal_radii(lat)
    cos_lat = np.cos(lat)
    return np.stack(
        [
            (r_n + h) * cos_lat * np.cos(lon),
            (r_n + h) * cos_lat * np.sin(lon),
            (r_n * (1.0 - E2) + h) * np.sin(lat),
        ],
        axis=-1,
    )


def ecef_to_lla(r_e: np.ndarray) -> np.ndarray:
    """ECEF ``(x, y, z)`` in m to geodetic ``(lat, lon, h)``.

    Bowring's initial value refined by Newton iterations on the latitude equation until
    the change is below 1e-15 rad (sub-nanometre), valid from the Earth's centre to orbit.
    """
    r_e = np.asarray(r_e, dtype=float)
    x, y, z = r_e[..., 0], r_e[..., 1], r_e[..., 2]
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    # Bowring's parametric-latitude start.
    ep2 = E2 / (1.0 - E2)
    beta = np.arctan2(z * A, p * B)
    lat = np.arctan2(z + ep2 * B * np.sin(beta) ** 3, p - E2 * A * np.cos(beta) ** 3)
    for _ in range(6):
        _, r_n = principal_radii(lat)
        lat_new = np.arctan2(z + E2 * r_n * np.sin(lat), p)
        done = np.max(np.abs(lat_new - lat), initial=0.0) < 1e-15
        lat = lat_new
        if done:
            break
    _, r_n = principal_radii(lat)
    cos_lat, sin_lat = np.cos(lat), np.sin(lat)
    h = p * cos_lat + z * sin_lat - A**2 / r_n
    return np.stack([lat, lon, h], axis=-1)


def C_en(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """DCM from NED at ``(lat, lon)`` to ECEF: ``r_e = C_en @ r_n`` (Titterton & Weston eq 3.72)."""
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    return np.stack(
        [
            np.stack([-sl * co, -so, -cl * co], axis=-1),
            np.stack([-sl * so, co, -cl * so], axis=-1),
            np.stack([cl, np.zeros_like(cl), -sl], axis=-1),
        ],
        axis=-2,
    )


def lla_to_ned(lla: np.ndarray, lla_origin: np.ndarray) -> np.ndarray:
    """NED coordinates in m of ``lla`` in the tangent frame at ``lla_origin`` (exact, via ECEF)."""
    lla_origin = np.asarray(lla_origin, dtype=float)
    d_e = lla_to_ecef(lla) - lla_to_ecef(lla_origin)
    return d_e @ C_en(lla_origin[0], lla_origin[1])


def ned_to_lla(p_n: np.ndarray, lla_origin: np.ndarray) -> np.ndarray:
    """Inverse of :func:`lla_to_ned`."""
    lla_origin = np.asarray(lla_origin, dtype=float)
    r_e = lla_to_ecef(lla_origin) + np.asarray(p_n, dtype=float) @ C_en(lla_origin[0], lla_origin[1]).T
    return ecef_to_lla(r_e)


def _curvature(pos: np.ndarray, v_n: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(lat, R_M + h, R_N + h, v_n)`` of positions ``lla`` and velocities, as float arrays."""
    pos = np.asarray(pos, dtype=float)
    r_m, r_n = principal_radii(pos[..., 0])
    return pos[..., 0], r_m + pos[..., 2], r_n + pos[..., 2], np.asarray(v_n, dtype=float)


@dataclass(frozen=True)
class Wgs84:
    """Rotating WGS-84 ellipsoid; positions are ``lla`` (rad, rad, m)."""

    kind: str = "wgs84"

    @staticmethod
    def omega_ie_n(pos: np.ndarray) -> np.ndarray:
        """Earth rate in NED: ``[Omega cos lat, 0, -Omega sin lat]``."""
        lat = np.asarray(pos, dtype=float)[..., 0]
        return np.stack([RATE * np.cos(lat), np.zeros_like(lat), -RATE * np.sin(lat)], axis=-1)

    @staticmethod
    def omega_en_n(pos: np.ndarray, v_n: np.ndarray) -> np.ndarray:
        """Transport rate ``[v_E/(R_N+h), -v_N/(R_M+h), -v_E tan(lat)/(R_N+h)]`` (T&W eq 3.87)."""
        lat, rm_h, rn_h, v_n = _curvature(pos, v_n)
        ve = v_n[..., 1]
        return np.stack([ve / rn_h, -v_n[..., 0] / rm_h, -ve * np.tan(lat) / rn_h], axis=-1)

    @staticmethod
    def position_rate(pos: np.ndarray, v_n: np.ndarray) -> np.ndarray:
        """``d(lat, lon, h)/dt = [v_N/(R_M+h), v_E/((R_N+h) cos lat), -v_D]``."""
        lat, rm_h, rn_h, v_n = _curvature(pos, v_n)
        return np.stack([v_n[..., 0] / rm_h, v_n[..., 1] / (rn_h * np.cos(lat)), -v_n[..., 2]], axis=-1)

    @staticmethod
    def gravity_n(pos: np.ndarray) -> np.ndarray:
        """Normal gravity along the local down axis, ``[0, 0, gamma(lat, h)]``."""
        pos = np.asarray(pos, dtype=float)
        g = normal_gravity(pos[..., 0], pos[..., 2])
        z = np.zeros_like(g)
        return np.stack([z, z, g], axis=-1)


@dataclass(frozen=True)
class FlatEarth:
    """Flat, non-rotating Earth with constant gravity; positions are NED metres ``p_n``.

    The setting of gtsam's ``Scenario``/``ScenarioRunner`` and of many textbook examples.
    """

    gravity_m_per_s2: float = 9.81
    kind: str = "flat"

    def __post_init__(self) -> None:
        g = self.gravity_m_per_s2
        if not (np.isfinite(g) and 0.0 <= g <= 100.0):
            raise ValueError(f"FlatEarth.gravity_m_per_s2 = {g!r}: must be finite and in [0, 100]")

    @staticmethod
    def omega_ie_n(pos: np.ndarray) -> np.ndarray:
        """Zero: the flat Earth does not rotate."""
        return np.zeros(np.shape(pos))

    @staticmethod
    def omega_en_n(pos: np.ndarray, v_n: np.ndarray) -> np.ndarray:
        """Zero: the NED frame does not turn as the body moves over a flat Earth."""
        return np.zeros(np.broadcast_shapes(np.shape(pos), np.shape(v_n)))

    @staticmethod
    def position_rate(pos: np.ndarray, v_n: np.ndarray) -> np.ndarray:
        """``d p_n / dt = v_n``."""
        return np.broadcast_to(np.asarray(v_n, dtype=float), np.broadcast_shapes(np.shape(pos), np.shape(v_n))).copy()

    def gravity_n(self, pos: np.ndarray) -> np.ndarray:
        """Constant gravity ``[0, 0, g]``."""
        out = np.zeros(np.shape(pos))
        out[..., 2] = self.gravity_m_per_s2
        return out


EarthModel = Wgs84 | FlatEarth

WGS84 = Wgs84()


def earth_from_name(name: str, gravity_m_per_s2: float = 9.81) -> EarthModel:
    """Earth model by configuration name: ``"wgs84"`` or ``"flat"``."""
    if name == "wgs84":
        return WGS84
    if name == "flat":
        return FlatEarth(gravity_m_per_s2)
    raise ValueError(f"earth = {name!r}: allowed values are 'wgs84' and 'flat'")
