"""plan.json → mission items and sorties (pure; no vehicle)."""

import math

import numpy as np
import pytest

from gcs import mission_items as M
from link_fixtures import make_plan
from planning.config import VehicleConfig
from planning.errors import InfeasiblePlan, InputError
from planning.plan_file import as_plan


def _commands(items):
    return [it.command for it in items]


def test_single_sortie_structure_and_values():
    plan = make_plan(n_views=4)
    items = M.build_items(plan)
    cmds = _commands(items)
    assert cmds[:4] == [M.NAV_TAKEOFF, M.DO_CHANGE_SPEED, M.DO_GIMBAL_MANAGER_CONFIGURE,
                        M.NAV_WAYPOINT]
    assert cmds[-2:] == [M.NAV_WAYPOINT, M.NAV_RETURN_TO_LAUNCH]
    assert cmds.count(M.IMAGE_START_CAPTURE) == 4
    assert [it.seq for it in items] == list(range(len(items)))
    assert [it.current for it in items] == [1] + [0] * (len(items) - 1)
    # every capture is preceded by its waypoint (with yaw and hold) and that by the gimbal item
    views = [w for w in plan["waypoints"] if w["capture"]]
    for k, seq in enumerate(M.capture_seqs(items)):
        wp, gim = items[seq - 1], items[seq - 2]
        w = views[k]
        assert wp.command == M.NAV_WAYPOINT and gim.command == M.DO_GIMBAL_MANAGER_PITCHYAW
        assert wp.x == round(w["lat_deg"] * 1e7) and wp.y == round(w["lon_deg"] * 1e7)
        home_alt = as_plan(plan).home_geodetic[2]
        assert wp.z == pytest.approx(w["alt_m"] - home_alt, abs=1e-6)
        assert wp.frame == M.FRAME_GLOBAL_RELATIVE_ALT
        assert wp.param1 == plan["vehicle"]["hold_s"]
        assert (wp.param4 - w["yaw_deg"] + 180.0) % 360.0 - 180.0 == pytest.approx(0, abs=1e-6)
        assert gim.param1 == w["gimbal_pitch_deg"]
    speed = items[1]
    assert speed.param2 == plan["vehicle"]["speed_m_s"]
    # transit waypoints leave the heading free
    assert math.isnan(items[3].param4)


def test_amsl_frame_and_mount_gimbal():
    plan = make_plan(n_views=3)
    rel = M.build_items(plan)
    amsl = M.build_items(plan, altitude_frame="amsl", gimbal="mount")
    home_alt = as_plan(plan).home_geodetic[2]
    rel_nav = [it for it in rel if it.command in (M.NAV_WAYPOINT, M.NAV_TAKEOFF)]
    amsl_nav = [it for it in amsl if it.command in (M.NAV_WAYPOINT, M.NAV_TAKEOFF)]
    assert all(it.frame == M.FRAME_GLOBAL for it in amsl_nav)
    np.testing.assert_allclose([a.z for a in amsl_nav], [r.z + home_alt for r in rel_nav])
    assert M.DO_MOUNT_CONTROL in _commands(amsl)
    assert M.DO_GIMBAL_MANAGER_PITCHYAW not in _commands(amsl)
    assert M.DO_GIMBAL_MANAGER_CONFIGURE not in _commands(amsl)
    with pytest.raises(InputError, match="allowed: relative, amsl"):
        M.build_items(plan, altitude_frame="agl")


def test_yaw_is_normalised_to_0_360():
    items = M.build_items(make_plan(n_views=8))
    yaws = [it.param4 for it in items if it.command == M.NAV_WAYPOINT and not math.isnan(it.param4)]
    assert yaws and all(0.0 <= y < 360.0 for y in yaws)


@pytest.mark.parametrize("limit", [20, 31, 64])
def test_item_limit_splits_into_sorties_covering_every_capture_once(limit):
    plan = make_plan(n_views=30, vehicle={"max_mission_items": limit})
    sorties = M.build_sorties(plan)
    assert len(sorties) > 1
    assert all(len(s) <= limit for s in sorties)
    for s in sorties:
        assert s[0].command == M.NAV_TAKEOFF and s[-1].command == M.NAV_RETURN_TO_LAUNCH
    # the captures of all sorties, in order, are exactly the plan's views
    views = [(round(w["lat_deg"] * 1e7), round(w["lon_deg"] * 1e7))
             for w in plan["waypoints"] if w["capture"]]
    flown = [(s[q - 1].x, s[q - 1].y) for s in sorties for q in M.capture_seqs(s)]
    assert flown == views


def test_later_sorties_enter_and_leave_at_transit_altitude():
    plan = make_plan(n_views=20, vehicle={"max_mission_items": 25})
    sorties = M.build_sorties(plan)
    top = max(w["alt_m"] for w in plan["waypoints"]) - as_plan(plan).home_geodetic[2]
    second = sorties[1]
    assert second[0].z == pytest.approx(top + M.TRANSIT_MARGIN_M)
    entry = next(it for it in second if it.command == M.NAV_WAYPOINT)
    assert entry.z == pytest.approx(top + M.TRANSIT_MARGIN_M)
    exit_ = sorties[0][-2]
    assert exit_.command == M.NAV_WAYPOINT and exit_.z == pytest.approx(top + M.TRANSIT_MARGIN_M)


def test_flight_time_splits_and_every_sortie_fits_the_battery():
    plan = make_plan(n_views=40)
    one = M.build_sorties(plan)
    assert len(one) == 1
    t_all = M.sortie_time_s(plan, one[0])
    budget = t_all / 2.5
    plan_b = make_plan(n_views=40, vehicle={"usable_flight_time_s": budget})
    sorties = M.build_sorties(plan_b)
    assert len(sorties) >= 3
    assert all(M.sortie_time_s(plan_b, s) <= budget for s in sorties)


def test_time_estimate_hand_solved():
    # home at ground, one capture 12 m up right above home: takeoff 12 m at 1.5 m/s = 8 s,
    # no horizontal leg, hold 1 s + capture 1 s, descent 12 m = 8 s -> 18 s.
    plan = make_plan(n_views=1, radius_m=0.0)
    for w in plan["waypoints"][1:-1]:
        w.update(enu_m=list(plan["waypoints"][0]["enu_m"]), lat_deg=plan["waypoints"][0]["lat_deg"],
                 lon_deg=plan["waypoints"][0]["lon_deg"], alt_m=plan["waypoints"][0]["alt_m"] + 12)
    items = M.build_items(plan)
    assert M.sortie_time_s(plan, items) == pytest.approx(8 + 1 + 1 + 8, abs=0.05)


def test_infeasible_when_one_waypoint_exceeds_the_battery():
    # 80 m out and back at 3 m/s is over a minute: no sortie fits the shortest battery allowed.
    plan = make_plan(n_views=4, radius_m=80.0, vehicle={"usable_flight_time_s": 30.0})
    with pytest.raises(InfeasiblePlan, match="usable_flight_time_s"):
        M.build_sorties(plan)


def test_plan_without_vehicle_uses_defaults():
    plan = make_plan(n_views=5, with_vehicle=False)
    items = M.build_items(plan)
    assert items[1].param2 == VehicleConfig().speed_m_s
    # home falls back to the first waypoint
    assert items[0].x == round(plan["waypoints"][0]["lat_deg"] * 1e7)
    assert len(M.build_sorties(plan)) == 1


def test_bad_plan_is_one_clear_error():
    plan = make_plan(n_views=2)
    plan["waypoints"][2]["alt_m"] = float("nan")
    with pytest.raises(InputError, match=r"waypoints\[2\].alt_m"):
        M.build_items(plan)


def test_same_item_round_trip_tolerances():
    items = M.build_items(make_plan(n_views=2))
    a = items[4]
    import dataclasses
    b = dataclasses.replace(a, z=np.float32(a.z).item(), param1=np.float32(a.param1).item())
    assert M.same_item(a, b)
    assert not M.same_item(a, dataclasses.replace(a, x=a.x + 1))
    assert not M.same_item(a, dataclasses.replace(a, param4=0.0))
