"""The app shows PX4's failsafe the moment the GCS names it (issue 25: "gcs fly and the app")."""

from __future__ import annotations

from types import SimpleNamespace

from gcs.app.vehicle import VehicleSession
from gcs.failsafe import CAUSE, Failsafe


def test_a_named_failsafe_reaches_the_page_once():
    sent = []
    v = VehicleSession(sent.append, frame_of=None)
    v._on_tick(SimpleNamespace(failsafe=None))
    assert sent == []
    gps = Failsafe(CAUSE["gps_lost"], "Failsafe activated: Autopilot disengaged, switching to "
                   "Descend", "LAND", 1.0)
    state = SimpleNamespace(failsafe=gps)
    v._on_tick(state)
    v._on_tick(state)                                  # every tick after: not again
    assert len(sent) == 1 and v.flight is state
    m = sent[0]
    assert m["type"] == "failsafe" and m["cause"] == "gps_lost" and m["mode"] == "LAND"
    assert m["line"] == gps.line() and "GPS lost" in m["line"] and "Descend" in m["line"]
    battery = Failsafe(CAUSE["battery_critical"], "Critical battery level", "RETURN_TO_LAUNCH",
                       2.0)
    v._on_tick(SimpleNamespace(failsafe=battery))      # a second, different one: shown too
    assert [m["cause"] for m in sent] == ["gps_lost", "battery_critical"]
