"""Reconstruction evaluation in the synthetic world: render a plan's photos, reconstruct, score.

Paper §4.1.3 / Table 3: images rendered at the planned viewpoints are processed by
photogrammetry software and the resulting point cloud is compared with the ground-truth model.
This module is the synthetic world's half of that experiment; the photogrammetry itself is the
planning side's (:mod:`planning.photogrammetry.reconstruction`: the shared COLMAP pipeline, sequential and
spatial matching, CPU dense stereo), which sees only the rendered RGB photos:

1. :func:`render_captures` renders every capture viewpoint with the scene renderer (textured
   and lit; no GT depth or labels go further);
2. :func:`planning.photogrammetry.reconstruction.reconstruct` and :func:`planning.photogrammetry.reconstruction.dense_all`
   turn the photos into ENU-registered models and dense points;
3. :func:`score_points` — the protocol of the paper and of Tanks and Temples:
   precision(d) = share of reconstructed target points within d of the GT surface,
   completeness(d) = share of visible GT surface samples within d of a reconstructed target
   point, F = 2PC / (P + C), for d = 5 and 10 cm; density = share of reconstructed target points
   whose nearest neighbour is closer than GSD and 1.5·GSD. ``points_kind`` says whether the
   dense points or the sparse SfM points were scored. Beside it, the **normal-aware
   completeness** (issue 15, :func:`normal_aware_completeness`): a GT sample counts only if a
   reconstructed target point within d lies on a surface whose normal (estimated on the
   reconstructed cloud) is within 45° of the sample's. Plain completeness lets wall points near
   the eaves "complete" the eaves' undersides and roof edges a few centimetres away, which
   favours dense wall-heavy clouds (the orbit baselines); the normal-aware figure does not.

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
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d

from planning.camera import CameraIntrinsics
from planning.errors import InputError
from planning.photogrammetry.reconstruction import (Captures, ReconstructionOptions, captures_from_plan,
                                     dense_all, reconstruct)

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
POINTS_KIND = "sparse"
# Normal-aware completeness: largest angle between a GT sample's normal and the estimated normal
# of the reconstructed point that completes it (unsigned: PCA normals have no side), and the
# neighbourhood of the normal estimate (open3d's hybrid search: within the radius, at most
# max_nn neighbours). 10 cm is the coarser threshold: a plane's points are 1-2 cm apart in the
# dense clouds, so ~30 neighbours span a few centimetres and the normal bends only that close
# to an edge.
NORMAL_MAX_ANGLE_DEG = 45.0
NORMAL_RADIUS_M = 0.10
NORMAL_MAX_NN = 30
# GT sample normals are grouped by direction (rounded to this) so each group is matched against
# the reconstructed points whose normals agree with it in one nearest-neighbour query.
_NORMAL_GROUP_DECIMALS = 2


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


def estimate_normals(points_enu: np.ndarray, radius_m: float = NORMAL_RADIUS_M,
                     max_nn: int = NORMAL_MAX_NN) -> np.ndarray:
    """(k, 3) unit normals of a point cloud (open3d's PCA of each point's neighbourhood;
    sign arbitrary); zeros where a point has fewer than 3 neighbours."""
    p = np.asarray(points_enu, dtype=np.float64).reshape(-1, 3)
    if len(p) < 3:
        return np.zeros_like(p)
    cloud = _cloud(p)
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius_m, max_nn=max_nn))
    return np.asarray(cloud.normals)


def normal_aware_completeness(points_enu: np.ndarray, normals: np.ndarray,
                              gt: GroundTruthSurface,
                              thresholds_m: tuple[float, ...] = THRESHOLDS_M,
                              max_angle_deg: float = NORMAL_MAX_ANGLE_DEG) -> dict[str, float]:
    """Share of the GT samples with a reconstructed point within d whose normal agrees with the
    sample's within ``max_angle_deg`` (either sign), per threshold ("5cm", "10cm").

    ``points_enu`` (k, 3) the reconstructed target points, ``normals`` (k, 3) their estimated
    unit normals (:func:`estimate_normals`). Exact for each group of GT samples sharing a normal
    direction (rounded to ``_NORMAL_GROUP_DECIMALS``): the distance to the nearest agreeing point.
    """
    p = np.asarray(points_enu, dtype=np.float64).reshape(-1, 3)
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    k = len(gt.points_enu)
    dist = np.full(k, np.inf)
    if len(p) and k:
        g = np.asarray(gt.normals, dtype=np.float64)
        # One sign per direction (n and -n agree with the same points).
        flip = (g[:, 2] < 0) | ((g[:, 2] == 0) & ((g[:, 1] < 0) | ((g[:, 1] == 0) & (g[:, 0] < 0))))
        g = np.where(flip[:, None], -g, g)
        keys, group = np.unique(np.round(g, _NORMAL_GROUP_DECIMALS), axis=0, return_inverse=True)
        group = group.reshape(-1)
        cos_min = np.cos(np.radians(max_angle_deg))
        # Each group's sample indices, ascending (one stable sort, not a scan per group).
        by_group = np.split(np.argsort(group, kind="stable"),
                            np.cumsum(np.bincount(group, minlength=len(keys)))[:-1])
        for members in by_group:
            direction = g[members].mean(axis=0)
            direction /= np.linalg.norm(direction)
            agree = np.abs(n @ direction) >= cos_min
            if agree.any():
                dist[members] = cloud_to_cloud_distance(gt.points_enu[members], p[agree])
    return {_cm(d): float(np.mean(dist <= d)) if k else 0.0 for d in thresholds_m}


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
    completeness_normal: dict[str, float]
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
    comp_normal = normal_aware_completeness(tp, estimate_normals(tp), gt, thresholds_m)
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
                       completeness_normal=comp_normal, f_score=fs, density=density, gsd_m=float(gsd_m),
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


def photos_seeing(gt: GroundTruthSurface, scene, camera: CameraIntrinsics, captures: Captures,
                  max_angle_deg: float = 80.0) -> np.ndarray:
    """(k,) number of photos that see each visible GT sample: inside the frame, in front of
    the face (viewing angle to the normal at most ``max_angle_deg``) and unoccluded (a ray from
    the sample toward the camera reaches it). A sample seen by fewer than two photos cannot be
    triangulated by any stereo, so the share seen by ≥ 2 is the ceiling of completeness for
    the plan's photos (at the GT's own resolution: a sample 2 px wide counts as seen)."""
    from planning.camera import in_frustum

    pts, nrm = gt.points_enu, gt.normals
    counts = np.zeros(len(pts), np.int32)
    origins = pts + RAY_OFFSET_M * nrm
    rc = scene.raycasting_scene()
    cos_min = np.cos(np.radians(max_angle_deg))
    for p, yaw, pitch in zip(captures.positions_enu, captures.yaw_deg, captures.pitch_deg):
        d = p - origins
        dist = np.linalg.norm(d, axis=1)
        d /= np.maximum(dist, 1e-9)[:, None]
        sel = np.flatnonzero(in_frustum(pts, p, float(yaw), float(pitch), camera)
                             & (np.einsum("ij,ij->i", d, nrm) >= cos_min))
        if len(sel) == 0:
            continue
        rays = np.hstack([origins[sel], d[sel]]).astype(np.float32)
        t = rc.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        counts[sel[~(t < dist[sel] - 0.05)]] += 1
    return counts


def coverage_ceiling(counts: np.ndarray, gt: GroundTruthSurface) -> dict:
    """Share of the visible GT samples (all, and per orientation class) seen by ≥ 1 and ≥ 2
    photos (:func:`photos_seeing`)."""
    nz = gt.normals[:, 2]
    out = {"all": {"seen_1": float(np.mean(counts >= 1)), "seen_2": float(np.mean(counts >= 2))}}
    for name, (lo, hi) in SURFACE_CLASSES.items():
        m = (nz >= lo) & (nz < hi)
        out[name] = {"seen_1": float(np.mean(counts[m] >= 1)) if m.any() else 0.0,
                     "seen_2": float(np.mean(counts[m] >= 2)) if m.any() else 0.0}
    return out


# ------------------------------------------------------------------------------- end to end
def render_captures(scene, camera: CameraIntrinsics, captures: Captures, image_dir: Path) -> None:
    """Render every capture to ``image_dir/<name>`` (PNG, lossless): the only images SfM sees."""
    from PIL import Image

    from .render import render_poses

    image_dir = Path(image_dir)
    image_dir.mkdir(parents=True, exist_ok=True)
    names = list(captures.names)

    def save(i, res):
        Image.fromarray(res.rgb).save(image_dir / names[i])
    for _ in render_poses(scene, camera, zip(captures.positions_enu, captures.yaw_deg,
                                             captures.pitch_deg), then=save):
        pass


def captures_from_photos(photo_dir: str | Path, frame) -> tuple[Captures, CameraIntrinsics | None]:
    """The photos a flight produced (``*.jpg`` with their pose as flown: EXIF GPS and the
    sidecar's or the drone's XMP attitude), in file order (the camera numbers its photos in
    flight order), and the camera their sidecars name (None: none named). InputError naming
    the folder or the photo when there are none or one has no attitude."""
    from planning.proxy.photos import read_pose

    files = sorted(p for p in Path(photo_dir).glob("*") if p.suffix.lower() in (".jpg", ".jpeg"))
    if not files:
        raise InputError("no photos (*.jpg) to evaluate", source=str(photo_dir))
    poses = [read_pose(p, frame) for p in files]
    bad = next((p for p in poses if p.yaw_deg is None or p.pitch_deg is None), None)
    if bad is not None:
        raise InputError("no camera attitude (yaw/pitch in a sidecar or the drone's XMP): the "
                         "evaluation needs where each photo looked", source=str(photo_dir / bad.name))
    cams = {p.camera for p in poses if p.camera is not None}
    if len(cams) > 1:
        raise InputError(f"photos from {len(cams)} different cameras; allowed: one",
                         source=str(photo_dir))
    return (Captures(tuple(p.name for p in poses), np.array([p.position_enu for p in poses]),
                     np.array([p.yaw_deg for p in poses]), np.array([p.pitch_deg for p in poses])),
            next(iter(cams), None))


def evaluate_captures(scene, camera: CameraIntrinsics, captures: Captures, work_dir: Path,
                      gsd_m: float, options: ReconstructionOptions = ReconstructionOptions(),
                      gt: GroundTruthSurface | None = None, dense=True,
                      subsets: dict[str, list[str]] | None = None,
                      photo_dir: Path | None = None) -> dict:
    """Render → reconstruct → (dense) → score one set of captures. Returns the record.

    ``work_dir`` receives ``images/``, ``database.db``, ``sparse/<k>/`` (ENU-registered COLMAP
    models of the sequential matches), ``sparse_spatial/<k>/`` and ``points_enu.ply`` (the
    scored points: dense when ``dense``, else sparse). ``dense`` is True (default options), a
    :class:`planning.photogrammetry.dense.DenseOptions`, or False. ``subsets`` name image subsets (e.g. equal
    image counts) whose dense points are scored too, with the same poses. ``photo_dir``: the
    photos are these files (``captures.names`` in it: a flight's photos, e.g. PX4's with the
    payload), not rendered at the captures' poses.
    """
    work_dir = Path(work_dir)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    t0 = time.perf_counter()
    if photo_dir is None:
        render_captures(scene, camera, captures, work_dir / "images")
    else:
        (work_dir / "images").mkdir(parents=True, exist_ok=True)
        for name in captures.names:
            shutil.copyfile(Path(photo_dir) / name, work_dir / "images" / name)
    t_render = time.perf_counter() - t0
    sfm = reconstruct(work_dir / "images", captures, camera, work_dir, options)
    t0 = time.perf_counter()
    if gt is None:
        gt = visible_target_surface(scene)
    sparse = sfm.points_enu
    sparse_scores = score_points(sparse, scene, gt, gsd_m, points_kind="sparse")
    timings = {"render": t_render, **sfm.timings_s, "score_sparse": time.perf_counter() - t0}
    record_dense, subset_scores, by_surface, ceiling = None, {}, None, None
    points, scores = sparse, sparse_scores
    if dense is not False:
        from planning.photogrammetry.dense import DenseOptions

        dopt = dense if isinstance(dense, DenseOptions) else DenseOptions()
        t0 = time.perf_counter()
        points, record_dense = dense_all(sfm, work_dir / "images", camera, dopt)
        timings["dense"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        scores = score_points(points, scene, gt, gsd_m, points_kind="dense")
        by_surface = completeness_by_surface(points, scene, gt)
        ceiling = coverage_ceiling(photos_seeing(gt, scene, camera, captures), gt)
        timings["score"] = time.perf_counter() - t0
        for key, names in (subsets or {}).items():
            t0 = time.perf_counter()
            sub, st = dense_all(sfm, work_dir / "images", camera, dopt, list(names))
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
    registration = {"sequential": sfm.registration()}
    if sfm.spatial is not None:
        registration["sequential+spatial"] = sfm.spatial.registration()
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
        rec["coverage_ceiling"] = ceiling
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
    photo_dir: Path | None = None    # the flight's photos (their own poses), not rendered ones


def load_plan_input(plan_dir: str | Path, scene_name: str | None = None, scene_seed: int = 0,
                    gsd_cm: float | None = None, photo_dir: str | Path | None = None) -> PlanInput:
    """Read ``plan_dir/plan.json`` and find camera, GSD and ground-truth scene.

    ``photo_dir``: evaluate the photos a flight produced there (poses as flown, from their
    EXIF and sidecars; :func:`captures_from_photos`) instead of rendering the plan's poses.

    Camera: the plan's ``camera`` block, else the mission's (a photo folder's own camera, from
    its sidecars, wins). GSD: ``gsd_cm``, else the
    mission's ``requirements.gsd_cm``, else 2 cm (the paper's). Ground truth: the embedded
    scene ``scene_name`` when given, else the mission's ``[scene] ground_truth`` PLY. Raises
    :class:`InputError` (one line, naming the file) when any of it is missing.
    """
    from planning.config import load_mission
    from planning.plan_file import PLAN_JSON, read_plan
    from .synthetic import SyntheticScene, build_scene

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
    if photo_dir is not None:
        photo_dir = Path(photo_dir)
        captures, own = captures_from_photos(photo_dir, plan.frame)
        camera = own or camera
    return PlanInput(plan_dir, captures, camera, scene, float(gsd_cm) / 100.0, source,
                     photo_dir)


def evaluate_plan_dir(inp: PlanInput, options: ReconstructionOptions = ReconstructionOptions(),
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
                                   options, gt, dense, subsets, inp.photo_dir)
        if inp.photo_dir is not None:
            record["photos"] = {"dir": str(inp.photo_dir), "images": len(inp.captures)}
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
