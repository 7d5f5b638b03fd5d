"""Dense multi-view stereo on the CPU: plane-sweep depth maps, geometric consistency, fusion.

Paper §4.1.3 scores Pix4D's *dense* cloud. COLMAP's PatchMatch stereo needs CUDA, which a
ground-control laptop and CI lack, so this module is a small, classical MVS in torch (CPU):

1. **Neighbours** (:func:`select_neighbours`): for each registered photo, the ``k`` photos that
   share the most sparse SfM points seen under a triangulation angle of 3-45° (COLMAP's stereo
   view selection criterion in spirit: covisibility weighted by a usable baseline; below 3° the
   depth is ill-conditioned, above 45° the photometric windows no longer look alike).
2. **Depth range** per photo from the depths of its own sparse points (2nd-98th percentile,
   widened by 20 %), as COLMAP's stereo does.
3. **Plane sweep** (:func:`plane_sweep_depth`): fronto-parallel planes uniformly spaced in
   inverse depth; every neighbour is warped onto each plane (bilinear, ``grid_sample``) and
   compared with the reference by **ZNCC over a square window** (zero-mean normalised
   cross-correlation: invariant to the gain and offset between photos, as real exposure
   differs). The per-plane score is the mean of the best ``best_of`` neighbours (occlusion
   robust: a wall hidden in one neighbour does not veto it), the depth is the best plane refined
   by a parabola through its neighbours. A pixel is kept when its score reaches ``min_ncc``
   and its window has texture (grey std ≥ ``min_texture``): sky and blank surfaces stay empty.
4. **Geometric consistency** (:func:`consistent_points`): a pixel's 3D point is kept when at
   least ``min_consistent`` neighbours' depth maps agree with it (relative depth difference
   ≤ ``max_rel_depth``, forward-backward reprojection ≤ ``max_reproj_px``), the filter of
   COLMAP's fusion / Gipuma.
5. **Fusion**: the consistent points of all photos, merged on a voxel grid of ``voxel_m``
   (half the GSD by default), so overlapping photos do not inflate the point count.

Design choices: fronto-parallel planes (no per-pixel normals as in PatchMatch) keep it one
batched tensor program; their bias on strongly slanted surfaces (ground and roofs seen at
grazing angles) shows up as fewer valid pixels there, which the tests measure per surface type.
Photos are processed at ``scale`` (default 0.5: 375 × 250 px for the paper's camera, GSD
doubled to ~3-4 cm at the planned distances; depth resolution from the plane count still far
below the 5 cm threshold) to keep a House evaluation within CPU minutes.

Everything is a pure function of arrays (images, intrinsics, poses); poses are OpenCV
``cam_from_world`` (x_cam = R x_world + t, x right, y down, z forward), as COLMAP stores them.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DenseOptions:
    """Settings of the dense stereo (module docstring, steps 1-5); the defaults are the
    benchmark's."""

    scale: float = 0.5                 # photo scale for stereo (0.5 = half width and height)
    neighbours: int = 3                # source photos per reference
    best_of: int = 2                   # neighbours averaged per plane (the best ones)
    planes: int = 64                   # coarse depth planes (half resolution), uniform in 1/z
    fine_hypotheses: int = 7           # per-pixel hypotheses of the fine sweep ...
    fine_span: float = 1.5             # ... within ± this many coarse plane steps
    window: int = 7                    # ZNCC window side, pixels (odd)
    min_ncc: float = 0.6
    min_texture: float = 0.01          # grey std within the window (grey in [0, 1])
    min_angle_deg: float = 3.0         # triangulation angle window of a neighbour's shared points
    max_angle_deg: float = 45.0
    min_shared_points: int = 20        # fewer shared sparse points: not a neighbour
    max_rel_depth: float = 0.01        # consistency: |z - z_nb| / z
    max_reproj_px: float = 1.0
    min_consistent: int = 2
    voxel_m: float | None = 0.01       # fusion grid; None = no merging
    plane_batch: int = 16              # planes warped at once (memory: batch × pixels × 4 B)
    threads: int = 2


@dataclass(frozen=True, eq=False)
class PosedImage:
    """One photo for stereo: ``grey`` (h, w) float32 in [0, 1]; ``K`` (3, 3) of that
    resolution; ``R`` (3, 3) and ``t`` (3,) cam_from_world."""

    name: str
    grey: np.ndarray
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray

    @property
    def centre(self) -> np.ndarray:
        """(3,) camera centre in the world frame, -Rᵀ t."""
        return -self.R.T @ self.t


def to_grey(rgb: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """(h, w, 3) uint8 → (h·scale, w·scale) float32 grey in [0, 1] (area-averaged downscale)."""
    g = (np.asarray(rgb, np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)) / 255.0
    if scale == 1.0:
        return g
    f = int(round(1.0 / scale))
    if abs(1.0 / f - scale) > 1e-9:
        raise ValueError(f"scale must be 1/integer, got {scale}")
    h, w = (g.shape[0] // f) * f, (g.shape[1] // f) * f
    return g[:h, :w].reshape(h // f, f, w // f, f).mean(axis=(1, 3))


def scale_K(K: np.ndarray, scale: float) -> np.ndarray:
    """Intrinsics of the image resized by ``scale`` (pixel-edge convention: centre w/2)."""
    S = np.diag([scale, scale, 1.0])
    return S @ np.asarray(K, np.float64)


# ------------------------------------------------------------------------------- neighbours
def select_neighbours(centres_enu: np.ndarray, points_enu: np.ndarray, track_indptr: np.ndarray,
                      track_images: np.ndarray, k: int, min_angle_deg: float = 3.0,
                      max_angle_deg: float = 45.0, min_shared: int = 20) -> list[np.ndarray]:
    """For each image, up to ``k`` neighbour indices, best first (module docstring, step 1).

    ``centres_enu`` (n, 3); ``points_enu`` (p, 3) sparse points with tracks in CSR form
    (``track_indptr`` (p+1,), ``track_images`` image indices).
    """
    n = len(centres_enu)
    score = np.zeros((n, n))
    lo, hi = np.cos(np.radians(max_angle_deg)), np.cos(np.radians(min_angle_deg))
    for p in range(len(points_enu)):
        ims = np.unique(track_images[track_indptr[p]:track_indptr[p + 1]])
        if len(ims) < 2:
            continue
        d = centres_enu[ims] - points_enu[p]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        cos = d @ d.T
        ok = (cos >= lo) & (cos <= hi)
        score[np.ix_(ims, ims)] += ok
    out = []
    for i in range(n):
        s = score[i].copy()
        s[i] = 0
        order = np.argsort(-s, kind="stable")
        out.append(order[:k][s[order[:k]] >= min_shared])
    return out


def depth_range(points_enu: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray,
                shape: tuple[int, int]) -> tuple[float, float] | None:
    """(near, far) metres from the sparse points in front of and inside the image."""
    cam = np.asarray(points_enu, float) @ R.T + t
    z = cam[:, 2]
    front = z > 0.1
    if front.sum() < 5:
        return None
    uv = cam[front] @ K.T
    uv = uv[:, :2] / uv[:, 2:]
    h, w = shape
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    zz = z[front][inside]
    if len(zz) < 5:
        return None
    near, far = np.percentile(zz, [2, 98])
    return float(0.8 * near), float(1.2 * far)


# ------------------------------------------------------------------------------- plane sweep
def _box(x: torch.Tensor, win: int) -> torch.Tensor:
    """Mean over a win × win window, separable (2·win operations per pixel, not win²)."""
    x = F.avg_pool2d(x, (1, win), stride=1, padding=(0, win // 2), count_include_pad=False)
    return F.avg_pool2d(x, (win, 1), stride=1, padding=(win // 2, 0), count_include_pad=False)


def _pixel_rays(K: np.ndarray, h: int, w: int) -> torch.Tensor:
    """(3, h·w) K⁻¹ [u v 1] at pixel centres."""
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    pix = np.stack([u.ravel(), v.ravel(), np.ones(h * w)])
    return torch.from_numpy(np.linalg.inv(K) @ pix).float()


def _half(img: PosedImage) -> PosedImage:
    g = img.grey
    h, w = (g.shape[0] // 2) * 2, (g.shape[1] // 2) * 2
    g2 = g[:h, :w].reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3))
    return PosedImage(img.name, g2, scale_K(img.K, 0.5), img.R, img.t)


def _sweep_scores(ref: PosedImage, sources: list[PosedImage], inv_depth: torch.Tensor,
                  options: DenseOptions) -> tuple[torch.Tensor, torch.Tensor]:
    """Aggregated ZNCC (D, h, w) of the inverse-depth hypotheses ``inv_depth`` ((D,) planes or
    (D, h, w) per pixel), and the reference's window variance (h, w)."""
    h, w = ref.grey.shape
    win = options.window
    r = torch.from_numpy(np.ascontiguousarray(ref.grey, np.float32))[None, None]
    mu_r = _box(r, win)
    var_r = (_box(r * r, win) - mu_r ** 2).clamp_min(0)
    n_hyp = inv_depth.shape[0]
    per_pixel = inv_depth.dim() == 3
    rays = _pixel_rays(ref.K, h, w)                                   # (3, hw)
    scores = torch.full((len(sources), n_hyp, h, w), -1.0)
    for s_i, src in enumerate(sources):
        R_rel = torch.from_numpy(src.R @ ref.R.T).float()
        t_rel = torch.from_numpy(src.t - src.R @ ref.R.T @ ref.t).float()
        Ks = torch.from_numpy(src.K).float()
        KR = Ks @ R_rel @ rays                                        # (3, hw)
        Kt = Ks @ t_rel                                               # (3,)
        hs, ws = src.grey.shape
        s_img = torch.from_numpy(np.ascontiguousarray(src.grey, np.float32))[None, None]
        for a in range(0, n_hyp, options.plane_batch):
            inv = inv_depth[a:a + options.plane_batch]
            b = inv.shape[0]
            depth = (1.0 / inv).reshape(b, 1, h * w) if per_pixel else (1.0 / inv)[:, None, None]
            x = depth * KR[None] + Kt[None, :, None]                  # (b, 3, hw)
            z = x[:, 2]
            u, v = x[:, 0] / z, x[:, 1] / z
            inside = (z > 1e-3) & (u >= 0) & (u <= ws) & (v >= 0) & (v <= hs)
            grid = torch.stack([2 * u / ws - 1, 2 * v / hs - 1], dim=-1).reshape(b, h, w, 2)
            warped = F.grid_sample(s_img.expand(b, 1, hs, ws), grid, mode="bilinear",
                                   padding_mode="zeros", align_corners=False)  # (b, 1, h, w)
            mu_s = _box(warped, win)
            var_s = (_box(warped * warped, win) - mu_s ** 2).clamp_min(0)
            cov = _box(warped * r, win) - mu_s * mu_r
            ncc = cov / torch.sqrt(var_r * var_s + 1e-10)
            valid = inside.reshape(b, 1, h, w) & (var_s > options.min_texture ** 2)
            scores[s_i, a:a + b] = torch.where(valid, ncc, torch.tensor(-1.0))[:, 0]
    k = min(options.best_of, len(sources))
    return scores.topk(k, dim=0).values.mean(dim=0), var_r[0, 0]


def _refine(agg: torch.Tensor, inv: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor,
                                                             torch.Tensor]:
    """Best hypothesis with a parabola through its neighbours: (inverse depth, score, index)."""
    D = agg.shape[0]
    best, idx = agg.max(dim=0)
    i0 = idx.clamp(1, D - 2)
    pick = lambda t, i: t.gather(0, i[None])[0] if t.dim() == 3 else t[i]
    s_m, s_0, s_p = agg.gather(0, (i0 - 1)[None])[0], agg.gather(0, i0[None])[0], \
        agg.gather(0, (i0 + 1)[None])[0]
    denom = s_m - 2 * s_0 + s_p
    off = torch.where(denom < -1e-6, 0.5 * (s_m - s_p) / denom, torch.zeros_like(denom))
    off = off.clamp(-0.5, 0.5)
    inv0, inv1 = pick(inv, i0), pick(inv, i0 + 1)
    return inv0 + off * (inv1 - inv0), best, idx


def plane_sweep_depth(ref: PosedImage, sources: list[PosedImage], near_m: float, far_m: float,
                      options: DenseOptions = DenseOptions()) -> tuple[np.ndarray, np.ndarray]:
    """Depth (h, w) float32 metres along the optical axis (NaN = no estimate) and its ZNCC
    score (h, w) for ``ref`` from ``sources`` (module docstring, step 3).

    Coarse to fine: ``planes`` fronto-parallel planes at half the resolution, then
    ``fine_hypotheses`` per pixel within ±``fine_span`` coarse plane steps of the coarse
    winner at full resolution (4× fewer warps than a full sweep at the same depth resolution).
    """
    h, w = ref.grey.shape
    inv = torch.linspace(1.0 / near_m, 1.0 / far_m, options.planes)
    agg, _ = _sweep_scores(_half(ref), [_half(s) for s in sources], inv, options)
    inv_c, _, _ = _refine(agg, inv)
    inv_c = F.interpolate(inv_c[None, None], size=(h, w), mode="nearest")[0, 0]
    step = float(inv[0] - inv[1])
    n = options.fine_hypotheses
    offs = torch.linspace(-options.fine_span * step, options.fine_span * step, n)
    hyp = (inv_c[None] + offs[:, None, None]).clamp_min(1.0 / (4 * far_m))
    agg, var_r = _sweep_scores(ref, sources, hyp, options)
    inv_f, best, idx = _refine(agg, hyp)
    depth = 1.0 / inv_f
    ok = ((best >= options.min_ncc) & (var_r >= options.min_texture ** 2)
          & (idx > 0) & (idx < n - 1) & (depth > 0.5 * near_m) & (depth < 2 * far_m))
    depth = torch.where(ok, depth, torch.tensor(float("nan")))
    return depth.numpy().astype(np.float32), best.numpy().astype(np.float32)


# ------------------------------------------------------------------------------- consistency
def backproject(depth: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """World points (m, 3) of the finite pixels of ``depth`` and their flat pixel indices."""
    h, w = depth.shape
    flat = np.flatnonzero(np.isfinite(depth.ravel()))
    v, u = np.divmod(flat, w)
    z = depth.ravel()[flat].astype(np.float64)
    pix = np.stack([(u + 0.5) * z, (v + 0.5) * z, z])
    cam = np.linalg.inv(K) @ pix
    return (R.T @ (cam - t[:, None])).T, flat


def _project(X: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray):
    cam = X @ R.T + t
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (cam @ K.T)[:, :2] / z[:, None]
    return uv, z


def consistent_points(i: int, images: list[PosedImage], depths: list[np.ndarray],
                      neighbours: np.ndarray, options: DenseOptions = DenseOptions()
                      ) -> tuple[np.ndarray, np.ndarray]:
    """World points (m, 3) of image ``i``'s depth map confirmed by at least
    ``min_consistent`` neighbours, and their flat pixel indices (module docstring, step 4)."""
    ref = images[i]
    X, flat = backproject(depths[i], ref.K, ref.R, ref.t)
    if len(X) == 0:
        return X, flat
    h, w = depths[i].shape
    v0, u0 = np.divmod(flat, w)
    count = np.zeros(len(X), np.int32)
    for j in neighbours:
        nb, dj = images[j], depths[j]
        hj, wj = dj.shape
        uv, z = _project(X, nb.K, nb.R, nb.t)
        ui, vi = np.floor(uv[:, 0]).astype(np.int64), np.floor(uv[:, 1]).astype(np.int64)
        ok = (z > 0) & (ui >= 0) & (ui < wj) & (vi >= 0) & (vi < hj)
        zj = np.full(len(X), np.nan)
        zj[ok] = dj[vi[ok], ui[ok]]
        ok &= np.isfinite(zj)
        rel = np.abs(z - zj) / np.maximum(z, 1e-6)
        ok &= rel <= options.max_rel_depth
        # Forward-backward: the neighbour's point at that pixel projects back onto ours.
        idx = np.flatnonzero(ok)
        if len(idx):
            pix = np.stack([(ui[idx] + 0.5) * zj[idx], (vi[idx] + 0.5) * zj[idx], zj[idx]])
            Y = (nb.R.T @ (np.linalg.inv(nb.K) @ pix - nb.t[:, None])).T
            uvb, _ = _project(Y, ref.K, ref.R, ref.t)
            err = np.hypot(uvb[:, 0] - (u0[idx] + 0.5), uvb[:, 1] - (v0[idx] + 0.5))
            good = idx[err <= options.max_reproj_px]
            count[good] += 1
    keep = count >= options.min_consistent
    return X[keep], flat[keep]


# ------------------------------------------------------------------------------- whole run
@dataclass(frozen=True, eq=False)
class DenseResult:
    """Fused ``points_enu`` (m, 3); per image: raw ``depths`` (h, w) (NaN = none),
    ``consistent`` flat pixel indices kept after the consistency test; ``neighbours``;
    ``seconds`` wall time of the whole run."""

    points_enu: np.ndarray
    depths: list[np.ndarray]
    consistent: list[np.ndarray]
    neighbours: list[np.ndarray]
    seconds: float
    stats: dict = field(default_factory=dict)


def fuse(points: list[np.ndarray], voxel_m: float | None) -> np.ndarray:
    """(m, 3) the photos' points concatenated and merged on a ``voxel_m`` grid (step 5); as
    they are when ``voxel_m`` is None."""
    P = np.concatenate(points) if points else np.zeros((0, 3))
    if voxel_m is None or len(P) == 0:
        return P
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P))
    return np.asarray(pc.voxel_down_sample(voxel_m).points)


def dense_reconstruct(images: list[PosedImage], neighbours: list[np.ndarray],
                      ranges: list[tuple[float, float] | None],
                      options: DenseOptions = DenseOptions()) -> DenseResult:
    """Depth maps of every image from its ``neighbours``, consistency, fusion."""
    torch.set_num_threads(options.threads)
    t0 = time.perf_counter()
    depths = []
    for i, img in enumerate(images):
        nb = neighbours[i]
        if len(nb) == 0 or ranges[i] is None:
            depths.append(np.full(img.grey.shape, np.nan, np.float32))
            continue
        with torch.no_grad():
            d, _ = plane_sweep_depth(img, [images[j] for j in nb], *ranges[i], options)
        depths.append(d)
    t_depth = time.perf_counter() - t0
    pts, kept = [], []
    for i in range(len(images)):
        X, flat = consistent_points(i, images, depths, neighbours[i], options)
        pts.append(X)
        kept.append(flat)
    fused = fuse(pts, options.voxel_m)
    secs = time.perf_counter() - t0
    npx = sum(d.size for d in depths)
    stats = {"images": len(images), "seconds": round(secs, 1),
             "seconds_per_image": round(secs / max(len(images), 1), 2),
             "depth_seconds": round(t_depth, 1),
             "raw_valid_fraction": round(float(sum(np.isfinite(d).sum() for d in depths))
                                         / max(npx, 1), 4),
             "consistent_fraction": round(float(sum(len(k) for k in kept)) / max(npx, 1), 4),
             "pixels": int(npx), "raw_valid_pixels": int(sum(np.isfinite(d).sum() for d in depths)),
             "consistent_pixels": int(sum(len(k) for k in kept)),
             "points_before_fusion": int(sum(len(p) for p in pts)), "points": int(len(fused)),
             "scale": options.scale, "planes": options.planes, "neighbours": options.neighbours}
    log.info("dense: %d images, %.1f s (%.2f s/image), %d points", len(images), secs,
             secs / max(len(images), 1), len(fused))
    return DenseResult(fused, depths, kept, neighbours, secs, stats)
