"""Heuristics (Eq. 5–6, segments) and the greedy additive rewards (Algorithm 1)."""

import numpy as np
import pytest

from planning.viewpoints.heuristics import (N_SEGMENTS, SEG_DISCARDED, SEG_FRONTAL, angle_reward,
                                            distance_reward,
                                 observation_segments)
from planning.plan.quality import reconstructability
from planning.tour.rewards import SetObjective, greedy_rewards, naive_greedy_rewards
from planning.viewpoints.visibility import Views


def test_distance_reward_eq5():
    d_max = 20.0
    assert distance_reward([0.0, 19.99], d_max).tolist() == [1.0, 1.0]
    assert distance_reward([40.01, 100.0], d_max).tolist() == [0.0, 0.0]
    assert distance_reward([30.0], d_max)[0] == pytest.approx(0.5)      # half-way down
    d = np.linspace(20, 40, 50)
    assert np.all(np.diff(distance_reward(d, d_max)) <= 1e-12)         # monotone fall-off


def test_angle_reward_eq6():
    assert angle_reward([0.0, 14.9], 15, 75).tolist() == [1.0, 1.0]
    assert angle_reward([75.1, 89.0], 15, 75).tolist() == [0.0, 0.0]
    assert angle_reward([45.0], 15, 75)[0] == pytest.approx(0.5)


def test_segments_split_the_ring_by_azimuth():
    n = np.tile([0.0, -1.0, 0.0], (6, 1))                   # a south-facing wall
    rays = []
    for az in (0, 90, 180, 270):                            # along the wall, up, back, down
        a = np.radians(az)
        t1, t2 = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
        d = np.cos(np.radians(40)) * n[0] + np.sin(np.radians(40)) * (np.cos(a) * t1
                                                                       + np.sin(a) * t2)
        rays.append(d)
    rays += [n[0], np.cos(np.radians(80)) * n[0] + np.sin(np.radians(80)) * np.array([1, 0, 0])]
    rays = np.array(rays)
    alpha = np.degrees(np.arccos(np.einsum("ij,ij->i", rays, n)))
    seg = observation_segments(rays, n, alpha, 15, 75)
    assert len(set(seg[:4].tolist())) == 4 and set(seg[:4].tolist()) <= {1, 2, 3, 4}
    assert seg[4] == SEG_FRONTAL and seg[5] == SEG_DISCARDED


def random_views(rng, n_views=25, n_points=60, density=0.3):
    mask = rng.random((n_views, n_points)) < density
    vp, sp = np.nonzero(mask)
    k = len(vp)
    return Views(vp.astype(np.int32), sp.astype(np.int32), rng.uniform(2, 30, k).astype(np.float32),
                 rng.uniform(0, 80, k).astype(np.float32), rng.integers(0, 6, k).astype(np.int8),
                 rng.random(k), np.zeros(n_views), np.zeros(n_views), n_views, n_points)


@pytest.mark.parametrize("seed", range(6))
def test_lazy_greedy_equals_naive_greedy(seed):
    v = random_views(np.random.default_rng(seed))
    lazy, naive = greedy_rewards(v, 3), naive_greedy_rewards(v, 3)
    # Same picks while gains are positive, same rewards, same final coverage.
    k = int((naive.reward > 1e-12).sum())
    assert lazy.order[:k].tolist() == naive.order[:k].tolist()
    assert np.allclose(lazy.reward, naive.reward)
    assert np.allclose(lazy.coverage, naive.coverage)
    assert lazy.evaluations < len(v.yaw_deg) ** 2          # lazy saves evaluations


@pytest.mark.parametrize("seed", range(4))
def test_additive_rewards_sum_to_the_objective(seed):
    v = random_views(np.random.default_rng(100 + seed))
    g = greedy_rewards(v, 2)
    # Rewards are non-increasing in greedy order (diminishing returns) ...
    r = g.reward[g.order]
    assert np.all(np.diff(r) <= 1e-9)
    # ... and every greedy prefix's rewards add up to the objective of that prefix.
    for k in (1, 3, 7, 15):
        assert reconstructability(v, g.order[:k], 2) == pytest.approx(r[:k].sum())


def test_hand_solved_two_views():
    # Point 0 seen by view 0 (segment 1, I = 1) and view 1 (same segment, I = 0.5);
    # point 1 only by view 1 (segment 2, I = 1). v = 2.
    v = Views(np.array([0, 1, 1], np.int32), np.array([0, 0, 1], np.int32),
              np.ones(3, np.float32), np.full(3, 30, np.float32), np.array([1, 1, 2], np.int8),
              np.array([1.0, 0.5, 1.0]), np.zeros(2), np.zeros(2), 2, 2)
    g = greedy_rewards(v, 2)
    # View 1 first (0.25 + 0.5 = 0.75 > 0.5); then view 0 improves point 0's segment 1 from
    # 0.25 to 0.5: gain 0.25. Total 1.0 = 0.5 (point 0) + 0.5 (point 1).
    assert g.order.tolist() == [1, 0]
    assert g.reward.tolist() == pytest.approx([0.25, 0.75])
    assert reconstructability(v, [0, 1], 2) == pytest.approx(1.0)


@pytest.mark.parametrize("seed", range(4))
def test_set_objective_deltas_and_removal_losses_match_the_definition(seed):
    rng = np.random.default_rng(200 + seed)
    v = random_views(rng)
    f = SetObjective(v, 3)
    for _ in range(5):
        s = rng.choice(v.n_views, size=int(rng.integers(1, v.n_views)), replace=False)
        full = reconstructability(v, s, 3)
        assert f.value(s) == pytest.approx(full)
        loss = f.removal_losses(s)
        for i in s:
            rest = s[s != i]
            assert loss.get(int(i), 0.0) == pytest.approx(full - reconstructability(v, rest, 3),
                                                          abs=1e-9)
        # A move's change, from the keys it touches only, equals the change of f.
        st = f.state(s)
        gone = s[:3]
        new = np.setdiff1d(np.arange(v.n_views), s)[:2]
        after = np.concatenate([s[3:], new])
        assert st.value + f.delta(st, gone, new) == pytest.approx(
            reconstructability(v, after, 3), abs=1e-9)
        for i in new:
            assert f.gain(st, int(i)) == pytest.approx(
                reconstructability(v, np.append(s, i), 3) - full, abs=1e-9)
    assert f.value([]) == 0.0


def _f_with_prior(v: Views, prior: np.ndarray, s, vpp: int) -> float:
    """The definition, by brute force: per point, the best of the photos already taken
    (``prior``) and of the views in S per observation segment, summed and capped at 1."""
    best = prior.copy()
    for k in np.flatnonzero(np.isin(v.vp, np.asarray(s, np.int64))):
        if v.seg[k] < N_SEGMENTS and v.reward[k] > 0:
            j, g = v.sp[k], v.seg[k]
            best[j, g] = max(best[j, g], v.reward[k] / vpp)
    return float(np.minimum(best.sum(axis=1), 1.0).sum())


@pytest.mark.parametrize("seed", range(3))
def test_photos_already_taken_count_in_every_objective(seed):
    """A follow-up flight's earlier photos (Views.prior): Coverage (greedy, quality) and
    SetObjective (the tour's true objective: value, gain, delta, removal losses) all start
    from them, exactly as the definition says."""
    from dataclasses import replace

    rng = np.random.default_rng(300 + seed)
    v = random_views(rng)
    prior = np.where(rng.random((v.n_points, N_SEGMENTS)) < 0.3,
                     rng.random((v.n_points, N_SEGMENTS)) / 3, 0.0)
    vp = replace(v, prior=prior)
    f = SetObjective(vp, 3)
    assert _f_with_prior(v, prior, [], 3) > 0
    assert f.value([]) == pytest.approx(_f_with_prior(v, prior, [], 3))
    for _ in range(4):
        s = rng.choice(v.n_views, size=int(rng.integers(2, v.n_views)), replace=False)
        full = _f_with_prior(v, prior, s, 3)
        assert f.value(s) == pytest.approx(full)
        assert reconstructability(vp, s, 3) == pytest.approx(full)
        loss = f.removal_losses(s)
        for i in s:
            assert loss.get(int(i), 0.0) == pytest.approx(
                full - _f_with_prior(v, prior, s[s != i], 3), abs=1e-9)
        st = f.state(s)
        gone, new = s[:2], np.setdiff1d(np.arange(v.n_views), s)[:2]
        assert st.value + f.delta(st, gone, new) == pytest.approx(
            _f_with_prior(v, prior, np.concatenate([s[2:], new]), 3), abs=1e-9)
        for i in new:
            assert f.gain(st, int(i)) == pytest.approx(
                _f_with_prior(v, prior, np.append(s, i), 3) - full, abs=1e-9)
    # The greedy's rewards are gains over the prior: they add up to f(all) − f(prior).
    g = greedy_rewards(vp, 3)
    assert g.reward.sum() == pytest.approx(_f_with_prior(v, prior, np.arange(v.n_views), 3)
                                           - _f_with_prior(v, prior, [], 3))
