"""Holes after a flight and the follow-up that flies them (issue 28: planning.plan.holes,
planning.pipeline.plan_followup)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from planning import labels as L
from planning.config import AirspaceConfig
from planning.errors import InputError
from planning.pipeline import followup_mission, plan_followup, trajectory_views
from planning.plan import holes as H
from planning.viewpoints.visibility import Views


def _views(pairs, n_views, n_points):
    """Views from (viewpoint, point, segment, reward) tuples."""
    vp, sp, seg, rw = (np.array(c) for c in zip(*pairs))
    k = len(vp)
    return Views(vp.astype(np.int32), sp.astype(np.int32), np.full(k, 10.0, np.float32),
                 np.full(k, 30.0, np.float32), seg.astype(np.int8), rw.astype(float),
                 np.zeros(n_views), np.zeros(n_views), n_views, n_points)


def test_each_point_gets_the_reason_a_photogrammetrist_would_give():
    # Point 0: two usable photos from two directions. Point 1: two photos from one direction.
    # Point 2: in frame, but beyond d_max / the incidence limits (reward 0). Point 3: in no
    # photo. Point 4: seen from two directions only by a photo that was not taken (view 3).
    views = _views([(0, 0, 0, 1.0), (1, 0, 2, 1.0), (0, 1, 1, 1.0), (1, 1, 1, 0.8),
                    (2, 2, 0, 0.0), (0, 4, 0, 1.0), (3, 4, 3, 1.0)], 4, 5)
    up, west = (0, 0, 1), (-1, 0, 0)
    h = H.find_holes(views, np.array([0, 1, 2]), 3, np.array([up, west, west, up, west]))
    assert h.reason.tolist() == [H.COVERED, H.FEW_DIRECTIONS, H.TOO_FAR_OR_OBLIQUE, H.NOT_SEEN,
                                 H.FEW_DIRECTIONS]
    assert h.segments.tolist() == [2, 1, 0, 0, 1]
    assert h.mask.tolist() == [False, True, True, True, True]
    s = h.summary()
    assert (s["holes"], s["hole_share"]) == (4, 0.8)
    assert s["by_reason"] == {"not seen": 1, "too far or oblique": 1, "too few directions": 2}
    assert s["by_part"] == {"roof": 1, "west façade": 3}
    # Taking the fourth photo closes point 4; asking for three directions opens point 0.
    assert H.find_holes(views, np.arange(4), 3, np.zeros((5, 3)) + up).reason[4] == H.COVERED
    assert H.find_holes(views, np.arange(3), 3, np.zeros((5, 3)) + up,
                        min_directions=3).reason[0] == H.FEW_DIRECTIONS


def test_surface_parts_by_normal():
    n = np.array([(0, 0, 1), (0, 0, -1), (0, 1, 0), (1, 0, 0), (0, -1, 0), (-1, 0, 0),
                  (0.3, 0.3, 0.9), (0.6, 0.6, 0.5), (-0.9, 0.1, -0.4)])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert H.surface_parts(n).tolist() == [H.ROOF, H.UNDERSIDE, H.NORTH, H.EAST, H.SOUTH,
                                           H.WEST, H.ROOF, H.EAST, H.WEST]


def test_a_followup_counts_the_restricted_metres_already_flown(house):
    mission, _ = house
    m = replace(mission, airspace=AirspaceConfig(restricted={L.STREET: 15.0, L.WATER: 5.0}))
    left = followup_mission(m, {L.STREET: 9.5, L.WATER: 8.0}).airspace.restricted
    assert left == {L.STREET: 5.5, L.WATER: 0.0}


@pytest.fixture(scope="module")
def west_gap(house):
    """A first flight with a photo from every candidate viewpoint except those west of the
    House (the sortie that flew the west side was lost); the holes that leaves, and those
    that even every candidate photo together leaves."""
    mission, site = house
    views, normals = site.views, site.target.normals
    everything = H.find_holes(views, np.arange(views.n_views),
                              mission.requirements.views_per_point, normals)
    west_of = site.viewpoints.positions_enu[:, 0] < site.target.points[:, 0].min()
    taken = np.flatnonzero(~west_of)
    holes = H.find_holes(views, taken, mission.requirements.views_per_point, normals)
    return mission, site, holes, everything


def test_a_followup_flies_back_to_the_facade_whose_photos_are_missing(west_gap):
    mission, site, holes, everything = west_gap
    # The lost photos' holes: the west façade most, then what only they saw (the west ends of
    # the north and south façades, the roof's west edge). The holes every candidate leaves
    # (ground-level corners, ...) are not this test's: they would draw a follow-up anywhere.
    lost = holes.mask & ~everything.mask
    x = site.target.points[:, 0]
    west_part = x < x.min() + 0.5 * (x.max() - x.min())
    assert lost.sum() > 100 and (holes.part[lost] == H.WEST).mean() > 0.5
    assert west_part[lost].mean() > 0.85
    kept = np.flatnonzero(site.viewpoints.positions_enu[:, 0] >= x.min())   # the flight's
    taken = (site.viewpoints.positions_enu[kept], site.views.yaw_deg[kept],
             site.views.pitch_deg[kept])
    out = plan_followup(mission, lost, {}, taken=taken)
    assert out.result.plan["followup"]["holes"] == int(lost.sum())
    assert out.result.site.views.prior is not None          # the flight's photos count
    assert not (out.unreachable & ~lost).any()                  # only holes are reported
    traj = out.result.trajectory
    caps = traj.positions[traj.capture]
    # It goes back to the west and not round to the east, where nothing was lost: most
    # photos west of the building's middle, none east of its east wall (oblique views of the
    # roof's west slope and of the north and south façades' west ends come from above and
    # beside the building).
    assert (caps[:, 0] < x.min() + 0.5 * (x.max() - x.min())).mean() > 0.8
    assert (caps[:, 0] < x.max()).all(), np.sort(caps[:, 0] - x.max())[-3:]
    # Scored on the holes it was planned for (its site's target is the holes, its views start
    # from the flight's photos), it closes nearly all it can, and none of those it reported
    # as unreachable.
    fsite, sub = out.result.site, np.flatnonzero(lost)
    assert np.array_equal(fsite.target.points, site.target.points[sub])
    fu = H.find_holes(*trajectory_views(fsite, traj), mission.requirements.views_per_point,
                      fsite.target.normals)
    closable = ~out.unreachable[sub]
    assert closable.sum() > 100 and fu.mask[~closable].all()
    assert (~fu.mask[closable]).mean() >= 0.9, (~fu.mask[closable]).mean()


def test_holes_no_safe_viewpoint_sees_are_reported_and_not_planned(west_gap):
    mission, site, _, everything = west_gap
    # What every candidate photo leaves open (aimed at the whole building). Aimed at those
    # points alone a few become closable and are planned for; the rest is reported. Asked
    # again for what it reported, the follow-up comes to holes it can only report: no plan.
    asked = everything.mask
    for _ in range(4):
        out = plan_followup(mission, asked, {})
        assert out.unreachable.any() and not (out.unreachable & ~asked).any()
        if out.result is None:
            break
        asked = out.unreachable
    assert out.result is None and (out.unreachable == asked).all()
    assert (H.surface_parts(site.target.normals)[asked] != H.ROOF).mean() > 0.5
    with pytest.raises(InputError, match="holes: the holes were measured on a target of 3 "
                                         "surface points; this mission's target has"):
        plan_followup(mission, np.ones(3, bool), {})
