"""Capture-sequence overlap graph and its repair (planning/plan/connectivity.py), on hand-solved
instances: surface points on a line, cameras above them, visibility written by hand."""

from __future__ import annotations

import numpy as np
import pytest

from planning.plan import connectivity as C


def _pairs(sets: list[range | list[int]]) -> tuple[np.ndarray, np.ndarray]:
    vp = np.concatenate([np.full(len(s), i) for i, s in enumerate(sets)]).astype(np.int32)
    sp = np.concatenate([np.asarray(list(s), int) for s in sets]).astype(np.int32)
    return vp, sp


# 200 surface points along x at 0.1 m, z = 0; cameras 10 m above x = 0..19.
POINTS = np.column_stack([np.arange(200) * 0.1, np.zeros(200), np.zeros(200)])


def _above(x: float) -> np.ndarray:
    return np.array([x, 0.0, 10.0])


def test_min_shared_points_is_an_area():
    assert C.min_shared_points(0.6) == 39                       # ceil(14 / 0.36)
    assert C.min_shared_points(0.3) == 156
    assert C.min_shared_points(10.0) == 5                       # never fewer than 5


def test_components_follow_shared_points_and_window():
    # Views 0, 1 share 30 points; 1, 2 share 10 (below N = 20); 2, 3 share 30.
    sets = [range(0, 40), range(10, 80), range(70, 120), range(90, 160)]
    vp, sp = _pairs(sets)
    cen = np.array([_above(2), _above(4.5), _above(9.5), _above(12.5)])
    g = C.capture_overlap_graph(np.arange(4), cen, vp, sp, 4, POINTS, min_shared=20, window=10)
    assert g.components == 2
    assert g.labels.tolist() == [0, 0, 1, 1]
    assert g.consecutive_breaks().tolist() == [1]
    assert g.largest_fraction() == 0.5
    # Views 0 and 2, 0 and 3, 1 and 3 share nothing: no window link bridges the break.
    shared = dict(zip(map(tuple, g.pairs.tolist()), g.shared.tolist()))
    assert shared[(0, 1)] == 30 and shared[(1, 2)] == 10 and shared[(2, 3)] == 30
    # Window 1 (consecutive only) gives the same graph; a window that skips nothing else.
    g1 = C.capture_overlap_graph(np.arange(4), cen, vp, sp, 4, POINTS, 20, window=1)
    assert g1.components == 2 and len(g1.pairs) == 3


def test_window_link_bridges_a_weak_consecutive_pair():
    # Capture order 0, 1, 2: 0 and 1 share nothing, but 0 and 2 share 50 (within window 2),
    # and 1 and 2 share 30.
    sets = [range(0, 60), range(130, 200), range(10, 160)]
    vp, sp = _pairs(sets)
    cen = np.array([_above(3), _above(13), _above(8)])
    g2 = C.capture_overlap_graph(np.arange(3), cen, vp, sp, 3, POINTS, 20, window=2)
    assert g2.components == 1
    g1 = C.capture_overlap_graph(np.arange(3), cen, vp, sp, 3, POINTS, 20, window=1)
    assert g1.components == 2


def test_views_from_opposite_sides_are_not_matchable():
    # Both see points 0-99 (x 0..9.9 m); one camera far left low, one far right low: the two
    # view directions at every point differ by far more than 30°.
    vp, sp = _pairs([range(100), range(100)])
    cen = np.array([[-20.0, 0.0, 3.0], [30.0, 0.0, 3.0]])
    g = C.capture_overlap_graph(np.arange(2), cen, vp, sp, 2, POINTS, 20)
    assert g.shared.tolist() == [0] and g.components == 2
    near = np.array([[4.0, 0.0, 10.0], [6.0, 0.0, 10.0]])        # 11° apart at most
    g = C.capture_overlap_graph(np.arange(2), near, vp, sp, 2, POINTS, 20)
    assert g.shared.tolist() == [100] and g.components == 1


def test_repair_takes_the_fewest_transit_photos_that_chain_the_break():
    # Waypoints: 0 home (no view), 1 capture view A, 2-4 transits (views T1-T3), 5 capture
    # view B, 6 home. A-T2 and T2-B overlap; A-B, A-T3, T1-B do not.
    sets = [range(0, 50),       # A
            range(20, 70),      # T1
            range(25, 95),      # T2
            range(60, 120),     # T3
            range(70, 130)]     # B
    vp, sp = _pairs(sets)
    capture = np.array([False, True, False, False, False, True, False])
    view = np.array([-1, 0, 1, 2, 3, 4, -1])
    pos = np.array([[0, 0, 0], _above(2.5), _above(4.5), _above(6), _above(9), _above(10),
                    [0, 0, 0]], float)
    # Components only (anchor=False): the anchoring is the next test's.
    rep = C.repair_captures(capture, view, pos, vp, sp, 5, POINTS, min_shared=20,
                            anchor=False)
    assert rep.before.components == 2
    assert rep.after.components == 1
    assert rep.added.tolist() == [3]                              # T2 only
    assert rep.capture.tolist() == [False, True, False, True, False, True, False]


def test_repair_leaves_a_connected_sequence_alone_and_reports_what_it_cannot_fix():
    sets = [range(0, 50), range(20, 70), range(150, 200)]
    vp, sp = _pairs(sets)
    pos = np.array([_above(2), _above(4), _above(17)])
    ok = C.repair_captures(np.array([True, True, False]), np.arange(3), pos, vp, sp, 3,
                           POINTS, 20)
    assert ok.added.size == 0 and ok.after.components == 1
    # No transit between the two captures: nothing to add, the break stays (and is reported).
    broken = C.repair_captures(np.array([True, False, True]), np.array([0, -1, 2]), pos, vp,
                               sp, 3, POINTS, 20)
    assert broken.added.size == 0 and broken.after.components == 2


def test_a_photo_linked_to_one_other_only_is_unanchored():
    # Links 0-1, 1-2, 2-3, 1-3: 1, 2, 3 form a triangle; 0 hangs on 1 alone (the L-shape's
    # first photo: 191 inliers with its one neighbour, 15 2D-3D candidates, not registered).
    sets = [range(0, 40), range(10, 90), range(50, 120), range(60, 130)]
    vp, sp = _pairs(sets)
    cen = np.array([_above(2), _above(5), _above(8.5), _above(9.5)])
    g = C.capture_overlap_graph(np.arange(4), cen, vp, sp, 4, POINTS, 20)
    assert g.components == 1
    assert g.degree().tolist() == [1, 3, 2, 2]
    assert g.unanchored().tolist() == [0]


def test_anchoring_adds_a_transit_photo_and_drops_a_leaf_it_cannot_anchor():
    # Waypoints: home, A, T (transit), B, C, home. Links A-B, B-C, A-T, T-B; C meets only B
    # and there is no transit after it.
    sets = [range(0, 60), range(20, 80), range(30, 100), range(75, 140)]   # A, T, B, C
    vp, sp = _pairs(sets)
    capture = np.array([False, True, False, True, True, False])
    view = np.array([-1, 0, 1, 2, 3, -1])
    pos = np.array([[0, 0, 0], _above(3), _above(5), _above(6.5), _above(10.75), [0, 0, 0]],
                   float)
    rep = C.repair_captures(capture, view, pos, vp, sp, 4, POINTS, min_shared=20)
    assert rep.before.components == 1 and rep.before.unanchored().tolist() == [0, 1, 2]
    assert rep.added.tolist() == [2]                              # T: triangle A-T-B
    assert rep.dropped.tolist() == [4]                            # C: a leaf on B
    assert rep.after.components == 1 and rep.after.unanchored().size == 0
    # Never below three photos: with T unavailable nothing is dropped, the risk is reported.
    rep = C.repair_captures(capture, np.array([-1, 0, -1, 2, 3, -1]), pos, vp, sp, 4, POINTS,
                            min_shared=20)
    assert rep.added.size == 0 and rep.dropped.size == 0
    assert rep.after.unanchored().tolist() == [0, 1, 2]


def test_connect_trajectory_marks_added_photos_as_views_and_costs_no_length():
    from planning.plan.trajectory import from_poses

    sets = [range(0, 50), range(20, 70), range(25, 95), range(60, 120), range(70, 130)]
    vp, sp = _pairs(sets)

    class V:                                                      # the fields the stage reads
        pass

    views = V()
    views.vp, views.sp, views.n_views = vp, sp, 5
    pos = np.array([_above(2.5), _above(4.5), _above(6), _above(9), _above(10)])
    traj = from_poses(np.array([0.0, 0.0, 0.0]), pos, np.zeros(5), np.full(5, -90.0),
                      np.array([True, False, False, False, True]), np.arange(5))
    out, m = C.connect_trajectory(traj, views, np.array([0, 4]), POINTS, spacing_m=0.1,
                                  hold_s=1.0, certainty=lambda t: 0.5, window=10)
    # spacing 0.1 m → N = ceil(14 / 0.01) = 1400 > any overlap here: nothing links, nothing
    # can be repaired; the metrics say so.
    assert m["min_shared_points"] == 1400 and m["components"] == 2 and m["repair_images"] == 0
    out, m = C.connect_trajectory(traj, views, np.array([0, 4]), POINTS, spacing_m=0.84,
                                  hold_s=2.0, certainty=lambda t: float(t.n_images))
    # N = ceil(14 / 0.84²) = 20: T2 (waypoint 4 = home, climb, then pose 2) joins A and B;
    # A-T2-B has no triangle, so T1 (linked with A and T2) and T3 (with T2 and B) anchor it.
    assert m["min_shared_points"] == 20
    assert m["components_before_repair"] == 2 and m["components"] == 1
    assert m["unanchored_captures"] == 0 and m["repair_dropped_images"] == 0
    assert m["repair_images"] == 3 and m["repair_hold_s"] == 6.0
    assert m["repair_length_m"] == pytest.approx(0.0)
    assert m["repair_certainty_change"] == pytest.approx(3.0)
    assert out.n_images == 5 and out.kind[4] == "view" and out.capture[3:6].all()
    assert np.array_equal(out.positions, traj.positions)


def test_report_shows_the_predicted_number_of_models():
    from gcs.report import metrics_rows

    con = {"window": 10, "min_shared_points": 23, "components": 2, "repair_images": 3}
    rows = dict(metrics_rows({"metrics": {"connectivity": con}}))
    assert rows["predicted SfM models (sequential matching)"] == \
        "2 (window 10, >= 23 shared points, 3 transit photo(s) added)"
    assert "predicted SfM models (sequential matching)" not in dict(metrics_rows({"metrics": {}}))
