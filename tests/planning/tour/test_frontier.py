"""Budget-driven planning and the certainty-vs-length frontier (planning.tour.orienteering.budget_tours,
planning.pipeline.plan_frontier, `gcs plan --frontier`)."""

import json

import numpy as np
import pytest

from planning.tour.orienteering import budget_tours, expand, metric_closure
from planning.pipeline import evaluate, make_plan, plan_frontier, plan_nbv
from planning.tour.polish import StopGains, TourObjective
from test_orienteering import graph_from
from test_polish import views_of


def _line_instance():
    # Home at x = 0; views every 5 m along x at 5..40. Each view sees its own 4 points from
    # its own segment (v = 1: one view fills a point), so f = 4 per view taken and the best
    # tour within a budget B flies out as far as B allows: stops at 5..floor(B/2 / 5) * 5.
    n = 8
    pos = [[5.0 * (i + 1), 0, 0] for i in range(n)] + [[0, 0, 0]]
    edges = [(i, i + 1) for i in range(n - 1)] + [(0, n)]
    g = graph_from(pos, edges, home=n)
    cl = metric_closure(g, np.array([n, *range(n)]))
    pairs = [(i, 4 * i + j, 1, 1.0) for i in range(n) for j in range(4)]
    return g, cl, views_of(pairs, n + 1, 4 * n)


def test_budget_tours_fill_each_budget_with_the_optimum():
    g, cl, v = _line_instance()
    F = TourObjective(cl, v, 1, patch=1.0, lambda_=1e-6, home_vertex=g.home)
    gains = StopGains(cl, v, 1, patch=1.0)
    budgets = [9.0, 10.0, 31.0, 80.0]
    tours = budget_tours(cl, gains.fresh, budgets, (), F)
    for b, t, views in zip(budgets, tours, (0, 1, 3, 8)):
        assert F.length(t) <= b + 1e-9
        walk = set(expand(cl, t)) - {g.home}
        assert len(walk) == views                         # the hand-solved optimum
        assert F(t) + 1e-6 * F.length(t) == pytest.approx(4.0 * views)


def test_frontier_beats_nbv_and_is_deterministic(house):
    _, site = house
    budgets = (150.0, 300.0)
    a = plan_frontier(site, budgets)
    b = plan_frontier(site, budgets)
    assert [t.positions.tolist() for _, t in a] == [t.positions.tolist() for _, t in b]
    nbv = plan_nbv(site)
    _, _, curve = evaluate(site, nbv)
    last = 0.0
    for budget, traj in a:
        assert traj.length_m <= budget + 1e-6
        cert = evaluate(site, traj)[0]["certainty"]
        # NBV's prefix as flown (not even counting its way home) at the plan's length.
        k = np.searchsorted(curve[:, 0], traj.length_m, side="right") - 1
        assert cert >= curve[k, 1]
        assert cert >= last                    # more length never gives less
        last = cert


def test_cli_frontier_writes_the_plans_side_by_side(house, tmp_path):
    from gcs.workflow import plan_frontier as run_frontier
    mission, site = house
    result = make_plan(mission, baselines=False, site=site)
    data = run_frontier(result, tmp_path, budgets_m=(120.0, 240.0))
    written = json.loads((tmp_path / "frontier" / "frontier.json").read_text())
    assert written["frontier"] == json.loads(json.dumps(data["frontier"]))
    assert (tmp_path / "frontier" / "frontier.png").stat().st_size > 0
    assert len(data["frontier"]) == 2 and len(data["nbv_curve"]) > 0
    for row in data["frontier"]:
        plan = json.loads(open(row["plan"]).read())
        assert plan["metrics"]["path_length_m"] <= row["budget_m"] + 1e-6
        assert plan["frontier_budget_m"] == row["budget_m"]


def _nbv_closed(site):
    """NBV's curve (length, certainty per capture) and each prefix's length with NBV's own
    way home (a plan NBV could fly if stopped there)."""
    from planning.pipeline import nbv_prefixes
    flown, closed, cert = nbv_prefixes(site)
    return np.column_stack([flown, cert]), closed


def test_nbv_walk_once_per_site_and_inputs(house):
    """The NBV baseline and the frontier's third start share one walk per site; a copy of the
    site with another L_eucl (``dataclasses.replace`` shares the memo) gets its own."""
    import dataclasses
    from planning.pipeline import site_nbv_walk
    _, site = house
    walk = site_nbv_walk(site)
    n = len(site.memo)
    assert site_nbv_walk(site) == walk and len(site.memo) == n
    m = site.mission
    half = dataclasses.replace(site, mission=dataclasses.replace(m, optimization=dataclasses.replace(
        m.optimization, max_length_m=0.5 * m.optimization.max_length_m)))
    assert half.memo is site.memo
    short = site_nbv_walk(half)
    assert short != walk and len(site.memo) == n + 1
    assert plan_nbv(half).length_m <= 0.5 * m.optimization.max_length_m + 1e-6
    assert site_nbv_walk(site) == walk


def test_budgets_at_nbvs_own_lengths_beat_its_flyable_prefixes(house):
    """The strict claim, made honest: at the length of an NBV prefix plus its way home (a
    plan NBV could fly), the budget-driven plan of exactly that length is at least as
    certain. Checked at NBV's prefixes just short of 100, 150 and 200 m, where a uniform
    ladder compares them with the plan of the budget below."""
    _, site = house
    curve, closed = _nbv_closed(site)
    picks = [int(np.flatnonzero(closed < mark)[-1]) for mark in (100.0, 150.0, 200.0)]
    budgets = tuple(float(closed[k]) for k in picks)
    plans = plan_frontier(site, budgets)
    assert [b for b, _ in plans] == list(budgets)
    for k, (b, traj) in zip(picks, plans):
        assert traj.length_m <= b + 1e-6
        assert evaluate(site, traj)[0]["certainty"] >= curve[k, 1]


def test_short_budgets_reach_the_small_stops_near_home():
    # Home at x = 0; small views at 5 and 10 m (1 point each), one large view at 100 m
    # (10 points). The reward-node cap keeps only the large one (what reward_nodes does on a
    # big site); a 25 m budget can reach only the small ones, so without the near-home nodes
    # it flies nothing, with them both (f = 2, hand-solved). A 250 m budget takes all three
    # (the way out passes the small views: a tour's score counts what it flies through).
    from planning.tour.orienteering import near_home_nodes
    from planning.tour.rewards import Coverage

    pos = [[5.0, 0, 0], [10.0, 0, 0], [100.0, 0, 0], [0, 0, 0]]
    g = graph_from(pos, [(3, 0), (0, 1), (1, 2)], home=3)
    pairs = [(0, 0, 1, 1.0), (1, 1, 1, 1.0)] + [(2, 2 + j, 1, 1.0) for j in range(10)]
    v = views_of(pairs, 4, 12)
    bounds = Coverage(v, 1).upper_bounds()[:3]
    taken = np.array([3, 2])                       # home, then the capped reward nodes
    near = near_home_nodes(g, bounds, taken, count=5, budgets_m=[25.0])
    assert near.tolist() == [0, 1]                 # 100 m away is out of a 25 m round trip
    assert near_home_nodes(g, bounds, taken, count=1, budgets_m=[25.0]).tolist() == [0]
    # Shares from the shortest budget up: a 12 m trip reaches only the view at 5 m.
    assert near_home_nodes(g, bounds, taken, count=2, budgets_m=[12.0, 25.0]).tolist() == [0, 1]

    budgets = [25.0, 250.0]
    for nodes, extra, want in ((np.array([3, 2]), None, (0, 12)),
                               (np.array([3, 0, 1, 2]), {1, 2}, (2, 12))):
        cl = metric_closure(g, nodes)
        F = TourObjective(cl, v, 1, patch=1.0, lambda_=1e-6, home_vertex=g.home)
        gains = StopGains(cl, v, 1, patch=1.0)
        tours = budget_tours(cl, gains.fresh, budgets, (), F, near_home=extra,
                             near_home_budget_m=25.0)
        for b, t, f in zip(budgets, tours, want):
            assert F.length(t) <= b + 1e-9
            assert F(t) + 1e-6 * F.length(t) == pytest.approx(f)


def test_long_budgets_under_a_street_limit_beat_nbvs_flyable_prefixes():
    """The L-shape (street ≤ 15 m): insertion alone stalled at 539 m / 0.373 from 550 m on,
    while next-best-view's walk, spending the street's metres differently, reached 0.382;
    its walk is a third start of the budget tours, and every budget plan is at least as
    certain as NBV's longest flyable prefix no longer than the budget."""
    from planning.config import load_mission
    from planning.pipeline import prepare

    site = prepare(load_mission("missions/lshape.toml").with_overrides(time_limit_s=1.5))
    curve, closed = _nbv_closed(site)
    # Also NBV's best prefix of at most 175 m, at its exact length: the last one behind
    # (0.999) while the benchmark rounded its budget down to 0.1 m (tools/bench_plan.py).
    k = int(np.flatnonzero(closed <= 175.0)[np.argmax(curve[closed <= 175.0, 1])])
    budgets = (float(closed[k]), 550.0, 1000.0)
    plans = plan_frontier(site, budgets)
    assert [b for b, _ in plans] == list(budgets)
    for b, traj in plans:
        assert traj.length_m <= b + 1e-6
        nbv_best = float(curve[closed <= b, 1].max())
        assert evaluate(site, traj)[0]["certainty"] >= nbv_best
