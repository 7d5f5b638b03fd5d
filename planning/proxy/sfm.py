"""Proxy model from exploration photos: structure from motion (pycolmap) + a 2.5D height field.

Paper §3.2: the coarse proxy comes from SfM/MVS on the exploration images, put into the flight's
frame with the UAV's GNSS positions. Here:

1. **SfM** (:func:`run_sfm`, COLMAP through the pipeline of :mod:`planning.photogrammetry.colmap`, which the
   plan evaluation shares; :class:`SfmOptions` says what the proxy changes): SIFT features
   (first octave 0, at most :attr:`SfmOptions.max_features` per image), matching of the
   image pairs whose GPS positions lie within one footprint of each other (``match_spatial``;
   the GPS positions are the pose priors, written in the mission ENU frame), incremental
   mapping with the known intrinsics held fixed and the GPS positions as priors in bundle
   adjustment.
2. **Registration into ENU** (:func:`planning.photogrammetry.colmap.register_to_enu`): a robust similarity
   (LO-RANSAC Sim3, ``pycolmap.estimate_sim3d_robust``) from the registered camera centres to
   the images' GPS positions; its residual (RMS, metres) is reported. With the priors in bundle adjustment
   the model is already close to ENU; the Sim3 makes the frame explicit and checked. Where the
   photos record their gimbal orientation (sidecar yaw / pitch), the model is also levelled
   with it, which GPS height noise over a narrow block cannot do.
3. **Densification** (:func:`densify_height_field`): COLMAP's dense stereo needs CUDA, which a
   ground-control laptop may lack, so the coarse dense proxy is a **2.5D height field** sampled
   on a regular grid (``cell_m``, default 0.5 m): each grid node takes the height of the nearest
   sparse point (within ``radius_m``), averaged with the neighbours that lie within
   ``band_m`` of that height. Taking the nearest point's height (not the maximum) keeps roof
   edges where the sparse points put them instead of dilating roofs; nodes with no sparse point
   within ``radius_m`` stay empty (gaps, as in any photogrammetric proxy).
   *Limits*: one height per column: façades, the space under eaves, balconies and tree crowns
   are not represented (a nadir flight hardly sees them anyway; target completion in §3.2 and
   the planner's column occupancy handle them); edges are resolved to about the sparse point
   spacing (~0.5-1 m at 60-70 m altitude); textureless surfaces (uniform roofs, water) give
   gaps; moving objects are not modelled.
4. **Visibility** (:func:`visibility`): each proxy point keeps the registered images that see it
   (inside the frame and not occluded by the height-field surface, open3d ray casting), so label
   voting (:mod:`planning.semantics.voting`) can back-project it into every one of them.

Only :func:`run_sfm` touches files (COLMAP's database in a work folder); everything else is pure.
``SparseModel`` and ``register_to_enu`` live in :mod:`planning.photogrammetry.colmap` and are re-exported here.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from ..camera import CameraIntrinsics, project_with_rotation
from ..errors import InputError
from ..photogrammetry import colmap
from ..photogrammetry.colmap import ColmapOptions, SparseModel, register_to_enu, to_sparse

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SfmOptions:
    """The proxy's COLMAP run (:mod:`planning.photogrammetry.colmap`, the pipeline shared with the plan
    evaluation); :meth:`colmap` says what it changes from COLMAP's defaults and why."""

    max_features: int = 4000
    # SIFT first octave 0 (no 2x upsampling): 4x faster extraction, plenty of features at
    # exploration GSD.
    first_octave: int = 0
    # SIFT contrast threshold (COLMAP default 0.02 / 3 octave levels = 0.0067). Lower keeps
    # features in shadows and on dim roofs, where exploration photos are darkest.
    peak_threshold: float = 0.004
    # Pairs to match per image (nearest by GPS position) and their largest distance as a
    # fraction of the image footprint's long side (pairs farther apart hardly overlap).
    max_neighbors: int = 10
    max_pair_distance_footprints: float = 0.75
    # Minimum triangulation angle of the initial pair (degrees). COLMAP's default 16° suits
    # handheld photos; a nadir block at 70 m with 80 % overlap has 5-15° between neighbours.
    init_min_tri_angle_deg: float = 4.0
    # GPS positions as priors in bundle adjustment, with this standard deviation (metres).
    gps_in_ba: bool = True
    gps_sigma_m: float = 0.5
    # A registered camera farther than this from its GPS fix (after the similarity) is an
    # outlier (a bad fix); well above consumer GNSS noise so that noise is averaged, not cut.
    gps_inlier_m: float = 5.0
    # Too few registered images = failure (InputError): fewer than this many ...
    min_registered: int = 3
    # ... or fewer than this fraction of the input images.
    min_registered_fraction: float = 0.5
    num_threads: int = 2
    seed: int = 0

    def colmap(self) -> ColmapOptions:
        """The shared pipeline's options for the proxy: one model (the proxy is one surface;
        a fragment is useless without the GPS registration of the main block), GPS priors in
        BA, the SIFT and initial-pair settings above."""
        return ColmapOptions(
            max_features=self.max_features, first_octave=self.first_octave,
            peak_threshold=self.peak_threshold, min_model_size=self.min_registered,
            multiple_models=False, init_min_tri_angle_deg=self.init_min_tri_angle_deg,
            prior_position_in_ba=self.gps_in_ba, prior_sigma_m=self.gps_sigma_m,
            num_threads=self.num_threads, seed=self.seed)


# ---------------------------------------------------------------------------------------------
# 1-2. SfM with pycolmap (planning.photogrammetry.colmap), registration


def run_sfm(image_dir: str | Path, names: list[str], gps_enu: np.ndarray,
            camera: CameraIntrinsics, work_dir: str | Path,
            options: SfmOptions = SfmOptions(),
            axes_enu: np.ndarray | None = None) -> SparseModel:
    """SfM on ``names`` (files in ``image_dir``) with GPS positions ``gps_enu`` (k, 3) ENU and,
    optionally, the recorded optical axes ``axes_enu`` (k, 3) (gimbal yaw / pitch; NaN rows =
    unknown) that level the model (:func:`register_to_enu`).

    COLMAP's database goes to ``work_dir`` (a scratch folder). Raises :class:`InputError`
    naming the folder when too few images register.
    """
    gps_enu = np.asarray(gps_enu, dtype=np.float64).reshape(-1, 3)
    by_name = dict(zip(names, gps_enu))
    opts = options.colmap()
    db_path = colmap.new_database(work_dir, opts)
    colmap.extract_features(db_path, image_dir, names, camera, opts)
    colmap.write_pose_priors(db_path, by_name, options.gps_sigma_m)
    footprint = float(np.median(gps_enu[:, 2])) * camera.sensor_width_mm / camera.focal_length_mm
    colmap.match_spatial(db_path, options.max_neighbors,
                         max(5.0, options.max_pair_distance_footprints * footprint), opts)
    recs = colmap.incremental_mapping(db_path, image_dir, Path(work_dir) / "sparse", opts)
    rec = recs[0] if recs else None
    n_reg = 0 if rec is None else rec.num_reg_images()
    need = max(options.min_registered, int(np.ceil(options.min_registered_fraction * len(names))))
    if n_reg < need:
        got = set() if rec is None else {im.name for im in rec.images.values() if im.has_pose}
        lost = sorted(set(names) - got)
        raise InputError(
            f"structure from motion registered only {n_reg} of {len(names)} images (need at "
            f"least {need}); not registered: {', '.join(lost[:6])}{' ...' if len(lost) > 6 else ''}"
            ". The photos need texture and >= 70 % overlap (use `gcs explore-plan`)",
            source=str(image_dir))
    axes = None if axes_enu is None else dict(zip(names, np.asarray(axes_enu, float)))
    return register_to_enu(to_sparse(rec, names), by_name, axes, options.gps_inlier_m)


# ---------------------------------------------------------------------------------------------
# 3. Densification: 2.5D height field


def clean_sparse(model: SparseModel, min_track: int = 3, max_error_px: float = 2.0,
                 nb_neighbors: int = 12, std_ratio: float = 2.5, cluster_radius_m: float = 1.0,
                 cluster_points: int = 2) -> np.ndarray:
    """(n,) bool: sparse points kept for densification (track length, reprojection error, and
    open3d's statistical outlier removal).

    The statistical filter judges a point by its distance to its ``nb_neighbors`` nearest
    points. A small tree seen by few features (a crown near the border of the block, 4-5 points
    6 m above the lawn) has mostly ground points among those neighbours and is cut as an
    "outlier" — the House's south-east tree vanished so (issue 16). A missing obstacle is a
    safety failure, a phantom one only costs a viewpoint, so a point the statistical filter
    drops is kept again when at least ``cluster_points`` other well-triangulated points lie
    within ``cluster_radius_m`` of it (open3d's radius filter): a consistent cluster, not a
    lone mismatch."""
    ok = (model.track_lengths() >= min_track) & (model.errors_px <= max_error_px)
    idx = np.flatnonzero(ok)
    if len(idx) > nb_neighbors:
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model.points_enu[idx]))
        _, inl = pc.remove_statistical_outlier(nb_neighbors=nb_neighbors, std_ratio=std_ratio)
        _, clustered = pc.remove_radius_outlier(nb_points=cluster_points + 1,
                                                radius=cluster_radius_m)
        keep = np.zeros(len(model.points_enu), bool)
        keep[idx[np.asarray(inl, np.int64)]] = True
        keep[idx[np.asarray(clustered, np.int64)]] = True
        return keep
    return ok


@dataclass(frozen=True, eq=False)
class SurfaceGrid:
    """The densified surface: regular grid ``z_m`` (nx, ny), NaN = no data; node (i, j) at
    ``origin_xy + (i, j)·cell_m``; ``colors`` (nx, ny, 3) uint8. Its nodes become the proxy's
    points. Not the planner's occupancy (:class:`planning.proxy.heightfield.HeightField`, built
    from any proxy, with labels, buffers and unknown cells): this one only interpolates the
    sparse SfM points into a surface to label and to occlude with."""

    origin_xy: np.ndarray
    cell_m: float
    z_m: np.ndarray
    colors: np.ndarray

    def nodes(self) -> tuple[np.ndarray, np.ndarray]:
        """(points_enu (k, 3), colors (k, 3)) of the nodes with data, in grid order."""
        nx, ny = self.z_m.shape
        gx, gy = np.meshgrid(self.origin_xy[0] + self.cell_m * np.arange(nx),
                             self.origin_xy[1] + self.cell_m * np.arange(ny), indexing="ij")
        ok = np.isfinite(self.z_m)
        return (np.stack([gx[ok], gy[ok], self.z_m[ok]], axis=1), self.colors[ok])

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Triangle mesh (vertices (v, 3), triangles (t, 3)) over grid squares with data at all
        four nodes: the occluding surface for visibility."""
        nx, ny = self.z_m.shape
        gx, gy = np.meshgrid(self.origin_xy[0] + self.cell_m * np.arange(nx),
                             self.origin_xy[1] + self.cell_m * np.arange(ny), indexing="ij")
        z = np.nan_to_num(self.z_m, nan=0.0)
        v = np.stack([gx.ravel(), gy.ravel(), z.ravel()], axis=1)
        ok = np.isfinite(self.z_m)
        idx = np.arange(nx * ny).reshape(nx, ny)
        quad = ok[:-1, :-1] & ok[1:, :-1] & ok[1:, 1:] & ok[:-1, 1:]
        a, b = idx[:-1, :-1][quad], idx[1:, :-1][quad]
        c, d = idx[1:, 1:][quad], idx[:-1, 1:][quad]
        return v, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int32)


def densify_height_field(points_enu: np.ndarray, colors: np.ndarray, cell_m: float = 0.5,
                         radius_m: float = 1.0, band_m: float = 0.4, k: int = 12,
                         area_min_xy=None, area_max_xy=None) -> SurfaceGrid:
    """2.5D height field from sparse points (n, 3) ENU (see module docstring, step 3)."""
    pts = np.asarray(points_enu, dtype=np.float64).reshape(-1, 3)
    cols = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)
    if len(pts) == 0:
        raise ValueError("no sparse points to densify")
    lo = pts[:, :2].min(axis=0) if area_min_xy is None else np.asarray(area_min_xy, float)
    hi = pts[:, :2].max(axis=0) if area_max_xy is None else np.asarray(area_max_xy, float)
    lo = np.floor(lo / cell_m) * cell_m
    nx, ny = (np.floor((hi - lo) / cell_m).astype(int) + 1)
    gx, gy = np.meshgrid(lo[0] + cell_m * np.arange(nx), lo[1] + cell_m * np.arange(ny),
                         indexing="ij")
    nodes = np.stack([gx.ravel(), gy.ravel()], axis=1)
    tree = cKDTree(pts[:, :2])
    kk = min(k, len(pts))
    dist, idx = tree.query(nodes, k=kk, distance_upper_bound=radius_m)
    dist, idx = dist.reshape(len(nodes), kk), idx.reshape(len(nodes), kk)
    valid = np.isfinite(dist)
    safe = np.where(valid, idx, 0)
    z = np.where(valid, pts[safe, 2], np.nan)
    z_ref = z[:, 0]                                  # nearest point's height (NaN = none)
    with np.errstate(invalid="ignore"):
        band = valid & (np.abs(z - z_ref[:, None]) <= band_m)
    w = np.where(band, 1.0 / (dist + 0.5 * cell_m), 0.0)
    wsum = w.sum(axis=1)
    has = wsum > 0
    zs = np.full(len(nodes), np.nan)
    zs[has] = (w[has] * np.nan_to_num(z[has])).sum(axis=1) / wsum[has]
    col = np.zeros((len(nodes), 3), np.uint8)
    col[has] = cols[safe[has, 0]]
    return SurfaceGrid(origin_xy=lo, cell_m=float(cell_m), z_m=zs.reshape(nx, ny),
                       colors=col.reshape(nx, ny, 3))


# ---------------------------------------------------------------------------------------------
# 4. Visibility


def visibility(points_enu: np.ndarray, centres_enu: np.ndarray, R_world_from_camera: np.ndarray,
               camera: CameraIntrinsics, occluder: tuple[np.ndarray, np.ndarray] | None = None,
               margin_px: float = 1.0, bias_m: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """Which cameras see which points: CSR (indptr (n+1,), cams (m,)).

    A point is seen when it projects inside the frame (``margin_px`` inside) in front of the
    camera and the segment from the point (moved ``bias_m`` toward the camera, off its own
    surface) to the camera centre does not hit ``occluder`` (vertices, triangles).
    """
    pts = np.asarray(points_enu, float).reshape(-1, 3)
    rs = None
    if occluder is not None and len(occluder[1]):
        rs = o3d.t.geometry.RaycastingScene()
        rs.add_triangles(o3d.core.Tensor(occluder[0].astype(np.float32)),
                         o3d.core.Tensor(occluder[1].astype(np.uint32)))
    rows, cams = [], []
    for j, (c, R) in enumerate(zip(centres_enu, R_world_from_camera)):
        uv, z = project_with_rotation(pts, c, R, camera)
        inside = ((z > 0) & (uv[:, 0] >= margin_px)
                  & (uv[:, 0] <= camera.image_width_px - margin_px)
                  & (uv[:, 1] >= margin_px) & (uv[:, 1] <= camera.image_height_px - margin_px))
        idx = np.flatnonzero(inside)
        if rs is not None and len(idx):
            d = c - pts[idx]
            dist = np.linalg.norm(d, axis=1)
            d /= dist[:, None]
            rays = np.hstack([pts[idx] + d * bias_m, d]).astype(np.float32)
            t = rs.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
            idx = idx[~(t < dist - bias_m)]
        rows.append(idx)
        cams.append(np.full(len(idx), j, np.int64))
    if not rows:
        return np.zeros(len(pts) + 1, np.int64), np.zeros(0, np.int64)
    r, cidx = np.concatenate(rows), np.concatenate(cams)
    order = np.lexsort((cidx, r))
    counts = np.bincount(r, minlength=len(pts))
    return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), cidx[order]
