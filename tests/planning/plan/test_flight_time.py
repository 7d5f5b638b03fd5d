"""Flight-time model (planning.plan.flight_time): hand-solved legs, and the plan's estimate equal to
the per-sortie one the link splits by battery."""

import numpy as np
import pytest

from planning.plan.flight_time import CAPTURE_S, flight_time_s, leg_times_s


def test_trapezoid_and_triangle_legs_hand_solved():
    # 10 m at 3 m/s, 1.6 m/s²: two ramps of 2.8125 m fit, 10/3 + 3/1.6 = 5.2083 s.
    t = leg_times_s(np.array([[0, 0, 0], [10, 0, 0]]), np.array([True, True]), 3.0, 1.6)
    assert t[0] == pytest.approx(10 / 3 + 3 / 1.6)
    # 2 m stop to stop never reaches cruise: 2·sqrt(d/a).
    t = leg_times_s(np.array([[0, 0, 0], [2, 0, 0]]), np.array([True, True]), 3.0, 1.6)
    assert t[0] == pytest.approx(2 * np.sqrt(2 / 1.6))
    # Flying through both ends: distance over cruise speed.
    t = leg_times_s(np.array([[0, 0, 0], [10, 0, 0]]), np.array([False, False]), 3.0, 1.6)
    assert t[0] == pytest.approx(10 / 3)
    # A climb takes its vertical time when that is longer.
    t = leg_times_s(np.array([[0, 0, 0], [0, 0, 15]]), np.array([True, True]), 3.0, 1.6, 1.5)
    assert t[0] == pytest.approx(10.0)


def test_holds_and_captures_add_up():
    p = np.array([[0, 0, 0], [3, 0, 0], [6, 0, 0]])
    stops = np.array([True, True, True])
    base = leg_times_s(p, stops, 3.0).sum()
    assert flight_time_s(p, stops, 3.0, hold_s=1.0, captures=1) == pytest.approx(
        base + 3 * 1.0 + CAPTURE_S)


def test_sortie_estimate_stops_at_every_capture():
    """gcs.mission_items.sortie_time_s uses the stop-and-go model: against straight legs at
    cruise it costs v/a more per capture stop (two ramps of v/(2a))."""
    from gcs import mission_items as M
    from link_fixtures import VEHICLE, make_plan
    from planning.plan_file import as_plan
    plan = as_plan(make_plan(n_views=8))
    (items,) = M.build_sorties(plan)
    est = M.sortie_time_s(plan, items)
    enu = np.array([w.enu_m for w in plan.waypoints])
    cruise = np.linalg.norm(np.diff(enu, axis=0)[:, :2], axis=1).sum() / VEHICLE["speed_m_s"]
    ramps = 8 * VEHICLE["speed_m_s"] / 1.6
    assert est > cruise + 8 * (VEHICLE["hold_s"] + CAPTURE_S) + 0.9 * ramps
