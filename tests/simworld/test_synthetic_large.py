"""Large and long target buildings in the synthetic generator ("farm", "random_large")."""

import numpy as np
import pytest

from planning import labels as L
from simworld.synthetic import build_scene


def _target_box(s):
    v = s.vertices[s.triangles[s.face_instance == s.target_instance]].reshape(-1, 3)
    return v.min(axis=0), v.max(axis=0)


def test_farm_is_the_long_low_building_with_a_road_and_trees():
    s = build_scene("farm", 0)
    lo, hi = _target_box(s)
    # 60 x 16 m walls plus 0.8 m overhangs; ridge at 9 m.
    assert hi[0] - lo[0] == pytest.approx(61.6) and hi[1] - lo[1] == pytest.approx(17.6)
    assert hi[2] == pytest.approx(9.0)
    assert (s.face_labels == L.STREET).any() and (s.face_labels == L.TREE).any()
    assert np.all(s.extent_min[:2] < lo[:2] - 20) and np.all(s.extent_max[:2] > hi[:2] + 15)


@pytest.mark.parametrize("seed", range(6))
def test_random_large_targets_are_large_and_deterministic(seed):
    s = build_scene("random_large", seed)
    lo, hi = _target_box(s)
    length, width = hi[0] - lo[0], hi[1] - lo[1]
    assert 30.0 <= length <= 80.0 + 2.5 and 10.0 <= width <= 25.0 + 2.5
    assert 4.0 <= hi[2] <= 21.5
    assert np.array_equal(s.vertices, build_scene("random_large", seed).vertices)
    # The roof seed lies on the target and the road runs beside it.
    assert lo[2] <= s.target_seed_enu[2] <= hi[2]
    street = s.face_labels == L.STREET
    sy = s.vertices[s.triangles[street]].reshape(-1, 3)[:, 1]
    assert sy.max() < lo[1]


def test_visibility_in_chunks_with_occlusion_queries_is_the_closest_hit_definition(
        house, monkeypatch):
    """compute_views processes viewpoints in chunks and tests occlusion by an any-hit query
    to the reach d − tolerance: the same pairs as one pass over all viewpoints, and each
    pair's visibility is the definition — the closest hit no nearer than the tolerance before
    the point — wherever that hit is not within 1 mm of the threshold (float32 rounding)."""
    import open3d as o3d
    from planning.tolerances import VISIBILITY_TOLERANCE_M
    from planning.viewpoints import visibility as V

    mission, site = house
    cams = site.viewpoints.positions_enu[::4]
    pts, nrm = site.target.points, site.target.normals
    req = mission.requirements
    args = (cams, pts, nrm, site.occluder, mission.camera, mission.d_max_m, req.alpha_min_deg,
            req.alpha_max_deg, mission.viewpoints.look_at_k)
    whole = V.compute_views(*args)
    monkeypatch.setattr(V, "_CHUNK_PAIRS", 20_000)
    assert len(list(V._viewpoint_chunks(cams, pts, 2 * mission.d_max_m))) > 5
    chunked = V.compute_views(*args)
    for f in ("vp", "sp", "dist_m", "alpha_deg", "seg", "reward", "yaw_deg", "pitch_deg"):
        assert np.array_equal(getattr(whole, f), getattr(chunked, f)), f
    assert len(whole.vp) > 10_000
    # Visibility before the frustum against a closest-hit cast of the unit rays.
    ci, pi, d, to_cam = (np.concatenate(x) for x in zip(*V._candidate_blocks(
        cams, pts, nrm, 2 * mission.d_max_m)))
    vis = set(zip(*V._visible_pairs(cams, pts, nrm, site.occluder, 2 * mission.d_max_m)[:2]))
    rays = np.hstack([cams[ci], -to_cam]).astype(np.float32)
    t_hit = site.occluder.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    margin = t_hit - (d - VISIBILITY_TOLERANCE_M)
    clear = np.abs(margin) > 1e-3
    got = np.array([(a, b) in vis for a, b in zip(ci, pi)])
    assert np.array_equal(got[clear], margin[clear] >= 0)
    assert 0.2 < got.mean() < 0.9 and clear.mean() > 0.999
