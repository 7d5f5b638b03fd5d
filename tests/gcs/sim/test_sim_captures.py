"""Photos counted when the camera confirms them, on the simulated vehicle over UDP.

The simulator's camera silently loses every fourth shot (``--camera-drop-every 4``: no photo,
no CAMERA_IMAGE_CAPTURED) while the mission flies on, as PX4 does without an answer from its
camera. The flight is then not complete, the summary and the log name exactly the lost
captures, and ``--refly-missed`` flies those and no other.
"""

import pytest

from gcs import mission_items as M
from gcs.captures import missed_captures
from gcs.flightlog import read_log
from gcs.session import FlyOptions, fly
from link_fixtures import Simulator, make_plan, run, write_plan_dir
from planning.errors import InputError

pytestmark = pytest.mark.sim


def test_dropped_shots_are_missed_and_reflown_alone(tmp_path):
    plan = make_plan(n_views=8)
    d = write_plan_dir(tmp_path / "plan", plan)
    dropped = [3, 7]                         # shots 4 and 8 of 8
    with Simulator(tmp_path, "--scene", "house", "--camera-drop-every", "4", plan_dir=d,
                   speed_factor=20) as sim:
        first = run(fly(d, sim.url, FlyOptions(download=True, speed_factor=20)))
        assert not first["complete"]
        assert first["captures_reached"] == 8 and first["captures_confirmed"] == 6
        assert [m["capture"] for m in first["captures_missed"]] == dropped
        assert "--refly-missed" in first["remedy"]
        assert first["photos_downloaded"] == 6
        assert missed_captures(read_log(d / "flight_log.jsonl")) == dropped

        # the re-flight takes those two and nothing else: two captures, each from its station
        # (the drop counter goes on: shots 9 and 10 are kept)
        again = run(fly(d, sim.url, FlyOptions(download=True, refly_missed=True,
                                               speed_factor=20)))
    assert again["complete"], again
    assert again["captures_planned"] == again["captures_confirmed"] == 2
    recs = read_log(d / "flight_log.jsonl")
    last = max(i for i, r in enumerate(recs) if r["kind"] == "session")
    assert recs[last]["refly"] == dropped
    said = [r for r in recs[last:] if r["kind"] == "photo"]
    assert [r["capture"] for r in said] == dropped
    assert all(r["distance_m"] < 1.5 for r in said)
    assert again["photos_downloaded"] == 8
    assert missed_captures(recs) == []
    with pytest.raises(InputError, match="nothing to fly again"):
        run(fly(d, "udpin://0.0.0.0:1", FlyOptions(refly_missed=True)))


def test_refly_route_hops_through_transit_or_follows_the_path():
    """A hand-checked route: captures 1 and 2 are neighbours (along the orbit is shorter than
    climbing out and back), 6 is far: a hop through the transit altitude."""
    from planning.plan_file import as_plan
    plan = as_plan(make_plan(n_views=8))
    (items, caps), = M.refly_sorties(plan, [6, 1, 2])
    assert caps == [1, 2, 6]
    nav = [it for it in items if it.command == M.NAV_WAYPOINT]
    transit = M.transit_altitude_m(plan)
    cap_wp = M.capture_waypoints(plan)
    # above 1, station 1, station 2, above 2, above 6, station 6, above 6
    assert [round(it.z, 1) for it in nav] == [
        round(transit, 1), round(plan.waypoints[cap_wp[1]].alt_m - plan.home_geodetic[2], 1),
        round(plan.waypoints[cap_wp[2]].alt_m - plan.home_geodetic[2], 1), round(transit, 1),
        round(transit, 1), round(plan.waypoints[cap_wp[6]].alt_m - plan.home_geodetic[2], 1),
        round(transit, 1)]
    assert len(M.capture_seqs(items)) == 3 and items[-1].command == M.NAV_RETURN_TO_LAUNCH
