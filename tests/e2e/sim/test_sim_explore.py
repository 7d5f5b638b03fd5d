"""Exploration flight on the simulator: the nadir grid of the House mission flown, its rendered
photos downloaded over MAVLink FTP in the format `gcs proxy` reads."""

from pathlib import Path

import numpy as np
import pytest

from gcs.session import FlyOptions, fly
from link_fixtures import Simulator, run
from planning.config import load_mission
from planning.plan.exploration import default_area, exploration_plan
from planning.geodesy import LocalFrame
from planning.plan_file import as_plan, write_plan_dir
from planning.plan.safety import checked
from planning.proxy.photos import list_images, read_pose

pytestmark = pytest.mark.sim

HOUSE = Path(__file__).resolve().parents[3] / "missions" / "house.toml"


def test_explore_house_grid_photos_ready_for_proxy(tmp_path):
    mission = load_mission(HOUSE)
    lo, hi = default_area(mission, half_size_m=20.0)
    plan = exploration_plan(mission, lo, hi, altitude_m=50.0, front_overlap=0.6, side_overlap=0.5)
    d = tmp_path / "explore"
    write_plan_dir(d, checked(plan, mission))              # as `gcs explore-plan` writes it
    with Simulator(tmp_path, "--photo-scale", "0.3", plan_dir=d, speed_factor=20) as sim:
        summary = run(fly(d, sim.url, FlyOptions(download=True, speed_factor=20)))
    n = plan["metrics"]["images"]
    assert summary["complete"] and summary["photos_downloaded"] == n
    s = mission.scene
    frame = LocalFrame.from_origin(s.origin_lat_deg, s.origin_lon_deg, s.origin_alt_m)
    photos = list_images(d / "photos")
    pos, _, pitch = as_plan(plan).captures()
    got = np.array([read_pose(p, frame).position_enu for p in photos])
    assert len(photos) == n
    assert np.abs(got - pos).max() <= mission.vehicle.acceptance_radius_m + 0.05
    assert all(read_pose(p, frame).pitch_deg == -90.0 for p in photos)
    assert (d / "photos" / "labels" / (photos[0].stem + ".png")).exists()
