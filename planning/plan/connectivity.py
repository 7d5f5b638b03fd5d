"""Will the captures reconstruct as one model? The overlap graph of the capture sequence.

The camera graph's edges guarantee that *neighbouring viewpoints* overlap, but a photogrammetry
run does not follow the graph: it matches each photo with the next few in flight order
(COLMAP's sequential matching) or with its GPS neighbours. A tour's capture sequence skips the
nodes it passes a second time (transits take no photo), so two consecutive photos can lie on
either side of a stretch of already-photographed nodes and share nothing; the reconstruction
then splits into several models (issue 15: 113 of 129 photos in 2 models on an unseen site).

:func:`capture_overlap_graph` predicts this from the plan alone. Two captures ``a < b`` are
linked when

- they lie within a matching window of ``W`` (= 10) in flight order, ``b - a <= W``: the pairs
  sequential matching tries; and
- they share at least ``N`` target surface points that both see (the visibility U of the
  planner, :mod:`planning.viewpoints.visibility`) under view directions at most
  ``MAX_MATCH_ANGLE_DEG`` (30°) apart at the point: SIFT descriptors are invariant to scale and
  rotation but not to out-of-plane viewpoint change (Mikolajczyk et al. 2005: matching scores
  fall steeply beyond 30-40° on textured planes; on our blurrier rendered textures sooner).

N is an area, not a count: ``MIN_SHARED_AREA_M2`` (14 m²) of shared surface at the target's
sample spacing (N = ceil(14 m² / spacing²): 39 points at the House's 0.6 m). Both numbers are
measured, not guessed: on the L-shape's global plan (first six photos, 750 × 500 px, SIFT as in
``gcs evaluate``, exhaustive matching) the verified inliers per pair were 191, 103, 624, 705,
1546 for the pairs this rule links (54-155 shared points within 30°) and 0 for the two pairs
with 16-28 shared points within 30° that a looser rule (40°, 8 m²) had linked; inliers per m²
of predicted shared area range 3-20 over the linked pairs, so 14 m² keeps ≥ 40 inliers even on
the weakest texture — above COLMAP's 15 for a two-view geometry and its 30 (ours 15) for
registering a photo. The rule is conservative: two pairs with 54 and 179 inliers share too
little within 30° to count, which only makes the repair add a photo it might not have needed.
The same photos at half resolution (375 × 250 px) gave 40-60 % of those inliers and lost the
first two photos of the sequence in COLMAP: a resolution effect the rule does not model.

**One component is not enough: every photo needs a triangle.** COLMAP's incremental mapper
registers a photo from 2D-3D matches (at least 15 inliers here) to points already triangulated,
i.e. seen by two *other* registered photos that matched each other. A photo linked to one other
photo only (a leaf of the graph) has such points only where that neighbour's own matches happen
to overlap its view. Measured on the L-shape global plan at ee6ee5c (42 photos, 750 × 500 px,
sequential window 10): photo 0, the first after the climb, had 191 verified inliers with
photo 1 and none with photos 2-10 (28 and 20 predicted shared points with photos 2 and 3, below
N); of its 191 features matched to photo 1, 15 were also matched from photo 1 to another photo
of the window — COLMAP left it out (41 of 42 in one model). The last photo, also a leaf, had 72
such candidates and registered: how many is a matter of texture the plan cannot see. So the
rule: a capture is **anchored** when it lies on a triangle of links (it and two linked photos,
all pairwise linked), which guarantees shared, matchable points seen by three photos;
``metrics.connectivity.unanchored_captures`` counts the others (conservative: the L-shape's
last photo counted as unanchored and registered).

:func:`repair_captures` then makes a broken sequence whole without flying a metre more: where
two consecutive captures are not linked and lie in different components, it adds photos at the
transit waypoints between them (graph nodes the path passes anyway, whose neighbours along the
path overlap by construction of the camera graph). It takes the fewest such photos that chain
the two captures (greedy farthest reach, optimal for chaining along a line) and repeats until
the sequence is one component or no transit is left to use. The repair costs hold time (one
``hold_s`` per added photo) and images; it adds no length and changes no predicted certainty
(a transit node was photographed before, so its view adds nothing new to Eq. 7) — both are
reported in ``metrics.connectivity`` so the operator sees the price.

The repair then anchors every capture (:func:`_anchor`): a photo at a transit waypoint next to
it in flight order that overlaps both it and one of its linked photos (no length, one hold);
where there is none — the first and last photos of a tour, between the climb and the next
stop, have no transit beside them — a leaf's photo is dropped: it would not register, and a
leaf's removal cannot split the rest. The dropped photos' views are lost to the predicted
certainty, which ``repair_certainty_change`` reports (L-shape: 2 of 42 photos dropped, certainty
0.2939 → 0.2905, -0.0034; the House, the jittered House (BCS) and the random layout of
tests/planning/photogrammetry/test_registration.py needed no repair).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

log = logging.getLogger(__name__)

# Matching window in flight order (COLMAP sequential matching with overlap 10).
MATCH_WINDOW = 10
# Shared surface a pair needs for a reliable SIFT relative pose (m², see module docstring).
MIN_SHARED_AREA_M2 = 14.0
# Largest angle between the two view directions at a shared point that SIFT still matches.
MAX_MATCH_ANGLE_DEG = 30.0


def min_shared_points(spacing_m: float, area_m2: float = MIN_SHARED_AREA_M2) -> int:
    """N: surface samples (at ``spacing_m``) that cover ``area_m2``; at least 5."""
    return max(5, int(math.ceil(area_m2 / float(spacing_m) ** 2)))


@dataclass(frozen=True, eq=False)
class OverlapGraph:
    """Links of a capture sequence of ``n`` photos.

    ``pairs`` (m, 2) int capture indices a < b within the window; ``shared`` (m,) matchable
    shared surface points of each; ``linked`` (m,) bool shared >= min_shared; ``labels`` (n,)
    component of each capture (components numbered by first capture); ``components`` their
    number (0 when n == 0).
    """

    n: int
    pairs: np.ndarray
    shared: np.ndarray
    linked: np.ndarray
    labels: np.ndarray
    components: int
    window: int
    min_shared: int

    def largest_fraction(self) -> float:
        """Share of the captures in the largest component (0 without captures)."""
        if self.n == 0:
            return 0.0
        return float(np.bincount(self.labels).max() / self.n)

    def degree(self) -> np.ndarray:
        """(n,) number of links of each capture."""
        e = self.pairs[self.linked]
        return np.bincount(e.ravel(), minlength=self.n) if self.n else np.zeros(0, np.int64)

    def unanchored(self) -> np.ndarray:
        """Indices of the captures on no triangle of links (module docstring: a photo COLMAP
        can only register through points that two other photos have triangulated)."""
        adj = [set() for _ in range(self.n)]
        for a, b in self.pairs[self.linked]:
            adj[a].add(int(b))
            adj[b].add(int(a))
        return np.array([i for i in range(self.n)
                         if not any(adj[j] & adj[i] for j in adj[i])], np.int64)

    def consecutive_breaks(self) -> np.ndarray:
        """Indices k where captures k and k+1 are not linked (window or not)."""
        if self.n < 2:
            return np.zeros(0, np.int64)
        ok = np.zeros(self.n - 1, bool)
        cons = self.pairs[:, 1] - self.pairs[:, 0] == 1
        ok[self.pairs[cons & self.linked, 0]] = True
        return np.flatnonzero(~ok)


def _point_sets(vp: np.ndarray, sp: np.ndarray, n_views: int) -> list[np.ndarray]:
    """Sorted surface point indices seen by each view (vp sorted, as Views keeps them)."""
    order = np.argsort(vp, kind="stable")
    vp, sp = vp[order], sp[order]
    bounds = np.searchsorted(vp, np.arange(n_views + 1))
    return [np.sort(sp[bounds[i]:bounds[i + 1]]) for i in range(n_views)]


def shared_matchable(points_enu: np.ndarray, sets: list[np.ndarray], view_a: int, view_b: int,
                     centre_a: np.ndarray, centre_b: np.ndarray,
                     max_angle_deg: float = MAX_MATCH_ANGLE_DEG) -> int:
    """Surface points seen by both views whose two view directions differ by <= max_angle."""
    common = np.intersect1d(sets[view_a], sets[view_b], assume_unique=True)
    if len(common) == 0:
        return 0
    p = points_enu[common]
    da, db = centre_a - p, centre_b - p
    cos = np.einsum("ij,ij->i", da, db) / np.maximum(
        np.linalg.norm(da, axis=1) * np.linalg.norm(db, axis=1), 1e-12)
    return int(np.count_nonzero(cos >= math.cos(math.radians(max_angle_deg))))


def capture_overlap_graph(view_of_capture: np.ndarray, centres_enu: np.ndarray, vp: np.ndarray,
                          sp: np.ndarray, n_views: int, points_enu: np.ndarray, min_shared: int,
                          window: int = MATCH_WINDOW,
                          max_angle_deg: float = MAX_MATCH_ANGLE_DEG) -> OverlapGraph:
    """Overlap graph of a capture sequence (module docstring).

    ``view_of_capture`` (n,) index of each capture (flight order) into the visibility pairs
    ``vp``/``sp`` (P,) over ``n_views`` views; ``centres_enu`` (n, 3) capture positions, metres;
    ``points_enu`` (J, 3) the target surface points.
    """
    view_of_capture = np.asarray(view_of_capture, np.int64).reshape(-1)
    centres = np.asarray(centres_enu, np.float64).reshape(-1, 3)
    points = np.asarray(points_enu, np.float64).reshape(-1, 3)
    n = len(view_of_capture)
    sets = _point_sets(np.asarray(vp), np.asarray(sp), n_views)
    pairs, shared = [], []
    for a in range(n):
        for b in range(a + 1, min(n, a + window + 1)):
            pairs.append((a, b))
            shared.append(shared_matchable(points, sets, view_of_capture[a], view_of_capture[b],
                                           centres[a], centres[b], max_angle_deg))
    pairs_a = np.asarray(pairs, np.int64).reshape(-1, 2)
    shared_a = np.asarray(shared, np.int64)
    linked = shared_a >= min_shared
    if n == 0:
        return OverlapGraph(0, pairs_a, shared_a, linked, np.zeros(0, np.int64), 0, window,
                            min_shared)
    e = pairs_a[linked]
    adj = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    k, raw = connected_components(adj, directed=False)
    # Renumber by first appearance so component 0 holds the first capture.
    _, first = np.unique(raw, return_index=True)
    rank = np.empty(k, np.int64)
    rank[np.argsort(first)] = np.arange(k)
    return OverlapGraph(n, pairs_a, shared_a, linked, rank[raw], int(k), window, min_shared)


@dataclass(frozen=True, eq=False)
class Repair:
    """Result of :func:`repair_captures`: ``capture`` (w,) the new capture flags of the
    trajectory's waypoints; ``added`` (a,) waypoint indices that became captures;
    ``dropped`` (d,) waypoint indices whose photo was dropped (unanchorable leaves);
    ``before`` / ``after`` the overlap graphs."""

    capture: np.ndarray
    added: np.ndarray
    before: OverlapGraph
    after: OverlapGraph
    dropped: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


def repair_captures(capture: np.ndarray, waypoint_view: np.ndarray, positions_enu: np.ndarray,
                    vp: np.ndarray, sp: np.ndarray, n_views: int, points_enu: np.ndarray,
                    min_shared: int, window: int = MATCH_WINDOW,
                    max_angle_deg: float = MAX_MATCH_ANGLE_DEG,
                    max_rounds: int = 20, anchor: bool = True) -> Repair:
    """Add photos at transit waypoints until the capture sequence is one component and (with
    ``anchor``) every capture lies on a triangle of links; drop the photos of leaves that no
    transit photo can anchor (module docstring).

    ``capture`` (w,) bool per waypoint; ``waypoint_view`` (w,) view index of each waypoint
    (-1 where the waypoint has no view: home, climb); ``positions_enu`` (w, 3). Only waypoints
    with a view and no photo are candidates.
    """
    cap = np.asarray(capture, bool).copy()
    wv = np.asarray(waypoint_view, np.int64).reshape(-1)
    pos = np.asarray(positions_enu, np.float64).reshape(-1, 3)
    points = np.asarray(points_enu, np.float64).reshape(-1, 3)
    sets = _point_sets(np.asarray(vp), np.asarray(sp), n_views)

    def graph(c: np.ndarray) -> OverlapGraph:
        idx = np.flatnonzero(c)
        return capture_overlap_graph(wv[idx], pos[idx], vp, sp, n_views, points, min_shared,
                                     window, max_angle_deg)

    def linked(i: int, j: int) -> bool:
        return shared_matchable(points, sets, wv[i], wv[j], pos[i], pos[j],
                                max_angle_deg) >= min_shared

    before = g = graph(cap)
    for _ in range(max_rounds):
        if g.components <= 1:
            break
        idx = np.flatnonzero(cap)
        changed = False
        for k in g.consecutive_breaks():
            if g.labels[k] == g.labels[k + 1]:
                continue
            a, b = int(idx[k]), int(idx[k + 1])
            between = [t for t in range(a + 1, b) if wv[t] >= 0 and not cap[t]]
            chain = [a, *between, b]
            # Greedy farthest reach along the chain: fewest photos linking a to b.
            # A chain that cannot be completed is left alone: photos that do not close the
            # gap cost hold time and add nothing.
            take, cur = [], 0
            while cur < len(chain) - 1:
                nxt = next((j for j in range(len(chain) - 1, cur, -1)
                            if linked(chain[cur], chain[j])), None)
                if nxt is None:
                    take = []
                    break
                if nxt < len(chain) - 1:
                    take.append(chain[nxt])
                cur = nxt
            if take:
                cap[take] = True
                changed = True
        if not changed:
            break
        g = graph(cap)
    if anchor:
        g = _anchor(cap, wv, g, linked, graph, window, max_rounds)
    added = np.flatnonzero(cap & ~np.asarray(capture, bool))
    dropped = np.flatnonzero(~cap & np.asarray(capture, bool))
    if len(g.unanchored()):
        log.warning("%d capture(s) lie on no triangle of overlapping photos: COLMAP may leave "
                    "them unregistered", len(g.unanchored()))
    if g.components > 1:
        log.warning("capture sequence still falls into %d components after adding %d transit "
                    "photos: sequential matching may give several models", g.components,
                    len(added))
    return Repair(cap, added, before, g, dropped)


def _anchor(cap: np.ndarray, wv: np.ndarray, g: OverlapGraph, linked, graph, window: int,
            max_rounds: int) -> OverlapGraph:
    """Anchor every capture on a triangle of links (in place on ``cap``): first with a photo
    at a transit waypoint next to it in flight order that overlaps both it and one of its
    linked photos; failing that, a leaf (at most one link) loses its photo — it would not
    register, and dropping a leaf cannot split the rest. Never below 3 photos."""
    for _ in range(max_rounds):
        weak = g.unanchored()
        if len(weak) == 0:
            break
        idx = np.flatnonzero(cap)
        changed = False
        for k in weak:
            a = int(idx[k])
            lo = int(idx[k - 1]) if k > 0 else -1
            hi = int(idx[k + 1]) if k + 1 < len(idx) else len(cap)
            partners = [int(idx[j]) for j in range(max(0, k - window), min(len(idx),
                                                                           k + window + 1))
                        if j != k and linked(a, int(idx[j]))]
            cand = [t for t in range(lo + 1, hi) if t != a and wv[t] >= 0 and not cap[t]
                    and linked(a, t) and any(linked(t, b) for b in partners)]
            if cand:
                cap[min(cand, key=lambda t: abs(t - a))] = True
                changed = True
        if changed:
            g = graph(cap)
            continue
        deg = g.degree()
        leaves = [int(idx[k]) for k in weak if deg[k] <= 1]
        if not leaves or int(cap.sum()) - len(leaves) < 3:
            break
        cap[leaves] = False
        g = graph(cap)
    return g


def connect_trajectory(traj, views, capture_views: np.ndarray, points_enu: np.ndarray,
                       spacing_m: float, hold_s: float,
                       certainty: Callable[[object], float] | None = None,
                       window: int = MATCH_WINDOW) -> tuple[object, dict]:
    """The pipeline stage: repair ``traj`` (a :class:`planning.plan.trajectory.Trajectory`) and
    return it with ``metrics.connectivity``.

    ``views`` scores the captures, ``capture_views`` (c,) the view of each capture (as
    ``planning.pipeline.trajectory_views`` returns them). Transit waypoints can take a photo
    only where the trajectory runs on graph nodes (``traj.viewpoint`` >= 0 at every capture,
    so ``views`` are the graph's); orbits are measured, not repaired. ``certainty(traj)``, when
    given, prices the repair in predicted certainty (the change is reported; photos at nodes
    photographed before add no view, so it is 0 for graph tours).
    """
    on_graph = bool(len(capture_views)) and bool((traj.viewpoint[traj.capture] >= 0).all())
    if on_graph:
        wview = np.where(traj.viewpoint >= 0, traj.viewpoint, -1)
    else:
        wview = np.full(len(traj.positions), -1, np.int64)
        wview[traj.capture] = capture_views
    rep = repair_captures(traj.capture, wview, traj.positions, views.vp, views.sp,
                          views.n_views, points_enu, min_shared_points(spacing_m), window)
    out = traj
    if len(rep.added) or len(rep.dropped):
        kind = list(traj.kind)
        for k in rep.added:
            kind[k] = "view"
        for k in rep.dropped:
            kind[k] = "transit"
        out = replace(traj, capture=rep.capture, kind=tuple(kind))
    a, b = rep.after, rep.before
    m = {"window": a.window, "min_shared_points": a.min_shared,
         "min_shared_area_m2": round(a.min_shared * spacing_m ** 2, 2),
         "max_match_angle_deg": MAX_MATCH_ANGLE_DEG,
         "components": a.components, "largest_component_fraction": round(a.largest_fraction(), 4),
         "consecutive_breaks": int(len(a.consecutive_breaks())),
         "components_before_repair": b.components,
         "unanchored_captures": int(len(a.unanchored())),
         "repair_images": int(len(rep.added)),
         "repair_dropped_images": int(len(rep.dropped)),
         "repair_hold_s": round(float(len(rep.added) * hold_s), 1),
         "repair_length_m": round(out.length_m - traj.length_m, 3)}
    if certainty is not None:
        m["repair_certainty_change"] = (round(certainty(out) - certainty(traj), 6)
                                      if len(rep.added) or len(rep.dropped) else 0.0)
    return out, m
