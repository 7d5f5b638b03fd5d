"""The House plan (planning.pipeline, what `gcs plan missions/house.toml` writes) on the real
autopilot: PX4 SITL at the plan's home, ×10, one PX4 for the module (stopped in a finally),
with the simulated camera and gimbal on its payload links (gcs.sim.payload, photos at a quarter
of the camera's size: 78 of them come through PX4's FTP forwarding).

Uploaded and downloaded back from PX4, item by item against the plan; then flown to the end:
every capture reached and confirmed by the camera, the photos downloaded from it, each taken
where and as planned; landed and disarmed, the flight log complete.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from gcs import mission_items as M
from gcs.flightlog import read_log
from gcs.geofence import fence_items
from gcs.link import open_link
from gcs.session import FlyOptions, fly
from gcs.upload import from_mavsdk, plan_params, push_params, upload
from link_fixtures import run, skip_without_px4, start_px4
from planning.config import load_mission
from planning.geodesy import LocalFrame
from planning.plan_file import as_plan
from planning.proxy.photos import read_pose

pytestmark = [pytest.mark.px4, pytest.mark.slow, skip_without_px4()]

HOUSE = Path(__file__).resolve().parents[3] / "missions" / "house.toml"
SPEED = 10.0


@pytest.fixture(scope="module")
def house(tmp_path_factory):
    from planning.pipeline import make_plan, write_plan_dir
    d = tmp_path_factory.mktemp("house")
    write_plan_dir(d, make_plan(load_mission(HOUSE), baselines=False))
    plan = json.loads((d / "plan.json").read_text())
    from gcs.sitl import PayloadOptions
    px4 = start_px4(plan, d, speed=SPEED,
                    payload=PayloadOptions(d / "camera", plan_dir=d, photo_scale=0.25))
    try:
        yield d, plan, px4
    finally:
        px4.stop()


def test_house_uploads_and_reads_back_from_px4_as_planned(house):
    d, plan, px4 = house
    sorties = M.build_sorties(plan)
    assert len(sorties) == 1
    items = sorties[0]

    async def go():
        async with open_link(px4.url, discover_timeout_s=60) as link:
            await link.wait_ready(timeout_s=60)
            params = await push_params(link, plan_params(plan))
            await upload(link, items, fence_items(plan))        # read back + compared inside
            return params, from_mavsdk(await link.mission_raw.download_mission())
    params, got = run(go())

    lat0, lon0, alt0 = as_plan(plan).home_geodetic
    assert params["GF_MAX_VER_DIST"] == pytest.approx(plan["geofence"]["max_altitude_m"] - alt0)
    top = max(w["alt_m"] for w in plan["waypoints"]) - alt0
    assert params["RTL_RETURN_ALT"] >= top and params["GF_ACTION"] == 3
    lf = LocalFrame.from_origin(lat0, lon0, alt0)
    assert len(got) == len(items)
    nav = [i for i, it in enumerate(got) if it.command == M.NAV_WAYPOINT]
    body = plan["waypoints"][1:-1]
    assert len(nav) == len(body)
    assert {got[i].frame for i in nav} == {6}           # PX4 answers GLOBAL_RELATIVE_ALT_INT
    for w, i in zip(body, nav):
        it = got[i]
        want = lf.to_enu(w["lat_deg"], w["lon_deg"], w["alt_m"])[0]
        have = lf.to_enu(it.x / 1e7, it.y / 1e7, it.z + alt0)[0]
        assert math.dist(want, have) < 0.01, (i, want, have)
        if w.get("capture"):
            assert it.param4 == pytest.approx(w["yaw_deg"] % 360.0, abs=1e-3)
            gimbal, photo = got[i - 1], got[i + 1]
            assert gimbal.command == M.DO_GIMBAL_MANAGER_PITCHYAW
            assert gimbal.param1 == pytest.approx(w["gimbal_pitch_deg"], abs=1e-3)
            assert photo.command == M.IMAGE_START_CAPTURE and photo.param3 == 1   # one shot
        elif w.get("kind") == "transit":
            assert math.isnan(it.param4)                # free heading
    assert sum(it.command == M.IMAGE_START_CAPTURE for it in got) == plan["metrics"]["images"]
    assert got[0].command == M.NAV_TAKEOFF and got[-1].command == M.NAV_RETURN_TO_LAUNCH


@pytest.fixture(scope="module")
def house_flight(house):
    """The House flown to the end on the module's PX4: the session's summary (flown once, for
    the flight test and the flight-time check, whichever runs first)."""
    d, plan, px4 = house
    return run(fly(d, px4.url, FlyOptions(speed_factor=SPEED, discover_timeout_s=60,
                                          ready_timeout_s=60, download=True,
                                          download_labels=False)))


def test_house_flies_to_the_end_on_px4(house, house_flight):
    d, plan, px4 = house
    items = M.build_sorties(plan)[0]
    summary = house_flight
    assert summary["complete"] and summary["link_gaps"] == 0
    assert summary["items_reached"] == summary["items_total"] == len(items)
    n = plan["metrics"]["images"]
    # every photo confirmed by the camera beside PX4 and downloaded from it
    assert summary["captures_confirmed"] == summary["photos_downloaded"] == n
    assert summary["captures_missed"] == [] and summary["download"]["component"] == 100
    views = [w for w in plan["waypoints"] if w["capture"]]
    frame = as_plan(plan).frame
    photos = sorted((d / "photos").glob("*.jpg"))
    assert len(photos) == n
    for w, p in zip(views, photos):       # taken where and as planned: PX4's position, gimbal
        pose = read_pose(p, frame)
        assert np.linalg.norm(pose.position_enu - w["enu_m"]) < 3.0
        assert pose.pitch_deg == pytest.approx(w["gimbal_pitch_deg"], abs=2.0)
    recs = read_log(d / "flight_log.jsonl")
    kinds = [r["kind"] for r in recs]
    for k in ("session", "vehicle", "params", "upload", "sortie_start", "sortie_end"):
        assert kinds.count(k) == 1, k
    assert kinds.index("params") < kinds.index("upload") < kinds.index("sortie_start")
    assert [r["seq"] for r in recs if r["kind"] == "item"] == list(range(len(items)))
    assert [r["seq"] for r in recs if r["kind"] == "capture"] == M.capture_seqs(items)
    end = next(r for r in recs if r["kind"] == "sortie_end")
    assert not end["interrupted"] and end["reached"] == len(items)
    tel = [r for r in recs if r["kind"] == "telemetry"]
    assert any(r["in_air"] for r in tel)
    assert not tel[-1]["armed"] and not tel[-1]["in_air"]       # landed and disarmed ...
    lat0, lon0, alt0 = as_plan(plan).home_geodetic
    home = LocalFrame.from_origin(lat0, lon0, alt0)
    assert math.hypot(*home.to_enu(tel[-1]["lat_deg"], tel[-1]["lon_deg"], alt0)[0][:2]) < 2.0
    assert recs[-1]["kind"] == "summary" and recs[-1]["complete"]


# ±20 % of the plan's estimate (planning.plan.flight_time: a stop, hold and photo at every capture,
# trapezoidal legs at the acceleration that matches PX4's jerk-limited ones). The cruise-only
# estimate it replaced was 19-25 % short of PX4's clock on the House.
FLIGHT_TIME_RATIO = (0.8, 1.2)


def test_house_flight_time_against_the_estimate(house_flight):
    """PX4's own (simulated) clock from mission start to disarmed against the plan's estimate
    at 1×: the same as wall time × speed when PX4 keeps up, and robust when it does not."""
    assert house_flight["complete"], house_flight
    est, flown = house_flight["estimated_flight_time_s"], house_flight["vehicle_flight_time_s"]
    lo, hi = FLIGHT_TIME_RATIO
    assert lo * est <= flown <= hi * est, (flown, est, house_flight["flight_time_s"])
