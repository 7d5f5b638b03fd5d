"""Semantic labels onto the proxy's 3D points by majority vote over images (paper §3.2).

"We make use of the visibility information obtained from the 3D modeling process and
back-project every single 3D point into every image in which it is visible and compute the
point label by majority voting." The redundancy of overlapping images (a nadir block at 80/70 %
overlap sees each point 6-15 times) averages out the coarse boundaries of the segmentation.

Inputs are arrays only: points, which cameras see each point (CSR from
:func:`planning.sfm.visibility`), camera poses (centre, rotation world-from-camera in the
OpenCV axes of :mod:`planning.camera`), intrinsics and one label image per camera (from the
segmentation network, or rendered for synthetic scenes). Ties go to the lowest label id; points
no image sees get :data:`planning.labels.OTHER` with zero votes. Pixels labelled
:data:`NO_LABEL` (255: rendered pixels where no surface was hit, or a labeller's "unsure")
cast no vote.

The vote also says how sure it is: the runner-up label and its share of the votes. A point seen
as tree by three photos and as lawn by five is lawn by the majority, but the planner must not
fly by it with the lawn's clearance (:data:`planning.tolerances.VOTE_DOUBT_SHARE`): the proxy
PLY carries ``runner_up`` / ``runner_up_support`` so :mod:`planning.scene.heightfield` keeps the
larger of both buffers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .. import labels as L
from ..camera import CameraIntrinsics, project_with_rotation

NO_LABEL = 255


@dataclass(frozen=True, eq=False)
class Votes:
    """labels (n,) uint8 winner; votes (n,) int total votes cast; support (n,) float share of
    the winner among the votes (nan where no votes); runner_up (n,) uint8 the label with the
    second most votes (:data:`NO_LABEL` where only one label was seen); runner_up_support (n,)
    float its share (0 where none)."""

    labels: np.ndarray
    votes: np.ndarray
    support: np.ndarray
    runner_up: np.ndarray
    runner_up_support: np.ndarray


def vote_labels(points_enu: np.ndarray, vis_indptr: np.ndarray, vis_cams: np.ndarray,
                centres_enu: np.ndarray, R_world_from_camera: np.ndarray,
                camera: CameraIntrinsics, label_images: Sequence[np.ndarray]) -> Votes:
    """Majority label per point over the cameras that see it (see module docstring)."""
    pts = np.asarray(points_enu, dtype=np.float64).reshape(-1, 3)
    indptr = np.asarray(vis_indptr, dtype=np.int64)
    cams = np.asarray(vis_cams, dtype=np.int64)
    n = len(pts)
    if len(indptr) != n + 1:
        raise ValueError(f"vis_indptr has {len(indptr)} entries, expected {n + 1}")
    if len(label_images) != len(centres_enu):
        raise ValueError(f"{len(label_images)} label images for {len(centres_enu)} cameras")
    point_of = np.repeat(np.arange(n), np.diff(indptr))
    n_labels = 1 + max((int(im[im != NO_LABEL].max(initial=0)) for im in label_images
                        if im.size), default=0)
    counts = np.zeros((n, n_labels), dtype=np.int32)
    h, w = camera.image_height_px, camera.image_width_px
    for j, lab_img in enumerate(label_images):
        sel = point_of[cams == j]
        if len(sel) == 0:
            continue
        if lab_img.shape != (h, w):
            raise ValueError(f"label image {j} is {lab_img.shape}, camera is {(h, w)}")
        uv, z = project_with_rotation(pts[sel], centres_enu[j], R_world_from_camera[j], camera)
        u = np.floor(uv[:, 0]).astype(np.int64)
        v = np.floor(uv[:, 1]).astype(np.int64)
        ok = (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        lab = lab_img[v[ok], u[ok]]
        cast = lab != NO_LABEL
        np.add.at(counts, (sel[ok][cast], lab[cast].astype(np.int64)), 1)
    votes = counts.sum(axis=1)
    winner = np.argmax(counts, axis=1)          # first maximum = lowest id on ties
    labels = np.where(votes > 0, winner, L.OTHER).astype(np.uint8)
    with np.errstate(invalid="ignore", divide="ignore"):
        support = np.where(votes > 0, counts.max(axis=1) / votes, np.nan)
    # Runner-up: the best label once the winner is taken out (ties again to the lower id).
    rest = counts.copy()
    rest[np.arange(n), winner] = -1
    second = np.argmax(rest, axis=1) if n_labels > 1 else np.zeros(n, np.int64)
    second_n = rest[np.arange(n), second] if n_labels > 1 else np.zeros(n, np.int64)
    has2 = second_n > 0
    runner_up = np.where(has2, second, NO_LABEL).astype(np.uint8)
    with np.errstate(invalid="ignore", divide="ignore"):
        runner_share = np.where(has2, second_n / np.maximum(votes, 1), 0.0)
    return Votes(labels=labels, votes=votes, support=support, runner_up=runner_up,
                 runner_up_support=runner_share)


def agreement(labels: np.ndarray, truth: np.ndarray) -> float:
    """Fraction of points whose label equals ``truth`` after mapping subtypes to their base."""
    a, b = L.base_label(labels), L.base_label(truth)
    return float(np.mean(a == b)) if len(a) else float("nan")
