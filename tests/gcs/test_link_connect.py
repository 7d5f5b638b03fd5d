"""Connecting: the errors an operator sees when something is wrong, and the readiness gates."""

import contextlib

import pytest

from gcs.errors import LinkError
from gcs.link import check_url, open_link
from gcs.simulator import free_udp_port
from link_fixtures import Simulator, run


@pytest.mark.parametrize("url", ["14540", "http://localhost:14540", "udp:/0.0.0.0"])
def test_bad_url_names_the_accepted_forms(url):
    with pytest.raises(LinkError, match="udpin://0.0.0.0:14540"):
        check_url(url)


def test_no_vehicle_on_the_port_is_a_clear_error():
    async def go():
        async with open_link(f"udpin://127.0.0.1:{free_udp_port()}", discover_timeout_s=1.5):
            pass
    with pytest.raises(LinkError, match="no vehicle heard on udpin://127.0.0.1:.* within 2 s"):
        run(go())


@pytest.mark.sim
def test_gates_pass_and_vehicle_info(tmp_path):
    with Simulator(tmp_path) as sim:
        async def go():
            async with open_link(sim.url) as link:
                ready = await link.wait_ready(timeout_s=10)
                return ready, await link.vehicle_info()
        ready, info = run(go())
    assert ready["fix_type"] == "FIX_3D" and ready["home_ok"] and ready["armable"]
    assert info["system_id"] == 1 and 1 in info["components"] and info["has_camera"]


@pytest.mark.sim
def test_vehicle_elsewhere_than_the_plan_home_is_refused(tmp_path):
    from gcs.session import fly
    from link_fixtures import make_plan, write_plan_dir
    d = write_plan_dir(tmp_path / "plan", make_plan(n_views=3))
    with Simulator(tmp_path, "--home", "47.3990,8.5456,488") as sim:      # ~170 m north
        with pytest.raises(LinkError, match=r"home .* is 1\d\d m from the plan's home"):
            run(fly(d, sim.url))


@pytest.mark.sim
def test_plan_params_pushed_read_back_and_obeyed(tmp_path):
    """Ceiling, RTL altitude, take-off altitude, fence action and the gimbal manager's and
    camera trigger's boot parameters go to the vehicle (the same PX4 names on our simulator,
    which has them from boot), are read back and logged; the simulator then takes off to the
    pushed MIS_TAKEOFF_ALT (6 m, not its 2.5 m default), as PX4's take-off mode does."""
    import asyncio
    from gcs.flightlog import FlightLog, read_log
    from gcs.session import check_params
    from link_fixtures import make_plan
    plan = make_plan(n_views=3, height_m=40.0, vehicle={"min_altitude_m": 6.0})
    with Simulator(tmp_path, speed_factor=10) as sim:
        async def go():
            async with open_link(sim.url) as link:
                await link.wait_ready()
                with FlightLog(tmp_path / "log.jsonl") as flog:
                    got = await check_params(link, plan, flog)
                await link.action.arm()
                await link.action.takeoff()
                alts = []
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(3):
                        async for p in link.telemetry.subscribe_position():
                            alts.append(p.relative_altitude_m)
                return got, max(alts)
        got, top = run(go())
    # 40 m + the 2 m of the view pattern + the 5 m transit margin
    assert got == {"GF_MAX_VER_DIST": 60.0, "RTL_RETURN_ALT": 47.0, "MIS_TAKEOFF_ALT": 6.0,
                   "GF_ACTION": 3, "MNT_MODE_IN": 4, "MNT_MODE_OUT": 2, "TRIG_MODE": 0}
    assert 5.5 < top < 6.5
    recs = read_log(tmp_path / "log.jsonl")
    assert [r for r in recs if r["kind"] == "params"][0]["RTL_RETURN_ALT"] == 47.0
    assert not [r for r in recs if r["kind"] == "warning"]
