"""Holes: the target surface a flight's photos will not reconstruct, and why (issue 28).

After the flight the photos are on the laptop with the poses they were taken at (EXIF GPS and
the gimbal's attitude, or the simulator's sidecars). Scored with the planner's own view model
(:mod:`planning.viewpoints`: a photo *uses* a point when the point is in its frame, unoccluded,
within d_max (the required GSD) and inside the incidence limits; each use falls in one of the
point's observation segments, the directions it is seen from), each target point is *covered*
when usable photos see it from at least :data:`MIN_DIRECTIONS` segments (stereo needs two rays
with a baseline between them), or a *hole* for one of three reasons, in the order a
photogrammetrist would look for them:

- ``not seen``: no photo has it in frame (a façade the flight never faced, a part hidden by an
  occluder, photos that were never taken);
- ``too far or oblique``: photos see it, but none within d_max and the incidence limits (the
  GSD or the angle would not hold);
- ``too few directions``: usable photos see it, but from fewer than :data:`MIN_DIRECTIONS`
  directions: with all rays nearly parallel stereo has no baseline to triangulate it.

Each point's ``certainty`` (its capped reconstructability, the planner's objective per point)
is reported beside, for the report's colours; it does not decide the verdict (a point the
plan's third view would complete is covered: two directions already reconstruct it).

This is the prediction from the poses as flown, not a reconstruction: it finds what the photos
*cannot* give (missing, blurred-away or mis-pointed photos, a sortie cut short). What dense
stereo then fails on among the covered points (texture, lighting) needs the photos themselves
(the dense check of :mod:`planning.photogrammetry`), which is not part of this step.

Each point also gets the part of the building it belongs to, from its outward normal: roof
(normal within 45° of up), underside (within 45° of down: eaves, overhangs), or the façade it
faces (north, east, south, west), so the report can say "the west façade".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..tour.rewards import Coverage
from ..viewpoints.heuristics import N_SEGMENTS
from ..viewpoints.visibility import Views

# Usable photos from this many observation segments (distinct directions) cover a point: two
# rays with a baseline triangulate it (the paper's v = 3 views per point is the planner's
# margin, not the minimum stereo needs).
MIN_DIRECTIONS = 2

COVERED, NOT_SEEN, TOO_FAR_OR_OBLIQUE, FEW_DIRECTIONS = 0, 1, 2, 3
REASONS = {COVERED: "covered", NOT_SEEN: "not seen", TOO_FAR_OR_OBLIQUE: "too far or oblique",
           FEW_DIRECTIONS: "too few directions"}

ROOF, UNDERSIDE, NORTH, EAST, SOUTH, WEST = range(6)
PARTS = {ROOF: "roof", UNDERSIDE: "underside", NORTH: "north façade", EAST: "east façade",
         SOUTH: "south façade", WEST: "west façade"}
# cos 45°: a normal closer than this to vertical is roof (or underside), else a façade.
_VERTICAL_COS = np.cos(np.radians(45.0))


def surface_parts(normals: np.ndarray) -> np.ndarray:
    """(J,) part codes (:data:`PARTS`) of surface points with outward unit ``normals``."""
    n = np.asarray(normals, float).reshape(-1, 3)
    azimuth = np.degrees(np.arctan2(n[:, 0], n[:, 1])) % 360.0    # clockwise from north
    facade = np.array([NORTH, EAST, SOUTH, WEST])[((azimuth + 45.0) // 90.0).astype(int) % 4]
    return np.where(n[:, 2] >= _VERTICAL_COS, ROOF,
                    np.where(n[:, 2] <= -_VERTICAL_COS, UNDERSIDE, facade)).astype(np.uint8)


@dataclass(frozen=True, eq=False)
class Holes:
    """Per target point: ``certainty`` (J,) its capped reconstructability from the photos,
    ``segments`` (J,) directions usable photos see it from, ``reason`` (J,) :data:`REASONS`
    code, ``part`` (J,) :data:`PARTS` code."""

    certainty: np.ndarray
    segments: np.ndarray
    reason: np.ndarray
    part: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        """(J,) bool: the holes."""
        return self.reason != COVERED

    def summary(self) -> dict:
        """Counts for the report: ``surface_points``, ``holes``, ``hole_share``, holes
        ``by_reason`` and ``by_part`` (names as in :data:`REASONS` / :data:`PARTS`), and the
        mean certainty of the photos over the whole target."""
        m = self.mask
        J = len(m)
        return {
            "surface_points": int(J), "holes": int(m.sum()),
            "hole_share": round(float(m.mean()), 4) if J else 0.0,
            "certainty": round(float(self.certainty.mean()), 4) if J else 0.0,
            "by_reason": {REASONS[r]: int((self.reason == r).sum())
                          for r in (NOT_SEEN, TOO_FAR_OR_OBLIQUE, FEW_DIRECTIONS)
                          if (self.reason == r).any()},
            "by_part": {PARTS[p]: int((m & (self.part == p)).sum())
                        for p in PARTS if (m & (self.part == p)).any()},
        }


def taken_coverage(views: Views, views_per_point: int) -> np.ndarray:
    """(J, segments) the best ``reward / views_per_point`` that all of ``views`` (photos already
    taken) give per point and observation segment: the ``prior`` a follow-up's objective starts
    from (:class:`planning.viewpoints.visibility.Views`)."""
    cov = Coverage(views, views_per_point)
    for i in range(views.n_views):
        cov.add(i)
    return cov.best.reshape(views.n_points, N_SEGMENTS)


def find_holes(views: Views, selected: np.ndarray, views_per_point: int,
               normals: np.ndarray, min_directions: int = MIN_DIRECTIONS) -> Holes:
    """The holes of the views ``selected`` (indices into ``views``: the photos as taken) over
    the target points whose outward ``normals`` are given (module docstring); directions that
    earlier photos already give (``views.prior``) count with them."""
    if not 1 <= min_directions <= N_SEGMENTS:
        raise ValueError(f"min_directions {min_directions} outside 1..{N_SEGMENTS}")
    J = views.n_points
    sel = np.unique(np.asarray(selected, np.int64))
    cov = Coverage(views, views_per_point)
    for i in sel:
        cov.add(int(i))
    taken = np.zeros(views.n_views, bool)
    taken[sel] = True
    m = taken[views.vp]
    in_frame = np.bincount(views.sp[m], minlength=J) > 0
    usable = m & (views.reward > 0) & (views.seg < N_SEGMENTS)
    direction = np.zeros((J, N_SEGMENTS), bool)
    direction[views.sp[usable], views.seg[usable]] = True
    if views.prior is not None:
        direction |= np.asarray(views.prior)[:, :N_SEGMENTS] > 0
        in_frame |= direction.any(axis=1)
    segments = direction.sum(axis=1)
    reason = np.full(J, COVERED, np.uint8)
    reason[segments < min_directions] = FEW_DIRECTIONS
    reason[segments == 0] = TOO_FAR_OR_OBLIQUE
    reason[~in_frame] = NOT_SEEN
    return Holes(np.minimum(cov.R, 1.0), segments.astype(np.int16), reason,
                 surface_parts(normals))
