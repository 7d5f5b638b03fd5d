"""Dense MVS (planning/photogrammetry/dense.py) against the renderer's true depth, per surface type.

Nine photos of the embedded House on a 120° arc (15° apart, 18 m from the centre, 10 m up),
rendered at 375 × 250 px (the resolution the evaluation runs stereo at: the paper's camera at
scale 0.5) with exact poses; depth maps from the plane sweep are compared pixel by pixel with
the rendered depth, split by the surface the pixel sees (walls, roofs, ground).
"""

from __future__ import annotations

import numpy as np
import pytest

from planning.photogrammetry import dense as D
from planning import labels as L
from planning.camera import CameraIntrinsics, rotation_world_from_camera, yaw_pitch_from_forward
from simworld.render import render
from simworld.synthetic import build_scene

# The shared fixture renders 9 photos and sweeps them: over a minute of CPU.
pytestmark = pytest.mark.slow

CAMERA = CameraIntrinsics(22.2, 14.6, 30.0, 375, 250)
N = 9


def _surface_types(scene, face: np.ndarray) -> dict[str, np.ndarray]:
    f = np.maximum(face, 0)
    lab = np.where(face >= 0, scene.face_labels[f], 255)
    nz = scene.face_normals()[f, 2]
    building = lab == L.BUILDING
    return {"wall": building & (np.abs(nz) < 0.3), "roof": building & (nz >= 0.3),
            "ground": np.isin(lab, [L.LOW_VEGETATION, L.STREET])}


@pytest.fixture(scope="module")
def house_stereo():
    scene = build_scene("house", 0)
    az = np.radians(120.0 + np.arange(N) * 15.0)       # south-east to south-west façades
    centre = np.array([0.0, 0.0, 4.0])
    pos = np.column_stack([18 * np.sin(az), 18 * np.cos(az), np.full(N, 10.0)])
    yaw, pitch = yaw_pitch_from_forward(centre - pos)
    images, truth, faces = [], [], []
    for p, y, t in zip(pos, yaw, pitch):
        r = render(scene, CAMERA, p, float(y), float(t))
        R = rotation_world_from_camera(float(y), float(t)).T
        images.append(D.PosedImage("x", D.to_grey(r.rgb), CAMERA.K, R, -R @ p))
        truth.append(r.depth)
        faces.append(r.face)
    nbs = [np.array([j for j in (i - 1, i + 1, i - 2, i + 2) if 0 <= j < N][:3])
           for i in range(N)]
    ranges = []
    for d in truth:
        f = d[np.isfinite(d)]
        ranges.append((0.8 * float(np.percentile(f, 2)), 1.2 * float(np.percentile(f, 98))))
    res = D.dense_reconstruct(images, nbs, ranges, D.DenseOptions(voxel_m=0.02))
    return scene, images, truth, faces, res


def test_depth_maps_match_the_rendered_depth_per_surface_type(house_stereo):
    scene, _, truth, faces, res = house_stereo
    stats = {}
    for i in range(2, N - 2):                          # references with neighbours both sides
        types = _surface_types(scene, faces[i])
        for name, m in types.items():
            m = m & np.isfinite(truth[i])
            est = res.depths[i]
            ok = m & np.isfinite(est)
            e = np.abs(est - truth[i])[ok]
            s = stats.setdefault(name, [0, 0, []])
            s[0] += int(m.sum())
            s[1] += int(ok.sum())
            s[2].append(e)
    summary = {k: (v[1] / max(v[0], 1), float(np.median(np.concatenate(v[2]))))
               for k, v in stats.items()}
    print("valid share, median |error| m:", summary)
    # Walls face the cameras: most pixels get a depth, within a few centimetres.
    assert summary["wall"][0] > 0.5 and summary["wall"][1] < 0.03
    # Roofs are slanted against fronto-parallel planes: fewer valid pixels, still accurate.
    assert summary["roof"][0] > 0.25 and summary["roof"][1] < 0.05


def test_geometric_consistency_keeps_accurate_points_only(house_stereo):
    scene, images, truth, faces, res = house_stereo
    raw_err, kept_err = [], []
    for i in range(2, N - 2):
        est = res.depths[i]
        fin = np.isfinite(est.ravel()) & np.isfinite(truth[i].ravel())
        raw_err.append(np.abs(est.ravel() - truth[i].ravel())[fin])
        k = res.consistent[i]
        k = k[np.isfinite(truth[i].ravel()[k])]
        kept_err.append(np.abs(est.ravel()[k] - truth[i].ravel()[k]))
    raw, kept = np.concatenate(raw_err), np.concatenate(kept_err)
    assert len(kept) > 0.2 * len(raw)
    assert np.mean(kept <= 0.05) > 0.9
    assert np.mean(kept <= 0.05) > np.mean(raw <= 0.05) + 0.05
    # The fused cloud lies on the true surface.
    dist, _ = __import__("simworld.evaluation", fromlist=["closest_surface"]).closest_surface(
        res.points_enu, scene)
    assert len(res.points_enu) > 10_000
    assert np.mean(dist <= 0.05) > 0.9


def test_neighbours_prefer_shared_points_under_a_usable_angle():
    # Three cameras 10 m from 100 points at the origin: B is 1° from A (too small a baseline),
    # C 20° from A; C must rank first for A although both share all points.
    pts = np.random.default_rng(0).normal(0, 0.3, (100, 3))
    ang = np.radians([0.0, 1.0, 20.0])
    cen = np.column_stack([10 * np.sin(ang), -10 * np.cos(ang), np.zeros(3)])
    indptr = np.arange(0, 301, 3)
    tracks = np.tile([0, 1, 2], 100)
    nb = D.select_neighbours(cen, pts, indptr, tracks, k=2, min_shared=20)
    assert nb[0].tolist() == [2]                       # B is no neighbour of A at all
    assert nb[2].tolist()[0] in (0, 1)
