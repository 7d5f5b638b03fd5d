"""Faults over real processes and UDP: silent link, rejected uploads, item limit, battery,
a GCS killed mid-flight."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs import mission_items as M
from gcs.errors import LinkError, UploadRejected
from gcs.flightlog import read_log
from gcs.session import FlyOptions, fly
from link_fixtures import Simulator, make_plan, run, write_plan_dir

pytestmark = pytest.mark.sim


def test_silent_vehicle_for_10_s_gap_is_logged_and_flight_completes(tmp_path):
    d = write_plan_dir(tmp_path / "plan", make_plan(n_views=8))
    with Simulator(tmp_path, "--silent-after", "1", "--silent-for", "10", plan_dir=d,
                   speed_factor=8) as sim:
        summary = run(fly(d, sim.url, FlyOptions(speed_factor=8)))
    assert summary["complete"] and summary["link_gaps"] == 1
    assert summary["items_reached"] == summary["items_total"]
    # the camera's confirmations sent into the gap were asked for again and came
    assert summary["captures_confirmed"] == 8 and summary["captures_missed"] == []
    recs = read_log(d / "flight_log.jsonl")
    lost = [r for r in recs if r["kind"] == "link_lost"]
    back = [r for r in recs if r["kind"] == "link_restored"]
    assert len(lost) == len(back) == 1
    assert 8.0 <= back[0]["gap_s"] <= 13.0
    assert recs.index(lost[0]) < recs.index(back[0])
    # no telemetry inside the gap; items the vehicle completed meanwhile are marked inferred
    t0, t1 = lost[0]["last_heard_t"], back[0]["t"]
    assert not [r for r in recs if r["kind"] == "telemetry" and t0 + 0.2 < r["t"] < t1 - 0.2]
    assert any(r.get("inferred") for r in recs if r["kind"] == "item")


def test_rejected_upload_is_one_clear_error(tmp_path):
    d = write_plan_dir(tmp_path / "plan", make_plan(n_views=3))
    with Simulator(tmp_path, "--reject-uploads", plan_dir=d) as sim:
        with pytest.raises(UploadRejected) as e:
            run(fly(d, sim.url))
    assert e.value.result == "DENIED"
    assert "rejected by the vehicle: DENIED" in str(e.value)
    assert not [r for r in read_log(d / "flight_log.jsonl") if r["kind"] == "sortie_start"]


def test_vehicle_item_limit_names_the_fix(tmp_path):
    d = write_plan_dir(tmp_path / "plan", make_plan(n_views=8))       # one sortie, 30 items
    with Simulator(tmp_path, "--max-items", "20", plan_dir=d) as sim:
        with pytest.raises(UploadRejected) as e:
            run(fly(d, sim.url))
    assert e.value.result == "TOO_MANY_MISSION_ITEMS" and e.value.call == "upload_mission"
    assert "max_mission_items" in str(e.value)


def test_mission_over_the_limit_is_split_into_sorties_and_all_are_flown(tmp_path):
    plan = make_plan(n_views=7, vehicle={"max_mission_items": 20})
    sorties = M.build_sorties(plan)
    assert len(sorties) >= 2 and all(len(s) <= 20 for s in sorties)
    d = write_plan_dir(tmp_path / "plan", plan)
    with Simulator(tmp_path, "--max-items", "20", plan_dir=d) as sim:
        summary = run(fly(d, sim.url, FlyOptions(download=True, speed_factor=20)))
    assert summary["sorties"] == len(sorties) and summary["complete"]
    assert summary["items_reached"] == sum(len(s) for s in sorties)
    assert summary["captures_taken"] == summary["photos_downloaded"] == 7
    ends = [r for r in read_log(d / "flight_log.jsonl") if r["kind"] == "sortie_end"]
    assert [e["sortie"] for e in ends] == list(range(len(sorties)))


def test_battery_rtl_mid_sortie_then_resume_finishes_every_capture(tmp_path):
    plan = make_plan(n_views=8)
    d = write_plan_dir(tmp_path / "plan", plan)
    # ~90 s mission on a battery that returns home at 20 % of 70 s: RTL after ~56 s
    with Simulator(tmp_path, "--battery-endurance", "70", plan_dir=d, speed_factor=20) as sim:
        with pytest.raises(LinkError, match="ended early.*--resume"):
            run(fly(d, sim.url, FlyOptions(download=True, speed_factor=20)))
        summary = run(fly(d, sim.url, FlyOptions(resume=True, download=True,
                                                 speed_factor=20)))
    assert summary["complete"]
    recs = read_log(d / "flight_log.jsonl")
    assert any(r["kind"] == "sortie_end" and r["interrupted"] for r in recs)
    captured = sorted({r["seq"] for r in recs if r["kind"] == "capture"})
    assert captured == M.capture_seqs(M.build_items(plan))
    assert summary["photos_downloaded"] >= 8


GCS_SCRIPT = """
import asyncio, sys
from pathlib import Path
from gcs.session import fly, FlyOptions
asyncio.run(fly(Path(sys.argv[1]), sys.argv[2], FlyOptions(speed_factor=5)))
"""


def test_killing_the_gcs_mid_flight_loses_no_written_line(tmp_path):
    d = write_plan_dir(tmp_path / "plan", make_plan(n_views=8))
    log_path = d / "flight_log.jsonl"
    with Simulator(tmp_path, plan_dir=d, speed_factor=5) as sim:
        gcs = subprocess.Popen([sys.executable, "-c", GCS_SCRIPT, str(d), sim.url],
                               cwd=Path(__file__).resolve().parents[3],
                               env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])},
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            deadline = time.time() + 60
            while time.time() < deadline:
                if log_path.exists() and '"kind":"capture"' in log_path.read_text():
                    break
                time.sleep(0.1)
            before = log_path.read_text()
            gcs.send_signal(signal.SIGKILL)
            gcs.wait(10)
        finally:
            if gcs.poll() is None:
                gcs.kill()
    after = log_path.read_text()
    assert '"kind":"capture"' in before
    assert after.startswith(before)
    lines = after.splitlines()
    assert all(json.loads(x) for x in lines)           # no torn line either
    kinds = [json.loads(x)["kind"] for x in lines]
    assert "summary" not in kinds and kinds.count("telemetry") >= 5


def test_vehicle_refuses_a_mission_leaving_its_fence(tmp_path):
    import dataclasses
    from gcs.geofence import fence_items
    from gcs.link import open_link
    from gcs.upload import upload
    plan = make_plan(n_views=4)
    items = M.build_items(plan)
    k = M.capture_seqs(items)[2] - 1
    items[k] = dataclasses.replace(items[k], x=items[k].x + 20000)        # ~220 m north
    d = write_plan_dir(tmp_path / "plan", plan)
    with Simulator(tmp_path, plan_dir=d) as sim:
        async def go():
            async with open_link(sim.url) as link:
                await link.wait_ready()
                await upload(link, items, fence_items(plan))
        with pytest.raises(UploadRejected) as e:
            run(go())
    # refused at the upload, in PX4's words, before anything arms
    assert e.value.call == "upload_mission"
    assert e.value.result == "DENIED"
    assert f"Geofence violation for waypoint {k + 1}" in str(e.value)
