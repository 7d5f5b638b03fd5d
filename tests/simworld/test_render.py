"""Synthetic camera: geometry against hand-solved ray-plane hits, labels, shading, texture."""

from __future__ import annotations

import numpy as np
import pytest

from planning import labels as L
from planning.camera import CameraIntrinsics, project
from simworld.render import SKY_RGB, Renderer, render, render_poses, renderer_for
from simworld.synthetic import build_scene

CAM = CameraIntrinsics(22.2, 14.6, 30.0, 750, 500)
SMALL = CameraIntrinsics(22.2, 16.65, 24.0, 160, 120)


@pytest.fixture(scope="module")
def house():
    return build_scene("house")


def test_oblique_ground_pixel_depth_matches_hand_computed_ray_plane_hit(house):
    # Camera 6 m above open lawn far south-west of the house, looking north, 30° down.
    pos = np.array([-20.0, -24.0, 6.0])
    theta = np.radians(-30.0)
    fwd = np.array([0.0, np.cos(theta), np.sin(theta)])
    right = np.array([1.0, 0.0, 0.0])
    down = np.array([0.0, np.sin(theta), -np.cos(theta)])      # fwd × right, by hand
    res = render(house, SMALL, pos, 0.0, -30.0)
    f = SMALL.focal_px
    for u, v in ((80, 110), (10, 100), (150, 119)):
        x = (u + 0.5 - SMALL.image_width_px / 2) / f
        y = (v + 0.5 - SMALL.image_height_px / 2) / f
        d = x * right + y * down + fwd
        t = -pos[2] / d[2]                                     # ray parameter to z = 0
        hit = pos + t * d
        assert abs(hit[0]) < 25 and abs(hit[1]) < 25           # still inside the scene
        expected_depth = t                                     # d has unit z-component in cam
        assert res.depth[v, u] == pytest.approx(expected_depth, rel=1e-4)
        assert res.labels[v, u] in (L.LOW_VEGETATION, L.STREET)


def test_nadir_over_garage_roof(house):
    # Flat garage roof at z = 3 m spans x 8..13, y -4..2.
    res = render(house, SMALL, (10.5, -1.0, 40.0), 0.0, -90.0)
    c = res.depth[55:65, 75:85]
    assert np.allclose(c, 37.0, atol=1e-3)
    assert (res.labels[55:65, 75:85] == L.BUILDING).all()


def test_sky_has_no_depth_no_label_sky_colour(house):
    res = render(house, SMALL, (0.0, -200.0, 5.0), 0.0, 20.0)
    top = slice(0, 10)
    assert np.isinf(res.depth[top]).all()
    assert (res.labels[top] == 0).all()
    assert (res.rgb[top] == np.array(SKY_RGB, np.uint8)).all()


def test_depth_backprojects_to_the_pixel_it_came_from(house):
    pos, yaw, pitch = np.array([-30.0, -30.0, 20.0]), 45.0, -25.0
    res = render(house, SMALL, pos, yaw, pitch)
    vv, uu = np.nonzero(np.isfinite(res.depth))
    pick = np.random.default_rng(0).choice(len(uu), 50, replace=False)
    u, v = uu[pick] + 0.5, vv[pick] + 0.5
    z = res.depth[vv[pick], uu[pick]].astype(np.float64)
    from planning.camera import rotation_world_from_camera
    R = rotation_world_from_camera(yaw, pitch)
    cam = np.stack([(u - SMALL.image_width_px / 2) / SMALL.focal_px * z,
                    (v - SMALL.image_height_px / 2) / SMALL.focal_px * z, z], axis=1)
    world = cam @ R.T + pos
    uv, depth = project(world, pos, yaw, pitch, SMALL)
    assert np.allclose(uv, np.stack([u, v], 1), atol=1e-2)
    assert np.allclose(depth, z, rtol=1e-5)


def test_label_image_matches_scene_content(house):
    res = render(house, CAM, (0.0, 0.0, 70.0), 0.0, -90.0)
    present = set(np.unique(res.labels).tolist())
    assert {L.BUILDING, L.STREET, L.LOW_VEGETATION, L.TREE, L.CAR} <= present
    # The house (16 x 8 m footprint + eaves) fills its share of a 52 x 34 m nadir footprint.
    frac = (res.labels == L.BUILDING).mean()
    assert 0.12 < frac < 0.40


def test_sun_side_roof_is_brighter_and_shadows_fall_away_from_the_sun(house):
    # Sun in the south-east: the south roof slope is lit, the north slope is not.
    res = render(house, SMALL, (0.0, 0.0, 60.0), 0.0, -90.0)
    uv, _ = project(np.array([[0.0, -2.5, 9.8], [0.0, 2.5, 9.8]]), (0, 0, 60.0), 0.0, -90.0,
                    SMALL)
    lum = res.rgb.astype(float).mean(axis=2)
    south = lum[int(uv[0, 1]) - 1:int(uv[0, 1]) + 2, int(uv[0, 0]) - 1:int(uv[0, 0]) + 2].mean()
    north = lum[int(uv[1, 1]) - 1:int(uv[1, 1]) + 2, int(uv[1, 0]) - 1:int(uv[1, 0]) + 2].mean()
    assert south > north + 20
    # Lawn just north-west of the house lies in its shadow, lawn south-east of it does not.
    shade, sunny = np.array([[-10.0, 7.0, 0.0]]), np.array([[-2.0, -9.5, 0.0]])
    r = Renderer(house)
    res2 = r.render(SMALL, (-6.0, 0.0, 60.0), 0.0, -90.0)
    res3 = r.render(SMALL, (-6.0, 0.0, 60.0), 0.0, -90.0, shadows=False)
    (us, vs), = project(shade, (-6.0, 0.0, 60.0), 0.0, -90.0, SMALL)[0].astype(int)
    assert res2.labels[vs, us] == L.LOW_VEGETATION
    assert res2.rgb[vs, us].mean() < 0.7 * res3.rgb[vs, us].mean()
    (us, vs), = project(sunny, (-6.0, 0.0, 60.0), 0.0, -90.0, SMALL)[0].astype(int)
    assert (res2.rgb[vs, us] == res3.rgb[vs, us]).all()


def test_texture_is_fixed_to_the_surface_and_has_contrast(house):
    r = renderer_for(house)
    assert renderer_for(house) is r                          # cached per scene
    a = r.render(CAM, (-5.0, -5.0, 40.0), 0.0, -90.0)
    b = r.render(CAM, (-5.0, -5.0, 40.0), 0.0, -90.0)
    assert (a.rgb == b.rgb).all()                            # deterministic
    # The same lawn patch seen from two positions has the same albedo pattern.
    pts = np.stack(np.meshgrid(np.linspace(-16, -11, 12), np.linspace(-11, -8, 8)), -1)
    pts = np.concatenate([pts.reshape(-1, 2), np.zeros((96, 1))], axis=1)
    shift = 50 * CAM.gsd_at(40.0)                            # exactly 50 pixels east
    c = r.render(CAM, (-5.0 + shift, -5.0, 40.0), 0.0, -90.0)
    uva = project(pts, (-5.0, -5.0, 40.0), 0.0, -90.0, CAM)[0].astype(int)
    uvc = project(pts, (-5.0 + shift, -5.0, 40.0), 0.0, -90.0, CAM)[0].astype(int)
    assert (uva[:, 0] - uvc[:, 0] == 50).mean() > 0.9
    la = a.rgb[uva[:, 1], uva[:, 0]].astype(float).mean(axis=1)
    lc = c.rgb[uvc[:, 1], uvc[:, 0]].astype(float).mean(axis=1)
    assert np.corrcoef(la, lc)[0, 1] > 0.95
    assert la.std() > 4.0                                    # not a flat colour


def test_renderer_cache_keeps_only_recent_scenes():
    from simworld import render as R

    scenes = [build_scene("random", seed=s) for s in range(6)]
    first = [R.renderer_for(s) for s in scenes]
    assert len(R._RENDERERS) <= 4
    assert R.renderer_for(scenes[-1]) is first[-1]           # recent: cached
    assert R.renderer_for(scenes[0]) is not first[0]         # evicted: rebuilt


def test_render_poses_on_threads_gives_each_pose_its_own_frame_in_order(house):
    """Threaded rendering (render_poses) is the one-by-one render, pose for pose, in pose order;
    ``then`` runs per frame with its index; fewer poses than threads and none at all work."""
    poses = [((18.0 * np.cos(a), 18.0 * np.sin(a), 9.0), float(np.degrees(a)) + 180.0, -25.0)
             for a in np.linspace(0.0, 2 * np.pi, 7, endpoint=False)]
    one_by_one = [render(house, SMALL, *p) for p in poses]
    threaded = list(render_poses(house, SMALL, iter(poses), threads=3))
    assert len(threaded) == len(poses)
    for a, b in zip(one_by_one, threaded):
        for field in ("rgb", "labels", "depth", "face"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), field
    # The frames differ (the order is checked, not seven copies of one frame).
    assert not np.array_equal(one_by_one[0].face, one_by_one[3].face)
    seen = list(render_poses(house, SMALL, poses, then=lambda i, r: (i, int(r.face.max())),
                             threads=2))
    assert seen == [(i, int(r.face.max())) for i, r in enumerate(one_by_one)]
    assert len(list(render_poses(house, SMALL, poses[:1], threads=4))) == 1
    assert list(render_poses(house, SMALL, [])) == []
