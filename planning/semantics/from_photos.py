"""Photos of an exploration flight → labelled proxy model (paper §3.2).

The operator's path: nadir photos with their GNSS positions (EXIF / sidecar,
:mod:`planning.proxy.photos`) → structure from motion (:mod:`planning.proxy.sfm`: registered to ENU by
the photos' positions, sparse points cleaned) → a height field densified from the sparse points
→ which photos see which proxy point → labels voted from per-photo segmentations
(:mod:`planning.semantics.voting`) → :class:`planning.proxy.model.ProxyModel`, written as the
proxy PLY contract plus a ``.views.npz`` sidecar.

:func:`build_proxy` is the I/O edge of that path (reads photos and label images, runs SfM in a
scratch folder); ``gcs proxy`` and the operator app call it. Bad photos fail before the
expensive SfM, with one line naming the file; :func:`write_proxy` writes both files or neither.
"""

from __future__ import annotations

import contextlib
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import labels as L
from ..camera import forward_from_yaw_pitch
from ..config import Mission
from ..errors import InputError
from ..proxy.model import ProxyModel

# Photos farther than this from the mission origin belong to another site (wrong mission?).
MAX_SITE_RADIUS_M = 5000.0


@dataclass(frozen=True, eq=False)
class ProxyResult:
    """What :func:`build_proxy` made: the labelled ``proxy``; per point the images that see it
    (``views``) and the winning label's share of the votes (``support``); ``arrays`` for the
    ``.views.npz`` sidecar; ``figures`` (counts, RMS, timings) for the report."""

    proxy: ProxyModel
    views: np.ndarray                # (n,) images seeing each point
    support: np.ndarray              # (n,) share of the winning label's votes
    arrays: dict                     # visibility and poses for the sidecar npz
    figures: dict                    # counts, RMS, timings


def segmentation_labeller() -> Callable[[np.ndarray], np.ndarray]:
    """The segmentation network's ``segment(rgb) -> labels`` (imported lazily: torch is heavy)."""
    from .segmentation import segment

    return segment


def build_proxy(image_dir: str | Path, mission: Mission, labels_from_render: bool = False,
                cell_m: float = 0.5, labeller: Callable[[np.ndarray], np.ndarray] | None = None,
                work_dir: str | Path | None = None, sfm_options=None,
                progress: Callable[[str], None] | None = None) -> ProxyResult:
    """Photos in ``image_dir`` → labelled proxy (see module docstring). ``sfm_options``:
    :class:`planning.proxy.sfm.SfmOptions` (default: its defaults). ``progress(stage)`` is called as
    each stage starts (``gcs app`` streams it to the page)."""
    from ..proxy import photos as I

    progress = progress or (lambda stage: None)

    t0 = time.perf_counter()
    image_dir = Path(image_dir)
    frame = mission.frame
    cam = mission.camera
    paths = I.list_images(image_dir)
    progress(f"reading {len(paths)} photos")
    if len(paths) < 3:
        raise InputError(f"{len(paths)} photo(s); structure from motion needs at least 3 "
                         "overlapping photos (an exploration flight gives 10-30)",
                         source=str(image_dir))
    poses, rgbs = [], {}
    for p in paths:
        rgb = I.load_rgb(p)
        I.check_camera(p, rgb.shape, cam, str(mission.path))
        pose = I.read_pose(p, frame)
        dist = float(np.linalg.norm(pose.position_enu[:2]))
        if dist > MAX_SITE_RADIUS_M:
            raise InputError(f"GPS position is {dist / 1000:.1f} km from the mission origin; "
                             f"allowed within {MAX_SITE_RADIUS_M / 1000:.0f} km (wrong mission "
                             "file or photos from another site?)", source=str(p))
        poses.append(pose)
        rgbs[p.name] = rgb
    # Label images first: a missing network or label file fails before the expensive SfM.
    progress("labels from the rendered label images" if labels_from_render
             else "segmenting the photos")
    if labels_from_render:
        label_images = {n: I.read_label_image(image_dir, n, rgbs[n].shape[:2]) for n in rgbs}
    else:
        seg = labeller or segmentation_labeller()
        label_images = {n: np.asarray(seg(rgb), dtype=np.uint8) for n, rgb in rgbs.items()}
    t_read = time.perf_counter()
    # pycolmap only now: bad photos are reported without waiting for it to load.
    from ..proxy import sfm
    from .voting import vote_labels

    names = [p.name for p in paths]
    gps = np.array([p.position_enu for p in poses])
    axes = np.array([forward_from_yaw_pitch(p.yaw_deg, p.pitch_deg)
                     if p.yaw_deg is not None and p.pitch_deg is not None else np.full(3, np.nan)
                     for p in poses])
    progress("structure from motion (pycolmap)")
    with (contextlib.nullcontext(work_dir) if work_dir is not None
          else tempfile.TemporaryDirectory(prefix="gcs-sfm-")) as work:
        model = sfm.run_sfm(image_dir, names, gps, cam, work, sfm_options or sfm.SfmOptions(),
                            axes_enu=axes)
    t_sfm = time.perf_counter()

    keep = sfm.clean_sparse(model)
    if keep.sum() < 20:
        raise InputError(f"structure from motion triangulated only {int(keep.sum())} reliable "
                         "points; the photos need texture and overlap", source=str(image_dir))
    progress("height field and visibility")
    hf = sfm.densify_height_field(model.points_enu[keep], model.colors[keep], cell_m=cell_m)
    points, colors = hf.nodes()
    indptr, cams = sfm.visibility(points, model.centres_enu, model.R_world_from_camera, cam,
                                  hf.mesh())
    t_dense = time.perf_counter()

    progress("label voting")
    votes = vote_labels(points, indptr, cams, model.centres_enu, model.R_world_from_camera, cam,
                        [label_images[n] for n in model.image_names])
    t_vote = time.perf_counter()
    views = np.diff(indptr)
    figures = {
        "images": len(names), "registered": len(model.image_names),
        "sparse_points": len(model.points_enu), "sparse_points_kept": int(keep.sum()),
        "proxy_points": len(points), "registration_rms_m": model.registration_rms_m,
        "mean_views": float(views.mean()) if len(views) else 0.0,
        "labels": {L.name_of(k): int(c) for k, c in
                   zip(*np.unique(votes.labels, return_counts=True))},
        "labels_from": "render" if labels_from_render else "segmentation",
        # Raised points the photos called street / water / parking / other, relabelled.
        "overruled_by_height": int(votes.overruled.sum()),
        # Points at the local ground the photos called building, relabelled ground.
        "lowered_to_ground": int(votes.lowered.sum()),
        "timings_s": {"read_and_label": t_read - t0, "sfm": t_sfm - t_read,
                      "densify": t_dense - t_sfm, "labels": t_vote - t_dense,
                      "total": t_vote - t0},
    }
    arrays = {"image_names": np.array(model.image_names), "centres_enu": model.centres_enu,
              "R_world_from_camera": model.R_world_from_camera, "vis_indptr": indptr,
              "vis_cams": cams, "sparse_points_enu": model.points_enu,
              "sparse_track_indptr": model.track_indptr,
              "sparse_track_images": model.track_images}
    proxy = ProxyModel(points, votes.labels, colors, runner_up=votes.runner_up,
                       runner_up_support=votes.runner_up_support)
    return ProxyResult(proxy=proxy, views=views,
                       support=np.nan_to_num(votes.support, nan=0.0), arrays=arrays,
                       figures=figures)


def write_proxy(result: ProxyResult, out: str | Path) -> Path:
    """``out`` (PLY with extra ``views`` uint16 and ``support`` float32) and
    ``<out stem>.views.npz`` (which images see which point, poses): both or neither."""
    from ..io_util import atomic_path

    out = Path(out)
    side = out.with_suffix(".views.npz")
    with atomic_path(side) as tmp_side:
        with open(tmp_side, "wb") as fh:
            np.savez_compressed(fh, **result.arrays)
        result.proxy.to_ply(out, extra={"views": np.minimum(result.views, 65535).astype(np.uint16),
                                        "support": result.support.astype(np.float32)})
    return side
