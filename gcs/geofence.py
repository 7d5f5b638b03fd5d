"""Geofence of a plan as MAVLink fence items, and the containment test both ends use. Pure.

The plan's geofence (planning.plan_file.Geofence) holds an inclusion polygon around the planning
box and one exclusion polygon per prohibited area, vertices as [lat, lon]. They become
MISSION_ITEM_INT items of mission type FENCE: MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001)
/ _EXCLUSION (5002), param1 = vertex count of the polygon, param2 = inclusion group (0). The
altitude ceiling (``max_altitude_m``, AMSL) has no fence item in MAVLink; on PX4 it is the
parameter GF_MAX_VER_DIST (relative to home), see docs/link.md.

A plan without "geofence" (imported from elsewhere) gets an inclusion polygon of the waypoints'
convex hull grown by :data:`FALLBACK_MARGIN_M`, so the vehicle still has a fence.

:class:`Fence` rebuilds the polygons from fence items (what the vehicle received) and answers
"is this point allowed", for the simulator and for pre-flight checks of a mission.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Mapping

import numpy as np
import shapely
from pymavlink.dialects.v20 import common as mavlink
from shapely.geometry import MultiPoint, Point, Polygon

from planning.plan_file import Plan, as_plan

from .mission_items import (FRAME_GLOBAL, MISSION_TYPE_FENCE, NAV_COMMANDS, NAV_RETURN_TO_LAUNCH,
                            RawItem)

log = logging.getLogger(__name__)

FENCE_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
FENCE_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
FALLBACK_MARGIN_M = 10.0


def _ring(vertices) -> list[tuple[float, float]]:
    """[[lat, lon], ...] → vertex list without a repeated closing vertex."""
    ring = [(float(v[0]), float(v[1])) for v in vertices]
    if len(ring) > 1 and ring[0] == ring[-1]:
        ring = ring[:-1]
    if len(ring) < 3:
        raise ValueError(f"a fence polygon needs at least 3 vertices, got {len(ring)}")
    return ring


def _polygon_items(ring, command: int) -> list[RawItem]:
    return [RawItem(0, FRAME_GLOBAL, command, 0, 1, float(len(ring)), 0.0, 0.0, 0.0,
                    int(round(lat * 1e7)), int(round(lon * 1e7)), 0.0, MISSION_TYPE_FENCE)
            for lat, lon in ring]


def fallback_inclusion(plan: Plan | Mapping,
                       margin_m: float = FALLBACK_MARGIN_M) -> list[list[float]]:
    """Convex hull of the waypoints grown by ``margin_m``, as [[lat, lon], ...]."""
    plan = as_plan(plan)
    lf = plan.frame
    wps = plan.waypoints
    enu = lf.to_enu([w.lat_deg for w in wps], [w.lon_deg for w in wps], [w.alt_m for w in wps])
    hull = MultiPoint([tuple(p) for p in enu[:, :2]]).convex_hull.buffer(margin_m, quad_segs=2)
    xy = np.asarray(hull.exterior.coords)[:-1]
    lat, lon, _ = lf.to_geodetic(np.column_stack([xy, np.zeros(len(xy))]))
    return [[float(a), float(o)] for a, o in zip(lat, lon)]


def fence_items(plan: Plan | Mapping) -> list[RawItem]:
    """Fence items of a plan: the inclusion polygon first, then each exclusion polygon.

    Sequence numbers run over all items; ``mission_type`` is FENCE. Raises ValueError on a
    polygon with fewer than three vertices.
    """
    plan = as_plan(plan)
    gf = plan.geofence
    inclusion = gf.inclusion if gf is not None else ()
    if not inclusion:
        log.warning("plan has no geofence; using the waypoints' hull + %.0f m", FALLBACK_MARGIN_M)
        inclusion = fallback_inclusion(plan)
    items = _polygon_items(_ring(inclusion), FENCE_INCLUSION)
    for poly in (gf.exclusions if gf is not None else ()):
        items += _polygon_items(_ring(poly), FENCE_EXCLUSION)
    return [RawItem(i, it.frame, it.command, 0, 1, it.param1, it.param2, it.param3, it.param4,
                    it.x, it.y, it.z, it.mission_type) for i, it in enumerate(items)]


@dataclass(frozen=True)
class Fence:
    """Inclusion / exclusion polygons in (lon, lat) degrees; empty inclusion = no limit."""

    inclusions: tuple[Polygon, ...]
    exclusions: tuple[Polygon, ...]

    @classmethod
    def from_items(cls, items: list[RawItem]) -> "Fence":
        """Rebuild polygons from fence items (consecutive vertices, count in param1)."""
        inc: list[Polygon] = []
        exc: list[Polygon] = []
        i = 0
        while i < len(items):
            it = items[i]
            n = int(it.param1)
            if it.command not in (FENCE_INCLUSION, FENCE_EXCLUSION) or n < 3:
                i += 1      # circles, return points: not used by our plans
                continue
            ring = [(v.y / 1e7, v.x / 1e7) for v in items[i:i + n]]
            (inc if it.command == FENCE_INCLUSION else exc).append(Polygon(ring))
            i += n
        return cls(tuple(inc), tuple(exc))

    def allows(self, lat_deg: float, lon_deg: float) -> bool:
        p = Point(lon_deg, lat_deg)
        if self.inclusions and not any(shapely.covers(poly, p) for poly in self.inclusions):
            return False
        return not any(shapely.contains(poly, p) for poly in self.exclusions)

    def violations(self, mission: list[RawItem]) -> list[str]:
        """One line per positional mission item outside the fence (empty: all allowed)."""
        out = []
        for it in mission:
            if it.command in NAV_COMMANDS and it.command != NAV_RETURN_TO_LAUNCH \
                    and not self.allows(it.x / 1e7, it.y / 1e7):
                out.append(f"item {it.seq} (command {it.command}) at "
                           f"{it.x / 1e7:.7f}, {it.y / 1e7:.7f} is outside the geofence")
        return out
