"""Small hand-made scenes and true-surface measures that test modules in several folders use
(one place, so a test module never imports another: that works only when both happen to be
collected in the same run)."""

from __future__ import annotations

import numpy as np

from planning.camera import CameraIntrinsics, rotation_world_from_camera

# A tiny nadir camera for vote tests: f = 20 px, 40 x 30 px.
CAM = CameraIntrinsics(8.0, 6.0, 4.0, 40, 30)


def cams(xs, z=10.0):
    """Centres (k, 3) at ``(x, 0, z)`` for x in ``xs`` and their nadir rotations (k, 3, 3)."""
    c = np.array([[x, 0.0, z] for x in xs])
    R = np.repeat(rotation_world_from_camera(0.0, -90.0)[None], len(xs), axis=0)
    return c, R


def path_samples(traj, step=0.25):
    """Points every ``step`` m along a trajectory's legs, the vertical legs over home left out."""
    pts = []
    for a, b, ka, kb in zip(traj.positions[:-1], traj.positions[1:], traj.kind[:-1], traj.kind[1:]):
        if "home" in (ka, kb):
            continue          # vertical take-off / landing over home
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
        pts.append(a + (b - a) * np.linspace(0, 1, n)[:, None])
    return np.concatenate(pts)


def true_distance(scene, pts, faces):
    """Distance (m) of each point to the ground-truth triangles ``faces`` of ``scene``
    (open3d's ray-casting scene, independent of the planner's occupancy)."""
    import open3d as o3d

    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(o3d.core.Tensor(scene.vertices.astype(np.float32)),
                     o3d.core.Tensor(scene.triangles[faces].astype(np.uint32)))
    return rs.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()


def cube_cityjson(x0: float, y0: float, size: float = 4.0) -> dict:
    """A CityJSON 2.0 building: one closed cube (outward CCW rings), integer vertices."""
    s = int(size * 1000)
    v = [[0, 0, 0], [s, 0, 0], [s, s, 0], [0, s, 0], [0, 0, s], [s, 0, s], [s, s, s], [0, s, s]]
    shell = [[[0, 3, 2, 1]], [[4, 5, 6, 7]], [[0, 1, 5, 4]], [[1, 2, 6, 5]], [[2, 3, 7, 6]],
             [[3, 0, 4, 7]]]
    return {"type": "CityJSON", "version": "2.0",
            "transform": {"scale": [0.001, 0.001, 0.001], "translate": [x0, y0, 0.33]},
            "CityObjects": {"b1": {"type": "Building", "geometry": [
                {"type": "Solid", "lod": "1", "boundaries": [shell]}]}},
            "vertices": v}
