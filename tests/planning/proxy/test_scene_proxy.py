"""Synthetic scenes, the proxy PLY contract, the ENU frame and the camera model."""

import numpy as np
import pytest

from planning import labels as L
from planning.camera import (CameraIntrinsics, forward_from_yaw_pitch, project,
                             rotation_world_from_camera, yaw_pitch_from_forward)
from planning.errors import InputError
from planning.geodesy import LocalFrame
from planning.proxy.model import ProxyModel
from simworld.raycast_proxy import proxy_from_nadir_rays
from simworld.synthetic import SyntheticScene, build_scene

CAM = CameraIntrinsics(22.2, 14.6, 30.0, 750, 500)


def test_house_matches_the_paper_dimensions():
    s = build_scene("house", 0)
    tgt = s.face_instance == s.target_instance
    v = s.vertices[np.unique(s.triangles[tgt])]
    main = v[v[:, 0] <= 8.6 + 1e-6]           # house body + roof, without the garage
    ext = main.max(axis=0) - main.min(axis=0)
    assert ext[0] == pytest.approx(16 + 1.2, abs=0.01)   # 16 m plus 0.6 m eaves each side
    assert main[:, 2].max() == pytest.approx(12.0)
    assert set(np.unique(s.face_labels)) >= {L.BUILDING, L.STREET, L.LOW_VEGETATION, L.TREE,
                                             L.CAR}
    assert np.allclose(s.extent_max - s.extent_min, [50, 50, 30])


@pytest.mark.parametrize("name", ["house", "lshape", "random"])
def test_scenes_are_deterministic_and_round_trip(tmp_path, name):
    a, b = build_scene(name, 3), build_scene(name, 3)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.face_labels, b.face_labels)
    a.to_ply(tmp_path / "gt.ply")
    c = SyntheticScene.from_ply(tmp_path / "gt.ply")
    assert np.allclose(c.vertices, a.vertices) and np.array_equal(c.triangles, a.triangles)
    assert np.array_equal(c.face_instance, a.face_instance)
    assert c.target_instance == a.target_instance and c.name == name


def test_nadir_proxy_misses_the_facade_under_the_balcony():
    s = build_scene("house", 0)
    p = proxy_from_nadir_rays(s)
    # The south wall under the balcony slab (x 0..5.5, y = -4, z < 3) is hidden from above.
    # Rays from the side graze the slab's ends, so look at its middle.
    under = ((p.points_enu[:, 0] > 1.5) & (p.points_enu[:, 0] < 4.0)
             & (np.abs(p.points_enu[:, 1] + 4.0) < 0.15) & (p.points_enu[:, 2] > 0.5)
             & (p.points_enu[:, 2] < 2.8) & (p.labels == L.BUILDING))
    assert under.sum() == 0
    # ... while the open west gable wall (x = -8) is seen by the cameras to its west.
    gable = ((np.abs(p.points_enu[:, 0] + 8.0) < 0.15) & (p.points_enu[:, 2] > 1.0)
             & (p.points_enu[:, 2] < 6.0) & (p.labels == L.BUILDING))
    assert gable.sum() > 20
    # The labels come from the faces hit: roofs are building, the road is street.
    near_ridge = np.linalg.norm(p.points_enu - [0, 0, 12], axis=1) < 1.0
    assert (p.labels[near_ridge] == L.BUILDING).all()


def test_proxy_ply_round_trip_and_errors(tmp_path):
    rng = np.random.default_rng(0)
    p = ProxyModel(rng.normal(size=(50, 3)) * 10, rng.integers(0, 7, 50),
                   rng.integers(0, 255, (50, 3)), None)
    p.to_ply(tmp_path / "p.ply", extra={"views": np.arange(50, dtype=np.uint16)})
    q = ProxyModel.from_ply(tmp_path / "p.ply")
    assert np.allclose(q.points_enu, p.points_enu) and np.array_equal(q.labels, p.labels)
    assert np.array_equal(q.colors, p.colors) and q.normals is None
    (tmp_path / "junk.ply").write_bytes(b"not a ply at all")
    with pytest.raises(InputError, match="junk.ply"):
        ProxyModel.from_ply(tmp_path / "junk.ply")
    from plyfile import PlyData, PlyElement
    v = np.zeros(3, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    PlyData([PlyElement.describe(v, "vertex")]).write(str(tmp_path / "nolabel.ply"))
    with pytest.raises(InputError, match="label"):
        ProxyModel.from_ply(tmp_path / "nolabel.ply")
    v = np.zeros(3, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("label", "u1")])
    v["x"][1] = np.nan
    PlyData([PlyElement.describe(v, "vertex")]).write(str(tmp_path / "nan.ply"))
    with pytest.raises(InputError, match="non-finite"):
        ProxyModel.from_ply(tmp_path / "nan.ply")
    v = np.zeros(0, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("label", "u1")])
    PlyData([PlyElement.describe(v, "vertex")]).write(str(tmp_path / "empty.ply"))
    with pytest.raises(InputError, match="no points"):
        ProxyModel.from_ply(tmp_path / "empty.ply")


@pytest.mark.parametrize("lat", [-33.9, 0.0, 48.1, 69.6])
def test_enu_round_trip(lat):
    f = LocalFrame.from_origin(lat, 11.5, 420.0)
    enu = np.array([[0, 0, 0], [120.5, -80.25, 33.0], [-500, 300, 2]], float)
    la, lo, al = f.to_geodetic(enu)
    assert np.allclose(f.to_enu(la, lo, al), enu, atol=1e-6)
    # 1e-3 degree of latitude is about 111 m north.
    n = f.to_enu([lat + 1e-3], [11.5], [420.0])[0]
    assert n[1] == pytest.approx(110.6 + 1.1 * (abs(lat) / 90), rel=0.02) and abs(n[0]) < 1e-6


def test_camera_conventions():
    # Yaw clockwise from north, pitch 0 horizontal / -90 nadir.
    assert np.allclose(forward_from_yaw_pitch(90.0, 0.0), [1, 0, 0], atol=1e-12)
    assert np.allclose(forward_from_yaw_pitch(0.0, -90.0), [0, 0, -1], atol=1e-12)
    yaw, pitch = yaw_pitch_from_forward(np.array([[-1.0, 0, -1.0]]))
    assert yaw[0] == pytest.approx(270.0) and pitch[0] == pytest.approx(-45.0)
    R = rotation_world_from_camera(30.0, -20.0)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) == pytest.approx(1)
    # A point straight ahead lands on the principal point; one up in the world lands higher
    # in the image (smaller v).
    c = np.array([1.0, 2.0, 3.0])
    f = forward_from_yaw_pitch(30.0, -20.0)
    uv, depth = project(np.array([c + 10 * f, c + 10 * f + [0, 0, 1]]), c, 30.0, -20.0, CAM)
    assert np.allclose(uv[0], [375, 250]) and depth[0] == pytest.approx(10.0)
    assert uv[1, 1] < uv[0, 1]
    assert CAM.distance_for_gsd(0.02) == pytest.approx(20.27, abs=0.01)
