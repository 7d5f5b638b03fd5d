"""The capture ledger on hand-made confirmations: which photo belongs to which capture item."""

import copy
import json
from types import SimpleNamespace

import pytest

from gcs import mission_items as M
from gcs.captures import CaptureLedger, missed_captures, sortie_captures
from gcs.flightlog import FlightLog, read_log
from link_fixtures import make_plan
from planning.plan_file import as_plan


def _msg(cap, component=100, result=1, index=0, dlat=0.0):
    lat, lon, alt = cap.station
    return SimpleNamespace(component_id=component, fields_json=json.dumps({
        "lat": int(round((lat + dlat) * 1e7)), "lon": int(round(lon * 1e7)),
        "alt": int(round(alt * 1000)), "image_index": index, "capture_result": result,
        "file_url": f"IMG_{index:05d}.jpg"}))


@pytest.fixture
def ledger(tmp_path):
    plan = as_plan(make_plan(n_views=6))
    sorties = M.build_sorties(plan)
    items = sorties[0]
    caps = sortie_captures(plan, sorties, 0, items, list(range(len(items))))
    with FlightLog(tmp_path / "log.jsonl") as flog:
        flog.write("session", resume=None, refly=None)
        yield CaptureLedger(caps, flog, 0, timeout_s=5.0), tmp_path / "log.jsonl"


def test_each_photo_goes_to_its_own_station_and_only_cameras_count(ledger):
    lg, _ = ledger
    c = lg.captures
    assert [x.capture for x in c] == list(range(6))
    for x in c[:3]:
        lg.reached(x.mission_seq, now=0.0)
    # the autopilot's own trigger feedback (component 1) is not a photo
    assert lg.on_message(_msg(c[0], component=1), current=c[2].mission_seq) is None
    assert lg.triggers == 1 and lg.confirmed == 0
    # ... unless its hot-shoe feedback is wired (PX4 CAM_CAP_FBACK 1): then it is the camera's
    wired = CaptureLedger(copy.deepcopy(c), None, 0, autopilot_feedback=True)
    assert wired.on_message(_msg(c[0], component=1), c[2].mission_seq).capture == 0
    # photos arrive out of order: each is matched by where it was taken
    assert lg.on_message(_msg(c[1], index=1), c[2].mission_seq, now=1.0) is c[1]
    assert lg.on_message(_msg(c[0], index=0), c[2].mission_seq, now=1.0) is c[0]
    # 1e-3 deg (110 m) away from every open station: waits, then logged unmatched, not counted
    assert lg.on_message(_msg(c[2], index=2, dlat=1e-3), c[2].mission_seq, now=1.0) is None
    assert lg.confirmed == 2 and len(lg.pending) == 1
    # a photo at a station the GCS has not yet heard reached (progress lags the camera) waits
    # for that item, then counts
    assert lg.on_message(_msg(c[4], index=4), c[2].mission_seq, now=1.0) is None
    assert lg.reached(c[3].mission_seq, now=1.1) is c[3] and c[4].confirmed is None
    lg.reached(c[4].mission_seq, now=1.2)
    assert c[4].confirmed is not None and lg.confirmed == 3
    # the index heard twice (an answer to a re-request) counts once
    assert lg.on_message(_msg(c[4], index=4), c[4].mission_seq, now=1.3) is None
    # index 3 (capture 3's) never came: it is what the camera is asked for once 3 is overdue
    assert lg.wanted_indices() == []
    lg.tick(now=7.0)
    assert lg.wanted_indices() == [2, 3, 5, 6]
    lg.close()
    assert len(lg.unmatched) == 1 and [x.capture for x in lg.missed] == [2, 3]


def test_overdue_failed_and_late_confirmations(ledger):
    lg, path = ledger
    c = lg.captures
    for x in c[:4]:
        lg.reached(x.mission_seq, now=0.0)
    lg.on_message(_msg(c[0], index=0), c[3].mission_seq, now=1.0)
    assert lg.on_message(_msg(c[1], index=1, result=0), c[3].mission_seq, now=1.0) is None
    assert [x.capture for x in lg.tick(now=4.0)] == []
    assert [x.capture for x in lg.tick(now=6.0)] == [2, 3]          # overdue after 5 s
    assert lg.on_message(_msg(c[3], index=3), c[3].mission_seq, now=7.0) is c[3]  # late
    lg.close()
    assert [x.capture for x in lg.missed] == [1, 2] and lg.confirmed == 2
    recs = read_log(path)
    assert [r["capture"] for r in recs if r["kind"] == "photo" and r.get("late")] == [3]
    assert missed_captures(recs) == [1, 2]
    # a later run (a re-flight) confirms capture 2: only 1 is left
    recs += [{"kind": "session", "refly": [1, 2]},
             {"kind": "photo", "matched": True, "ok": True, "capture": 2}]
    assert missed_captures(recs) == [1]
    # flown again from the start: the old misses no longer count
    assert missed_captures(recs + [{"kind": "session", "resume": None}]) == []
