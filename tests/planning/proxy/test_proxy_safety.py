"""Plans on proxies made from PHOTOS are safe against the true scene (issue 16).

The other safety tests plan on proxies ray-cast from the true scene, which never miss an
object. Here the operator's path runs for real: rendered exploration photos (the default
`gcs explore-plan` block, 18 photos at 70 m for the House, 28 for a 60 m random layout) →
`gcs proxy` (pycolmap SfM, height field, labels voted from the SEGMENTATION NETWORK) →
`gcs plan`; every airborne sample is then measured against the true surfaces. The House case
of the issue — the tree south-east of the garage that the proxy lost — is a named regression
test; the random layout is one the network mislabels (its roof "street").

The SfM runs and the plans on them are cached per module (one per scene: render, segment,
reconstruct, plan — ~2 min each on 2 idle cores, 4-5 min under a load of 12); the occupancy
rules themselves are pinned by small hand-made proxies first.
"""

from __future__ import annotations

import os
import re

import numpy as np
import pytest

from planning import labels as L
from planning.config import load_mission
from planning.errors import InputError
from planning.proxy.heightfield import HeightField
from planning.proxy.model import ProxyModel
from planning.tolerances import SFM_SAFETY_TOLERANCE_M

from conftest import write_mission


def _lawn(extent=40.0, spacing=0.5, z=0.0):
    g = np.arange(0.0, extent, spacing) + spacing / 2
    xx, yy = np.meshgrid(g, g, indexing="ij")
    return np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, z)])


def _field(pts, lab, **kw):
    return HeightField.from_proxy(ProxyModel(pts, np.asarray(lab, np.uint8), **kw), (0, 0),
                                  (40, 40))


def _buffers(tree=10.0):
    f = lambda l: tree if l == L.TREE else 3.0      # noqa: E731
    f.explicit, f.largest = set(), tree
    return f


def _at(field, clear, xy):
    return field.clearance_at(clear, np.array([xy], float))[0]


# --------------------------------------------------------------------------- occupancy rules

def test_a_hole_in_the_proxy_is_not_lawn():
    """A 5 x 5 m gap in a lawn (a crown whose points SfM lost): the old model filled it with
    the lawn around it (clearance 3 m); now its inside is unknown and keeps the largest buffer
    (10 m) everywhere within 10 m, as a column of unlimited height."""
    pts = _lawn()
    gap = (np.abs(pts[:, 0] - 20) < 2.5) & (np.abs(pts[:, 1] - 20) < 2.5)
    f = _field(pts[~gap], np.full((~gap).sum(), L.LOW_VEGETATION))
    clear = f.clearance(_buffers(), 3.0)
    assert f.unknown[f.cell_index(np.array([[20.0, 20.0]]))[:2]].all()
    assert np.isinf(_at(f, clear, (20.0, 20.0)))
    assert np.isinf(_at(f, clear, (20.0 + 1.5 + 9.9, 20.0)))       # 9.9 m from the unknown
    assert _at(f, clear, (20.0 + 1.5 + 10.6, 20.0)) == pytest.approx(3.0, abs=0.01)


def test_a_narrow_gap_takes_the_highest_support_around_it():
    """A one-cell gap in a 6 m roof is roof (6 m), not the lawn beside it."""
    pts = _lawn()
    roof = (pts[:, 0] > 10) & (pts[:, 0] < 20) & (pts[:, 1] > 10) & (pts[:, 1] < 20)
    pts[roof, 2] = 6.0
    lab = np.where(roof, L.BUILDING, L.LOW_VEGETATION)
    hole = (np.abs(pts[:, 0] - 10.25) < 0.1) & (np.abs(pts[:, 1] - 15.25) < 0.1)  # roof edge
    f = _field(pts[~hole], lab[~hole])
    i, j, _ = f.cell_index(np.array([[10.25, 15.25]]))
    assert not f.observed[i, j].any() and not f.unknown[i, j].any()
    assert f.label_z[L.BUILDING][i[0], j[0]] == pytest.approx(6.0)
    assert _at(f, f.clearance(_buffers(), 3.0), (10.25, 15.25)) >= 9.0 - 1e-9


def test_lawn_standing_above_the_ground_keeps_the_tree_buffer_but_a_roof_fringe_does_not():
    pts = _lawn()
    lab = np.full(len(pts), L.LOW_VEGETATION)
    crown = np.hypot(pts[:, 0] - 10, pts[:, 1] - 10) < 2.0          # a crown the network
    pts[crown, 2] = 6.0                                             # called lawn
    roof = (pts[:, 0] > 25) & (pts[:, 0] < 35) & (pts[:, 1] > 25) & (pts[:, 1] < 35)
    pts[roof, 2] = 6.0
    lab[roof] = L.BUILDING
    fringe = (pts[:, 0] > 35) & (pts[:, 0] < 35.5) & (pts[:, 1] > 25) & (pts[:, 1] < 35)
    pts[fringe, 2] = 6.0                   # the node beyond the wall: roof height, lawn label
    f = _field(pts, lab)
    clear = f.clearance(_buffers(), 3.0)
    # 8 m beside the crown's edge the tree buffer holds: 6 + sqrt(10² - 8²) = 12 m.
    assert _at(f, clear, (10.0 + 2.0 + 8.0, 10.0)) >= 12.0 - 0.1
    # Beside the fringe only the building's 3 m: free at 4 m from it.
    assert _at(f, clear, (35.5 + 4.0, 30.0)) == pytest.approx(3.0, abs=0.01)


def test_split_votes_keep_the_larger_buffer_through_the_proxy_file(tmp_path):
    """A crown the majority called building (votes 5 : 4 tree) keeps the tree's 10 m: the
    runner-up travels in the proxy PLY (optional properties) into the occupancy."""
    pts = _lawn()
    lab = np.full(len(pts), L.LOW_VEGETATION)
    crown = np.hypot(pts[:, 0] - 20, pts[:, 1] - 20) < 2.0
    pts[crown, 2] = 6.0
    lab[crown] = L.BUILDING
    ru = np.where(crown, L.TREE, 255).astype(np.uint8)
    share = np.where(crown, 4 / 9, 0.0)
    ProxyModel(pts, lab, runner_up=ru, runner_up_support=share).to_ply(tmp_path / "p.ply")
    back = ProxyModel.from_ply(tmp_path / "p.ply")
    assert (back.runner_up == ru).all() and np.allclose(back.runner_up_support, share)
    f = HeightField.from_proxy(back, (0, 0), (40, 40))
    assert _at(f, f.clearance(_buffers(), 3.0), (20.0 + 2.0 + 8.0, 20.0)) >= 12.0 - 0.1
    sure = HeightField.from_proxy(ProxyModel(pts, lab), (0, 0), (40, 40))
    assert _at(sure, sure.clearance(_buffers(), 3.0), (20.0 + 2.0 + 8.0, 20.0)) < 4.0


def _roof_among_ground():
    """A 4 x 4 m roof 6 m up amid 20 x 20 m of ground, under three nadir photos 14 m up: the
    points, the roof mask, the cameras and which see which (every point seen 3 times)."""
    from scene_fixtures import CAM, cams

    from planning.proxy.sfm import visibility

    g = np.arange(-9.75, 10.0, 0.5)
    xx, yy = np.meshgrid(g, g, indexing="ij")
    pts = np.column_stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)])
    roof = (np.abs(pts[:, 0]) < 2) & (np.abs(pts[:, 1]) < 2)
    pts[roof, 2] = 6.0
    c, R = cams([-1.0, 0.0, 1.0], z=14.0)
    return (pts, roof, c, R, *visibility(pts, c, R, CAM))


def _full(label):
    """A label image of the tiny camera, one label everywhere."""
    return np.full((30, 40), label, np.uint8)


def test_the_ground_overrules_a_building_label_on_asphalt():
    """The real park's failure, by hand (issue 23): the network calls the asphalt around a 6 m
    roof "building". At the local ground it is not: the vote makes it the ground class its
    photos saw (street where one of three did, else "other", paved ground), without building
    as the runner-up; the roof stays building; the target is the roof alone; and the ground
    keeps the ground clearance where it had a building's buffer on top (no home found)."""
    from scene_fixtures import CAM

    from planning.semantics.target import extract_target
    from planning.semantics.voting import vote_labels

    pts, roof, c, R, ip, cm = _roof_among_ground()
    v = vote_labels(pts, ip, cm, c, R, CAM, [_full(L.BUILDING)] * 3)
    assert (v.labels[roof] == L.BUILDING).all() and (v.labels[~roof] == L.OTHER).all()
    assert v.lowered[~roof].all() and not v.lowered[roof].any()
    assert (v.runner_up[~roof] == 255).all()             # no building kept underneath
    s = vote_labels(pts, ip, cm, c, R, CAM, [_full(L.BUILDING), _full(L.STREET),
                                             _full(L.BUILDING)])
    assert (s.labels[~roof] == L.STREET).all() and (s.runner_up[~roof] == 255).all()
    old = vote_labels(pts, ip, cm, c, R, CAM, [_full(L.BUILDING)] * 3, ground_overrules=False)
    assert (old.labels == L.BUILDING).all()
    # The seed on the roof gets the roof, not the whole asphalt around it.
    proxy = ProxyModel(pts, v.labels)
    assert len(extract_target(proxy, (0.0, 0.0, 6.0)).point_index) == roof.sum()
    # 7 m from the roof (beyond its 6 m building buffer), the ground's column: the ground
    # clearance now, a building's buffer on the asphalt before.
    shift = pts + [20.0, 20.0, 0.0]
    now = HeightField.from_proxy(ProxyModel(shift, v.labels), (0, 0), (40, 40))
    was = HeightField.from_proxy(ProxyModel(shift, old.labels), (0, 0), (40, 40))
    b = lambda label: 6.0 if label == L.BUILDING else 3.0      # noqa: E731
    b.explicit, b.largest = {L.BUILDING}, 6.0
    assert _at(now, now.clearance(b, 3.0), (29.0, 20.0)) == pytest.approx(3.0, abs=0.1)
    assert _at(was, was.clearance(b, 3.0), (29.0, 20.0)) >= 6.0 - 0.1


def test_height_overrules_a_street_label_on_a_roof():
    """Random layout seed 3's failure, by hand: every photo calls a flat roof 6 m up "street"
    (from above, dark roofs and asphalt look alike). The vote makes it building -- tree where
    more photos saw tree -- and keeps street as the runner-up with its share; the ground stays
    street; raised lawn is left to the occupancy. The seed on that roof is then accepted and
    the roof keeps a building's buffer."""
    from scene_fixtures import CAM

    from planning.semantics.target import extract_target
    from planning.semantics.voting import vote_labels

    pts, roof, c, R, ip, cm = _roof_among_ground()
    assert (np.diff(ip) == 3).all()
    v = vote_labels(pts, ip, cm, c, R, CAM, [_full(L.STREET)] * 3)
    assert (v.labels[roof] == L.BUILDING).all() and (v.labels[~roof] == L.STREET).all()
    assert v.overruled[roof].all() and not v.overruled[~roof].any()
    assert (v.runner_up[roof] == L.STREET).all() and np.allclose(v.runner_up_support[roof], 1)
    assert (v.support[roof] == 0).all()
    old = vote_labels(pts, ip, cm, c, R, CAM, [_full(L.STREET)] * 3, height_overrules=False)
    assert (old.labels == L.STREET).all()
    # One photo of three saw tree: tree (its larger buffer), street runner-up.
    t = vote_labels(pts, ip, cm, c, R, CAM, [_full(L.STREET), _full(L.TREE), _full(L.STREET)])
    assert (t.labels[roof] == L.TREE).all() and (t.runner_up[roof] == L.STREET).all()
    # "other", the network's paved ground, likewise (random layout seed 1's ridge line).
    assert (vote_labels(pts, ip, cm, c, R, CAM, [_full(L.OTHER)] * 3).labels[roof]
            == L.BUILDING).all()
    lawn = vote_labels(pts, ip, cm, c, R, CAM, [_full(L.LOW_VEGETATION)] * 3)
    assert (lawn.labels == L.LOW_VEGETATION).all()
    # The operator's seed on that roof is on a building now (it was "not on a building").
    proxy = ProxyModel(pts, v.labels, runner_up=v.runner_up,
                       runner_up_support=v.runner_up_support)
    assert len(extract_target(proxy, (0.0, 0.0, 6.0)).point_index) == roof.sum()
    # One cell under the click labelled "other" (random layout seed 1's ridge) does not refuse.
    under = np.argmin(np.linalg.norm(pts - [0.0, 0.0, 6.0], axis=1))
    lab = v.labels.copy()
    lab[under] = L.OTHER
    assert len(extract_target(ProxyModel(pts, lab), (0.0, 0.0, 6.0)).point_index) == roof.sum() - 1
    with pytest.raises(InputError, match="no building-labelled points"):
        extract_target(ProxyModel(pts, old.labels), (0.0, 0.0, 6.0))
    f = HeightField.from_proxy(proxy, (-10, -10), (10, 10))
    assert f.label_z[L.BUILDING].max() == 6.0
    clear = f.clearance(_buffers(), 3.0)          # building 3 m, tree 10 m, ground 3 m
    assert _at(f, clear, (2.0 + 2.0, 0.0)) > 6.0
    assert _at(f, clear, (2.0 + 4.0, 0.0)) == pytest.approx(3.0)


def test_a_yard_labelled_building_does_not_join_the_target():
    """Random layout seed 2's failure: the network called the paved yard beside the target
    building, and on to the next building, "building" at ground level; the 2.5D region growing
    took it all and the target "touched the border". The roof is what stands above the
    ground: the target is the roof plus its wall foot (within 1 m), not the yard."""
    from planning.semantics.target import extract_target

    pts = _lawn()
    roof = (pts[:, 0] > 10) & (pts[:, 0] < 18) & (pts[:, 1] > 10) & (pts[:, 1] < 18)
    other = (pts[:, 0] > 26) & (pts[:, 0] < 32) & (pts[:, 1] > 10) & (pts[:, 1] < 18)
    yard = (pts[:, 0] >= 18) & (pts[:, 0] <= 26) & (pts[:, 1] > 10) & (pts[:, 1] < 18)
    pts[roof | other, 2] = 6.0
    lab = np.where(roof | other | yard, L.BUILDING, L.LOW_VEGETATION).astype(np.uint8)
    t = extract_target(ProxyModel(pts, lab), (14.0, 14.0, 6.0))
    x = pts[t.point_index, 0]
    assert roof[t.point_index].sum() == roof.sum() and x.max() < 18.0 + 1.0
    assert not other[t.point_index].any()


def test_a_small_crown_seen_by_few_features_survives_the_outlier_filter():
    """The House's lost tree: 4 crown points 6.5 m above a lawn of well-spread ground points.
    The statistical filter alone cuts them (their nearest neighbours are ground); the cluster
    rule keeps them. A lone mismatch floating at 6 m is still dropped."""
    from planning.proxy.sfm import SparseModel, clean_sparse

    rng = np.random.default_rng(0)
    ground = np.column_stack([rng.uniform(0, 20, 400), rng.uniform(0, 20, 400),
                              rng.normal(0, 0.05, 400)])
    crown = np.array([[10.0, 10.0, 6.8], [10.4, 10.2, 6.5], [9.7, 10.3, 6.4], [10.1, 9.6, 6.6]])
    lone = np.array([[4.0, 15.0, 6.0]])
    pts = np.vstack([ground, crown, lone])
    n = len(pts)
    model = SparseModel(image_names=("a",), centres_enu=np.zeros((1, 3)),
                        R_world_from_camera=np.eye(3)[None], points_enu=pts,
                        colors=np.zeros((n, 3), np.uint8), errors_px=np.full(n, 0.5),
                        track_indptr=np.arange(0, 3 * n + 1, 3),
                        track_images=np.zeros(3 * n, np.int64), input_names=("a",),
                        registration_rms_m=0.0)
    keep = clean_sparse(model)
    assert keep[400:404].all() and not keep[404]
    assert not clean_sparse(model, cluster_points=10)[400:404].any()   # the filter alone


def test_completeness_counts_what_the_proxy_lacks():
    """Hand-solved: 4 true tree cells at 7 m, the proxy has two of them at 6.8 m, one at 5.6 m
    and lacks one (lawn at 0 m); 12 lawn cells all present."""
    from simworld.proxy_completeness import completeness

    tz = np.zeros((4, 4))
    lab = np.full((4, 4), L.LOW_VEGETATION, np.uint8)
    tz[:2, :2], lab[:2, :2] = 7.0, L.TREE
    pz = np.zeros((4, 4))
    pz[0, 0] = pz[0, 1] = 6.8
    pz[1, 0] = 5.6
    c = completeness(tz, lab, np.zeros((4, 4)), pz)
    tree = c["per_class"]["tree"]
    assert (tree["within_0.5m"], tree["within_2m"], tree["missed_2m"]) == (0.5, 0.75, 0.25)
    assert c["per_class"]["low_vegetation"]["within_0.5m"] == 1.0
    assert c["obstacle_area_m2"] == 1.0 and c["obstacle_missed_m2"] == 0.25
    assert c["obstacle_missed_beyond_edges_m2"] == 0.0      # 0.5 m from the tree it has
    lost = completeness(tz, lab, np.zeros((4, 4)), np.zeros((4, 4)))   # the whole tree lost
    assert lost["obstacle_missed_m2"] == lost["obstacle_missed_beyond_edges_m2"] == 1.0
    # The planner's view: that cell unknown (kept the largest buffer from) is not a miss.
    known = np.ones((4, 4), bool)
    known[1, 1] = False
    c = completeness(tz, lab, np.zeros((4, 4)), pz, known)
    assert c["obstacle_missed_m2"] == 0.0 and c["unknown_m2"] == 0.25


def test_beyond_the_survey_edge_is_unknown_unless_the_mission_accepts_less():
    """The House's box (target ± 22 m) + the tree buffer reaches 18 m beyond its 50 m survey.
    By default what lies beyond keeps the largest buffer (10 m): no viewpoint, leg or take-off
    within 10 m of the edge, and the House's home (9 m from it) is refused, naming the edge.
    house.toml accepts 3 m ([viewpoints] survey_edge_buffer_m: its synthetic world ends
    there) and `gcs plan` warns with that (`make_plan` logs the note after the safety check).
    A survey spanning box + buffer gives no note."""
    from dataclasses import replace

    from conftest import ROOT
    from planning.pipeline import prepare
    from planning.airspace.model import build_airspace
    from planning.semantics.target import extract_target

    accepted = load_mission(ROOT / "missions" / "house.toml")
    assert accepted.viewpoints.survey_edge_buffer_m == 3.0
    default = replace(accepted, viewpoints=replace(accepted.viewpoints,
                                                   survey_edge_buffer_m=None))
    proxy = ProxyModel.from_ply(accepted.scene.proxy)
    target = extract_target(proxy, accepted.target.seed_enu_m)
    near_edge = np.array([[20.0, 0.0, 30.0], [0.0, -17.0, 30.0]])   # 5 / 8 m from it
    air = build_airspace(default, proxy, target)
    assert re.search(r"largest buffer \(10 m\) reaches up to 18\.\d m beyond the surveyed.*"
                     r"keep 10 m from its edge", air.survey_note)
    p_hi = proxy.points_enu.max(axis=0)
    assert not air.is_clear(near_edge).any() and air.box_hi[0] <= p_hi[0] - 10.0 + 1e-9
    with pytest.raises(InputError, match=r"within 10 m of the surveyed area's edge") as e:
        prepare(default)
    assert e.value.key == "vehicle.home_enu_m"
    air = build_airspace(accepted, proxy, target)
    assert re.search(r"accepts \[viewpoints\] survey_edge_buffer_m = 3 m", air.survey_note)
    assert air.is_clear(near_edge).all()
    g = np.arange(-50.0, 50.0, 0.5)
    xx, yy = np.meshgrid(g, g, indexing="ij")
    far = (np.abs(xx) > 26) | (np.abs(yy) > 26)
    lawn = np.column_stack([xx[far], yy[far], np.zeros(far.sum())])
    big = ProxyModel(np.vstack([proxy.points_enu, lawn]),
                     np.concatenate([proxy.labels, np.full(len(lawn), L.LOW_VEGETATION)]))
    air = build_airspace(default, big, extract_target(big, accepted.target.seed_enu_m))
    assert air.survey_note is None and air.is_clear(near_edge).all()


# --------------------------------------------------------------------------- real photo path

# The House, and a random training layout (60 m wide, 28 photos) on which the network called
# most of the target's flat roof street (the seed was "not on a building" and the plan refused)
# until height overruled the label (voting) -- the layout the network fails on, so the
# invariants are checked on a proxy whose labels are poor. Random layout 2 has paved ground the
# network labels `other` (no ground-labelled take-off spot: refused until paved open ground
# counted as take-off ground, tolerances.TAKEOFF_GROUND_RISE_M). The L-shape's world (40 m) is
# smaller than the survey its mission needs (seed +- 43 m: box + tree buffer); clipped to the
# world, its 12 photos see the world's borders from one side only and leave gaps whose 10 m
# buffers take its lawn (home refused; docs/proxy.md), so it flies the survey the operator
# would (`gcs explore-plan`'s area, not clipped: 66 photos, those beyond the world see nothing).
# Other layouts and seeds: `tools/bench_proxy.py --scene random --seeds ...` (docs/proxy.md).
# Key -> (scene, seed, base mission, extra TOML, survey clipped to the synthetic world).
SCENES = {"house": ("house", 0, "house", "", True),
          "random_seed3": ("random", 3, "house", "[target]\nseed_enu_m = [3.80, 11.41, 9.18]\n",
                           True),
          "random_seed2": ("random", 2, "house", "[target]\nseed_enu_m = [5.09, 14.74, 8.67]\n",
                           True),
          "lshape": ("lshape", 0, "lshape", "", False)}
# The suite (20 min on 2 cores) pays for the House, the L-shape and one random layout.
OPT_IN_SCENES = ("random_seed2",)


@pytest.fixture(scope="module")
def photo_proxies(tmp_path_factory):
    """scene key -> dict(mission, photos, result): photos rendered from the truth and turned
    into a proxy by `gcs proxy`'s code with the segmentation network; built on first use."""
    from planning.semantics.from_photos import build_proxy, segmentation_labeller, write_proxy
    from simworld.exploration_photos import render_exploration, scene_for
    from planning.plan.exploration import default_area, exploration_plan

    cache = {}

    def get(key):
        if key not in cache:
            scene, seed, base, extra, clip = SCENES[key]
            d = tmp_path_factory.mktemp(key)
            m = load_mission(write_mission(d / "m", scene, seed, base=base, extra=extra))
            s = scene_for(m, None)
            plan = exploration_plan(m, *default_area(m, (s.extent_min, s.extent_max) if clip
                                                     else None))
            render_exploration(m, plan, d / "photos", None)
            res = build_proxy(d / "photos", m, labeller=segmentation_labeller())
            write_proxy(res, d / "proxy.ply")
            cache[key] = {"dir": d, "mission": m, "result": res, "scene": s}
            cache[key]["plan"] = _on_photo_proxy(cache[key])
        return cache[key]
    return get


def _on_photo_proxy(entry):
    """The mission with [scene] proxy = the proxy from photos. A home the occupancy refuses is
    replaced by the spot the refusal suggests (as the operator would)."""
    from planning.pipeline import make_plan

    d, m = entry["dir"], entry["mission"]
    text = m.path.read_text().replace(str(m.scene.proxy), str(d / "proxy.ply"))
    path = d / "on_photos.toml"
    path.write_text(text)
    mission = load_mission(path).with_overrides(time_limit_s=2.0)
    try:
        return mission, make_plan(mission, baselines=False), None
    except InputError as e:
        hint = re.search(r"e\.g\. \[([-\d., ]+)\]", str(e))
        if e.key != "vehicle.home_enu_m" or hint is None:
            raise
        home = f"home_enu_m = [{hint.group(1)}]"
        path.write_text(re.sub(r"home_enu_m = \[[^\]]*\]", home, text) if "home_enu_m" in text
                        else text + f"\n[vehicle]\n{home}\n")
        mission = load_mission(path).with_overrides(time_limit_s=2.0)
        return mission, make_plan(mission, baselines=False), str(e)


def _true_clearances(mission, traj, scene):
    from scene_fixtures import path_samples as _samples, true_distance as _true_distance

    pts = _samples(traj)
    tree = scene.face_labels == L.TREE
    solid = np.isin(scene.face_labels, [L.BUILDING, L.CAR, L.OTHER]) & (scene.face_instance > 0)
    ground = scene.face_instance == 0
    return pts, {k: _true_distance(scene, pts, m) for k, m in
                 (("tree", tree), ("solid", solid), ("ground", ground)) if m.any()}


@pytest.mark.slow
@pytest.mark.timeout(1800)    # render + segment + SfM + plan on first use: 10 min at a load of 19
@pytest.mark.parametrize("key", [pytest.param(k, marks=pytest.mark.skipif(
    k in OPT_IN_SCENES and not os.environ.get("GCS_PROXY_SAFETY_ALL"),
    reason="a second random layout: opt-in (GCS_PROXY_SAFETY_ALL=1), ~25 s")) for k in SCENES])
def test_plans_on_proxies_from_photos_are_safe_against_the_true_scene(photo_proxies, key):
    entry = photo_proxies(key)
    mission, result, _ = entry["plan"]
    traj = result.trajectory
    _, d = _true_clearances(mission, traj, entry["scene"])
    tol = SFM_SAFETY_TOLERANCE_M
    assert d["tree"].min() >= mission.buffer_for(L.TREE) - tol
    assert d["solid"].min() >= mission.viewpoints.safety_buffer_m - tol
    assert d["ground"].min() >= mission.viewpoints.min_ground_clearance_m - tol
    v = mission.vehicle
    air = traj.positions[1:-1]
    assert air[:, 2].min() >= v.min_altitude_m and air[:, 2].max() <= v.max_altitude_m
    assert np.allclose(traj.positions[0], v.home_enu_m)
    assert result.plan["metrics"]["images"] >= 20
    # The take-off and landing columns over home keep the obstacles' buffers too (the ground
    # they stand on excepted: lawn, street or paved yard).
    column = np.concatenate([traj.positions[0] + (traj.positions[1] - traj.positions[0])
                             * np.linspace(0, 1, 200)[:, None],
                             traj.positions[-1] + (traj.positions[-2] - traj.positions[-1])
                             * np.linspace(0, 1, 200)[:, None]])
    assert traj.kind[0] == traj.kind[-1] == "home"
    from scene_fixtures import true_distance as _true_distance

    scene = entry["scene"]
    solid = np.isin(scene.face_labels, [L.BUILDING, L.CAR, L.OTHER]) & (scene.face_instance > 0)
    assert _true_distance(scene, column, scene.face_labels == L.TREE).min() >= \
        mission.buffer_for(L.TREE) - tol
    assert _true_distance(scene, column, solid).min() >= mission.viewpoints.safety_buffer_m - tol


@pytest.mark.slow
def test_house_tree_south_east_of_the_garage_is_kept_at_its_buffer(photo_proxies):
    """Issue 16's case: the SfM proxy lacked the ~7 m tree at (21, -23) (its five crown points
    were cut as outliers; the hole took the lawn around it) and the plan passed 5.3 m from it
    (3.3 m in the issue's run). Now the crown is in the occupancy and the plan keeps 10 m."""
    entry = photo_proxies("house")
    scene = entry["scene"]
    proxy = entry["result"].proxy
    crown = np.hypot(proxy.points_enu[:, 0] - 21.0, proxy.points_enu[:, 1] + 23.0) < 2.2
    assert proxy.points_enu[crown, 2].max() > 5.0          # the crown is in the proxy
    mission, result, _ = entry["plan"]
    tree9 = (scene.face_labels == L.TREE) & (
        np.hypot(*(scene.vertices[scene.triangles[:, 0], :2] - [21.0, -23.0]).T) < 3.0)
    from scene_fixtures import path_samples as _samples, true_distance as _true_distance

    d = _true_distance(scene, _samples(result.trajectory), tree9)
    assert d.min() >= mission.buffer_for(L.TREE) - SFM_SAFETY_TOLERANCE_M


@pytest.mark.slow
def test_a_proxy_from_one_flight_line_is_refused_with_the_reason(photo_proxies, tmp_path):
    """Too poor to plan on: the photos of the western flight line only map x < ~-2 m, through
    the target. `gcs plan` refuses and says why; nothing is flown."""
    import shutil

    from planning.semantics.from_photos import build_proxy, segmentation_labeller, write_proxy
    from planning.pipeline import make_plan

    entry = photo_proxies("house")
    src, m = entry["dir"] / "photos", entry["mission"]
    line = tmp_path / "line"
    line.mkdir()
    import json
    for j in sorted(src.glob("*.json")):
        if json.loads(j.read_text())["enu_m"][0] < -10:
            for f in (j, j.with_suffix(".jpg")):
                shutil.copy(f, line)
    res = build_proxy(line, m, labeller=segmentation_labeller())
    write_proxy(res, tmp_path / "line.ply")
    path = tmp_path / "m.toml"
    path.write_text(m.path.read_text().replace(str(m.scene.proxy), str(tmp_path / "line.ply")))
    with pytest.raises(InputError, match="touches the border of the proxy") as e:
        make_plan(load_mission(path), baselines=False)
    assert e.value.key == "scene.proxy"


def _lshape():
    """The L-shape mission and its own (ray-cast) proxy."""
    from conftest import ROOT
    m = load_mission(ROOT / "missions" / "lshape.toml")
    return m, ProxyModel.from_ply(m.scene.proxy)


def _airspace(m, proxy: ProxyModel):
    """The mission's airspace over ``proxy``, its target extracted there (what prepare does)."""
    from planning.airspace.model import build_airspace
    from planning.semantics.target import extract_target
    return build_airspace(m, proxy, extract_target(proxy, m.target.seed_enu_m))


def test_a_suggested_home_over_a_restricted_street_says_what_it_costs():
    """`suggest_home` takes a restricted street spot only when no other open ground is left
    (the L-shape's photo proxy: the lawn lay within 10 m of unknown gaps, the street spot's
    climb and descent took 14.6 of the street's 15 m and the plan had 2 photos); the refusal
    then says so. On the L-shape's own proxy the suggestion is lawn and says nothing more."""
    from planning.airspace.home import restricted_home_note, suggest_home

    m, proxy = _lshape()
    air = _airspace(m, proxy)
    spot = suggest_home(air, m.vehicle.home_enu_m[:2])
    assert spot is not None and restricted_home_note(air, spot) == ""

    lab = proxy.labels.copy()
    lab[lab == L.LOW_VEGETATION] = L.STREET          # no unrestricted open ground is left
    paved = ProxyModel(proxy.points_enu, lab)
    air = _airspace(m, paved)
    spot = suggest_home(air, m.vehicle.home_enu_m[:2])
    assert spot is not None
    assert "over street, restricted to 15 m: the climb and the descent there count against" \
        in restricted_home_note(air, spot)


def test_paved_open_ground_is_take_off_ground_unless_raised_or_doubted():
    """Random layout seed 2's refusal: its ground is paved, which the network labels `other`,
    and no ground-labelled cell was left to take off from. A flat `other` cell at the local
    ground is take-off ground (tolerances.TAKEOFF_GROUND_RISE_M): the L-shape's own proxy with
    all its lawn and street relabelled `other` accepts the lawn home (-16, 2) and suggests
    paved ground beside it. A 1 m crate labelled `other` there, or paved points whose runner-up
    (a third of the votes) is tree, still keep the take-off column away."""
    from planning.airspace.home import check_home, suggest_home

    m, proxy = _lshape()
    pts, lab = proxy.points_enu.copy(), proxy.labels.copy()
    lab[np.isin(lab, [L.LOW_VEGETATION, L.STREET])] = L.OTHER

    def airspace(p, labels, **kw):
        return _airspace(m, ProxyModel(p, labels, **kw))

    home = np.asarray(m.vehicle.home_enu_m, float)
    air = airspace(pts, lab)
    check_home(m, air)                                     # accepted (was: obstacle buffer)
    spot = suggest_home(air, home[:2])
    assert spot is not None and np.hypot(*(spot[:2] - home[:2])) < 1.0
    i, j, _ = air.field.cell_index(spot[None, :2])
    assert air.field.top_label[i[0], j[0]] == L.OTHER
    assert np.isneginf(air.obstacle_clearance[i[0], j[0]])
    # Airborne clearance is unchanged: `other` keeps the general buffer there.
    assert air.clearance[i[0], j[0]] >= m.viewpoints.safety_buffer_m - 0.5

    near = np.hypot(pts[:, 0] - home[0], pts[:, 1] - home[1]) < 1.0
    crate = pts.copy()
    crate[near, 2] += 1.0
    with pytest.raises(InputError, match="obstacle's safety buffer") as e:
        check_home(m, airspace(crate, lab))
    assert e.value.key == "vehicle.home_enu_m"

    ru = np.where(near, L.TREE, 255).astype(np.uint8)
    doubt = airspace(pts, lab, runner_up=ru, runner_up_support=np.where(near, 1 / 3, 0.0))
    with pytest.raises(InputError, match="obstacle's safety buffer"):
        check_home(m, doubt)
    spot = suggest_home(doubt, home[:2])
    assert spot is not None and np.hypot(*(spot[:2] - home[:2])) > 1.0


def test_a_home_near_a_gap_is_refused_naming_the_gap_and_the_remedy():
    """The L-shape's photo path, by hand: a 3 x 3 m gap in its proxy 4 m from the lawn home
    (ground the 12 photos of a survey clipped to its 40 m world saw from too few positions).
    The refusal says where the nearest gap lies, how far, and what removes it: photos from more
    positions over the box + largest buffer, which this survey falls short of."""
    from planning.airspace.home import check_home

    m, proxy = _lshape()
    p = proxy.points_enu
    keep = ~((np.abs(p[:, 0] + 13.5) < 1.5) & (np.abs(p[:, 1] + 1.0) < 1.5))
    air = _airspace(m, ProxyModel(p[keep], proxy.labels[keep]))
    with pytest.raises(InputError) as e:
        check_home(m, air)
    msg = str(e.value)
    assert e.value.key == "vehicle.home_enu_m"
    assert re.search(r"m² of such gaps, the nearest at \(-1[2-4]\.\d, -?[0-2]\.\d\), [2-4]\.\d m "
                     r"from home\. Photograph them from more positions", msg), msg
    assert re.search(r"the survey falls up to \d+\.\d m short of the planning box \+ largest "
                     r"buffer.*`gcs explore-plan --half-size 44`\), or choose mapped open "
                     r"ground farther from them, e\.g\. \[", msg), msg
