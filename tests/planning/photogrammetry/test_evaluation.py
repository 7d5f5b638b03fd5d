"""Reconstruction evaluation (planning/photogrammetry/reconstruction.py + simworld/evaluation.py, gcs evaluate).

Scoring is checked on hand-made point sets and meshes with known answers; the pipeline end to
end on a textured box house: 20 rendered images of an orbit (all four façades) and 20 of a
quarter arc (south and east façades only) are reconstructed with pycolmap and scored.
"""

from __future__ import annotations

import json

import numpy as np
import open3d as o3d
import pytest

from planning.photogrammetry import colmap
from simworld import evaluation as E
from planning.photogrammetry import reconstruction as R
from planning import labels as L
from planning.camera import CameraIntrinsics, yaw_pitch_from_forward
from planning.errors import InputError
from simworld.synthetic import SyntheticScene

WALL = (225, 215, 190)
LAWN = (95, 150, 60)


def _scene(boxes, name="boxes", ground_half=20.0) -> SyntheticScene:
    """Ground square (instance 0) plus closed boxes ``(lo, hi, instance)``; target = 1."""
    h = ground_half
    verts = [np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], float)]
    tris = [np.array([[0, 1, 2], [0, 2, 3]])]
    lab, inst, col = [np.full(2, L.LOW_VEGETATION)], [np.zeros(2)], [np.tile(LAWN, (2, 1))]
    n = 4
    for lo, hi, k in boxes:
        m = o3d.geometry.TriangleMesh.create_box(*np.subtract(hi, lo)).translate(lo)
        v, t = np.asarray(m.vertices), np.asarray(m.triangles)
        verts.append(v)
        tris.append(t + n)
        n += len(v)
        lab.append(np.full(len(t), L.BUILDING))
        inst.append(np.full(len(t), k))
        col.append(np.tile(WALL, (len(t), 1)))
    return SyntheticScene(name, 0, np.concatenate(verts), np.concatenate(tris).astype(np.int32),
                          np.concatenate(lab).astype(np.uint8),
                          np.concatenate(inst).astype(np.int32),
                          np.concatenate(col).astype(np.uint8), 1, np.array([0.0, 0.0, 5.0]),
                          np.array([-h, -h, 0.0]), np.array([h, h, 20.0]))


@pytest.fixture(scope="module")
def stacked():
    """Box A 2×2×2 m on the ground, box B 2×2×1 m on top of it (shared face at z = 2), and a
    second object (instance 2) 3 m east. Visible target area: 4 sides × 2 × 3 + top 4 = 28 m²
    of 24 + 16 = 40 m² of faces."""
    return _scene([((-1, -1, 0), (1, 1, 2), 1), ((-1, -1, 2), (1, 1, 3), 1),
                   ((4, -1, 0), (6, 1, 2), 2)])


@pytest.fixture(scope="module")
def stacked_gt(stacked):
    return E.visible_target_surface(stacked, spacing_m=0.05)


# ------------------------------------------------------------------------------- GT surface
def test_fibonacci_directions_are_unit_and_balanced():
    d = E.fibonacci_directions(200)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.all(np.abs(d.mean(axis=0)) < 0.02)


def test_visible_surface_drops_shared_and_ground_faces(stacked, stacked_gt):
    gt = stacked_gt
    p, n = gt.points_enu, gt.normals
    # Area fractions: Poisson counts, 16000 candidates → a few tenths of a percent of noise.
    assert len(p) / gt.candidates == pytest.approx(28 / 40, abs=0.02)
    assert not np.any((p[:, 2] < 1e-6) & (n[:, 2] < -0.9)), "bottom face on the ground kept"
    assert not np.any((np.abs(p[:, 2] - 2) < 1e-6) & (np.abs(n[:, 2]) > 0.9)), \
        "face shared by the two boxes kept"
    top = (np.abs(p[:, 2] - 3) < 1e-6) & (n[:, 2] > 0.9)
    assert top.sum() == pytest.approx(4 / 0.05**2, rel=0.1)
    # Only the target's faces, never the neighbour's.
    assert p[:, 0].max() <= 1 + 1e-9


def test_visible_surface_rejects_scene_without_target(stacked):
    no_target = _scene([((-1, -1, 0), (1, 1, 2), 2)])
    with pytest.raises(InputError, match="target instance"):
        E.visible_target_surface(no_target, spacing_m=0.1)


# ------------------------------------------------------------------------------- scores
def test_perfect_points_score_one(stacked, stacked_gt):
    s = E.score_points(stacked_gt.points_enu, stacked, stacked_gt, gsd_m=0.02)
    assert s.precision == {"5cm": 1.0, "10cm": 1.0}
    assert s.completeness == {"5cm": 1.0, "10cm": 1.0}
    assert s.f_score == {"5cm": 1.0, "10cm": 1.0}
    assert s.points_kind == "sparse" and s.num_target_points == len(stacked_gt.points_enu)


def test_offset_points_fail_the_tight_threshold_only(stacked, stacked_gt):
    pts = stacked_gt.points_enu + 0.07 * stacked_gt.normals   # 7 cm off the surface
    s = E.score_points(pts, stacked, stacked_gt, gsd_m=0.02)
    assert s.precision["5cm"] == 0.0 and s.precision["10cm"] == 1.0
    assert s.completeness["5cm"] == 0.0
    # Offset points of wall samples within 7 cm of the lawn are closer to the lawn: not target.
    assert s.completeness["10cm"] == pytest.approx(1.0, abs=0.01)
    assert s.f_score["5cm"] == 0.0


def test_half_the_target_gives_half_completeness(stacked, stacked_gt):
    p = stacked_gt.points_enu
    west = p[:, 0] < -0.999                          # the west side: 6 of 28 m²
    s = E.score_points(p[west], stacked, stacked_gt, gsd_m=0.02)
    assert s.precision["5cm"] == 1.0
    # GT samples within 5 cm of the west face: the face plus 5 cm strips of the adjacent faces.
    assert s.completeness["5cm"] == pytest.approx((6 + 0.05 * (3 + 3 + 2 + 2 * 3)) / 28,
                                                  abs=0.02)


def test_points_of_other_objects_are_not_scored(stacked, stacked_gt):
    rng = np.random.default_rng(1)
    other = np.column_stack([rng.uniform(4.2, 5.8, 300), rng.uniform(-0.8, 0.8, 300),
                             np.full(300, 2.01)])          # on the neighbour's roof
    ground = np.column_stack([rng.uniform(-10, -5, 300), rng.uniform(-5, 5, 300),
                              np.full(300, 0.01)])
    floating = np.array([[0.0, 0.0, 3.5]])                 # 50 cm above the target's top
    pts = np.concatenate([stacked_gt.points_enu[::4], other, ground, floating])
    s = E.score_points(pts, stacked, stacked_gt, gsd_m=0.02)
    assert s.num_points == len(pts)
    assert s.num_target_points == len(stacked_gt.points_enu[::4]) + 1
    assert s.precision["10cm"] == pytest.approx(1 - 1 / s.num_target_points)


def test_density_against_gsd(stacked, stacked_gt):
    def roof_grid(step):
        g = np.arange(-0.9, 0.9, step)
        xx, yy = np.meshgrid(g, g)
        return np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, 3.0)])

    fine = E.score_points(roof_grid(0.015), stacked, stacked_gt, gsd_m=0.02)
    assert fine.density == {"gsd": 1.0, "1.5gsd": 1.0}
    assert fine.mean_nn_distance_m == pytest.approx(0.015, abs=1e-6)
    coarse = E.score_points(roof_grid(0.025), stacked, stacked_gt, gsd_m=0.02)
    assert coarse.density == {"gsd": 0.0, "1.5gsd": 1.0}


def test_no_points_scores_zero(stacked, stacked_gt):
    s = E.score_points(np.zeros((0, 3)), stacked, stacked_gt, gsd_m=0.02)
    assert s.num_target_points == 0
    assert s.precision["5cm"] == s.completeness["5cm"] == s.f_score["5cm"] == 0.0


def test_coverage_ceiling_counts_the_photos_that_see_each_sample(stacked, stacked_gt):
    # Two photos 10 m south of the stacked boxes looking north: the south face (a quarter of
    # the wall area) is seen by both, the other walls and the top by none; one photo of the
    # pair sees the south face once.
    cam = CameraIntrinsics(22.2, 14.6, 30.0, 750, 500)
    caps = R.Captures.from_arrays([(0, -10, 1.5), (0.5, -10, 1.5)], [0, 0], [0, 0])
    counts = E.photos_seeing(stacked_gt, stacked, cam, caps)
    south = stacked_gt.normals[:, 1] < -0.9
    assert (counts[south] == 2).all() and (counts[~south] == 0).all()
    c = E.coverage_ceiling(counts, stacked_gt)
    assert c["walls"]["seen_2"] == pytest.approx(0.25, abs=0.02)
    assert c["roofs"]["seen_1"] == 0.0
    one = E.coverage_ceiling(E.photos_seeing(stacked_gt, stacked, cam,
                                             R.Captures.from_arrays([(0, -10, 1.5)], [0], [0])),
                             stacked_gt)
    assert one["walls"]["seen_1"] == pytest.approx(0.25, abs=0.02) and one["all"]["seen_2"] == 0


# ------------------------------------------------------------------------------- plan input
def _plan(positions, yaw, pitch, **extra) -> dict:
    wps = [{"enu_m": [0.0, 0.0, 0.0], "lat_deg": 0, "lon_deg": 0, "alt_m": 0, "yaw_deg": 0,
            "gimbal_pitch_deg": 0, "capture": False}]
    wps += [{"enu_m": list(map(float, p)), "lat_deg": 0, "lon_deg": 0, "alt_m": 0,
             "yaw_deg": float(y), "gimbal_pitch_deg": float(t), "capture": True}
            for p, y, t in zip(positions, yaw, pitch)]
    return {"frame": {"origin_lat_deg": 48.0, "origin_lon_deg": 11.0, "origin_alt_m": 500.0},
            "waypoints": wps + wps[:1], **extra,
            "metrics": {"path_length_m": 0.0, "images": len(positions),
                        "restricted_length_m": {}, "prohibited_viewpoints": 0, "predicted": {},
                        "timings_s": {}}}


def test_captures_from_plan_keeps_capture_waypoints_in_order():
    plan = _plan([(1, 2, 3), (4, 5, 6)], [10, 20], [-30, -40])
    c = R.captures_from_plan(plan)
    assert c.names == ("img_0000.png", "img_0001.png")
    assert np.array_equal(c.positions_enu, [[1, 2, 3], [4, 5, 6]])
    assert list(c.yaw_deg) == [10, 20] and list(c.pitch_deg) == [-30, -40]


def test_plan_without_captures_is_an_input_error():
    with pytest.raises(InputError, match="no capture waypoints"):
        R.captures_from_plan(_plan([], [], []))


def test_missing_plan_dir_and_missing_ground_truth(tmp_path):
    with pytest.raises(InputError, match="not a plan directory"):
        E.load_plan_input(tmp_path / "nope")
    with pytest.raises(InputError, match="no plan.json"):
        E.load_plan_input(tmp_path)
    cam = {"sensor_width_mm": 22.2, "sensor_height_mm": 14.6, "focal_length_mm": 30.0,
           "image_width_px": 750, "image_height_px": 500}
    (tmp_path / "plan.json").write_text(json.dumps(_plan([(0, -20, 5)], [0], [0], camera=cam)))
    with pytest.raises(InputError, match="no ground truth"):
        E.load_plan_input(tmp_path)
    inp = E.load_plan_input(tmp_path, scene_name="lshape")
    assert inp.camera.image_width_px == 750 and inp.gsd_m == pytest.approx(0.02)


def test_cli_bad_input_one_line_exit_2_nothing_written(tmp_path):
    from typer.testing import CliRunner

    from gcs.cli import app

    (tmp_path / "plan.json").write_text(json.dumps(_plan([], [], [])))
    res = CliRunner().invoke(app, ["evaluate", str(tmp_path), "--scene", "lshape"])
    assert res.exit_code == 2
    assert "no capture waypoints" in res.output and len(res.output.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.json"]


# ------------------------------------------------------------------------------- end to end
# A 8 × 6 × 5 m box house; camera with the mission camera's field of view at 600 × 400 px
# (GSD 2.5 cm at the 16 m orbit radius) to keep the two reconstructions within ~2 minutes.
HOUSE = ((-4.0, -3.0, 0.0), (4.0, 3.0, 5.0))
CAMERA = CameraIntrinsics(22.2, 14.8, 30.0, 600, 400)


def _orbit(start_az_deg: float, arc_deg: float, n: int = 20, radius_m: float = 16.0,
           height_m: float = 7.0) -> R.Captures:
    az = np.radians(start_az_deg + np.arange(n) * arc_deg / n)
    centre = np.array([0.0, 0.0, 2.5])
    pos = np.column_stack([radius_m * np.sin(az), radius_m * np.cos(az), np.full(n, height_m)])
    yaw, pitch = yaw_pitch_from_forward(centre - pos)
    return R.Captures.from_arrays(pos, yaw, pitch)


@pytest.fixture(scope="module")
def box_runs(tmp_path_factory):
    scene = _scene([(*HOUSE, 1)], name="box")
    gt = E.visible_target_surface(scene, spacing_m=0.03)
    # Completeness of the north and west façades alone (the quarter arc never sees them).
    nw = (gt.normals[:, 1] > 0.9) | (gt.normals[:, 0] < -0.9)
    gt_nw = E.GroundTruthSurface(gt.points_enu[nw], gt.normals[nw], gt.spacing_m, int(nw.sum()))
    out = {}
    # Sequential matching only (the spatial second mapping is covered by the House runs of
    # tools/bench_reconstruction.py); dense MVS on the full orbit, sparse points for the arc.
    seq = R.ReconstructionOptions(spatial=False, sequential_overlap=5)
    for key, caps in (("all", _orbit(0.0, 360.0)), ("two", _orbit(90.0, 90.0))):
        work = tmp_path_factory.mktemp(key)
        out[key] = E.evaluate_captures(scene, CAMERA, caps, work, 0.02, seq, gt=gt,
                                       dense=key == "all")
        pts = np.asarray(o3d.io.read_point_cloud(str(work / "points_enu.ply")).points)
        assert len(pts) == out[key]["scores"]["num_points"]
        out[key]["nw"] = E.score_points(pts, scene, gt_nw, 0.02)
    return out


@pytest.mark.slow
def test_reconstruction_registers_all_images_and_scores_in_range(box_runs):
    for key, rec in box_runs.items():
        assert rec["registered"] == rec["images"] == 20, key
        assert rec["registration"]["sequential"]["models"] == rec["models"], key
        assert rec["points_kind"] == ("dense" if key == "all" else "sparse")
        assert rec["alignment_rmse_m"] < 0.2
        assert 0 < rec["mean_reprojection_error_px"] < 1.5
        s = rec["scores"]
        for group in ("precision", "completeness", "f_score", "density"):
            assert all(0.0 <= v <= 1.0 for v in s[group].values()), (key, group)
        # SIFT / stereo points on a textured wall 16 m away: most within 10 cm of the truth.
        assert s["precision"]["10cm"] > 0.8, key
        assert s["num_target_points"] > 500, key


@pytest.mark.slow
def test_dense_points_are_far_more_complete_than_sparse_ones(box_runs):
    rec = box_runs["all"]
    dense, sparse = rec["scores"], rec["sparse_scores"]
    assert dense["num_target_points"] > 10 * sparse["num_target_points"]
    assert dense["completeness"]["5cm"] > sparse["completeness"]["5cm"] + 0.2
    # Measured 0.68 at 5 cm (box orbit, 20 photos at half resolution); the floor is a sanity
    # check, the claim is the completeness above.
    assert dense["precision"]["5cm"] > 0.6
    # One depth map per registered photo, even where COLMAP put a photo in two models.
    assert rec["dense"]["images"] == 20 and rec["dense"]["consistent_fraction"] > 0.1


@pytest.mark.slow
def test_all_facades_plan_is_more_complete_than_two_facade_plan(box_runs):
    all_, two = box_runs["all"]["sparse_scores"], box_runs["two"]["sparse_scores"]
    assert all_["completeness"]["10cm"] > two["completeness"]["10cm"] + 0.03
    assert all_["f_score"]["10cm"] > two["f_score"]["10cm"]
    # The quarter arc never sees the north and west façades; the orbit does.
    assert box_runs["two"]["nw"].completeness["10cm"] < 0.02
    assert box_runs["all"]["nw"].completeness["10cm"] > 0.1


def test_pose_priors_for_spatial_matching_are_the_planned_positions(tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    from PIL import Image

    caps = R.Captures.from_arrays([(1, 2, 3), (4, 5, 6), (-7, 8, 9)], [0, 90, 180], [0, -45, -90])
    for name in caps.names:
        Image.new("RGB", (64, 48), (120, 120, 120)).save(tmp_path / name)
    db_path = tmp_path / "database.db"
    pycolmap.Database.open(str(db_path)).close()          # import_images wants it to exist
    pycolmap.import_images(db_path, tmp_path, camera_mode=pycolmap.CameraMode.SINGLE,
                           image_names=list(caps.names))
    colmap.write_pose_priors(db_path, dict(zip(caps.names, caps.positions_enu)), 0.5)
    db = pycolmap.Database.open(str(db_path))
    try:
        by_data = {img.data_id.id: img.name for img in db.read_all_images()}
        priors = {by_data[p.corr_data_id.id]: np.asarray(p.position)
                  for p in db.read_all_pose_priors()}
    finally:
        db.close()
    assert sorted(priors) == list(caps.names)
    for name, pos in zip(caps.names, caps.positions_enu):
        assert np.allclose(priors[name], pos)


def _plane_grid(u: np.ndarray, v: np.ndarray, axes: str) -> np.ndarray:
    """Points of a grid: ``axes`` "yz" -> the wall x = 0, "xy" -> the eave z = 1."""
    uu, vv = (a.ravel() for a in np.meshgrid(u, v))
    zero, one = np.zeros(uu.size), np.ones(uu.size)
    return (np.column_stack([zero, uu, vv]) if axes == "yz"
            else np.column_stack([vv, uu, one]))


def test_normal_aware_completeness_at_an_edge():
    """A wall (x = 0, 0 <= z <= 1) and an eave (z = 1, 0.01 <= x <= 1) meeting at the edge
    x = 0, z = 1; GT samples every 2 cm. Only the wall reconstructed (1 cm grid): plain
    completeness counts the eave's samples within d of the wall's top as complete, the
    normal-aware one does not; with both planes reconstructed both are 1."""
    s = np.arange(0.0, 1.0 + 1e-9, 0.02)
    wall_gt = _plane_grid(s, s, "yz")
    eave_gt = _plane_grid(s, s[1:], "xy")           # x from 0.02: no sample on the edge
    gt = E.GroundTruthSurface(np.concatenate([wall_gt, eave_gt]),
                              np.concatenate([np.tile([1.0, 0, 0], (len(wall_gt), 1)),
                                              np.tile([0, 0, 1.0], (len(eave_gt), 1))]),
                              0.02, len(wall_gt) + len(eave_gt))
    fine = np.arange(0.0, 1.0 + 1e-9, 0.01)
    wall = _plane_grid(fine, fine, "yz")
    wall_share = len(wall_gt) / len(gt.points_enu)
    normals = E.estimate_normals(wall)
    assert np.abs(normals[:, 0]) == pytest.approx(1.0, abs=1e-6)     # the wall's normal
    aware = E.normal_aware_completeness(wall, normals, gt)
    plain = {k: float(np.mean(E.cloud_to_cloud_distance(gt.points_enu, wall) <= d))
             for k, d in (("5cm", 0.05), ("10cm", 0.10))}
    # Eave samples at x = 0.02..d are within d of the wall's top edge: 2 and 5 of 50 columns.
    for key, columns in (("5cm", 2), ("10cm", 5)):
        assert plain[key] == pytest.approx(wall_share + (1 - wall_share) * columns / 50)
        assert aware[key] == pytest.approx(wall_share)
    # Both planes reconstructed: the normals bend near the edge, but an agreeing point lies
    # within d of every sample.
    both = np.concatenate([wall, _plane_grid(fine, fine[1:], "xy")])
    assert E.normal_aware_completeness(both, E.estimate_normals(both), gt) == {"5cm": 1.0,
                                                                               "10cm": 1.0}
    # No points, or no agreeing normals: nothing is complete.
    assert E.normal_aware_completeness(np.zeros((0, 3)), np.zeros((0, 3)), gt)["10cm"] == 0.0
    tilted = np.tile([0.0, 1.0, 0.0], (len(wall), 1))               # normals along the wall
    assert E.normal_aware_completeness(wall, tilted, gt)["10cm"] == 0.0


def test_perfect_points_are_normal_aware_complete(stacked, stacked_gt):
    # Normals estimated on the 3 cm GT samples bend within a few cm of the boxes' edges, where
    # a face's own samples are near too: 99.4 % / 99.9 % (measured), not exactly 1.
    s = E.score_points(stacked_gt.points_enu, stacked, stacked_gt, gsd_m=0.02)
    assert s.completeness_normal["5cm"] > 0.99 and s.completeness_normal["10cm"] > 0.998
    assert all(s.completeness_normal[k] <= s.completeness[k] for k in s.completeness)
