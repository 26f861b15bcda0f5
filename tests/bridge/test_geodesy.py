"""The local frame's latitude/longitude conversion, and where a far offset lands."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from bridge.geodesy import MAX_LAT_E7, MAX_LON_E7, LocalTangentPlane

PLANE = LocalTangentPlane(-35.363261, 149.165230, 584.0)
FLOAT32 = st.floats(min_value=-3.4e38, max_value=3.4e38, allow_nan=False)
NEAR = st.floats(min_value=-2e5, max_value=2e5, allow_nan=False)


@given(FLOAT32, FLOAT32)
def test_any_offset_lands_on_the_globe(north_m, east_m):
    lat, lon = (float(v) for v in PLANE.ned_to_latlon_e7(*PLANE.on_globe(north_m, east_m)))
    assert abs(round(lat)) <= MAX_LAT_E7 and abs(round(lon)) <= MAX_LON_E7


@given(NEAR, NEAR)
def test_a_point_on_the_globe_is_left_exactly_where_it_is(north_m, east_m):
    assert PLANE.on_globe(north_m, east_m) == (north_m, east_m)


def test_past_the_pole_is_reflected_and_past_the_antimeridian_wrapped_as_location_offset_does():
    lat0 = PLANE.origin_lat_deg * 1e7
    north_m = (-MAX_LAT_E7 - 10_000_000 - lat0) * 0.011131884502145034  # 1 degree past the south pole
    lat, _ = PLANE.ned_to_latlon_e7(*PLANE.on_globe(north_m, 0.0))
    assert round(float(lat)) == -MAX_LAT_E7 + 10_000_000
    east_m = 200e7 * 0.011131884502145034 * PLANE.lon_scale  # 200 degrees east of the origin
    _, lon = PLANE.ned_to_latlon_e7(*PLANE.on_globe(0.0, east_m))
    assert abs(float(lon) - (PLANE.origin_lon_deg * 1e7 + 200e7 - 360e7)) < 10
