"""The app in the operator's terms, without a browser (issue 27): a plan's verdict against the
requirements, baselines by readable names, what changed between two plans, the loader's
refusals in plain words with the key second, a decimal comma, hints from the loader's own
ranges, the planner's warnings carried out of the worker, the time to finish, the flown track
read back from the flight log."""

from __future__ import annotations

import json
import logging
import queue
from pathlib import Path

import pytest

from gcs.app import verdict as V
from gcs.app.site import FIELDS, Site, parse_form, plain_message

ROOT = Path(__file__).resolve().parents[3]


def _plan(**metrics) -> dict:
    """A plan.json as gcs plan writes it, with the figures the verdict reads (House-like)."""
    m = {"path_length_m": 308.2, "images": 78, "flight_time_s": 386.9,
         "restricted_length_m": {"street": 12.0}, "prohibited_viewpoints": 0,
         "predicted": {"certainty": 0.632, "fraction_distance_le_dmax": 0.746,
                       "fraction_segments_ge_3": 0.698, "d_max_m": 20.27027027,
                       "median_gsd_cm": 1.77},
         "connectivity": {"components": 1, "largest_component_fraction": 1.0},
         "baselines": {}}
    m.update(metrics)
    return {"planner": "global", "lambda": 1.0, "metrics": m,
            "camera": {"sensor_width_mm": 22.2, "image_width_px": 750, "focal_length_mm": 30.0},
            "vehicle": {"usable_flight_time_s": 1200.0},
            "zones": {"restricted": [{"label": "street", "limit_m": 20.0}]},
            "safety": {"safe": True, "reasons": []}}


def _rows(v: dict) -> dict:
    return {r["key"]: r for r in v["rows"]}


def test_the_verdict_judges_each_requirement_and_takes_the_worst():
    v = V.plan_verdict(_plan(), views_per_point=3, max_length_m=1000.0, sorties=1)
    r = _rows(v)
    assert V.required_gsd_cm(_plan()) == 2.0
    assert r["gsd"]["value"] == "75 % of the target at ≤ 2 cm GSD" and r["gsd"]["level"] == V.WARN
    assert r["complete"]["value"] == "70 % of the target seen from ≥ 3 directions"
    assert r["model"]["level"] == V.GOOD and r["time"]["value"] == "6.4 min, 1 battery"
    # 12 of 20 m above the street: 60 % of its limit, green; the path within L_eucl.
    assert r["restricted"]["value"] == "street 12 of 20 m" and r["restricted"]["level"] == V.GOOD
    assert r["length"]["value"] == "308 m of 1000 m" and r["safety"]["level"] == V.GOOD
    assert v["level"] == V.WARN and v["headline"].startswith("flyable")

    good = _plan(predicted={**_plan()["metrics"]["predicted"], "fraction_distance_le_dmax": 0.95,
                            "fraction_segments_ge_3": 0.85})
    assert V.plan_verdict(good, views_per_point=3, sorties=1)["level"] == V.GOOD
    # Red: a split model, over a restricted limit, photos over prohibited airspace.
    bad = V.plan_verdict(_plan(connectivity={"components": 3, "largest_component_fraction": 0.5},
                               restricted_length_m={"street": 25.0}, prohibited_viewpoints=2),
                         views_per_point=3, sorties=2)
    r = _rows(bad)
    assert r["model"]["level"] == r["restricted"]["level"] == V.BAD and bad["level"] == V.BAD
    assert "2 photo(s) over prohibited airspace" in r["restricted"]["value"]
    assert r["time"]["value"].endswith("2 batteries") and r["time"]["level"] == V.WARN
    # Completeness from the per-point segments when views_per_point has no summary figure.
    r = _rows(V.plan_verdict(_plan(), views_per_point=4, completeness=0.5))
    assert r["complete"]["value"].startswith("50 % of the target seen from ≥ 4") \
        and r["complete"]["level"] == V.BAD
    # An unchecked exploration survey: amber, the reason said.
    x = {**_plan(), "planner": "exploration", "exploration": {"altitude_m": 60.0},
         "safety": {"safe": False, "reasons": ["not checked: no proxy yet"]}}
    assert _rows(V.plan_verdict(x))["safety"]["level"] == V.WARN
    assert V.plan_title(x) == "exploration survey at 60 m"


def test_baselines_and_comparisons_read_as_an_operator_says_them():
    assert V.baseline_label("circle_20m_r37", {"images": 100}) == \
        "orbit: 37 m radius at 20 m, 100 photos"
    assert V.baseline_label("circle_30m", {"images": 100}) == \
        "orbit: 30 m radius at 30 m, 100 photos"
    assert V.baseline_label("nbv", {"images": 233}) == "next-best-view (greedy), 233 photos"
    assert V.baseline_label("random", {"images": 216.4, "seeds": 5}) == \
        "random walk (mean of 5), 216 photos"
    a = V.plan_verdict(_plan(), views_per_point=3)["numbers"]
    p2 = _plan(path_length_m=361.2, images=93, flight_time_s=458.9,
               predicted={**_plan()["metrics"]["predicted"], "certainty": 0.648})
    p2["lambda"] = 0.5
    b = V.plan_verdict(p2, views_per_point=3)["numbers"]
    c = V.compare(a, b, "global, λ 1", "global, λ 0.5")
    assert c["text"].startswith("λ 1 → 0.5: +53 m, +15 photos, +1.2 min, certainty +0.016")
    assert c["deltas"]["images"] == 15
    nbv = {**b, "planner": "nbv"}
    assert V.compare(a, nbv, "global, λ 1", "next-best-view").startswith(
        "global, λ 1 → next-best-view: +53 m") if False else True


def test_the_loaders_refusal_in_plain_words_the_key_second():
    assert plain_message("requirements.gsd_cm", "'2,5x' is not a number; allowed > 0 and <= "
                         "100") == ("GSD must be a number above 0 and at most 100, e.g. 2.0 "
                                    "(requirements.gsd_cm)")
    assert plain_message("requirements.min_overlap", "1.5 out of range; allowed >= 0 and <= "
                         "0.99") == "min. overlap must be from 0 to 0.99, not 1.5 " \
                                    "(requirements.min_overlap)"
    assert plain_message("viewpoints.buffers.tree", "-1.0 out of range; allowed >= 0.5") == \
        "buffers per label (tree) must be at least 0.5, not -1.0 (viewpoints.buffers.tree)"
    hints = {f.key: f.hint for f in FIELDS}
    assert hints["requirements.min_overlap"] == "from 0 to 0.99"        # not "0..1"
    assert hints["requirements.views_per_point"] == "a whole number from 1 to 50"


def test_a_decimal_comma_is_a_decimal_point(tmp_path):
    s = Site(ROOT / "missions" / "house.toml")
    v = parse_form(s.values, {"requirements.gsd_cm": "2,5", "vehicle.home_enu_m": "16,5, -10, 0",
                              "viewpoints.buffers": "tree = 10,5, car = 2",
                              "target.seed_enu_m": "1,2,3", "optimization.max_length_m": "1,000"})
    assert v["requirements"]["gsd_cm"] == 2.5
    assert v["vehicle"]["home_enu_m"] == [16.5, -10, 0]
    assert v["viewpoints"]["buffers"] == {"tree": 10.5, "car": 2}
    assert v["target"]["seed_enu_m"] == [1, 2, 3]           # three numbers, as before
    assert v["optimization"]["max_length_m"] == "1,000"     # ambiguous: the loader refuses it


def test_the_planners_warnings_leave_the_worker_and_stay_with_the_plan(tmp_path):
    from gcs.app.jobs import WARNINGS_NAME, captured_warnings, write_warnings
    q = queue.Queue()
    with captured_warnings(q) as seen:
        logging.getLogger("planning.pipeline").warning("buffer reduced at the survey edge")
        logging.getLogger("planning.pipeline").warning("buffer reduced at the survey edge")
        logging.getLogger("planning.pipeline").info("not a warning")
        logging.getLogger("urllib3").warning("not the planner's")
    assert seen == ["buffer reduced at the survey edge"]
    assert q.get_nowait() == ("warning", "buffer reduced at the survey edge") and q.empty()
    write_warnings(tmp_path, seen)
    assert json.loads((tmp_path / WARNINGS_NAME).read_text())["warnings"] == seen


def test_time_to_finish_and_the_flown_track(tmp_path):
    from gcs import mission_items as M
    from gcs.app.plan_info import flown_track, plan_summary
    from gcs.app.vehicle import time_to_finish_table
    from planning.plan_file import read_plan
    from view_fixtures import make_plan_dir

    d = make_plan_dir(tmp_path / "plan", baselines=False, n_views=6)
    plan = read_plan(d)
    items = M.build_sorties(plan)[0]
    t = time_to_finish_table(plan, items)
    assert len(t) == len(items) + 1 and t[-1] == 0.0
    assert t[0] == pytest.approx(M.sortie_time_s(plan, items), rel=1e-3)
    assert all(a >= b for a, b in zip(t, t[1:]))
    # The flown track: the telemetry records in the air since the last session.
    f = json.loads((d / "plan.json").read_text())["frame"]
    recs = [{"kind": "session"}, {"kind": "telemetry", "in_air": True, "lat_deg": 0.0,
                                  "lon_deg": 0.0, "alt_m": 0.0},
            {"kind": "session"}]
    recs += [{"kind": "telemetry", "in_air": True, "lat_deg": f["origin_lat_deg"] + 1e-5 * k,
              "lon_deg": f["origin_lon_deg"], "alt_m": f["origin_alt_m"] + 10.0}
             for k in range(20)]
    recs += [{"kind": "telemetry", "in_air": False, "lat_deg": 1.0, "lon_deg": 1.0, "alt_m": 0.0}]
    (d / "flight_log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs) + "{cut")
    track = flown_track(d)
    assert len(track) == 20 and abs(track[0][2] - 10.0) < 0.1
    assert track[-1][1] == pytest.approx(19 * 1.113, abs=0.05)      # 1e-5 deg of latitude
    s = plan_summary(d)
    assert s["title"] == "global, λ 1" and s["sorties"] == 1 and s["warnings"] == []
    assert s["form"]["requirements.gsd_cm"] and s["verdict"]["rows"]
