"""planning.plan_file: the one reader / writer of plan directories.

The package's schema keeps every constraint of the shared contract and only adds optional
keys; every writer's output reads back as the same document; a plan_data.npz of another plan
is refused; an edited or broken plan.json is one line naming the file and the key, as a real
process; nothing is written for an invalid plan; strict mode catches geodetic drift; cameras
are checked wherever they are built."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from link_fixtures import make_plan
from view_fixtures import make_plan_dir

from conftest import SCHEMA
from planning import plan_file as PF
from planning import tolerances
from planning.camera import CameraIntrinsics
from planning.errors import InputError

GCS = str(Path(sys.executable).parent / "gcs")
ADDED = {"safety"}          # top-level keys the package copy adds to the shared contract


def test_package_schema_is_the_shared_contract_plus_optional_keys():
    shared = json.loads(SCHEMA.read_text())
    ours = PF.schema()
    assert set(ours["properties"]) - set(shared["properties"]) == ADDED
    assert not ADDED & set(ours["required"])
    # Every constraint of the shared contract, unchanged: removing our additions (and the
    # texts) gives the shared schema back.
    stripped = copy.deepcopy(ours)
    for k in ADDED:
        del stripped["properties"][k]
    for d in (stripped, shared):
        d.pop("title"), d.pop("description")
    assert stripped == shared


def _docs(tmp_path) -> dict[str, dict]:
    """One plan.json of each writer that needs no planner run (pipeline: test_plan_invariants)."""
    from gcs import export as E
    from gcs import import_plan as I
    from planning.config import load_mission
    from planning.plan.exploration import default_area, exploration_plan

    view = make_plan_dir(tmp_path / "view")
    E.write_qgc_plan(view, tmp_path / "ours.plan")
    imported = I.import_qgc_plan(tmp_path / "ours.plan", tmp_path / "imp",
                                 mission_file=view / "mission.toml")
    m = load_mission(view / "mission.toml")
    return {"view fixture": json.loads((view / "plan.json").read_text()),
            "import": json.loads(imported.read_text()),
            "exploration": exploration_plan(m, *default_area(m, half_size_m=15.0), 40.0),
            "link fixture": make_plan(n_views=3, with_vehicle=False)}


def test_every_writer_round_trips_and_both_schemas_accept_it(tmp_path):
    shared = json.loads(SCHEMA.read_text())
    for name, doc in _docs(tmp_path).items():
        doc = json.loads(json.dumps(doc))                 # as it is on disk
        jsonschema.validate(doc, shared)                  # the shared contract holds
        PF.validate(doc, name)                            # and so does the package copy
        plan = PF.Plan.from_json(doc, name)
        out = plan.to_json()
        if "vehicle" not in doc:                          # filled in: defaults, home resolved
            assert out["vehicle"]["home_enu_m"] == doc["waypoints"][0]["enu_m"]
            out.pop("vehicle")
        assert out == doc, name
        back = PF.read_plan(PF.write_plan_dir(tmp_path / "rt" / name, plan))
        assert back.to_json() == plan.to_json() and back.identity() == plan.identity()


def test_plan_data_of_another_plan_is_refused(tmp_path):
    a = PF.write_plan_dir(tmp_path / "a", make_plan(n_views=3), {"x": np.arange(3)}).parent
    b = PF.write_plan_dir(tmp_path / "b", make_plan(n_views=4), {"x": np.arange(4)}).parent
    assert list(PF.read_plan_dir(a, data_required=True).data["x"]) == [0, 1, 2]
    (b / PF.PLAN_DATA).replace(a / PF.PLAN_DATA)
    with pytest.raises(InputError, match=r"plan_data.npz: plan_id: belongs to another plan"):
        PF.read_plan_dir(a)
    # An edited waypoint makes another plan; edited metrics do not.
    c = PF.write_plan_dir(tmp_path / "c", make_plan(n_views=4)).parent
    doc = json.loads((c / "plan.json").read_text())
    doc["metrics"]["images"] = 99
    (c / "plan.json").write_text(json.dumps(doc))
    assert PF.read_plan_dir(c, data_required=True).plan.metrics["images"] == 99
    doc["waypoints"][2]["alt_m"] += 1.0
    (c / "plan.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="belongs to another plan"):
        PF.read_plan_dir(c)


def test_edited_plan_json_is_one_line_naming_file_and_key_as_a_real_process(tmp_path):
    d = make_plan_dir(tmp_path / "p")
    doc = json.loads((d / "plan.json").read_text())
    del doc["waypoints"][1]["alt_m"]
    (d / "plan.json").write_text(json.dumps(doc))
    env = dict(os.environ, COLUMNS="200")
    for cmd in (["export", str(d), "--kml", str(tmp_path / "x.kml")], ["report", str(d)],
                ["upload", str(d), "udpin://127.0.0.1:9"]):
        r = subprocess.run([GCS, *cmd], capture_output=True, text=True, env=env, timeout=120)
        lines = [x for x in r.stderr.splitlines() if x.strip()]
        assert r.returncode == 2 and len(lines) == 1, r.stderr
        assert f"{d / 'plan.json'}: waypoints[1].alt_m: missing" in lines[0]
    assert not (tmp_path / "x.kml").exists() and not (d / "report.html").exists()
    (d / "plan.json").unlink()
    r = subprocess.run([GCS, "export", str(d), "--kml", str(tmp_path / "x.kml")],
                       capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 2 and f"{d / 'plan.json'}: missing" in r.stderr


@pytest.mark.parametrize("mutate, key", [
    (lambda d: d["frame"].pop("origin_alt_m"), "frame.origin_alt_m: missing"),
    (lambda d: d["waypoints"][2].update(capture="yes"), "waypoints[2].capture: 'yes' is not"),
    (lambda d: d["waypoints"][2].update(lat_deg=float("nan")), "waypoints[2].lat_deg"),
    (lambda d: d["camera"].update(focal_length_mm=0.0), "camera.focal_length_mm: 0.0 out of"),
    (lambda d: d["camera"].pop("image_width_px"), "camera.image_width_px: missing"),
    (lambda d: d["vehicle"].update(max_mission_items=12.5), "vehicle.max_mission_items"),
    (lambda d: d.update(safety={"safe": True}), "safety.reasons: missing"),
    (lambda d: d["frame"].update(origin_lat_deg=float("nan")), "frame.origin_lat_deg: nan"),
    (lambda d: d["geofence"]["exclusions"][0].__setitem__(1, [48.0, float("inf")]),
     "geofence.exclusions[0]: inf is not a finite number"),
])
def test_an_invalid_plan_is_never_written(tmp_path, mutate, key):
    good = make_plan(n_views=3)
    PF.write_plan_dir(tmp_path, good)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    bad = copy.deepcopy(good)
    mutate(bad)
    with pytest.raises(InputError, match=f"plan.json: {key}".replace("[", r"\[")
                       .replace("]", r"\]")):
        PF.write_plan_dir(tmp_path, bad)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before   # old plan intact


def test_strict_mode_catches_waypoints_off_their_geodetic_position(tmp_path, monkeypatch):
    doc = make_plan(n_views=3)
    doc["waypoints"][3]["lat_deg"] += 1e-5                   # ~1.1 m north of its enu_m
    assert tolerances.strict                                  # set by conftest
    with pytest.raises(AssertionError, match=r"waypoints\[3\]: lat/lon/alt lie 1.1"):
        PF.write_plan_dir(tmp_path / "strict", doc)
    assert not (tmp_path / "strict").exists()
    monkeypatch.setattr(tolerances, "strict", False)          # the check is what strict adds
    PF.write_plan_dir(tmp_path / "lax", doc)


def test_cameras_are_checked_wherever_they_are_built():
    with pytest.raises(InputError, match=r"^camera.focal_length_mm: -3.0 out of range; "
                                         r"allowed 1 to 1000$"):
        CameraIntrinsics(22.2, 14.6, -3.0, 750, 500)
    with pytest.raises(InputError, match=r"camera.image_width_px: 750.5 is not an integer"):
        CameraIntrinsics(22.2, 14.6, 30.0, 750.5, 500)
    with pytest.raises(InputError, match="camera.sensor_height_mm: nan is not a finite"):
        CameraIntrinsics(22.2, float("nan"), 30.0, 750, 500)
    assert CameraIntrinsics(22.2, 14.6, 30.0, np.int64(750), 500).image_width_px == 750


def test_a_slanted_take_off_is_checked_as_it_is_flown():
    """A foreign plan leaving home on a slant is flown as a vertical take-off to the first
    waypoint's altitude and a level leg (gcs.mission_items), and checked on that path."""
    from planning.plan.safety import as_flown

    doc = make_plan(n_views=3)
    del doc["waypoints"][1], doc["waypoints"][-2]          # no climb, no descent column
    plan = PF.as_plan(doc)
    t = as_flown(plan)
    home, first, last = plan.enu[0], plan.enu[1], plan.enu[-2]
    assert len(t.positions) == len(plan.enu) + 2
    np.testing.assert_allclose(t.positions[1], [home[0], home[1], first[2]])
    np.testing.assert_allclose(t.positions[-2], [home[0], home[1], last[2]])
    assert t.kind[1] == t.kind[-2] == "transit" and not t.capture[[1, -2]].any()
    np.testing.assert_allclose(t.positions[2:-2], plan.enu[1:-1])
    assert len(as_flown(PF.as_plan(make_plan(n_views=3))).positions) == len(doc["waypoints"]) + 2


def test_plan_metrics_are_written_once_in_the_contract_order_and_precision():
    """PlanMetrics.to_json: the keys in plan.json's order, lengths to the cm, the flight time
    to 0.1 s, timings to the ms, connectivity only when computed; the schema accepts it."""
    g = PF.GraphMetrics(nodes=10, edges=20, restricted_nodes=1, restricted_edges=2,
                        rewarding_nodes=7)
    m = PF.PlanMetrics(path_length_m=np.float64(123.4567), images=12,
                       restricted_length_m={"street": 4.005001},
                       traversed_length_m={"lawn": 8.123, "street": 4.005001},
                       prohibited_viewpoints=0, predicted={"certainty": 0.5},
                       flight_time_s=301.26, graph=g, baselines={},
                       timings_s={"load": 0.00049, "graph": 1.23456})
    d = m.to_json()
    assert list(d) == ["path_length_m", "images", "restricted_length_m", "traversed_length_m",
                       "prohibited_viewpoints", "predicted", "flight_time_s", "graph",
                       "baselines", "timings_s"]
    assert d["path_length_m"] == 123.46 and type(d["path_length_m"]) is float
    assert d["restricted_length_m"] == {"street": 4.01}
    assert d["traversed_length_m"] == {"lawn": 8.12, "street": 4.01}
    assert d["flight_time_s"] == 301.3 and d["timings_s"] == {"load": 0.0, "graph": 1.235}
    assert d["graph"] == {"nodes": 10, "edges": 20, "restricted_nodes": 1,
                          "restricted_edges": 2, "rewarding_nodes": 7}
    con = {"components": 1}
    assert list(replace(m, connectivity=con).to_json())[-1] == "connectivity"
    assert replace(m, connectivity=con).to_json()["connectivity"] == con
    doc = make_plan(n_views=3)
    doc["metrics"] = json.loads(json.dumps(d))
    PF.validate(doc, "metrics")
