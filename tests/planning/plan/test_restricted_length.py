"""Metres above restricted labels, as flown: the planner's figure (3D length over the label's
area grown by RESTRICTED_MARGIN_M) against an independent accounting on the TRUE scene
(:func:`simworld.path_truth.true_label_metres`: the path sampled every 0.1 m, the true label
below each sample by a ray cast straight down onto the ground-truth mesh; the same accounting
prints its figures in ``tools/bench_plan.py --restricted-audit``). It must never exceed the
planner's figure by more than one grid spacing; the planner's figure, in turn, is the one the
orienteering kept within the limit and ``check_safety`` re-checked.
"""

from __future__ import annotations

import functools
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import open3d as o3d
import pytest
import shapely

from planning import labels as L
from planning.config import load_mission
from planning.errors import InfeasiblePlan
from planning.tour.orienteering import expand, metric_closure, reward_nodes, solve
from planning.pipeline import make_plan, zones
from planning.proxy.heightfield import HeightField
from planning.proxy.model import ProxyModel
from simworld.path_truth import STEP_M, true_label_metres as true_restricted_m
from simworld.raycast_proxy import proxy_from_nadir_rays
from simworld.synthetic import SyntheticScene, build_scene
from planning.plan.trajectory import check_safety, from_poses, restricted_lengths, \
    waypoints_from_vertices

from conftest import ROOT, write_mission

# Random layouts whose target has a street 7-8 m away and lies well inside the map (picked with
# build_scene("random", s) over seeds 1-24: many put the target at the map's border, a road
# through it or 18-25 m away; a street area in the planning box is asserted below).
RANDOM_SEEDS = (3, 6, 16)


def _scene_of(lo, hi, faces_xy, labels) -> SyntheticScene:
    """Flat terrain at z = 0 from axis-aligned rectangles (x0, y0, x1, y1), one label each."""
    v, t = [], []
    for k, (x0, y0, x1, y1) in enumerate(faces_xy):
        v += [(x0, y0, 0), (x1, y0, 0), (x1, y1, 0), (x0, y1, 0)]
        t += [(4 * k, 4 * k + 1, 4 * k + 2), (4 * k, 4 * k + 2, 4 * k + 3)]
    n = len(t)
    return SyntheticScene("hand", 0, np.array(v, float), np.array(t, np.int32),
                          np.repeat(np.asarray(labels, np.uint8), 2), np.zeros(n, np.int32),
                          np.full((n, 3), 128, np.uint8), 0, np.zeros(3),
                          np.array([*lo, 0.0]), np.array([*hi, 30.0]))


@functools.lru_cache(maxsize=1)
def _street_site():
    """A 6 m street (x -3..3) across 40 x 40 m of lawn; its nadir proxy and height field."""
    gt = _scene_of((-20, -20), (20, 20),
                   [(-20, -20, -3, 20), (-3, -20, 3, 20), (3, -20, 20, 20)],
                   [L.LOW_VEGETATION, L.STREET, L.LOW_VEGETATION])
    proxy = proxy_from_nadir_rays(gt, seed=1)
    return gt, HeightField.from_proxy(proxy, (-20, -20), (20, 20))


def test_a_climb_above_a_street_counts_in_full():
    gt, f = _street_site()
    # Level 6 m across the street, a 15 m vertical climb above its middle, a slanted leg.
    path = np.array([[-8.0, 0, 10], [0.0, 0, 10], [0.0, 0, 25], [8.0, 0, 31]])
    truth = true_restricted_m(path, gt, (L.STREET,))[0]
    assert truth == pytest.approx(3 + 15 + 3.75, abs=0.2)       # 3 + 15 + 3/8 of the 10 m slant
    per_leg = f.label_lengths(path[:-1], path[1:], (L.STREET,))[:, 0]
    # The climb wholly; the level and slanted legs over the street grown by 1.5-2 m.
    assert per_leg[1] == pytest.approx(15.0)
    assert 3 + 1.5 <= per_leg[0] <= 3 + 2.0 + STEP_M + 1e-9
    assert 10 * (3 + 1.5) / 8 <= per_leg[2] <= 10 * (3 + 2.0) / 8 + STEP_M + 1e-9
    assert truth <= per_leg.sum()
    # Orientation-free, so a graph edge and the leg flying it backwards agree to the bit.
    back = f.label_lengths(path[::-1][:-1], path[::-1][1:], (L.STREET,))[::-1, 0]
    assert np.array_equal(back, per_leg)


def test_take_off_and_landing_above_a_street_count_against_its_limit():
    gt, f = _street_site()
    home = np.array([1.0, -10.0, 0.0])                # on the street
    traj = from_poses(home, np.array([[10.0, -10, 12], [10.0, 10, 12], [10.0, -10, 12]]),
                      np.zeros(3), np.zeros(3), np.array([True, True, False]))
    got = restricted_lengths(SimpleNamespace(field=f), traj, (L.STREET,))[0]
    truth = true_restricted_m(traj.positions, gt, (L.STREET,))[0]
    assert truth == pytest.approx(12 + 2 + 2 + 12, abs=0.2)     # climb, 2 m level out and back
    # Both 12 m columns wholly; each 2 m level piece grown by 1.5-2 m.
    assert 24 + 2 * (2 + 1.5) <= got <= 24 + 2 * (2 + 2.0) + 4 * STEP_M


def test_the_grown_street_area_covers_the_true_street_near_its_border():
    # The margin's justification on the embedded scenes: every true street point (not under a
    # building) lies inside the proxy's street area grown by RESTRICTED_MARGIN_M, and not all of
    # them inside the area itself (so the margin is needed, not decoration).
    rng = np.random.default_rng(0)
    outside_raw = 0
    for name in ("house", "lshape", "random"):
        if name == "random":
            gt = build_scene("random", RANDOM_SEEDS[0])
            proxy = proxy_from_nadir_rays(gt, seed=RANDOM_SEEDS[0])
        else:
            gt = SyntheticScene.from_ply(ROOT / "missions" / "scenes" / f"{name}_gt.ply")
            proxy = ProxyModel.from_ply(ROOT / "missions" / "scenes" / f"{name}_proxy.ply")
        lo, hi = gt.extent_min[:2], gt.extent_max[:2]
        f = HeightField.from_proxy(proxy, lo, hi)
        q = np.column_stack([rng.uniform(lo + 1, hi - 1, (40000, 2)), np.full(40000, 40.0)])
        rays = o3d.core.Tensor(np.hstack([q, np.tile([0, 0, -1.0], (len(q), 1))])
                               .astype(np.float32))
        rs = gt.raycasting_scene()
        first = gt.face_labels[rs.cast_rays(rays)["primitive_ids"].numpy()]
        terr = o3d.t.geometry.RaycastingScene()
        ground = gt.face_instance == 0
        terr.add_triangles(o3d.core.Tensor(gt.vertices.astype(np.float32)),
                           o3d.core.Tensor(gt.triangles[ground].astype(np.uint32)))
        under = gt.face_labels[ground][terr.cast_rays(rays)["primitive_ids"].numpy()]
        true_street = (L.base_label(under) == L.STREET) & (first != L.BUILDING)
        i, j, _ = f.cell_index(q[:, :2])
        assert true_street.sum() > 1000
        assert f.restricted_area(L.STREET)[i, j][true_street].all(), name
        outside_raw += int((~f.over(L.STREET)[i, j][true_street]).sum())
    assert outside_raw > 0


def _street_case(tmp_path, scene, seed, base, extra=""):
    if scene == "random":
        # The target's roof below its seed's xy (a gable roof rises above the seed's height).
        s = build_scene("random", seed)
        x, y = (float(c) for c in s.target_seed_enu[:2])
        ray = o3d.core.Tensor(np.array([[x, y, 60.0, 0, 0, -1]], np.float32))
        z = 60.0 - float(s.raycasting_scene().cast_rays(ray)["t_hit"].numpy()[0])
        extra = f"[target]\nseed_enu_m = {[round(x, 2), round(y, 2), round(z, 2)]}\n" + extra
    mission = load_mission(write_mission(tmp_path / f"{scene}{seed}", scene, seed, base=base,
                                         extra="\n" + extra))
    return mission.with_overrides(time_limit_s=1.5)


# On the random layouts the street is wider or lies between home and target: 25 m let the
# plans cross it and fly along it (at 12 m several have no street-crossing tour at all).
LOOSER = '[airspace]\nprohibited = ["building"]\nrestricted = { street = 25.0 }\n'
CASES = [("house", 0, "house_bs", ""), ("lshape", 0, "lshape", ""),
         *[("random", s, "house_bs", LOOSER) for s in RANDOM_SEEDS]]


@pytest.mark.parametrize("scene, seed, base, extra", CASES,
                         ids=[f"{c[0]}-{c[1]}-{c[2]}" for c in CASES])
def test_planned_street_metres_are_never_fewer_than_flown(site_factory, tmp_path, scene, seed,
                                                          base, extra):
    if extra:
        mission, site = _street_case(tmp_path, scene, seed, base, extra), None
    else:
        mission, site = site_factory(scene, seed, base)
    result = make_plan(mission, baselines=False, site=site)
    site, traj = result.site, result.trajectory
    gt = SyntheticScene.from_ply(mission.scene.ground_truth)
    labels = site.airspace.restricted_labels
    assert L.STREET in labels
    # The layout really has a street beside the target: a sizeable area of it in the box.
    f = site.airspace.field
    lo, hi = site.airspace.box_lo, site.airspace.box_hi
    centres = f.cell_centres()
    in_box = np.all((centres >= lo[:2]) & (centres <= hi[:2]), axis=-1)
    assert (f.over(L.STREET) & in_box).sum() * f.cell_m ** 2 >= 50.0
    planned = restricted_lengths(site.airspace, traj, labels)
    flown = true_restricted_m(traj.positions, gt, labels)
    assert np.all(flown <= planned + mission.viewpoints.grid_spacing_m), (flown, planned)
    # ... and it is the figure every consumer quotes, within its limit.
    m = result.plan["metrics"]
    for l, lim, p in zip(labels, site.airspace.restricted_limits_m, planned):
        assert m["restricted_length_m"][L.name_of(l)] == pytest.approx(p, abs=0.01)
        assert m["traversed_length_m"].get(L.name_of(l), 0.0) == pytest.approx(p, abs=0.01)
        assert p <= lim + 1e-6
    # The restricted zones are the grown area the lengths are measured over.
    zone = shapely.union_all([shapely.Polygon(z["polygon_enu"])
                              for z in zones(site)["restricted"] if z["label"] == "street"])
    grown = f.restricted_area(L.STREET)
    assert zone.area == pytest.approx(grown.sum() * f.cell_m ** 2, rel=0.05)


def test_the_orienteering_keeps_a_tight_street_limit_as_check_safety_counts_it(site_factory,
                                                                               tmp_path):
    mission, site = site_factory("house", 0, "house_bs")
    g = site.graph
    # Vertical view edges over the street cost their whole length.
    a, b = g.positions[g.edges[:, 0]], g.positions[g.edges[:, 1]]
    vertical = np.flatnonzero(np.all(a[:, :2] == b[:, :2], axis=1)[:g.n_view_edges])
    i, j, _ = site.airspace.field.cell_index(a[vertical, :2])
    over = site.airspace.field.restricted_area(L.STREET)[i, j]
    assert over.any()
    r = site.airspace.restricted_labels.index(L.STREET)
    assert np.allclose(g.w_sem[vertical[over], r], g.w_eucl[vertical[over]])
    # A tight limit: the unconstrained tour flies more than it above the street.
    nodes = reward_nodes(g, site.greedy.reward)
    closure = metric_closure(g, nodes)
    reward = np.concatenate([[0.0], site.greedy.reward[nodes[1:]]])
    loose = solve(closure, reward, 1.0, 1000.0, (1e6,), 1.0)
    tight_m = 4.0
    assert loose.restricted_m[0] > 2 * tight_m
    tour = solve(closure, reward, 1.0, 1000.0, (tight_m,), 1.0)
    assert tour.restricted_m[0] <= tight_m + 1e-6 and len(tour.order) > 3
    # The tour flown: check_safety measures exactly what the orienteering summed.
    v = site.views
    traj = waypoints_from_vertices(expand(closure, tour.order), g.home,
                                   site.viewpoints.positions_enu, v.yaw_deg, v.pitch_deg,
                                   np.asarray(mission.vehicle.home_enu_m, float))
    assert restricted_lengths(site.airspace, traj, (L.STREET,))[0] == pytest.approx(
        tour.restricted_m[0], abs=1e-6)
    tight_air = replace(site.airspace, restricted_limits_m=(tight_m,))
    check_safety(mission, tight_air, traj)
    with pytest.raises(InfeasiblePlan, match="above street"):
        loose_traj = waypoints_from_vertices(expand(closure, loose.order), g.home,
                                             site.viewpoints.positions_enu, v.yaw_deg,
                                             v.pitch_deg,
                                             np.asarray(mission.vehicle.home_enu_m, float))
        check_safety(mission, tight_air, loose_traj)
    # The whole planner with that limit in the mission file.
    tight = _street_case(tmp_path, "house", 0, "house_bs",
                         "[airspace]\nprohibited = [\"building\"]\n"
                         f"restricted = {{ street = {tight_m} }}\n")
    result = make_plan(tight, baselines=False)
    gt = SyntheticScene.from_ply(tight.scene.ground_truth)
    assert result.plan["metrics"]["restricted_length_m"]["street"] <= tight_m + 1e-6
    assert true_restricted_m(result.trajectory.positions, gt, (L.STREET,))[0] <= tight_m + 1e-6 \
        + tight.viewpoints.grid_spacing_m
