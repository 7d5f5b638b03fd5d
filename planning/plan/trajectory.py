"""A flown trajectory: the waypoint sequence home → views → home, and its independent check.

:func:`waypoints_from_vertices` turns a camera-graph walk into waypoints: a vertical climb above
home to the first node's altitude, the graph vertices (a photo at the first visit of each, with
its look-at yaw and gimbal pitch), and the mirror-image descent. :func:`check_safety` re-checks
every invariant on the final waypoints with no trust in how they were made — it is applied to
every plan before it is written, whatever planner made it.

Metres above a restricted label (:func:`restricted_lengths`) are the 3D length of every leg —
climbs and descents over home included — over the label's area grown by
:data:`planning.tolerances.RESTRICTED_MARGIN_M`: the same function that gives the camera
graph's w_sem, so a tour the orienteering keeps within L_sem passes this check, and the plan's
metrics, zones, report and imported plans all quote the same figure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import labels as L
from ..airspace.model import Airspace
from ..config import Mission
from ..errors import InfeasiblePlan
from ..plan_file import Plan
from ..tour.graph import leg_ok


@dataclass(frozen=True, eq=False)
class Trajectory:
    """positions (n, 3) ENU; yaw_deg, pitch_deg (n,); capture (n,) bool; viewpoint (n,) graph
    vertex or -1; kind (n,) str: home | climb | view | transit."""

    positions: np.ndarray
    yaw_deg: np.ndarray
    pitch_deg: np.ndarray
    capture: np.ndarray
    viewpoint: np.ndarray
    kind: tuple[str, ...]

    @property
    def leg_lengths(self) -> np.ndarray:
        """(n - 1,) metres of each leg."""
        return np.linalg.norm(np.diff(self.positions, axis=0), axis=1)

    @property
    def length_m(self) -> float:
        """Path length, metres."""
        return float(self.leg_lengths.sum())

    @property
    def n_images(self) -> int:
        """Number of photos (capture waypoints)."""
        return int(self.capture.sum())

    def capture_leg_lengths(self) -> np.ndarray:
        """Distance flown from the previous capture (or home) to each capture."""
        cum = np.concatenate([[0.0], np.cumsum(self.leg_lengths)])
        at = cum[self.capture]
        return np.diff(np.concatenate([[0.0], at]))


def from_plan(plan: Plan) -> Trajectory:
    """The waypoints of a plan read back from disk as a :class:`Trajectory` (what the safety
    check walks); a waypoint without a recorded kind is home at either end, else view or
    transit by whether it captures."""
    n = len(plan.waypoints)
    kinds = tuple(w.kind or ("home" if i in (0, n - 1) else "view" if w.capture else "transit")
                  for i, w in enumerate(plan.waypoints))
    return Trajectory(plan.enu, np.array([w.yaw_deg for w in plan.waypoints]),
                      np.array([w.gimbal_pitch_deg for w in plan.waypoints]), plan.capture,
                      np.array([-1 if w.viewpoint is None else w.viewpoint
                                for w in plan.waypoints], dtype=np.int64), kinds)


def from_poses(home: np.ndarray, positions: np.ndarray, yaw_deg: np.ndarray,
               pitch_deg: np.ndarray, capture: np.ndarray, viewpoint: np.ndarray | None = None
               ) -> Trajectory:
    """Home → climb → poses → descent → home."""
    home = np.asarray(home, float)
    positions = np.asarray(positions, float).reshape(-1, 3)
    n = len(positions)
    vp = np.full(n, -1) if viewpoint is None else np.asarray(viewpoint)
    if n == 0:
        raise InfeasiblePlan("the plan has no viewpoint")
    up = np.array([home[0], home[1], positions[0, 2]])
    down = np.array([home[0], home[1], positions[-1, 2]])
    pos = np.vstack([home, up, positions, down, home])
    first_yaw = float(yaw_deg[0])
    yaw = np.concatenate([[first_yaw, first_yaw], yaw_deg, [yaw_deg[-1], yaw_deg[-1]]])
    pitch = np.concatenate([[0.0, 0.0], pitch_deg, [0.0, 0.0]])
    cap = np.concatenate([[False, False], capture, [False, False]])
    vps = np.concatenate([[-1, -1], vp, [-1, -1]])
    kind = ("home", "climb", *("view" if c else "transit" for c in capture), "climb", "home")
    return Trajectory(pos, yaw.astype(float), pitch.astype(float), cap.astype(bool),
                      vps.astype(np.int64), kind)


def waypoints_from_vertices(vertices: list[int], home_vertex: int, positions: np.ndarray,
                            yaw_deg: np.ndarray, pitch_deg: np.ndarray, home: np.ndarray
                            ) -> Trajectory:
    """A graph walk [home, v1, ..., vk, home] as a trajectory, photos at first visits."""
    inner = [v for v in vertices if v != home_vertex]
    if not inner:
        raise InfeasiblePlan("no viewpoint is reachable within the limits")
    seen: set[int] = set()
    cap = []
    for v in inner:
        cap.append(v not in seen)
        seen.add(v)
    inner = np.asarray(inner)
    return from_poses(home, positions[inner], yaw_deg[inner], pitch_deg[inner],
                      np.asarray(cap), inner)


def restricted_lengths(airspace: Airspace, traj: Trajectory, labels: tuple[int, ...]
                       ) -> np.ndarray:
    """(len(labels),) metres flown above each label: 3D length of every leg over the label's
    grown area (:meth:`planning.proxy.heightfield.HeightField.label_lengths`)."""
    a, b = traj.positions[:-1].copy(), traj.positions[1:].copy()
    return airspace.field.label_lengths(a, b, labels).sum(axis=0)


def _why_not_clear(airspace: Airspace, p: np.ndarray) -> str:
    f = airspace.field
    i, j, inside = f.cell_index(p[None, :2])
    if not (inside[0] and f.mapped[i[0], j[0]]):
        return "lies outside the mapped area (unknown airspace is not free)"
    return "is closer to an obstacle than its safety buffer"


def check_safety(mission: Mission, airspace: Airspace, traj: Trajectory) -> dict:
    """Raise InfeasiblePlan on the first violated invariant; return measured figures."""
    pos = traj.positions
    home = np.asarray(mission.vehicle.home_enu_m, float)
    if not (np.allclose(pos[0], home) and np.allclose(pos[-1], home)):
        raise InfeasiblePlan("the path is not closed at home")
    kinds = np.array(traj.kind)
    airborne = (kinds != "home")
    v = mission.vehicle
    z = pos[airborne, 2]
    if len(z) and (z.min() < v.min_altitude_m - 1e-6 or z.max() > v.max_altitude_m + 1e-6):
        raise InfeasiblePlan(f"altitude {z.min():.1f}..{z.max():.1f} m outside the vehicle "
                             f"limits {v.min_altitude_m}..{v.max_altitude_m} m")
    # Waypoints clear of every buffer (the climb/descent points above home included).
    clear = airspace.is_clear(pos[airborne])
    if not clear.all():
        k = np.flatnonzero(airborne)[np.flatnonzero(~clear)[0]]
        raise InfeasiblePlan(f"waypoint {k} at {np.round(pos[k], 1).tolist()} "
                             f"{_why_not_clear(airspace, pos[k])}")
    # Legs: every leg except the vertical take-off and landing over home.
    a, b = pos[:-1], pos[1:]
    vertical_home = (kinds[:-1] == "home") | (kinds[1:] == "home")
    check = ~vertical_home
    ok = leg_ok(airspace, a[check], b[check])
    if not ok.all():
        k = np.flatnonzero(check)[np.flatnonzero(~ok)[0]]
        raise InfeasiblePlan(f"leg {k} -> {k + 1} ({np.round(a[k], 1).tolist()} -> "
                             f"{np.round(b[k], 1).tolist()}) passes closer to an obstacle than "
                             "its buffer or over prohibited airspace")
    # The take-off and landing column over home keeps every obstacle's buffer all the way
    # down (only the ground itself may be closer), and lies inside the mapped area.
    i, j, inside = airspace.field.cell_index(home[None, :2])
    if not (inside[0] and airspace.field.mapped[i[0], j[0]]):
        raise InfeasiblePlan("home lies outside the mapped area")
    column = airspace.obstacle_clearance[i[0], j[0]]
    if column > home[2]:
        raise InfeasiblePlan(f"the take-off column over home passes within an obstacle's "
                             f"buffer below {column:.1f} m; move vehicle.home_enu_m to open "
                             "ground")
    if traj.length_m > mission.optimization.max_length_m + 1e-6:
        raise InfeasiblePlan(f"path length {traj.length_m:.0f} m exceeds "
                             f"optimization.max_length_m {mission.optimization.max_length_m:g} m")
    pro = airspace.is_prohibited(pos[traj.capture, :2])
    if pro.any():
        raise InfeasiblePlan("a viewpoint lies above prohibited airspace")
    used = restricted_lengths(airspace, traj, airspace.restricted_labels)
    for l, lim, u in zip(airspace.restricted_labels, airspace.restricted_limits_m, used):
        if u > lim + 1e-6:
            raise InfeasiblePlan(f"{u:.1f} m flown above {L.name_of(l)}, over its limit of "
                                 f"{lim:g} m")
    return {L.name_of(l): float(u) for l, u in zip(airspace.restricted_labels, used)}
