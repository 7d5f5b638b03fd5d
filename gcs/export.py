"""Export a plan for the tools operators already use: QGroundControl .plan and KML 2.2.

QGroundControl plan (JSON, ``fileType`` "Plan", version 1): ``mission`` v2 for PX4
(``firmwareType`` 12, multirotor ``vehicleType`` 2) with ``plannedHomePosition`` and one
``SimpleItem`` per MAVLink item, exactly the items :func:`gcs.mission_items.build_items` makes
for ``gcs fly`` (so what QGC flies is what we would fly); ``geoFence`` v2 with the inclusion
polygon and one exclusion polygon per prohibited zone, from :func:`gcs.geofence.fence_items`;
empty ``rallyPoints`` v2. Item params are the 7 MAVLink params; NaN ("unset") is written as
JSON null, which QGC and MAVSDK's importer read back as NaN. For positional frames params 5/6
are latitude/longitude in degrees (x, y / 1e7); for MAV_FRAME_MISSION they are x, y as is.

The whole plan becomes one mission; when the vehicle's item limit or battery needs several
sorties (``gcs fly`` splits them), a warning says so and ``gcs fly`` should be used instead.

KML 2.2 (Google Earth): the path as an absolute-altitude line, each capture viewpoint as a
placemark rotated to its heading (yaw and gimbal pitch in its description), home, the geofence
and the zones (prohibited extruded up to the fence ceiling, restricted on the ground).
"""

from __future__ import annotations

import logging
import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Mapping

import numpy as np

from planning.errors import InputError, PlanningError
from planning.io_util import write_json, write_text
from planning.plan_file import Plan, PlanDir, Zones, as_plan, read_plan, read_plan_dir

from .mavlink_ids import FRAME_MISSION

log = logging.getLogger(__name__)

QGC_FIRMWARE_PX4 = 12
QGC_VEHICLE_MULTIROTOR = 2
QGC_ALTITUDE_MODE = {"relative": 1, "amsl": 2}     # QGC's AltitudeMode: Relative, AbsoluteMSL
KML_NS = "http://www.opengis.net/kml/2.2"


# ------------------------------------------------------------------------------ QGC .plan
def _param(v: float) -> float | None:
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def _simple_item(it, altitude_frame: str) -> dict:
    """One MAVLink item (gcs.mission_items.RawItem) as a QGC SimpleItem."""
    if it.frame == FRAME_MISSION:
        x, y = it.x, it.y
    else:
        x, y = it.x / 1e7, it.y / 1e7
    d = {"type": "SimpleItem", "autoContinue": bool(it.autocontinue), "command": int(it.command),
         "doJumpId": int(it.seq) + 1, "frame": int(it.frame),
         "params": [_param(it.param1), _param(it.param2), _param(it.param3), _param(it.param4),
                    x, y, _param(it.z)]}
    if it.frame != FRAME_MISSION and (it.x or it.y):
        d.update({"Altitude": float(it.z), "AltitudeMode": QGC_ALTITUDE_MODE[altitude_frame],
                  "AMSLAltAboveTerrain": None})
    return d


def _fence_polygons(fence) -> list[dict]:
    """Consecutive fence vertex items (count in param1) -> QGC geoFence polygons."""
    from .geofence import FENCE_EXCLUSION, FENCE_INCLUSION

    out, i = [], 0
    while i < len(fence):
        it = fence[i]
        n = int(it.param1)
        if it.command not in (FENCE_INCLUSION, FENCE_EXCLUSION) or n < 3:
            i += 1
            continue
        ring = [[v.x / 1e7, v.y / 1e7] for v in fence[i:i + n]]
        out.append({"inclusion": it.command == FENCE_INCLUSION, "version": 1, "polygon": ring})
        i += n
    return out


def qgc_plan(plan: Plan | Mapping, *, altitude_frame: str = "relative",
             gimbal: str = "manager") -> tuple[dict, list, list]:
    """(QGC plan dict, mission RawItems, fence RawItems) of a plan. Pure."""
    from .geofence import fence_items
    from .mission_items import build_items, build_sorties

    plan = as_plan(plan)
    if altitude_frame not in QGC_ALTITUDE_MODE:
        raise InputError(f"{altitude_frame!r}; allowed: {', '.join(QGC_ALTITUDE_MODE)}",
                         key="--frame")
    items = build_items(plan, altitude_frame=altitude_frame, gimbal=gimbal)
    try:
        n_sorties = len(build_sorties(plan, altitude_frame=altitude_frame, gimbal=gimbal))
    except PlanningError as e:                   # infeasible split: the warning still matters
        log.warning("the plan cannot be split into sorties (%s)", e)
        n_sorties = 0
    if n_sorties != 1:
        log.warning("the plan needs %s sorties for this vehicle; the .plan holds all of it as "
                    "one mission (use `gcs fly` to fly it sortie by sortie)", n_sorties or "?")
    try:
        fence = fence_items(plan)
    except ValueError as e:
        raise InputError(str(e), source="plan.json", key="geofence") from None
    lat, lon, alt = plan.home_geodetic
    v = plan.vehicle
    doc = {
        "fileType": "Plan", "version": 1, "groundStation": "semantic-uav-planner",
        "mission": {"version": 2, "firmwareType": QGC_FIRMWARE_PX4,
                    "vehicleType": QGC_VEHICLE_MULTIROTOR,
                    "cruiseSpeed": float(v.speed_m_s), "hoverSpeed": float(v.speed_m_s),
                    "globalPlanAltitudeMode": QGC_ALTITUDE_MODE[altitude_frame],
                    "plannedHomePosition": [lat, lon, alt],
                    "items": [_simple_item(it, altitude_frame) for it in items]},
        "geoFence": {"version": 2, "circles": [], "polygons": _fence_polygons(fence)},
        "rallyPoints": {"version": 2, "points": []},
    }
    return doc, items, fence


def write_qgc_plan(plan_dir: str | Path, out: str | Path, *, altitude_frame: str = "relative",
                   gimbal: str = "manager") -> int:
    """Write the QGC .plan of DIR to ``out`` (atomically); returns the number of mission items."""
    doc, items, _ = qgc_plan(read_plan(plan_dir), altitude_frame=altitude_frame, gimbal=gimbal)
    write_json(out, doc)
    return len(items)


# ----------------------------------------------------------------------------------- KML
def _coords(lat, lon, alt=None) -> str:
    lat, lon = np.atleast_1d(lat), np.atleast_1d(lon)
    alt = np.zeros(len(lat)) if alt is None else np.atleast_1d(alt)
    return " ".join(f"{o:.8f},{a:.8f},{h:.2f}" for a, o, h in zip(lat, lon, alt))


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrib) -> ET.Element:
    e = ET.SubElement(parent, f"{{{KML_NS}}}{tag}", attrib)
    if text is not None:
        e.text = text
    return e


def _style(doc: ET.Element, sid: str, line_abgr: str | None = None, width: float = 2.0,
           poly_abgr: str | None = None, icon_scale: float | None = None) -> None:
    st = _sub(doc, "Style", id=sid)
    if icon_scale is not None:
        ic = _sub(st, "IconStyle")
        _sub(ic, "scale", f"{icon_scale}")
    if line_abgr:
        ls = _sub(st, "LineStyle")
        _sub(ls, "color", line_abgr)
        _sub(ls, "width", f"{width}")
    if poly_abgr:
        ps = _sub(st, "PolyStyle")
        _sub(ps, "color", poly_abgr)


def _polygon(parent: ET.Element, name: str, style: str, lat, lon, alt_m: float | None,
             description: str = "") -> None:
    pm = _sub(parent, "Placemark")
    _sub(pm, "name", name)
    if description:
        _sub(pm, "description", description)
    _sub(pm, "styleUrl", f"#{style}")
    poly = _sub(pm, "Polygon")
    if alt_m is None:
        _sub(poly, "altitudeMode", "clampToGround")
    else:
        _sub(poly, "extrude", "1")
        _sub(poly, "altitudeMode", "absolute")
    ring = _sub(_sub(poly, "outerBoundaryIs"), "LinearRing")
    lat, lon = list(lat), list(lon)
    if (lat[0], lon[0]) != (lat[-1], lon[-1]):
        lat.append(lat[0])
        lon.append(lon[0])
    _sub(ring, "coordinates", _coords(lat, lon, None if alt_m is None else np.full(len(lat), alt_m)))


def kml_document(pd: PlanDir) -> str:
    """KML 2.2 text of a plan: path, viewpoints, home, geofence and zones. Pure."""
    ET.register_namespace("", KML_NS)
    plan = pd.plan
    lf = plan.frame
    root = ET.Element(f"{{{KML_NS}}}kml")
    doc = _sub(root, "Document")
    _sub(doc, "name", f"plan {pd.path.resolve().name}")
    m = plan.metrics
    _sub(doc, "description", f"{m.get('path_length_m', 0):.0f} m, {m.get('images', 0)} images, "
         f"planner {plan.planner or '?'}")
    _style(doc, "path", line_abgr="ffff00ff", width=3)
    _style(doc, "view", icon_scale=0.8)
    _style(doc, "home", icon_scale=1.2)
    _style(doc, "fence", line_abgr="ff00ffff", width=2, poly_abgr="00000000")
    _style(doc, "prohibited", line_abgr="ff0000e6", width=2, poly_abgr="600000e6")
    _style(doc, "restricted", line_abgr="ff008cff", width=2, poly_abgr="40008cff")

    lat, lon, alt = lf.to_geodetic(pd.path_enu)
    f_path = _sub(doc, "Folder")
    _sub(f_path, "name", "Path")
    pm = _sub(f_path, "Placemark")
    _sub(pm, "name", "flight path")
    _sub(pm, "styleUrl", "#path")
    ls = _sub(pm, "LineString")
    _sub(ls, "tessellate", "0")
    _sub(ls, "altitudeMode", "absolute")
    _sub(ls, "coordinates", _coords(lat, lon, alt))

    f_view = _sub(doc, "Folder")
    _sub(f_view, "name", "Viewpoints")
    k = 0
    for i, w in enumerate(plan.waypoints):
        if not w.capture:
            continue
        k += 1
        pm = _sub(f_view, "Placemark")
        _sub(pm, "name", f"view {k}")
        _sub(pm, "description", f"waypoint {i}: yaw {w.yaw_deg:.1f} deg, gimbal pitch "
             f"{w.gimbal_pitch_deg:.1f} deg, {w.alt_m:.1f} m AMSL")
        st = _sub(pm, "Style")
        _sub(_sub(st, "IconStyle"), "heading", f"{w.yaw_deg % 360.0:.1f}")
        pt = _sub(pm, "Point")
        _sub(pt, "altitudeMode", "absolute")
        _sub(pt, "coordinates", _coords(w.lat_deg, w.lon_deg, w.alt_m))

    hl, ho, ha = plan.home_geodetic
    pm = _sub(doc, "Placemark")
    _sub(pm, "name", "home")
    _sub(pm, "styleUrl", "#home")
    pt = _sub(pm, "Point")
    _sub(pt, "altitudeMode", "absolute")
    _sub(pt, "coordinates", _coords(hl, ho, ha))

    f_zone = _sub(doc, "Folder")
    _sub(f_zone, "name", "Airspace")
    gf = plan.geofence
    ceiling = gf.max_altitude_m if gf is not None else None
    ceiling = float(ceiling) if ceiling is not None else float(alt.max()) + 10.0
    if gf is not None and gf.inclusion:
        ring = np.asarray(gf.inclusion, dtype=np.float64)
        _polygon(f_zone, "geofence (inclusion)", "fence", ring[:, 0], ring[:, 1], ceiling,
                 f"ceiling {ceiling:.1f} m AMSL")
    zones = plan.zones or Zones()
    for kind in ("prohibited", "restricted"):
        for z in getattr(zones, kind):
            poly = np.asarray(z.polygon_enu, dtype=np.float64).reshape(-1, 2)
            if len(poly) < 3:
                continue
            zl, zo, _ = lf.to_geodetic(np.c_[poly, np.zeros(len(poly))])
            desc = (f"{kind}: {z.label}" + (f", at most {z.limit_m:.1f} m of path above"
                                           if z.limit_m is not None else ""))
            _polygon(f_zone, f"{kind} {z.label}", kind, zl, zo,
                     ceiling if kind == "prohibited" else None, desc)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_kml(plan_dir: str | Path, out: str | Path) -> Path:
    """Write the KML 2.2 file of DIR to ``out`` (atomically)."""
    pd = read_plan_dir(plan_dir)
    write_text(out, kml_document(pd))
    return Path(out)
