"""Expected reconstruction quality before flight (paper requirement 5, §4.1.2, Fig. 7 and 10).

From the heuristics already computed for every viewpoint, any set of captured views is scored
without flying: per surface point the number of distinct observation segments seen (multi-view
configuration), the smallest incidence angle, the smallest distance and the GSD it gives; and
the certainty R(T) / J, where R is the objective the planner maximises (:mod:`planning.tour.rewards`:
per point, the best view of each observation segment, summed and capped at 1). Eq. 7 without
segments — which rewards any number of views from one direction — is reported beside it as
``certainty_eq7``.
"""

from __future__ import annotations

import numpy as np

from ..camera import CameraIntrinsics
from ..tour.rewards import Coverage
from ..viewpoints.heuristics import N_SEGMENTS
from ..viewpoints.visibility import Views


def reconstructability(views: Views, selected: np.ndarray, views_per_point: int) -> float:
    """R(T): the planner's objective over the views in ``selected`` (repeats count once)."""
    cov = Coverage(views, views_per_point)
    for i in np.unique(np.asarray(selected, np.int64)):
        cov.add(int(i))
    return float(np.minimum(cov.R, 1.0).sum())


def reconstructability_eq7(views: Views, selected: np.ndarray, views_per_point: int) -> float:
    """R(T) of Eq. 7 over the views in ``selected`` (indices; repeats count once)."""
    sel = np.zeros(views.n_views, bool)
    sel[np.asarray(selected, np.int64)] = True
    m = sel[views.vp]
    acc = np.bincount(views.sp[m], weights=views.reward[m] / views_per_point,
                      minlength=views.n_points)
    return float(np.minimum(acc, 1.0).sum())


def certainty_curve(views: Views, capture_order: np.ndarray, leg_lengths_m: np.ndarray,
                    views_per_point: int) -> np.ndarray:
    """(k, 2) [path length flown so far (m), certainty] after each capture in flight order.

    ``leg_lengths_m[c]`` is the distance flown from the previous capture (or home) to capture c.
    """
    order = np.asarray(capture_order, np.int64)
    if len(order) == 0 or views.n_points == 0:
        return np.zeros((0, 2))
    cov = Coverage(views, views_per_point)
    out = np.zeros((len(order), 2))
    for k, i in enumerate(order):
        cov.add(int(i))      # a repeated view adds nothing: best-per-segment is idempotent
        out[k, 1] = float(np.minimum(cov.R, 1.0).sum()) / views.n_points
    out[:, 0] = np.cumsum(leg_lengths_m)
    return out


def assess(views: Views, selected: np.ndarray, views_per_point: int, d_max_m: float,
           camera: CameraIntrinsics) -> tuple[dict, dict]:
    """Summary numbers and per-point arrays for the captured views ``selected``."""
    J = views.n_points
    sel = np.zeros(views.n_views, bool)
    sel[np.asarray(selected, np.int64)] = True
    m = sel[views.vp]
    sp, seg, alpha, dist = views.sp[m], views.seg[m], views.alpha_deg[m], views.dist_m[m]
    rewarded = (views.reward[m] > 0) & (seg < N_SEGMENTS)
    seen = np.zeros((J, N_SEGMENTS), bool)
    seen[sp[rewarded], seg[rewarded]] = True
    n_seg = seen.sum(axis=1)
    min_angle = np.full(J, np.inf)
    np.minimum.at(min_angle, sp, alpha)
    min_dist = np.full(J, np.inf)
    np.minimum.at(min_dist, sp, dist)
    min_angle[~np.isfinite(min_angle)] = np.nan
    min_dist[~np.isfinite(min_dist)] = np.nan
    gsd_cm = camera.gsd_at(min_dist) * 100.0
    R = reconstructability(views, selected, views_per_point)
    with np.errstate(invalid="ignore"):
        frac = lambda mask: float(np.mean(mask)) if J else 0.0
        predicted = {
            "R": R,
            "R_max": float(J),
            "certainty": R / J if J else 0.0,
        "certainty_eq7": reconstructability_eq7(views, selected, views_per_point) / J if J else 0.0,
            "surface_points": int(J),
            "fraction_seen": frac(np.isfinite(min_dist)),
            "fraction_segments_ge_2": frac(n_seg >= 2),
            "fraction_segments_ge_3": frac(n_seg >= 3),
            "fraction_angle_le_15": frac(min_angle <= 15.0),
            "fraction_angle_le_30": frac(min_angle <= 30.0),
            "fraction_distance_le_dmax": frac(min_dist <= d_max_m),
            "d_max_m": float(d_max_m),
            "median_gsd_cm": float(np.nanmedian(gsd_cm)) if np.isfinite(gsd_cm).any() else None,
        }
    per_point = {"surface_segments": n_seg.astype(np.int16), "surface_min_angle_deg": min_angle,
                 "surface_min_distance_m": min_dist, "surface_gsd_cm": gsd_cm}
    return predicted, per_point
