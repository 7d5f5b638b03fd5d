"""Exploration flight: nadir survey grid — overlaps, coverage, plan.json contract, limits."""

from __future__ import annotations

import json

import numpy as np
import pytest

from planning.camera import in_frustum
from planning.config import load_mission
from planning.errors import InfeasiblePlan, InputError
from planning.plan.exploration import default_area, exploration_plan, survey_grid
from planning.plan_file import as_plan

from conftest import SCHEMA
from mission_text import mission_toml


def _mission_text(ceiling: float = 120.0) -> str:
    return mission_toml(vehicle={"home_enu_m": [-13.0, -7.0, 0.0], "max_altitude_m": ceiling})


def mission(tmp_path, ceiling=120.0):
    p = tmp_path / f"m{ceiling:.0f}.toml"
    p.write_text(_mission_text(ceiling))
    return load_mission(p)


def test_paper_block_spacings_overlaps_and_counts(tmp_path):
    m = mission(tmp_path)
    g = survey_grid((-25, -25), (25, 25), m.camera, 70.0)
    W, H = 70 * 22.2 / 30, 70 * 22.2 / 30 * 500 / 750            # 51.8 m x 34.53 m
    assert g.footprint_m == pytest.approx((W, H))
    assert g.gsd_m == pytest.approx(70 * 0.0296 / 30)
    # Achieved overlaps at least the requested 70 % side / 80 % front.
    assert g.overlap[0] >= 0.70 - 1e-9 and g.overlap[1] >= 0.80 - 1e-9
    # Centres span the area shrunk by half a footprint, grown by one nominal spacing each end:
    # x: 50 - 51.8 + 2 * 15.54 = 29.28 m -> 3 lines; y: 50 - 34.53 + 2 * 6.907 = 29.28 m -> 6.
    xs, ys = np.unique(g.positions_enu[:, 0]), np.unique(g.positions_enu[:, 1])
    assert (len(xs), len(ys)) == (3, 6)
    assert xs[-1] - xs[0] == pytest.approx(50 - W + 2 * 0.3 * W)
    assert np.allclose(g.positions_enu[:, 2], 70.0)


def test_every_ground_point_of_the_area_is_seen_at_least_twice(tmp_path):
    m = mission(tmp_path)
    for lo, hi, alt in (((-25, -25), (25, 25), 70.0), ((-40, -10), (60, 30), 45.0)):
        g = survey_grid(lo, hi, m.camera, alt)
        gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 21), np.linspace(lo[1], hi[1], 21))
        ground = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], 1)
        seen = sum(in_frustum(ground, c, g.yaw_deg, g.pitch_deg, m.camera)
                   for c in g.positions_enu)
        assert seen.min() >= 2
        # Consecutive photos along a line overlap by >= 80 %: spacing <= 20 % of H.
        d = np.linalg.norm(np.diff(g.positions_enu, axis=0), axis=1)
        assert d.min() <= 0.2 * g.footprint_m[1] + 1e-9


def test_plan_follows_the_contract(tmp_path):
    jsonschema = pytest.importorskip("jsonschema")
    m = mission(tmp_path)
    plan = exploration_plan(m, *default_area(m))
    if not SCHEMA.exists():
        pytest.skip("../shared/contracts/plan.schema.json not present")
    jsonschema.validate(json.loads(json.dumps(plan)), json.loads(SCHEMA.read_text()))
    wps = plan["waypoints"]
    assert wps[0]["enu_m"] == wps[-1]["enu_m"] == [-13.0, -7.0, 0.0]
    assert wps[0]["kind"] == wps[-1]["kind"] == "home"
    caps = [w for w in wps if w["capture"]]
    assert len(caps) == plan["metrics"]["images"] > 0
    assert all(w["gimbal_pitch_deg"] == -90.0 and w["enu_m"][2] == 70.0 for w in caps)
    # The climb and the descent are vertical, above home.
    assert wps[1]["enu_m"] == [-13.0, -7.0, 70.0] and wps[-2]["enu_m"] == [-13.0, -7.0, 70.0]
    path = np.array([w["enu_m"] for w in wps])
    assert plan["metrics"]["path_length_m"] == pytest.approx(
        np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    # lat/lon/alt agree with enu_m (alt AMSL = origin + up).
    assert wps[1]["alt_m"] == pytest.approx(519.0 + 70.0, abs=0.01)
    pos, _, pitch = as_plan(plan).captures()
    assert pos.shape == (len(caps), 3) and (pitch == -90).all()
    # Every waypoint lies inside the geofence, 10 m from its edge; ceiling home + 120 m.
    from shapely.geometry import Point, Polygon

    fence = Polygon(plan["geofence"]["inclusion_enu"])
    assert all(fence.contains(Point(w["enu_m"][:2])) for w in wps)
    assert min(fence.exterior.distance(Point(w["enu_m"][:2])) for w in wps) == pytest.approx(
        10, abs=1e-3)                                  # enu_m is rounded to 0.1 mm
    assert plan["geofence"]["max_altitude_m"] == pytest.approx(519.0 + 120.0)
    assert max(w["alt_m"] for w in wps) <= plan["geofence"]["max_altitude_m"]


def test_altitude_against_vehicle_limits(tmp_path):
    low = mission(tmp_path, ceiling=60.0)
    plan = exploration_plan(low, *default_area(low))          # default 70 m lowered to 60 m
    assert plan["exploration"]["altitude_m"] == 60.0
    with pytest.raises(InfeasiblePlan, match="above the vehicle ceiling 60.0 m"):
        exploration_plan(low, *default_area(low), altitude_m=80.0)
    with pytest.raises(InfeasiblePlan, match="below the vehicle floor"):
        exploration_plan(low, *default_area(low), altitude_m=1.0)
    with pytest.raises(InputError, match="overlap"):
        exploration_plan(low, *default_area(low), front_overlap=0.99)
    # A typo's survey (2 m over a 2 km square, 94 % overlaps: 7.6e8 photos) is refused before
    # the grid is built (building it would take the CPU for minutes), naming the count and the
    # remedy.
    with pytest.raises(InputError, match=r"altitude_m: the survey would take 760,151,439 photos"
                                         r".*allowed at most 5,000: fly higher"):
        exploration_plan(low, (-1000.0, -1000.0), (1000.0, 1000.0), altitude_m=2.0,
                         front_overlap=0.94, side_overlap=0.94)


def test_cli_writes_plan_and_rejects_bad_mission(tmp_path):
    from typer.testing import CliRunner

    from gcs.cli import app

    m = tmp_path / "m.toml"
    m.write_text(_mission_text())
    r = CliRunner().invoke(app, ["explore-plan", str(m), "--out", str(tmp_path / "plan")])
    assert r.exit_code == 0, r.output
    plan = json.loads((tmp_path / "plan" / "plan.json").read_text())
    assert plan["planner"] == "exploration" and plan["metrics"]["images"] > 18
    # The default survey spans what the planner will fly near: box + largest buffer (issue 16),
    # and the command says so.
    from planning.airspace.model import needed_half_size
    from planning.airspace.model import largest_buffer

    mm = load_mission(m)
    need = needed_half_size(mm)
    seed = np.asarray(mm.target.seed_enu_m[:2])
    ex = plan["exploration"]
    assert need == pytest.approx(13.0 + mm.d_max_m + mm.viewpoints.box_margin_m
                                 + largest_buffer(mm))
    assert np.allclose(ex["area_min_xy"], seed - need) and np.allclose(ex["area_max_xy"], seed + need)
    text = " ".join(r.output.split())
    assert "survey covers" in text and ": covered" in text, text
    # No proxy at the mission's path: written, but not claimed safe (gcs fly refuses it).
    assert plan["safety"]["safe"] is False and plan["safety"]["checked_against"] is None
    assert "does not exist" in plan["safety"]["reasons"][0] and "not safe" in r.output
    bad = tmp_path / "bad.toml"
    bad.write_text(_mission_text().replace("focal_length_mm = 30.0", ""))
    r = CliRunner().invoke(app, ["explore-plan", str(bad), "--out", str(tmp_path / "p2")])
    assert r.exit_code == 2 and "camera.focal_length_mm" in r.output
    assert not (tmp_path / "p2").exists()


def test_coverage_note_names_the_sides_a_small_survey_misses(tmp_path):
    from planning.airspace.model import needed_half_size
    from planning.plan.exploration import coverage_note

    m = mission(tmp_path)
    need = needed_half_size(m)
    seed = np.asarray(m.target.seed_enu_m[:2])
    note = coverage_note(m, seed - need, seed + [need - 8.0, need])
    assert "short by 8.0 m east" in note and "west" not in note.split("short by")[1]
    assert coverage_note(m, seed - need - 1, seed + need + 1).endswith(": covered")
