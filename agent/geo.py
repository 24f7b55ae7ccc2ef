"""NED <-> geodetic (WGS-84) around a home point; pure, batched numpy.

Convention ("local level", as autopilots use it): the horizontal NED coordinates (north, east)
are a point on the plane tangent to the WGS-84 ellipsoid at the foot of home, and the geodetic
latitude/longitude are those of the ellipsoid normal through that point; altitude is
``home_alt - down``, so an aircraft flying at constant ``down`` reports constant altitude (no
curvature drop in the vertical, unlike the pure ECEF tangent-plane transform). Horizontal
distances are thus ellipsoid-surface distances, as ArduPilot's Location and GCS maps measure
them (at 500 m altitude the true distance is larger by 500/R = 7.9e-5, ignored here).

Accuracy: distances measured in the plane differ from geodesic distances by about
``r**3 / (3 R**2)`` (0.8 cm at 10 km, 7 cm at 20 km), because the plane is a second-order
approximation of the ellipsoid; the first-order "radii of curvature at home" shortcut is off by
metres at 10 km (its longitude scale is that of home's parallel), see ``tests/test_geo.py``.
The round trip ``geodetic_to_ned(*ned_to_geodetic(x, home), home)`` is exact to micrometres.

Angles are degrees (lat, lon), altitudes metres (MAVLink GLOBAL_POSITION_INT carries degE7 and
mm; scaling is the caller's). ``home`` is ``(lat_deg, lon_deg, alt_m)``.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_B = WGS84_A * (1.0 - WGS84_F)
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
WGS84_EP2 = WGS84_E2 / (1.0 - WGS84_E2)

#: Default home when a scenario gives none (ArduPilot SITL's default location, CMAC).
DEFAULT_HOME = (-35.363261, 149.165230, 584.0)


def geodetic_to_ecef(lat, lon, alt):
    """WGS-84 geodetic (deg, deg, m above the ellipsoid) -> ECEF (..., 3) metres."""
    phi = np.radians(np.asarray(lat, dtype=float))
    lam = np.radians(np.asarray(lon, dtype=float))
    return _ecef(np.sin(phi), np.cos(phi), np.sin(lam), np.cos(lam), np.asarray(alt, dtype=float))


def _ecef(sp, cp, sl, cl, h):
    """ECEF (..., 3) from the sines / cosines of latitude and longitude and the height h."""
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * sp * sp)
    return np.stack(np.broadcast_arrays((n + h) * cp * cl, (n + h) * cp * sl,
                                        (n * (1.0 - WGS84_E2) + h) * sp), axis=-1)


def ecef_to_geodetic(xyz):
    """ECEF (..., 3) -> (lat deg, lon deg, alt m); Bowring's method, 3 fixed iterations
    (micrometre-exact for points within hundreds of km of the surface)."""
    xyz = np.asarray(xyz, dtype=float)
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    p = np.hypot(x, y)
    lam = np.arctan2(y, x)
    beta = np.arctan2(z * WGS84_A, p * WGS84_B)
    for _ in range(3):
        phi = np.arctan2(z + WGS84_EP2 * WGS84_B * np.sin(beta) ** 3,
                         p - WGS84_E2 * WGS84_A * np.cos(beta) ** 3)
        beta = np.arctan2((1.0 - WGS84_F) * np.sin(phi), np.cos(phi))
    sp, cp = np.sin(phi), np.cos(phi)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * sp * sp)
    h = p * cp + (z + WGS84_E2 * n * sp) * sp - n
    return np.degrees(phi), np.degrees(lam), h


def _frame(home):
    """ECEF origin of home and its (north, east, up) unit vectors (cached per home: the arrays
    are shared, read-only)."""
    return _frame_of(*(float(v) for v in home))


@lru_cache(maxsize=64)
def _frame_of(lat0: float, lon0: float, alt0: float):
    phi, lam = np.radians(lat0), np.radians(lon0)
    sp, cp, sl, cl = np.sin(phi), np.cos(phi), np.sin(lam), np.cos(lam)
    north = np.array([-sp * cl, -sp * sl, cp])
    east = np.array([-sl, cl, 0.0])
    up = np.array([cp * cl, cp * sl, sp])
    p0 = geodetic_to_ecef(lat0, lon0, 0.0)
    for a in (north, east, up, p0):
        a.flags.writeable = False
    return p0, north, east, up, alt0


def ned_to_geodetic(ned, home):
    """NED (..., 3) metres around ``home`` -> ``(lat, lon, alt)`` arrays of shape (...)."""
    ned = np.asarray(ned, dtype=float)
    p0, north, east, _, alt0 = _frame(home)
    q = p0 + ned[..., 0:1] * north + ned[..., 1:2] * east
    lat, lon, _ = ecef_to_geodetic(q)
    return lat, lon, alt0 - ned[..., 2]


def geodetic_to_ned(lat, lon, alt, home):
    """Inverse of :func:`ned_to_geodetic`: arrays (...) -> NED (..., 3).

    The ellipsoid normal through (lat, lon) is the straight line ``E(lat, lon, 0) + h u``; it
    meets the tangent plane at ``h = -(E - P0).up / (u.up)`` in closed form.
    """
    lat = np.asarray(lat, dtype=float)
    lon = np.asarray(lon, dtype=float)
    p0, north, east, up, alt0 = _frame(home)
    # E(lat, lon, 0) and the normal u share their sines and cosines
    phi, lam = np.broadcast_arrays(np.radians(lat), np.radians(lon))
    sp, cp, sl, cl = np.sin(phi), np.cos(phi), np.sin(lam), np.cos(lam)
    e0 = _ecef(sp, cp, sl, cl, 0.0)
    u = np.stack((cp * cl, cp * sl, sp), axis=-1)
    rel = e0 - p0
    h = -(rel @ up) / (u @ up)
    q = rel + h[..., None] * u
    down = alt0 - np.asarray(alt, dtype=float)
    return np.stack(np.broadcast_arrays(q @ north, q @ east, down), axis=-1)


def ned_to_mavlink(ned, home):
    """NED (..., 3) -> (lat_e7, lon_e7, alt_mm, relative_alt_mm) int64 arrays, as
    GLOBAL_POSITION_INT carries them (lat/lon degE7, alt MSL mm, relative_alt mm above home)."""
    lat, lon, alt = ned_to_geodetic(ned, home)
    return (np.rint(lat * 1e7).astype(np.int64), np.rint(lon * 1e7).astype(np.int64),
            np.rint(alt * 1e3).astype(np.int64),
            np.rint((alt - float(home[2])) * 1e3).astype(np.int64))


def mavlink_to_ned(lat_e7, lon_e7, alt_mm, home):
    """Inverse of :func:`ned_to_mavlink` for (lat degE7, lon degE7, alt MSL mm)."""
    return geodetic_to_ned(np.asarray(lat_e7, dtype=float) * 1e-7,
                           np.asarray(lon_e7, dtype=float) * 1e-7,
                           np.asarray(alt_mm, dtype=float) * 1e-3, home)
