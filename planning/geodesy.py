"""WGS84 ↔ local ENU frame of a mission (pyproj).

The mission origin (lat, lon, ellipsoidal-or-AMSL altitude as the mission states it) defines a
topocentric ENU frame. Altitudes in plan.json are ``origin_alt_m + z`` (AMSL when the origin
altitude is AMSL); over a site of a few hundred metres the difference between the topocentric
"up" and the local vertical is far below a centimetre.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from pyproj import Transformer


@dataclass(frozen=True)
class LocalFrame:
    """Topocentric ENU frame (metres) about a WGS84 origin (deg, deg, m); build it with
    :meth:`from_origin`."""

    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float

    @classmethod
    def from_origin(cls, lat_deg: float, lon_deg: float, alt_m: float) -> "LocalFrame":
        """The frame about (``lat_deg``, ``lon_deg``, ``alt_m``); ValueError for a latitude or
        longitude outside its range or not finite."""
        for name, v, lo, hi in (("lat_deg", lat_deg, -90, 90), ("lon_deg", lon_deg, -180, 180)):
            if not (np.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"{name} {v} outside [{lo}, {hi}]")
        return cls(float(lat_deg), float(lon_deg), float(alt_m))

    @cached_property
    def _pipeline(self) -> Transformer:
        """lon/lat/h (deg, deg, m) -> topocentric ENU about the origin; inverse for the way back."""
        return Transformer.from_pipeline(
            "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
            "+step +proj=cart +ellps=WGS84 "
            f"+step +proj=topocentric +ellps=WGS84 +lat_0={self.origin_lat_deg} "
            f"+lon_0={self.origin_lon_deg} +h_0={self.origin_alt_m}")

    def to_enu(self, lat_deg, lon_deg, alt_m) -> np.ndarray:
        """(n,) lat, lon, alt -> (n, 3) ENU metres."""
        e, n, u = self._pipeline.transform(np.atleast_1d(np.asarray(lon_deg, float)),
                                           np.atleast_1d(np.asarray(lat_deg, float)),
                                           np.atleast_1d(np.asarray(alt_m, float)))
        return np.stack([e, n, u], axis=-1)

    def to_geodetic(self, enu_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(n, 3) ENU -> (lat_deg, lon_deg, alt_m) arrays of shape (n,)."""
        enu = np.asarray(enu_m, dtype=np.float64).reshape(-1, 3)
        lon, lat, alt = self._pipeline.transform(enu[:, 0], enu[:, 1], enu[:, 2],
                                                 direction="INVERSE")
        return np.asarray(lat), np.asarray(lon), np.asarray(alt)
