"""Operator commands in flight (hold, resume, RTL, land) and the safe action on a GCS failure."""

import asyncio
import contextlib

import pytest

from gcs import mission_items as M
from gcs.errors import LinkError
from gcs.flightlog import FlightLog, read_log
from gcs.geofence import fence_items
from gcs.link import open_link
from gcs.session import FlyOptions, command, fly, vehicle_action
from gcs.upload import upload
from link_fixtures import Simulator, make_plan, run, write_plan_dir

pytestmark = pytest.mark.sim


def test_hold_resume_land(tmp_path):
    plan = make_plan(n_views=8)
    d = write_plan_dir(tmp_path / "plan", plan)
    with Simulator(tmp_path, plan_dir=d, speed_factor=4) as sim:
        async def go():
            async with open_link(sim.url) as link:
                await link.wait_ready()
                await upload(link, M.build_items(plan), fence_items(plan))
                await command(link, link.action.arm, "arm")
                await command(link, link.mission_raw.start_mission, "start_mission")
                await asyncio.sleep(2.0)
                flog = FlightLog(tmp_path / "log.jsonl")
                assert await vehicle_action(link, flog, "hold", "test")
                await asyncio.sleep(1.0)       # braking to a stop (PX4-like, 1.6 m/s²)
                p0 = await link.telemetry.position()
                c0 = (await link.mission_raw.mission_progress()).current
                await asyncio.sleep(1.0)
                p1 = await link.telemetry.position()
                held = (abs(p1.latitude_deg - p0.latitude_deg) * 1.1e5,
                        (await link.mission_raw.mission_progress()).current == c0)
                assert await vehicle_action(link, flog, "resume", "test")
                moved_on = False
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(8.0):
                        async for prog in link.mission_raw.subscribe_mission_progress():
                            if prog.current > c0:
                                moved_on = True
                                break
                assert await vehicle_action(link, flog, "land", "test")
                async with asyncio.timeout(30):
                    async for in_air in link.telemetry.subscribe_in_air():
                        if not in_air:
                            break
                flog.close()
                return held, moved_on
        (drift_m, same_item), moved_on = run(go())
    assert drift_m < 0.2 and same_item
    assert moved_on
    acts = [r["name"] for r in read_log(tmp_path / "log.jsonl") if r["kind"] == "action"]
    assert acts == ["hold", "resume", "land"]


def test_gcs_failure_in_flight_sends_rtl_and_logs_it(tmp_path):
    d = write_plan_dir(tmp_path / "plan", make_plan(n_views=8))
    with Simulator(tmp_path, plan_dir=d, speed_factor=2) as sim:
        with pytest.raises(LinkError, match="not finished after 3 s"):
            run(fly(d, sim.url, FlyOptions(sortie_timeout_s=3.0)))
        async def mode():
            async with open_link(sim.url) as link:
                return (await link.telemetry.flight_mode()).name
        assert run(mode()) == "RETURN_TO_LAUNCH"
    recs = read_log(d / "flight_log.jsonl")
    rtl = [r for r in recs if r["kind"] == "action" and r["name"] == "rtl"]
    assert len(rtl) == 1 and "not finished" in rtl[0]["reason"] and "failed" not in rtl[0]
    assert recs[-1]["kind"] == "summary" and not recs[-1]["complete"]
