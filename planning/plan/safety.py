"""Every plan that can be flown is checked: one safety verdict for plans from any command.

``gcs plan`` refuses to write a plan that fails :func:`planning.plan.trajectory.check_safety`; the
other writers (``gcs explore-plan``, ``gcs import-plan``) write what they were asked for, but
with the same check's verdict in plan.json's ``safety`` block, so ``gcs upload`` / ``gcs fly``
can refuse an unsafe plan before they connect (``--accept-unsafe`` to override, with the
reasons shown). The check is the planner's own, against the mission's proxy: the airspace
(occupancy, buffers, prohibited and restricted labels) is built from the proxy and the target
exactly as for planning, and the plan's waypoints are checked with no trust in how they were
made.

Choices:
- The plan is held to its own vehicle block (home, altitude limits): an imported plan takes off
  where its author put home, and the check asks whether *that* flight is safe here.
- A plan in another frame than the mission's cannot be checked (its ENU coordinates mean other
  places): unsafe, saying so.
- No mission (an import without ``--mission``) or no proxy file: unsafe, "not checked" — an
  unchecked plan is flown only when the operator accepts it explicitly.
- ``check_safety`` stops at the first violated invariant, so ``reasons`` holds that one.
- The check takes the take-off and the landing as vertical columns over home (it checks the
  column, not those legs). A foreign plan may leave home on a slant (a first waypoint without a
  take-off item); ``gcs fly`` flies that as a vertical take-off to the first waypoint's altitude
  and a level leg (:mod:`gcs.mission_items`), and the landing as a return at altitude and a
  descent (RTL), so the check is applied to that path (:func:`as_flown`).
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from ..config import Mission
from ..errors import InfeasiblePlan
from ..plan_file import Plan, Safety, as_plan

log = logging.getLogger(__name__)

# Frames whose origins differ by less than this (m, horizontally and vertically) are the same.
SAME_FRAME_M = 0.01
# A leg from or to home counts as vertical when it moves less than this horizontally (m).
VERTICAL_M = 0.05


def mission_airspace(mission: Mission):
    """The planner's airspace of the mission (proxy → target → occupancy and restrictions)."""
    from ..airspace.model import build_airspace
    from ..proxy.model import ProxyModel
    from ..semantics.target import extract_target

    proxy = ProxyModel.from_ply(mission.scene.proxy)
    target = extract_target(proxy, mission.target.seed_enu_m,
                            surface_spacing_m=mission.target.surface_spacing_m,
                            seed_radius_m=mission.target.seed_radius_m,
                            source=str(mission.scene.proxy))
    return build_airspace(mission, proxy, target)


def not_checked(why: str) -> Safety:
    """The verdict of a plan that could not be checked (``why``): unsafe, checked against
    nothing."""
    return Safety(False, (f"not checked: {why}",), None)


def check_plan(plan: Plan, mission: Mission | None, airspace=None) -> Safety:
    """The safety verdict of ``plan`` against ``mission``'s proxy (``airspace``: the mission's,
    when the caller has it already)."""
    if mission is None:
        return not_checked("no mission file, so no proxy to hold the plan against "
                           "(give --mission)")
    proxy = str(mission.scene.proxy)
    if airspace is None and not mission.scene.proxy.exists():
        return not_checked(f"the mission's proxy {proxy} does not exist")
    s = mission.scene
    off = plan.frame.to_enu(s.origin_lat_deg, s.origin_lon_deg, s.origin_alt_m)[0]
    if abs(off).max() > SAME_FRAME_M:
        return Safety(False, (f"the plan's frame origin lies {abs(off).max():.1f} m from the "
                              f"mission's; its coordinates cannot be checked against "
                              f"{proxy}",), proxy)
    from .trajectory import check_safety

    airspace = airspace if airspace is not None else mission_airspace(mission)
    try:
        check_safety(replace(mission, vehicle=plan.vehicle), airspace, as_flown(plan))
    except InfeasiblePlan as e:
        log.warning("plan is not safe against %s: %s", proxy, e)
        return Safety(False, (str(e),), proxy)
    return Safety(True, (), proxy)


def as_flown(plan: Plan):
    """The plan's trajectory with slanted legs out of / into home replaced by what is flown: a
    vertical climb above home to the next waypoint's altitude (at least the vehicle's floor)
    and, on the way back, a level return above home before the descent."""
    from .trajectory import Trajectory, from_plan

    t = from_plan(plan)
    pos, n = t.positions, len(t.positions)
    home = plan.home_enu
    floor = home[2] + plan.vehicle.min_altitude_m
    ins: list[tuple[int, np.ndarray]] = []      # (insert before index, position)
    if n >= 2 and np.hypot(*(pos[1, :2] - pos[0, :2])) > VERTICAL_M:
        ins.append((1, np.array([pos[0, 0], pos[0, 1], max(pos[1, 2], floor)])))
    if n >= 2 and np.hypot(*(pos[-1, :2] - pos[-2, :2])) > VERTICAL_M:
        ins.append((n - 1, np.array([pos[-1, 0], pos[-1, 1], max(pos[-2, 2], floor)])))
    if not ins:
        return t
    at = [k for k, _ in ins]
    kinds = list(t.kind)
    for k in reversed(at):
        kinds.insert(k, "transit")
    return Trajectory(np.insert(pos, at, [p for _, p in ins], axis=0),
                      np.insert(t.yaw_deg, at, 0.0), np.insert(t.pitch_deg, at, 0.0),
                      np.insert(t.capture, at, False), np.insert(t.viewpoint, at, -1),
                      tuple(kinds))


def checked(plan, mission: Mission | None, airspace=None, source: str = "plan") -> Plan:
    """``plan`` (a Plan or a plan.json mapping) with its safety verdict against ``mission``:
    what every writer of a flyable plan hands to :func:`planning.plan_file.write_plan_dir`."""
    plan = as_plan(plan, source)
    return plan.with_safety(check_plan(plan, mission, airspace))
