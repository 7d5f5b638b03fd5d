"""Visibility matrix U, look-at orientation and frustum restriction (paper §3.3, Eq. 2–3).

1. Candidate pairs (viewpoint i, surface point j) within 2·d_max (no reward beyond) and in
   front of the surface (incidence below 90°).
2. Occlusion against the whole scene, not only the target: one batched open3d occlusion query
   per pair against the proxy's skyline mesh (:meth:`HeightField.skyline_mesh`). A pair is
   visible when no surface lies nearer than ``VISIBILITY_TOLERANCE_M`` before the point.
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
from ..tolerances import VISIBILITY_TOLERANCE_M
from .heuristics import angle_reward, distance_reward, observation_segments, tangent_frames

log = logging.getLogger(__name__)

GIMBAL_PITCH_RANGE_DEG = (-90.0, 20.0)


@dataclass(frozen=True, eq=False)
class Views:
    """Sparse per-pair data of visible (viewpoint, surface point) pairs, sorted by viewpoint.

    vp, sp: (P,) int32 indices; dist_m, alpha_deg: (P,) float32; seg: (P,) int8 (0–5);
    reward: (P,) float64 = I_d · I_a (Eq. 4 summand); yaw_deg, pitch_deg: (I,) orientation;
    n_views, n_points: I and J; ``prior`` (J, segments) or None: the best ``reward /
    views_per_point`` per (point, observation segment) that photos already taken give (a
    follow-up flight's earlier photos): every objective over these views starts from it
    (:class:`planning.tour.rewards.Coverage`)."""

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
    prior: np.ndarray | None = None

    def matrix(self, values: np.ndarray | None = None) -> csr_matrix:
        """(I, J) sparse matrix of ``values`` (default 1 = visibility U)."""
        v = np.ones(len(self.vp)) if values is None else values
        return csr_matrix((v, (self.vp, self.sp)), shape=(self.n_views, self.n_points))

    def subset(self, keep: np.ndarray) -> "Views":
        """The pairs where ``keep`` ((P,) bool or indices); orientations and sizes as they are."""
        return Views(self.vp[keep], self.sp[keep], self.dist_m[keep], self.alpha_deg[keep],
                     self.seg[keep], self.reward[keep], self.yaw_deg, self.pitch_deg,
                     self.n_views, self.n_points, self.prior)


def make_occluder(vertices: np.ndarray, triangles: np.ndarray):
    """The occluder of the visibility test: an open3d RaycastingScene of the mesh
    (``vertices`` (n, 3) ENU m, ``triangles`` (m, 3) indices)."""
    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)),
                     o3d.core.Tensor(np.asarray(triangles, np.uint32)))
    return rs


# Work in blocks of about this many pairs: small enough for the temporaries to stay in cache.
_BLOCK_PAIRS = 200_000
# Rays per open3d call: few calls (each one waits for all its threads; on a busy machine many
# small calls wait often), each well below the memory of the old single batch.
_RAYS_PER_CAST = 1_000_000
# Slack of the float32 prefilter in _candidate_blocks over the exact float64 test after it, on
# the range (m) and on the facing dot product (m; unit normals). Coordinates are taken relative
# to the target's centroid; even 1 km from it float32 rounds them by 6e-5 m, so squared
# distances near the range err by < 0.01 m² (the slack allows 2·range·0.05 ≈ 4 m²) and the dot
# product by < 1e-3 m: no pair that the exact test keeps is dropped.
_PREFILTER_RANGE_SLACK_M = 0.05
_PREFILTER_FACING_SLACK_M = 0.01


def _candidate_blocks(cams: np.ndarray, points: np.ndarray, normals: np.ndarray,
                      max_range_m: float):
    """Pairs within range and front-facing, one block of viewpoints at a time, in (vp, sp)
    order: yields (vp, sp, dist, unit point→camera).

    Per block, the points in the block's bounding box grown by the range, then a float32
    test with slack on those pairs, leave the candidates; the exact test (float64 difference,
    norm, dot product) runs on the candidates only. The pairs and every value are those of the
    exact test on all I·J pairs, at a fraction of the memory traffic."""
    shift = points.mean(axis=0)
    p32 = (points - shift).astype(np.float32)
    n32 = normals.astype(np.float32)
    c32 = (cams - shift).astype(np.float32)
    r2 = np.float32((max_range_m + _PREFILTER_RANGE_SLACK_M) ** 2)
    grow = max_range_m + _PREFILTER_RANGE_SLACK_M
    block = max(1, _BLOCK_PAIRS // len(points))
    for a in range(0, len(cams), block):
        c = c32[a:a + block]
        near = np.flatnonzero(np.all((p32 >= c.min(axis=0) - grow)
                                     & (p32 <= c.max(axis=0) + grow), axis=1))
        p, n = p32[near].T, n32[near].T
        dx, dy, dz = c[:, 0:1] - p[0], c[:, 1:2] - p[1], c[:, 2:3] - p[2]  # point -> camera
        facing = dx * n[0]
        facing += dy * n[1]
        facing += dz * n[2]
        dx *= dx
        dy *= dy
        dz *= dz
        dx += dy
        dx += dz
        ok = (dx < r2) & (facing > -_PREFILTER_FACING_SLACK_M)
        ci = np.repeat(np.arange(a, a + len(c)), ok.sum(axis=1))
        pi = near[np.flatnonzero(ok) - (ci - a) * len(near)]
        diff = cams[ci] - points[pi]                                      # point -> camera
        d = np.linalg.norm(diff, axis=1)
        facing = np.einsum("pk,pk->p", diff, normals[pi]) > 1e-9 * d
        keep = np.flatnonzero((d < max_range_m) & (d > 1e-6) & facing)
        d = d[keep]
        yield ci[keep], pi[keep], d, diff[keep] / d[:, None]


def _visible_pairs(cams: np.ndarray, points: np.ndarray, normals: np.ndarray, occluder,
                   max_range_m: float):
    """Pairs within range, front-facing and unoccluded: (vp, sp, dist, unit point→camera),
    sorted by (vp, sp)."""
    parts, pending = [], []

    def cast(blocks):
        ci, pi, d, to_cam = (np.concatenate(x) for x in zip(*blocks))
        # Visible: no surface within the reach d − tolerance from the camera. The ray's
        # direction is scaled to that reach, so an occlusion query over t ∈ [0, 1] answers it:
        # Embree stops at the first hit and never looks beyond the point (a closest-hit cast
        # of the unit ray, compared with the reach after, traced 1.7× longer on a city block).
        reach = d - VISIBILITY_TOLERANCE_M
        far = np.flatnonzero(reach > 0.0)          # nearer than the tolerance: visible
        rays = np.empty((len(far), 6), np.float32)
        rays[:, :3] = cams[ci[far]]
        np.multiply(to_cam[far], -reach[far, None], out=rays[:, 3:], casting="same_kind")
        hidden = np.zeros(len(ci), bool)
        hidden[far] = occluder.test_occlusions(o3d.core.Tensor(rays), tnear=0.0,
                                               tfar=1.0).numpy()
        vis = np.flatnonzero(~hidden)
        parts.append((ci[vis], pi[vis], d[vis], to_cam[vis]))

    if len(cams) and len(points):
        n_pending = 0
        for block in _candidate_blocks(cams, points, normals, max_range_m):
            pending.append(block)
            n_pending += len(block[0])
            if n_pending >= _RAYS_PER_CAST:
                cast(pending)
                pending, n_pending = [], 0
        if pending:
            cast(pending)
    if not parts:
        e = np.zeros(0, np.int32)
        return e, e, np.zeros(0), np.zeros((0, 3))
    return (np.concatenate([p[0] for p in parts]).astype(np.int32),
            np.concatenate([p[1] for p in parts]).astype(np.int32),
            np.concatenate([p[2] for p in parts]),
            np.concatenate([p[3] for p in parts]))


def look_at(n_views: int, vp: np.ndarray, dist: np.ndarray, to_cam: np.ndarray,
            k: float) -> np.ndarray:
    """Eq. 2–3: (I, 3) unit look-at vectors; NaN rows for viewpoints that see nothing.

    vp, dist, to_cam: visible pairs grouped by viewpoint (as :func:`_visible_pairs` returns
    them); the look-at direction of a pair is −to_cam."""
    dmin = np.full(n_views, np.inf)
    dmax = np.full(n_views, -np.inf)
    if len(vp):
        starts = np.flatnonzero(np.r_[True, vp[1:] != vp[:-1]])
        dmin[vp[starts]] = np.minimum.reduceat(dist, starts)
        dmax[vp[starts]] = np.maximum.reduceat(dist, starts)
    span = dmax[vp] - dmin[vp]
    rel = np.where(span > 1e-9, (dist - dmin[vp]) / np.where(span > 1e-9, span, 1.0), 0.0)
    tau = 1.0 - rel ** (1.0 / k)
    tau = np.maximum(tau, 1e-6)  # the farthest point still counts a little (avoids 0/0)
    acc = np.zeros((n_views, 3))
    for c in range(3):
        acc[:, c] = -np.bincount(vp, weights=tau * to_cam[:, c], minlength=n_views)
    norm = np.linalg.norm(acc, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(norm > 1e-9, acc / norm, np.nan)


def compute_views(cams: np.ndarray, points: np.ndarray, normals: np.ndarray, occluder,
                  camera: CameraIntrinsics, d_max_m: float, alpha_min_deg: float,
                  alpha_max_deg: float, look_at_k: float) -> Views:
    """U, look-at and heuristics of every (viewpoint, surface point) pair (module docstring).

    Viewpoints are processed in chunks of about ``_CHUNK_PAIRS`` candidate pairs, each chunk
    through all four steps, so that only the pairs in some frustum are ever held for the
    whole site: the candidates and visible pairs before the frustum (5–7 times as many on a
    city block) live one chunk at a time. Every step is per pair or per viewpoint, so the
    result is the same as processing all viewpoints at once, to the bit."""
    cams = np.asarray(cams, float)
    points = np.asarray(points, float)
    normals = np.asarray(normals, float)
    frames = tangent_frames(normals)
    parts = []
    for a, b in _viewpoint_chunks(cams, points, 2.0 * d_max_m):
        c = cams[a:b]
        vp, sp, dist, to_cam = _visible_pairs(c, points, normals, occluder, 2.0 * d_max_m)
        n_look = look_at(len(c), vp, dist, to_cam, look_at_k)
        yaw, pitch = yaw_pitch_from_forward(np.where(np.isnan(n_look), [0.0, 1.0, 0.0], n_look))
        yaw = np.where(np.isnan(n_look[:, 0]), 0.0, yaw)
        pitch = np.clip(np.where(np.isnan(n_look[:, 0]), -90.0, pitch), *GIMBAL_PITCH_RANGE_DEG)
        v = orient_and_score(c, points, normals, vp, sp, dist, to_cam, yaw, pitch, camera,
                             d_max_m, alpha_min_deg, alpha_max_deg, frames)
        parts.append((a, v))
        del vp, sp, dist, to_cam
    views = _concat_views(parts, len(cams), len(points))
    log.info("visibility: %d viewpoints x %d points, %d visible pairs in frustum",
             len(cams), len(points), len(views.vp))
    return views


# Viewpoints per chunk of compute_views: about this many candidate pairs (in range, facing).
_CHUNK_PAIRS = 4_000_000


def _viewpoint_chunks(cams: np.ndarray, points: np.ndarray, max_range_m: float):
    """(start, stop) ranges of viewpoints with at most about ``_CHUNK_PAIRS`` pairs within
    range each. Per camera the points whose x lies within the range (an upper bound of those
    in the sphere, and an estimate that only sizes the chunks) are counted."""
    n = len(cams)
    if n == 0 or len(points) == 0:
        yield 0, n
        return
    est = np.full(n, len(points), float)
    if len(points) * n > _CHUNK_PAIRS:
        order = np.argsort(points[:, 0], kind="stable")
        px = points[order, 0]
        lo = np.searchsorted(px, cams[:, 0] - max_range_m)
        hi = np.searchsorted(px, cams[:, 0] + max_range_m)
        est = (hi - lo).astype(float)
    a, acc = 0, 0.0
    for i in range(n):
        acc += est[i]
        if acc >= _CHUNK_PAIRS:
            yield a, i + 1
            a, acc = i + 1, 0.0
    if a < n:
        yield a, n


def _concat_views(parts, n_views: int, n_points: int) -> Views:
    """One Views from per-chunk Views whose viewpoints start at the given offsets."""
    if not parts:
        e = np.zeros(0, np.int32)
        return Views(e, e, np.zeros(0, np.float32), np.zeros(0, np.float32),
                     np.zeros(0, np.int8), np.zeros(0), np.zeros(n_views), np.zeros(n_views),
                     n_views, n_points)
    cat = lambda f: np.concatenate([f(v) for _, v in parts])
    return Views(np.concatenate([v.vp + np.int32(a) for a, v in parts]).astype(np.int32),
                 cat(lambda v: v.sp), cat(lambda v: v.dist_m), cat(lambda v: v.alpha_deg),
                 cat(lambda v: v.seg), cat(lambda v: v.reward), cat(lambda v: v.yaw_deg),
                 cat(lambda v: v.pitch_deg), n_views, n_points)


def orient_and_score(cams, points, normals, vp, sp, dist, to_cam, yaw_deg, pitch_deg,
                     camera: CameraIntrinsics, d_max_m, alpha_min_deg, alpha_max_deg,
                     frames: tuple[np.ndarray, np.ndarray] | None = None) -> Views:
    """Restrict visible pairs to each camera's frustum and score them (Eq. 4–6, segments).

    ``frames``: :func:`tangent_frames` of ``normals`` if already computed."""
    R = rotation_world_from_camera(yaw_deg, pitch_deg)              # (I, 3, 3)
    inside = np.empty(len(vp), bool)
    for a in range(0, len(vp), _BLOCK_PAIRS):
        v_, s_ = vp[a:a + _BLOCK_PAIRS], sp[a:a + _BLOCK_PAIRS]
        local = np.einsum("pk,pkc->pc", points[s_] - cams[v_], R[v_])  # camera coordinates
        z = local[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = camera.focal_px * local[:, 0] / z + camera.image_width_px / 2.0
            v = camera.focal_px * local[:, 1] / z + camera.image_height_px / 2.0
        inside[a:a + _BLOCK_PAIRS] = ((z > 0) & (u >= 0) & (u <= camera.image_width_px)
                                      & (v >= 0) & (v <= camera.image_height_px))
    inside = np.flatnonzero(inside)
    vp, sp, dist, to_cam = vp[inside], sp[inside], dist[inside], to_cam[inside]
    cosang = np.clip(np.einsum("ij,ij->i", to_cam, normals[sp]), -1.0, 1.0)
    alpha = np.degrees(np.arccos(cosang))
    t1, t2 = frames if frames is not None else tangent_frames(normals)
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
