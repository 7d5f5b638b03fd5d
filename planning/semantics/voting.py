"""Semantic labels onto the proxy's 3D points by majority vote over images (paper §3.2).

"We make use of the visibility information obtained from the 3D modeling process and
back-project every single 3D point into every image in which it is visible and compute the
point label by majority voting." The redundancy of overlapping images (a nadir block at 80/70 %
overlap sees each point 6-15 times) averages out the coarse boundaries of the segmentation.

Inputs are arrays only: points, which cameras see each point (CSR from
:func:`planning.proxy.sfm.visibility`), camera poses (centre, rotation world-from-camera in the
OpenCV axes of :mod:`planning.camera`), intrinsics and one label image per camera (from the
segmentation network, or rendered for synthetic scenes). Ties go to the lowest label id; points
no image sees get :data:`planning.labels.OTHER` with zero votes. Pixels labelled
:data:`NO_LABEL` (255: rendered pixels where no surface was hit, or a labeller's "unsure")
cast no vote.

The vote also says how sure it is: the runner-up label and its share of the votes. A point seen
as tree by three photos and as lawn by five is lawn by the majority, but the planner must not
fly by it with the lawn's clearance (:data:`planning.tolerances.VOTE_DOUBT_SHARE`): the proxy
PLY carries ``runner_up`` / ``runner_up_support`` so :mod:`planning.proxy.heightfield` keeps the
larger of both buffers.

**Height overrules a flat-ground label** (issue 16). From straight above, a dark flat roof and
asphalt look alike: the network called most of a random layout's target roof (9 m up) street,
so the seed was "not on a building" and the plan refused, and a street-labelled roof counts as
street for the restricted metres. A point standing more than
:data:`planning.tolerances.GROUND_LABEL_MAX_RISE_M` above its local ground
(:func:`planning.proxy.heightfield.raised_above_ground`, the same test the occupancy uses) is
not street, water or parking whatever the photos say -- nor "other", the network's class for
paved ground (a random layout's ridge line was "other" under the operator's click): its label
becomes building, or tree when
more of its photos saw tree than building (the conservative buffer). The ground label the photos
gave stays the runner-up with its share, so the occupancy still knows the photos doubted
(heightfield's ground-doubt rule keeps what it may be). Raised *lawn* is not overruled: green and
standing up may be a crown, a hedge, a green roof or a roof's fringe node, which the occupancy
resolves (tree buffer unless beside a roof); geometry alone cannot tell them apart.

**The ground overrules "building"** (issue 23). On real photos the network called asphalt
building: a third of a park's points, where the only structure was a 4 m gazebo, and every home
then failed the building buffer. A building stands up: a point labelled building that is *not*
raised above its local ground (the same test) becomes the ground class most of its photos saw
(street, lawn, parking, ..., or "other", paved ground, when they saw none), and "building" is
not kept as its runner-up. This is safe where the proxy's nodes are observed surface
(:func:`planning.proxy.sfm.densify_height_field` makes nodes only within 1 m of an SfM point,
never across a gap): the ground seen there cannot lie under a roof, which hides it from every
photo, and what stands lower than :data:`planning.tolerances.GROUND_LABEL_MAX_RISE_M` keeps the
ground clearance above its own height. Trees are not lowered: SfM sees the ground through gaps
in a crown it fails to reconstruct (leaves move, repeat), so a tree vote at ground height may
lie under a real crown, whose buffer must stay.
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
    float its share (0 where none); overruled (n,) bool the photos' majority label was a flat-ground
    class the point stands too high for; lowered (n,) bool it was building at the local ground
    (module docstring)."""

    labels: np.ndarray
    votes: np.ndarray
    support: np.ndarray
    runner_up: np.ndarray
    runner_up_support: np.ndarray
    overruled: np.ndarray | None = None   # (n,) bool: ground label overruled by height
    lowered: np.ndarray | None = None     # (n,) bool: building label overruled by the ground


def vote_labels(points_enu: np.ndarray, vis_indptr: np.ndarray, vis_cams: np.ndarray,
                centres_enu: np.ndarray, R_world_from_camera: np.ndarray,
                camera: CameraIntrinsics, label_images: Sequence[np.ndarray],
                height_overrules: bool = True, ground_overrules: bool = True) -> Votes:
    """Majority label per point over the cameras that see it (see module docstring);
    ``height_overrules``: raised points are not street / water / parking / other;
    ``ground_overrules``: points at the local ground are not building (module docstring)."""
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
    overruled = np.zeros(n, bool)
    if height_overrules and n:
        from ..proxy.heightfield import GROUND_LABELS, raised_above_ground

        # Street, water, parking, footway -- and "other", which the network learned from
        # paved ground (tools/train_segmentation.py: random layouts pave with it).
        flat_ground = [l for l in GROUND_LABELS if l != L.LOW_VEGETATION] + [L.OTHER]
        overruled = (votes > 0) & np.isin(winner, flat_ground) & raised_above_ground(pts)
        if overruled.any():
            if n_labels <= L.TREE:                 # columns for the classes it may become
                counts = np.pad(counts, ((0, 0), (0, L.TREE + 1 - n_labels)))
                n_labels = L.TREE + 1
            may_be = np.where(counts[:, L.TREE] > counts[:, L.BUILDING], L.TREE, L.BUILDING)
            winner = np.where(overruled, may_be, winner)
    lowered = np.zeros(n, bool)
    if ground_overrules and n:
        from ..proxy.heightfield import GROUND_LABELS, raised_above_ground

        building = np.flatnonzero(L.base_label(np.arange(n_labels)) == L.BUILDING)
        lowered = (votes > 0) & np.isin(winner, building) & ~raised_above_ground(pts)
        if lowered.any():
            ground = np.array(sorted(GROUND_LABELS | {L.OTHER}))
            if n_labels <= ground.max():
                counts = np.pad(counts, ((0, 0), (0, int(ground.max()) + 1 - n_labels)))
                n_labels = int(ground.max()) + 1
            best = ground[np.argmax(counts[:, ground], axis=1)]
            none = counts[:, ground].max(axis=1) == 0
            winner = np.where(lowered, np.where(none, L.OTHER, best), winner)
    labels = np.where(votes > 0, winner, L.OTHER).astype(np.uint8)
    with np.errstate(invalid="ignore", divide="ignore"):
        support = np.where(votes > 0, counts[np.arange(n), winner] / votes, np.nan)
    # Runner-up: the best label once the winner is taken out (ties again to the lower id).
    rest = counts.copy()
    rest[np.arange(n), winner] = -1
    if lowered.any():
        # Not "building" under the ground label: no structure stands there to keep a
        # building's distance from (module docstring).
        rest[np.ix_(lowered, building)] = -1
    second = np.argmax(rest, axis=1) if n_labels > 1 else np.zeros(n, np.int64)
    second_n = rest[np.arange(n), second] if n_labels > 1 else np.zeros(n, np.int64)
    has2 = second_n > 0
    runner_up = np.where(has2, second, NO_LABEL).astype(np.uint8)
    with np.errstate(invalid="ignore", divide="ignore"):
        runner_share = np.where(has2, second_n / np.maximum(votes, 1), 0.0)
    return Votes(labels=labels, votes=votes, support=support, runner_up=runner_up,
                 runner_up_support=runner_share, overruled=overruled, lowered=lowered)


def agreement(labels: np.ndarray, truth: np.ndarray) -> float:
    """Fraction of points whose label equals ``truth`` after mapping subtypes to their base."""
    a, b = L.base_label(labels), L.base_label(truth)
    return float(np.mean(a == b)) if len(a) else float("nan")
