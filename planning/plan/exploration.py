"""Exploration flight: a nadir survey grid at a safe altitude (paper §3.2, §4.1).

The proxy model comes from "a series of nadir or oblique images encompassing the object of
interest and its surrounding environment ... via commonly used predefined flight planning
systems resulting in grid-like ... patterns". The paper's House scene used 10 nadir images at
70 m. We plan the usual photogrammetric block:

- footprint on the ground at altitude ``h`` above the ground plane (z = 0 in ENU):
  ``W = h · sensor_width / f`` across track (image width east–west, yaw 0),
  ``H = h · sensor_height / f`` along track (north–south);
- flight lines run north–south, spaced ``W · (1 − side_overlap)``; photos along a line every
  ``H · (1 − front_overlap)``; both spacings are shrunk to fit the area evenly, so the overlaps
  are at least the requested ones;
- camera centres span the area shrunk by half a footprint and grown by one spacing at each end,
  so the area's borders are seen from at least two positions along and across track (the
  minimum for triangulating them);
- lines are flown in a serpentine, yaw 0 (image top north) and gimbal −90° throughout; the
  vehicle climbs vertically above home to the survey altitude first and returns the same way;
- the geofence is the rectangle around everything flown (home included) plus
  :data:`FENCE_MARGIN_M`, with the vehicle's ceiling.

The result follows the plan.json contract (planning/plan_file.py) so the ground-control code flies
it like any plan. Pure: the CLI checks it against the mission's proxy (planning/plan/safety.py)
and writes it (planning.plan_file.write_plan_dir).
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass

import numpy as np

from ..airspace.model import DEFAULT_TARGET_HALF_SIZE_M, needed_half_size
from ..config import Mission
from ..errors import InfeasiblePlan, InputError

log = logging.getLogger(__name__)

DEFAULT_ALTITUDE_M = 70.0
DEFAULT_FRONT_OVERLAP = 0.80
DEFAULT_SIDE_OVERLAP = 0.70
# Horizontal margin of the geofence around everything the exploration flight flies over.
FENCE_MARGIN_M = 10.0


@dataclass(frozen=True)
class SurveyGrid:
    """Capture positions in flight order and the grid's figures."""

    positions_enu: np.ndarray      # (n, 3) metres
    yaw_deg: float
    pitch_deg: float
    footprint_m: tuple[float, float]      # (across track W, along track H) on the ground
    spacing_m: tuple[float, float]        # (between lines, between photos)
    overlap: tuple[float, float]          # achieved (side, front)
    gsd_m: float


def _axis(lo: float, hi: float, footprint: float, spacing: float) -> np.ndarray:
    """Centres along one axis (see module docstring)."""
    a, b = lo + footprint / 2 - spacing, hi - footprint / 2 + spacing
    centre = 0.5 * (lo + hi)
    if b - a <= 0:
        # Area smaller than footprint + 2 spacings: two positions one spacing apart.
        return np.array([centre - spacing / 2, centre + spacing / 2])
    n = int(np.ceil((b - a) / spacing - 1e-9)) + 1
    return np.linspace(a, b, n)


# More photos than this is not an exploration (hours of flight, a proxy no laptop builds in
# the field): a typo in the altitude or the area. Refused before the grid is built (2 m over a
# 2 km square would be 7.6e8 positions).
MAX_SURVEY_PHOTOS = 5000


def survey_grid(area_min_xy, area_max_xy, camera, altitude_m: float,
                front_overlap: float = DEFAULT_FRONT_OVERLAP,
                side_overlap: float = DEFAULT_SIDE_OVERLAP) -> SurveyGrid:
    """Nadir grid over the rectangle ``area_min_xy``..``area_max_xy`` (ENU metres)."""
    for name, v in (("front_overlap", front_overlap), ("side_overlap", side_overlap)):
        if not 0.0 <= v < 0.95:
            raise InputError(f"{v} out of range; allowed 0 <= overlap < 0.95", key=name)
    if not altitude_m > 0:
        raise InputError(f"{altitude_m} out of range; allowed > 0 m", key="altitude_m")
    lo, hi = np.asarray(area_min_xy, float), np.asarray(area_max_xy, float)
    if not (hi > lo).all():
        raise InputError(f"empty survey area {lo.tolist()}..{hi.tolist()}", key="area")
    w = altitude_m * camera.sensor_width_mm / camera.focal_length_mm
    h = w * camera.image_height_px / camera.image_width_px   # square pixels (camera.py)
    xs = _axis(lo[0], hi[0], w, w * (1 - side_overlap))
    ys = _axis(lo[1], hi[1], h, h * (1 - front_overlap))
    if len(xs) * len(ys) > MAX_SURVEY_PHOTOS:
        raise InputError(f"the survey would take {len(xs) * len(ys):,} photos (footprint "
                         f"{w:.1f} x {h:.1f} m at {altitude_m:g} m over "
                         f"{hi[0] - lo[0]:.0f} x {hi[1] - lo[1]:.0f} m); allowed at most "
                         f"{MAX_SURVEY_PHOTOS:,}: fly higher or survey a smaller area",
                         key="altitude_m")
    sx = float(xs[1] - xs[0]) if len(xs) > 1 else w
    sy = float(ys[1] - ys[0]) if len(ys) > 1 else h
    pos = []
    for i, x in enumerate(xs):
        for y in (ys if i % 2 == 0 else ys[::-1]):
            pos.append((x, y, altitude_m))
    return SurveyGrid(positions_enu=np.array(pos), yaw_deg=0.0, pitch_deg=-90.0,
                      footprint_m=(w, h), spacing_m=(sx, sy),
                      overlap=(1 - sx / w, 1 - sy / h),
                      gsd_m=float(camera.gsd_at(altitude_m)))


def _path_length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def exploration_plan(mission: Mission, area_min_xy, area_max_xy,
                     altitude_m: float | None = None,
                     front_overlap: float = DEFAULT_FRONT_OVERLAP,
                     side_overlap: float = DEFAULT_SIDE_OVERLAP) -> dict:
    """plan.json (dict) of the exploration flight.

    ``altitude_m`` is ENU height above the ground plane; None means the paper's 70 m, or the
    vehicle's ceiling (home + ``vehicle.max_altitude_m``) when that is lower. An explicit
    altitude above the ceiling or below the floor is :class:`InfeasiblePlan`.
    """
    veh = mission.vehicle
    home = np.asarray(veh.home_enu_m, float)
    ceiling = home[2] + veh.max_altitude_m
    floor = home[2] + veh.min_altitude_m
    if altitude_m is None:
        altitude_m = min(DEFAULT_ALTITUDE_M, ceiling)
        if altitude_m < DEFAULT_ALTITUDE_M:
            log.warning("exploration altitude lowered from %.0f m to the vehicle ceiling %.1f m "
                        "(vehicle.max_altitude_m)", DEFAULT_ALTITUDE_M, altitude_m)
    if altitude_m > ceiling + 1e-9:
        raise InfeasiblePlan(f"exploration altitude {altitude_m:.1f} m is above the vehicle "
                             f"ceiling {ceiling:.1f} m (home + vehicle.max_altitude_m); lower "
                             "--altitude or raise the limit in the mission")
    if altitude_m < floor - 1e-9:
        raise InfeasiblePlan(f"exploration altitude {altitude_m:.1f} m is below the vehicle "
                             f"floor {floor:.1f} m (home + vehicle.min_altitude_m)")
    grid = survey_grid(area_min_xy, area_max_xy, mission.camera, altitude_m, front_overlap,
                       side_overlap)
    above_home = np.array([home[0], home[1], altitude_m])
    path = np.vstack([home, above_home, grid.positions_enu, above_home, home])
    kinds = (["home", "transit"] + ["view"] * len(grid.positions_enu) + ["transit", "home"])
    frame = mission.frame
    lat, lon, alt = frame.to_geodetic(path)
    waypoints = []
    for i, (p, kind) in enumerate(zip(path, kinds)):
        capture = kind == "view"
        waypoints.append({
            "enu_m": [round(float(x), 4) for x in p],
            "lat_deg": float(lat[i]), "lon_deg": float(lon[i]), "alt_m": float(alt[i]),
            "yaw_deg": grid.yaw_deg, "gimbal_pitch_deg": grid.pitch_deg if capture else 0.0,
            "capture": capture, "kind": kind, "viewpoint": None})
    length = _path_length(path)
    cam = mission.camera
    # Geofence: the flown rectangle (home included) plus a margin; ceiling = the vehicle's.
    lo_xy = path[:, :2].min(axis=0) - FENCE_MARGIN_M
    hi_xy = path[:, :2].max(axis=0) + FENCE_MARGIN_M
    ring = np.array([[lo_xy[0], lo_xy[1]], [hi_xy[0], lo_xy[1]], [hi_xy[0], hi_xy[1]],
                     [lo_xy[0], hi_xy[1]]])
    flat, flon, _ = frame.to_geodetic(np.column_stack([ring, np.zeros(4)]))
    return {
        "frame": {"origin_lat_deg": frame.origin_lat_deg, "origin_lon_deg": frame.origin_lon_deg,
                  "origin_alt_m": frame.origin_alt_m},
        "waypoints": waypoints,
        "metrics": {
            "path_length_m": length,
            "images": len(grid.positions_enu),
            "restricted_length_m": {},
            "prohibited_viewpoints": 0,
            "predicted": {"gsd_cm": 100.0 * grid.gsd_m,
                          "footprint_m": list(grid.footprint_m),
                          "spacing_m": list(grid.spacing_m),
                          "side_overlap": grid.overlap[0], "front_overlap": grid.overlap[1]},
            "timings_s": {},
            "flight_time_s": length / veh.speed_m_s + veh.hold_s * len(grid.positions_enu),
        },
        "geofence": {"inclusion": [[float(a), float(o)] for a, o in zip(flat, flon)],
                     "exclusions": [],
                     "inclusion_enu": [[float(x), float(y)] for x, y in ring],
                     "exclusions_enu": [],
                     "max_altitude_m": float(mission.scene.origin_alt_m + ceiling)},
        "mission_file": str(mission.path),
        "planner": "exploration",
        "exploration": {"altitude_m": altitude_m, "area_min_xy": [float(v) for v in area_min_xy],
                        "area_max_xy": [float(v) for v in area_max_xy],
                        "requested_front_overlap": front_overlap,
                        "requested_side_overlap": side_overlap},
        "camera": asdict(cam),
        "vehicle": asdict(veh),
    }


def default_area(mission: Mission, scene_extent: tuple[np.ndarray, np.ndarray] | None = None,
                 half_size_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Survey rectangle: ``half_size_m`` around the target seed when given, else the square the
    planner will fly near (:func:`needed_half_size`) — clipped to the ground-truth scene extent
    when known (a synthetic world ends there; photos beyond it would show only sky)."""
    seed = np.asarray(mission.target.seed_enu_m[:2], float)
    if half_size_m is not None:
        if not half_size_m > 0:
            raise InputError(f"{half_size_m} out of range; allowed > 0 m", key="half_size_m")
        return seed - half_size_m, seed + half_size_m
    need = needed_half_size(mission)
    lo, hi = seed - need, seed + need
    if scene_extent is not None:
        lo = np.maximum(lo, np.asarray(scene_extent[0][:2], float))
        hi = np.minimum(hi, np.asarray(scene_extent[1][:2], float))
    return lo, hi


def coverage_note(mission: Mission, area_min_xy, area_max_xy,
                  target_half_size_m: float = DEFAULT_TARGET_HALF_SIZE_M) -> str:
    """One line for the operator: what the survey covers and whether it spans what the planner
    will fly near (box + largest buffer for a target within ``target_half_size_m`` of its
    seed), or by how much it falls short on which side."""
    seed = np.asarray(mission.target.seed_enu_m[:2], float)
    lo, hi = np.asarray(area_min_xy, float), np.asarray(area_max_xy, float)
    need = needed_half_size(mission, target_half_size_m)
    short = {"west": lo[0] - (seed[0] - need), "south": lo[1] - (seed[1] - need),
             "east": (seed[0] + need) - hi[0], "north": (seed[1] + need) - hi[1]}
    head = (f"survey covers x {lo[0]:.1f}..{hi[0]:.1f}, y {lo[1]:.1f}..{hi[1]:.1f} m; the "
            f"planner flies near seed ± {need:.0f} m (a target within {target_half_size_m:g} m of "
            f"the seed + d_max {mission.d_max_m:.1f} m + box margin + largest buffer)")
    gaps = {k: v for k, v in short.items() if v > 0.5}
    if not gaps:
        return head + ": covered"
    return head + ": short by " + ", ".join(f"{v:.1f} m {k}" for k, v in gaps.items()) + (
        " — objects there are unknown or seen by few photos; `gcs plan` keeps viewpoints, "
        "legs and the take-off the largest buffer inside the survey (unless the mission's "
        "[viewpoints] survey_edge_buffer_m accepts less) and warns")
