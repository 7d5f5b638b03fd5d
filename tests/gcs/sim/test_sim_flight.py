"""End to end on the simulated vehicle: simulator and GCS in separate processes over UDP.

The simulator renders the House scene at every capture; the GCS uploads, verifies, flies at
×20, logs, and downloads the photos over MAVLink FTP.
"""

import json

import numpy as np
import pytest
from PIL import Image

from gcs import mission_items as M
from gcs.flightlog import read_log
from gcs.session import FlyOptions, fly
from link_fixtures import Simulator, make_plan, run, write_plan_dir
from planning.geodesy import LocalFrame
from planning.proxy.photos import read_pose

pytestmark = pytest.mark.sim


def test_fly_every_item_every_capture_downloaded_log_complete(tmp_path):
    plan = make_plan(n_views=8)
    d = write_plan_dir(tmp_path / "plan", plan)
    with Simulator(tmp_path, "--scene", "house", plan_dir=d, speed_factor=20) as sim:
        summary = run(fly(d, sim.url, FlyOptions(download=True, speed_factor=20)))
    items = M.build_items(plan)
    assert summary["complete"]
    assert summary["items_reached"] == summary["items_total"] == len(items)
    assert summary["captures_taken"] == summary["photos_downloaded"] == 8

    recs = read_log(d / "flight_log.jsonl")
    kinds = [r["kind"] for r in recs]
    assert kinds[0] == "session" and kinds[-1] == "summary" and recs[-1]["complete"]
    assert [r["seq"] for r in recs if r["kind"] == "item"] == list(range(len(items)))
    assert [r["seq"] for r in recs if r["kind"] == "capture"] == M.capture_seqs(items)
    # every photo confirmed by the camera (CAMERA_IMAGE_CAPTURED), matched to its own capture
    photos_said = [r for r in recs if r["kind"] == "photo"]
    assert [r["capture"] for r in photos_said] == list(range(8))
    assert all(r["matched"] and r["component"] == 100 and r["distance_m"] < 1.5
               for r in photos_said)
    assert summary["captures_confirmed"] == 8 and summary["captures_missed"] == []
    assert summary["download"]["component"] == 100       # from the camera's own storage
    assert "capture_missed" not in kinds
    assert kinds.count("telemetry") > 20 and "link_lost" not in kinds
    # the battery gate read the vehicle's own failsafe level (BAT_CRIT_THR, COM_LOW_BAT_ACT 3)
    start = next(r for r in recs if r["kind"] == "sortie_start")
    assert start["battery_floor_pct"] == pytest.approx(20.0)
    assert start["battery_needed_pct"] > 20.0

    # each photo was taken at its viewpoint (acceptance radius), looking the planned way
    frame = LocalFrame.from_origin(*[plan["frame"][k] for k in
                                     ("origin_lat_deg", "origin_lon_deg", "origin_alt_m")])
    views = [w for w in plan["waypoints"] if w["capture"]]
    photos = sorted((d / "photos").glob("IMG_*.jpg"))
    assert len(photos) == 8
    for w, p in zip(views, photos):
        pose = read_pose(p, frame)
        assert np.linalg.norm(pose.position_enu - w["enu_m"]) <= plan["vehicle"][
            "acceptance_radius_m"] + 0.05
        assert abs((pose.yaw_deg - w["yaw_deg"] + 180) % 360 - 180) < 3.5
        assert pose.pitch_deg == pytest.approx(w["gimbal_pitch_deg"])
        assert Image.open(p).size == (plan["camera"]["image_width_px"],
                                      plan["camera"]["image_height_px"])
    # what `gcs evaluate --photos` reconstructs: these photos with their poses as flown
    from simworld.evaluation import captures_from_photos
    caps, cam = captures_from_photos(d / "photos", frame)
    assert caps.names == tuple(p.name for p in photos) and cam is not None
    assert np.abs(caps.positions_enu - [w["enu_m"] for w in views]).max() < 1.5
    assert caps.pitch_deg == pytest.approx([w["gimbal_pitch_deg"] for w in views])
    # rendered, not placeholders: the orbit looks at the house, so the building label shows
    labels = [np.asarray(Image.open(d / "photos" / "labels" / (p.stem + ".png")))
              for p in photos]
    assert all((lab == 1).mean() > 0.05 for lab in labels)

    # downloading again skips the intact files and re-fetches a corrupted one
    bad = photos[3]
    bad.write_bytes(bad.read_bytes()[:-500])
    with Simulator(tmp_path, "--scene", "house", plan_dir=d) as sim:
        from gcs.link import open_link
        from gcs.photos import download_photos

        async def again():
            async with open_link(sim.url) as link:
                return await download_photos(link, d / "photos")
        counts = run(again())
    assert counts == {"listed": 8, "new": 0, "skipped": 7, "refetched": 1, "present": 8,
                      "component": None}
    assert json.loads(bad.with_suffix(".json").read_text())["image"] == bad.name
    Image.open(bad).load()
