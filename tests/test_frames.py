"""The canonical frame (local ENU about a geodetic origin), NED/ENU helpers, and the geofence's two forms."""

from __future__ import annotations

import math

import numpy as np
import pymap3d
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from hail import Frame, Geodetic, Geofence, Vec3
from hail.frames import enu_to_ned, ned_to_enu, yaw_ned_to_enu_deg

# Origins anywhere but the immediate poles (where "east" degenerates), from the Dead Sea to high plateaus.
lats = st.floats(-85.0, 85.0)
lons = st.floats(-180.0, 180.0)
alts = st.floats(-430.0, 6000.0)
origins = st.builds(Geodetic, lats, lons, alts)
offsets_m = st.floats(-40_000.0, 40_000.0)  # tens of km
ups_m = st.floats(-400.0, 12_000.0)


def ecef(p) -> np.ndarray:
    return np.array(pymap3d.geodetic2ecef(p[0], p[1], p[2]), dtype=float)


def ecef_distance_m(p, q) -> float:
    """Distance in metres between two geodetic points (robust to longitude wrap-around)."""
    return float(np.linalg.norm(ecef(p) - ecef(q)))


# -- geodetic <-> ENU ------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(origins, st.floats(-0.35, 0.35), st.floats(-0.35, 0.35), ups_m)
def test_geodetic_enu_geodetic_round_trip_is_millimetre_exact(origin, dlat, dlon, alt_m):
    frame = Frame(origin)
    point = Geodetic(origin.lat_deg + dlat, origin.lon_deg + dlon, alt_m)
    enu = frame.to_enu(point)
    back = frame.to_geodetic(enu)
    assert isinstance(enu, Vec3) and isinstance(back, Geodetic)
    assert all(isinstance(c, float) for c in (*enu, *back))
    assert ecef_distance_m(point, back) < 1e-3
    assert back.alt_m == pytest.approx(alt_m, abs=1e-3)


@settings(max_examples=300, deadline=None)
@given(origins, offsets_m, offsets_m, ups_m)
def test_enu_geodetic_enu_round_trip_is_millimetre_exact(origin, east_m, north_m, up_m):
    frame = Frame(origin)
    p = Vec3(east_m, north_m, up_m)
    back = frame.to_enu(frame.to_geodetic(p))
    assert back.dist(p) < 1e-3


@settings(max_examples=200, deadline=None)
@given(origins, offsets_m, offsets_m, ups_m)
def test_frame_agrees_with_pymap3d_and_is_an_isometry(origin, east_m, north_m, up_m):
    frame = Frame(origin)
    lat, lon, alt = pymap3d.enu2geodetic(east_m, north_m, up_m, *origin)
    g = frame.to_geodetic(Vec3(east_m, north_m, up_m))
    assert ecef_distance_m(g, (lat, lon, alt)) < 1e-6
    e, n, u = pymap3d.geodetic2enu(lat, lon, alt, *origin)
    assert frame.to_enu((lat, lon, alt)) == pytest.approx((e, n, u), abs=1e-6)
    # ENU is a rotation of ECEF about the origin: distances are preserved, independently of pymap3d's enu code.
    assert np.linalg.norm([east_m, north_m, up_m]) == pytest.approx(
        np.linalg.norm(ecef((lat, lon, alt)) - ecef(origin)), abs=1e-4)


@pytest.mark.parametrize("origin", [Geodetic(-35.363261, 149.165230, 584.0), Geodetic(47.4, 8.5, 400.0),
                                    Geodetic(0.0, -179.9999, 0.0)])
def test_axes_are_east_north_up(origin):
    frame = Frame(origin)
    north = frame.to_enu((origin.lat_deg + 0.001, origin.lon_deg, origin.alt_m))
    east = frame.to_enu((origin.lat_deg, origin.lon_deg + 0.001, origin.alt_m))
    up = frame.to_enu((origin.lat_deg, origin.lon_deg, origin.alt_m + 25.0))
    assert 100 < north.y < 120 and abs(north.x) < 1e-6  # ~111 m per millidegree of latitude
    assert east.x > 50 and abs(east.y) < 1e-3
    assert up == pytest.approx((0.0, 0.0, 25.0), abs=1e-6)
    assert frame.to_enu(origin) == pytest.approx((0, 0, 0), abs=1e-9)
    assert frame.to_geodetic(Vec3()) == pytest.approx(tuple(origin), abs=1e-9)


def test_origin_altitude_is_z_zero():
    frame = Frame(Geodetic(10.0, 20.0, 584.0))
    g = frame.to_geodetic(Vec3(0, 0, 10))
    assert g.alt_m == pytest.approx(594.0, abs=1e-6)
    assert frame.to_enu((10.0, 20.0, 0.0)).z == pytest.approx(-584.0, abs=1e-6)


# -- NED <-> ENU -----------------------------------------------------------------


def test_ned_to_enu_swaps_and_flips():
    assert ned_to_enu((1.0, 2.0, 3.0)) == Vec3(2.0, 1.0, -3.0)
    assert isinstance(ned_to_enu((1, 2, 3)), Vec3)
    assert enu_to_ned(Vec3(2.0, 1.0, -3.0)) == (1.0, 2.0, 3.0)
    # A vehicle 5 m north, 1 m east, 10 m below the NED origin (i.e. down) is 10 m down in ENU too.
    assert ned_to_enu((5.0, 1.0, 10.0)) == Vec3(1.0, 5.0, -10.0)


@given(st.tuples(*(st.floats(-1e6, 1e6),) * 3))
def test_ned_enu_round_trip(v):
    assert tuple(enu_to_ned(ned_to_enu(v))) == v
    assert tuple(ned_to_enu(enu_to_ned(v))) == v


@pytest.mark.parametrize("ned_deg, enu_deg", [(0, 90), (90, 0), (180, -90), (270, -180), (-90, -180),
                                              (45, 45), (135, -45), (360 + 30, 60), (-720, 90)])
def test_yaw_ned_to_enu_known_values(ned_deg, enu_deg):
    assert yaw_ned_to_enu_deg(ned_deg) == pytest.approx(enu_deg)


@given(st.floats(-1080.0, 1080.0))
def test_yaw_conversion_matches_vector_conversion(heading_ned_deg):
    yaw = yaw_ned_to_enu_deg(heading_ned_deg)
    assert -180.0 <= yaw < 180.0
    h = math.radians(heading_ned_deg)
    e, n, _ = ned_to_enu((math.cos(h), math.sin(h), 0.0))  # unit heading vector, NED -> ENU
    y = math.radians(yaw)
    assert (math.cos(y), math.sin(y)) == pytest.approx((e, n), abs=1e-9)


# -- the geofence in geodetic and local form ---------------------------------------


def _star_polygon(scale_m, radii, phase, jitter):
    """A simple (possibly concave) polygon: vertices at increasing angles around the origin."""
    k = len(radii)
    pts = []
    for i, (r, j) in enumerate(zip(radii, jitter)):
        a = phase + 2 * math.pi * (i + 0.4 * j) / k
        pts.append((scale_m * r * math.cos(a), scale_m * r * math.sin(a)))
    return tuple(pts)


def _dist_to_boundary(x, y, poly):
    best = math.inf
    n = len(poly)
    for i in range(n):
        (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % n]
        dx, dy = x2 - x1, y2 - y1
        t = max(0.0, min(1.0, ((x - x1) * dx + (y - y1) * dy) / (dx * dx + dy * dy)))
        best = min(best, math.hypot(x - (x1 + t * dx), y - (y1 + t * dy)))
    return best


MARGIN_M = 0.5  # the two forms differ by ~d^3 / (2 R^2): 0.1 m at 20 km


@settings(max_examples=100, deadline=None)
@given(
    origins,
    st.floats(50.0, 20_000.0),
    st.lists(st.floats(0.3, 1.0), min_size=3, max_size=9).flatmap(
        lambda r: st.tuples(st.just(r), st.lists(st.floats(-1, 1), min_size=len(r), max_size=len(r)))),
    st.floats(0, 2 * math.pi),
    st.lists(st.tuples(st.floats(-1.3, 1.3), st.floats(-1.3, 1.3), st.floats(-150.0, 650.0)), min_size=10,
             max_size=25),
)
def test_geodetic_and_local_geofence_agree_on_containment(origin, scale_m, radii_jitter, phase, samples):
    radii, jitter = radii_jitter
    poly = _star_polygon(scale_m, radii, phase, jitter)
    frame = Frame(origin)
    # The same polygon as a user would write it in degrees (pymap3d directly, not through Frame).
    poly_deg = [pymap3d.enu2geodetic(x, y, 0.0, *origin)[:2] for x, y in poly]
    geo = Geofence.from_geodetic(frame, poly_deg, -50.0, 500.0)
    local = Geofence(poly, -50.0, 500.0)
    assert len(geo.polygon) == len(poly)
    for (x, y), (gx, gy) in zip(poly, geo.polygon):
        assert math.hypot(gx - x, gy - y) < MARGIN_M / 2
    checked = 0
    for fx, fy, z in samples:
        x, y = fx * scale_m, fy * scale_m
        if _dist_to_boundary(x, y, poly) < MARGIN_M or min(abs(z + 50.0), abs(z - 500.0)) < MARGIN_M:
            continue
        p = Vec3(x, y, z)
        expected = local.contains(p)
        assert geo.contains(p) == expected, (p, poly)
        point_deg = pymap3d.enu2geodetic(x, y, z, *origin)
        assert geo.contains_geodetic(frame, point_deg) == expected
        assert local.contains_geodetic(frame, point_deg) == expected
        checked += 1
    assume(checked > 0)


def test_geodetic_geofence_from_config_matches_local_one():
    """The same fence written both ways in a configuration builds the same Bounds."""
    from hail.config import parse_config
    from hail.world import bounds_of, frame_of

    origin = {"lat_deg": -35.363261, "lon_deg": 149.165230, "alt_m": 584.0}
    local_poly = [[-10, -10], [50, -10], [50, 40], [-10, 40]]
    deg = [list(pymap3d.enu2geodetic(x, y, 0.0, origin["lat_deg"], origin["lon_deg"], origin["alt_m"])[:2])
           for x, y in local_poly]

    def cfg(fence):
        return parse_config({"world": {"origin": origin, "geofence": fence},
                             "vehicles": [{"id": "a"}], "algorithm": {"name": "x"}, "run": {"duration_s": 1}},
                            check_plugins=False)

    c_local = cfg({"frame": "local", "polygon": local_poly, "altitude_max_m": 30})
    c_geo = cfg({"frame": "geodetic", "polygon": deg, "altitude_max_m": 30})
    b_local = bounds_of(c_local, frame_of(c_local)).geofence
    b_geo = bounds_of(c_geo, frame_of(c_geo)).geofence
    for (x, y), (gx, gy) in zip(b_local.polygon, b_geo.polygon):
        assert (gx, gy) == pytest.approx((x, y), abs=1e-3)
    assert b_geo.altitude_max_m == 30
    assert b_geo.contains((49.9, 39.9, 5)) and not b_geo.contains((50.1, 0, 5))


# -- the altitude datum: AMSL in the SDK, ellipsoid height only inside the frame -----------------

N_M = 47.3  # a geoid separation as large as central Europe's
ORIGIN_AMSL = Geodetic(47.3769, 8.5417, 408.0)


@settings(max_examples=100, deadline=None)
@given(origins, st.floats(-80.0, 80.0), offsets_m, offsets_m, ups_m)
def test_round_trips_hold_with_a_geoid_separation(origin, n_m, east_m, north_m, up_m):
    frame = Frame(origin, geoid_separation_m=n_m)
    p = Vec3(east_m, north_m, up_m)
    assert frame.to_enu(frame.to_geodetic(p)).dist(p) < 1e-3
    point = Geodetic(origin.lat_deg + east_m / 2e5, origin.lon_deg + north_m / 2e5, up_m)
    back = frame.to_geodetic(frame.to_enu(point))
    assert ecef_distance_m(point, back) < 1e-3 and back.alt_m == pytest.approx(up_m, abs=1e-3)


def test_ten_metres_above_the_origin_amsl_is_z_ten():
    frame = Frame(ORIGIN_AMSL, geoid_separation_m=N_M)
    above = Geodetic(ORIGIN_AMSL.lat_deg, ORIGIN_AMSL.lon_deg, ORIGIN_AMSL.alt_m + 10.0)
    assert frame.to_enu(above) == pytest.approx((0.0, 0.0, 10.0), abs=1e-6)
    assert frame.to_geodetic(Vec3(0, 0, 10)).alt_m == pytest.approx(ORIGIN_AMSL.alt_m + 10.0, abs=1e-6)
    assert frame.to_geodetic(Vec3(0, 0, 0)).alt_m == pytest.approx(ORIGIN_AMSL.alt_m, abs=1e-6)


def test_pymap3d_receives_ellipsoid_heights():
    frame = Frame(ORIGIN_AMSL, geoid_separation_m=N_M)
    o = ORIGIN_AMSL
    point = Geodetic(o.lat_deg + 0.2, o.lon_deg - 0.3, o.alt_m + 120.0)  # some 30 km away
    expected = pymap3d.geodetic2enu(point.lat_deg, point.lon_deg, point.alt_m + N_M, o.lat_deg, o.lon_deg,
                                    o.alt_m + N_M)
    got = frame.to_enu(point)
    assert got == pytest.approx(expected, abs=1e-9)
    # The datum matters at this distance: AMSL handed to pymap3d as if it were ellipsoid height is off.
    naive = pymap3d.geodetic2enu(point.lat_deg, point.lon_deg, point.alt_m, o.lat_deg, o.lon_deg, o.alt_m)
    assert max(abs(a - b) for a, b in zip(got, naive)) > 1e-3
    lat, lon, h = pymap3d.enu2geodetic(1000.0, -2000.0, 50.0, o.lat_deg, o.lon_deg, o.alt_m + N_M)
    assert frame.to_geodetic(Vec3(1000.0, -2000.0, 50.0)) == pytest.approx((lat, lon, h - N_M), abs=1e-9)


def test_config_origin_carries_the_geoid_separation():
    from hail.config import parse_config
    from hail.world import frame_of

    origin = {"lat_deg": ORIGIN_AMSL.lat_deg, "lon_deg": ORIGIN_AMSL.lon_deg, "alt_m": ORIGIN_AMSL.alt_m,
              "geoid_separation_m": N_M}
    cfg = parse_config({"world": {"origin": origin}, "vehicles": [{"id": "a"}], "algorithm": {"name": "x"},
                        "run": {"duration_s": 1}}, check_plugins=False)
    frame = frame_of(cfg)
    assert frame == Frame(ORIGIN_AMSL, N_M)
    default = parse_config({"vehicles": [{"id": "a"}], "algorithm": {"name": "x"}, "run": {"duration_s": 1}},
                           check_plugins=False)
    assert frame_of(default).geoid_separation_m == 0.0
