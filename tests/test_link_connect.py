"""Connecting: the errors an operator sees when something is wrong, and the readiness gates."""

import pytest

from gcs.errors import LinkError
from gcs.link import check_url, open_link
from gcs.session import free_udp_port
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
def test_low_rtl_altitude_is_a_logged_warning(tmp_path):
    from gcs.flightlog import FlightLog, read_log
    from gcs.session import check_rtl_altitude
    from link_fixtures import make_plan
    plan = make_plan(n_views=3, height_m=40.0)          # above the simulator's 30 m RTL
    with Simulator(tmp_path) as sim:
        async def go():
            async with open_link(sim.url) as link:
                with FlightLog(tmp_path / "log.jsonl") as flog:
                    return await check_rtl_altitude(link, plan, flog)
        assert run(go()) == 30.0
    warn = [r for r in read_log(tmp_path / "log.jsonl") if r["kind"] == "warning"]
    assert len(warn) == 1 and "RTL_RETURN_ALT 30 m is below" in warn[0]["message"]
