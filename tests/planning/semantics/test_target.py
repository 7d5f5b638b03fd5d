"""Target extraction: region growing stays on the clicked building, completion adds façades."""

import numpy as np
import pytest
import shapely

from planning import labels as L
from planning.errors import InputError
from planning.proxy.model import ProxyModel
from simworld.raycast_proxy import proxy_from_nadir_rays
from simworld.synthetic import build_scene
from planning.semantics.target import extract_target


@pytest.mark.parametrize("name, seed", [("house", 0), ("house", 4), ("lshape", 0), ("lshape", 7)])
def test_target_is_the_clicked_building_completed_to_the_ground(name, seed):
    scene = build_scene(name, seed)
    proxy = proxy_from_nadir_rays(scene, seed=seed)
    t = extract_target(proxy, scene.target_seed_enu)
    # Every extracted point lies on the target building of the ground truth.
    rs = scene.raycasting_scene()
    import open3d as o3d
    q = rs.compute_closest_points(o3d.core.Tensor(proxy.points_enu[t.point_index]
                                                  .astype(np.float32)))
    inst = scene.face_instance[q["primitive_ids"].numpy()]
    assert np.mean(inst == scene.target_instance) > 0.99
    # ... and almost all of the target's proxy points were found (garage included).
    target_faces = scene.face_instance == scene.target_instance
    q_all = rs.compute_closest_points(o3d.core.Tensor(proxy.points_enu.astype(np.float32)))
    on_target = (target_faces[q_all["primitive_ids"].numpy()]
                 & (proxy.labels == L.BUILDING))
    assert len(t.point_index) >= 0.97 * on_target.sum()
    # Completion: façade samples reach down to the ground with horizontal outward normals.
    walls = t.points[t.completed]
    assert walls[:, 2].min() < t.ground_z + 1.0
    assert np.allclose(t.normals[t.completed, 2], 0.0)
    probe = walls[:, :2] + 0.5 * t.normals[t.completed, :2]
    assert not shapely.contains_xy(t.footprint, probe[:, 0], probe[:, 1]).any()
    # Normals are unit length and roofs face up.
    assert np.allclose(np.linalg.norm(t.normals, axis=1), 1.0)
    observed = ~t.completed
    assert (t.normals[observed & (np.abs(t.normals[:, 2]) > 0.3), 2] > 0).all()
    top = observed & (t.points[:, 2] > t.top_z - 0.5)
    assert np.mean(t.normals[top, 2] > 0.5) > 0.8


@pytest.mark.parametrize("name, seed", [("lshape", 0), ("lshape", 7)])
def test_target_does_not_depend_on_the_proxy_point_order(name, seed):
    """The same proxy listed in another order gives the same surface points and normals (the
    k-nearest normals and first-in-voxel thinning once made lshape-7 differ between machines)."""
    scene = build_scene(name, seed)
    proxy = proxy_from_nadir_rays(scene, seed=seed)
    ref = extract_target(proxy, scene.target_seed_enu)
    for s in (1, 2):
        perm = np.random.default_rng(s).permutation(len(proxy.labels))
        t = extract_target(ProxyModel(proxy.points_enu[perm], proxy.labels[perm]),
                           scene.target_seed_enu)
        assert np.array_equal(t.points, ref.points)
        assert np.allclose(t.normals, ref.normals, atol=1e-6)


def test_house_footprint_includes_the_attached_garage():
    scene = build_scene("house", 0)
    t = extract_target(proxy_from_nadir_rays(scene), scene.target_seed_enu)
    assert t.footprint.bounds[2] > 12.5                      # garage reaches x = 13
    assert shapely.contains_xy(t.footprint, 10.5, -1.0)


def test_seed_not_on_a_building_is_an_error():
    scene = build_scene("house", 0)
    proxy = proxy_from_nadir_rays(scene)
    with pytest.raises(InputError, match="not on a building") as e:
        extract_target(proxy, [-14.0, -15.0, 0.0])           # on the main road
    assert e.value.key == "target.seed_enu_m"
    with pytest.raises(InputError, match="from the nearest proxy point"):
        extract_target(proxy, [0.0, 0.0, 40.0])              # in the air above the house


def test_proxy_without_buildings_is_an_error():
    rng = np.random.default_rng(1)
    p = ProxyModel(rng.uniform(-10, 10, (500, 3)) * [1, 1, 0], np.full(500, L.STREET))
    with pytest.raises(InputError, match="no building"):
        extract_target(p, [0.0, 0.0, 0.0])
