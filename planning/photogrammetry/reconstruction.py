"""A plan's photos → ENU-registered COLMAP models and dense points (what a flight delivers).

Paper §4.1.3: the planned photos are processed by photogrammetry software. Here that is the
shared COLMAP pipeline (:mod:`planning.photogrammetry.colmap`) followed by the CPU dense stereo of
:mod:`planning.photogrammetry.dense`; the synthetic world's evaluation (``simworld.evaluation``) renders the
photos and scores what this module returns against the ground truth.

:func:`reconstruct` — SIFT features, **sequential matching** of each photo with the next
``W`` in flight order (temporal neighbours only: consecutive photos must really match, as in the
paper, and as the planner's overlap graph :mod:`planning.plan.connectivity` predicts), incremental
mapping with the known, fixed intrinsics; optionally the planned positions then go in as pose
priors, **spatial matches** are added to the same database and the mapping is run again, so
both registrations can be reported. Every model is registered to ENU by a similarity from its
camera centres to the planned positions (:func:`planning.photogrammetry.colmap.similarity_to_positions`).

:func:`dense_all` — dense MVS of every model's photos with that model's SfM poses (never the
planned or true ones), one depth map per photo.
"""

from __future__ import annotations

import logging
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..camera import CameraIntrinsics
from ..errors import InputError
from . import colmap
from .colmap import ColmapOptions, SparseModel

log = logging.getLogger(__name__)

# Similarity registration to ENU: RANSAC inlier threshold on camera centres (metres). The
# positions are exact in simulation; 0.5 m leaves room for a poorly conditioned SfM model.
ALIGN_MAX_ERROR_M = 0.5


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
        """Captures of poses in flight order ((n, 3) ENU m, (n,) yaw and pitch deg), named
        ``img_0000.png``, ``img_0001.png``, ... (sorted = flight order); ValueError when the
        lengths differ."""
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
    from ..plan_file import as_plan

    pos, yaw, pitch = as_plan(plan, source).captures()
    if not len(pos):
        raise InputError("the plan has no capture waypoints; nothing to reconstruct",
                         source=source, key="waypoints")
    return Captures.from_arrays(pos, yaw, pitch)


# ------------------------------------------------------------------------------- options
# The shared pipeline's options for a plan's photos, and why each differs from COLMAP's:
PLAN_COLMAP = ColmapOptions(
    # Sized for 150 photos of 750×500 px on 2 cores (COLMAP: 8192).
    max_features=4096,
    # Fragments of 3 photos are reported as models (COLMAP: 10): the number of models is what
    # the evaluation measures, a 5-photo fragment is a failure to report, not to hide.
    min_model_size=3,
    # With only temporal neighbours matched, a new photo often shares few 3-view tracks with
    # the model (orbits turning round a corner): keeping two-view tracks and accepting 15
    # 2D-3D inliers (COLMAP: 30) keeps such sequences in one piece; intrinsics are fixed, so a
    # 15-inlier P3P pose is still well determined, and the ENU registration RMSE checks it.
    keep_two_view_tracks=True,
    abs_pose_min_inliers=15)


@dataclass(frozen=True)
class ReconstructionOptions:
    """How a plan's photos are matched; ``colmap`` the shared pipeline's knobs."""

    # After the sequential run, add GPS-prior spatial matches to the same database and map
    # again: both registrations are reported (issue 15); scores use the sequential one.
    spatial: bool = True
    sequential_overlap: int = 10          # temporal neighbours matched per image (window W)
    spatial_max_neighbors: int = 10
    spatial_max_distance_m: float = 20.0
    # Planned positions are exact in simulation; 0.5 m as the pose priors' sigma (spatial
    # matching reads only the positions; BA does not use them here).
    prior_sigma_m: float = 0.5
    colmap: ColmapOptions = PLAN_COLMAP


# ------------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class SfmModel:
    """One reconstructed model, registered to ENU.

    ``image_names`` registered images; ``points_enu`` (p, 3) metres; ``point_errors_px`` (p,)
    mean reprojection error per point; ``centres_enu`` (r, 3) registered camera centres;
    ``alignment_rmse_m`` RMS distance of those centres to the planned positions;
    ``scale`` of the similarity (model units → metres); ``sparse`` the same model as arrays
    with poses and point tracks (what dense stereo needs).
    """

    image_names: tuple[str, ...]
    points_enu: np.ndarray
    point_errors_px: np.ndarray
    centres_enu: np.ndarray
    alignment_rmse_m: float
    scale: float
    num_observations: int
    sparse: SparseModel | None = None


@dataclass(frozen=True, eq=False)
class SfmResult:
    """COLMAP SfM of one set of captures (:func:`reconstruct`): the ENU-registered ``models``,
    largest first; ``num_images`` given; ``unaligned_models`` models that could not be
    registered to the planned positions (left out); ``timings_s`` per step;
    ``spatial`` the same with spatial matches added, when asked for."""

    models: tuple[SfmModel, ...]
    num_images: int
    unaligned_models: int
    timings_s: dict[str, float] = field(default_factory=dict)
    spatial: "SfmResult | None" = None    # the same database with spatial matches added

    @property
    def registered_names(self) -> set[str]:
        """Names of the images registered in any model."""
        return {n for m in self.models for n in m.image_names}

    @property
    def points_enu(self) -> np.ndarray:
        """(p, 3) sparse points of all models, ENU metres."""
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
        """The SfM figures of an evaluation: images, registered (count and fractions, all and
        largest model), models, unaligned models, mean reprojection error (px), worst alignment
        RMSE (m), points."""
        largest = max((len(m.image_names) for m in self.models), default=0)
        rmse = [m.alignment_rmse_m for m in self.models]
        return {"images": self.num_images, "registered": len(self.registered_names),
                "registered_fraction": len(self.registered_names) / max(self.num_images, 1),
                "registered_fraction_largest": largest / max(self.num_images, 1),
                "models": len(self.models), "unaligned_models": self.unaligned_models,
                "mean_reprojection_error_px": self.mean_reprojection_error_px,
                "alignment_rmse_m": max(rmse) if rmse else None,
                "points": int(sum(len(m.points_enu) for m in self.models))}

    def registration(self) -> dict:
        """The registration figures of ``summary`` (what evaluation.json reports per mapping)."""
        s = self.summary()
        return {k: s[k] for k in ("images", "registered", "registered_fraction",
                                  "registered_fraction_largest", "models", "points")}


# ------------------------------------------------------------------------------- SfM
def _register_model(rec, captures: Captures) -> SfmModel | None:
    """Similarity-register one pycolmap Reconstruction to ENU (in place); None when it
    cannot be."""
    index = {n: i for i, n in enumerate(captures.names)}
    by_name = {rec.images[i].name: rec.images[i] for i in rec.reg_image_ids()}
    names = sorted(n for n in by_name if n in index)
    if len(names) < 3:
        return None
    planned = captures.positions_enu[[index[n] for n in names]]
    found = colmap.similarity_to_positions(
        np.array([by_name[n].projection_center() for n in names]), planned, ALIGN_MAX_ERROR_M)
    if found is None:
        return None
    sim, _ = found
    rec.transform(sim)
    by_name = {rec.images[i].name: rec.images[i] for i in rec.reg_image_ids()}
    centres = np.array([by_name[n].projection_center() for n in names])
    rmse = float(np.sqrt(np.mean(np.sum((centres - planned) ** 2, axis=1))))
    pts = rec.points3D
    xyz = np.array([p.xyz for p in pts.values()]).reshape(-1, 3)
    err = np.array([p.error for p in pts.values()], float)
    return SfmModel(tuple(names), xyz, err, centres, rmse, float(sim.scale),
                    int(rec.compute_num_observations()),
                    colmap.to_sparse(rec, list(captures.names)))


def _map(db_path: Path, image_dir: Path, out_dir: Path, captures: Captures,
         options: ColmapOptions, timings: dict, key: str) -> SfmResult:
    """Incremental mapping of the matches in ``db_path``; models ENU-registered, written to
    ``out_dir/<k>/`` (COLMAP binary) largest first."""
    t0 = time.perf_counter()
    recs = colmap.incremental_mapping(db_path, image_dir,
                                      out_dir.with_name(out_dir.name + "_raw"), options)
    timings[key] = time.perf_counter() - t0
    models, unaligned = [], 0
    for rec in recs:
        m = _register_model(rec, captures)
        if m is None:
            unaligned += 1
            continue
        models.append((m, rec))
    models.sort(key=lambda mr: -len(mr[0].image_names))
    shutil.rmtree(out_dir, ignore_errors=True)
    for k, (_, rec) in enumerate(models):
        d = out_dir / str(k)
        d.mkdir(parents=True)
        rec.write(str(d))
    res = SfmResult(tuple(m for m, _ in models), len(captures), unaligned)
    log.info("SfM (%s): %d/%d images registered in %d model(s), %d points", out_dir.name,
             len(res.registered_names), len(captures), len(res.models), len(res.points_enu))
    return res


def reconstruct(image_dir: Path, captures: Captures, camera: CameraIntrinsics, work_dir: Path,
                options: ReconstructionOptions = ReconstructionOptions()) -> SfmResult:
    """COLMAP SfM of ``captures.names`` in ``image_dir``; models registered to ENU.

    Writes ``work_dir/database.db`` and ``work_dir/sparse/<k>/`` (the ENU-registered models,
    COLMAP binary format) of the sequential matches; with ``options.spatial`` also
    ``work_dir/sparse_spatial/<k>/`` of the sequential + spatial matches (``result.spatial``).
    """
    work_dir = Path(work_dir)
    opts = options.colmap
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    db_path = colmap.new_database(work_dir, opts)
    colmap.extract_features(db_path, image_dir, list(captures.names), camera, opts)
    timings["features"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    colmap.match_sequential(db_path, options.sequential_overlap, opts)
    timings["matching"] = time.perf_counter() - t0
    result = _map(db_path, image_dir, work_dir / "sparse", captures, opts, timings, "mapping")
    spatial = None
    if options.spatial:
        t0 = time.perf_counter()
        colmap.write_pose_priors(db_path, dict(zip(captures.names, captures.positions_enu)),
                                 options.prior_sigma_m)
        colmap.match_spatial(db_path, options.spatial_max_neighbors,
                             options.spatial_max_distance_m, opts)
        timings["matching_spatial"] = time.perf_counter() - t0
        spatial = _map(db_path, image_dir, work_dir / "sparse_spatial", captures, opts,
                       timings, "mapping_spatial")
    return SfmResult(result.models, result.num_images, result.unaligned_models, timings,
                     spatial)


# ------------------------------------------------------------------------------- dense
def dense_points(model: SfmModel, image_dir: Path, camera: CameraIntrinsics,
                 options=None, names: list[str] | None = None):
    """Dense MVS (:mod:`planning.photogrammetry.dense`) of one ENU-registered model's photos (or of the
    subset ``names`` of them, neighbours chosen within the subset). Returns a DenseResult."""
    from PIL import Image

    from . import dense as D

    options = options or D.DenseOptions()
    sp = model.sparse
    wanted = None if names is None else set(names)
    keep = [i for i, n in enumerate(sp.image_names) if wanted is None or n in wanted]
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


def dense_all(sfm: SfmResult, image_dir: Path, camera: CameraIntrinsics, options,
              names: list[str] | None = None) -> tuple[np.ndarray, dict]:
    """Dense points (k, 3) ENU of every model (each with its own poses), merged, and the
    summed statistics."""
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
