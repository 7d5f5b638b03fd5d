"""PX4's failsafes named from what the vehicle says and does (gcs.failsafe.Diagnoser, pure), and
the interrupted sortie they leave (gcs.session: the cause, the remedy, the item to resume from,
the photos confirmed). No vehicle: texts and flight modes as PX4 1.16 sends them."""

import pytest

from gcs import mission_items as M
from gcs.flightlog import FlightLog, read_log, resume_point
from gcs.failsafe import REACTION_WAIT_S, Diagnoser, classify, one_line
from gcs.monitor import FlightState
from gcs.session import SortieInterrupted, _interrupted
from link_fixtures import make_plan

# PX4 SITL's event when SIM_GPS_USED went to 0 mid-mission (PX4 1.16, observed)
PX4_GPS_LOST = ("Failsafe activated: Autopilot disengaged, switching to Descend\n- Navigation "
                "error: No valid position estimate\n- Navigation error: No valid global position "
                "estimate\n- No manual control input\n")
PX4_GPS_LOST_LINE = ("Failsafe activated: Autopilot disengaged, switching to Descend; Navigation "
                     "error: No valid position estimate; Navigation error: No valid global "
                     "position estimate; No manual control input")


@pytest.mark.parametrize("text, cause", [
    (PX4_GPS_LOST, "gps_lost"),
    ("Failsafe: blind land", "gps_lost"),
    ("Preflight: GPS fix too low", "gps_lost"),
    ("Low battery\t", "battery_low"),
    ("Low battery level, return advised", "battery_low"),
    ("Critical battery level: switching to RTL in 5 seconds", "battery_critical"),
    ("Critical battery", "battery_critical"),
    ("Emergency battery level: switching to Land", "battery_emergency"),
    ("Remaining flight time low: switching to RTL", "flight_time_low"),
    ("Dangerously low battery! Shutting system down in 60 seconds", "battery_emergency"),
    ("Connection to ground station lost", "datalink_lost"),
    ("Geofence: approaching or outside geofence", "geofence"),
    ("Geofence violation: exceeding maximum distance to Home", "geofence"),
    # PX4's mission check at upload time, not a breach in flight
    ("Geofence violation for waypoint 12", None),
    ("Takeoff detected", None),
    ("Failsafe activated: entering Hold for 5 seconds", None),     # says no cause
    ("Mission finished, landed", None),
])
def test_px4_words_name_the_cause(text, cause):
    got = classify(text)
    assert (got.name if got else None) == cause


def _diag():
    said = []
    d = Diagnoser(said.append)
    d.on_mode("MISSION", 0.0)
    return d, said


def test_gps_loss_is_named_gps_not_the_geofence_text_around_it():
    """The issue's flight: PX4 also reports its geofence (and, once landed, its pre-flight
    check); the GPS loss is the cause."""
    d, said = _diag()
    d.on_text("Geofence: approaching or outside geofence", 10.0)
    d.on_text(PX4_GPS_LOST, 10.2)
    d.tick(10.25)
    assert said == []                                   # waits for PX4's reaction ...
    d.on_mode("LAND", 10.3)
    d.tick(10.35)                                       # ... which came 0.1 s later
    assert len(said) == 1
    f = said[0]
    assert (f.cause.name, f.said, f.mode, f.heard_t) == ("gps_lost", PX4_GPS_LOST_LINE,
                                                          "LAND", 10.2)
    assert f.leaves_mission
    line = f.line()
    assert "\n" not in line and line.startswith("PX4 failsafe: GPS lost (PX4: \"Failsafe "
                                                "activated: Autopilot disengaged")
    assert line.endswith("the vehicle is landing where it is (LAND)")
    for later in ("Preflight: GPS fix too low", "Geofence: approaching or outside geofence"):
        d.on_text(later, 12.0)                          # after: not a new cause
    d.tick(13.0)
    assert len(said) == 1


def test_one_line_joins_px4s_reasons():
    assert one_line(PX4_GPS_LOST) == PX4_GPS_LOST_LINE
    assert one_line("Low battery\t") == "Low battery"


def test_mode_first_then_the_failsafe_text_is_one_announcement():
    d, said = _diag()
    d.on_mode("LAND", 5.0)
    d.on_text("Failsafe: blind land", 5.4)
    d.tick(5.45)
    assert [(f.cause.name, f.mode) for f in said] == [("gps_lost", "LAND")]


def test_battery_as_px4_sent_it_low_warning_then_critical_hold_then_return():
    """PX4 SITL, SIM_BAT_MIN_PCT 6 mid-mission (observed): "Low battery" and the mission goes
    on; at the critical level a HOLD of COM_FAIL_ACT_T (5 s), then RTL."""
    d, said = _diag()
    d.on_text("Low battery\t", 7.25)
    d.on_text("Low battery level, return advised", 7.25)
    d.tick(7.25 + REACTION_WAIT_S / 2)
    assert said == []
    d.tick(7.25 + REACTION_WAIT_S)
    assert [(f.cause.name, f.mode, f.leaves_mission) for f in said] == [
        ("battery_low", "MISSION", False)]
    assert "flying on with the mission" in said[0].line()
    # the critical level, a better-ranked cause: announced with PX4's HOLD at once ...
    d.on_text("Critical battery level: switching to RTL in 5 seconds", 8.76)
    d.on_mode("HOLD", 8.83)
    d.tick(8.85)
    d.on_text("Critical battery", 9.08)
    d.on_text("Critical battery level: switching to RTL", 9.28)
    d.on_mode("RETURN_TO_LAUNCH", 9.35)
    d.tick(9.35 + REACTION_WAIT_S)                      # ... and its return after the hold
    assert [(f.cause.name, f.mode, f.heard_t) for f in said[1:]] == [
        ("battery_critical", "HOLD", 8.76), ("battery_critical", "RETURN_TO_LAUNCH", 9.35)]
    assert said[-1].said == "Critical battery level: switching to RTL in 5 seconds"
    assert d.current is said[-1]


def test_same_cause_new_reaction_is_announced():
    d, said = _diag()
    d.on_text("Low battery level, return advised", 1.0)
    d.tick(2.5)
    d.on_mode("RETURN_TO_LAUNCH", 3.0)      # PX4 acts on its warning later, no new text
    d.tick(3.0 + REACTION_WAIT_S)
    assert [(f.cause.name, f.mode) for f in said] == [("battery_low", "MISSION"),
                                                      ("battery_low", "RETURN_TO_LAUNCH")]


def test_someone_elses_mode_change_is_named_after_the_wait():
    d, said = _diag()
    d.on_mode("HOLD", 20.0)
    d.tick(20.0 + REACTION_WAIT_S - 0.05)
    assert said == []
    d.tick(20.0 + REACTION_WAIT_S)
    assert [(f.cause.name, f.mode, f.said) for f in said] == [
        ("mode_taken", "HOLD", "switched to HOLD, no failsafe reported")]
    assert "someone else (RC or another GCS)" in said[0].line()


@pytest.mark.parametrize("case", ["commanded", "resumed", "landed", "before_mission"])
def test_mode_changes_that_are_nobody_elses(case):
    said = []
    d = Diagnoser(said.append)
    if case != "before_mission":
        d.on_mode("MISSION", 0.0)
    d.on_mode("HOLD", 1.0, expected=(case == "commanded"))
    if case == "resumed":
        d.on_mode("MISSION", 1.5)           # paused and resumed by someone: nothing to say
    d.tick(5.0, flying=(case != "landed"))
    assert said == []


def test_a_return_seen_when_the_link_comes_back_is_the_data_link_failsafe():
    d, said = _diag()
    d.on_mode("RETURN_TO_LAUNCH", 30.0, link_back=True)
    d.tick(31.5)
    assert [(f.cause.name, f.mode) for f in said] == [("datalink_lost", "RETURN_TO_LAUNCH")]
    assert "COM_DL_LOSS_T" in said[0].line()


def test_interrupted_sortie_names_cause_remedy_resume_item_and_photos(tmp_path):
    plan = make_plan(n_views=8)
    items = M.build_items(plan)
    caps = M.capture_seqs(items)
    d, said = _diag()
    d.on_text(PX4_GPS_LOST, 3.0)
    d.on_mode("LAND", 3.1)
    d.tick(3.2)
    reached = caps[2] + 1                       # three photos confirmed, then the GPS went
    st = FlightState(sortie=0, sorties=1, items=items, origin=list(range(len(items))),
                     total=len(items), current=reached, reached=reached, captures=3,
                     captures_total=len(caps), failsafe=said[0], airborne_seen=True)
    log_path = tmp_path / "flight_log.jsonl"
    with FlightLog(log_path) as flog:
        flog.write("session", resume=None)
        flog.write("sortie_start", sortie=0)
        for seq in range(reached):
            flog.write("item", sortie=0, seq=seq)
        err = _interrupted(flog, st, 0, 12.0)
    assert isinstance(err, SortieInterrupted)
    msg = str(err)
    assert "\n" not in msg
    assert msg.startswith(f"sortie 1 ended early, the vehicle landed at item {reached}/"
                          f"{len(items)}: GPS lost (PX4: \"{PX4_GPS_LOST_LINE}\", then LAND)")
    assert f"3 of {len(caps)} photos of the sortie confirmed" in msg
    assert "restore the GPS fix" in msg and "take-off spot" in msg
    assert "swap the battery" not in msg                # the wrong remedy
    assert msg.endswith(f"`gcs fly DIR URL --resume` to continue at item {reached}")
    end = read_log(log_path)[-1]
    assert end["kind"] == "sortie_end" and end["interrupted"]
    assert (end["cause"], end["resume_item"], end["captures_confirmed"]) == (
        "gps_lost", [0, reached], 3)
    assert end["failsafe"]["said"] == PX4_GPS_LOST_LINE
    assert resume_point(read_log(log_path)) == (0, reached)


def test_early_landing_without_a_known_failsafe_does_not_guess_a_cause(tmp_path):
    items = M.build_items(make_plan(n_views=4))
    st = FlightState(items=items, origin=list(range(len(items))), total=len(items), current=5,
                     reached=5, last_status="Landing at current position",
                     airborne_seen=True)
    with FlightLog(tmp_path / "log.jsonl") as flog:
        msg = str(_interrupted(flog, st, 0, 1.0))
    assert "no failsafe the GCS recognised" in msg and "Landing at current position" in msg
    assert "swap the battery" not in msg and "--resume` to continue at item 5" in msg


def test_gps_lost_seen_in_telemetry_when_px4s_event_is_lost():
    """PX4 says its GPS failsafe only in an event; MAVSDK can lose events ("Events got
    lost"): GPS_RAW_INT without a fix names the cause, PX4's words replace it if they come."""
    d, said = _diag()
    d.on_fact("gps_lost", "GPS: NO_GPS, 0 satellites", 4.95)
    d.on_mode("LAND", 5.55)
    d.tick(5.6)
    assert [(f.cause.name, f.said, f.mode) for f in said] == [
        ("gps_lost", "GPS: NO_GPS, 0 satellites", "LAND")]
    d2, said2 = _diag()
    d2.on_fact("gps_lost", "GPS: NO_GPS, 0 satellites", 4.95)
    d2.on_text(PX4_GPS_LOST, 5.49)
    d2.on_fact("gps_lost", "GPS: NO_GPS, 0 satellites", 5.5)       # repeated at its rate
    d2.on_mode("LAND", 5.55)
    d2.tick(5.6)
    assert [(f.said, f.heard_t) for f in said2] == [(PX4_GPS_LOST_LINE, 5.49)]


def test_no_new_reaction_is_announced_once_landed():
    d, said = _diag()
    d.on_text(PX4_GPS_LOST, 1.0)
    d.on_mode("LAND", 1.1)
    d.tick(1.2)
    d.on_mode("HOLD", 9.0, flying=False)        # PX4 after touch-down, before disarm is seen
    d.tick(12.0, flying=False)
    assert [f.mode for f in said] == ["LAND"]


def test_the_live_view_shows_the_failsafe_line():
    from rich.console import Console

    from gcs.monitor import render_view
    d, said = _diag()
    d.on_text(PX4_GPS_LOST, 1.0)
    d.on_mode("LAND", 1.1)
    d.tick(1.2)
    console = Console(width=400, record=True)
    console.print(render_view(FlightState(failsafe=said[0])))
    assert said[0].line() in console.export_text()
    console = Console(width=400, record=True)
    console.print(render_view(FlightState()))
    assert "failsafe" not in console.export_text()
