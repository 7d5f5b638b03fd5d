"""The one COLMAP pipeline (pycolmap, CPU): photos of a known camera → sparse models in ENU.

Two callers reconstruct photos, for different purposes, with the same stages:

- :mod:`planning.proxy.sfm` — exploration photos → coarse proxy (paper §3.2): GPS-neighbour
  (spatial) matching, GPS priors in bundle adjustment, one model, registered with the noisy
  GPS fixes and levelled with the gimbal's recorded axes;
- :mod:`planning.photogrammetry.reconstruction` — a plan's photos → the models its evaluation scores (paper
  §4.1.3): sequential matching in flight order (then, again, with spatial matches added),
  every model kept and registered with the planned positions.

Each stage is one function here; a caller runs them in order and sets the knobs of
:class:`ColmapOptions` that it changes (its own options class says which and why):

1. :func:`new_database` — a fresh COLMAP database in a work folder (global seed set);
2. :func:`extract_features` — SIFT on the CPU, the known intrinsics as one PINHOLE camera
   (fx = fy, principal point at the centre: our :class:`planning.camera.CameraIntrinsics`);
3. :func:`write_pose_priors` — positions in the mission ENU frame as Cartesian priors (what
   spatial matching and, if asked, bundle adjustment read);
4. :func:`match_sequential` / :func:`match_spatial` — pairs by flight order or by position,
   geometrically verified with a seeded RANSAC;
5. :func:`incremental_mapping` — COLMAP's incremental mapper with the intrinsics held fixed;
6. :func:`to_sparse` and :func:`register_to_enu` / :func:`similarity_to_positions` — a model
   as arrays, moved into ENU by a robust similarity from its camera centres to the known
   positions.

Defaults are COLMAP's own except where a comment says otherwise; only this module imports
pycolmap (lazily: the import is heavy and only reconstruction needs it).
"""

from __future__ import annotations

import logging
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..camera import CameraIntrinsics
from ..errors import InputError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ColmapOptions:
    """Knobs of one COLMAP run (defaults: COLMAP's, except ``peak_threshold``)."""

    # SIFT: features kept per image; first octave -1 upsamples the image 2x (COLMAP's default:
    # features at the finest scale, 4x the extraction time of octave 0).
    max_features: int = 8192
    first_octave: int = -1
    # Contrast threshold. COLMAP: 0.02 / 3 octave levels = 0.0067; ours is lower for both
    # callers: rendered façades are low-contrast and exploration photos darkest in the shadows;
    # 0.004 gives 2-3x the features at ~1.5x the extraction and matching time.
    peak_threshold: float = 0.004
    # Mapping: smallest model reported; whether the mapper starts new models when one stops
    # growing; triangulation angle of the initial pair (degrees); 2D-3D inliers needed to
    # register a photo; whether tracks seen by two photos only are triangulated.
    min_model_size: int = 10
    multiple_models: bool = True
    init_min_tri_angle_deg: float = 16.0
    abs_pose_min_inliers: int = 30
    keep_two_view_tracks: bool = False
    # Pose priors (the positions) as a soft constraint in bundle adjustment, with this
    # standard deviation per axis (metres).
    prior_position_in_ba: bool = False
    prior_sigma_m: float = 0.5
    num_threads: int = -1               # -1: all cores
    seed: int = 0                       # COLMAP's global PRNG, RANSAC and mapper seeds


def _pycolmap():
    import pycolmap  # heavy import; only reconstruction needs it
    return pycolmap


def quiet() -> None:
    """Keep COLMAP's log (glog) off the operator's terminal unless debug logging is on.

    COLMAP writes INFO lines per image to stderr, and an ERROR line ("Failed to create any
    sparse model") where our own InputError then says what failed and why (gcs -v shows all).
    """
    _pycolmap().logging.minloglevel = 0 if log.isEnabledFor(logging.DEBUG) else 3


# ------------------------------------------------------------------------------- 1-3 database
def new_database(work_dir: str | Path, options: ColmapOptions = ColmapOptions()) -> Path:
    """``work_dir/database.db``, deleted if present; COLMAP's global seed set."""
    pycolmap = _pycolmap()
    quiet()
    work = Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    db_path = work / "database.db"
    if db_path.exists():
        db_path.unlink()
    pycolmap.set_random_seed(options.seed)
    return db_path


def extract_features(db_path: Path, image_dir: str | Path, names: list[str],
                     camera: CameraIntrinsics, options: ColmapOptions = ColmapOptions()) -> int:
    """SIFT features of ``names`` (files in ``image_dir``) into the database, all photos sharing
    one fixed PINHOLE camera. Returns the mean keypoints per image. Raises
    :class:`InputError` naming the folder when COLMAP cannot read some of the photos."""
    pycolmap = _pycolmap()
    K = camera.K
    reader = pycolmap.ImageReaderOptions(
        camera_model="PINHOLE", camera_params=f"{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}")
    extraction = pycolmap.FeatureExtractionOptions(num_threads=options.num_threads)
    extraction.sift.max_num_features = options.max_features
    extraction.sift.first_octave = options.first_octave
    extraction.sift.peak_threshold = options.peak_threshold
    pycolmap.extract_features(db_path, image_dir, image_names=list(names),
                              camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                              extraction_options=extraction, device=pycolmap.Device.cpu)
    db = pycolmap.Database.open(str(db_path))
    try:
        read = {im.name for im in db.read_all_images()}
        n_keypoints = db.num_keypoints()
    finally:
        db.close()
    if len(read) < len(names):
        missing = sorted(set(names) - read)
        raise InputError(f"COLMAP could not read {len(missing)} image(s): "
                         f"{', '.join(missing[:5])}", source=str(image_dir))
    per_image = n_keypoints / max(len(read), 1)
    log.info("SIFT: %d images, %.0f keypoints per image", len(read), per_image)
    return int(round(per_image))


def write_pose_priors(db_path: Path, positions_enu_by_name: dict[str, np.ndarray],
                      sigma_m: float) -> None:
    """Each photo's position (metres, mission ENU) as a Cartesian pose prior with standard
    deviation ``sigma_m`` per axis. A prior COLMAP read from the photo's EXIF (WGS84) is
    replaced: ours is the same position, metric, so matching distances and the BA prior are in
    metres."""
    pycolmap = _pycolmap()
    db = pycolmap.Database.open(str(db_path))
    try:
        existing = {p.corr_data_id.id: p for p in db.read_all_pose_priors()}
        for im in db.read_all_images():
            if im.name not in positions_enu_by_name:
                continue
            prior = existing.get(im.image_id)
            new = prior is None
            if new:
                prior = pycolmap.PosePrior()
                prior.corr_data_id = im.data_id
            prior.position = np.asarray(positions_enu_by_name[im.name], np.float64)
            prior.coordinate_system = pycolmap.PosePriorCoordinateSystem.CARTESIAN
            prior.position_covariance = np.eye(3) * sigma_m ** 2
            if new:
                db.write_pose_prior(prior)
            else:
                db.update_pose_prior(prior)
    finally:
        db.close()


# ------------------------------------------------------------------------------- 4 matching
def _verification(options: ColmapOptions):
    v = _pycolmap().TwoViewGeometryOptions()
    v.ransac.random_seed = options.seed
    return v


def match_sequential(db_path: Path, overlap: int, options: ColmapOptions = ColmapOptions()
                     ) -> None:
    """Match each photo with the next ``overlap`` in name order (= flight order): a plan's
    sequence must really chain. Plain window (no quadratic overlap, no loop detection)."""
    pycolmap = _pycolmap()
    pairing = pycolmap.SequentialPairingOptions(overlap=int(overlap), quadratic_overlap=False)
    pycolmap.match_sequential(db_path, matching_options=pycolmap.FeatureMatchingOptions(
                                  num_threads=options.num_threads),
                              pairing_options=pairing,
                              verification_options=_verification(options),
                              device=pycolmap.Device.cpu)


def match_spatial(db_path: Path, max_neighbors: int, max_distance_m: float,
                  options: ColmapOptions = ColmapOptions()) -> None:
    """Match each photo with its ``max_neighbors`` nearest by pose-prior position (3D, not
    COLMAP's default 2D) within ``max_distance_m``; needs :func:`write_pose_priors` first."""
    pycolmap = _pycolmap()
    pairing = pycolmap.SpatialPairingOptions(ignore_z=False, max_num_neighbors=max_neighbors,
                                             max_distance=max_distance_m,
                                             num_threads=options.num_threads)
    pycolmap.match_spatial(db_path, matching_options=pycolmap.FeatureMatchingOptions(
                               num_threads=options.num_threads),
                           pairing_options=pairing, verification_options=_verification(options),
                           device=pycolmap.Device.cpu)


# ------------------------------------------------------------------------------- 5 mapping
def incremental_mapping(db_path: Path, image_dir: str | Path, out_dir: str | Path,
                        options: ColmapOptions = ColmapOptions()) -> list:
    """COLMAP's incremental mapper on the database's verified matches, intrinsics fixed.

    Returns the pycolmap Reconstructions, most registered photos first. COLMAP's own files
    (written under ``out_dir``) are removed: callers write what they keep.
    """
    pycolmap = _pycolmap()
    m = pycolmap.IncrementalPipelineOptions()
    m.num_threads = options.num_threads
    m.random_seed = options.seed
    m.multiple_models = options.multiple_models
    m.min_model_size = options.min_model_size
    m.ba_refine_focal_length = False
    m.ba_refine_principal_point = False
    m.ba_refine_extra_params = False
    m.use_prior_position = options.prior_position_in_ba
    m.mapper.init_min_tri_angle = options.init_min_tri_angle_deg
    m.mapper.abs_pose_refine_focal_length = False
    m.mapper.abs_pose_refine_extra_params = False
    m.mapper.abs_pose_min_num_inliers = options.abs_pose_min_inliers
    m.triangulation.ignore_two_view_tracks = not options.keep_two_view_tracks
    out = Path(out_dir)
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    try:
        recs = pycolmap.incremental_mapping(db_path, image_dir, out, options=m)
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return sorted(recs.values(), key=lambda r: -r.num_reg_images())


# ------------------------------------------------------------------------------- 6 arrays, ENU
@dataclass(frozen=True, eq=False)
class SparseModel:
    """A registered SfM model as arrays (in the mission ENU frame once registered).

    ``image_names`` (k,) registered images; ``centres_enu`` (k, 3) and
    ``R_world_from_camera`` (k, 3, 3) their poses (OpenCV camera axes, columns in ENU);
    ``points_enu`` (n, 3), ``colors`` (n, 3) uint8, ``errors_px`` (n,) mean reprojection error;
    ``track_indptr`` (n+1,), ``track_images`` (m,) CSR of the images (indices into
    ``image_names``) observing each point; ``input_names`` every image given to SfM;
    ``registration_rms_m`` RMS distance of the registered centres to the known positions.
    """

    image_names: tuple[str, ...]
    centres_enu: np.ndarray
    R_world_from_camera: np.ndarray
    points_enu: np.ndarray
    colors: np.ndarray
    errors_px: np.ndarray
    track_indptr: np.ndarray
    track_images: np.ndarray
    input_names: tuple[str, ...]
    registration_rms_m: float

    def track_lengths(self) -> np.ndarray:
        """(n,) number of images observing each point."""
        return np.diff(self.track_indptr)


def to_sparse(rec, input_names: list[str]) -> SparseModel:
    """pycolmap Reconstruction -> SparseModel (in the reconstruction's own frame)."""
    reg = sorted((im for im in rec.images.values() if im.has_pose), key=lambda im: im.name)
    index = {im.image_id: i for i, im in enumerate(reg)}
    centres = np.array([im.projection_center() for im in reg]).reshape(-1, 3)
    R = np.array([im.cam_from_world().rotation.matrix().T for im in reg]).reshape(-1, 3, 3)
    pts, cols, errs, indptr, tracks = [], [], [], [0], []
    for p in rec.points3D.values():
        ids = sorted({index[e.image_id] for e in p.track.elements if e.image_id in index})
        if not ids:
            continue
        pts.append(p.xyz)
        cols.append(p.color)
        errs.append(p.error)
        tracks.extend(ids)
        indptr.append(len(tracks))
    return SparseModel(image_names=tuple(im.name for im in reg), centres_enu=centres,
                       R_world_from_camera=R, points_enu=np.array(pts, float).reshape(-1, 3),
                       colors=np.array(cols, np.uint8).reshape(-1, 3),
                       errors_px=np.array(errs, float), track_indptr=np.array(indptr, np.int64),
                       track_images=np.array(tracks, np.int64),
                       input_names=tuple(input_names), registration_rms_m=float("nan"))


def similarity_to_positions(centres: np.ndarray, positions_enu: np.ndarray, inlier_m: float,
                            seed: int = 0):
    """Robust similarity ``tgt_from_src`` mapping camera ``centres`` (k, 3, model frame) onto
    ``positions_enu`` (k, 3): pycolmap's LO-RANSAC Sim3 with inlier threshold ``inlier_m``
    (so one bad GPS fix cannot tilt a model). Returns ``(Sim3d, inlier_mask (k,))`` or None
    when fewer than 3 centres agree."""
    pycolmap = _pycolmap()
    src = np.asarray(centres, np.float64).reshape(-1, 3)
    tgt = np.asarray(positions_enu, np.float64).reshape(-1, 3)
    if len(src) < 3:
        return None
    ransac = pycolmap.RANSACOptions()
    ransac.max_error = float(inlier_m)
    ransac.random_seed = seed
    est = pycolmap.estimate_sim3d_robust(src, tgt, ransac)
    if est is None or int(est["num_inliers"]) < 3:
        return None
    return est["tgt_from_src"], np.asarray(est["inlier_mask"], bool)


def register_to_enu(model: SparseModel, positions_enu_by_name: dict[str, np.ndarray],
                    axes_enu_by_name: dict[str, np.ndarray] | None = None,
                    inlier_m: float = 5.0) -> SparseModel:
    """Move the model into ENU with :func:`similarity_to_positions` (RMS over the inliers
    recorded). Raises :class:`InputError` when fewer than 3 cameras agree.

    GPS noise tilts a narrow block (two flight lines 10 m apart, 1 m of height noise: a few
    degrees). When the photos' optical axes are known (a stabilised gimbal records pitch and
    yaw to a fraction of a degree), the model is then levelled: rotated about the centroid of
    its cameras so that their mean optical axis matches the recorded mean axis.
    """
    gps = np.array([positions_enu_by_name[n] for n in model.image_names],
                   float).reshape(-1, 3)
    found = similarity_to_positions(model.centres_enu, gps, inlier_m)
    if found is None:
        raise InputError(f"cannot register the SfM model to the GPS positions: fewer than 3 of "
                         f"{len(gps)} registered cameras agree with their GPS fix within "
                         f"{inlier_m} m; check the photos' GPS positions")
    sim, keep = found
    M = np.asarray(sim.matrix())
    s = float(sim.scale)
    R, t = M[:, :3] / s, M[:, 3]
    if axes_enu_by_name is not None:
        rec = np.array([axes_enu_by_name.get(n, np.full(3, np.nan)) for n in model.image_names])
        known = np.isfinite(rec).all(axis=1)
        if known.sum() >= 3:
            axes = (R @ model.R_world_from_camera[known])[:, :, 2]
            Q = _rotation_between(axes.mean(axis=0), rec[known].mean(axis=0))
            c = (s * model.centres_enu[keep] @ R.T + t).mean(axis=0)
            # x -> Q (x - c) + c after the similarity.
            R, t = Q @ R, Q @ (t - c) + c
            log.info("levelled the model by %.2f deg with the recorded camera axes",
                     np.degrees(np.arccos(np.clip((np.trace(Q) - 1) / 2, -1, 1))))
    centres = s * model.centres_enu @ R.T + t
    rms = float(np.sqrt(np.mean(np.sum((centres - gps)**2, axis=1)[keep])))
    log.info("registration to known positions: scale %.4f, RMS %.3f m over %d of %d images",
             s, rms, keep.sum(), len(keep))
    return SparseModel(image_names=model.image_names, centres_enu=centres,
                       R_world_from_camera=R @ model.R_world_from_camera,
                       points_enu=s * model.points_enu @ R.T + t, colors=model.colors,
                       errors_px=model.errors_px, track_indptr=model.track_indptr,
                       track_images=model.track_images, input_names=model.input_names,
                       registration_rms_m=rms)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation (3, 3) taking direction ``a`` to direction ``b`` (Rodrigues)."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3)      # parallel (anti-parallel cannot come from a small tilt)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)
