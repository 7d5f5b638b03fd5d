"""The random-walk baseline on a hand-made camera graph with two restricted labels (Delft's
street_side and parking): it keeps no restricted limits, but its way-home bookkeeping must
still take a w_sem with one column per label (it failed on two before)."""

import numpy as np

from planning.tour.baselines import random_walk
from planning.tour.graph import CameraGraph


def _square_graph(n_labels: int) -> CameraGraph:
    # Viewpoints 0-2 on a 10 m square with home (3) at its fourth corner, 4 m up.
    pos = np.array([[0, 0, 4], [10, 0, 4], [10, 10, 4], [0, 10, 0]], float)
    edges = np.array([[0, 1], [1, 2], [0, 3], [2, 3]])
    w = np.linalg.norm(pos[edges[:, 0]] - pos[edges[:, 1]], axis=1)
    w_sem = np.tile(np.arange(1, n_labels + 1, dtype=float), (len(edges), 1))
    return CameraGraph(edges=edges, w_eucl=w, w_sem=w_sem, overlap=np.full(len(edges), 0.8),
                       positions=pos, home=3, n_view_edges=2)


def test_random_walk_is_a_closed_walk_within_the_budget_for_any_number_of_labels():
    for n_labels in (0, 1, 2, 3):
        g = _square_graph(n_labels)
        for seed in range(3):
            walk = random_walk(g, 40.0, seed)
            assert walk[0] == walk[-1] == g.home and len(walk) > 2
            edge = {frozenset(map(int, e)): k for k, e in enumerate(g.edges)}
            length = sum(g.w_eucl[edge[frozenset((a, b))]] for a, b in zip(walk, walk[1:]))
            assert length <= 40.0 + 1e-9
