"""Proxy model of a synthetic scene as an exploration flight would see it.

Rays of ``n_cameras`` nadir images at ``altitude_m`` (paper §4.1: 10 images at 70 m, 22.2 ×
14.6 mm sensor, 30 mm lens, 750 × 500 px) are cast against the ground-truth mesh; every hit is a
proxy point labelled with the face it hit. Surfaces no camera sees — façades under the balcony
and under the roof eaves, the ground under tree crowns — are missing, as in a real SfM proxy.
Points are thinned on a voxel grid (a coarse proxy, as the planner needs) and get Gaussian
noise of a few centimetres, the order of an exploration-flight dense cloud at 7 cm GSD.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from planning.camera import CameraIntrinsics, ray_directions
from planning.proxy.model import ProxyModel
from .synthetic import SyntheticScene

EXPLORATION_CAMERA = CameraIntrinsics(22.2, 14.6, 30.0, 750, 500)


def nadir_grid(extent_min, extent_max, n_cameras: int = 10, altitude_m: float = 70.0
               ) -> np.ndarray:
    """(n_cameras, 3) camera centres over the scene: 2 rows of n/2 along x (image width east)."""
    cols = max(1, n_cameras // 2)
    rows = int(np.ceil(n_cameras / cols))
    x0, y0 = extent_min[0], extent_min[1]
    x1, y1 = extent_max[0], extent_max[1]
    xs = np.linspace(x0 + (x1 - x0) / (2 * cols), x1 - (x1 - x0) / (2 * cols), cols)
    ys = np.linspace(y0 + (y1 - y0) / (2 * rows), y1 - (y1 - y0) / (2 * rows), rows)
    gx, gy = np.meshgrid(xs, ys)
    c = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, altitude_m)], axis=1)
    return c[:n_cameras]


def proxy_from_nadir_rays(scene: SyntheticScene, camera: CameraIntrinsics = EXPLORATION_CAMERA,
                          n_cameras: int = 10, altitude_m: float = 70.0, voxel_m: float = 0.3,
                          noise_m: float = 0.02, seed: int = 0) -> ProxyModel:
    rs = scene.raycasting_scene()
    centres = nadir_grid(scene.extent_min, scene.extent_max, n_cameras, altitude_m)
    dirs = ray_directions(camera, 0.0, -90.0).reshape(-1, 3)
    pts, face = [], []
    for c in centres:
        rays = np.hstack([np.broadcast_to(c, dirs.shape), dirs]).astype(np.float32)
        hit = rs.cast_rays(o3d.core.Tensor(rays))
        t = hit["t_hit"].numpy()
        ok = np.isfinite(t)
        pts.append(c + dirs[ok] * t[ok, None])
        face.append(hit["primitive_ids"].numpy()[ok].astype(np.int64))
    pts, face = np.concatenate(pts), np.concatenate(face)
    inside = np.all((pts[:, :2] >= scene.extent_min[:2]) & (pts[:, :2] <= scene.extent_max[:2]),
                    axis=1)
    pts, face = pts[inside], face[inside]
    # Voxel thinning: keep the first point of each voxel (deterministic).
    key = np.floor(pts / voxel_m).astype(np.int64)
    key -= key.min(axis=0)
    span = key.max(axis=0) + 1
    flat = (key[:, 0] * span[1] + key[:, 1]) * span[2] + key[:, 2]
    _, first = np.unique(flat, return_index=True)
    first.sort()
    pts, face = pts[first], face[first]
    rng = np.random.default_rng(seed)
    pts = pts + rng.normal(0.0, noise_m, pts.shape)
    return ProxyModel(pts, scene.face_labels[face], scene.face_colors[face])
