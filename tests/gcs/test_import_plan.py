"""gcs.import_plan: our own export read back gives the same viewpoints; a QGC Structure Scan and
a Survey are flown on paper as QGC would fly them; airspace checks on the proxy; bad files are
named with their key; the result is a contract plan dir that report, preview and fly accept."""

from __future__ import annotations

import json
import math
import os
import pty
import subprocess
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from shapely.geometry import Point, Polygon
from link_fixtures import Simulator
from view_fixtures import ORIGIN, make_plan_dir

from gcs import export as E
from gcs import import_plan as I
from gcs.mission_items import IMAGE_START_CAPTURE, build_items
from gcs.report import write_report
from planning.camera import forward_from_yaw_pitch
from planning.errors import InfeasiblePlan, InputError
from planning.geodesy import LocalFrame

SCHEMA = Path(__file__).resolve().parents[3] / "shared" / "contracts" / "plan.schema.json"
HOME = (48.1490, 11.5680, 520.0)
GCS = str(Path(sys.executable).parent / "gcs")


@pytest.fixture(scope="module")
def plan_dir(tmp_path_factory) -> Path:
    return make_plan_dir(tmp_path_factory.mktemp("plan"))


def _schema_check(plan: dict) -> None:
    if SCHEMA.exists():
        jsonschema.validate(plan, json.loads(SCHEMA.read_text()))


def _qgc(items: list[dict], polygons: list[dict] | None = None) -> str:
    return json.dumps({
        "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
        "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 5,
                    "hoverSpeed": 4, "plannedHomePosition": list(HOME), "items": items},
        "geoFence": {"version": 2, "circles": [], "polygons": polygons or []},
        "rallyPoints": {"version": 2, "points": []}})


def _simple(command, params, frame=3):
    return {"type": "SimpleItem", "autoContinue": True, "command": command, "frame": frame,
            "doJumpId": 1, "params": params}


def _ll(frame: LocalFrame, x: float, y: float) -> tuple[float, float]:
    lat, lon, _ = frame.to_geodetic(np.array([[x, y, 0.0]]))
    return float(lat[0]), float(lon[0])


def test_own_export_reads_back_with_the_same_viewpoints(plan_dir, tmp_path):
    E.write_qgc_plan(plan_dir, tmp_path / "ours.plan")
    out = I.import_qgc_plan(tmp_path / "ours.plan", tmp_path / "imp",
                            mission_file=plan_dir / "mission.toml")
    a = json.loads((plan_dir / "plan.json").read_text())
    b = json.loads(out.read_text())
    _schema_check(b)
    assert b["frame"]["origin_lat_deg"] == ORIGIN[0]            # the mission's frame
    va = [w for w in a["waypoints"] if w["capture"]]
    vb = [w for w in b["waypoints"] if w["capture"]]
    assert len(vb) == len(va) == b["metrics"]["images"]
    np.testing.assert_allclose([w["enu_m"] for w in vb], [w["enu_m"] for w in va], atol=0.02)
    np.testing.assert_allclose([w["yaw_deg"] for w in vb], [w["yaw_deg"] for w in va], atol=1e-4)
    np.testing.assert_allclose([w["gimbal_pitch_deg"] for w in vb],
                               [w["gimbal_pitch_deg"] for w in va], atol=1e-4)
    assert len(b["waypoints"]) == len(a["waypoints"])
    assert "ignored_commands" not in b                # every item of ours is understood
    assert b["metrics"]["path_length_m"] == pytest.approx(a["metrics"]["path_length_m"], abs=0.1)
    # Flyable: gcs fly's item builder takes the imported plan, one capture per viewpoint.
    items = build_items(b)
    assert sum(it.command == IMAGE_START_CAPTURE for it in items) == len(va)
    # And seen: the report runs on it (no quality arrays without the pipeline's scoring).
    html, png = write_report(out.parent)
    assert html.exists() and png.exists()


def _structure_scan(frame: LocalFrame) -> tuple[dict, np.ndarray]:
    square = np.array([[-8.0, -4.0], [8.0, -4.0], [8.0, 4.0], [-8.0, 4.0]])
    item = {"type": "ComplexItem", "complexItemType": "StructureScan", "version": 3,
            "EntranceAltitude": 25.0, "ScanBottomAlt": 0.0, "StructureHeight": 12.0,
            "Layers": 3, "GimbalPitch": -10.0, "StartFromTop": True,
            "CameraCalc": {"DistanceToSurface": 10.0, "AdjustedFootprintFrontal": 4.0,
                           "AdjustedFootprintSide": 3.0, "SensorWidth": 22.2,
                           "SensorHeight": 14.6, "FocalLength": 30.0, "ImageWidth": 750,
                           "ImageHeight": 500, "version": 2},
            "polygon": [list(_ll(frame, x, y)) for x, y in square]}
    return item, square


def test_structure_scan_flies_layers_around_the_structure_facing_it(tmp_path):
    frame = LocalFrame.from_origin(*HOME)
    scan, square = _structure_scan(frame)
    text = _qgc([_simple(22, [0, 0, 0, None, 0, 0, 25]), scan, _simple(20, [0] * 7, frame=2)])
    (tmp_path / "scan.plan").write_text(text)
    out = I.import_qgc_plan(tmp_path / "scan.plan", tmp_path / "imp")
    plan = json.loads(out.read_text())
    _schema_check(plan)
    views = [w for w in plan["waypoints"] if w["capture"]]
    # QGC's own count: int(loop length / trigger distance) per layer (+1: the immediate shot).
    loop = Polygon(square).buffer(10.0, join_style="mitre").exterior.length
    per_layer = int(loop / 3.0)
    assert 3 * per_layer <= len(views) <= 3 * (per_layer + 1)
    enu = np.array([w["enu_m"] for w in views])
    # Layers from the top: 12 - 2, 12 - 6, 12 - 10 m above home.
    np.testing.assert_allclose(sorted(set(np.round(enu[:, 2], 3))), [2.0, 6.0, 10.0])
    wall = Polygon(square)
    dist = np.array([wall.exterior.distance(Point(p[:2])) for p in enu])
    # Every photo lies on QGC's flight loop (the polygon grown 10 m, mitred corners); along
    # the sides that is 10 m from the wall, farther out at the corners.
    grown = Polygon(square).buffer(10.0, join_style="mitre").exterior
    assert max(grown.distance(Point(p[:2])) for p in enu) < 0.02
    assert dist.min() >= 10.0 - 0.01 and np.mean(np.abs(dist - 10.0) < 0.01) > 0.3
    fwd = forward_from_yaw_pitch([w["yaw_deg"] for w in views],
                                 [w["gimbal_pitch_deg"] for w in views])
    to_wall = []
    for p in enu:
        q = wall.exterior.interpolate(wall.exterior.project(Point(p[:2])))
        d = np.array([q.x - p[0], q.y - p[1]])
        to_wall.append(d / np.linalg.norm(d))
    facing = np.einsum("ij,ij->i", fwd[:, :2] / np.linalg.norm(fwd[:, :2], axis=1, keepdims=True),
                       np.array(to_wall))
    # The camera looks 90 deg right of travel on a clockwise loop: at the structure. Its ray
    # hits the structure wherever the loop runs alongside a wall; beyond the wall ends (the
    # corners of the grown loop) it still looks within 45 deg of the nearest wall point.
    from shapely.geometry import LineString

    hits = [LineString([p[:2], p[:2] + 30.0 * f[:2] / np.linalg.norm(f[:2])]).intersects(wall)
            for p, f in zip(enu, fwd)]
    assert np.mean(hits) > 0.3 and facing.min() > 0.7        # sides: 48 of 128 m of loop
    assert all(facing[np.array(hits)] > 0.99)
    np.testing.assert_allclose([w["gimbal_pitch_deg"] for w in views], -10.0)
    assert plan["camera"]["focal_length_mm"] == 30.0
    assert plan["waypoints"][-1]["kind"] == "home"


def test_survey_transects_are_photographed_at_the_trigger_distance(tmp_path):
    frame = LocalFrame.from_origin(*HOME)
    a, b, c, d = (_ll(frame, x, y) for x, y in ((0, 0), (40, 0), (40, 10), (0, 10)))
    sub = [_simple(16, [0, 0, 0, None, *a, 30]), _simple(206, [5, 0, 1, 0, 0, 0, 0], frame=2),
           _simple(16, [0, 0, 0, None, *b, 30]), _simple(16, [0, 0, 0, None, *c, 30]),
           _simple(16, [0, 0, 0, None, *d, 30]), _simple(206, [0, 0, 0, 0, 0, 0, 0], frame=2)]
    survey = {"type": "ComplexItem", "complexItemType": "survey", "version": 5,
              "TransectStyleComplexItem": {"Items": sub}}
    (tmp_path / "s.plan").write_text(_qgc([_simple(22, [0, 0, 0, None, 0, 0, 30]), survey]))
    plan = json.loads(I.import_qgc_plan(tmp_path / "s.plan", tmp_path / "imp").read_text())
    views = [w for w in plan["waypoints"] if w["capture"]]
    assert len(views) == 1 + 90 // 5                      # one at the start, then every 5 m
    enu = np.array([w["enu_m"] for w in views])
    steps = np.linalg.norm(np.diff(enu, axis=0), axis=1)
    assert np.all(steps <= 5.0 + 1e-6) and np.median(steps) == pytest.approx(5.0, abs=1e-3)
    assert all(w["gimbal_pitch_deg"] == -90.0 for w in views)   # survey default: nadir
    assert views[1]["yaw_deg"] == pytest.approx(90.0, abs=1e-3)   # flying east
    assert plan["metrics"]["images"] == len(views)


def test_airspace_is_held_against_the_mission(plan_dir, tmp_path):
    frame = LocalFrame.from_origin(*ORIGIN)
    over_other = _ll(frame, 19.0, 17.0)                    # the prohibited other building
    over_house = _ll(frame, 0.0, 0.0)                      # the target itself: allowed
    items = [_simple(22, [0, 0, 0, None, 0, 0, 20]),
             _simple(16, [0, 0, 0, None, *over_other, 20]), _simple(2000, [0, 0, 1, 0, 0, 0, 0], 2),
             _simple(16, [0, 0, 0, None, *over_house, 20]), _simple(2000, [0, 0, 1, 0, 0, 0, 0], 2),
             _simple(20, [0] * 7, frame=2)]
    home = _ll(frame, -20.0, -20.0)
    doc = json.loads(_qgc(items))
    doc["mission"]["plannedHomePosition"] = [*home, ORIGIN[2]]
    (tmp_path / "a.plan").write_text(json.dumps(doc))
    plan = json.loads(I.import_qgc_plan(tmp_path / "a.plan", tmp_path / "imp",
                                        mission_file=plan_dir / "mission.toml").read_text())
    assert plan["metrics"]["prohibited_viewpoints"] == 1
    assert plan["airspace"] == {"prohibited": ["building"], "restricted": {"street": 60.0}}
    from gcs.report import warnings

    assert warnings(plan) == ["1 viewpoint(s) in prohibited airspace"]
    # The street band -16 < y < -10 is crossed twice: out from home (-20,-20) to (19,17) over
    # a 39 x 37 m diagonal, and back from (0,0) to home over a 20 x 20 one. Counted as the
    # planner counts: its cells (y -16 .. -9.5) grown by the 1.5 m restricted margin (to the
    # next cell border, 2 m), 10.5 m north, along each diagonal.
    street = plan["metrics"]["restricted_length_m"]["street"]
    assert street == pytest.approx(10.5 * math.hypot(39, 37) / 37 + 10.5 * math.sqrt(2), abs=1.0)


@pytest.mark.parametrize("mutate, message", [
    (lambda d: "{not json", "not valid JSON"),
    (lambda d: {**d, "fileType": "Mission"}, "fileType: not a QGroundControl plan"),
    (lambda d: {**d, "version": 2}, "version: version 2; supported: 1"),
    (lambda d: {**d, "mission": {**d["mission"], "plannedHomePosition": [1, 2]}},
     "mission.plannedHomePosition: must be [lat, lon, alt AMSL]"),
    (lambda d: {**d, "mission": {**d["mission"], "items": [_simple(16, [0] * 6)]}},
     "mission.items[0].params: must be a list of 7 params"),
    (lambda d: {**d, "mission": {**d["mission"], "items": [
        {"type": "ComplexItem", "complexItemType": "vtolLanding"}]}},
     "mission.items[0].complexItemType: complexItemType 'vtolLanding' not supported"),
    (lambda d: {**d, "mission": {**d["mission"], "items": [
        {"type": "ComplexItem", "complexItemType": "StructureScan", "version": 3}]}},
     "mission.items[0].polygon: missing"),
])
def test_bad_plan_files_name_the_key_and_write_nothing(tmp_path, mutate, message):
    from typer.testing import CliRunner

    from gcs.cli import app

    base = json.loads(_qgc([_simple(22, [0, 0, 0, None, 0, 0, 10])]))
    bad = mutate(base)
    f = tmp_path / "bad.plan"
    f.write_text(bad if isinstance(bad, str) else json.dumps(bad))
    with pytest.raises(InputError, match=f"bad.plan: {message}".replace("[", r"\[")
                       .replace("]", r"\]").replace("(", r"\(").replace(")", r"\)")):
        I.import_qgc_plan(f, tmp_path / "out")
    assert not (tmp_path / "out" / "plan.json").exists()
    res = CliRunner().invoke(app, ["import-plan", str(f), "--out", str(tmp_path / "out")])
    assert res.exit_code == 2 and "error:" in res.output
    assert not (tmp_path / "out" / "plan.json").exists()


@pytest.mark.sim
def test_gcs_fly_flies_an_imported_plan(tmp_path):
    """Our .plan, imported back, is flown by the link on the simulated vehicle: every item
    reached, one photo per viewpoint."""
    from link_fixtures import Simulator, make_plan, run, write_plan_dir

    from gcs.session import FlyOptions, fly

    src = write_plan_dir(tmp_path / "ours", make_plan(n_views=4))
    E.write_qgc_plan(src, tmp_path / "ours.plan")
    d = I.import_qgc_plan(tmp_path / "ours.plan", tmp_path / "imported").parent
    plan = json.loads((d / "plan.json").read_text())
    assert plan["metrics"]["images"] == 4
    # Imported without a mission, so never checked against a proxy: refused before any link is
    # opened, flown once the operator accepts it (the CLI confirms; here the option says so).
    assert plan["safety"]["safe"] is False and "not checked" in plan["safety"]["reasons"][0]
    with pytest.raises(InfeasiblePlan, match="not safe to fly: not checked"):
        run(fly(d, "udpin://127.0.0.1:9", FlyOptions(download=False)))
    assert not (d / "flight_log.jsonl").exists()
    with Simulator(tmp_path, "--scene", "house", plan_dir=d, speed_factor=20) as sim:
        summary = run(fly(d, sim.url, FlyOptions(download=False, speed_factor=20,
                                                 accept_unsafe=True)))
    assert summary["complete"]
    assert '"unsafe_accepted"' in (d / "flight_log.jsonl").read_text()
    assert summary["items_reached"] == summary["items_total"] == len(build_items(plan))
    assert summary["captures_taken"] == 4


def _gcs(*args, stdin=subprocess.DEVNULL, timeout=180):
    env = dict(os.environ, COLUMNS="200")
    return subprocess.run([GCS, *map(str, args)], stdin=stdin, capture_output=True, text=True,
                          env=env, timeout=timeout)


def _foreign(tmp_path: Path, name: str, legs: list[tuple[float, float, float]]) -> Path:
    """A QGC .plan from home (-20, -20): take off, fly ``legs`` (ENU x, y, height above home),
    a photo at the last one, return to launch."""
    frame = LocalFrame.from_origin(*ORIGIN)
    items = [_simple(22, [0, 0, 0, None, 0, 0, legs[0][2]])]
    items += [_simple(16, [0, 0, 0, None, *_ll(frame, x, y), z]) for x, y, z in legs]
    items += [_simple(2000, [0, 0, 1, 0, 0, 0, 0], 2), _simple(20, [0] * 7, frame=2)]
    doc = json.loads(_qgc(items))
    doc["mission"]["plannedHomePosition"] = [*_ll(frame, -20.0, -20.0), ORIGIN[2]]
    (tmp_path / name).write_text(json.dumps(doc))
    return tmp_path / name


@pytest.mark.sim
def test_a_foreign_plan_through_a_tree_is_refused_until_confirmed(plan_dir, tmp_path):
    """Real processes: `gcs import-plan` checks a foreign plan against the mission's proxy like
    our own; `gcs fly` / `gcs upload` refuse the unsafe one before connecting, and fly it only
    when the operator confirms (typed on a terminal, or --yes where there is none)."""
    mission = plan_dir / "mission.toml"
    # Clear of everything at 20 m: checked and safe.
    high = json.loads(I.import_qgc_plan(_foreign(tmp_path, "high.plan", [(-20.0, 0.0, 20.0)]),
                                        tmp_path / "high", mission_file=mission).read_text())
    assert high["safety"] == {"safe": True, "reasons": [],
                              "checked_against": str(plan_dir / "proxy.ply")}
    # 5 m up straight through the tree crown (7 m high at (-15, 12)): written, marked unsafe.
    d = tmp_path / "tree"
    r = _gcs("import-plan", _foreign(tmp_path, "tree.plan", [(-15.0, 12.0, 5.0)]),
             "--mission", mission, "--out", d)
    assert r.returncode == 0, r.stderr
    safety = json.loads((d / "plan.json").read_text())["safety"]
    assert safety["safe"] is False and "obstacle" in safety["reasons"][0]
    assert "not safe to fly: " + safety["reasons"][0] in " ".join(r.stdout.split())
    # Refused before any link is opened: no vehicle listens at port 9, no flight log.
    for cmd in (("fly", d, "udpin://127.0.0.1:9", "--no-live", "--no-prompt"),
                ("upload", d, "udpin://127.0.0.1:9")):
        r = _gcs(*cmd)
        lines = [x for x in r.stderr.splitlines() if x.strip()]
        assert r.returncode == 2 and len(lines) == 1, r.stderr
        assert "not safe to fly: " + safety["reasons"][0] in lines[0] and "--accept-unsafe" \
            in lines[0]
    r = _gcs("upload", d, "udpin://127.0.0.1:9", "--accept-unsafe")       # no terminal
    assert r.returncode == 2 and "no terminal to confirm on; add --yes" in r.stderr
    assert safety["reasons"][0] in r.stdout                                 # reasons listed
    assert not (d / "flight_log.jsonl").exists()
    with Simulator(tmp_path, plan_dir=d) as sim:
        # On a terminal: a wrong answer sends nothing, the confirmation text uploads.
        for answer, code in (("no\n", 2), ("fly unsafe\n", 0)):
            master, slave = pty.openpty()
            proc = subprocess.Popen([GCS, "upload", str(d), sim.url, "--accept-unsafe"],
                                    stdin=slave, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True,
                                    env=dict(os.environ, COLUMNS="200"))
            os.close(slave)
            os.write(master, answer.encode())
            out, err = proc.communicate(timeout=120)
            os.close(master)
            assert proc.returncode == code, out + err
            assert safety["reasons"][0] in " ".join(out.split())
        assert "not confirmed; nothing was sent" not in out and \
            "read back identical" in " ".join(out.split())
        r = _gcs("upload", d, sim.url, "--accept-unsafe", "--yes")
        assert r.returncode == 0 and "read back identical" in " ".join(r.stdout.split())
