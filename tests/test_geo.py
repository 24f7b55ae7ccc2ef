"""agent/geo.py against independent references: Vincenty's geodesic inverse (WGS-84) for
horizontal distances, exact round trips, and the first-order radii-of-curvature formula."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent import geo

HOMES = [geo.DEFAULT_HOME, (47.397742, 8.545594, 488.0), (0.0, 0.0, 0.0), (78.2, 15.6, 10.0)]


def vincenty(lat1, lon1, lat2, lon2):
    """Vincenty (1975) inverse: geodesic distance (m) on WGS-84; written from the textbook."""
    a, f = geo.WGS84_A, geo.WGS84_F
    b = a * (1 - f)
    u1 = math.atan((1 - f) * math.tan(math.radians(lat1)))
    u2 = math.atan((1 - f) * math.tan(math.radians(lat2)))
    lam_0 = math.radians(lon2 - lon1)
    lam = lam_0
    su1, cu1, su2, cu2 = math.sin(u1), math.cos(u1), math.sin(u2), math.cos(u2)
    for _ in range(200):
        sl, cl = math.sin(lam), math.cos(lam)
        ss = math.hypot(cu2 * sl, cu1 * su2 - su1 * cu2 * cl)
        if ss == 0.0:
            return 0.0
        cs = su1 * su2 + cu1 * cu2 * cl
        sig = math.atan2(ss, cs)
        sa = cu1 * cu2 * sl / ss
        c2a = 1 - sa * sa
        c2sm = cs - 2 * su1 * su2 / c2a if c2a != 0 else 0.0
        c = f / 16 * c2a * (4 + f * (4 - 3 * c2a))
        lam_prev = lam
        lam = lam_0 + (1 - c) * f * sa * (sig + c * ss * (c2sm + c * cs * (-1 + 2 * c2sm ** 2)))
        if abs(lam - lam_prev) < 1e-14:
            break
    u_sq = c2a * (a * a - b * b) / (b * b)
    ka = 1 + u_sq / 16384 * (4096 + u_sq * (-768 + u_sq * (320 - 175 * u_sq)))
    kb = u_sq / 1024 * (256 + u_sq * (-128 + u_sq * (74 - 47 * u_sq)))
    ds = kb * ss * (c2sm + kb / 4 * (cs * (-1 + 2 * c2sm ** 2)
                                     - kb / 6 * c2sm * (-3 + 4 * ss ** 2) * (-3 + 4 * c2sm ** 2)))
    return b * ka * (sig - ds)


@pytest.mark.parametrize("home", HOMES)
def test_distance_from_home_matches_vincenty(home):
    rng = np.random.default_rng(1)
    for radius, tol in [(1_000.0, 1e-3), (10_000.0, 0.012), (20_000.0, 0.08)]:
        az = rng.uniform(-np.pi, np.pi, 20)
        ned = np.stack([radius * np.cos(az), radius * np.sin(az), rng.uniform(-500, 0, 20)], -1)
        lat, lon, _ = geo.ned_to_geodetic(ned, home)
        err = [abs(vincenty(home[0], home[1], la, lo) - radius) for la, lo in zip(lat, lon)]
        assert max(err) < tol, (radius, max(err))
        # expected size of the plane's second-order error: r^3 / (3 R^2)
        assert max(err) < 1.5 * radius ** 3 / (3 * 6.36e6 ** 2) + 1e-4


@pytest.mark.parametrize("home", HOMES[:2])
def test_point_to_point_distances_match_vincenty(home):
    rng = np.random.default_rng(2)
    ned = np.concatenate([rng.uniform(-7000, 7000, (30, 2)), np.zeros((30, 1))], axis=1)
    lat, lon, _ = geo.ned_to_geodetic(ned, home)
    worst = 0.0
    for i in range(0, 30, 2):
        d_plane = float(np.hypot(*(ned[i, :2] - ned[i + 1, :2])))
        worst = max(worst, abs(vincenty(lat[i], lon[i], lat[i + 1], lon[i + 1]) - d_plane))
    assert worst < 0.02, worst  # centimetres within ~10 km of home


def test_first_order_shortcut_is_worse_at_10_km():
    """The flat 'radii of curvature at home' formula is metres off where this one is a cm."""
    home = HOMES[1]
    phi = math.radians(home[0])
    m = geo.WGS84_A * (1 - geo.WGS84_E2) / (1 - geo.WGS84_E2 * math.sin(phi) ** 2) ** 1.5
    n = geo.WGS84_A / math.sqrt(1 - geo.WGS84_E2 * math.sin(phi) ** 2)
    north, east = 10_000.0, 10_000.0
    lat_f = home[0] + math.degrees(north / m)
    lon_f = home[1] + math.degrees(east / (n * math.cos(phi)))
    lat, lon, _ = geo.ned_to_geodetic([north, east, 0.0], home)
    r = math.hypot(north, east)
    assert abs(vincenty(home[0], home[1], float(lat), float(lon)) - r) < 0.03  # r = 14.1 km
    assert abs(vincenty(home[0], home[1], lat_f, lon_f) - r) > 1.0
    # ...and both agree to a millimetre for small offsets
    lat_s, lon_s, _ = geo.ned_to_geodetic([30.0, -40.0, 0.0], home)
    assert abs((float(lat_s) - home[0]) * math.pi / 180 * m - 30.0) < 1e-3
    assert abs((float(lon_s) - home[1]) * math.pi / 180 * n * math.cos(phi) + 40.0) < 1e-3


def test_altitude_is_local_level_and_home_maps_to_origin():
    home = HOMES[0]
    lat, lon, alt = geo.ned_to_geodetic(np.array([[0.0, 0.0, 0.0], [9000.0, 3000.0, -120.0]]), home)
    assert lat[0] == pytest.approx(home[0], abs=1e-12) and lon[0] == pytest.approx(home[1], abs=1e-12)
    np.testing.assert_allclose(alt, [home[2], home[2] + 120.0], atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(HOMES), st.floats(-40_000, 40_000), st.floats(-40_000, 40_000),
       st.floats(-3_000, 100))
def test_round_trip_exact(home, n, e, d):
    lat, lon, alt = geo.ned_to_geodetic(np.array([n, e, d]), home)
    back = geo.geodetic_to_ned(lat, lon, alt, home)
    np.testing.assert_allclose(back, [n, e, d], atol=1e-6)


def test_batched_shapes_and_mavlink_scaling():
    home = HOMES[0]
    ned = np.random.default_rng(3).uniform(-2000, 2000, (4, 5, 3))
    lat, lon, alt = geo.ned_to_geodetic(ned, home)
    assert lat.shape == lon.shape == alt.shape == (4, 5)
    assert geo.geodetic_to_ned(lat, lon, alt, home).shape == (4, 5, 3)
    la, lo, am, ra = geo.ned_to_mavlink(ned, home)
    assert la.dtype == np.int64
    np.testing.assert_array_equal(ra, np.rint(-ned[..., 2] * 1e3).astype(np.int64))
    back = geo.mavlink_to_ned(la, lo, am, home)
    assert np.abs(back - ned).max() < 0.02  # degE7 quantisation is ~1.1 cm
