"""Polish an orienteering tour on the true (submodular) objective (paper §3.5, Eq. 7–8).

The orienteering solve (:mod:`planning.tour.orienteering`) works with additive rewards I_i^add from
the greedy of Algorithm 1. They are exact only along the greedy order: a tour that skips some
early greedy picks under-rates the later views that would stand in for them, and a tour that
takes two views of the same surface from the same direction counts both although the second
adds almost nothing. The tour also photographs every viewpoint it flies *through* between
stops, which the additive model does not credit at all.

This step fixes all three by local search on what Eq. 8 really asks for,

    F(T) = patch · f(captures(T)) − λ · length(T),

with f the objective of :mod:`planning.tour.rewards` over every vertex the expanded tour visits.
Moves: drop a stop, insert an unvisited reward node at its cheapest feasible position, and
replace a stop by another node at the same position. Each pass scores exactly the most
promising drops (ranked by length saved against the stop's own removal loss, a lower bound of
the true loss since f is submodular) and insertions / replacements (ranked by single-view gain
against the current captures minus detour), applies the best strict improvement and repeats
until nothing improves or time runs out. A move's f is its change over the (point, segment)
keys the changed views touch (:meth:`SetObjective.delta`), skipped exactly when even the new
views' summed gains could not beat the best move so far. Budgets (L_eucl and each restricted
label's metres) are checked on the closure's true lengths for every move, so the result stays
feasible.
"""

from __future__ import annotations

import copy
import logging
import time
from collections import Counter

import numpy as np

from ..viewpoints.visibility import Views
from .orienteering import Closure
from .rewards import Coverage, SetObjective

log = logging.getLogger(__name__)

# Insertion / replacement candidates scored exactly per pass (the best by single-view gain
# minus λ-weighted detour); the rest are ranked again in the next pass.
CANDIDATES_PER_PASS = 24


class _TourPaths:
    """Interior graph vertices of closure legs, cached (a leg's path never changes)."""

    def __init__(self, closure: Closure, home_vertex: int):
        self.closure = closure
        self.home = home_vertex
        self._cache: dict[tuple[int, int], tuple[int, ...]] = {}

    def leg(self, a: int, b: int) -> tuple[int, ...]:
        # Directed, as planning.tour.orienteering.expand flies it (tied shortest paths may differ).
        if (a, b) not in self._cache:
            self._cache[(a, b)] = tuple(v for v in self.closure.path(a, b) if v != self.home)
        return self._cache[(a, b)]

    def visits(self, order) -> Counter:
        c: Counter = Counter()
        for a, b in zip(order[:-1], order[1:]):
            if a != b:
                c.update(self.leg(a, b))
        return c


class StopGains:
    """True marginal gains (× patch) of closure nodes' views against the stops taken so far,
    for :func:`planning.tour.orienteering.insertion_tour` (a :class:`Marginal`). The views a leg
    only flies through are not credited here; the polish and the final score count them."""

    def __init__(self, closure: Closure, views: Views, views_per_point: int, patch: float):
        self.cov = Coverage(views, views_per_point)
        self.vertex = closure.nodes
        self.patch = patch
        self._ub0 = self.cov.upper_bounds()
        self._ub = self._ub0.copy()

    def fresh(self) -> "StopGains":
        """A copy with nothing taken (shares the sorted view arrays)."""
        out = copy.copy(self)
        out.cov = copy.copy(self.cov)
        out.cov.R = np.zeros_like(self.cov.R)
        out.cov.best = np.zeros_like(self.cov.best)
        out._ub = self._ub0.copy()
        return out

    def upper_bounds(self, nodes: np.ndarray) -> np.ndarray:
        """The last gain seen per node (its own gain at first): upper bounds, f submodular."""
        return self.patch * self._ub[self.vertex[nodes]]

    def gain(self, node: int) -> float:
        """The true gain (× patch) of closure node ``node``'s view against the stops taken; it
        becomes the node's upper bound."""
        v = int(self.vertex[node])
        self._ub[v] = self.cov.gain(v)
        return self.patch * self._ub[v]

    def add(self, node: int) -> None:
        """Take closure node ``node``'s view as a stop."""
        self.cov.add(int(self.vertex[node]))


class TourObjective:
    """F(T) = patch · f(captures(T)) − λ · length(T) of a closure tour (callable on an order)."""

    def __init__(self, closure: Closure, views: Views, views_per_point: int, patch: float,
                 lambda_: float, home_vertex: int):
        self.closure = closure
        self.paths = _TourPaths(closure, home_vertex)
        self.f = SetObjective(views, views_per_point)
        self.patch, self.lambda_ = patch, lambda_
        self.d = np.where(np.isfinite(closure.eucl), closure.eucl, 1e12)

    def length(self, order) -> float:
        """Metres of the closure tour ``order`` (node indices); an unreachable leg counts 1e12."""
        a, b = np.asarray(order[:-1]), np.asarray(order[1:])
        return float(self.d[a, b].sum())

    def of_visits(self, visit: Counter, length: float) -> float:
        """F of a tour that takes the views in ``visit`` (its keys: a view taken twice counts
        once) and flies ``length`` m."""
        return (self.patch * self.f.value(np.fromiter(visit.keys(), np.int64))
                - self.lambda_ * length)

    def __call__(self, order) -> float:
        return self.of_visits(self.paths.visits(order), self.length(order))


def polish_tour(order: tuple[int, ...], objective: TourObjective, max_length_m: float,
                limits: tuple[float, ...], time_limit_s: float = 2.0) -> tuple[int, ...]:
    """Local search on F(T) from ``order`` (closure indices, home = 0 at both ends)."""
    closure, f = objective.closure, objective.f
    patch, lambda_, paths, d = objective.patch, objective.lambda_, objective.paths, objective.d
    sem = closure.sem
    lim = np.asarray(limits, float)
    n_r = len(lim)
    node_vertex = closure.nodes

    def budgets(t: list[int]) -> tuple[float, np.ndarray]:
        a, b = np.array(t[:-1]), np.array(t[1:])
        return float(d[a, b].sum()), (sem[:, a, b].sum(axis=1) if n_r else np.zeros(0))

    def feasible(t: list[int]) -> tuple[bool, float]:
        length, s = budgets(t)
        ok = length <= max_length_m + 1e-6 and (not n_r or bool(np.all(s <= lim + 1e-6)))
        return ok, length

    tour = list(order)
    if len(tour) < 3:
        return tuple(tour)
    visit = paths.visits(tour)
    deadline = time.perf_counter() + time_limit_s
    while True:
        if time.perf_counter() > deadline:
            log.warning("the tour polish reached its time cap (%.1f s) before converging: "
                        "the plan may differ between runs; raise optimization.time_limit_s",
                        time_limit_s)
            break
        # Moves are scored by f's change over the keys the changed views touch (exact).
        st = f.state(np.fromiter(visit.keys(), np.int64))
        current = patch * st.value - lambda_ * budgets(tour)[0]
        best_val, best_tour, best_visit = current + 1e-9, None, None
        gains: dict[int, float] = {}

        # This pass's state is bound as defaults: the closures never outlive the pass.
        def gain_of(x: int, gains=gains, st=st) -> float:
            if x not in gains:
                gains[x] = f.gain(st, int(x))
            return gains[x]

        def consider(t: list[int], removed_legs, added_legs, st=st, visit=visit,
                     gain_of=gain_of):
            nonlocal best_val, best_tour, best_visit
            ok, t_len = feasible(t)
            if not ok:
                return
            v = visit.copy()
            for a, b in removed_legs:
                v.subtract(paths.leg(a, b))
            for a, b in added_legs:
                v.update(paths.leg(a, b))
            v = +v                                   # drop zero counts
            gone = [x for x in visit if x not in v]
            new = [x for x in v if x not in visit]
            # Exact pruning: f can rise at most by the new views' gains against S (f is
            # submodular) and only falls by what goes.
            if patch * (st.value + sum(gain_of(x) for x in new)) - lambda_ * t_len <= best_val:
                return
            val = patch * (st.value + f.delta(st, gone, new)) - lambda_ * t_len
            if val > best_val:
                best_val, best_tour, best_visit = val, t, v

        # Drop a stop: rank by the λ-weighted length saved minus the stop's own loss (a lower
        # bound of what leaving its vertices out costs), score the best exactly.
        loss = f.removal_losses(np.fromiter(visit.keys(), np.int64))
        drops = []
        for k in range(1, len(tour) - 1):
            p, s, n = tour[k - 1], tour[k], tour[k + 1]
            saved = d[p, s] + d[s, n] - d[p, n]
            gone = Counter(paths.leg(p, s)) + Counter(paths.leg(s, n))
            lost = sum(loss.get(x, 0.0) for x, c in gone.items() if visit[x] <= c)
            drops.append((lambda_ * saved - patch * lost, k))
        for _, k in sorted(drops, reverse=True)[:CANDIDATES_PER_PASS]:
            p, s, n = tour[k - 1], tour[k], tour[k + 1]
            consider(tour[:k] + tour[k + 1:], [(p, s), (s, n)], [(p, n)])
        # Insert or replace with the most promising unvisited reward nodes.
        in_tour = np.zeros(len(node_vertex), bool)
        in_tour[tour] = True
        seen_vertex = np.isin(node_vertex, np.fromiter(visit.keys(), np.int64))
        cand = np.flatnonzero(~in_tour & ~seen_vertex)
        if len(cand):
            t = np.array(tour)
            a, b = t[:-1], t[1:]
            detour = d[a][:, cand] + d[cand][:, b].T - d[a, b][:, None]     # (legs, cand)
            leg = np.argmin(detour, axis=0)
            gain = np.array([gain_of(int(node_vertex[c])) for c in cand])
            score = patch * gain - lambda_ * detour[leg, np.arange(len(cand))]
            top = np.argsort(-score)[:CANDIDATES_PER_PASS]
            for j in top:
                c, k = int(cand[j]), int(leg[j])
                p, n = tour[k], tour[k + 1]
                consider(tour[:k + 1] + [c] + tour[k + 1:], [(p, n)], [(p, c), (c, n)])
                # Replace the stop before or after the cheapest leg by c.
                for r in (k, k + 1):
                    if 0 < r < len(tour) - 1:
                        pr, s, nx = tour[r - 1], tour[r], tour[r + 1]
                        consider(tour[:r] + [c] + tour[r + 1:], [(pr, s), (s, nx)],
                                 [(pr, c), (c, nx)])
        if best_tour is None:
            break
        tour, visit = best_tour, best_visit
    return tuple(tour)
