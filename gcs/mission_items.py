"""plan.json → MAVLink mission items (MISSION_ITEM_INT), split into sorties. Pure, no I/O.

A plan is a closed walk from home through viewpoints back to home (plan.schema.json). Each
sortie flown from it is

    NAV_TAKEOFF · DO_CHANGE_SPEED · [DO_GIMBAL_MANAGER_CONFIGURE]
    [NAV_WAYPOINT above the first viewpoint at the transit altitude]   (sorties after the first)
    per capture waypoint:  gimbal pitch/yaw · NAV_WAYPOINT (yaw, hold) · IMAGE_START_CAPTURE
    per other waypoint:    NAV_WAYPOINT (hold 0 for transit, yaw for views)
    [NAV_WAYPOINT above the last viewpoint at the transit altitude]    (sorties before the last)
    NAV_RETURN_TO_LAUNCH

The gimbal item comes *before* its waypoint so the gimbal turns en route; the hold on the
waypoint lets the vehicle settle before the single-shot capture. The first sortie follows the
planned path out of home, the last one the planned path back; between sorties the vehicle leaves
and re-enters the plan vertically at the transit altitude (highest planned waypoint + margin),
where the planner's path is not available. Sorties are cut where the next one would exceed the
vehicle's item limit or its usable flight time (battery), estimated by :func:`sortie_time_s`.

Altitudes are either relative to home (``altitude_frame="relative"``, MAV_FRAME_GLOBAL_RELATIVE_ALT)
or AMSL (``"amsl"``, MAV_FRAME_GLOBAL), chosen explicitly by the caller.

The plan is a typed :class:`planning.plan_file.Plan` (home, vehicle and frame resolved once when
it was read); a plan.json mapping is accepted too and read into one at the entry points.
MAVLink ids are pymavlink's (common.xml).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from typing import Mapping

import numpy as np

from planning.config import VehicleConfig
from planning.errors import InfeasiblePlan, InputError
from planning.plan.flight_time import CAPTURE_S, leg_times_s
from planning.geodesy import LocalFrame
from planning.plan_file import Plan, Waypoint, as_plan

# MAVLink ids are named once, in gcs.mavlink_ids; these are the mission items' vocabulary
# (re-exported: M.NAV_WAYPOINT).
from .mavlink_ids import (DO_CHANGE_SPEED, DO_GIMBAL_MANAGER_CONFIGURE,
                          DO_GIMBAL_MANAGER_PITCHYAW, DO_MOUNT_CONTROL, FRAME_GLOBAL,
                          FRAME_GLOBAL_RELATIVE_ALT, FRAME_MISSION, IMAGE_START_CAPTURE,
                          INT_FRAME_TWINS, MISSION_TYPE_FENCE, MISSION_TYPE_MISSION,
                          MOUNT_MODE_MAVLINK_TARGETING, NAV_LAND, NAV_RETURN_TO_LAUNCH,
                          NAV_TAKEOFF, NAV_WAYPOINT)

log = logging.getLogger(__name__)

NAV_COMMANDS = frozenset({NAV_WAYPOINT, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF})

ALTITUDE_FRAMES = {"relative": FRAME_GLOBAL_RELATIVE_ALT, "amsl": FRAME_GLOBAL}
GIMBAL_MODES = ("manager", "mount")

# Transit altitude between sorties: this much above the highest planned waypoint.
TRANSIT_MARGIN_M = 5.0


@dataclass(frozen=True)
class RawItem:
    """One MAVLink MISSION_ITEM_INT. ``x``/``y`` are lat/lon · 1e7 (int) for positions,
    ``z`` the altitude (m, in ``frame``); params as in the MAV_CMD definition."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = MISSION_TYPE_MISSION


@dataclass(frozen=True)
class _Setup:
    """What every sortie of one plan shares."""

    home_lat_deg: float
    home_lon_deg: float
    home_alt_m: float           # AMSL
    frame: int
    gimbal: str
    vehicle: VehicleConfig
    transit_rel_m: float        # transit altitude above home
    local: LocalFrame           # the plan's frame (flight-time estimates)
    home_enu: np.ndarray


def _cmd(command: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0,
         frame=FRAME_MISSION) -> RawItem:
    return RawItem(0, frame, command, 0, 1, float(p1), float(p2), float(p3), float(p4),
                   int(x), int(y), float(z))


def _e7(deg: float) -> int:
    return int(round(deg * 1e7))


def transit_altitude_m(plan: Plan) -> float:
    """Transit height (m above home) the sorties fly to and from their first / last photo and
    that RTL uses (``RTL_RETURN_ALT``): the highest waypoint + TRANSIT_MARGIN_M, within the
    vehicle's ceiling and the geofence's, never below the highest waypoint or the vehicle's
    minimum altitude."""
    alt = plan.home_geodetic[2]
    v = plan.vehicle
    top_rel = max(w.alt_m for w in plan.waypoints) - alt
    ceiling_rel = float(v.max_altitude_m)
    if plan.geofence is not None and plan.geofence.max_altitude_m is not None:
        ceiling_rel = min(ceiling_rel, plan.geofence.max_altitude_m - alt)
    transit = min(top_rel + TRANSIT_MARGIN_M, ceiling_rel)
    return max(transit, top_rel, float(v.min_altitude_m))


def _setup(plan: Plan, altitude_frame: str, gimbal: str) -> _Setup:
    if altitude_frame not in ALTITUDE_FRAMES:
        raise InputError(f"altitude frame {altitude_frame!r}; allowed: "
                         f"{', '.join(ALTITUDE_FRAMES)}", key="altitude_frame")
    if gimbal not in GIMBAL_MODES:
        raise InputError(f"gimbal mode {gimbal!r}; allowed: {', '.join(GIMBAL_MODES)}",
                         key="gimbal")
    lat, lon, alt = plan.home_geodetic
    return _Setup(lat, lon, alt, ALTITUDE_FRAMES[altitude_frame], gimbal, plan.vehicle,
                  transit_altitude_m(plan), plan.frame, plan.home_enu)


def _z(s: _Setup, alt_amsl_m: float) -> float:
    return alt_amsl_m - s.home_alt_m if s.frame == FRAME_GLOBAL_RELATIVE_ALT else alt_amsl_m


def _nav(s: _Setup, lat: float, lon: float, alt_amsl: float, hold_s: float,
         yaw_deg: float) -> RawItem:
    return _cmd(NAV_WAYPOINT, hold_s, s.vehicle.acceptance_radius_m, 0.0, yaw_deg,
                _e7(lat), _e7(lon), _z(s, alt_amsl), frame=s.frame)


def _gimbal_item(s: _Setup, pitch_deg: float) -> RawItem:
    # Yaw 0 relative to the vehicle (flags 0 = follow): the waypoint yaws the vehicle itself.
    if s.gimbal == "manager":
        return _cmd(DO_GIMBAL_MANAGER_PITCHYAW, pitch_deg, 0.0, math.nan, math.nan, 0, 0, 0.0)
    return _cmd(DO_MOUNT_CONTROL, pitch_deg, 0.0, 0.0, 0.0, 0, 0, MOUNT_MODE_MAVLINK_TARGETING)


def _waypoint_items(s: _Setup, w: Waypoint) -> list[RawItem]:
    yaw = round(w.yaw_deg % 360.0, 6) % 360.0      # [0, 360), never 360.0
    if w.capture:
        return [_gimbal_item(s, w.gimbal_pitch_deg),
                _nav(s, w.lat_deg, w.lon_deg, w.alt_m, s.vehicle.hold_s, yaw),
                _cmd(IMAGE_START_CAPTURE, 0, 0, 1, 0)]
    if w.kind == "transit":
        return [_nav(s, w.lat_deg, w.lon_deg, w.alt_m, 0.0, math.nan)]
    return [_nav(s, w.lat_deg, w.lon_deg, w.alt_m, 0.0, yaw)]


def _header(s: _Setup, takeoff_rel_m: float) -> list[RawItem]:
    items = [_cmd(NAV_TAKEOFF, 0, 0, 0, math.nan, _e7(s.home_lat_deg), _e7(s.home_lon_deg),
                  _z(s, s.home_alt_m + takeoff_rel_m), frame=s.frame),
             _cmd(DO_CHANGE_SPEED, 1, s.vehicle.speed_m_s, -1, 0)]
    if s.gimbal == "manager":
        # -2: the mission takes primary control of all gimbals (device id 0).
        items.append(_cmd(DO_GIMBAL_MANAGER_CONFIGURE, -2, -2, -1, -1, 0, 0, 0.0))
    return items


def _above(s: _Setup, w: Waypoint) -> RawItem:
    return _nav(s, w.lat_deg, w.lon_deg, s.home_alt_m + s.transit_rel_m, 0.0, math.nan)


def _sortie_items(s: _Setup, body: list[Waypoint], first: bool, last: bool) -> list[RawItem]:
    if first:
        takeoff = max(float(s.vehicle.min_altitude_m), body[0].alt_m - s.home_alt_m)
        items = _header(s, takeoff)
    else:
        items = _header(s, s.transit_rel_m) + [_above(s, body[0])]
    for w in body:
        items += _waypoint_items(s, w)
    if not last:
        items.append(_above(s, body[-1]))
    items.append(_cmd(NAV_RETURN_TO_LAUNCH))
    return [replace(it, seq=i, current=int(i == 0)) for i, it in enumerate(items)]


def sortie_time_s(plan: Plan | Mapping, items: list[RawItem]) -> float:
    """Estimated flight time (s) of one sortie (:mod:`planning.plan.flight_time`): legs between its
    position items with a stop at take-off, at every waypoint that holds (the captures) and at
    home, holds, captures, and the return and descent to home."""
    s = _setup(as_plan(plan), "amsl" if items and items[0].frame == FRAME_GLOBAL else "relative",
               "manager")
    return _time_of(s, items)


def _time_of(s: _Setup, items: list[RawItem]) -> float:
    pts, stops = [s.home_enu], [True]
    t = 0.0
    for it in items:
        if it.command in (NAV_WAYPOINT, NAV_TAKEOFF):
            alt = it.z + s.home_alt_m if it.frame == FRAME_GLOBAL_RELATIVE_ALT else it.z
            pts.append(s.local.to_enu(it.x / 1e7, it.y / 1e7, alt)[0])
            hold = it.param1 if it.command == NAV_WAYPOINT else 0.0
            stops.append(it.command == NAV_TAKEOFF or hold > 0)
            t += hold
        elif it.command == IMAGE_START_CAPTURE:
            t += CAPTURE_S
    pts.append(s.home_enu)
    stops.append(True)
    return float(t + leg_times_s(np.asarray(pts), np.asarray(stops),
                                 float(s.vehicle.speed_m_s)).sum())


def _body(plan: Plan) -> list[Waypoint]:
    body = list(plan.waypoints[1:-1])
    if not body:
        raise InputError("the plan has no waypoint between its two home waypoints",
                         source="plan.json", key="waypoints")
    return body


def build_sorties(plan: Plan | Mapping, *, altitude_frame: str = "relative",
                  gimbal: str = "manager") -> list[list[RawItem]]:
    """Mission items of each sortie, each within the vehicle's ``max_mission_items`` and
    ``usable_flight_time_s`` (the plan's vehicle; the mission file's defaults where it gives
    none).

    Greedy in flight order: a sortie takes waypoints while the closed sortie still fits.
    Raises InfeasiblePlan when a single waypoint cannot be flown within one battery.
    """
    plan = as_plan(plan)
    s = _setup(plan, altitude_frame, gimbal)
    body_all = _body(plan)
    max_items = int(s.vehicle.max_mission_items)
    budget_s = float(s.vehicle.usable_flight_time_s)

    def fits(body: list[Waypoint], first: bool, last: bool) -> bool:
        items = _sortie_items(s, body, first, last)
        return len(items) <= max_items and _time_of(s, items) <= budget_s

    def infeasible(i: int) -> InfeasiblePlan:
        return InfeasiblePlan(
            f"waypoint {i + 1} cannot be reached and returned from within one sortie "
            f"(max_mission_items {max_items}, usable_flight_time_s {budget_s:.0f}); raise "
            "[vehicle] usable_flight_time_s or move home closer")

    sorties: list[list[Waypoint]] = []
    cur: list[Waypoint] = []
    for i, w in enumerate(body_all):
        # Only the sortie holding the plan's last waypoint returns along the planned path.
        last = i == len(body_all) - 1
        if fits(cur + [w], not sorties, last):
            cur = cur + [w]
            continue
        if not cur:
            raise infeasible(i)
        sorties.append(cur)     # fitted with a vertical exit when it took its last waypoint
        cur = [w]
        if not fits(cur, False, last):
            raise infeasible(i)
    sorties.append(cur)
    out = [_sortie_items(s, b, k == 0, k == len(sorties) - 1) for k, b in enumerate(sorties)]
    log.info("plan → %d sortie(s) of %s items", len(out), [len(o) for o in out])
    return out


def build_items(plan: Plan | Mapping, *, altitude_frame: str = "relative",
                gimbal: str = "manager") -> list[RawItem]:
    """All mission items of the plan as one sortie (no item or battery limit applied)."""
    plan = as_plan(plan)
    return _sortie_items(_setup(plan, altitude_frame, gimbal), _body(plan), first=True,
                         last=True)


def capture_waypoints(plan: Plan | Mapping) -> list[int]:
    """The plan waypoint index of each capture, in flight order (capture number → waypoint)."""
    return [i for i, w in enumerate(as_plan(plan).waypoints) if w.capture]


def _along_m(plan: Plan, a: int, b: int) -> float:
    e = np.asarray([w.enu_m for w in plan.waypoints[a:b + 1]], float)
    return float(np.linalg.norm(np.diff(e, axis=0), axis=1).sum())


def _hop_m(s: _Setup, wa: Waypoint, wb: Waypoint) -> float:
    top = s.home_alt_m + s.transit_rel_m
    return (top - wa.alt_m) + (top - wb.alt_m) + float(np.hypot(
        wb.enu_m[0] - wa.enu_m[0], wb.enu_m[1] - wa.enu_m[1]))


def refly_sorties(plan: Plan | Mapping, captures: list[int], *,
                  altitude_frame: str = "relative", gimbal: str = "manager"
                  ) -> list[tuple[list[RawItem], list[int]]]:
    """Sorties that take only the plan captures ``captures`` (capture numbers, e.g. the photos a
    camera never confirmed) again, each from its own station with its planned yaw, gimbal pitch
    and hold. Returns per sortie its items and the capture numbers of its capture items, in order.

    Route, in the plan's flight order: two consecutive captures are joined along the plan's own
    path (its waypoints between them flown without a hold or a photo) where that is shorter
    than a hop through the transit altitude; otherwise the vehicle climbs out vertically,
    crosses at the transit altitude and descends vertically onto the next station — the legs
    by which every later sortie enters and leaves the plan and RTL returns. No leg is one the
    plan's own flight does not already have or that a sortie split would not fly. Sorties are
    cut, as :func:`build_sorties` does, at the item limit and the usable flight time.
    """
    plan = as_plan(plan)
    s = _setup(plan, altitude_frame, gimbal)
    cap_wp = capture_waypoints(plan)
    bad = [c for c in captures if not 0 <= c < len(cap_wp)]
    if bad:
        raise InputError(f"capture {bad[0]} is not in the plan (0..{len(cap_wp) - 1})",
                         key="captures")
    order = sorted(set(int(c) for c in captures))
    if not order:
        raise InputError("no capture to fly again", key="captures")
    runs: list[list[int]] = [[order[0]]]
    for a, b in zip(order, order[1:]):
        wa, wb = cap_wp[a], cap_wp[b]
        if _along_m(plan, wa, wb) <= _hop_m(s, plan.waypoints[wa], plan.waypoints[wb]):
            runs[-1].append(b)
        else:
            runs.append([b])

    def run_items(run: list[int]) -> list[RawItem]:
        first, last = cap_wp[run[0]], cap_wp[run[-1]]
        wanted = {cap_wp[c] for c in run}
        items = [_above(s, plan.waypoints[first])]
        for i in range(first, last + 1):
            w = plan.waypoints[i]
            if i in wanted:
                items += _waypoint_items(s, w)
            else:       # on the plan's path between two stations: no hold, no photo
                items.append(_nav(s, w.lat_deg, w.lon_deg, w.alt_m, 0.0, math.nan))
        return items + [_above(s, plan.waypoints[last])]

    def sortie(group: list[list[int]]) -> list[RawItem]:
        items = _header(s, s.transit_rel_m)
        for run in group:
            items += run_items(run)
        items.append(_cmd(NAV_RETURN_TO_LAUNCH))
        return [replace(it, seq=i, current=int(i == 0)) for i, it in enumerate(items)]

    max_items = int(s.vehicle.max_mission_items)
    budget_s = float(s.vehicle.usable_flight_time_s)

    def fits(group: list[list[int]]) -> bool:
        items = sortie(group)
        return len(items) <= max_items and _time_of(s, items) <= budget_s

    # a run too long for one battery is flown capture by capture
    pieces = [p for run in runs for p in ([run] if fits([run]) else [[c] for c in run])]
    groups: list[list[list[int]]] = [[]]
    for piece in pieces:
        if not fits([piece]):
            raise InfeasiblePlan(f"capture {piece[0]} (waypoint {cap_wp[piece[0]]}) cannot be "
                                 "reached and returned from within one sortie")
        if groups[-1] and not fits(groups[-1] + [piece]):
            groups.append([])
        groups[-1].append(piece)
    out = [(sortie(g), [c for run in g for c in run]) for g in groups]
    log.info("re-flight of %d capture(s): %d sortie(s) of %s items", len(order), len(out),
             [len(o[0]) for o in out])
    return out


def capture_seqs(items: list[RawItem]) -> list[int]:
    """Sequence numbers of the capture items of one sortie."""
    return [it.seq for it in items if it.command == IMAGE_START_CAPTURE]


# What the MAVLink mission protocol promises to round-trip, and what it does not:
# - a global frame may come back as its _INT twin (PX4 stores lat/lon as integers and answers
#   MAV_FRAME_GLOBAL → GLOBAL_INT, GLOBAL_RELATIVE_ALT → GLOBAL_RELATIVE_ALT_INT,
#   GLOBAL_TERRAIN_ALT → GLOBAL_TERRAIN_ALT_INT); both mean the same altitude reference;
# - params and z travel as float32 (NaN = "not set" must stay NaN);
# - x/y are int32 degrees · 1e7 for positions: compared after that quantisation, exactly;
# - ``current`` is the vehicle's progress, not part of an item (the vehicle sets it), and for
#   fence vertices ``autocontinue`` means nothing (PX4 answers 0, with current 1 on vertex 0).
# Everything else (seq, command, mission type, autocontinue of mission items, every param)
# must come back as sent.
_SAME_FRAME = {**{k: k for k in range(64)}, **{v: k for k, v in INT_FRAME_TWINS.items()}}


def same_frame(a: int, b: int) -> bool:
    """Frames equal up to the INT/non-INT twin (0 ≡ 5, 3 ≡ 6, 10 ≡ 11)."""
    return _SAME_FRAME.get(int(a), int(a)) == _SAME_FRAME.get(int(b), int(b))


def item_differences(a: RawItem, b: RawItem, *, tol_z_m: float = 0.01) -> list[str]:
    """The fields in which read-back item ``b`` differs from sent item ``a`` (empty: same),
    by the round-trip rules above; each entry names the field and both values."""
    out = []
    if not same_frame(a.frame, b.frame):
        out.append(f"frame {a.frame} != {b.frame}")
    fields = ["seq", "command", "mission_type"]
    if a.mission_type != MISSION_TYPE_FENCE:
        fields.append("autocontinue")
    out += [f"{f} {getattr(a, f)} != {getattr(b, f)}" for f in fields
            if getattr(a, f) != getattr(b, f)]
    for f in ("x", "y"):
        if int(round(getattr(a, f))) != int(round(getattr(b, f))):
            out.append(f"{f} {getattr(a, f)} != {getattr(b, f)}")
    for f in ("param1", "param2", "param3", "param4"):
        pa, pb = float(getattr(a, f)), float(getattr(b, f))
        if math.isnan(pa) != math.isnan(pb) or (
                not math.isnan(pa) and abs(pa - pb) > 1e-4 * max(1.0, abs(pa))):
            out.append(f"{f} {pa} != {pb}")
    if not abs(a.z - b.z) <= tol_z_m:
        out.append(f"z {a.z} != {b.z}")
    return out


def same_item(a: RawItem, b: RawItem, *, tol_z_m: float = 0.01) -> bool:
    """Item equality after a round trip through the vehicle (see :func:`item_differences`)."""
    return not item_differences(a, b, tol_z_m=tol_z_m)


def resume_items(plan: Plan | Mapping, sortie: list[RawItem], next_seq: int, *,
                 altitude_frame: str = "relative",
                 gimbal: str = "manager") -> tuple[list[RawItem], list[int | None]]:
    """The rest of an interrupted sortie, flown from home after a battery swap.

    Starts again at the viewpoint of the first item not yet completed (its gimbal item, its
    waypoint, then on), entered vertically from the transit altitude, as later sorties are.
    Returns the items and, per item, the sequence number it had in ``sortie`` (None for the
    new take-off and entry items), so the flight log keeps counting in the original sortie.
    """
    s = _setup(as_plan(plan), altitude_frame, gimbal)
    if not 0 <= next_seq < len(sortie):
        raise InputError(f"resume item {next_seq} outside the sortie (0..{len(sortie) - 1})",
                         key="resume")
    # Back to the waypoint that item belongs to, and to the gimbal item before it.
    k = next_seq
    while k > 0 and sortie[k].command != NAV_WAYPOINT and sortie[k].command not in (
            NAV_RETURN_TO_LAUNCH, NAV_LAND):
        k -= 1
    if sortie[k].command == NAV_TAKEOFF or k <= 2:
        return list(sortie), list(range(len(sortie)))
    if k > 0 and sortie[k - 1].command in (DO_GIMBAL_MANAGER_PITCHYAW, DO_MOUNT_CONTROL):
        k -= 1
    rest = sortie[k:]
    first_nav = next((it for it in rest if it.command == NAV_WAYPOINT), None)
    header = _header(s, s.transit_rel_m)
    if first_nav is not None:
        header.append(_cmd(NAV_WAYPOINT, 0.0, s.vehicle.acceptance_radius_m, 0.0, math.nan,
                           first_nav.x, first_nav.y, _z(s, s.home_alt_m + s.transit_rel_m),
                           frame=s.frame))
    items = header + list(rest)
    origin = [None] * len(header) + [it.seq for it in rest]
    return [replace(it, seq=i, current=int(i == 0)) for i, it in enumerate(items)], origin
