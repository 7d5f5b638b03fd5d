"""`gcs import-plan`: a QGroundControl .plan made elsewhere as a plan directory of ours.

So that a plan from another tool (QGC waypoints, a Survey, a Structure Scan) can be previewed,
scored with our quality model and compared with ours, the .plan is *flown on paper*:

1. :func:`parse_qgc_plan` reads and validates the JSON (fileType "Plan", version 1, mission v2)
   into MAVLink-like items. Survey / corridor items carry their generated items
   (``TransectStyleComplexItem.Items``); a Structure Scan (v3) stores only its parameters, so its
   items are regenerated as QGC does (entrance, ROI 90° to the right of travel, per layer one
   loop around the structure polygon grown by the camera distance with distance triggering,
   exit). The loop runs clockwise, so "right of travel" faces the structure.
2. :func:`fly_items` walks the items with the vehicle state (position, speed, gimbal pitch,
   region of interest, camera trigger by distance or interval) and returns the flown path and
   each photo's pose. Defaults where a plan says nothing: gimbal pitch -90 (nadir, the survey
   convention), yaw along the direction of travel.
3. :func:`import_qgc_plan` writes DIR/plan.json and DIR/plan_data.npz (through
   :mod:`planning.plan_file`: validated, atomic). Given a mission file, the plan is put in the
   mission's ENU frame, metres over each restricted label and viewpoints over prohibited labels are
   counted on the proxy, and the photos are scored with our planner's own quality model and airspace
   (:func:`score_flight`, on ``planning.pipeline``), so the numbers compare with our plans'. Without
   a mission file only the flight itself is recorded (no proxy, no scores) and
   ``prohibited_viewpoints`` is 0 because nothing is known to be prohibited.
4. The imported plan can be flown, so it is checked as every plan is
   (:func:`planning.plan.safety.check_plan`, the planner's ``check_safety`` against the
   mission's proxy) and carries the verdict in ``safety``; without a mission it is "not
   checked", i.e. unsafe, and ``gcs fly`` refuses it unless the operator accepts it.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from planning import labels as L
from planning.camera import yaw_pitch_from_forward
from planning.config import VehicleConfig
from planning.errors import InputError
from planning.plan.flight_time import flight_time_s
from planning.geodesy import LocalFrame
from planning.plan_file import write_plan_dir
from planning.plan.safety import checked

from . import mavlink_ids as mav

log = logging.getLogger(__name__)

# The MAVLink ids the importer understands (gcs.mavlink_ids names them).
NAV_POSITION = {mav.NAV_WAYPOINT, mav.NAV_LOITER_UNLIM, mav.NAV_LOITER_TURNS, mav.NAV_LOITER_TIME,
                mav.NAV_TAKEOFF, mav.NAV_LAND}
# Terrain-relative altitudes are read as relative to home.
KNOWN_FRAMES = mav.FRAMES_AMSL | mav.FRAMES_RELATIVE | mav.FRAMES_TERRAIN | {mav.FRAME_MISSION}
# Understood, and without effect on where the vehicle flies or where photos are taken: gimbal
# manager configure, camera mode / zoom / focus.
NO_EFFECT = frozenset({mav.DO_GIMBAL_MANAGER_CONFIGURE, mav.SET_CAMERA_MODE, mav.SET_CAMERA_ZOOM,
                       mav.SET_CAMERA_FOCUS})

DEFAULT_PITCH_DEG = -90.0
DEFAULT_SPEED_M_S = 5.0
HOME_CLOSE_M = 0.5
# Waypoints closer than this to the previous one add nothing (1e-7 deg rounding is ~1 cm).
SAME_POINT_M = 0.05


@dataclass(frozen=True)
class Item:
    """One mission item: MAVLink command, frame, the 7 params (NaN = unset)."""

    command: int
    frame: int
    params: tuple[float, float, float, float, float, float, float]


@dataclass(frozen=True)
class QgcPlan:
    home_lat_deg: float
    home_lon_deg: float
    home_alt_m: float                 # AMSL
    items: tuple[Item, ...]
    cruise_speed_m_s: float
    inclusions: tuple[tuple[tuple[float, float], ...], ...] = ()   # [(lat, lon), ...]
    exclusions: tuple[tuple[tuple[float, float], ...], ...] = ()
    camera: dict | None = None        # from a Structure Scan's / Survey's CameraCalc


@dataclass
class Flight:
    """What :func:`fly_items` returns: waypoints in flight order, ENU metres."""

    enu: list[np.ndarray] = field(default_factory=list)
    capture: list[bool] = field(default_factory=list)
    yaw_deg: list[float] = field(default_factory=list)
    pitch_deg: list[float] = field(default_factory=list)
    ignored: dict[int, int] = field(default_factory=dict)     # command -> count


# --------------------------------------------------------------------------------- parsing
def _num(v, src: str, key: str) -> float:
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(f"{v!r} is not a number", source=src, key=key)
    return float(v)


# What a position in a .plan may hold (degrees, metres): beyond these it is a typo or a unit
# slip (an altitude in millimetres), never a place a multicopter flies to.
ALT_RANGE_M = (-500.0, 10_000.0)
MAX_SPEED_M_S = 50.0


def _check_position(lat_lon_alt, src: str, key: str) -> None:
    """InputError unless lat / lon / alt are in range (NaN = "keep the current value")."""
    lat, lon, alt = (float(v) for v in lat_lon_alt)
    for name, v, lo, hi in (("latitude", lat, -90.0, 90.0), ("longitude", lon, -180.0, 180.0),
                            ("altitude", alt, *ALT_RANGE_M)):
        if math.isinf(v) or (math.isfinite(v) and not lo <= v <= hi):
            raise InputError(f"{name} {v:g} out of range; allowed {lo:g} .. {hi:g}",
                             source=src, key=key)


def _simple(d: dict, src: str, key: str) -> Item:
    for k in ("command", "frame", "params"):
        if k not in d:
            raise InputError("missing (a SimpleItem needs command, frame, params)", source=src,
                             key=f"{key}.{k}")
    p = d["params"]
    if not isinstance(p, list) or len(p) != 7:
        raise InputError("must be a list of 7 params", source=src, key=f"{key}.params")
    params = tuple(_num(v, src, f"{key}.params[{i}]") for i, v in enumerate(p))
    if not isinstance(d["command"], int) or not isinstance(d["frame"], int):
        raise InputError("command and frame must be integers", source=src, key=key)
    if d["command"] in NAV_POSITION and d["frame"] not in KNOWN_FRAMES:
        raise InputError(f"frame {d['frame']} is not a position frame this importer reads; "
                         f"allowed: {', '.join(str(f) for f in sorted(KNOWN_FRAMES))} (MAV_FRAME "
                         "global, relative, terrain, their _INT twins, or mission)", source=src,
                         key=f"{key}.frame")
    if d["command"] in NAV_POSITION:
        _check_position(params[4:7], src, f"{key}.params[4:7]")
    return Item(int(d["command"]), int(d["frame"]), params)   # type: ignore[arg-type]


def _camera_calc(c: dict) -> dict | None:
    keys = ("SensorWidth", "SensorHeight", "FocalLength", "ImageWidth", "ImageHeight")
    if not all(isinstance(c.get(k), (int, float)) and c.get(k) for k in keys):
        return None
    return {"sensor_width_mm": float(c["SensorWidth"]), "sensor_height_mm": float(c["SensorHeight"]),
            "focal_length_mm": float(c["FocalLength"]), "image_width_px": int(c["ImageWidth"]),
            "image_height_px": int(c["ImageHeight"])}


def _polygon_lat_lon(v, src: str, key: str) -> tuple[tuple[float, float], ...]:
    if not isinstance(v, list) or len(v) < 3 or not all(
            isinstance(p, list) and len(p) >= 2 and all(isinstance(x, (int, float)) for x in p[:2])
            for p in v):
        raise InputError("must be a list of at least 3 [lat, lon] vertices", source=src, key=key)
    return tuple((float(p[0]), float(p[1])) for p in v)


def structure_scan_items(d: dict, home: tuple[float, float, float], src: str, key: str
                         ) -> list[Item]:
    """The MAVLink items QGC generates for a Structure Scan (complex item v3)."""
    from shapely.geometry import Polygon

    if d.get("version") != 3:
        raise InputError(f"StructureScan version {d.get('version')!r}; supported: 3", source=src,
                         key=f"{key}.version")
    need = ("polygon", "ScanBottomAlt", "StructureHeight", "Layers", "CameraCalc",
            "EntranceAltitude", "GimbalPitch", "StartFromTop")
    for k in need:
        if k not in d:
            raise InputError("missing (required by QGC's Structure Scan)", source=src,
                             key=f"{key}.{k}")
    calc = d["CameraCalc"]
    dist = _num(calc.get("DistanceToSurface"), src, f"{key}.CameraCalc.DistanceToSurface")
    frontal = _num(calc.get("AdjustedFootprintFrontal"), src,
                   f"{key}.CameraCalc.AdjustedFootprintFrontal")
    side = _num(calc.get("AdjustedFootprintSide"), src, f"{key}.CameraCalc.AdjustedFootprintSide")
    if not (dist > 0 and frontal > 0 and side > 0):
        raise InputError("DistanceToSurface and AdjustedFootprint* must be > 0", source=src,
                         key=f"{key}.CameraCalc")
    lf = LocalFrame.from_origin(*home)
    ring = np.asarray(_polygon_lat_lon(d["polygon"], src, f"{key}.polygon"))
    xy = lf.to_enu(ring[:, 0], ring[:, 1], np.full(len(ring), home[2]))[:, :2]
    flight = Polygon(xy).buffer(dist, join_style="mitre")
    if flight.is_empty or flight.geom_type != "Polygon":
        raise InputError("the structure polygon cannot be grown by DistanceToSurface",
                         source=src, key=f"{key}.polygon")
    loop = np.asarray(flight.exterior.coords)[:-1]
    if Polygon(loop).exterior.is_ccw:                          # clockwise: structure on the right
        loop = loop[::-1]
    # Start at the grown vertex nearest the first structure vertex (QGC's entry vertex 0).
    start = int(np.argmin(np.linalg.norm(loop - xy[0], axis=1)))
    loop = np.roll(loop, -start, axis=0)
    lat, lon, _ = lf.to_geodetic(np.c_[loop, np.zeros(len(loop))])

    def wp(i: int, rel_alt: float) -> Item:
        return Item(mav.NAV_WAYPOINT, mav.FRAME_GLOBAL_RELATIVE_ALT,
                    (0.0, 0.0, 0.0, math.nan, float(lat[i]), float(lon[i]), float(rel_alt)))

    entrance = float(d["EntranceAltitude"])
    from_top = bool(d["StartFromTop"])
    layers = max(1, int(d["Layers"]))
    alt = float(d["StructureHeight"]) if from_top else float(d["ScanBottomAlt"])
    alt += -frontal / 2 if from_top else frontal / 2
    out = [wp(0, entrance),
           Item(mav.DO_SET_ROI_WPNEXT_OFFSET, mav.FRAME_MISSION,
                (0.0, 0.0, 0.0, 0.0, float(d["GimbalPitch"]), 0.0, 90.0))]
    for _ in range(layers):
        for k in range(len(loop) + 1):
            out.append(wp(k % len(loop), alt))
            if k == 0:
                out.append(Item(mav.DO_SET_CAM_TRIGG_DIST, mav.FRAME_MISSION,
                                (side, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)))
        out.append(Item(mav.DO_SET_CAM_TRIGG_DIST, mav.FRAME_MISSION, (0.0,) * 7))
        alt += -frontal if from_top else frontal
    out += [Item(mav.DO_SET_ROI_NONE, mav.FRAME_MISSION, (0.0,) * 7), wp(0, entrance)]
    return out


def parse_qgc_plan(text: str, src: str = "plan") -> QgcPlan:
    """Validate a QGC .plan (JSON) and expand its items; InputError names the key at fault."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"not valid JSON ({e})", source=src) from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise InputError('not a QGroundControl plan (fileType must be "Plan")', source=src,
                         key="fileType")
    if doc.get("version") != 1:
        raise InputError(f"version {doc.get('version')!r}; supported: 1", source=src,
                         key="version")
    m = doc.get("mission")
    if not isinstance(m, dict):
        raise InputError("missing", source=src, key="mission")
    if m.get("version") != 2:
        raise InputError(f"{m.get('version')!r}; supported: 2", source=src,
                         key="mission.version")
    home = m.get("plannedHomePosition")
    if not (isinstance(home, list) and len(home) == 3
            and all(isinstance(v, (int, float)) and math.isfinite(v) for v in home)):
        raise InputError(f"must be [lat, lon, alt AMSL], three finite numbers; given {home!r}",
                         source=src,
                         key="mission.plannedHomePosition")
    home_t = (float(home[0]), float(home[1]), float(home[2]))
    _check_position(home_t, src, "mission.plannedHomePosition")
    if not isinstance(m.get("items"), list):
        raise InputError("missing or not a list", source=src, key="mission.items")
    if not m["items"]:
        raise InputError("empty: the .plan has no mission items to fly (allowed: one or more "
                         "SimpleItem / ComplexItem)", source=src, key="mission.items")
    items: list[Item] = []
    camera = None
    for i, d in enumerate(m["items"]):
        key = f"mission.items[{i}]"
        if not isinstance(d, dict):
            raise InputError("not an object", source=src, key=key)
        if d.get("type") == "SimpleItem":
            items.append(_simple(d, src, key))
        elif d.get("type") == "ComplexItem":
            kind = d.get("complexItemType")
            if kind == "StructureScan":
                items += structure_scan_items(d, home_t, src, key)
            elif kind in ("survey", "CorridorScan"):
                ts = d.get("TransectStyleComplexItem") or {}
                sub = ts.get("Items")
                if not isinstance(sub, list):
                    raise InputError("no generated Items", source=src,
                                     key=f"{key}.TransectStyleComplexItem.Items")
                items += [_simple(s, src, f"{key}.TransectStyleComplexItem.Items[{j}]")
                          for j, s in enumerate(sub)]
            else:
                raise InputError(f"complexItemType {kind!r} not supported; supported: "
                                 "StructureScan, survey, CorridorScan", source=src,
                                 key=f"{key}.complexItemType")
            calc = d.get("CameraCalc") or (d.get("TransectStyleComplexItem") or {}).get(
                "CameraCalc") or {}
            camera = camera or _camera_calc(calc)
        else:
            raise InputError(f"type {d.get('type')!r}; supported: SimpleItem, ComplexItem",
                             source=src, key=f"{key}.type")
    inc, exc = [], []
    polygons = (doc.get("geoFence") or {}).get("polygons") or []
    if not isinstance(polygons, list) or not all(isinstance(p, dict) for p in polygons):
        raise InputError("must be a list of polygon objects", source=src,
                         key="geoFence.polygons")
    for j, p in enumerate(polygons):
        ring = _polygon_lat_lon(p.get("polygon"), src, f"geoFence.polygons[{j}].polygon")
        (inc if p.get("inclusion", True) else exc).append(ring)
    for k in ("hoverSpeed", "cruiseSpeed"):
        v = m.get(k)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                              or not 0.0 < v <= MAX_SPEED_M_S):
            raise InputError(f"{v!r} out of range; allowed a speed > 0 and <= "
                             f"{MAX_SPEED_M_S:g} m/s", source=src, key=f"mission.{k}")
    speed = m.get("hoverSpeed") or m.get("cruiseSpeed") or DEFAULT_SPEED_M_S
    return QgcPlan(*home_t, tuple(items), float(speed), tuple(inc), tuple(exc), camera)


# ------------------------------------------------------------------------------ flying
class _ItemWalker:
    """A multicopter flying a QGC mission item by item, as PX4 does, recording every waypoint
    and photo pose (ENU) into :attr:`flight`.

    What carries from one item to the next is explicit here: the position and heading, the
    cruise speed, the gimbal's pitch / yaw, the region of interest (a location, or
    ROI_WPNEXT_OFFSET's pitch and yaw offset) and the distance camera trigger. :meth:`item`
    applies one item; :meth:`move` flies a leg and fires the distance trigger along it.
    """

    def __init__(self, qp: QgcPlan, frame: LocalFrame):
        self.qp, self.frame = qp, frame
        self.home = frame.to_enu(qp.home_lat_deg, qp.home_lon_deg, qp.home_alt_m)[0]
        self.flight = Flight()
        self.pos = self.home.copy()
        self.heading = 0.0
        self.speed = qp.cruise_speed_m_s
        self.pitch, self.gimbal_yaw = DEFAULT_PITCH_DEG, 0.0
        self.roi: np.ndarray | None = None
        self.roi_offset: tuple[float, float] | None = None   # (pitch, yaw offset), WPNEXT_OFFSET
        self.trigger_m = 0.0                # distance trigger spacing (0: off)
        self.since_m = 0.0                  # metres flown since its last photo
        self.pending_next: list[int] = []   # photos at a waypoint under ROI_WPNEXT_OFFSET
        self._record(self.home, False, 0.0, 0.0)

    # --- the record -----------------------------------------------------------------------
    def _record(self, at: np.ndarray, capture: bool, yaw: float, pitch: float) -> None:
        f = self.flight
        f.enu.append(at.copy())
        f.capture.append(capture)
        f.yaw_deg.append(yaw)
        f.pitch_deg.append(pitch)

    def pose(self, at: np.ndarray) -> tuple[float, float]:
        """(yaw, pitch) of the camera at ``at``: towards the ROI location, else the heading
        plus ROI_WPNEXT_OFFSET's yaw offset, else the heading plus the gimbal's yaw."""
        if self.roi is not None and np.linalg.norm(self.roi - at) > 1e-6:
            y, p = yaw_pitch_from_forward(self.roi - at)
            return float(y), float(p)
        if self.roi_offset is not None:
            return (self.heading + self.roi_offset[1]) % 360.0, self.roi_offset[0]
        return (self.heading + self.gimbal_yaw) % 360.0, self.pitch

    def photo(self, at: np.ndarray) -> None:
        """A photo at ``at``; one at the waypoint just reached makes it the viewpoint."""
        f = self.flight
        y, p = self.pose(at)
        p = float(np.clip(p, -90.0, 30.0))
        at_wp = np.linalg.norm(self.pos - at) < 1e-6
        if len(f.enu) > 1 and not f.capture[-1] and np.linalg.norm(f.enu[-1] - at) < 1e-6:
            f.capture[-1], f.yaw_deg[-1], f.pitch_deg[-1] = True, y, p
        else:
            self._record(at, True, y, p)
        if at_wp and self.roi_offset is not None:
            self.pending_next.append(len(f.enu) - 1)     # yaw relative to the leg to come

    # --- flying ---------------------------------------------------------------------------
    def move(self, to: np.ndarray, yaw_deg: float) -> None:
        """Fly to ``to`` (then face ``yaw_deg`` where finite), with the distance trigger's
        photos along the leg; a waypoint is recorded unless the vehicle is already there."""
        d = to - self.pos
        if float(np.hypot(d[0], d[1])) > 1e-6:
            self.heading = math.degrees(math.atan2(d[0], d[1])) % 360.0
            if self.roi_offset is not None:
                for k in self.pending_next:
                    self.flight.yaw_deg[k] = (self.heading + self.roi_offset[1]) % 360.0
            self.pending_next.clear()
        length = float(np.linalg.norm(d))
        if self.trigger_m > 0 and length > 0:
            s = self.trigger_m - self.since_m
            while s <= length + 1e-9:
                self.photo(self.pos + d * (s / length))
                s += self.trigger_m
            self.since_m = length - (s - self.trigger_m)
        self.pos = to.copy()
        if math.isfinite(yaw_deg):
            self.heading = yaw_deg % 360.0
        if length < SAME_POINT_M and len(self.flight.enu) > 1:
            return                                  # already there: no new waypoint
        y, p = self.pose(self.pos)
        self._record(self.pos, False, y, float(np.clip(p, -90.0, 30.0)))

    def go_home(self) -> None:
        """Return to launch: back over home at the current altitude, then down."""
        self.move(np.array([self.home[0], self.home[1], self.pos[2]]), math.nan)
        self.move(self.home.copy(), math.nan)

    def target(self, it: Item) -> np.ndarray:
        """The item's position in ENU; a missing latitude / longitude / altitude keeps the
        current one, relative and terrain altitudes are above home."""
        lat, lon, z = it.params[4], it.params[5], it.params[6]
        cur_lat, cur_lon, cur_alt = (float(v[0]) for v in self.frame.to_geodetic(self.pos))
        if it.frame == mav.FRAME_MISSION or not (math.isfinite(lat) and math.isfinite(lon)) \
                or (lat == 0 and lon == 0):
            lat, lon = cur_lat, cur_lon
        if not math.isfinite(z):
            alt = cur_alt
        elif it.frame in mav.FRAMES_AMSL:
            alt = z
        else:
            if it.frame in mav.FRAMES_TERRAIN:
                log.warning("terrain-relative altitude read as relative to home")
            alt = self.qp.home_alt_m + z
        return self.frame.to_enu(lat, lon, alt)[0]

    # --- the items ------------------------------------------------------------------------
    def item(self, it: Item) -> None:
        """Apply one mission item; a command without effect on path or photos is counted."""
        if not (self._navigate(it) or self._aim(it) or self._trigger(it)) \
                and it.command not in NO_EFFECT:
            self.flight.ignored[it.command] = self.flight.ignored.get(it.command, 0) + 1

    def _navigate(self, it: Item) -> bool:
        c, p = it.command, it.params
        if c in NAV_POSITION:
            to = self.target(it)
            if c == mav.NAV_TAKEOFF:
                to[:2] = self.pos[:2]
            if c == mav.NAV_LAND:
                to[2] = self.home[2]
            self.move(to, p[3] if c == mav.NAV_WAYPOINT else math.nan)
        elif c == mav.NAV_RETURN_TO_LAUNCH:
            self.go_home()
        elif c == mav.DO_CHANGE_SPEED:
            self.speed = p[1] if p[1] > 0 else self.speed
        else:
            return False
        return True

    def _aim(self, it: Item) -> bool:
        """Gimbal and region-of-interest commands."""
        c, p = it.command, it.params
        if c == mav.DO_MOUNT_CONTROL:
            self.pitch = p[0] if math.isfinite(p[0]) else self.pitch
        elif c == mav.DO_GIMBAL_MANAGER_PITCHYAW:
            self.pitch = p[0] if math.isfinite(p[0]) else self.pitch
            self.gimbal_yaw = p[1] if math.isfinite(p[1]) else self.gimbal_yaw
        elif c == mav.DO_SET_ROI_LOCATION or (c == mav.DO_SET_ROI and p[0] == 3):
            self.roi, self.roi_offset = self.target(it), None
        elif c == mav.DO_SET_ROI_WPNEXT_OFFSET:
            self.roi, self.roi_offset = None, (p[4] if math.isfinite(p[4]) else self.pitch,
                                               p[6] if math.isfinite(p[6]) else 0.0)
        elif c == mav.DO_SET_ROI_NONE or (c == mav.DO_SET_ROI and p[0] == 0):
            self.roi = self.roi_offset = None
        else:
            return False
        return True

    def _trigger(self, it: Item) -> bool:
        """Camera commands: single photos, distance and time triggers."""
        c, p = it.command, it.params
        if c == mav.DO_SET_CAM_TRIGG_DIST:
            self.trigger_m, self.since_m = (p[0], 0.0) if p[0] > 0 else (0.0, 0.0)
            if p[0] > 0 and p[2] == 1:
                self.photo(self.pos)
        elif c == mav.DO_SET_CAM_TRIGG_INTERVAL:
            self.trigger_m, self.since_m = ((p[0] / 1000.0 * self.speed, 0.0) if p[0] > 0
                                            else (0.0, 0.0))
        elif c == mav.IMAGE_START_CAPTURE:
            if p[2] == 1 or (p[2] > 1 and not p[1] > 0):
                self.photo(self.pos)
            elif p[1] > 0:
                self.trigger_m, self.since_m = p[1] * self.speed, 0.0
        elif c == mav.IMAGE_STOP_CAPTURE:
            self.trigger_m = 0.0
        elif c == mav.DO_DIGICAM_CONTROL:
            if p[4] == 1:
                self.photo(self.pos)
        else:
            return False
        return True


def fly_items(qp: QgcPlan, frame: LocalFrame) -> Flight:
    """Walk the items from home and record each waypoint and photo (poses in ENU); a mission
    that does not end at home is flown back there (PX4 would hold; the operator lands it)."""
    walker = _ItemWalker(qp, frame)
    for it in qp.items:
        walker.item(it)
    if np.linalg.norm(walker.pos - walker.home) > HOME_CLOSE_M:
        walker.go_home()
    if walker.flight.ignored:
        log.info("commands without effect on the path or photos: %s", walker.flight.ignored)
    return walker.flight


# ------------------------------------------------------------------------------ scoring
@dataclass(frozen=True)
class Score:
    """Our planner's own measures of a foreign flight (planning.pipeline)."""

    predicted: dict
    restricted_m: dict[str, float]
    traversed_m: dict[str, float]       # metres above every label (Fig. 9), as for our plans
    prohibited_viewpoints: int
    arrays: dict[str, np.ndarray]
    zones: dict | None
    airspace: object = None             # the mission's (planning.plan.safety checks against it)


def score_flight(mission, enu: np.ndarray, yaw_deg: np.ndarray, pitch_deg: np.ndarray,
                 capture: np.ndarray) -> Score:
    """Score a flight exactly as ``gcs plan`` scores its own: the mission's site (proxy,
    target, airspace) from ``planning.pipeline.prepare``, quality and the certainty curve from
    ``planning.pipeline.evaluate``, metres over restricted labels (3D length over each
    label's grown area, ``planning.plan.trajectory.restricted_lengths``, as for our plans: climbs and
    descents over a street count) and capture positions in prohibited cells from the site's
    airspace."""
    from planning import pipeline as P
    from planning.plan.trajectory import Trajectory, restricted_lengths

    site = P.prepare(mission)
    n = len(enu)
    kinds = tuple("home" if i in (0, n - 1) else ("view" if capture[i] else "transit")
                  for i in range(n))
    traj = Trajectory(np.asarray(enu, float), np.asarray(yaw_deg, float),
                      np.asarray(pitch_deg, float), np.asarray(capture, bool),
                      np.full(n, -1, dtype=np.int64), kinds)
    predicted, per_point, curve = P.evaluate(site, traj)
    a = site.airspace
    lengths = restricted_lengths(a, traj, a.restricted_labels) if a.restricted_labels else []
    restricted = {L.name_of(k): float(v) for k, v in zip(a.restricted_labels, lengths)}
    every = tuple(int(k) for k in np.unique(a.field.top_label))
    traversed = {L.name_of(k): float(v) for k, v in
                 zip(every, restricted_lengths(a, traj, every)) if v > 0}
    prohibited = int(a.is_prohibited(traj.positions[traj.capture, :2]).sum()) \
        if traj.n_images else 0
    arrays = {"proxy_points": site.proxy.points_enu.astype(np.float32),
              "proxy_labels": site.proxy.labels, "surface_points": site.target.points,
              "surface_normals": site.target.normals, "curve_import": np.asarray(curve),
              **{k: np.asarray(v) for k, v in per_point.items()}}
    # The planner's zone polygons, so preview and report draw the same airspace.
    return Score(dict(predicted), restricted, traversed, prohibited, arrays, P.zones(site),
                 a)


# ------------------------------------------------------------------------------- writing
def import_qgc_plan(plan_file: str | Path, out_dir: str | Path,
                    mission_file: str | Path | None = None) -> Path:
    """Write DIR/plan.json and DIR/plan_data.npz for a QGC .plan; returns plan.json's path."""
    t0 = time.perf_counter()
    plan_file = Path(plan_file)
    src = str(plan_file)
    try:
        text = plan_file.read_text()
    except FileNotFoundError:
        raise InputError("file not found", source=src) from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read ({e})", source=src) from None
    qp = parse_qgc_plan(text, src)

    mission = None
    if mission_file is not None:
        from planning.config import load_mission

        mission = load_mission(mission_file)
        frame = mission.frame
    else:
        frame = LocalFrame.from_origin(qp.home_lat_deg, qp.home_lon_deg, qp.home_alt_m)
    flight = fly_items(qp, frame)
    enu = np.asarray(flight.enu, dtype=np.float64)
    cap = np.asarray(flight.capture, dtype=bool)
    yaw = np.asarray(flight.yaw_deg) % 360.0
    pitch = np.asarray(flight.pitch_deg)
    lat, lon, alt = frame.to_geodetic(enu)
    n = len(enu)
    kinds = ["home" if i in (0, n - 1) else ("view" if cap[i] else "transit") for i in range(n)]
    waypoints = [{"enu_m": [float(v) for v in enu[i]], "lat_deg": float(lat[i]),
                  "lon_deg": float(lon[i]), "alt_m": float(alt[i]), "yaw_deg": float(yaw[i]),
                  "gimbal_pitch_deg": float(pitch[i]), "capture": bool(cap[i]),
                  "viewpoint": None, "kind": kinds[i]} for i in range(n)]
    length = float(np.linalg.norm(np.diff(enu, axis=0), axis=1).sum())
    speed = qp.cruise_speed_m_s

    arrays: dict[str, np.ndarray] = {"path_enu": enu}
    score = None
    camera = qp.camera
    if mission is not None:
        score = score_flight(mission, enu, yaw, pitch, cap)
        arrays.update(score.arrays)
        camera = asdict(mission.camera)

    # The mission's vehicle (defaults without one), taking off where the .plan's home is.
    vehicle = asdict(mission.vehicle if mission is not None else VehicleConfig())
    vehicle.update(home_enu_m=[float(v) for v in enu[0]], speed_m_s=float(speed))

    plan: dict = {
        "frame": {"origin_lat_deg": frame.origin_lat_deg, "origin_lon_deg": frame.origin_lon_deg,
                  "origin_alt_m": frame.origin_alt_m},
        "planner": "import", "source_file": str(plan_file.resolve()),
        "vehicle": vehicle,
        "waypoints": waypoints,
        "metrics": {"path_length_m": length, "images": int(cap.sum()),
                    "restricted_length_m": score.restricted_m if score else {},
                    "prohibited_viewpoints": score.prohibited_viewpoints if score else 0,
                    "predicted": score.predicted if score else {},
                    "timings_s": {"import": time.perf_counter() - t0},
                    "flight_time_s": flight_time_s(
                        enu, cap | (np.arange(n) == 0) | (np.arange(n) == n - 1), speed,
                        hold_s=np.where(cap, float(vehicle["hold_s"]), 0.0),
                        captures=int(cap.sum()))},
    }
    if score is not None:
        plan["metrics"]["traversed_length_m"] = score.traversed_m
    if mission is not None:
        plan["mission_file"] = str(mission.path)
        # The mission's airspace rules, so the report can hold the plan against them.
        plan["airspace"] = {
            "prohibited": [L.name_of(k) for k in mission.airspace.prohibited],
            "restricted": {L.name_of(k): v for k, v in mission.airspace.restricted.items()}}
        if score is not None and score.zones is not None:
            plan["zones"] = score.zones
    if camera is not None:
        plan["camera"] = camera
    if qp.inclusions or qp.exclusions:
        to_enu = lambda ring: [[float(x), float(y)] for x, y, _ in frame.to_enu(
            [p[0] for p in ring], [p[1] for p in ring], np.full(len(ring), frame.origin_alt_m))]
        gf: dict = {"exclusions": [[list(p) for p in r] for r in qp.exclusions],
                    "exclusions_enu": [to_enu(r) for r in qp.exclusions]}
        if qp.inclusions:
            gf.update(inclusion=[list(p) for p in qp.inclusions[0]],
                      inclusion_enu=to_enu(qp.inclusions[0]))
        plan["geofence"] = gf
    if flight.ignored:
        plan["ignored_commands"] = {str(k): v for k, v in sorted(flight.ignored.items())}

    # Flyable, so checked like every plan: against the mission's proxy, or "not checked".
    typed = checked(plan, mission, score.airspace if score is not None else None,
                    f"{src} (imported)")
    safety = typed.safety
    path = write_plan_dir(out_dir, typed, arrays)
    log.info("imported %s: %d waypoints, %d photos, %.0f m, %s", src, n, int(cap.sum()), length,
             "safe" if safety.safe else "NOT safe: " + "; ".join(safety.reasons))
    return path
