"""Additive rewards from the submodular objective by greedy selection (paper §3.5, Eq. 7, Alg. 1).

f(T) = Σ_j min(1, Σ_{i∈T} I_ij / v) caps each surface point's reward at 1 and needs at least v
good views to get there. Algorithm 1 orders all viewpoints greedily by marginal gain and
records each one's gain at the moment it is taken: these gains I_i^add are additive rewards
whose sum over any greedy prefix equals f of that prefix, which turns the problem into a
standard orienteering problem (Roberts et al.).

Parallax (observation segments): Algorithm 1 subtracts |H ∩ Seg_i|, the number of (point,
segment) pairs of view i that are already observed. Counted as 1 each, that penalty dwarfs the
rewards (at most 1/v per pair) and turns almost every later view negative (on the House only
23 of 1,708 viewpoints kept a positive reward). We keep the idea — repeated observation
directions must not add up — in a bounded form: per surface point and segment only the best
view counts, f(T) = Σ_j min(1, Σ_s max_{i∈T, seg(i,j)=s} I_ij / v). A view from a direction
already covered earns only its improvement over the best view from there, so v views must come
from distinct segments to reach the cap, and no reward is negative (456 House viewpoints keep
one). f is a truncated facility-location function: monotone and submodular.

Marginal gains only shrink as the selected set grows (f is submodular), so lazy
("accelerated") greedy evaluation is exact: a stale upper bound that still tops
the heap after re-evaluation is the true maximum.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from ..viewpoints.heuristics import N_SEGMENTS
from ..viewpoints.visibility import Views


@dataclass(frozen=True, eq=False)
class GreedyResult:
    """order: (I,) viewpoints in greedy order; reward: (I,) I_i^add per viewpoint (by index);
    coverage: (J,) min(1, R_j) after all viewpoints; evaluations: gain evaluations made."""

    order: np.ndarray
    reward: np.ndarray
    coverage: np.ndarray
    evaluations: int


class Coverage:
    """Incremental state of the objective: R_j and the seen (point, segment) set H, empty or
    from the photos already taken (``views.prior``).

    ``gain(i)`` is view i's marginal reward against the current state, ``add(i)`` takes it.
    Shared by the greedy (Algorithm 1) and the NBV baseline."""

    def __init__(self, views: Views, views_per_point: int):
        n = views.n_views
        a = views.reward / float(views_per_point)
        useful = (a > 0) & (views.seg < N_SEGMENTS)
        order = np.argsort(views.vp[useful], kind="stable")
        self.vp = views.vp[useful][order]
        self.sp = views.sp[useful][order]
        self.a = a[useful][order]
        self.key = self.sp.astype(np.int64) * N_SEGMENTS + views.seg[useful][order]
        self.ptr = np.searchsorted(self.vp, np.arange(n + 1))
        self.R = np.zeros(views.n_points)
        self.best = np.zeros(views.n_points * N_SEGMENTS)
        if views.prior is not None:        # photos already taken (Views.prior)
            self.best = np.asarray(views.prior, float)[:, :N_SEGMENTS].reshape(-1).copy()
            self.R = self.best.reshape(views.n_points, N_SEGMENTS).sum(axis=1)
        self.n_views = n

    def upper_bounds(self) -> np.ndarray:
        """Gain of every view against the empty state (valid upper bounds forever after)."""
        return np.bincount(self.vp, weights=np.minimum(self.a, 1.0), minlength=self.n_views)

    def gain(self, i: int) -> float:
        """View ``i``'s marginal reward against the current state (never negative)."""
        s = slice(self.ptr[i], self.ptr[i + 1])
        imp = np.maximum(self.a[s] - self.best[self.key[s]], 0.0)
        r = self.R[self.sp[s]]
        return float(np.sum(np.minimum(1.0, r + imp) - np.minimum(1.0, r)))

    def add(self, i: int) -> None:
        """Take view ``i``: R and the best value per (point, segment) updated."""
        s = slice(self.ptr[i], self.ptr[i + 1])
        k = self.key[s]
        imp = np.maximum(self.a[s] - self.best[k], 0.0)
        self.R[self.sp[s]] += imp
        self.best[k] = np.maximum(self.best[k], self.a[s])


@dataclass(eq=False)
class SetState:
    """A view set S as :class:`SetObjective` sees it: membership (I,), best value per (point,
    segment) key (J·5,), R per point (J,), and f(S)."""

    inside: np.ndarray
    best: np.ndarray
    R: np.ndarray
    value: float


class SetObjective:
    """f(S) of any view set from scratch (not incremental), for searches that also remove views.

    Shares :class:`Coverage`'s sorted per-view arrays; one evaluation costs O(pairs of S)."""

    def __init__(self, views: Views, views_per_point: int):
        c = Coverage(views, views_per_point)
        self.ptr, self.key, self.a, self.vp = c.ptr, c.key, c.a, c.vp
        self.n_points = views.n_points
        self.n_views = views.n_views
        # What the photos already taken give per (point, segment) key (Views.prior): every
        # set's value starts from it.
        self.prior = (c.best.copy() if views.prior is not None
                      else np.zeros(self.n_points * N_SEGMENTS))
        # The same pairs sorted by (point, segment) key, for deltas over the touched keys.
        o = np.argsort(self.key, kind="stable")
        self._kv, self._ka = self.vp[o], self.a[o]
        self._kptr = np.searchsorted(self.key[o], np.arange(self.n_points * N_SEGMENTS + 1))

    @staticmethod
    def _ranges(lo: np.ndarray, n: np.ndarray) -> np.ndarray:
        return np.repeat(lo - np.concatenate([[0], np.cumsum(n)[:-1]]), n) + np.arange(n.sum())

    def state(self, selected) -> "SetState":
        """The set's membership, best value per (point, segment) and R per point."""
        idx = self._pairs(selected)
        best = self.prior.copy()
        np.maximum.at(best, self.key[idx], self.a[idx])
        inside = np.zeros(self.n_views, bool)
        inside[np.asarray(selected, np.int64)] = True
        R = best.reshape(self.n_points, N_SEGMENTS).sum(axis=1)
        return SetState(inside, best, R, float(np.minimum(R, 1.0).sum()))

    def gain(self, st: "SetState", i: int) -> float:
        """f(S ∪ {i}) − f(S), as :meth:`Coverage.gain` against the same state."""
        s = slice(self.ptr[i], self.ptr[i + 1])
        k = self.key[s]
        imp = np.maximum(self.a[s] - st.best[k], 0.0)
        r = st.R[k // N_SEGMENTS]
        return float(np.sum(np.minimum(1.0, r + imp) - np.minimum(1.0, r)))

    def delta(self, st: "SetState", removed, added) -> float:
        """f(S ∖ removed ∪ added) − f(S) from the keys the changed views touch only."""
        rem = np.asarray(list(removed), np.int64)
        add = np.asarray(list(added), np.int64)
        idx = self._pairs(np.concatenate([rem, add]))
        if len(idx) == 0:
            return 0.0
        K = np.unique(self.key[idx])
        lo = self._kptr[K]
        n = self._kptr[K + 1] - lo
        g = self._ranges(lo, n)
        was = st.inside[add]
        st.inside[rem] = False
        st.inside[add] = True
        vals = np.where(st.inside[self._kv[g]], self._ka[g], 0.0)
        st.inside[add] = was
        st.inside[rem] = True
        new_best = np.maximum(np.maximum.reduceat(vals, np.concatenate([[0], np.cumsum(n)[:-1]])),
                              self.prior[K])
        pts, inv = np.unique(K // N_SEGMENTS, return_inverse=True)
        dR = np.bincount(inv, weights=new_best - st.best[K], minlength=len(pts))
        R0 = st.R[pts]
        return float(np.sum(np.minimum(R0 + dR, 1.0) - np.minimum(R0, 1.0)))

    def _pairs(self, selected) -> np.ndarray:
        sel = np.unique(np.asarray(selected, np.int64))
        lo = self.ptr[sel]
        return self._ranges(lo, self.ptr[sel + 1] - lo)

    def value(self, selected) -> float:
        """f(S) of the view indices ``selected``."""
        return self.state(selected).value

    def removal_losses(self, selected) -> dict[int, float]:
        """f(S) − f(S ∖ {i}) for every i in S, in one vectorised pass (best and second-best
        view per point and segment). By submodularity, removing a set A loses at least the
        sum of its members' losses."""
        idx = self._pairs(selected)
        if len(idx) == 0:
            return {}
        k, a, vp = self.key[idx], self.a[idx], self.vp[idx]
        o = np.lexsort((-a, k))
        k, a, vp = k[o], a[o], vp[o]
        first = np.ones(len(k), bool)
        first[1:] = k[1:] != k[:-1]
        second = np.zeros(len(k))
        has2 = np.zeros(len(k), bool)
        has2[:-1] = first[:-1] & ~first[1:]
        second[np.flatnonzero(has2)] = a[np.flatnonzero(has2) + 1]
        top = np.flatnonzero(first)
        pts = k[top] // N_SEGMENTS
        prior = self.prior[k[top]]
        R = (self.prior.reshape(self.n_points, N_SEGMENTS).sum(axis=1)
             + np.bincount(pts, weights=np.maximum(a[top] - prior, 0.0), minlength=self.n_points))
        red = np.maximum(a[top] - np.maximum(second[top], prior), 0.0)
        loss = np.minimum(R[pts], 1.0) - np.minimum(R[pts] - red, 1.0)
        per_view = np.bincount(vp[top], weights=loss, minlength=len(self.ptr) - 1)
        return {int(i): float(per_view[i]) for i in np.unique(vp)}


def greedy_rewards(views: Views, views_per_point: int, candidates: np.ndarray | None = None
                   ) -> GreedyResult:
    """Lazy greedy over ``candidates`` (default: all viewpoints)."""
    n = views.n_views
    cov = Coverage(views, views_per_point)
    cand = np.arange(n) if candidates is None else np.asarray(candidates)
    bound = cov.upper_bounds()
    heap = [(-float(bound[i]), int(i)) for i in cand]
    heapq.heapify(heap)
    reward = np.zeros(n)
    order: list[int] = []
    evaluations = 0
    while heap:
        neg_b, i = heapq.heappop(heap)
        if -neg_b <= 0.0:
            # No remaining view gains anything (gains only shrink): they all get reward 0.
            order.append(i)
            order.extend(j for _, j in sorted(heap))
            break
        g = cov.gain(i)
        evaluations += 1
        if not heap or g >= -heap[0][0] - 1e-12:
            reward[i] = g
            order.append(i)
            cov.add(i)
        else:
            heapq.heappush(heap, (-g, i))
    return GreedyResult(np.asarray(order, np.int64), reward, np.minimum(cov.R, 1.0), evaluations)


def naive_greedy_rewards(views: Views, views_per_point: int) -> GreedyResult:
    """Reference implementation: re-evaluate every candidate at every step (tests only)."""
    n = views.n_views
    a_all = views.reward / float(views_per_point)
    R = np.zeros(views.n_points)
    best_a = np.zeros((views.n_points, N_SEGMENTS))
    left = set(range(n))
    reward = np.zeros(n)
    order = []
    rows = [np.flatnonzero((views.vp == i) & (a_all > 0) & (views.seg < N_SEGMENTS))
            for i in range(n)]

    def improvement(r):
        return np.maximum(a_all[r] - best_a[views.sp[r], views.seg[r]], 0.0)

    while left:
        best, best_g = None, 0.0
        for i in sorted(left):
            r = rows[i]
            g = float(np.sum(np.minimum(1, R[views.sp[r]] + improvement(r))
                             - np.minimum(1, R[views.sp[r]])))
            if best is None or g > best_g + 1e-12:
                best, best_g = i, g
        r = rows[best]
        R[views.sp[r]] += improvement(r)
        best_a[views.sp[r], views.seg[r]] = np.maximum(best_a[views.sp[r], views.seg[r]],
                                                       a_all[r])
        reward[best] = best_g
        order.append(best)
        left.remove(best)
    return GreedyResult(np.asarray(order), reward, np.minimum(R, 1.0), 0)
