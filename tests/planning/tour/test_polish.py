"""Tour polish on the true objective (planning.tour.polish): it fixes what additive rewards get wrong,
never makes a tour worse, and keeps every budget."""

import numpy as np
import pytest

from planning.tour.orienteering import expand, metric_closure, solve
from planning.tour.polish import TourObjective, polish_tour
from planning.plan.quality import reconstructability
from planning.viewpoints.visibility import Views
from test_orienteering import _random_instance, graph_from


def views_of(pairs, n_views, n_points):
    """Views from (view, point, segment, reward) tuples."""
    a = np.asarray(pairs, float)
    k = len(a)
    return Views(a[:, 0].astype(np.int32), a[:, 1].astype(np.int32), np.ones(k, np.float32),
                 np.full(k, 10, np.float32), a[:, 2].astype(np.int8), a[:, 3],
                 np.zeros(n_views), np.zeros(n_views), n_views, n_points)


def test_polish_drops_a_stop_that_only_repeats_a_direction():
    # Views 0 and 1 sit 10 m apart and see points 0..9 from the SAME segment; view 2 sees
    # points 0..9 from another segment. v = 2: two segments fill each point.
    # Greedy rewards: view 0 (or 1) 5.0, view 2 5.0, the repeat 0.0 -- but a solver handed
    # rewards that double count (as additive rewards do off the greedy order) keeps both.
    # Home at (0,0,0); views on a line at x = 10, 20, 30 (view 2 at 20 between 0 and 1).
    pos = [[10, 0, 0], [30, 0, 0], [20, 0, 0], [0, 0, 0]]
    g = graph_from(pos, [(3, 0), (0, 2), (2, 1)], home=3)
    cl = metric_closure(g, np.array([3, 0, 1, 2]))
    pairs = [(0, j, 1, 1.0) for j in range(10)] + [(1, j, 1, 1.0) for j in range(10)] \
        + [(2, j, 2, 1.0) for j in range(10)]
    v = views_of(pairs, 4, 10)
    F = TourObjective(cl, v, 2, patch=1.0, lambda_=0.1, home_vertex=3)
    start = (0, 1, 3, 2, 0)                 # home -> view0 -> view2 -> view1 -> back
    out = polish_tour(start, F, 1000.0, ())
    walk = expand(cl, out)
    assert 1 not in walk                    # the far repeat is gone (saves 20 m for nothing)
    assert F(out) == pytest.approx(10.0 - 0.1 * 40.0)
    assert F(out) > F(start)


@pytest.mark.parametrize("seed", range(4))
def test_polish_never_worsens_the_tour_and_keeps_the_budgets(seed):
    rng, g, cl = _random_instance(seed, n=25)
    n_views, n_points = g.n_vertices, 80
    k = 600
    vp_sp = np.unique(np.column_stack([rng.integers(0, n_views - 1, k),
                                       rng.integers(0, n_points, k)]), axis=0)  # a view sees
    m = len(vp_sp)                                                               # a point once
    pairs = np.column_stack([vp_sp, rng.integers(0, 5, m), rng.random(m)])
    v = views_of(pairs, n_views, n_points)
    reward = np.concatenate([[0.0], rng.uniform(0, 3, len(cl.nodes) - 1)])   # misleading
    L, Ls = 250.0, (15.0,)
    tour = solve(cl, reward, 0.05, L, Ls, time_limit_s=5.0)
    F = TourObjective(cl, v, 3, patch=1.0, lambda_=0.05, home_vertex=g.home)
    out = polish_tour(tour.order, F, L, Ls, time_limit_s=5.0)
    assert F(out) >= F(tour.order) - 1e-9
    a, b = np.array(out[:-1]), np.array(out[1:])
    assert cl.eucl[a, b].sum() <= L + 1e-6 and cl.sem[0, a, b].sum() <= Ls[0] + 1e-6
    assert out[0] == 0 and out[-1] == 0
    # F really is f over every vertex the expanded walk visits, minus λ · length.
    walk = [x for x in expand(cl, out) if x != g.home]
    assert F(out) == pytest.approx(reconstructability(v, np.unique(walk), 3)
                                   - 0.05 * cl.eucl[a, b].sum())
