"""Orienteering (Eq. 8): OR-Tools against exact enumeration on small hand-checkable graphs."""

import numpy as np
import pytest

from planning.tour.graph import CameraGraph
from planning.tour.orienteering import SOLVER_STAGES, expand, metric_closure, objective, solve


def graph_from(positions, edges, home, sem=None):
    positions = np.asarray(positions, float)
    e = np.asarray(edges, np.int64)
    w = np.linalg.norm(positions[e[:, 0]] - positions[e[:, 1]], axis=1)
    s = np.zeros((len(e), 0)) if sem is None else np.asarray(sem, float).reshape(len(e), -1)
    return CameraGraph(e, w, s, np.ones(len(e)), positions, home, len(e))


def test_hand_solved_square():
    # Home at the origin of a 10 m square of nodes 0..3; rewards 30, 5, 30, 5.
    # λ = 1: visiting all costs 40 m and earns 70 (objective 30); skipping 1 and 3 forces the
    # diagonal 0-2? No diagonal edge, so the best is the whole square (30) vs home-0-home
    # (2 * 5 = 10 m from home: 30 - 10 = 20). Optimum: the square, objective 30.
    pos = [[5, 0, 0], [10, 5, 0], [5, 10, 0], [0, 5, 0], [0, 0, 0]]
    g = graph_from(pos, [(0, 1), (1, 2), (2, 3), (3, 0), (0, 4)], home=4)
    cl = metric_closure(g, np.array([4, 0, 1, 2, 3]))
    reward = np.array([0, 30, 5, 30, 5.0])
    exact = solve(cl, reward, 1.0, 1000, (), method="exact")
    assert objective(exact, 1.0) == pytest.approx(70 - (2 * np.hypot(5, 0) + 4 * np.hypot(5, 5)))
    ort = solve(cl, reward, 1.0, 1000, (), time_limit_s=1)
    assert objective(ort, 1.0) == pytest.approx(objective(exact, 1.0))
    walk = expand(cl, ort.order)
    assert walk[0] == 4 and walk[-1] == 4 and 4 not in walk[1:-1]


def _small_instance(seed, n=6):
    rng = np.random.default_rng(seed)
    pos = np.vstack([rng.uniform(0, 30, (n, 3)), [[0, 0, 0]]])
    edges = [(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < 0.5]
    edges += [(i, i + 1) for i in range(n - 1)] + [(0, n), (n - 1, n)]
    edges = sorted(set(edges))
    sem = rng.uniform(0, 8, len(edges)) * (rng.random(len(edges)) < 0.4)
    g = graph_from(pos, edges, home=n, sem=sem)
    cl = metric_closure(g, np.array([n, *range(n)]))
    return cl, np.concatenate([[0], rng.uniform(0, 60, n)])


SMALL_CASES = {1.0: (1000.0, (1000.0,)), 0.5: (120.0, (6.0,)), 2.0: (200.0, (3.0,))}


@pytest.mark.parametrize("seed", range(4))
def test_ortools_finds_the_exact_optimum_on_small_instances(seed):
    cl, reward = _small_instance(seed)
    for lam, (L, Ls) in SMALL_CASES.items():
        exact = solve(cl, reward, lam, L, Ls, method="exact")
        ort = solve(cl, reward, lam, L, Ls, time_limit_s=1.0)
        assert ort.length_m <= L + 1e-6 and ort.restricted_m[0] <= Ls[0] + 1e-6
        assert objective(ort, lam) == pytest.approx(objective(exact, lam), abs=1e-3)


def test_budget_and_semantic_limit_bind():
    # Two rich nodes, one behind a street (each edge there flies 10 m above it).
    pos = [[10, 0, 5], [20, 0, 5], [0, 10, 5], [0, 0, 0]]
    g = graph_from(pos, [(0, 1), (0, 3), (2, 3)], home=3, sem=[[10.0], [0.0], [0.0]])
    cl = metric_closure(g, np.array([3, 0, 1, 2]))
    reward = np.array([0, 100, 100, 100.0])
    free = solve(cl, reward, 0.1, 1000, (100.0,), method="exact")
    limited = solve(cl, reward, 0.1, 1000, (15.0,), method="exact")
    assert 2 in free.order and 2 not in limited.order        # node 1 -> 2 crosses the street
    assert limited.restricted_m[0] <= 15.0
    short = solve(cl, reward, 0.1, 30.0, (100.0,), method="exact")
    assert short.length_m <= 30.0


def _random_instance(seed, n=30):
    rng = np.random.default_rng(seed)
    pos = np.vstack([rng.uniform(0, 60, (n, 3)), [[0, 0, 0]]])
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    edges = sorted({(i, j) for i in range(n + 1) for j in range(i + 1, n + 1) if d[i, j] < 22}
                   | {(i, i + 1) for i in range(n)})
    sem = rng.uniform(0, 8, len(edges)) * (rng.random(len(edges)) < 0.3)
    g = graph_from(pos, edges, home=n, sem=sem)
    return rng, g, metric_closure(g, np.array([n, *range(n)]))


@pytest.mark.parametrize("seed", range(3))
def test_the_search_is_deterministic_within_its_work_limits(seed):
    rng, g, cl = _random_instance(seed)
    reward = np.concatenate([[0], rng.uniform(0, 40, len(cl.nodes) - 1)])
    a = solve(cl, reward, 0.3, 300.0, (20.0,), time_limit_s=60.0, seed=3)
    b = solve(cl, reward, 0.3, 300.0, (20.0,), time_limit_s=60.0, seed=3)
    assert a.order == b.order and len(a.order) > 3
    assert a.length_m <= 300.0 + 1e-6 and a.restricted_m[0] <= 20.0 + 1e-6


@pytest.mark.parametrize("stage, seed, lam", [("gls", 6, 1.0), ("ruin", 1, 0.5),
                                              ("ruin", 3, 0.5)])
def test_each_solver_stage_is_needed(stage, seed, lam):
    # Instances (found by search) where the solver reaches the exact optimum only with the
    # stage: OR-Tools' guided local search where the insertion's first stop does not pay
    # for its flight out and back, ruin-and-recreate where the local search is stuck.
    cl, reward = _small_instance(seed)
    L, Ls = SMALL_CASES[lam]
    exact = objective(solve(cl, reward, lam, L, Ls, method="exact"), lam)
    full = solve(cl, reward, lam, L, Ls, time_limit_s=20.0)
    without = solve(cl, reward, lam, L, Ls, time_limit_s=20.0,
                    stages=SOLVER_STAGES - {stage})
    assert objective(full, lam) == pytest.approx(exact, abs=1e-3)
    assert objective(without, lam) < exact - 1.0
