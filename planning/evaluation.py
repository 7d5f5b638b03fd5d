"""Reconstruction evaluation: render a plan's images, run SfM, score the points against the GT.

Paper §4.1.3 / Table 3: images rendered at the planned viewpoints are processed by
photogrammetry software and the resulting point cloud is compared with the ground-truth model.
Here the photogrammetry is COLMAP through pycolmap, on the CPU:

1. :func:`render_captures` renders every capture viewpoint with the scene renderer
   (:mod:`simworld.render`, textured and lit; no GT depth or labels go further);
2. :func:`reconstruct` — SIFT features, matching of temporal neighbours only (sequential
   matching: consecutive images must really match, as in the paper), optionally plus spatial
   matching of images whose known positions are close (GPS prior), incremental mapping with the
   known, fixed intrinsics; every model is then registered to ENU by a similarity transform
   estimated from its image centres and the planned camera positions
   (``pycolmap.align_reconstruction_to_locations``);
3. :func:`score_points` — the protocol of the paper and of Tanks and Temples:
   precision(d) = share of reconstructed target points within d of the GT surface,
   completeness(d) = share of visible GT surface samples within d of a reconstructed target
   point, F = 2PC / (P + C), for d = 5 and 10 cm; density = share of reconstructed target points
   whose nearest neighbour is closer than GSD and 1.5·GSD.

Points are the **sparse** SfM points: COLMAP's dense step (patch-match stereo) needs CUDA and
pycolmap's CPU build has none, so every plan is compared on the same sparse footing. Sparse
completeness and density are therefore far below the paper's dense figures; the ordering of
plans is what the comparison is for. ``points_kind`` in every result says so.

Which reconstructed points are "target points": those whose closest surface in the whole GT
scene belongs to the target instance (points on the ground, trees, cars and neighbours are not
scored, as the paper scores the building only). Which GT samples count for completeness:
area-uniform samples of the target's faces that are visible from free space, see
:func:`visible_target_surface` (objects are unions of closed primitives, so shared faces lie
inside solids and must not be asked for).
"""

from __future__ import annotations

import logging
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import open3d as o3d

from .camera import CameraIntrinsics
from .errors import InputError

log = logging.getLogger(__name__)

# ------------------------------------------------------------------------------- tolerances
# Distance thresholds of Table 3 (d1, d2), metres.
THRESHOLDS_M = (0.05, 0.10)
# GT sample spacing: one sample per (3 cm)², finer than the smallest threshold so completeness
# at 5 cm is not limited by the sampling itself.
GT_SPACING_M = 0.03
# Directions tried per GT sample when deciding whether free space sees it (Fibonacci sphere,
# only those in the sample's front hemisphere are cast).
GT_VISIBILITY_DIRECTIONS = 96
# A ray grazing its own face is not a view; directions closer than this to the face plane
# (cos of 85°) are skipped.
GT_MIN_COS = 0.087
# Ray origins start this far off the surface so a ray does not hit its own face (float32 rays).
RAY_OFFSET_M = 2e-3
# Similarity registration to ENU: RANSAC inlier threshold on camera centres (metres). The
# positions are exact in simulation; 0.5 m leaves room for a poorly conditioned SfM model.
ALIGN_MAX_ERROR_M = 0.5
POINTS_KIND = "sparse"


# ------------------------------------------------------------------------------- plan input
@dataclass(frozen=True, eq=False)
class Captures:
    """Capture viewpoints of a plan, in flight order.

    ``names`` image file names (sorted order = flight order, which sequential matching relies
    on); ``positions_enu`` (n, 3) metres; ``yaw_deg`` (n,) clockwise from north;
    ``pitch_deg`` (n,) 0 horizontal, -90 nadir.
    """

    names: tuple[str, ...]
    positions_enu: np.ndarray
    yaw_deg: np.ndarray
    pitch_deg: np.ndarray

    def __len__(self) -> int:
        return len(self.names)

    @classmethod
    def from_arrays(cls, positions_enu, yaw_deg, pitch_deg) -> Captures:
        p = np.asarray(positions_enu, dtype=np.float64).reshape(-1, 3)
        yaw = np.asarray(yaw_deg, dtype=np.float64).reshape(-1)
        pitch = np.asarray(pitch_deg, dtype=np.float64).reshape(-1)
        if not (len(p) == len(yaw) == len(pitch)):
            raise ValueError("positions, yaw and pitch differ in length")
        names = tuple(f"img_{i:04d}.png" for i in range(len(p)))
        return cls(names, p, yaw, pitch)


def captures_from_plan(plan, source: str = "plan.json") -> Captures:
    """The ``capture: true`` waypoints of a plan (a :class:`planning.plan_file.Plan` or a
    plan.json mapping), in order."""
    from .plan_file import as_plan

    pos, yaw, pitch = as_plan(plan, source).captures()
    if not len(pos):
        raise InputError("the plan has no capture waypoints; nothing to reconstruct",
                         source=source, key="waypoints")
    return Captures.from_arrays(pos, yaw, pitch)


# ------------------------------------------------------------------------------- ground truth
@dataclass(frozen=True, eq=False)
class GroundTruthSurface:
    """Samples of the target's surface that free space can see.

    ``points_enu`` (k, 3) metres, ``normals`` (k, 3) unit, ``spacing_m`` sample spacing;
    ``candidates`` the number of samples before the visibility test.
    """

    points_enu: np.ndarray
    normals: np.ndarray
    spacing_m: float
    candidates: int


def fibonacci_directions(n: int) -> np.ndarray:
    """(n, 3) near-uniform unit directions on the sphere."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _terrain_height(scene, xy: np.ndarray) -> np.ndarray:
    """(k,) terrain height under each (x, y) (instance-0 faces), -inf where there is none."""
    terrain = scene.face_instance == 0
    if not terrain.any():
        return np.full(len(xy), -np.inf)
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.core.Tensor(scene.vertices.astype(np.float32)),
                     o3d.core.Tensor(scene.triangles[terrain].astype(np.uint32)))
    top = float(scene.vertices[:, 2].max()) + 10.0
    rays = np.zeros((len(xy), 6), np.float32)
    rays[:, :2], rays[:, 2], rays[:, 5] = xy, top, -1.0
    t = rc.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    return np.where(np.isfinite(t), top - t, -np.inf)


def visible_target_surface(scene, spacing_m: float = GT_SPACING_M,
                           n_directions: int = GT_VISIBILITY_DIRECTIONS,
                           seed: int = 0) -> GroundTruthSurface:
    """Sample the target's faces and keep the samples visible from free space.

    A sample is kept when its origin (pushed ``RAY_OFFSET_M`` off the face) lies above the
    terrain and at least one of ``n_directions`` rays in its front hemisphere leaves the scene
    without hitting anything. This is plan-independent (no viewpoint set is assumed) and removes
    faces shared by touching primitives (rays from inside a solid always hit it), faces on the
    ground (bottoms) and closed pockets; what remains is the surface some camera could see.
    Rays that leave the scene are taken as "seen from free space" even where a drone could not
    fly (e.g. a few centimetres above the lawn): completeness asks for the whole visible target,
    as the paper's GT model does.
    """
    mask = np.asarray(scene.face_instance) == int(scene.target_instance)
    if not mask.any():
        raise InputError(f"scene {scene.name!r} has no faces of target instance "
                         f"{scene.target_instance}", key="target_instance")
    pts, nrm, _ = scene.sample_surface(spacing_m, mask=mask, seed=seed)
    origins = pts + RAY_OFFSET_M * nrm
    visible = np.zeros(len(pts), bool)
    above = origins[:, 2] > _terrain_height(scene, origins[:, :2])
    rc = scene.raycasting_scene()
    for d in fibonacci_directions(n_directions):
        sel = np.flatnonzero(above & ~visible & (nrm @ d > GT_MIN_COS))
        if len(sel) == 0:
            continue
        rays = np.empty((len(sel), 6), np.float32)
        rays[:, :3], rays[:, 3:] = origins[sel], d
        t = rc.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        visible[sel[~np.isfinite(t)]] = True
    log.info("GT surface of %s: %d of %d samples visible from free space", scene.name,
             int(visible.sum()), len(pts))
    return GroundTruthSurface(pts[visible], nrm[visible], float(spacing_m), len(pts))


# ------------------------------------------------------------------------------- scoring
def closest_surface(points_enu: np.ndarray, scene) -> tuple[np.ndarray, np.ndarray]:
    """Distance (k,) metres from each point to the GT mesh and the index (k,) of the face hit."""
    p = np.asarray(points_enu, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0:
        return np.zeros(0), np.zeros(0, np.int64)
    rc = scene.raycasting_scene()
    res = rc.compute_closest_points(o3d.core.Tensor(p.astype(np.float32)))
    closest = res["points"].numpy().astype(np.float64)
    face = res["primitive_ids"].numpy().astype(np.int64)
    return np.linalg.norm(p - closest, axis=1), face


def _cloud(points: np.ndarray) -> o3d.geometry.PointCloud:
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))


def nearest_neighbour_distance(points_enu: np.ndarray) -> np.ndarray:
    """(k,) distance from each point to its nearest other point, metres (inf if alone)."""
    p = np.asarray(points_enu, dtype=np.float64).reshape(-1, 3)
    if len(p) < 2:
        return np.full(len(p), np.inf)
    return np.asarray(_cloud(p).compute_nearest_neighbor_distance())


def cloud_to_cloud_distance(src_enu: np.ndarray, dst_enu: np.ndarray) -> np.ndarray:
    """(k,) distance from every ``src`` point to its nearest ``dst`` point (inf if dst empty)."""
    src = np.asarray(src_enu, dtype=np.float64).reshape(-1, 3)
    dst = np.asarray(dst_enu, dtype=np.float64).reshape(-1, 3)
    if len(dst) == 0:
        return np.full(len(src), np.inf)
    return np.asarray(_cloud(src).compute_point_cloud_distance(_cloud(dst)))


def _cm(d_m: float) -> str:
    return f"{round(d_m * 100):d}cm"


@dataclass(frozen=True)
class PointScores:
    """Scores of one point cloud against the target GT; fractions in [0, 1].

    Dicts are keyed by threshold ("5cm", "10cm"); density by "gsd" and "1.5gsd".
    """

    points_kind: str
    num_points: int
    num_target_points: int
    gt_samples: int
    precision: dict[str, float]
    completeness: dict[str, float]
    f_score: dict[str, float]
    density: dict[str, float]
    gsd_m: float
    mean_nn_distance_m: float | None
    std_nn_distance_m: float | None

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def score_points(points_enu: np.ndarray, scene, gt: GroundTruthSurface, gsd_m: float,
                 thresholds_m: tuple[float, ...] = THRESHOLDS_M,
                 points_kind: str = POINTS_KIND) -> PointScores:
    """Precision, completeness, F-score and density of ``points_enu`` (k, 3) for the target.

    See the module docstring for the protocol. With no target points every score is 0.
    """
    p = np.asarray(points_enu, dtype=np.float64).reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1)]
    dist, face = closest_surface(p, scene)
    on_target = np.asarray(scene.face_instance)[face] == int(scene.target_instance) \
        if len(p) else np.zeros(0, bool)
    tp, tdist = p[on_target], dist[on_target]
    gt_dist = cloud_to_cloud_distance(gt.points_enu, tp)
    prec, comp, fs = {}, {}, {}
    for d in thresholds_m:
        P = float(np.mean(tdist <= d)) if len(tp) else 0.0
        C = float(np.mean(gt_dist <= d)) if len(gt_dist) else 0.0
        key = _cm(d)
        prec[key], comp[key] = P, C
        fs[key] = 2 * P * C / (P + C) if P + C > 0 else 0.0
    nn = nearest_neighbour_distance(tp)
    finite = nn[np.isfinite(nn)]
    density = {"gsd": float(np.mean(nn < gsd_m)) if len(tp) else 0.0,
               "1.5gsd": float(np.mean(nn < 1.5 * gsd_m)) if len(tp) else 0.0}
    return PointScores(points_kind=points_kind, num_points=len(p), num_target_points=len(tp),
                       gt_samples=len(gt.points_enu), precision=prec, completeness=comp,
                       f_score=fs, density=density, gsd_m=float(gsd_m),
                       mean_nn_distance_m=float(finite.mean()) if len(finite) else None,
                       std_nn_distance_m=float(finite.std()) if len(finite) else None)


# Surface orientation classes of the GT samples (unit normal's up component): what dense
# stereo finds easy (walls facing oblique cameras) and hard (roofs, undersides of eaves).
SURFACE_CLASSES = {"walls": (-0.3, 0.3), "roofs": (0.3, 1.01), "undersides": (-1.01, -0.3)}


def completeness_by_surface(points_enu: np.ndarray, scene, gt: GroundTruthSurface,
                            d_m: float = 0.10) -> dict[str, dict[str, float]]:
    """Completeness at ``d_m`` of each orientation class of the visible GT samples, with the
    class's share of the visible target surface: {class: {"share", "completeness"}}."""
    p = np.asarray(points_enu, dtype=np.float64).reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1)]
    _, face = closest_surface(p, scene)
    tp = p[np.asarray(scene.face_instance)[face] == int(scene.target_instance)] if len(p) else p
    dist = cloud_to_cloud_distance(gt.points_enu, tp)
    nz = gt.normals[:, 2]
    out = {}
    for name, (lo, hi) in SURFACE_CLASSES.items():
        m = (nz >= lo) & (nz < hi)
        out[name] = {"share": float(m.mean()) if len(m) else 0.0,
                     "completeness": float(np.mean(dist[m] <= d_m)) if m.any() else 0.0}
    return out


# ------------------------------------------------------------------------------- SfM
@dataclass(frozen=True)
class SfmOptions:
    """Knobs of the COLMAP run. Defaults are sized for 150 images of 750×500 px on 2 cores."""

    # After the sequential run, add GPS-prior spatial matches to the same database and map
    # again: both registrations are reported (issue 15); scores use the sequential one.
    spatial: bool = True
    sequential_overlap: int = 10          # temporal neighbours matched per image (window W)
    spatial_max_neighbors: int = 10
    spatial_max_distance_m: float = 20.0
    max_num_features: int = 4096
    # Below COLMAP's 0.0067: rendered façades are low-contrast; 0.004 gives ~2-3x the features
    # (and sparse points) at ~1.5x the extraction and matching time.
    sift_peak_threshold: float = 0.004
    min_model_size: int = 3               # smaller fragments are not reported as models
    # With only temporal neighbours matched, a new image often shares few 3-view tracks with the
    # model (orbits turning round a corner): keeping two-view tracks and accepting 15 2D-3D
    # inliers (COLMAP: 30) keeps such sequences in one piece; intrinsics are fixed, so a
    # 15-inlier P3P pose is still well determined, and the ENU registration RMSE checks it.
    keep_two_view_tracks: bool = True
    abs_pose_min_inliers: int = 15
    num_threads: int = -1
    seed: int = 0


@dataclass(frozen=True, eq=False)
class SfmModel:
    """One reconstructed model, registered to ENU.

    ``image_names`` registered images; ``points_enu`` (p, 3) metres; ``point_errors_px`` (p,)
    mean reprojection error per point; ``centres_enu`` (r, 3) registered camera centres;
    ``alignment_rmse_m`` RMS distance of those centres to the planned positions;
    ``scale`` of the similarity (model units → metres).
    """

    image_names: tuple[str, ...]
    points_enu: np.ndarray
    point_errors_px: np.ndarray
    centres_enu: np.ndarray
    alignment_rmse_m: float
    scale: float
    num_observations: int
    # Poses (camera axes in ENU) and point tracks of the ENU-registered model, as
    # planning.sfm.SparseModel (the proxy pipeline's converter): what dense stereo needs.
    sparse: object = None


@dataclass(frozen=True, eq=False)
class SfmResult:
    models: tuple[SfmModel, ...]
    num_images: int
    unaligned_models: int
    timings_s: dict[str, float] = field(default_factory=dict)
    spatial: "SfmResult | None" = None    # the same database with spatial matches added

    @property
    def registered_names(self) -> set[str]:
        return {n for m in self.models for n in m.image_names}

    @property
    def points_enu(self) -> np.ndarray:
        if not self.models:
            return np.zeros((0, 3))
        return np.concatenate([m.points_enu for m in self.models])

    @property
    def mean_reprojection_error_px(self) -> float | None:
        """Observation-weighted over all models (as COLMAP weighs it within one)."""
        w = np.array([m.num_observations for m in self.models], float)
        e = [float(np.mean(m.point_errors_px)) if len(m.point_errors_px) else 0.0
             for m in self.models]
        return float(np.average(e, weights=w)) if w.sum() > 0 else None

    def summary(self) -> dict:
        largest = max((len(m.image_names) for m in self.models), default=0)
        rmse = [m.alignment_rmse_m for m in self.models]
        return {"images": self.num_images, "registered": len(self.registered_names),
                "registered_fraction": len(self.registered_names) / max(self.num_images, 1),
                "registered_fraction_largest": largest / max(self.num_images, 1),
                "models": len(self.models), "unaligned_models": self.unaligned_models,
                "mean_reprojection_error_px": self.mean_reprojection_error_px,
                "alignment_rmse_m": max(rmse) if rmse else None,
                "points": int(sum(len(m.points_enu) for m in self.models))}


def _pycolmap():
    import pycolmap  # heavy import; only the SfM step needs it
    return pycolmap


def _write_pose_priors(database_path: Path, captures: Captures) -> None:
    """Store the planned positions as Cartesian pose priors (what spatial matching reads)."""
    pycolmap = _pycolmap()
    pos = dict(zip(captures.names, captures.positions_enu))
    db = pycolmap.Database.open(str(database_path))
    try:
        for img in db.read_all_images():
            if img.name in pos:
                db.write_pose_prior(pycolmap.PosePrior(
                    corr_data_id=img.data_id, position=np.asarray(pos[img.name], float),
                    position_covariance=np.eye(3) * 0.25,
                    coordinate_system=pycolmap.PosePriorCoordinateSystem.CARTESIAN))
    finally:
        db.close()


def _register_model(rec, captures: Captures) -> SfmModel | None:
    """Similarity-register one pycolmap Reconstruction to ENU; None when it cannot be."""
    pycolmap = _pycolmap()
    index = {n: i for i, n in enumerate(captures.names)}
    names = sorted(rec.images[i].name for i in rec.reg_image_ids())
    names = [n for n in names if n in index]
    if len(names) < 3:
        return None
    ransac = pycolmap.RANSACOptions(max_error=ALIGN_MAX_ERROR_M)
    sim = pycolmap.align_reconstruction_to_locations(
        rec, names, captures.positions_enu[[index[n] for n in names]], 3, ransac)
    if sim is None:
        return None
    rec.transform(sim)
    by_name = {rec.images[i].name: rec.images[i] for i in rec.reg_image_ids()}
    centres = np.array([by_name[n].projection_center() for n in names])
    planned = captures.positions_enu[[index[n] for n in names]]
    rmse = float(np.sqrt(np.mean(np.sum((centres - planned) ** 2, axis=1))))
    pts = rec.points3D
    xyz = np.array([p.xyz for p in pts.values()]).reshape(-1, 3)
    err = np.array([p.error for p in pts.values()], float)
    from .sfm import _to_sparse

    return SfmModel(tuple(names), xyz, err, centres, rmse, float(sim.scale),
                    int(rec.compute_num_observations()), _to_sparse(rec, list(captures.names)))


def reconstruct(image_dir: Path, captures: Captures, camera: CameraIntrinsics, work_dir: Path,
                options: SfmOptions = SfmOptions()) -> SfmResult:
    """COLMAP SfM of ``captures.names`` in ``image_dir``; models registered to ENU.

    Writes ``work_dir/database.db`` and ``work_dir/sparse/<k>/`` (the ENU-registered models,
    COLMAP binary format) of the sequential matches; with ``options.spatial`` also
    ``work_dir/sparse_spatial/<k>/`` of the sequential + spatial matches (``result.spatial``).
    Intrinsics are the known camera's (PINHOLE), held fixed.
    """
    from .sfm import _colmap_quiet

    pycolmap = _pycolmap()
    _colmap_quiet(pycolmap)             # COLMAP's per-image INFO lines only with debug logging
    work_dir = Path(work_dir)
    work_dir.mkdir(parents=True, exist_ok=True)
    db_path = work_dir / "database.db"
    if db_path.exists():
        db_path.unlink()
    timings: dict[str, float] = {}
    t0 = time.perf_counter()

    K = camera.K
    reader = pycolmap.ImageReaderOptions(
        camera_model="PINHOLE", camera_params=f"{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}")
    extraction = pycolmap.FeatureExtractionOptions(num_threads=options.num_threads)
    extraction.sift.max_num_features = options.max_num_features
    extraction.sift.peak_threshold = options.sift_peak_threshold
    pycolmap.extract_features(db_path, image_dir, image_names=list(captures.names),
                              camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                              extraction_options=extraction, device=pycolmap.Device.cpu)
    timings["features"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    matching = pycolmap.FeatureMatchingOptions(num_threads=options.num_threads)
    seq = pycolmap.SequentialPairingOptions(overlap=options.sequential_overlap,
                                            quadratic_overlap=False)
    pycolmap.match_sequential(db_path, matching_options=matching, pairing_options=seq,
                              device=pycolmap.Device.cpu)
    timings["matching"] = time.perf_counter() - t0
    result = _map(db_path, image_dir, work_dir / "sparse", captures, options, timings, "mapping")
    spatial = None
    if options.spatial:
        t0 = time.perf_counter()
        _write_pose_priors(db_path, captures)
        pairing = pycolmap.SpatialPairingOptions(
            ignore_z=False, max_num_neighbors=options.spatial_max_neighbors,
            max_distance=options.spatial_max_distance_m)
        pycolmap.match_spatial(db_path, matching_options=matching, pairing_options=pairing,
                               device=pycolmap.Device.cpu)
        timings["matching_spatial"] = time.perf_counter() - t0
        spatial = _map(db_path, image_dir, work_dir / "sparse_spatial", captures, options,
                       timings, "mapping_spatial")
    return SfmResult(result.models, result.num_images, result.unaligned_models, timings,
                     spatial)


def _map(db_path: Path, image_dir: Path, out_dir: Path, captures: Captures,
         options: SfmOptions, timings: dict, key: str) -> SfmResult:
    """Incremental mapping of the matches in ``db_path``; models ENU-registered, written to
    ``out_dir/<k>/`` largest first."""
    pycolmap = _pycolmap()
    t0 = time.perf_counter()
    mapping = pycolmap.IncrementalPipelineOptions(
        min_model_size=options.min_model_size, num_threads=options.num_threads,
        random_seed=options.seed, ba_refine_focal_length=False,
        ba_refine_principal_point=False, ba_refine_extra_params=False)
    mapping.mapper.abs_pose_refine_focal_length = False
    mapping.mapper.abs_pose_refine_extra_params = False
    mapping.mapper.abs_pose_min_num_inliers = options.abs_pose_min_inliers
    mapping.triangulation.ignore_two_view_tracks = not options.keep_two_view_tracks
    raw_dir = out_dir.with_name(out_dir.name + "_raw")
    shutil.rmtree(raw_dir, ignore_errors=True)
    raw_dir.mkdir(parents=True)
    recs = pycolmap.incremental_mapping(db_path, image_dir, raw_dir, mapping)
    timings[key] = time.perf_counter() - t0

    models, unaligned = [], 0
    shutil.rmtree(out_dir, ignore_errors=True)
    for k, rec in sorted(recs.items()):
        m = _register_model(rec, captures)
        if m is None:
            unaligned += 1
            continue
        models.append((m, rec))
    models.sort(key=lambda mr: -len(mr[0].image_names))
    for k, (m, rec) in enumerate(models):
        d = out_dir / str(k)
        d.mkdir(parents=True)
        rec.write(str(d))
    shutil.rmtree(raw_dir, ignore_errors=True)
    res = SfmResult(tuple(m for m, _ in models), len(captures), unaligned)
    log.info("SfM (%s): %d/%d images registered in %d model(s), %d points", out_dir.name,
             len(res.registered_names), len(captures), len(res.models), len(res.points_enu))
    return res


# ------------------------------------------------------------------------------- end to end
def render_captures(scene, camera: CameraIntrinsics, captures: Captures, image_dir: Path) -> None:
    """Render every capture to ``image_dir/<name>`` (PNG, lossless): the only images SfM sees."""
    from PIL import Image

    from simworld.render import render

    image_dir = Path(image_dir)
    image_dir.mkdir(parents=True, exist_ok=True)
    for name, p, yaw, pitch in zip(captures.names, captures.positions_enu, captures.yaw_deg,
                                   captures.pitch_deg):
        Image.fromarray(render(scene, camera, p, float(yaw), float(pitch)).rgb).save(
            image_dir / name)


def dense_points(model: SfmModel, image_dir: Path, camera: CameraIntrinsics,
                 options=None, names: list[str] | None = None):
    """Dense MVS (:mod:`planning.dense`) of one ENU-registered model's photos (or of the
    subset ``names`` of them, neighbours chosen within the subset). Returns a DenseResult."""
    from PIL import Image

    from . import dense as D

    options = options or D.DenseOptions()
    sp = model.sparse
    keep = [i for i, n in enumerate(sp.image_names) if names is None or n in set(names)]
    remap = -np.ones(len(sp.image_names), np.int64)
    remap[keep] = np.arange(len(keep))
    # Tracks restricted to the kept images (CSR rebuilt).
    lengths = np.diff(sp.track_indptr)
    pt_of = np.repeat(np.arange(len(sp.points_enu)), lengths)
    ok = remap[sp.track_images] >= 0
    imgs_t, pts_t = remap[sp.track_images[ok]], pt_of[ok]
    indptr = np.concatenate([[0], np.cumsum(np.bincount(pts_t, minlength=len(sp.points_enu)))])
    K = D.scale_K(camera.K, options.scale)
    images = []
    for i in keep:
        Rwc = sp.R_world_from_camera[i]
        R = Rwc.T
        t = -R @ sp.centres_enu[i]
        rgb = np.asarray(Image.open(Path(image_dir) / sp.image_names[i]).convert("RGB"))
        images.append(D.PosedImage(sp.image_names[i], D.to_grey(rgb, options.scale), K, R, t))
    centres = sp.centres_enu[keep]
    nbs = D.select_neighbours(centres, sp.points_enu, indptr, imgs_t, options.neighbours,
                              options.min_angle_deg, options.max_angle_deg,
                              options.min_shared_points)
    ranges = []
    for k, img in enumerate(images):
        seen = np.unique(pts_t[imgs_t == k])
        ranges.append(D.depth_range(sp.points_enu[seen], img.R, img.t, img.K, img.grey.shape))
    return D.dense_reconstruct(images, nbs, ranges, options)


def _dense_all(sfm: SfmResult, image_dir: Path, camera: CameraIntrinsics, options,
               names: list[str] | None = None) -> tuple[np.ndarray, dict]:
    """Dense points of every model (each with its own poses), merged; summed statistics."""
    pts, stats = [], {}
    done: set[str] = set()
    # COLMAP may place an image in more than one model; each photo gets one depth map, in the
    # largest model that holds it (the best-constrained poses).
    wanted = None if names is None else set(names)
    for m in sorted(sfm.models, key=lambda m: -len(m.image_names)):
        todo = [n for n in m.image_names
                if n not in done and (wanted is None or n in wanted)]
        if len(todo) < 2:
            continue
        done.update(todo)
        r = dense_points(m, image_dir, camera, options, todo)
        pts.append(r.points_enu)
        for k, v in r.stats.items():
            if k in ("images", "seconds", "depth_seconds", "points_before_fusion", "points",
                     "pixels", "raw_valid_pixels", "consistent_pixels"):
                stats[k] = stats.get(k, 0) + v
            elif k not in stats:
                stats[k] = v
    if stats.get("images"):
        stats["seconds_per_image"] = round(stats["seconds"] / stats["images"], 2)
        stats["raw_valid_fraction"] = round(stats["raw_valid_pixels"] / stats["pixels"], 4)
        stats["consistent_fraction"] = round(stats["consistent_pixels"] / stats["pixels"], 4)
    P = np.concatenate(pts) if pts else np.zeros((0, 3))
    return P, stats


def _registration(sfm: SfmResult) -> dict:
    keys = ("images", "registered", "registered_fraction", "registered_fraction_largest",
            "models", "points")
    s = sfm.summary()
    return {k: s[k] for k in keys}


def evaluate_captures(scene, camera: CameraIntrinsics, captures: Captures, work_dir: Path,
                      gsd_m: float, options: SfmOptions = SfmOptions(),
                      gt: GroundTruthSurface | None = None, dense=True,
                      subsets: dict[str, list[str]] | None = None) -> dict:
    """Render → reconstruct → (dense) → score one set of captures. Returns the record.

    ``work_dir`` receives ``images/``, ``database.db``, ``sparse/<k>/`` (ENU-registered COLMAP
    models of the sequential matches), ``sparse_spatial/<k>/`` and ``points_enu.ply`` (the
    scored points: dense when ``dense``, else sparse). ``dense`` is True (default options), a
    :class:`planning.dense.DenseOptions`, or False. ``subsets`` name image subsets (e.g. equal
    image counts) whose dense points are scored too, with the same poses.
    """
    work_dir = Path(work_dir)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    t0 = time.perf_counter()
    render_captures(scene, camera, captures, work_dir / "images")
    t_render = time.perf_counter() - t0
    sfm = reconstruct(work_dir / "images", captures, camera, work_dir, options)
    t0 = time.perf_counter()
    if gt is None:
        gt = visible_target_surface(scene)
    sparse = sfm.points_enu
    sparse_scores = score_points(sparse, scene, gt, gsd_m, points_kind="sparse")
    timings = {"render": t_render, **sfm.timings_s, "score_sparse": time.perf_counter() - t0}
    record_dense, subset_scores, by_surface = None, {}, None
    points, scores = sparse, sparse_scores
    if dense is not False:
        from .dense import DenseOptions

        dopt = dense if isinstance(dense, DenseOptions) else DenseOptions()
        t0 = time.perf_counter()
        points, record_dense = _dense_all(sfm, work_dir / "images", camera, dopt)
        timings["dense"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        scores = score_points(points, scene, gt, gsd_m, points_kind="dense")
        by_surface = completeness_by_surface(points, scene, gt)
        timings["score"] = time.perf_counter() - t0
        for key, names in (subsets or {}).items():
            t0 = time.perf_counter()
            sub, st = _dense_all(sfm, work_dir / "images", camera, dopt, list(names))
            timings[f"dense_{key}"] = time.perf_counter() - t0
            subset_scores[key] = {"images": len(names),
                                  "registered": len(set(names) & sfm.registered_names),
                                  "scores": score_points(sub, scene, gt, gsd_m,
                                                         points_kind="dense").to_dict(),
                                  "dense": st}
    o3d.io.write_point_cloud(str(work_dir / "points_enu.ply"), _cloud(points))
    # CPU seconds of all threads of this process next to the wall time: on a shared machine
    # the wall time says more about the neighbours than about the evaluation.
    cpu_s, wall_s = time.process_time() - cpu0, time.perf_counter() - wall0
    registration = {"sequential": _registration(sfm)}
    if sfm.spatial is not None:
        registration["sequential+spatial"] = _registration(sfm.spatial)
    rec = {"scene": {"name": scene.name, "seed": int(scene.seed),
                     "target_instance": int(scene.target_instance)},
           "points_kind": scores.points_kind,
           "matching": "sequential",
           "sequential_overlap": options.sequential_overlap,
           **sfm.summary(), "registration": registration,
           "scores": scores.to_dict(), "sparse_scores": sparse_scores.to_dict(),
           "gt": {"spacing_m": gt.spacing_m, "samples": int(gt.candidates),
                  "visible_samples": len(gt.points_enu)},
           "timings_s": {k: round(float(v), 2) for k, v in timings.items()},
           "wall_s": round(wall_s, 1), "cpu_s": round(cpu_s, 1)}
    if record_dense is not None:
        rec["dense"] = record_dense
        rec["completeness_by_surface_10cm"] = by_surface
    if subset_scores:
        rec["subsets"] = subset_scores
    return rec


@dataclass(frozen=True, eq=False)
class PlanInput:
    """Everything :func:`evaluate_plan_dir` needs from a plan directory, read and checked."""

    plan_dir: Path
    captures: Captures
    camera: CameraIntrinsics
    scene: object            # SyntheticScene
    gsd_m: float
    scene_source: str


def load_plan_input(plan_dir: str | Path, scene_name: str | None = None, scene_seed: int = 0,
                    gsd_cm: float | None = None) -> PlanInput:
    """Read ``plan_dir/plan.json`` and find camera, GSD and ground-truth scene.

    Camera: the plan's ``camera`` block, else the mission's. GSD: ``gsd_cm``, else the
    mission's ``requirements.gsd_cm``, else 2 cm (the paper's). Ground truth: the embedded
    scene ``scene_name`` when given, else the mission's ``[scene] ground_truth`` PLY. Raises
    :class:`InputError` (one line, naming the file) when any of it is missing.
    """
    from .config import load_mission
    from .plan_file import PLAN_JSON, read_plan
    from simworld.synthetic import SyntheticScene, build_scene

    plan_dir = Path(plan_dir)
    plan_path = plan_dir / PLAN_JSON
    plan = read_plan(plan_dir)
    captures = captures_from_plan(plan, source=str(plan_path))
    mission = None
    mission_file = plan.mission_file
    if mission_file:
        mpath = Path(mission_file)
        if not mpath.is_absolute():
            mpath = plan_dir / mpath
        mission = load_mission(mpath) if mpath.exists() else None
        if mission is None:
            log.warning("mission file %s not found; using plan.json and defaults", mpath)
    camera = plan.camera or (mission.camera if mission else None)
    if camera is None:
        raise InputError("no camera: plan.json has no 'camera' block and no readable "
                         "mission_file", source=str(plan_path), key="camera")
    if gsd_cm is None:
        gsd_cm = mission.requirements.gsd_cm if mission else 2.0
    if scene_name:
        scene, source = build_scene(scene_name, scene_seed), f"embedded:{scene_name}:{scene_seed}"
    elif mission is not None and mission.scene.ground_truth is not None:
        scene, source = SyntheticScene.from_ply(mission.scene.ground_truth), \
            str(mission.scene.ground_truth)
    else:
        raise InputError("no ground truth: pass --scene NAME or set [scene] ground_truth in "
                         "the mission file", source=str(plan_path), key="scene")
    if int(scene.target_instance) < 0:
        raise InputError("ground-truth mesh names no target_instance", source=source)
    return PlanInput(plan_dir, captures, camera, scene, float(gsd_cm) / 100.0, source)


def evaluate_plan_dir(inp: PlanInput, options: SfmOptions = SfmOptions(),
                      gt: GroundTruthSurface | None = None, dense=True,
                      subsets: dict[str, list[str]] | None = None) -> dict:
    """Evaluate a plan directory; the work products end up in ``plan_dir/evaluation/``.

    They are built in a temporary folder beside it and moved into place only on success, so
    an interrupted run leaves the previous ``evaluation/`` (or none), never a half-written one.
    """
    import tempfile

    final = inp.plan_dir / "evaluation"
    tmp = Path(tempfile.mkdtemp(prefix=".evaluation.", dir=inp.plan_dir))
    try:
        record = evaluate_captures(inp.scene, inp.camera, inp.captures, tmp, inp.gsd_m,
                                   options, gt, dense, subsets)
        old = None
        if final.exists():
            old = final.with_name(tmp.name + ".old")
            final.rename(old)
        tmp.rename(final)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    record["plan_dir"] = str(inp.plan_dir.resolve())
    record["ground_truth"] = inp.scene_source
    record["work_dir"] = "evaluation"
    return record
