"""Label voting: hand-solved votes, ties, occlusion, and agreement on rendered House images."""

from __future__ import annotations

import numpy as np
import pytest

from planning import labels as L
from planning.camera import CameraIntrinsics, project, rotation_world_from_camera
from simworld.render import renderer_for
from simworld.synthetic import build_scene
from planning.semantics.voting import agreement, vote_labels
from planning.proxy.sfm import visibility
from scene_fixtures import CAM, cams

def test_majority_ties_and_unseen_points():
    c, R = cams([0.0, 1.0, 2.0])
    pts = np.array([[1.0, 0.0, 0.0], [500.0, 0.0, 0.0]])   # the second is outside every frame
    ip, cm = visibility(pts, c, R, CAM)
    assert list(np.diff(ip)) == [3, 0]
    full = lambda v: np.full((30, 40), v, np.uint8)
    v = vote_labels(pts, ip, cm, c, R, CAM, [full(L.TREE), full(L.TREE), full(L.BUILDING)])
    assert v.labels.tolist() == [L.TREE, L.OTHER]
    assert v.votes.tolist() == [3, 0] and v.support[0] == pytest.approx(2 / 3)
    assert np.isnan(v.support[1])
    # The doubt travels with the vote: runner-up building with 1 of 3 votes; none for the unseen.
    assert v.runner_up.tolist() == [L.BUILDING, 255]
    assert v.runner_up_support[0] == pytest.approx(1 / 3) and v.runner_up_support[1] == 0.0
    unanimous = vote_labels(pts, ip, cm, c, R, CAM, [full(L.TREE)] * 3)
    assert unanimous.runner_up[0] == 255 and unanimous.runner_up_support[0] == 0.0
    # Tie 1 : 1 goes to the lower id.
    v = vote_labels(pts, ip, cm, c, R, CAM, [full(L.TREE), full(L.STREET), full(L.OTHER)])
    assert v.labels[0] == L.OTHER          # 0 (other), 2 (street), 4 (tree): 1 : 1 : 1 -> 0
    ip2, cm2 = visibility(pts, c[:2], R[:2], CAM)
    v = vote_labels(pts, ip2, cm2, c[:2], R[:2], CAM, [full(L.TREE), full(L.STREET)])
    assert v.labels[0] == L.STREET


def test_pixel_lookup_matches_camera_projection():
    # Image split at u = 20: a point projecting to u = 19.9 reads the left label.
    c, R = cams([0.0])
    lab = np.zeros((30, 40), np.uint8)
    lab[:, :20], lab[:, 20:] = L.BUILDING, L.CAR
    # u = f x / z + 20 with f = 20 px, z = 10 m: x = -0.005 m -> u = 19.99, x = +0.005 -> 20.01.
    pts = np.array([[-0.005, 0.3, 0.0], [0.005, 0.3, 0.0]])
    uv, _ = project(pts, c[0], 0.0, -90.0, CAM)
    assert uv[0, 0] < 20 < uv[1, 0]
    ip, cm = visibility(pts, c, R, CAM)
    v = vote_labels(pts, ip, cm, c, R, CAM, [lab], ground_overrules=False)   # projection only
    assert v.labels.tolist() == [L.BUILDING, L.CAR]


def test_occluded_points_get_no_vote():
    c, R = cams([0.0, 0.5])
    # A 2 x 2 m roof at z = 5 over the origin hides the ground point below it.
    roof_v = np.array([[-1, -1, 5], [1, -1, 5], [1, 1, 5], [-1, 1, 5]], float)
    roof_t = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 5.0], [3.0, 0.0, 0.0]])
    ip, _ = visibility(pts, c, R, CAM, occluder=(roof_v, roof_t))
    assert np.diff(ip).tolist() == [0, 2, 2]


def test_agreement_maps_subtypes_to_base():
    assert agreement(np.array([L.STREET_MAJOR, L.TREE]), np.array([L.STREET, L.BUILDING])) == 0.5


def test_votes_from_rendered_labels_agree_with_ground_truth():
    scene = build_scene("house")
    r = renderer_for(scene)
    cam = CameraIntrinsics(22.2, 14.6, 30.0, 375, 250)
    centres = np.array([[x, y, 50.0] for x in (-8.0, 8.0) for y in (-6.0, 0.0, 6.0)])
    R = np.repeat(rotation_world_from_camera(0.0, -90.0)[None], len(centres), axis=0)
    renders = [r.render(cam, c, 0.0, -90.0) for c in centres]
    label_images = [res.labels for res in renders]
    # Upward-facing ground-truth surface (what a nadir proxy contains), inside the block.
    up = scene.face_normals()[:, 2] > 0.3
    pts, _, face = scene.sample_surface(0.7, mask=up, seed=3)
    inside = (np.abs(pts[:, 0]) < 18) & (np.abs(pts[:, 1]) < 12)
    pts, face = pts[inside], face[inside]
    ip, cm = visibility(pts, centres, R, cam, occluder=(scene.vertices, scene.triangles),
                        bias_m=0.05)
    seen = np.diff(ip) > 0
    # Visibility agrees with the renderer's depth test (the point is the first surface hit).
    sees = np.zeros((len(pts), len(centres)), bool)
    sees[np.repeat(np.arange(len(pts)), np.diff(ip)), cm] = True
    for j, (c, res) in enumerate(zip(centres, renders)):
        uv, z = project(pts, c, 0.0, -90.0, cam)
        u, vv = np.floor(uv).astype(int).T
        ok = (u >= 1) & (u < cam.image_width_px - 1) & (vv >= 1) & (vv < cam.image_height_px - 1)
        first = np.zeros(len(pts), bool)
        first[ok] = np.abs(res.depth[vv[ok], u[ok]] - z[ok]) < 0.15
        assert (first[ok] == sees[ok, j]).mean() > 0.97
    assert seen.mean() > 0.6         # inner faces of touching solids and ground under crowns
    v = vote_labels(pts, ip, cm, centres, R, cam, label_images)
    truth = scene.face_labels[face]
    assert agreement(v.labels[seen], truth[seen]) > 0.97
    # Without the occlusion test, points under crowns and eaves take the occluder's label.
    ip0, cm0 = visibility(pts, centres, R, cam)
    v0 = vote_labels(pts, ip0, cm0, centres, R, cam, label_images)
    assert agreement(v0.labels, truth) < agreement(v.labels[seen], truth[seen])


def test_no_label_pixels_cast_no_vote():
    from planning.semantics.voting import NO_LABEL

    c, R = cams([0.0, 1.0, 2.0])
    pts = np.array([[1.0, 0.0, 0.0]])
    ip, cm = visibility(pts, c, R, CAM)
    full = lambda v: np.full((30, 40), v, np.uint8)
    v = vote_labels(pts, ip, cm, c, R, CAM, [full(NO_LABEL), full(NO_LABEL), full(L.CAR)])
    assert v.labels[0] == L.CAR and v.votes[0] == 1
    v = vote_labels(pts, ip, cm, c, R, CAM, [full(NO_LABEL)] * 3)
    assert v.labels[0] == L.OTHER and v.votes[0] == 0
