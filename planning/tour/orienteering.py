"""Orienteering over the camera graph (paper §3.5, Eq. 8), solved with OR-Tools routing.

    max_T  Σ_{i∈T} I_i^add − λ Σ_{e∈T} w_e^eucl
    s.t.   Σ w^eucl ≤ L_eucl,   Σ w^sem_l ≤ L_sem_l for each restricted label l.

The routing model is built over the reward-carrying viewpoints only (plus home as the depot):
every other viewpoint is reached through shortest paths in the camera graph, so the metric
closure between reward nodes is exact for path length and keeps the matrices small (the full
2,600² closure took ~1 GB in a probe). Each reward node is optional, with a disjunction penalty
equal to its reward, and arcs cost λ · length: minimising cost + penalties of skipped nodes is
maximising Eq. 8. Path length and each restricted label's metres are routing dimensions with
capacities L_eucl and L_sem_l. Shortest paths between nodes avoid restricted airspace where a
short detour does (``SEMANTIC_DETOUR_WEIGHT``); the dimensions count what those paths really
fly. Integer arc values are rounded up, so the constraints hold for the true lengths.

The solver is a parameter: ``method="ortools"`` (profit-aware insertion, OR-Tools guided local
search from it, our vectorised local search and ruin-and-recreate; deterministic work limits,
capped by ``time_limit_s``) or ``method="exact"`` (enumeration, for small test instances).

Budget-driven mode (:func:`budget_tours`, for the certainty-vs-length frontier): maximise the
true objective f subject to length ≤ B for a ladder of budgets B, by insertion on true marginal
gains (lazy, f is submodular) priced at a few λ-like prices, with 2-opt rounds that free
length for more insertions. Additive rewards are the wrong currency there: the greedy gives 0
to every view that the complete greedy set makes redundant, yet on a short tour those views
are what there is to take.
"""

from __future__ import annotations

import itertools
import logging
import math
import time
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np
from scipy.sparse import diags
from scipy.sparse.csgraph import dijkstra

from ..errors import InfeasiblePlan
from ..tolerances import MAX_REWARD_NODES, MIN_REWARD, SEMANTIC_DETOUR_WEIGHT, SOLVER_SCALE
from .graph import CameraGraph

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class Closure:
    """Shortest paths between ``nodes`` (graph vertex ids, home first, at index 0).

    eucl (k, k) metres; sem (R, k, k) metres above each restricted label; pred (k, V)
    predecessor rows from scipy's dijkstra (for path expansion)."""

    nodes: np.ndarray
    eucl: np.ndarray
    sem: np.ndarray
    pred: np.ndarray

    def path(self, a: int, b: int) -> list[int]:
        """Graph vertices from nodes[a] to nodes[b], both included."""
        if b == 0 and a != 0:          # towards home: the home row holds that tree
            return self.path(0, a)[::-1]
        target = int(self.nodes[b])
        src = int(self.nodes[a])
        out = [target]
        while out[-1] != src:
            p = int(self.pred[a, out[-1]])
            if p < 0:
                raise InfeasiblePlan(f"no path in the camera graph from vertex {src} to {target}")
            out.append(p)
        return out[::-1]


def metric_closure(graph: CameraGraph, nodes: np.ndarray) -> Closure:
    """Shortest paths between ``nodes`` (graph vertices, home first) as a :class:`Closure`,
    routed by metres + SEMANTIC_DETOUR_WEIGHT × metres above restricted labels; between
    viewpoints never through home. ValueError when ``nodes[0]`` is not home."""
    nodes = np.asarray(nodes, np.int64)
    if nodes[0] != graph.home:
        raise ValueError("nodes[0] must be the home vertex")
    R = graph.w_sem.shape[1]
    route_w = graph.w_eucl + SEMANTIC_DETOUR_WEIGHT * graph.w_sem.sum(axis=1)
    # Paths between viewpoints must not pass through home (that would mean landing and
    # taking off again); only the legs that start or end the tour use the home arcs.
    adj = graph.adjacency(route_w)
    keep = np.ones(graph.n_vertices)
    keep[graph.home] = 0.0
    no_home = (diags(keep) @ adj @ diags(keep)).tocsr()
    no_home.eliminate_zeros()
    V = graph.n_vertices
    k = len(nodes)
    # Length of each vertex's tree edge (parent -> vertex), found by a sorted edge-key lookup.
    e = graph.edges
    key = np.minimum(e[:, 0], e[:, 1]) * V + np.maximum(e[:, 0], e[:, 1])
    order_e = np.argsort(key)
    pred = np.empty((k, V), np.int32)
    eucl = np.empty((k, k))
    sem = np.zeros((R, k, k))
    # Rows in chunks, Dijkstra included: only the (k, V) predecessor table is held whole (the
    # distances and the pointer doubling's arrays are a chunk's), so memory stays near it even
    # for thousands of nodes on a city block's graph.
    for lo in range(0, k, CLOSURE_CHUNK_ROWS):
        hi = min(k, lo + CLOSURE_CHUNK_ROWS)
        rows = nodes[lo:hi]
        is_home = rows == graph.home
        dist = np.empty((hi - lo, V))
        p = pred[lo:hi]
        for mask, a in ((is_home, adj), (~is_home, no_home)):
            if mask.any():
                dist[mask], p[mask] = dijkstra(a, directed=False, indices=rows[mask],
                                               return_predecessors=True)
        eucl[lo:hi], s_rows = _tree_lengths(graph, nodes, dist, p, key, order_e)
        if R:
            sem[:, lo:hi] = s_rows
        del dist
    # Legs back home: the reverse of the home row's paths (home is node 0).
    eucl[1:, 0] = eucl[0, 1:]
    if R:
        sem[:, 1:, 0] = sem[:, 0, 1:]
    return Closure(nodes, eucl, sem, pred)


# Closure rows processed together (memory ~ 10 × rows × V × 8 bytes).
CLOSURE_CHUNK_ROWS = 256


def _tree_lengths(graph: CameraGraph, nodes: np.ndarray, dist: np.ndarray, pred: np.ndarray,
                  key: np.ndarray, order_e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Metres and restricted metres along each row's shortest-path tree to ``nodes``."""
    V = graph.n_vertices
    R = graph.w_sem.shape[1]
    k = len(dist)
    key_sorted = key[order_e]
    reach = np.isfinite(dist)
    par = pred.astype(np.int64)
    has_par = par >= 0
    cols = np.broadcast_to(np.arange(V), par.shape)
    q = np.where(has_par, np.minimum(par, cols) * V + np.maximum(par, cols), 0)
    idx = order_e[np.clip(np.searchsorted(key_sorted, q), 0, len(key) - 1)]
    step_e = np.where(has_par, graph.w_eucl[idx], 0.0)
    step_s = (np.where(has_par[None], np.moveaxis(graph.w_sem[idx], -1, 0), 0.0) if R
              else np.zeros((0, k, V)))
    del q, idx
    # Pointer doubling: acc[v] = step[v] + acc[parent(v)], log2(depth) rounds.
    acc_e, acc_s = step_e, step_s
    up = np.where(has_par, par, cols)
    rows = np.arange(k)[:, None]
    for _ in range(64):
        if np.all(up[rows, up] == up):
            break
        acc_e = acc_e + np.where(up != cols, acc_e[rows, up], 0.0)
        if R:
            acc_s = acc_s + np.where((up != cols)[None], acc_s[:, rows, up], 0.0)
        up = up[rows, up]
    eucl = np.where(reach[:, nodes], acc_e[:, nodes], np.inf)
    sem = acc_s[:, :, nodes] if R else np.zeros((0, k, len(nodes)))
    return eucl, sem


@dataclass(frozen=True)
class Tour:
    """order: indices into the closure's nodes, starting and ending at 0 (home)."""

    order: tuple[int, ...]
    reward: float
    length_m: float
    restricted_m: tuple[float, ...]


def _tour_stats(order, reward, closure: Closure) -> Tour:
    legs = list(zip(order[:-1], order[1:]))
    length = float(sum(closure.eucl[a, b] for a, b in legs))
    sem = tuple(float(sum(closure.sem[r, a, b] for a, b in legs))
                for r in range(closure.sem.shape[0]))
    return Tour(tuple(int(x) for x in order), float(sum(reward[list(set(order))])), length, sem)


# Work limits of one solve at effort 1 (the search is deterministic within them; the time
# limit only caps it on a slow machine). On the House (≈ 400 reward nodes, 2-core laptop-class
# CPU) they take 2–5 s in all.
GLS_SOLUTIONS = 25           # OR-Tools guided local search from our insertion tour
RUIN_ITERATIONS = 80         # ruin-and-recreate rounds after it
# Stages after the insertion, each kept because some instance needs it to reach the optimum
# (tests/planning/tour/test_orienteering.py::test_each_solver_stage_is_needed): OR-Tools guided local search
# and ruin-and-recreate (which polishes each candidate with improve_tour).
SOLVER_STAGES = frozenset({"gls", "ruin"})


def solve(closure: Closure, reward: np.ndarray, lambda_: float, max_length_m: float,
          restricted_limits_m: tuple[float, ...], time_limit_s: float = 5.0, seed: int = 0,
          method: str = "ortools", effort: float = 1.0,
          score: Callable[[tuple[int, ...]], float] | None = None,
          stages: frozenset[str] = SOLVER_STAGES) -> Tour:
    """Best closed tour from node 0; ``reward`` (k,) per closure node (reward[0] = home = 0).

    ``method="ortools"``: profit-aware insertion, OR-Tools guided local search from it, then
    ruin-and-recreate with our local search, each bounded by a work limit (× ``effort``) so the
    same input gives the same tour on every run; ``stages`` switches the stages after the
    insertion off for measurement (tools/bench_plan.py --ablation); ``time_limit_s`` caps the whole solve (a
    solve cut by it is warned about, as it may then differ between runs and machines).
    Tours are compared by ``score`` (default: the additive objective of Eq. 8). (A true-gain
    insertion start, as :func:`budget_tours` uses, was tried here and measured worse: on the
    House at λ = 1 it led ruin-and-recreate and the polish to F 1155.7 against 1203.5.)"""
    if method == "exact":
        return _solve_exact(closure, reward, lambda_, max_length_m, restricted_limits_m)
    if method != "ortools":
        raise ValueError(f"unknown method {method!r}; allowed: ortools, exact")
    deadline = time.perf_counter() + time_limit_s
    limits = restricted_limits_m
    if score is None:
        def score(t):
            return _value(t, closure, reward, lambda_)
    unknown = set(stages) - set(SOLVER_STAGES)
    if unknown:
        raise ValueError(f"unknown solver stages {sorted(unknown)}; allowed: "
                         f"{', '.join(sorted(SOLVER_STAGES))}")
    start = insertion_tour(closure, reward, lambda_, max_length_m, limits)
    routes = [start]
    if len(start) > 3 and "gls" in stages:
        gls = _ortools_gls(closure, reward, lambda_, max_length_m, limits, start,
                           solutions=max(1, int(GLS_SOLUTIONS * effort)),
                           time_limit_s=0.4 * time_limit_s)
        if gls is not None:
            routes.append(gls)
    # (A pass of improve_tour over these routes used to follow. Switched off it changed
    # nothing: the same House tour at λ = 1 (F 1203.5), the same L-shape objective, and no
    # small instance whose optimum needed it (tools/bench_plan.py --ablation); ruin-and-
    # recreate runs improve_tour on every candidate anyway.)
    best = max(routes, key=score)
    if "ruin" in stages:
        routes.append(ruin_and_recreate(best, closure, reward, lambda_, max_length_m, limits,
                                        iterations=max(1, int(RUIN_ITERATIONS * effort)),
                                        time_limit_s=max(0.0, deadline - time.perf_counter()),
                                        seed=seed, score=score))
    if time.perf_counter() > deadline:
        log.warning("the tour search reached its time cap (%.1f s) before its work limit: "
                    "the plan may differ between runs; raise optimization.time_limit_s",
                    time_limit_s)
    tours = [_tour_stats(r, reward, closure) for r in routes]
    tours.append(_tour_stats((0, 0), reward, closure))
    feasible = [t for t in tours if t.length_m <= max_length_m + 1e-6 and all(
        s <= l + 1e-6 for s, l in zip(t.restricted_m, restricted_limits_m))]
    if not feasible:
        return _tour_stats((0, 0), reward, closure)
    return max(feasible, key=lambda t: score(t.order))


def _ortools_gls(closure: Closure, reward: np.ndarray, lambda_: float, max_length_m: float,
                 limits: tuple[float, ...], start: tuple[int, ...], solutions: int,
                 time_limit_s: float) -> tuple[int, ...] | None:
    """OR-Tools routing model of Eq. 8, guided local search from ``start``.

    Optional nodes (disjunction penalty = reward), arc cost λ · length, dimensions for path
    length and each restricted label's metres (integers, rounded up so the budgets hold for
    the true lengths). The search stops after ``solutions`` improving solutions (deterministic)
    or ``time_limit_s``. OR-Tools' own first-solution heuristics insert every feasible node
    regardless of its reward and then need far longer to drop the poor ones, hence the start
    from our profit-aware insertion."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    k = len(closure.nodes)
    S = SOLVER_SCALE
    big = 10**12
    eucl = np.where(np.isfinite(closure.eucl), closure.eucl, big / S)

    def as_int(mat: np.ndarray) -> list:
        m = np.ceil(S * mat).astype(np.int64)
        np.fill_diagonal(m, 0)
        return m.tolist()

    manager = pywrapcp.RoutingIndexManager(k, 1, 0)
    routing = pywrapcp.RoutingModel(manager)
    routing.SetArcCostEvaluatorOfAllVehicles(routing.RegisterTransitMatrix(
        as_int(lambda_ * eucl)))
    routing.AddDimension(routing.RegisterTransitMatrix(as_int(eucl)), 0,
                         int(math.floor(S * max_length_m)), True, "length")
    for r, limit in enumerate(limits):
        routing.AddDimension(routing.RegisterTransitMatrix(as_int(closure.sem[r])), 0,
                             int(math.floor(S * limit)), True, f"restricted_{r}")
    for node in range(1, k):
        routing.AddDisjunction([manager.NodeToIndex(node)], int(round(S * reward[node])))
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH)
    params.solution_limit = solutions
    params.time_limit.FromMilliseconds(max(50, int(1000 * time_limit_s)))
    params.log_search = False
    routing.CloseModelWithParameters(params)
    init = routing.ReadAssignmentFromRoutes([list(start[1:-1])], True)
    if init is None:             # rounding made the start infeasible in integers
        return None
    sol = routing.SolveFromAssignmentWithParameters(init, params)
    if sol is None:
        return None
    idx, order = routing.Start(0), []
    while not routing.IsEnd(idx):
        order.append(manager.IndexToNode(idx))
        idx = sol.Value(routing.NextVar(idx))
    return (*order, 0)


class Marginal(Protocol):
    """True marginal gains of closure nodes against the stops taken so far (f submodular:
    a gain never rises as stops are added, so the last gain seen is an upper bound:
    ``upper_bounds`` returns those, starting from each view's gain on its own)."""

    def upper_bounds(self, nodes: np.ndarray) -> np.ndarray:
        """(len(nodes),) the last gain seen of each node."""

    def gain(self, node: int) -> float:
        """The node's gain against the stops taken; it becomes the node's upper bound."""

    def add(self, node: int) -> None:
        """Take the node as a stop."""


def insertion_tour(closure: Closure, reward: np.ndarray, lambda_: float, max_length_m: float,
                   limits: tuple[float, ...], start: tuple[int, ...] = (0, 0),
                   banned: set | None = None, marginal: Marginal | None = None,
                   fill: bool = False) -> tuple[int, ...]:
    """Profit-aware cheapest insertion: repeatedly insert the node whose reward minus the
    λ-weighted detour is largest and positive, keeping every budget.

    With ``marginal`` (holding the stops of ``start``; the insertions are added to it), a
    node's reward is its true marginal gain against the stops already in the tour instead of
    the fixed ``reward``, evaluated lazily (stale gains are upper bounds). ``fill``: keep inserting while anything with a gain still
    fits in ``max_length_m``, even when its gain no longer pays for its detour (λ then only
    prices the detours that rank the candidates).

    The (leg, candidate) detour matrices are built once and updated per insertion (the leg
    that is split loses its row, the two new legs get theirs), so a step costs one pass of
    comparisons instead of fresh gathers from the closure."""
    d = np.where(np.isfinite(closure.eucl), closure.eucl, 1e12)
    sem = closure.sem
    lim = np.asarray(limits, float)
    R = len(lim)
    tour = list(start)
    left = np.ones(len(reward), bool)
    left[list(set(tour))] = False
    if banned:
        left[list(banned)] = False
    cand = np.flatnonzero(left)
    if len(cand) == 0:
        return tuple(tour)
    a0, b0 = np.array(tour[:-1]), np.array(tour[1:])
    length = float(d[a0, b0].sum())
    used = sem[:, a0, b0].sum(axis=1) if R else np.zeros(0)
    # Rows are legs in any order; leg_a / leg_b hold their end nodes.
    leg_a, leg_b = list(a0), list(b0)
    D = d[a0][:, cand] + d[cand][:, b0].T - d[a0, b0][:, None]                  # (legs, C)
    S = (sem[:, a0][:, :, cand] + np.transpose(sem[:, cand][:, :, b0], (0, 2, 1))
         - sem[:, a0, b0][:, :, None]) if R else None                        # (R, legs, C)
    gain = reward[cand]
    if marginal is not None:
        gain = np.asarray(marginal.upper_bounds(cand), float).copy()
        stale = np.ones(len(cand), bool)
    alive = np.ones(len(cand), bool)
    seeded = len(tour) > 2

    def rows(x, y):
        r = d[x, cand] + d[cand, y] - d[x, y]
        rs = (sem[:, x, cand] + sem[:, cand, y] - sem[:, x, y][:, None]) if R else None
        return r, rs

    while alive.any():
        ok = (length + D <= max_length_m) & alive[None, :]
        if R:
            ok &= np.all(used[:, None, None] + S <= lim[:, None, None] + 1e-9, axis=0)
        if marginal is None:
            net = np.where(ok, gain[None, :] - lambda_ * D, -np.inf)
            row, c = np.unravel_index(np.argmax(net), net.shape)
            value = net[row, c]
        else:
            best_leg = np.argmin(np.where(ok, D, np.inf), axis=0)
            detour = D[best_leg, np.arange(len(cand))]
            feasible = ok[best_leg, np.arange(len(cand))]
            while True:          # lazy: re-evaluate the top bound until it is fresh
                score = np.where(feasible & (gain > 0), gain - lambda_ * detour, -np.inf)
                c = int(np.argmax(score))
                if not stale[c] or not np.isfinite(score[c]):
                    break
                gain[c] = marginal.gain(int(cand[c]))
                stale[c] = False
            row, value = int(best_leg[c]), score[c]
        # The first stop may cost more than it earns (the flight out and back); its
        # neighbours then come cheaply. Seed with the best one anyway; the caller compares
        # the finished tour with staying at home.
        if not np.isfinite(value) or (value <= 0 and seeded and not fill):
            break
        seeded = True
        node, x, y = int(cand[c]), leg_a[row], leg_b[row]
        pos = 0 if x == tour[0] and tour[1] == y else tour.index(x, 1)
        tour.insert(pos + 1, node)
        length += float(D[row, c])
        if R:
            used += S[:, row, c]
        alive[c] = False
        if marginal is not None:
            marginal.add(node)
            stale[:] = True
        r1, s1 = rows(x, node)
        r2, s2 = rows(node, y)
        D[row] = r1
        D = np.vstack([D, r2[None]])
        if R:
            S[:, row] = s1
            S = np.concatenate([S, s2[:, None]], axis=1)
        leg_b[row] = node
        leg_a.append(node)
        leg_b.append(y)
    return tuple(tour)


def improve_tour(order, closure: Closure, reward: np.ndarray, lambda_: float,
                 max_length_m: float, limits: tuple[float, ...], max_passes: int = 2000,
                 time_limit_s: float = 2.0, insert: bool = True) -> tuple[int, ...]:
    """Best-improvement local search: drop a stop, insert a node (unless ``insert`` is
    False: after a greedy recreate the insertions are already the best ones), or reverse a
    segment (2-opt), while the objective improves and every budget holds. Moves are scored by
    their deltas, vectorised over all positions. It complements guided local search, which on
    small instances sometimes stops short of dropping or adding the right node."""
    d = np.where(np.isfinite(closure.eucl), closure.eucl, 1e12)
    sem = closure.sem
    lim = np.asarray(limits, float)
    R = len(lim)
    tour = list(order)

    def used(t):
        a, b = np.array(t[:-1]), np.array(t[1:])
        return float(d[a, b].sum()), (sem[:, a, b].sum(axis=1) if R else np.zeros(0))

    length, sem_used = used(tour)
    deadline = time.perf_counter() + time_limit_s
    for _ in range(max_passes):
        if time.perf_counter() > deadline:
            break
        t = np.array(tour)
        best = (1e-9, None)
        visited = np.zeros(len(reward), bool)
        visited[t] = True
        # Drop stop k (1..n-2).
        if len(t) > 2:
            a, b, c = t[:-2], t[1:-1], t[2:]
            dl = d[a, c] - d[a, b] - d[b, c]
            ds = (sem[:, a, c] - sem[:, a, b] - sem[:, b, c]) if R else np.zeros((0, len(b)))
            gain = -reward[b] - lambda_ * dl
            ok = (length + dl <= max_length_m + 1e-9)
            if R:
                ok &= np.all(sem_used[:, None] + ds <= lim[:, None] + 1e-9, axis=0)
            gain = np.where(ok, gain, -np.inf)
            k = int(np.argmax(gain))
            if gain[k] > best[0]:
                best = (gain[k], ("drop", k + 1))
        # Insert an unvisited node after position k.
        cand = np.flatnonzero(~visited) if insert else np.zeros(0, np.int64)
        if len(cand):
            a, b = t[:-1], t[1:]
            dl = d[a][:, cand] + d[cand][:, b].T - d[a, b][:, None]
            gain = reward[cand][None, :] - lambda_ * dl
            ok = length + dl <= max_length_m + 1e-9
            if R:
                ds = sem[:, a][:, :, cand] + np.transpose(sem[:, cand][:, :, b], (0, 2, 1)) \
                    - sem[:, a, b][:, :, None]
                ok &= np.all(sem_used[:, None, None] + ds <= lim[:, None, None] + 1e-9, axis=0)
            gain = np.where(ok, gain, -np.inf)
            k, c = np.unravel_index(int(np.argmax(gain)), gain.shape)
            if gain[k, c] > best[0]:
                best = (gain[k, c], ("insert", k + 1, int(cand[c])))
        # 2-opt: reverse t[i..j], 1 <= i < j <= n-2 (distances are symmetric).
        n = len(t)
        if n > 4:
            i = np.arange(1, n - 2)[:, None]
            j = np.arange(2, n - 1)[None, :]
            valid = j > i
            ii, jj = np.broadcast_arrays(i, j)
            dl = (d[t[ii - 1], t[jj]] + d[t[ii], t[jj + 1]] - d[t[ii - 1], t[ii]]
                  - d[t[jj], t[jj + 1]])
            gain = np.where(valid & (length + dl <= max_length_m + 1e-9), -lambda_ * dl, -np.inf)
            if R:
                ds = (sem[:, t[ii - 1], t[jj]] + sem[:, t[ii], t[jj + 1]]
                      - sem[:, t[ii - 1], t[ii]] - sem[:, t[jj], t[jj + 1]])
                gain = np.where(np.all(sem_used[:, None, None] + ds <= lim[:, None, None] + 1e-9,
                                       axis=0), gain, -np.inf)
            if lambda_ == 0:   # pure length improvement still shortens the flight
                gain = np.where(np.isfinite(gain) & (dl < -1e-9), -dl, -np.inf)
            k = np.unravel_index(int(np.argmax(gain)), gain.shape)
            if gain[k] > best[0]:
                best = (gain[k], ("2opt", int(ii[k]), int(jj[k])))
        if best[1] is None:
            break
        move = best[1]
        if move[0] == "drop":
            new = tour[:move[1]] + tour[move[1] + 1:]
        elif move[0] == "insert":
            new = tour[:move[1]] + [move[2]] + tour[move[1]:]
        else:
            new = tour[:move[1]] + tour[move[1]:move[2] + 1][::-1] + tour[move[2] + 1:]
        new_len, new_sem = used(new)
        if new_len > max_length_m + 1e-6 or (R and np.any(new_sem > lim + 1e-6)):
            break          # an asymmetric semantic path made the delta optimistic: stop here
        tour, length, sem_used = new, new_len, new_sem
    return tuple(tour)


def shorten(order, closure: Closure, max_length_m: float, limits: tuple[float, ...]
            ) -> tuple[int, ...]:
    """The same stops in a shorter order (2-opt on length alone, every budget kept)."""
    keep = np.full(len(closure.nodes), 1e12)        # no drop can pay for itself
    return improve_tour(order, closure, keep, 1.0, max_length_m, limits, insert=False,
                        max_passes=SHORTEN_PASSES)


# Prices of a metre of detour (in λ's units) tried by budget_tours; the best tour wins. On the
# farm building (2 m grid) a budget filled at price 1–2 beat one filled at 4–16 (cheap nearby
# stops) by 0.15–0.5 certainty (so 4 and more are not tried) and beat ranking by gain per metre (the cost-benefit greedy of
# budgeted submodular maximisation) by 0.1–0.15 at 300–500 m.
BUDGET_PRICES = (0.5, 1.0, 2.0)
SHORTEN_PASSES = 300         # 2-opt moves per shorten() call (work limit: deterministic)


def budget_tours(closure: Closure, marginal: Callable[[], Marginal], budgets_m,
                 limits: tuple[float, ...], score: Callable[[tuple[int, ...]], float],
                 prices: tuple[float, ...] = BUDGET_PRICES, rounds: int = 2,
                 near_home: set[int] | None = None, near_home_budget_m: float = 0.0,
                 seed: tuple[int, ...] = ()) -> list[tuple[int, ...]]:
    """Budget-driven tours: for each length budget in ``budgets_m`` (ascending), the most
    reconstructability within it (Eq. 8 with L_eucl as the lever instead of λ). For each price
    μ in ``prices`` and budget: fill the budget by true-gain insertion ranked by
    gain − μ · detour (:func:`insertion_tour` with ``fill``), then ``rounds`` of 2-opt, which
    frees length, and insertion into what was freed — once from scratch and once from the
    previous budget's tour (and its gains). Each budget gets the best-``score`` tour of all
    found that fit it, so more length never gives less. ``marginal`` makes a fresh
    :class:`Marginal` (nothing taken). Deterministic (no random choices).

    ``near_home`` (closure node indices, :func:`near_home_nodes`) are left out of the
    chains above and used in a second set of chains over the budgets up to
    ``near_home_budget_m`` only: with them the short budgets reach what lies near home, and
    without them a longer budget's fill is not drawn to small stops (on the House the same
    chains with them took 0.215 instead of 0.228 at 84 m); each budget keeps the best of both.

    ``seed`` (closure node indices in visiting order, e.g. next-best-view's stops) is a third
    start: per budget, its longest prefix that fits (length and limits, home at both ends) is
    filled like the others at every price. A greedy walk spends a restricted label's metres
    differently from insertion (on the L-shape, street ≤ 15 m, insertion stalled at 539 m /
    0.373 while next-best-view's 1,000 m walk reached 0.382), and a multi-start keeps the
    better of both."""
    zero = np.zeros(len(closure.nodes))
    d = np.where(np.isfinite(closure.eucl), closure.eucl, 1e12)

    def fill(tour, b, mu, gains, banned):
        tour = insertion_tour(closure, zero, mu, b, limits, start=tour, marginal=gains,
                              fill=True, banned=banned or None)
        for _ in range(rounds):
            short = shorten(tour, closure, b, limits)
            if short == tour:
                break
            tour = insertion_tour(closure, zero, mu, b, limits, start=short, marginal=gains,
                                  fill=True, banned=banned or None)
        return tour

    found: dict[tuple[int, ...], float] = {(0, 0): score((0, 0))}
    passes = [(set(near_home or ()), list(budgets_m))]
    if near_home:
        passes.append((set(), [b for b in budgets_m if b <= near_home_budget_m]))
    for banned, chain in passes:
        for mu in prices:
            chained: tuple[int, ...] = (0, 0)
            gains = marginal()          # the stop set only grows along the chain of budgets
            for b in chain:
                chained = fill(chained, b, mu, gains, banned)
                for t in (chained, fill((0, 0), b, mu, marginal(), banned)):
                    if t not in found:
                        found[t] = score(t)
    if seed:
        stops = np.asarray(seed, np.int64)
        out_legs = np.concatenate([[d[0, stops[0]]], d[stops[:-1], stops[1:]]])
        run = np.cumsum(out_legs) + d[stops, 0]
        lim = np.asarray(limits, float)
        if len(lim):
            sem_legs = np.concatenate([closure.sem[:, :1, stops[0]],
                                       closure.sem[:, stops[:-1], stops[1:]]], axis=1)
            sem_run = np.cumsum(sem_legs, axis=1) + closure.sem[:, stops, 0]
            keeps = np.all(sem_run <= lim[:, None] + 1e-6, axis=0)
        else:
            keeps = np.ones(len(stops), bool)
        for b in budgets_m:
            ok = np.flatnonzero((run <= b + 1e-6) & keeps)
            if not len(ok):
                continue
            start = (0, *(int(x) for x in stops[:ok[-1] + 1]), 0)
            for mu in prices:
                gains = marginal()
                for x in set(start[1:-1]):
                    gains.add(x)
                for t in (start, fill(start, b, mu, gains, set())):
                    if t not in found:
                        found[t] = score(t)
    length = {t: float(d[np.array(t[:-1]), np.array(t[1:])].sum()) for t in found}
    out = []
    for b in budgets_m:
        fits = [t for t in found if length[t] <= b + 1e-6]
        out.append(max(fits, key=lambda t: (found[t], -length[t])))
    return out


def _value(order, closure: Closure, reward: np.ndarray, lambda_: float) -> float:
    a, b = np.array(order[:-1]), np.array(order[1:])
    return float(reward[list(set(order))].sum() - lambda_ * closure.eucl[a, b].sum())


def ruin_and_recreate(order, closure: Closure, reward: np.ndarray, lambda_: float,
                      max_length_m: float, limits: tuple[float, ...], iterations: int,
                      time_limit_s: float = math.inf, seed: int = 0,
                      score: Callable[[tuple[int, ...]], float] | None = None
                      ) -> tuple[int, ...]:
    """Iterated local search: remove a random run of stops (10–30 %; up to all of a tour under
    ten stops), re-insert greedily by jittered profit, polish with :func:`improve_tour`, keep
    the result if it is better. Escapes the
    local optima where guided local search stalls on reward-sparse instances. ``iterations``
    rounds (seeded: deterministic), unless ``time_limit_s`` runs out first. Candidates are
    built with the additive ``reward`` and accepted by ``score`` (default: the additive
    objective; the planner passes the true objective of Eq. 8, see planning.tour.polish)."""
    if score is None:
        def score(t):
            return _value(t, closure, reward, lambda_)
    rng = np.random.default_rng(seed)
    best = tuple(order)
    best_v = score(best)
    deadline = time.perf_counter() + time_limit_s
    for _ in range(iterations):
        if time.perf_counter() > deadline or len(best) < 3:
            break
        stops = list(best[1:-1])
        # Small tours may be ruined completely (a restart), large ones lose a run of stops.
        k = max(1, int(round(len(stops) * rng.uniform(0.1, 1.0 if len(stops) < 10 else 0.3))))
        at = int(rng.integers(0, len(stops) - k + 1))
        removed = set(stops[at:at + k])
        partial = (0, *stops[:at], *stops[at + k:], 0)
        # Recreate with rewards jittered by ±15 %, so repeated rounds explore different
        # insertions (acceptance still uses the true score).
        jitter = reward * rng.uniform(0.85, 1.15, len(reward))
        cand = insertion_tour(closure, jitter, lambda_, max_length_m, limits, start=partial,
                              banned=removed if rng.random() < 0.5 else None)
        cand = improve_tour(cand, closure, reward, lambda_, max_length_m, limits,
                            max_passes=200, insert=False)
        v = score(cand)
        if v > best_v + 1e-9:
            best, best_v = cand, v
    return best


def objective(tour: Tour, lambda_: float) -> float:
    """The additive objective of ``tour``: its reward − ``lambda_`` · its length (m)."""
    return tour.reward - lambda_ * tour.length_m


def _solve_exact(closure, reward, lambda_, max_length_m, limits) -> Tour:
    """Enumerate every subset and order (k ≤ 9): the reference optimum for tests."""
    k = len(closure.nodes)
    if k > 9:
        raise ValueError("exact enumeration is for k <= 9 nodes")
    best = _tour_stats((0, 0), reward, closure)
    best_val = objective(best, lambda_)
    for size in range(1, k):
        for subset in itertools.combinations(range(1, k), size):
            for perm in itertools.permutations(subset):
                t = _tour_stats((0, *perm, 0), reward, closure)
                if t.length_m > max_length_m + 1e-9:
                    continue
                if any(s > l + 1e-9 for s, l in zip(t.restricted_m, limits)):
                    continue
                v = objective(t, lambda_)
                if v > best_val + 1e-9:
                    best, best_val = t, v
    return best


def reward_nodes(graph: CameraGraph, node_reward: np.ndarray) -> np.ndarray:
    """Home first, then viewpoints worth visiting that are connected to home."""
    from scipy.sparse.csgraph import connected_components
    _, comp = connected_components(graph.adjacency(graph.w_eucl), directed=False)
    home_comp = comp[graph.home]
    cand = np.flatnonzero((node_reward > MIN_REWARD) & (comp[:len(node_reward)] == home_comp))
    if len(cand) > MAX_REWARD_NODES:
        # The long tail of tiny rewards is never worth a stop of its own (such nodes are still
        # photographed when a tour flies through them); it would only slow the solver.
        cand = np.sort(cand[np.argsort(-node_reward[cand], kind="stable")[:MAX_REWARD_NODES]])
    lost = np.flatnonzero((node_reward > MIN_REWARD) & (comp[:len(node_reward)] != home_comp))
    if len(lost):
        log.info("%d rewarding viewpoints are not connected to home (reward %.1f lost)",
                    len(lost), node_reward[lost].sum())
    return np.concatenate([[graph.home], cand])


def near_home_nodes(graph: CameraGraph, bounds: np.ndarray, taken: np.ndarray,
                    count: int, budgets_m) -> np.ndarray:
    """Up to ``count`` viewpoints beside ``taken`` for short length budgets: those whose view
    alone gains something (``bounds``, f of the view on its own) ranked by that gain per metre
    of the round trip from home. Each budget of ``budgets_m`` draws an equal share, from the
    shortest up, among the viewpoints its round trip can reach (so the shortest budget is not
    left with what a longer one prefers farther out).

    :func:`reward_nodes` keeps the largest greedy rewards, and the greedy credits 0 to every
    view the complete greedy set makes redundant: right for a tour that may fly L_eucl, but a
    tour of 60 m from a home on a street can only take what lies near home, which
    next-best-view takes and the largest rewards miss (measured on Delft at 2 m: 2,854 reward
    nodes, the 700 largest left the 59 m budget 0.006 certain against NBV's 0.014)."""
    n = len(bounds)
    d_home = dijkstra(graph.adjacency(graph.w_eucl), directed=False, indices=graph.home)[:n]
    free = bounds > MIN_REWARD
    taken = np.asarray(taken)
    free[taken[taken < n]] = False
    order = np.argsort(-bounds / np.maximum(2 * d_home, 1.0), kind="stable")
    budgets = sorted(budgets_m)
    out: list[int] = []
    for i, b in enumerate(budgets):
        share = (count - len(out)) // (len(budgets) - i)
        pick = order[free[order] & (2 * d_home[order] <= b)][:share]
        free[pick] = False
        out.extend(pick.tolist())
    return np.sort(np.array(out, np.int64))


def expand(closure: Closure, order: tuple[int, ...]) -> list[int]:
    """Graph vertex sequence of a tour (home ... home), shortest paths between stops."""
    out: list[int] = [int(closure.nodes[order[0]])]
    for a, b in zip(order[:-1], order[1:]):
        if a == b:
            continue
        out.extend(closure.path(a, b)[1:])
    return out
