"""Link benchmarks on loopback: 500-item upload ≤ 2 s; telemetry ≥ 10 Hz with no backlog.

Run with ``-s`` to see the figures (docs/link.md quotes them).
"""

import asyncio
import time

import pytest

from gcs import mission_items as M
from gcs.flightlog import FlightLog
from gcs.link import open_link
from gcs.monitor import FlightState, position_handler
from gcs.simulator import stop_simulator
from gcs.upload import upload
from link_fixtures import Simulator, make_plan, run

pytestmark = pytest.mark.sim


def test_500_item_upload_and_verify_within_2_s(tmp_path):
    items = M.build_items(make_plan(n_views=170))[:500]
    assert len(items) == 500
    with Simulator(tmp_path, "--max-items", "1000") as sim:
        async def go():
            async with open_link(sim.url) as link:
                await link.wait_ready()         # time the transfer, not the discovery
                return await upload(link, items)
        rep = run(go())
    print(f"\n500 items: upload {rep.upload_s:.3f} s, download+compare {rep.verify_s:.3f} s")
    assert rep.mission_items == 500
    assert rep.upload_s <= 2.0 and rep.verify_s <= 2.0


def test_telemetry_rate_at_least_10_hz_and_no_backlog(tmp_path):
    with Simulator(tmp_path, "--telemetry-hz", "20") as sim:
        async def go():
            async with open_link(sim.url) as link:
                state = FlightState()
                arrivals: list[float] = []
                with FlightLog(tmp_path / "log.jsonl") as flog:
                    handler = position_handler(state, flog)
                    gen = link.telemetry.subscribe_position()

                    async def consume():
                        async for p in gen:
                            handler(p)          # the production path: state + flight log
                            arrivals.append(time.monotonic())

                    task = asyncio.ensure_future(consume())
                    await asyncio.sleep(6.0)
                    t_stop = time.monotonic()
                    await asyncio.to_thread(stop_simulator, sim.proc)
                    t_dead = time.monotonic()
                    await asyncio.sleep(1.5)
                    task.cancel()
                    await asyncio.gather(task, return_exceptions=True)
                    await gen.aclose()
                return arrivals, t_stop, t_dead
        arrivals, t_stop, t_dead = run(go())
    t0 = arrivals[0]
    per_s = [sum(t0 + k <= a < t0 + k + 1 for a in arrivals) for k in range(5)]
    late = [a for a in arrivals if a > t_dead + 0.3]
    print(f"\ntelemetry per second: {per_s}; arrivals more than 0.3 s after the vehicle "
          f"stopped: {len(late)}")
    assert min(per_s) >= 10
    assert max(per_s) <= 25           # no burst of queued-up messages
    assert not late                   # nothing left queued once the vehicle is gone
