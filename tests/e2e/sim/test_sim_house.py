"""The real House plan (planning.pipeline) flown end to end on the simulator at ×20: uploaded,
verified, every item reached, every capture taken and downloaded, the log complete.

Opt-in (GCS_SIM_HOUSE=1, ~30 s): the suite's 20 minutes fly the House on PX4 SITL with the
camera beside it instead (tests/e2e/px4/test_px4_house.py); `make demo` flies this one."""

import os

from pathlib import Path

import pytest

from gcs import mission_items as M
from gcs.flightlog import read_log
from gcs.simulator import demo_flight
from planning.config import load_mission

pytestmark = [pytest.mark.sim, pytest.mark.slow,
              pytest.mark.skipif(not os.environ.get("GCS_SIM_HOUSE"),
                                 reason="the House on the simulator: opt-in (GCS_SIM_HOUSE=1), "
                                        "~30 s; tests/e2e/px4/test_px4_house.py flies it on PX4")]

HOUSE = Path(__file__).resolve().parents[3] / "missions" / "house.toml"


def test_house_plan_demo_flight(tmp_path):
    from planning.pipeline import make_plan, write_plan_dir
    write_plan_dir(tmp_path, make_plan(load_mission(HOUSE), baselines=False))
    summary = demo_flight(tmp_path, speed_factor=20, timeout_s=400, photo_scale=0.25,
                          labels=False)
    import json
    plan = json.loads((tmp_path / "plan.json").read_text())
    sorties = M.build_sorties(plan)
    assert summary["complete"]
    assert summary["items_reached"] == summary["items_total"] == sum(map(len, sorties))
    assert summary["captures_taken"] == summary["photos_downloaded"] == plan["metrics"]["images"]
    assert summary["link_gaps"] == 0
    recs = read_log(tmp_path / "flight_log.jsonl")
    ups = [r for r in recs if r["kind"] == "upload"]
    assert len(ups) == len(sorties) and all(r["verify_s"] >= 0 for r in ups)
    assert len([r for r in recs if r["kind"] == "capture"]) == plan["metrics"]["images"]
    assert recs[-1]["kind"] == "summary" and recs[-1]["complete"]
    assert len(list((tmp_path / "photos").glob("IMG_*.jpg"))) == plan["metrics"]["images"]
