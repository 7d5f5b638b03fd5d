"""Plan geofence → fence items, and the containment test the simulator and pre-flight use."""

import pytest

from gcs import geofence as G
from gcs import mission_items as M
from link_fixtures import make_plan


def test_fence_items_inclusion_then_exclusions():
    plan = make_plan()
    items = G.fence_items(plan)
    inc = plan["geofence"]["inclusion"]
    exc = plan["geofence"]["exclusions"]
    assert len(items) == len(inc) + sum(len(e) for e in exc)
    assert [it.seq for it in items] == list(range(len(items)))
    assert all(it.mission_type == M.MISSION_TYPE_FENCE for it in items)
    assert [it.command for it in items[:len(inc)]] == [G.FENCE_INCLUSION] * len(inc)
    assert all(it.param1 == len(inc) for it in items[:len(inc)])
    assert [it.command for it in items[len(inc):]] == [G.FENCE_EXCLUSION] * len(exc[0])
    assert (items[0].x, items[0].y) == (round(inc[0][0] * 1e7), round(inc[0][1] * 1e7))


def test_closing_vertex_is_dropped_and_short_polygons_rejected():
    plan = make_plan()
    inc = plan["geofence"]["inclusion"]
    plan["geofence"]["inclusion"] = inc + [inc[0]]
    assert sum(it.command == G.FENCE_INCLUSION for it in G.fence_items(plan)) == len(inc)
    plan["geofence"]["exclusions"] = [inc[:2]]
    with pytest.raises(ValueError, match="at least 3 vertices"):
        G.fence_items(plan)


def test_fence_allows_the_plan_and_rejects_points_outside_or_excluded():
    plan = make_plan()
    fence = G.Fence.from_items(G.fence_items(plan))
    assert fence.violations(M.build_items(plan)) == []
    home = plan["waypoints"][0]
    assert fence.allows(home["lat_deg"], home["lon_deg"])
    excl = plan["geofence"]["exclusions"][0]
    c_lat = sum(v[0] for v in excl) / len(excl)
    c_lon = sum(v[1] for v in excl) / len(excl)
    assert not fence.allows(c_lat, c_lon)
    assert not fence.allows(home["lat_deg"] + 0.01, home["lon_deg"])


def test_mission_leaving_the_fence_is_reported_by_item():
    plan = make_plan(n_views=4)
    items = M.build_items(plan)
    fence = G.Fence.from_items(G.fence_items(plan))
    bad = list(items)
    k = M.capture_seqs(items)[1] - 1
    import dataclasses
    bad[k] = dataclasses.replace(bad[k], x=bad[k].x + 20000)     # ~220 m north
    v = fence.violations(bad)
    assert len(v) == 1 and f"item {k} " in v[0]


def test_plan_without_geofence_gets_a_hull_fence_around_all_waypoints():
    plan = make_plan(with_geofence=False)
    items = G.fence_items(plan)
    assert items and all(it.command == G.FENCE_INCLUSION for it in items)
    fence = G.Fence.from_items(items)
    assert all(fence.allows(w["lat_deg"], w["lon_deg"]) for w in plan["waypoints"])
