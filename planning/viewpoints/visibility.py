"""Visibility matrix U, look-at orientation and frustum restriction (paper §3.3, Eq. 2–3).

1. Candidate pairs (viewpoint i, surface point j) within 2·d_max (no reward beyond) and in
   front of the surface (incidence below 90°).
2. Occlusion against the whole scene, not only the target: one batched open3d ray cast per
   pair against the proxy's skyline mesh (:meth:`HeightField.skyline_mesh`). A pair is
   visible when the first hit is no nearer than ``VISIBILITY_TOLERANCE_M`` before the point.
   (Paper: hidden point removal [52]; a batched ray cast does the same test exactly, and for
   all cameras at once.)
3. Look-at vector n_i (Eq. 2–3): distance-weighted mean direction to the visible points,
   τ_j = 1 − ((d_j − d_min)/(d_max − d_min))^(1/k). Yaw/pitch from n_i, roll 0; pitch is
   clipped to the gimbal range.
4. U restricted to the camera frustum given the intrinsics and that orientation.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.sparse import csr_matrix

from ..camera import CameraIntrinsics, rotation_world_from_camera, yaw_pitch_from_forward
from ..heuristics import angle_reward, distance_reward, observation_segments, tangent_frames
from ..tolerances import VISIBILITY_TOLERANCE_M

log = logging.getLogger(__name__)

GIMBAL_PITCH_RANGE_DEG = (-90.0, 20.0)


@dataclass(frozen=True, eq=False)
class Views:
    """Sparse per-pair data of visible (viewpoint, surface point) pairs, sorted by viewpoint.

    vp, sp: (P,) int32 indices; dist_m, alpha_deg: (P,) float32; seg: (P,) int8 (0–5);
    reward: (P,) float64 = I_d · I_a (Eq. 4 summand); yaw_deg, pitch_deg: (I,) orientation;
    n_views, n_points: I and J."""

    vp: np.ndarray
    sp: np.ndarray
    dist_m: np.ndarray
    alpha_deg: np.ndarray
    seg: np.ndarray
    reward: np.ndarray
    yaw_deg: np.ndarray
    pitch_deg: np.ndarray
    n_views: int
    n_points: int

    def matrix(self, values: np.ndarray | None = None) -> csr_matrix:
        """(I, J) sparse matrix of ``values`` (default 1 = visibility U)."""
        v = np.ones(len(self.vp)) if values is None else values
        return csr_matrix((v, (self.vp, self.sp)), shape=(self.n_views, self.n_points))

    def subset(self, keep: np.ndarray) -> "Views":
        return Views(self.vp[keep], self.sp[keep], self.dist_m[keep], self.alpha_deg[keep],
                     self.seg[keep], self.reward[keep], self.yaw_deg, self.pitch_deg,
                     self.n_views, self.n_points)


def make_occluder(vertices: np.ndarray, triangles: np.ndarray):
    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)),
                     o3d.core.Tensor(np.asarray(triangles, np.uint32)))
    return rs


def _visible_pairs(cams: np.ndarray, points: np.ndarray, normals: np.ndarray, occluder,
                   max_range_m: float):
    """Pairs within range, front-facing and unoccluded: (vp, sp, dist, unit point→camera)."""
    parts = []
    chunk = max(1, 2_000_000 // max(len(points), 1))
    for a in range(0, len(cams), chunk):
        c = cams[a:a + chunk]
        # Points near this chunk's bounding box only (cheap prefilter for large sites).
        near = np.flatnonzero(np.all((points >= c.min(axis=0) - max_range_m)
                                     & (points <= c.max(axis=0) + max_range_m), axis=1))
        diff = c[:, None, :] - points[None, near, :]                      # point -> camera
        d = np.linalg.norm(diff, axis=2)
        facing = np.einsum("cpk,pk->cp", diff, normals[near]) > 1e-9 * d
        ci, pi = np.nonzero((d < max_range_m) & (d > 1e-6) & facing)
        parts.append((ci + a, near[pi], d[ci, pi], diff[ci, pi] / d[ci, pi, None]))
    if not parts:
        e = np.zeros(0, np.int32)
        return e, e, np.zeros(0), np.zeros((0, 3))
    vp = np.concatenate([p[0] for p in parts]).astype(np.int32)
    sp = np.concatenate([p[1] for p in parts]).astype(np.int32)
    dist = np.concatenate([p[2] for p in parts])
    to_cam = np.concatenate([p[3] for p in parts])
    if len(vp) == 0:
        return vp, sp, dist, to_cam
    rays = np.hstack([cams[vp], -to_cam]).astype(np.float32)
    t_hit = np.empty(len(rays), np.float32)
    chunk = 4_000_000
    for a in range(0, len(rays), chunk):
        t_hit[a:a + chunk] = occluder.cast_rays(o3d.core.Tensor(rays[a:a + chunk]))["t_hit"].numpy()
    vis = t_hit >= dist - VISIBILITY_TOLERANCE_M
    return vp[vis], sp[vis], dist[vis], to_cam[vis]


def look_at(cams: np.ndarray, points: np.ndarray, vp: np.ndarray, sp: np.ndarray,
            dist: np.ndarray, k: float) -> np.ndarray:
    """Eq. 2–3: (I, 3) unit look-at vectors; NaN rows for viewpoints that see nothing."""
    n = len(cams)
    dmin = np.full(n, np.inf)
    dmax = np.full(n, -np.inf)
    np.minimum.at(dmin, vp, dist)
    np.maximum.at(dmax, vp, dist)
    span = dmax[vp] - dmin[vp]
    rel = np.where(span > 1e-9, (dist - dmin[vp]) / np.where(span > 1e-9, span, 1.0), 0.0)
    tau = 1.0 - rel ** (1.0 / k)
    tau = np.maximum(tau, 1e-6)  # the farthest point still counts a little (avoids 0/0)
    u = (points[sp] - cams[vp]) / dist[:, None]
    acc = np.zeros((n, 3))
    for c in range(3):
        acc[:, c] = np.bincount(vp, weights=tau * u[:, c], minlength=n)
    norm = np.linalg.norm(acc, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(norm > 1e-9, acc / norm, np.nan)


def compute_views(cams: np.ndarray, points: np.ndarray, normals: np.ndarray, occluder,
                  camera: CameraIntrinsics, d_max_m: float, alpha_min_deg: float,
                  alpha_max_deg: float, look_at_k: float) -> Views:
    cams = np.asarray(cams, float)
    points = np.asarray(points, float)
    normals = np.asarray(normals, float)
    vp, sp, dist, to_cam = _visible_pairs(cams, points, normals, occluder, 2.0 * d_max_m)
    n_look = look_at(cams, points, vp, sp, dist, look_at_k)
    yaw, pitch = yaw_pitch_from_forward(np.where(np.isnan(n_look), [0.0, 1.0, 0.0], n_look))
    yaw = np.where(np.isnan(n_look[:, 0]), 0.0, yaw)
    pitch = np.clip(np.where(np.isnan(n_look[:, 0]), -90.0, pitch), *GIMBAL_PITCH_RANGE_DEG)
    views = orient_and_score(cams, points, normals, vp, sp, dist, to_cam, yaw, pitch, camera,
                             d_max_m, alpha_min_deg, alpha_max_deg)
    log.info("visibility: %d viewpoints x %d points, %d visible pairs in frustum",
             len(cams), len(points), len(views.vp))
    return views


def orient_and_score(cams, points, normals, vp, sp, dist, to_cam, yaw_deg, pitch_deg,
                     camera: CameraIntrinsics, d_max_m, alpha_min_deg, alpha_max_deg) -> Views:
    """Restrict visible pairs to each camera's frustum and score them (Eq. 4–6, segments)."""
    R = rotation_world_from_camera(yaw_deg, pitch_deg)              # (I, 3, 3)
    local = np.einsum("pk,pkc->pc", points[sp] - cams[vp], R[vp])   # camera coordinates
    z = local[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = camera.focal_px * local[:, 0] / z + camera.image_width_px / 2.0
        v = camera.focal_px * local[:, 1] / z + camera.image_height_px / 2.0
    inside = ((z > 0) & (u >= 0) & (u <= camera.image_width_px) & (v >= 0)
              & (v <= camera.image_height_px))
    vp, sp, dist, to_cam = vp[inside], sp[inside], dist[inside], to_cam[inside]
    cosang = np.clip(np.einsum("ij,ij->i", to_cam, normals[sp]), -1.0, 1.0)
    alpha = np.degrees(np.arccos(cosang))
    t1, t2 = tangent_frames(normals)
    seg = observation_segments(to_cam, normals[sp], alpha, alpha_min_deg, alpha_max_deg,
                               t1[sp], t2[sp])
    reward = distance_reward(dist, d_max_m) * angle_reward(alpha, alpha_min_deg, alpha_max_deg)
    return Views(vp.astype(np.int32), sp.astype(np.int32), dist.astype(np.float32),
                 alpha.astype(np.float32), seg, reward, np.asarray(yaw_deg, float),
                 np.asarray(pitch_deg, float), len(cams), len(points))


def views_for_poses(cams: np.ndarray, yaw_deg: np.ndarray, pitch_deg: np.ndarray,
                    points: np.ndarray, normals: np.ndarray, occluder, camera: CameraIntrinsics,
                    d_max_m: float, alpha_min_deg: float, alpha_max_deg: float) -> Views:
    """Score given poses (baseline orbits, imported plans) with the same model."""
    cams = np.asarray(cams, float).reshape(-1, 3)
    vp, sp, dist, to_cam = _visible_pairs(cams, points, normals, occluder, 2.0 * d_max_m)
    return orient_and_score(cams, points, normals, vp, sp, dist, to_cam,
                            np.asarray(yaw_deg, float), np.asarray(pitch_deg, float), camera,
                            d_max_m, alpha_min_deg, alpha_max_deg)
