"""Baseline planners on the same graph and objective (paper §4.1.1 and §4.1.3).

- ``random``: from home, repeatedly pick a random viewpoint and fly the shortest path to it,
  photographing every node on the way, until the next leg would exceed L_eucl (return
  included). The paper averages 50 seeds.
- ``nbv``: greedy next-best-view — from the viewpoint with the largest reward, step to the
  neighbour with the largest marginal gain (Eq. 7 with segments, as in Algorithm 1) until the
  budget is spent. It keeps the same limits as the global planner — L_eucl and the metres
  above each restricted label, the way home included — so the two are compared on plans that
  could both be flown. It gets stuck on plateaus of zero gain, as the paper observes; on a plateau
  it steps to the nearest unvisited neighbour so it keeps exploring.
- ``circle``: the off-the-shelf orbit, N photos evenly spaced on a circle at a fixed altitude
  and radius around the target centre, looking at the centre. Not in the graph; scored with
  the same quality model, and checked for safety like any plan.

Each returns a graph walk (vertex list, home first and last) or, for the orbit, poses.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import dijkstra

from ..camera import yaw_pitch_from_forward
from ..tolerances import SEMANTIC_DETOUR_WEIGHT
from ..viewpoints.visibility import Views
from .graph import CameraGraph
from .rewards import Coverage


def _path(pred_row: np.ndarray, src: int, dst: int) -> list[int]:
    out = [dst]
    while out[-1] != src:
        p = int(pred_row[out[-1]])
        if p < 0:
            return []
        out.append(p)
    return out[::-1]


class _Walker:
    """Walk bookkeeping: shortest paths on demand, budget including the way home."""

    def __init__(self, graph: CameraGraph, max_length_m: float,
                 restricted_limits_m: tuple[float, ...] = ()):
        self.g = graph
        self.adj = graph.adjacency(graph.w_eucl)
        self.limits = np.asarray(restricted_limits_m, float)
        # The way home as the global planner routes it (planning.tour.orienteering.metric_closure):
        # around restricted airspace where a short detour does.
        route = graph.adjacency(graph.w_eucl + SEMANTIC_DETOUR_WEIGHT * graph.w_sem.sum(axis=1))
        order_dist, self.home_pred = dijkstra(route, directed=False, indices=graph.home,
                                              return_predecessors=True)
        self.budget = max_length_m
        self.walk = [graph.home]
        self.length = 0.0
        self.sem_used = np.zeros(len(self.limits))
        V = graph.n_vertices
        e = graph.edges
        self._edge = {(int(a), int(b)): k for k, (a, b) in enumerate(e)}
        self._edge.update({(int(b), int(a)): k for k, (a, b) in enumerate(e)})
        # Metres and restricted metres of the way home from every vertex (along that tree).
        self.home_dist = np.where(np.isfinite(order_dist), 0.0, np.inf)
        self.home_sem = np.zeros((V, len(self.limits)))
        for v in np.argsort(order_dist):
            p = int(self.home_pred[v])
            if p >= 0:
                k = self._edge[(p, int(v))]
                self.home_dist[v] = self.home_dist[p] + graph.w_eucl[k]
                if len(self.limits):     # the random walk keeps no limits: w_sem has columns
                    self.home_sem[v] = self.home_sem[p] + graph.w_sem[k]   # that home_sem lacks

    def _sem_of(self, path: list[int]) -> np.ndarray:
        out = np.zeros(len(self.limits))
        for a, b in zip(path[:-1], path[1:]):
            out += self.g.w_sem[self._edge[(int(a), int(b))]]
        return out

    def tree(self, v: int):
        return dijkstra(self.adj, directed=False, indices=v, return_predecessors=True)

    def try_go(self, path: list[int], length: float) -> bool:
        end = path[-1]
        if self.length + length + self.home_dist[end] > self.budget:
            return False
        if len(self.limits):
            sem = self.sem_used + self._sem_of(path)
            if np.any(sem + self.home_sem[end] > self.limits + 1e-9):
                return False
            self.sem_used = sem
        self.walk.extend(path[1:])
        self.length += length
        return True

    def close(self) -> list[int]:
        last = self.walk[-1]
        if last != self.g.home:
            back = _path(self.home_pred, self.g.home, last)[::-1]
            self.walk.extend(back[1:])
        return self.walk


def way_home_m(graph: CameraGraph) -> np.ndarray:
    """Metres of the way home from every graph vertex (inf where none), as the walks fly it:
    along the global planner's route (around restricted airspace where a short detour does),
    so a walk's prefix closed by it is the plan the walk would fly if stopped there."""
    return _Walker(graph, np.inf).home_dist


def random_walk(graph: CameraGraph, max_length_m: float, seed: int) -> list[int]:
    """The random baseline's walk (module docstring) with ``seed``: graph vertices, home first
    and last, within ``max_length_m`` (m) with the way home. It ends after 20 picks in a row
    that fail (the current vertex, unreachable, or over the budget)."""
    rng = np.random.default_rng(seed)
    w = _Walker(graph, max_length_m)
    reachable = np.flatnonzero(np.isfinite(w.home_dist[:graph.home]))
    if len(reachable) == 0:
        return [graph.home, graph.home]
    failures = 0
    while failures < 20:
        cur = w.walk[-1]
        dist, pred = (w.home_dist, w.home_pred) if cur == graph.home else w.tree(cur)
        nxt = int(rng.choice(reachable))
        if nxt == cur or not np.isfinite(dist[nxt]):
            failures += 1
            continue
        if not w.try_go(_path(pred, cur, nxt), float(dist[nxt])):
            failures += 1
            continue
        failures = 0
    return w.close()


def nbv_walk(graph: CameraGraph, views: Views, views_per_point: int, max_length_m: float,
             restricted_limits_m: tuple[float, ...] = ()) -> list[int]:
    """Next-best-view's walk (module docstring): graph vertices, home first and last. From the
    best view whose round trip fits, it steps to the neighbour of largest marginal gain
    (``views_per_point``: v of Eq. 7; unvisited, then nearer, first on ties) while the step
    and the way home keep ``max_length_m`` and ``restricted_limits_m`` (m per restricted
    label); [home, home] when no view can be reached."""
    cov = Coverage(views, views_per_point)
    w = _Walker(graph, max_length_m, restricted_limits_m)
    n = graph.home
    bounds = cov.upper_bounds()
    start_cand = np.flatnonzero(np.isfinite(w.home_dist[:n]))
    # Start at the best view whose round trip keeps the limits.
    for start in start_cand[np.argsort(-bounds[start_cand], kind="stable")]:
        start = int(start)
        if w.try_go(_path(w.home_pred, graph.home, start), float(w.home_dist[start])):
            break
    else:
        return [graph.home, graph.home]
    cov.add(start)
    nbrs = [[] for _ in range(graph.n_vertices)]
    for (a, b), le in zip(graph.edges[:graph.n_view_edges], graph.w_eucl[:graph.n_view_edges]):
        nbrs[a].append((b, le))
        nbrs[b].append((a, le))
    visited = {start}
    while True:
        cur = w.walk[-1]
        options = [(cov.gain(v), v not in visited, -le, v, le) for v, le in nbrs[cur]]
        options.sort(reverse=True)
        moved = False
        for gain, _, _, v, le in options:
            if w.try_go([cur, v], le):
                cov.add(v)
                visited.add(v)
                moved = True
                break
        if not moved:
            break
    return w.close()


def orbit_poses(centre_enu: np.ndarray, radius_m: float, altitude_m: float, n_images: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions (n, 3), yaw and pitch (deg) of an orbit looking at ``centre_enu``."""
    c = np.asarray(centre_enu, float)
    ang = np.linspace(0.0, 2 * np.pi, n_images, endpoint=False)
    pos = np.column_stack([c[0] + radius_m * np.sin(ang), c[1] - radius_m * np.cos(ang),
                           np.full(n_images, altitude_m)])
    yaw, pitch = yaw_pitch_from_forward(c[None, :] - pos)
    return pos, yaw, pitch
