"""Flat-earth conversion between a local north-east-down frame and latitude/longitude.

Uses ArduPilot's `Location::offset` model (`LATLON_TO_M` per 1e-7 degree, longitude scaled by
cos(latitude) at the frame's origin), so positions round-trip the way a Rover's do. Accurate
to centimetres over the few kilometres a swarm covers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bridge.jit import kernel

#: Metres per 1e-7 degree of latitude, as in ArduPilot's AP_Math/location.
LATLON_TO_M = 0.011131884502145034
#: The poles and the antimeridian, in 1e-7 degrees.
MAX_LAT_E7 = 900_000_000
MAX_LON_E7 = 1_800_000_000


@dataclass(frozen=True)
class LocalTangentPlane:
    """A NED frame anchored at (origin_lat_deg, origin_lon_deg, origin_alt_m MSL)."""

    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float = 0.0

    def __post_init__(self) -> None:
        if not -90.0 < self.origin_lat_deg < 90.0:
            raise ValueError(f"origin_lat_deg must be in (-90, 90), got {self.origin_lat_deg}")
        if not -180.0 <= self.origin_lon_deg <= 180.0:
            raise ValueError(f"origin_lon_deg must be in [-180, 180], got {self.origin_lon_deg}")

    @property
    def lon_scale(self) -> float:
        return max(math.cos(math.radians(self.origin_lat_deg)), 0.01)

    def ned_to_latlon_e7(self, north_m, east_m):
        """Latitude and longitude in 1e-7 degrees (floats; round for the wire)."""
        lat_e7_0, lon_e7_0, lon_m = self.e7_terms()
        return lat_e7_0 + np.asarray(north_m) / LATLON_TO_M, lon_e7_0 + np.asarray(east_m) / lon_m

    def e7_terms(self) -> tuple[float, float, float]:
        """(origin latitude, origin longitude, both in 1e-7 degrees; metres per 1e-7 degree
        of longitude): what `ned_to_latlon_e7` adds and divides by, for a compiled loop that
        converts as it does (`latlon_e7`)."""
        return self.origin_lat_deg * 1e7, self.origin_lon_deg * 1e7, LATLON_TO_M * self.lon_scale

    def on_globe(self, north_m: float, east_m: float) -> tuple[float, float]:
        """The point as ArduPilot's `Location` would hold it after `Location::offset`: a
        latitude past a pole reflected back over it (`limit_lattitude`, then held to the
        pole), a longitude past the antimeridian wrapped (`wrap_longitude`, modulo 360
        degrees here), so any offset a GCS sends has a latitude and longitude that fit the
        wire's int32 fields. A point already on the globe comes back unchanged."""
        lat, lon = (float(v) for v in self.ned_to_latlon_e7(north_m, east_m))
        if abs(lat) <= MAX_LAT_E7 and abs(lon) <= MAX_LON_E7:
            return north_m, east_m
        if abs(lat) > MAX_LAT_E7:  # reflected over the pole, held to it if still past
            lat = math.copysign(max(-MAX_LAT_E7, min(MAX_LAT_E7, 2 * MAX_LAT_E7 - abs(lat))), lat)
        if abs(lon) > MAX_LON_E7:
            lon = math.remainder(lon, 2 * MAX_LON_E7)
        n, e = self.latlon_e7_to_ned(lat, lon)
        return float(n), float(e)

    def latlon_e7_to_ned(self, lat_e7, lon_e7):
        """North and east metres of a position in 1e-7 degrees."""
        north = (np.asarray(lat_e7, dtype=float) - self.origin_lat_deg * 1e7) * LATLON_TO_M
        east = (np.asarray(lon_e7, dtype=float) - self.origin_lon_deg * 1e7) * LATLON_TO_M * self.lon_scale
        return north, east


@kernel(inline="always")
def latlon_e7(north_m, east_m, lat_e7_0, lon_e7_0, lon_m):
    """`LocalTangentPlane.ned_to_latlon_e7` of one point in a compiled loop, from the plane's
    `e7_terms`: the same operations, so the same bits."""
    return lat_e7_0 + north_m / LATLON_TO_M, lon_e7_0 + east_m / lon_m
