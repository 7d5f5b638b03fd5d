"""Mesh geometry of the preview's plan overlays, pure numpy: the flight path as a tube, camera
frustums as line segments, zones as vertical prisms. ENU metres in, vertices and triangles (or
segment endpoints) out; meshcat is not needed here."""

from __future__ import annotations

import logging

import numpy as np

from planning.camera import CameraIntrinsics, rotation_world_from_camera

log = logging.getLogger(__name__)

FRUSTUM_DEPTH_M = 2.5


def tube_mesh(points_enu: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """A square-section tube along a polyline: (4·2·S, 3) vertices, (8·S, 3) triangles.

    Lines in WebGL are one pixel wide whatever linewidth says; a tube stays visible at any
    zoom. Zero-length segments are dropped.
    """
    p = np.asarray(points_enu, dtype=np.float64).reshape(-1, 3)
    a, b = p[:-1], p[1:]
    d = b - a
    keep = np.linalg.norm(d, axis=1) > 1e-9
    a, b, d = a[keep], b[keep], d[keep]
    if len(a) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    helper = np.where(np.abs(d[:, 2:3]) > 0.9, [[1.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]])
    u = np.cross(d, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(d, u)
    offs = np.stack([u + v, u - v, -u - v, -u + v], axis=1) * (radius_m / np.sqrt(2))  # (S,4,3)
    verts = np.concatenate([a[:, None] + offs, b[:, None] + offs], axis=1)           # (S,8,3)
    quad = []
    for k in range(4):
        k2 = (k + 1) % 4
        quad += [(k, k2, 4 + k2), (k, 4 + k2, 4 + k)]
    base = (np.arange(len(a)) * 8)[:, None, None]
    faces = (base + np.array(quad)[None]).reshape(-1, 3)
    return verts.reshape(-1, 3), faces


def frustum_segments(positions_enu: np.ndarray, yaw_deg: np.ndarray, pitch_deg: np.ndarray,
                     camera: CameraIntrinsics | None, depth_m: float = FRUSTUM_DEPTH_M
                     ) -> np.ndarray:
    """(n·16, 3) line-segment endpoints: apex-to-corner edges and the image rectangle.

    The top edge of each image rectangle is drawn twice as a small tick above it so the
    operator sees which way is up.
    """
    pos = np.asarray(positions_enu, dtype=np.float64).reshape(-1, 3)
    if len(pos) == 0:
        return np.zeros((0, 3))
    hx, hy = camera.half_fov_rad if camera else (np.radians(35.0), np.radians(25.0))
    R = rotation_world_from_camera(np.asarray(yaw_deg, float), np.asarray(pitch_deg, float))
    corners_cam = np.array([[-np.tan(hx), -np.tan(hy), 1.0], [np.tan(hx), -np.tan(hy), 1.0],
                            [np.tan(hx), np.tan(hy), 1.0], [-np.tan(hx), np.tan(hy), 1.0]])
    corners = pos[:, None] + depth_m * np.einsum("nij,kj->nki", R, corners_cam)   # (n,4,3)
    tip = pos + depth_m * (R @ np.array([0.0, -1.6 * np.tan(hy), 1.0]))           # up tick
    segs = []
    for k in range(4):
        segs += [pos, corners[:, k]]
        segs += [corners[:, k], corners[:, (k + 1) % 4]]
    segs += [corners[:, 0], tip, tip, corners[:, 1]]
    return np.stack(segs, axis=1).reshape(-1, 3)


def prism_mesh(polygon_xy: np.ndarray, z0_m: float, z1_m: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """A vertical prism over a simple polygon: vertices (2n, 3) and triangles (caps + walls)."""
    import shapely

    poly = np.asarray(polygon_xy, dtype=np.float64).reshape(-1, 2)
    if len(poly) > 1 and np.allclose(poly[0], poly[-1]):
        poly = poly[:-1]
    n = len(poly)
    if n < 3:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    try:
        tris = shapely.constrained_delaunay_triangles(shapely.make_valid(shapely.Polygon(poly)))
    except shapely.errors.GEOSException as e:      # a self-intersecting ring: walls only
        log.warning("zone polygon not triangulated (%s); drawing its walls only", e)
        tris = shapely.GeometryCollection()
    index = {tuple(np.round(p, 9)): i for i, p in enumerate(poly)}
    cap = []
    for t in shapely.get_parts(tris):
        c = np.asarray(t.exterior.coords)[:3]
        cap.append([index.get(tuple(np.round(q, 9)), -1) for q in c])
    cap = np.array([c for c in cap if min(c) >= 0], dtype=np.int64).reshape(-1, 3)
    verts = np.concatenate([np.c_[poly, np.full(n, z0_m)], np.c_[poly, np.full(n, z1_m)]])
    i = np.arange(n)
    j = (i + 1) % n
    walls = np.concatenate([np.stack([i, j, j + n], 1), np.stack([i, j + n, i + n], 1)])
    return verts, np.concatenate([cap, cap + n, walls])
