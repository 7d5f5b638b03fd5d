"""Camera graph G = (P, E) with weights (w_eucl, w_sem) (paper §3.1, §3.3 last paragraph).

Edges join grid neighbours (26-neighbourhood) whose straight segment keeps every buffer (the
segment is sampled against the clearance surface) and does not cross prohibited airspace, and
whose images overlap by at least ``min_overlap``: consecutive images along any path in G can
then be matched. Overlap is meant in the photogrammetric sense ("75 % forward overlap": three
quarters of one image's content is in the next one), measured on the target's surface points:
the shared points divided by the smaller of the two visible sets. The stricter reading (divided
by the larger set) matches the paper's edge density better on the House (14 edges per node
against the paper's 10, ours 19) but split the L-shaped test scene's graph into 105 components
and cut off 46 % of its reward; a graph that cannot reach the façades is worse than a dense one.

w_eucl is the segment length; w_sem[l] the metres of the segment flown above restricted label
l: its 3D length over the label's area grown by the restricted margin
(:meth:`planning.proxy.heightfield.HeightField.label_lengths`, the paper's "length of an edge
above the class"; a vertical edge over a street lies wholly above it). The same function
measures the flown trajectory in :func:`planning.plan.trajectory.check_safety`, so the budget the
orienteering keeps is the one the check enforces. Hard restrictions already removed nodes
(:func:`planning.viewpoints.sampling.sample_viewpoints`) and remove edges here.

Home is attached as one extra vertex: the vehicle climbs vertically above home to a node's
altitude and flies a straight level leg to it (both checked like any edge, and both counted in
w_sem: a home within the margin of a street pays for its climb); these arcs carry no
image-overlap requirement, since no photo is taken at home.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix

from ..airspace.model import Airspace
from ..viewpoints.sampling import Viewpoints
from ..viewpoints.visibility import Views

log = logging.getLogger(__name__)

# Half of the 26-neighbourhood (the other half are the same edges reversed).
_OFFSETS = np.array([(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)
                     if (dx, dy, dz) > (0, 0, 0)])


@dataclass(frozen=True, eq=False)
class CameraGraph:
    """Undirected graph over V = I viewpoints + 1 home vertex (index ``home``).

    edges (E, 2) int, i < j; w_eucl (E,); w_sem (E, R) metres above each restricted label;
    overlap (E,) (nan for home arcs); positions (V, 3) with home last."""

    edges: np.ndarray
    w_eucl: np.ndarray
    w_sem: np.ndarray
    overlap: np.ndarray
    positions: np.ndarray
    home: int
    n_view_edges: int

    @property
    def n_vertices(self) -> int:
        """V: the viewpoints and home."""
        return len(self.positions)

    def adjacency(self, weight: np.ndarray) -> csr_matrix:
        """(V, V) symmetric sparse matrix of the edges weighted by ``weight`` (E,); a zero weight
        is kept as 1e-9, since csgraph drops explicit zeros."""
        e = self.edges
        w = np.asarray(weight, float)
        # csgraph treats explicit zeros as missing edges; keep a tiny positive weight.
        w = np.maximum(w, 1e-9)
        return csr_matrix((np.concatenate([w, w]), (np.concatenate([e[:, 0], e[:, 1]]),
                                                   np.concatenate([e[:, 1], e[:, 0]]))),
                          shape=(self.n_vertices, self.n_vertices))


# Pairs per chunk of image_overlap: the gathered rows of U hold about this many times the mean
# row's entries (a city block's 1.7 M candidate edges at once would gather ~0.6 G entries).
_OVERLAP_CHUNK_PAIRS = 100_000


def image_overlap(U: csr_matrix, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|S_a ∩ S_b| / min(|S_a|, |S_b|) for each pair; 0 where either sees nothing.

    In chunks of pairs: the shared counts are integers, so the result does not depend on them.
    """
    counts = np.asarray(U.sum(axis=1)).ravel()
    inter = np.zeros(len(a))
    for k in range(0, len(a), _OVERLAP_CHUNK_PAIRS):
        s = slice(k, k + _OVERLAP_CHUNK_PAIRS)
        inter[s] = np.asarray(U[a[s]].multiply(U[b[s]]).sum(axis=1)).ravel()
    denom = np.minimum(counts[a], counts[b])
    return np.where(denom > 0, inter / np.maximum(denom, 1), 0.0)


# Segments per chunk of leg_ok: sampled every 0.1 m, 100k grid edges are ~3 M samples.
_LEG_CHUNK = 100_000


def leg_ok(airspace: Airspace, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Segments that keep every buffer and never pass over prohibited ground (in chunks of
    segments, so a city block's million edges are never sampled all at once)."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    ok = np.ones(len(a), bool)
    for k in range(0, len(a), _LEG_CHUNK):
        s = slice(k, k + _LEG_CHUNK)
        ok[s] = airspace.field.segments_clear(airspace.clearance, a[s], b[s])
        if airspace.prohibited_cells.any():
            pts, seg = airspace.field.sample_segments(a[s], b[s])
            bad = np.zeros(len(a[s]), bool)
            np.logical_or.at(bad, seg, airspace.is_prohibited(pts[:, :2]))
            ok[s] &= ~bad
    return ok


def home_legs(airspace: Airspace, home: np.ndarray, targets: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Climb above home to each target's altitude, then fly level to it.

    Returns ok (n,) and length (n,) of the two-segment leg."""
    home = np.asarray(home, float)
    above = np.column_stack([np.full(len(targets), home[0]), np.full(len(targets), home[1]),
                             targets[:, 2]])
    # The vertical climb itself starts on the ground, inside the ground clearance; only the
    # part above the clearance over home is checked against obstacles (and the column above
    # home must be free: a home under a tree is refused up front by the planner).
    clear_home = airspace.field.clearance_at(airspace.clearance, home[None, :2])[0]
    start = np.maximum(clear_home + 0.01, home[2])
    climb_ok = targets[:, 2] > start
    ok = climb_ok & leg_ok(airspace, above, targets)
    length = np.abs(targets[:, 2] - home[2]) + np.linalg.norm(targets - above, axis=1)
    return ok, length


def build_graph(viewpoints: Viewpoints, views: Views, airspace: Airspace, min_overlap: float,
                home_enu: np.ndarray, max_home_arcs: int = 40) -> CameraGraph:
    """The camera graph (module docstring): view edges between grid neighbours whose images
    overlap by ``min_overlap`` and whose leg keeps the buffers and the prohibited airspace,
    and home (``home_enu`` (3,) ENU m) joined to its ``max_home_arcs`` nearest viewpoints
    with a safe climb-and-fly leg."""
    pos = viewpoints.positions_enu
    gi = viewpoints.grid_index
    n = len(pos)
    if n == 0:
        return _graph(np.zeros((0, 2), int), pos, home_enu, airspace, np.zeros(0))
    shape = gi.max(axis=0) + 2
    lut = np.full(shape, -1, np.int64)
    lut[gi[:, 0], gi[:, 1], gi[:, 2]] = np.arange(n)
    pairs = []
    for off in _OFFSETS:
        nb = gi + off
        valid = np.all((nb >= 0) & (nb < shape), axis=1)
        j = np.full(n, -1)
        j[valid] = lut[nb[valid, 0], nb[valid, 1], nb[valid, 2]]
        i = np.flatnonzero(j >= 0)
        pairs.append(np.stack([i, j[i]], axis=1))
    cand = np.concatenate(pairs)
    cand = np.sort(cand, axis=1)
    U = views.matrix()
    ov = image_overlap(U, cand[:, 0], cand[:, 1])
    keep = ov >= min_overlap
    cand, ov = cand[keep], ov[keep]
    ok = leg_ok(airspace, pos[cand[:, 0]], pos[cand[:, 1]])
    cand, ov = cand[ok], ov[ok]
    log.info("graph: %d view edges (overlap >= %.2f, safe legs)", len(cand), min_overlap)
    return _graph(cand, pos, home_enu, airspace, ov, max_home_arcs)


def _graph(view_edges, pos, home_enu, airspace, overlap, max_home_arcs=40) -> CameraGraph:
    n = len(pos)
    home = np.asarray(home_enu, float)
    # Home arcs to the nearest nodes (by leg length) whose climb-and-fly leg is safe. Legs are
    # checked nearest first, in batches, until enough are safe: the same arcs as checking every
    # node, without sampling a leg to each of a city block's 133 k nodes (9 GB of samples).
    above = np.column_stack([np.full(n, home[0]), np.full(n, home[1]), pos[:, 2]])
    length = np.abs(pos[:, 2] - home[2]) + np.linalg.norm(pos - above, axis=1)
    by_length = np.argsort(length, kind="stable")
    cand = np.zeros(0, np.int64)
    for k in range(0, n, 4 * max_home_arcs):
        batch = by_length[k:k + 4 * max_home_arcs]
        ok, _ = home_legs(airspace, home, pos[batch])
        cand = np.concatenate([cand, batch[ok]])
        if len(cand) >= max_home_arcs:
            break
    cand = cand[:max_home_arcs]
    home_edges = np.column_stack([cand, np.full(len(cand), n)])
    edges = np.concatenate([view_edges.reshape(-1, 2), home_edges]).astype(np.int64)
    positions = np.vstack([pos, home[None]])
    a, b = positions[edges[:, 0]], positions[edges[:, 1]]
    w_eucl = np.linalg.norm(a - b, axis=1)
    w_eucl[len(view_edges):] = length[cand]
    # Semantic cost of home arcs: the climb above home plus the level leg, the very segments
    # the trajectory flies (planning.plan.trajectory.from_poses).
    nv = len(view_edges)
    above = b.copy()
    above[nv:, 2] = a[nv:, 2]
    w_sem = airspace.field.label_lengths(a, above, airspace.restricted_labels)
    w_sem[nv:] += airspace.field.label_lengths(b[nv:], above[nv:], airspace.restricted_labels)
    ov = np.concatenate([overlap, np.full(len(cand), np.nan)])
    return CameraGraph(edges, w_eucl, w_sem, ov, positions, n, len(view_edges))
