"""The link against the real autopilot: PX4 SITL (SIH quad) in its own process, ×10.

One PX4 per module (started at the small test plan's home on a free instance, stopped in a
finally); each test leaves it landed and disarmed at home, so the next flies from the same
spot. Behaviour covered: pause/resume and RTL mid-mission, a 10 s link silence (a UDP relay that
drops everything), the geofence (uploaded, read back, an item outside refused before flight),
a plan split into two sorties by battery and resumed, and what PX4 refuses as the user sees it.
"""

import asyncio
import builtins
import dataclasses
import math
import os

import pytest

from gcs import mission_items as M
from gcs.errors import LinkError, UploadRejected
from gcs.flightlog import FlightLog, read_log
from gcs.geofence import Fence, fence_items
from gcs.link import open_link
from gcs.sitl import API_PORT
from gcs.session import FlyOptions, check_params, command, fly, vehicle_action, wait_mode
from gcs.upload import compare, from_mavsdk, upload
from link_fixtures import (UdpRelay, make_plan, run, skip_without_px4, start_px4,
                           write_plan_dir)
from planning.errors import InfeasiblePlan
from planning.plan_file import as_plan

pytestmark = [pytest.mark.px4, skip_without_px4()]

SPEED = 10.0
# Generous: the machine may be loaded by other jobs; PX4 then runs slower than ×10.
LANDED_TIMEOUT_S = 120.0


@pytest.fixture(scope="module")
def px4(tmp_path_factory):
    work = tmp_path_factory.mktemp("px4")
    sitl = start_px4(make_plan(), work, speed=SPEED, payload=True)
    try:
        yield sitl
    finally:
        sitl.stop()


async def _landed(link, timeout_s: float = LANDED_TIMEOUT_S) -> None:
    async with asyncio.timeout(timeout_s):
        async for armed in link.telemetry.subscribe_armed():
            if not armed:
                break
    async with asyncio.timeout(timeout_s):
        async for in_air in link.telemetry.subscribe_in_air():
            if not in_air:
                break


async def _until_item(link, seq: int, timeout_s: float = 60.0) -> int:
    async with asyncio.timeout(timeout_s):
        async for p in link.mission_raw.subscribe_mission_progress():
            if p.current >= seq:
                return p.current


def _dist_m(lat1, lon1, lat2, lon2) -> float:
    return math.hypot((lat1 - lat2) * 111_320.0,
                      (lon1 - lon2) * 111_320.0 * math.cos(math.radians(lat1)))


def test_pause_resume_then_rtl_mid_mission(px4, tmp_path):
    plan = make_plan(n_views=8)
    items = M.build_items(plan)
    caps = M.capture_seqs(items)
    home = as_plan(plan).home_geodetic

    async def go():
        async with open_link(px4.url) as link:
            await link.wait_ready(timeout_s=60)
            with FlightLog(tmp_path / "log.jsonl") as flog:
                await check_params(link, plan, flog)
                await upload(link, items, fence_items(plan))
                await command(link, link.action.arm, "arm")
                await command(link, link.mission_raw.start_mission, "start_mission",
                              expect_mode="MISSION")
                await _until_item(link, caps[1])
                assert await vehicle_action(link, flog, "hold", "test")
                assert await wait_mode(link, "HOLD", 10)
                # Braking from cruise takes a few seconds of PX4's time; on a loaded machine
                # PX4 runs slower than ×10, so wait for it to stand still (≤ 0.3 m/s) rather
                # than a fixed wall time (0.5 s gave 1.3 m of braking at load 4).
                async with asyncio.timeout(15):
                    async for v in link.telemetry.subscribe_velocity_ned():
                        if math.hypot(v.north_m_s, v.east_m_s) <= 0.3:
                            break
                p0 = await link.telemetry.position()
                c0 = (await link.mission_raw.mission_progress()).current
                await asyncio.sleep(1.5)                    # ~15 s of PX4's time
                p1 = await link.telemetry.position()
                c1 = (await link.mission_raw.mission_progress()).current
                drift = _dist_m(p0.latitude_deg, p0.longitude_deg, p1.latitude_deg,
                                p1.longitude_deg)
                assert await vehicle_action(link, flog, "resume", "test")
                resumed = await _until_item(link, c0 + 2)   # the mission goes on from there
                assert await vehicle_action(link, flog, "rtl", "test")
                assert await wait_mode(link, "RETURN_TO_LAUNCH", 10)
                top = 0.0
                async with asyncio.timeout(LANDED_TIMEOUT_S):
                    async for p in link.telemetry.subscribe_position():
                        top = max(top, p.relative_altitude_m)
                        if p.relative_altitude_m < 0.5 and top > 1:
                            break
                await _landed(link)
                end = await link.telemetry.position()
                last = (await link.mission_raw.mission_progress()).current
                return drift, c0, c1, resumed, top, end, last

    drift, c0, c1, resumed, top, end, last = run(go())
    # Held in place, the mission paused. Two single position fixes ~15 s of PX4's time apart
    # differ by PX4's hold wander plus their own noise: 1.03 m once on an idle VM (the bound
    # was 1.0 m); a mission going on at cruise would have moved ~40 m, so 2 m still tells.
    assert drift < 2.0 and c1 == c0
    assert resumed >= c0 + 2
    assert last < len(items) - 1                    # RTL cut the mission short ...
    assert _dist_m(end.latitude_deg, end.longitude_deg, home[0], home[1]) < 2.0  # ... at home
    # PX4's RTL climbs to the RTL_RETURN_ALT pushed from the plan (transit altitude) first
    assert top >= M.transit_altitude_m(as_plan(plan)) - 1.0
    acts = [r["name"] for r in read_log(tmp_path / "log.jsonl") if r["kind"] == "action"]
    assert acts == ["hold", "resume", "rtl"]


@pytest.mark.skipif(not os.environ.get("GCS_PX4_LINK"),
                    reason="10 s of silence on PX4 through a relay: opt-in (GCS_PX4_LINK=1), "
                           "~33 s; the simulator's twin runs (tests/e2e/sim/test_link_faults.py)")
def test_link_silent_10_s_mid_flight(px4, tmp_path):
    """PX4 flies on (NAV_DLL_ACT 0), the log records the gap, the monitor recovers."""
    plan = make_plan(n_views=12)
    d = write_plan_dir(tmp_path / "plan", plan)
    log_path = d / "flight_log.jsonl"
    with UdpRelay(API_PORT + px4.instance) as relay:
        async def go():
            task = asyncio.ensure_future(fly(d, relay.url, FlyOptions(speed_factor=SPEED,
                                                                      discover_timeout_s=60,
                                                                      ready_timeout_s=60)))
            async with asyncio.timeout(120):
                while not (log_path.exists() and '"kind":"capture"' in log_path.read_text()):
                    await asyncio.sleep(0.1)
            relay.silence(True)
            await asyncio.sleep(10.0)
            relay.silence(False)
            return await task
        summary = run(go())
    assert relay.dropped > 100
    assert summary["complete"] and summary["link_gaps"] == 1
    assert summary["items_reached"] == summary["items_total"]
    recs = read_log(log_path)
    lost = [r for r in recs if r["kind"] == "link_lost"]
    back = [r for r in recs if r["kind"] == "link_restored"]
    assert len(lost) == len(back) == 1 and recs.index(lost[0]) < recs.index(back[0])
    assert 7.0 <= back[0]["gap_s"] <= 14.0
    t0, t1 = lost[0]["last_heard_t"], back[0]["t"]
    assert not [r for r in recs if r["kind"] == "telemetry" and t0 + 0.3 < r["t"] < t1 - 0.3]
    # the vehicle was still flying when the link came back, and the monitor followed it on
    after = [r for r in recs if r["kind"] == "telemetry" and r["t"] > t1]
    assert after and after[0]["armed"] and any(not r["armed"] for r in after)


def test_geofence_uploaded_read_back_and_item_outside_refused(px4, tmp_path):
    plan = make_plan(n_views=4)
    items = M.build_items(plan)
    fence = fence_items(plan)
    k = M.capture_seqs(items)[2] - 1                 # a capture waypoint
    bad = list(items)
    bad[k] = dataclasses.replace(bad[k], x=bad[k].x + 20000)      # ~220 m north, outside
    # the GCS refuses it itself before anything goes to the vehicle ...
    from gcs.session import check_plan
    with pytest.raises(InfeasiblePlan, match=f"item {k} .* outside the geofence"):
        check_plan(as_plan(plan), [bad], fence)

    async def go():
        async with open_link(px4.url) as link:
            await link.wait_ready(timeout_s=60)
            with FlightLog(tmp_path / "log.jsonl") as flog:
                await check_params(link, plan, flog)
            await upload(link, items, fence)                     # verifies both read-backs
            got = from_mavsdk(await link.mission_raw.download_geofence())
            with pytest.raises(UploadRejected) as e:             # ... and so does PX4
                await upload(link, bad, fence)
            armed = await link.telemetry.armed()
            await upload(link, items, fence)        # leave PX4 a valid mission for the next test
            return got, e.value, armed

    got, err, armed = run(go())
    compare(fence, got, "geofence")
    assert [it.frame for it in got] == [5] * len(got)            # PX4 stores GLOBAL_INT
    want = Fence.from_items(fence)
    back = Fence.from_items(got)
    assert len(back.inclusions) == 1 and len(back.exclusions) == 1
    assert back.inclusions[0].equals(want.inclusions[0])
    assert back.exclusions[0].equals(want.exclusions[0])
    assert err.call == "upload_mission" and err.result == "DENIED"
    assert f"Geofence violation for waypoint {k + 1}" in str(err)
    assert not armed


@pytest.mark.skipif(not os.environ.get("GCS_PX4_SORTIES"),
                    reason="two sorties and a resume on PX4: opt-in (GCS_PX4_SORTIES=1), ~50 s; "
                           "the resume on PX4 runs in test_px4_faults, sorties on the simulator")
def test_two_sorties_by_battery_first_flown_then_resume_flies_the_rest(px4, tmp_path,
                                                                        monkeypatch):
    # 75 s: two sorties under the stop-and-go time model (planning.plan.flight_time; 88 s in all)
    plan = make_plan(n_views=8, vehicle={"usable_flight_time_s": 75.0})
    sorties = M.build_sorties(plan)
    assert len(sorties) == 2
    d = write_plan_dir(tmp_path / "plan", plan)
    opts = FlyOptions(speed_factor=SPEED, discover_timeout_s=60, ready_timeout_s=60)

    # The operator stops at the battery-swap prompt after sortie 1 (end of input).
    def no_more_input(prompt=""):
        raise EOFError
    monkeypatch.setattr(builtins, "input", no_more_input)
    with pytest.raises(LinkError, match="stopped after sortie 1 .*--resume"):
        run(fly(d, px4.url, dataclasses.replace(opts, prompt_between=True)))
    recs = read_log(d / "flight_log.jsonl")
    ends = [r for r in recs if r["kind"] == "sortie_end"]
    assert [(e["sortie"], e["interrupted"]) for e in ends] == [(0, False)]
    first = {r["seq"] for r in recs if r["kind"] == "capture" and r["sortie"] == 0}
    assert first == set(M.capture_seqs(sorties[0]))

    summary = run(fly(d, px4.url, dataclasses.replace(opts, resume=True)))
    assert summary["complete"]
    recs = read_log(d / "flight_log.jsonl")
    starts = [r for r in recs if r["kind"] == "sortie_start"]
    assert [(s["sortie"], s["start_seq"]) for s in starts] == [(0, 0), (1, 0)]
    second = {r["seq"] for r in recs if r["kind"] == "capture" and r["sortie"] == 1}
    assert second == set(M.capture_seqs(sorties[1]))
    assert len(first) + len(second) == plan["metrics"]["images"]
    assert recs[-1]["kind"] == "summary" and recs[-1]["complete"]


def test_what_px4_refuses_is_a_clear_error(px4, tmp_path):
    plan = make_plan(n_views=4)
    items = M.build_items(plan)
    # PX4 SITL's mission storage holds fewer than 12000 items (8000 go in)
    many = [dataclasses.replace(items[4], seq=i, current=int(i == 0)) for i in range(12000)]
    odd = list(items)
    odd[3] = dataclasses.replace(odd[3], command=31999)       # no such MAV_CMD

    async def go():
        async with open_link(px4.url) as link:
            await link.wait_ready(timeout_s=60, gates=("gps", "home"))
            errs = []
            for mission in (many, odd):
                with pytest.raises(UploadRejected) as e:
                    await upload(link, mission)
                errs.append(e.value)
            return errs
    too_many, unsupported = run(go())
    assert too_many.result == "TOO_MANY_MISSION_ITEMS" and too_many.call == "upload_mission"
    assert "lower [vehicle] max_mission_items" in str(too_many)
    assert unsupported.result == "UNSUPPORTED"
    assert str(unsupported).startswith("upload_mission rejected by the vehicle: UNSUPPORTED")
