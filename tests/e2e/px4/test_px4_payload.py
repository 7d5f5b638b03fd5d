"""Photos on the real autopilot: PX4 SITL (×10) with the simulated camera and gimbal beside it.

One PX4 for the module, started with its gimbal manager and the payload (gcs.sim.payload) on
its payload and gimbal links; each test flies the small orbit plan (six captures) from home
and back, so the next flies from the same spot. PX4 itself decides when to shoot and where the
gimbal points (DO_DIGICAM_CONTROL, GIMBAL_DEVICE_SET_ATTITUDE); the GCS listens on PX4's API
link, as `gcs fly` does, for the camera's CAMERA_IMAGE_CAPTURED that PX4 forwards.
"""

import asyncio
import json
import math
from types import SimpleNamespace

import pytest

from gcs import mission_items as M
from gcs import mavlink_ids as mav
from gcs.geofence import fence_items
from gcs.link import open_link
from gcs.photos import download_photos
from gcs.session import command
from gcs.sim import gimbal as G
from gcs.upload import upload
from link_fixtures import make_plan, payload_options, run, skip_without_px4, start_px4
from planning.geodesy import LocalFrame
from planning.proxy.photos import read_drone_xmp, read_gps_exif

pytestmark = [pytest.mark.px4, skip_without_px4()]

SPEED = 10.0
PLAN = make_plan(n_views=6)
CAPTURES = [w for w in PLAN["waypoints"] if w["capture"]]
FRAME = LocalFrame.from_origin(*(PLAN["frame"][k] for k in ("origin_lat_deg", "origin_lon_deg",
                                                            "origin_alt_m")))
# PX4 holds 1 s at each capture waypoint with a 1 m acceptance radius, then shoots: the photo
# is where PX4's estimate puts the vehicle then (hold wander, altitude acceptance 0.8 m).
POSITION_TOL_M = 3.0
YAW_TOL_DEG = 5.0
FLIGHT_TIMEOUT_S = 120.0
DOWNLOAD_TIMEOUT_S = 60.0       # a handful of 10 kB photos: ~1 s either way when it works


@pytest.fixture(scope="module")
def px4(tmp_path_factory):
    work = tmp_path_factory.mktemp("px4_payload")
    # the synthetic house at the plan's origin, as the orbit's target: real renders, labels
    sitl = start_px4(PLAN, work, speed=SPEED, payload=payload_options(PLAN, work, scene="house"))
    sitl.work = work
    try:
        yield sitl
    finally:
        sitl.stop()


async def _fly(px4, link) -> list:
    """Upload and fly PLAN until PX4 has landed and disarmed; the CAMERA_IMAGE_CAPTURED heard
    on the API link meanwhile (MavlinkMessage: system_id, component_id, fields_json)."""
    heard = []

    async def listen():
        async for msg in link.direct.subscribe_message("CAMERA_IMAGE_CAPTURED"):
            heard.append(msg)
    listener = asyncio.ensure_future(listen())
    try:
        await upload(link, M.build_items(PLAN), fence_items(PLAN))
        await command(link, link.action.arm, "arm")
        await command(link, link.mission_raw.start_mission, "start_mission",
                      expect_mode="MISSION")
        async with asyncio.timeout(FLIGHT_TIMEOUT_S):
            async for armed in link.telemetry.subscribe_armed():
                if not armed:
                    break
            # the last photo is rendered and announced after its shot
            while len(px4.payload.shots()) < len(CAPTURES) or \
                    len(heard) < sum(not s["dropped"] for s in px4.payload.shots()):
                await asyncio.sleep(0.1)
        await asyncio.sleep(0.5)        # nothing more may come
    finally:
        listener.cancel()
    return heard


def _fields(msg) -> dict:
    return json.loads(msg.fields_json)


def test_each_capture_item_gives_one_photo_where_and_as_planned(px4):
    sysid = px4.instance + 1

    async def go():
        async with open_link(px4.url) as link:
            await link.wait_ready(timeout_s=60)
            # the camera protocol through PX4: CAMERA_INFORMATION from the plan's camera
            info = asyncio.ensure_future(_first(link, "CAMERA_INFORMATION"))
            await asyncio.sleep(0.1)                # subscribed before the request goes out
            ack = await link.direct.send_command(_command(sysid, mav.COMP_ID_CAMERA,
                                                          mav.REQUEST_MESSAGE,
                                                          mav.MSG_ID_CAMERA_INFORMATION))
            return json.loads(ack.fields_json), await info, await _fly(px4, link)
    ack, info, heard = run(go())

    assert ack["result"] == mav.RESULT_ACCEPTED
    cam = PLAN["camera"]
    assert (info["resolution_h"], info["resolution_v"]) == (cam["image_width_px"],
                                                            cam["image_height_px"])
    assert info["focal_length"] == pytest.approx(cam["focal_length_mm"])
    assert info["flags"] & mav.CAMERA_CAP_FLAGS_CAPTURE_IMAGE

    shots = px4.payload.shots()
    photos = px4.payload.photos()
    assert [s["command"] for s in shots] == ["DO_DIGICAM_CONTROL"] * len(CAPTURES)
    assert not [r for r in px4.payload.records() if r["kind"] == "repeat"]   # every ack in time
    assert [p.name for p in photos] == [f"IMG_{k:05d}.jpg" for k in range(len(CAPTURES))]
    for w, p in zip(CAPTURES, photos):
        side = json.loads(p.with_suffix(".json").read_text())
        assert math.dist(side["enu_m"], w["enu_m"]) < POSITION_TOL_M, (p.name, side, w)
        assert side["pitch_deg"] == pytest.approx(w["gimbal_pitch_deg"], abs=0.5)
        assert abs((side["yaw_deg"] - w["yaw_deg"] + 180) % 360 - 180) < YAW_TOL_DEG
        xmp = read_drone_xmp(p)                     # DJI's gimbal angles, read back as ours
        assert xmp.vendor == "DJI"
        assert xmp.gimbal_pitch_deg == pytest.approx(side["pitch_deg"], abs=0.01)
        assert xmp.gimbal_yaw_deg % 360 == pytest.approx(side["yaw_deg"], abs=0.01)
        lat, lon, alt = read_gps_exif(p)
        assert math.dist(FRAME.to_enu(lat, lon, alt)[0], side["enu_m"]) < 0.05
        assert (p.parent / "labels" / (p.stem + ".png")).exists()

    # one CAMERA_IMAGE_CAPTURED per photo, from the camera (PX4's system, component 100)
    assert {(m.system_id, m.component_id) for m in heard} == {(sysid, mav.COMP_ID_CAMERA)}
    got = [_fields(m) for m in heard]
    assert [f["image_index"] for f in got] == list(range(len(CAPTURES)))
    assert [f["file_url"] for f in got] == [p.name for p in photos]
    for f, p in zip(got, photos):
        side = json.loads(p.with_suffix(".json").read_text())
        assert f["capture_result"] == 1
        # MAVSDK's CameraServer carries the position as float degrees: 1e-7 deg (1 cm) apart
        assert abs(f["lat"] - round(side["lat_deg"] * 1e7)) <= 1
        assert abs(f["lon"] - round(side["lon_deg"] * 1e7)) <= 1
        assert f["alt"] == pytest.approx(side["alt_m"] * 1000, abs=2)
        yaw, pitch, _ = G.euler_deg(tuple(f["q"]))
        assert pitch == pytest.approx(side["pitch_deg"], abs=0.1)
        assert abs((yaw - side["yaw_deg"] + 180) % 360 - 180) < 0.1


def test_photos_download_through_px4_and_over_the_cameras_own_link(px4, tmp_path):
    """The GCS's download_photos (MAVLink FTP) fetches the camera's folder both ways: through
    PX4's forwarding (FTP aimed at component 100) and over the camera's own link."""
    payload = px4.payload

    def files(folder):
        return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*.*")}
    want = files(payload.photo_dir)
    assert any(n.startswith("labels/") for n in want)

    async def through_px4():
        async with open_link(px4.url) as link:
            await link.ftp.set_target_compid(mav.COMP_ID_CAMERA)
            async with asyncio.timeout(DOWNLOAD_TIMEOUT_S):
                return await download_photos(link, tmp_path / "via_px4")

    async def own_link():
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.ftp import FtpAsync
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(payload.ftp_url)
            async with asyncio.timeout(10):         # the camera answers our first heartbeat
                while not (systems := await m.get_systems()):
                    await asyncio.sleep(0.1)
            ftp = FtpAsync(systems[0])
            await ftp.set_target_compid(mav.COMP_ID_CAMERA)
            async with asyncio.timeout(DOWNLOAD_TIMEOUT_S):
                return await download_photos(SimpleNamespace(ftp=ftp), tmp_path / "own")

    for dest, counts in (("via_px4", run(through_px4())), ("own", run(own_link()))):
        assert files(tmp_path / dest) == want, dest          # photos, sidecars, labels
        assert counts["new"] == counts["listed"] == len(CAPTURES)


async def _first(link, name: str) -> dict:
    async with asyncio.timeout(10):
        async for msg in link.direct.subscribe_message(name):
            return json.loads(msg.fields_json)


def _command(sysid: int, compid: int, command_id: int, *params: float):
    from mavsdk.asyncio.plugins.mavlink_direct import MavlinkMessage
    fields = {"target_system": sysid, "target_component": compid, "command": command_id,
              "confirmation": 0, **{f"param{i + 1}": 0.0 for i in range(7)}}
    fields.update({f"param{i + 1}": float(v) for i, v in enumerate(params)})
    return MavlinkMessage(message_name="COMMAND_LONG", system_id=0, component_id=0,
                          target_system_id=sysid, target_component_id=compid,
                          fields_json=json.dumps(fields))


def test_gcs_flight_with_lost_shots_is_not_complete_and_refly_takes_exactly_those(px4, tmp_path):
    """`gcs fly` on PX4 whose camera silently loses every third shot: the flight is flown to
    the end but not complete, the summary names captures 2 and 5 (0-based), and
    `--refly-missed` flies those two and nothing else (the camera's counter goes on: shots 7
    and 8 are kept), each photo confirmed where it was planned."""
    from gcs.captures import missed_captures
    from gcs.flightlog import read_log
    from gcs.session import FlyOptions, fly
    from link_fixtures import write_plan_dir

    payload = px4.start_payload(payload_options(PLAN, px4.work, "gcs_dropping", drop_every=3))
    d = write_plan_dir(tmp_path / "plan", PLAN)
    opts = FlyOptions(speed_factor=SPEED, discover_timeout_s=60, ready_timeout_s=60)
    first = run(fly(d, px4.url, opts))
    assert not first["complete"] and first["items_reached"] == first["items_total"]
    assert first["captures_confirmed"] == 4
    assert [m["capture"] for m in first["captures_missed"]] == [2, 5]
    # the camera acknowledged every shot (PX4 repeated none) and lost the third and the sixth
    assert [r["shot"] for r in payload.shots() if r["dropped"]] == [3, 6]
    assert not [r for r in payload.records() if r["kind"] == "repeat"]
    again = run(fly(d, px4.url, FlyOptions(**{**opts.__dict__, "refly_missed": True})))
    assert again["complete"], again
    assert again["captures_planned"] == again["captures_confirmed"] == 2
    recs = read_log(d / "flight_log.jsonl")
    last = max(i for i, r in enumerate(recs) if r["kind"] == "session")
    said = [r for r in recs[last:] if r["kind"] == "photo"]
    assert [r["capture"] for r in said] == [2, 5]
    assert all(r["distance_m"] < POSITION_TOL_M for r in said)
    assert missed_captures(recs) == []
