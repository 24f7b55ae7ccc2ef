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

The per-point conversions are compiled row functions (agent/jit.py), the same for the world's
fixes, the agents' own and peer positions and the tools: :func:`ned_to_geo_row` and
:func:`geo_to_ned_row`; the array functions loop them over the points.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from .jit import njit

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


@njit
def ecef_to_geo_row(x, y, z):
    """One ECEF point -> (lat deg, lon deg, alt m); Bowring's method, 3 fixed iterations
    (micrometre-exact for points within hundreds of km of the surface)."""
    p = math.hypot(x, y)
    lam = math.atan2(y, x)
    beta = math.atan2(z * WGS84_A, p * WGS84_B)
    phi = beta
    for _ in range(3):
        phi = math.atan2(z + WGS84_EP2 * WGS84_B * math.sin(beta) ** 3,
                         p - WGS84_E2 * WGS84_A * math.cos(beta) ** 3)
        beta = math.atan2((1.0 - WGS84_F) * math.sin(phi), math.cos(phi))
    sp, cp = math.sin(phi), math.cos(phi)
    n = WGS84_A / math.sqrt(1.0 - WGS84_E2 * sp * sp)
    h = p * cp + (z + WGS84_E2 * n * sp) * sp - n
    return math.degrees(phi), math.degrees(lam), h


@njit
def _ecef_to_geo_all(xyz, out):
    for i in range(xyz.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = ecef_to_geo_row(xyz[i, 0], xyz[i, 1], xyz[i, 2])


def ecef_to_geodetic(xyz):
    """ECEF (..., 3) -> (lat deg, lon deg, alt m) arrays (...) (:func:`ecef_to_geo_row`)."""
    xyz = np.asarray(xyz, dtype=float)
    flat = np.ascontiguousarray(xyz.reshape(-1, 3))
    out = np.empty((flat.shape[0], 3))
    _ecef_to_geo_all(flat, out)
    shape = xyz.shape[:-1]
    return out[:, 0].reshape(shape), out[:, 1].reshape(shape), out[:, 2].reshape(shape)


def home_frame(home):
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
    return p0, north, east, up, float(alt0)


@njit
def ned_to_geo_row(n, e, d, p0, north, east, alt0):
    """One NED point around home (frame ``p0, north, east, alt0`` of :func:`home_frame`) ->
    (lat, lon, alt): the tangent-plane point ``p0 + n north + e east``, its geodetic
    latitude / longitude, and ``alt0 - d``."""
    qx = p0[0] + n * north[0] + e * east[0]
    qy = p0[1] + n * north[1] + e * east[1]
    qz = p0[2] + n * north[2] + e * east[2]
    lat, lon, _ = ecef_to_geo_row(qx, qy, qz)
    return lat, lon, alt0 - d


@njit
def geo_to_ned_row(lat, lon, alt, p0, north, east, up, alt0):
    """One geodetic point -> NED around home (inverse of :func:`ned_to_geo_row`).

    The ellipsoid normal through (lat, lon) is the straight line ``E(lat, lon, 0) + h u``; it
    meets the tangent plane at ``h = -(E - P0).up / (u.up)`` in closed form.
    """
    phi, lam = math.radians(lat), math.radians(lon)
    sp, cp, sl, cl = math.sin(phi), math.cos(phi), math.sin(lam), math.cos(lam)
    nn = WGS84_A / math.sqrt(1.0 - WGS84_E2 * sp * sp)           # E(lat, lon, 0) - P0
    rx, ry, rz = nn * cp * cl - p0[0], nn * cp * sl - p0[1], nn * (1.0 - WGS84_E2) * sp - p0[2]
    ux, uy, uz = cp * cl, cp * sl, sp                            # the normal u
    h = -(rx * up[0] + ry * up[1] + rz * up[2]) / (ux * up[0] + uy * up[1] + uz * up[2])
    qx, qy, qz = rx + h * ux, ry + h * uy, rz + h * uz
    return (qx * north[0] + qy * north[1] + qz * north[2], qx * east[0] + qy * east[1] + qz * east[2],
            alt0 - alt)


@njit
def _ned_to_geo_all(ned, p0, north, east, alt0, out):
    for i in range(ned.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = ned_to_geo_row(ned[i, 0], ned[i, 1], ned[i, 2], p0, north, east, alt0)


@njit
def _geo_to_ned_all(geo, p0, north, east, up, alt0, out):
    for i in range(geo.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = geo_to_ned_row(geo[i, 0], geo[i, 1], geo[i, 2], p0, north, east, up, alt0)


def ned_to_geodetic(ned, home):
    """NED (..., 3) metres around ``home`` -> ``(lat, lon, alt)`` arrays of shape (...)."""
    ned = np.asarray(ned, dtype=float)
    p0, north, east, _, alt0 = home_frame(home)
    flat = np.ascontiguousarray(ned.reshape(-1, 3))
    out = np.empty((flat.shape[0], 3))
    _ned_to_geo_all(flat, p0, north, east, alt0, out)
    shape = ned.shape[:-1]
    return out[:, 0].reshape(shape), out[:, 1].reshape(shape), out[:, 2].reshape(shape)


def geodetic_to_ned(lat, lon, alt, home):
    """Inverse of :func:`ned_to_geodetic`: arrays (...) -> NED (..., 3) (:func:`geo_to_ned_row`)."""
    lat, lon, alt = np.broadcast_arrays(np.asarray(lat, dtype=float), np.asarray(lon, dtype=float),
                                        np.asarray(alt, dtype=float))
    p0, north, east, up, alt0 = home_frame(home)
    geo = np.ascontiguousarray(np.stack([lat.ravel(), lon.ravel(), alt.ravel()], axis=-1))
    out = np.empty((geo.shape[0], 3))
    _geo_to_ned_all(geo, p0, north, east, up, alt0, out)
    return out.reshape(lat.shape + (3,))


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
