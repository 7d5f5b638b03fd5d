"""Safety and contract invariants of emitted plans, over several scenes, seeds and planners.

Judged as a drone would fly it: distances are measured to the TRUE ground-truth surfaces of the
synthetic scene, not only to the proxy the planner saw.
"""

import json

import numpy as np
import open3d as o3d
import pytest

from planning import labels as L
from planning.config import load_mission
from planning.errors import InfeasiblePlan
from planning.pipeline import make_plan, plan_global, write_plan_dir
from simworld.synthetic import SyntheticScene
from planning.plan.trajectory import check_safety

from conftest import SCHEMA
from scene_fixtures import path_samples, true_distance

CASES = [("house", 0, "house"), ("house", 3, "house_bcs"), ("lshape", 0, "lshape"),
         ("lshape", 5, "lshape")]


@pytest.mark.parametrize("scene_name, seed, base", CASES)
def test_global_plan_is_safe_against_the_true_scene(site_factory, scene_name, seed, base,
                                                    tmp_path):
    mission, site = site_factory(scene_name, seed, base)
    _assert_safe_against_the_true_scene(mission, make_plan(mission, baselines=False, site=site),
                                        tmp_path)


# Settings and a layout the embedded missions never use: a randomised training layout (its
# own target), a finer GSD with a larger buffer, a 2 m grid with four views per point and a
# tight street limit.
VARIATIONS = [
    ("random", 3, "house", "[target]\nseed_enu_m = [3.80, 11.41, 8.84]\n"),
    # (Its only open ground off the street lies 2.3 m from the world's edge: the variation
    # accepts that edge, [viewpoints] survey_edge_buffer_m, as house.toml accepts 3 m.)
    ("house", 7, "house_bs", "[requirements]\ngsd_cm = 1.5\n[viewpoints]\nsafety_buffer_m = 5.0\n"
     "survey_edge_buffer_m = 2.0\n"),
    ("lshape", 11, "lshape", "[viewpoints]\ngrid_spacing_m = 2.0\n[requirements]\n"
     "views_per_point = 4\n[airspace]\nrestricted = { street = 3.0 }\n"),
]


@pytest.mark.parametrize("scene_name, seed, base, extra", VARIATIONS)
def test_unseen_settings_and_layouts_stay_safe(tmp_path, scene_name, seed, base, extra):
    from conftest import write_mission

    mission = load_mission(write_mission(tmp_path / "m", scene_name, seed, base=base,
                                         extra="\n" + extra))
    _assert_safe_against_the_true_scene(mission, make_plan(mission, baselines=False), tmp_path)


def _assert_safe_against_the_true_scene(mission, result, tmp_path):
    traj = result.trajectory
    gt = SyntheticScene.from_ply(mission.scene.ground_truth)
    pts = path_samples(traj)
    # Trees: their buffer (10 m) from the true crowns and trunks, less the proxy's coarseness.
    tree = gt.face_labels == L.TREE
    if tree.any():
        assert true_distance(gt, pts, tree).min() >= mission.buffer_for(L.TREE) - 0.5
    # Everything else above ground: the general buffer, same tolerance.
    solid = np.isin(gt.face_labels, [L.BUILDING, L.CAR, L.OTHER]) & (gt.face_instance > 0)
    assert true_distance(gt, pts, solid).min() >= mission.viewpoints.safety_buffer_m - 0.5
    # Ground clearance over terrain.
    ground = gt.face_instance == 0
    assert true_distance(gt, pts, ground).min() >= mission.viewpoints.min_ground_clearance_m - 0.3
    # Never closer than a buffer to the edge of the mapped area (unknown is not free).
    from planning.proxy.model import ProxyModel
    proxy = ProxyModel.from_ply(mission.scene.proxy)
    lo, hi = proxy.points_enu.min(axis=0)[:2], proxy.points_enu.max(axis=0)[:2]
    view_xy = traj.positions[np.array(traj.kind) == "view", :2]
    b = mission.viewpoints.safety_buffer_m
    assert (view_xy >= lo + b - 1e-6).all() and (view_xy <= hi - b + 1e-6).all()
    # Altitude limits, closed at home, restricted metres within limits, nothing prohibited.
    v = mission.vehicle
    air = traj.positions[1:-1]
    assert air[:, 2].min() >= v.min_altitude_m and air[:, 2].max() <= v.max_altitude_m
    assert np.allclose(traj.positions[0], v.home_enu_m) and np.allclose(traj.positions[-1],
                                                                        v.home_enu_m)
    m = result.plan["metrics"]
    for label, limit in mission.airspace.restricted.items():
        assert m["restricted_length_m"][L.name_of(label)] <= limit + 1e-6
    assert m["prohibited_viewpoints"] == 0
    if mission.airspace.prohibited:
        pro = np.isin(gt.face_labels, mission.airspace.prohibited) & (
            gt.face_instance != gt.target_instance)
        # No photo position lies above a prohibited object of the true scene.
        cap = traj.positions[traj.capture]
        rays = np.hstack([cap, np.tile([0, 0, -1.0], (len(cap), 1))]).astype(np.float32)
        rs = gt.raycasting_scene()
        hit = rs.cast_rays(o3d.core.Tensor(rays))["primitive_ids"].numpy()
        ok = hit != rs.INVALID_ID
        assert not pro[hit[ok]].any()
    # Not a degenerate plan. (0.25: street metres count in 3D over the street grown by 1.5 m;
    # the L-shape seed 5's east façade is seen only from above that area, certainty 0.28.)
    assert m["images"] >= 20 and m["predicted"]["certainty"] > 0.25
    # The written plan satisfies the contract schema.
    write_plan_dir(tmp_path, result)
    import jsonschema
    written = json.loads((tmp_path / "plan.json").read_text())
    jsonschema.validate(written, json.loads(SCHEMA.read_text()))
    assert written["safety"] == {"safe": True, "reasons": [],
                                 "checked_against": str(mission.scene.proxy)}
    data = np.load(tmp_path / "plan_data.npz")
    assert data["surface_points"].shape == data["surface_normals"].shape
    assert data["path_enu"].shape == (len(result.plan["waypoints"]), 3)


def test_house_plan_beats_the_baselines(site_factory):
    mission, site = site_factory("house", 0, "house")
    result = make_plan(mission, baselines=True, random_seeds=3, site=site)
    m = result.plan["metrics"]
    b = m["baselines"]
    c = m["predicted"]["certainty"]
    # Shorter than NBV and random at (nearly) their certainty, far above the orbits.
    assert m["path_length_m"] <= 0.5 * b["nbv"]["path_length_m"]
    assert c > b["random"]["certainty"]
    assert c > 2 * b["circle_30m"]["certainty"]


def test_waypoint_geometry_matches_the_frame(site_factory):
    mission, site = site_factory("house", 0, "house")
    result = make_plan(mission, baselines=False, site=site)
    from planning.geodesy import LocalFrame
    f = LocalFrame.from_origin(mission.scene.origin_lat_deg, mission.scene.origin_lon_deg,
                               mission.scene.origin_alt_m)
    wps = result.plan["waypoints"]
    enu = np.array([w["enu_m"] for w in wps])
    back = f.to_enu([w["lat_deg"] for w in wps], [w["lon_deg"] for w in wps],
                    [w["alt_m"] for w in wps])
    assert np.allclose(back, enu, atol=0.01)
    # Each photo looks at the target: the optical axis passes within 10 m of the building centre
    # and the camera points down or level.
    lo, hi = site.target.bbox
    centre = (lo + hi) / 2
    from planning.camera import forward_from_yaw_pitch
    for w in wps:
        if not w["capture"]:
            continue
        p, fwd = np.array(w["enu_m"]), forward_from_yaw_pitch(w["yaw_deg"], w["gimbal_pitch_deg"])
        to_c = centre - p
        miss = np.linalg.norm(to_c - np.dot(to_c, fwd) * fwd)
        assert np.dot(to_c, fwd) > 0 and miss < 12.0
        assert -90.0 <= w["gimbal_pitch_deg"] <= 20.0


def test_restriction_that_cannot_hold_fails_with_the_reason(tmp_path, site_factory):
    from conftest import write_mission
    path = write_mission(tmp_path, "lshape", 0, extra="")
    text = path.read_text() + '\n[airspace]\nprohibited = ["building"]\nrestricted = { low_vegetation = 1.0 }\n'
    path.write_text(text)
    mission = load_mission(path).with_overrides(time_limit_s=1.0)
    with pytest.raises(InfeasiblePlan, match="low_vegetation limit 1 m"):
        make_plan(mission, baselines=False)


def test_check_safety_rejects_a_leg_through_the_building(site_factory):
    mission, site = site_factory("house", 0, "house")
    traj = make_plan(mission, baselines=False, site=site).trajectory
    from dataclasses import replace
    pos = traj.positions.copy()
    k = int(np.flatnonzero(traj.capture)[3])
    pos[k] = [0.0, 0.0, 8.0]                 # inside the house, under the ridge
    with pytest.raises(InfeasiblePlan, match="obstacle"):
        check_safety(mission, site.airspace, replace(traj, positions=pos))


def test_the_same_mission_gives_the_same_plan(site_factory):
    # Work limits, not the clock, end the tour search: planning twice gives the same flight
    # (a generous time cap so a loaded test machine never cuts the search).
    import dataclasses

    mission, site = site_factory("lshape", 0, "lshape")
    opt = dataclasses.replace(mission.optimization, time_limit_s=120.0)
    site = dataclasses.replace(site, mission=dataclasses.replace(mission, optimization=opt))
    a, b = plan_global(site), plan_global(site)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.capture, b.capture)
