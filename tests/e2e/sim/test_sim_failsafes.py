"""PX4's failsafes on our simulator, over real processes and UDP (issue 25): GPS lost mid-mission
(PX4's blind land), the battery's critical level (return), someone else's mode change; what
`gcs fly` says, what it logs, and what `--resume` does afterwards."""

import re

import pytest

from gcs import mission_items as M
from gcs.errors import LinkError
from gcs.flightlog import read_log
from gcs.link import open_link
from gcs.failsafe import one_line
from gcs.session import FlyOptions, SortieInterrupted, fly
from gcs.sim import flight as F
from link_fixtures import Simulator, make_plan, run, write_plan_dir

pytestmark = pytest.mark.sim

SPEED = 20.0
# PX4's report (status text) → the GCS's one line naming it (the issue's bound).
SAY_WITHIN_S = 2.0


def _fly_interrupted(d, sim, **opts) -> SortieInterrupted:
    with pytest.raises(SortieInterrupted) as e:
        run(fly(d, sim.url, FlyOptions(speed_factor=SPEED, **opts)))
    return e.value


def _named_in_time(recs, cause: str, text: str) -> dict:
    """The failsafe record of ``cause``, checked against PX4's report of ``text``."""
    said = [r for r in recs if r["kind"] == "failsafe" and r["cause"] == cause]
    assert said, [r for r in recs if r["kind"] in ("failsafe", "status_text")]
    heard = next(r for r in recs if r["kind"] == "status_text" and r["text"] == text)
    assert said[0]["said"] == one_line(text)
    assert 0.0 <= said[0]["t"] - heard["t"] <= SAY_WITHIN_S
    return said[0]


def _photos_logged(recs) -> int:
    return len([r for r in recs if r["kind"] == "capture"])


def test_gps_lost_mid_mission_is_named_and_resume_says_why_not_until_ready(tmp_path):
    plan = make_plan(n_views=4)
    d = write_plan_dir(tmp_path / "plan", plan)
    with Simulator(tmp_path, "--gps-lost-after", "1.2", plan_dir=d, speed_factor=SPEED) as sim:
        async def go():
            async with open_link(sim.url) as link:
                with pytest.raises(SortieInterrupted) as e:
                    await fly(d, sim.url, FlyOptions(speed_factor=SPEED), link=link)
                await link.param.set_param_int("SIM_GPS_USED", 0)    # still out
                with pytest.raises(LinkError) as again:
                    await fly(d, sim.url, FlyOptions(resume=True, speed_factor=SPEED,
                                                     ready_timeout_s=1.5), link=link)
                await link.param.set_param_int("SIM_GPS_USED", 10)   # back (PX4 SITL's param)
                flown = await fly(d, sim.url, FlyOptions(resume=True, speed_factor=SPEED,
                                                         ready_timeout_s=10), link=link)
                return e.value, str(again.value), flown
        err, no_gps, flown = run(go())
    msg = str(err)
    assert f"GPS lost (PX4: \"{one_line(F.TEXT_GPS_LOST)}\", then LAND)" in msg
    assert "restore the GPS fix" in msg and "swap the battery" not in msg
    recs = read_log(d / "flight_log.jsonl")
    _named_in_time(recs, "gps_lost", F.TEXT_GPS_LOST)
    assert not [r for r in recs if r["kind"] == "action" and r["name"] == "rtl"]   # PX4 decides
    end = next(r for r in recs if r["kind"] == "sortie_end")
    first = recs[:recs.index(end)]                      # the interrupted run
    photos = _photos_logged(first)
    assert end["interrupted"] and end["cause"] == "gps_lost"
    assert end["captures_confirmed"] == photos == err.record["captures_confirmed"]
    reached = [r["seq"] for r in first if r["kind"] == "item"]
    nxt = max(reached) + 1
    assert end["resume_item"] == [0, nxt]
    assert f"{photos} of 4 photos of the sortie confirmed" in msg
    assert msg.endswith(f"--resume` to continue at item {nxt}")
    summary = [r for r in recs if r["kind"] == "summary"][0]
    assert not summary["complete"] and summary["cause"] == "gps_lost"
    assert summary["resume_item"] == end["resume_item"]
    # no GPS: refused at the readiness gate, with the remedy
    assert no_gps.startswith(f"cannot resume at sortie 1, item {nxt}: ")
    assert "gate 'gps' never passed" in no_gps and "SIM_GPS_USED 10" in no_gps
    # GPS back: resumed where the blind land put it down. PX4 would refuse that spot (it
    # re-homes where it arms: test_px4_faults); the simulator keeps its home, so a warning
    assert flown["complete"]
    recs = read_log(d / "flight_log.jsonl")
    assert any(r["kind"] == "warning" and re.match(r"the vehicle stands \d+ m from the "
                                                    "plan's take-off spot", r["message"])
               for r in recs)
    assert [r["resume"] for r in recs if r["kind"] == "session"] == [None, [0, nxt], [0, nxt]]
    caps = sorted(r["seq"] for r in recs if r["kind"] == "capture")
    assert caps == M.capture_seqs(M.build_items(plan))     # every photo once, none lost


def test_battery_critical_is_named_and_its_return_left_to_the_vehicle(tmp_path):
    d = write_plan_dir(tmp_path / "plan", make_plan(n_views=4))
    # as on PX4 SITL (test_px4_faults): drained fast to a floor of 6 %, below the critical
    # level, above the emergency one (5 %)
    with Simulator(tmp_path, "--battery-endurance", "40", "--battery-min-pct", "6",
                   plan_dir=d, speed_factor=SPEED) as sim:
        err = _fly_interrupted(d, sim)
    msg = str(err)
    assert f"battery at its critical level (PX4: \"{F.TEXT_BATTERY['critical']}\", " \
           "then RETURN_TO_LAUNCH)" in msg
    assert "swap the battery, then run `gcs fly DIR URL --resume`" in msg
    recs = read_log(d / "flight_log.jsonl")
    _named_in_time(recs, "battery_critical", F.TEXT_BATTERY["critical"])
    # PX4's order, HOLD for COM_FAIL_ACT_T then the return; MAVSDK reports the mode with the
    # next 1 Hz heartbeat, so at ×20 the 5 s hold may pass unseen: the return is named last
    modes = [r["mode"] for r in recs if r["kind"] == "failsafe"
             and r["cause"] == "battery_critical"]
    assert modes[-1] == "RETURN_TO_LAUNCH"
    low = [r for r in recs if r["kind"] == "failsafe" and r["cause"] == "battery_low"]
    assert all(r["mode"] == "MISSION" for r in low)          # a warning: the mission went on
    end = next(r for r in recs if r["kind"] == "sortie_end")
    assert end["cause"] == "battery_critical" and end["captures_confirmed"] == _photos_logged(recs)


def test_someone_elses_mode_change_is_named_and_not_fought(tmp_path):
    d = write_plan_dir(tmp_path / "plan", make_plan(n_views=4))
    with Simulator(tmp_path, "--mode-change-after", "1", "--mode-change-to", "HOLD",
                   plan_dir=d, speed_factor=SPEED) as sim:
        err = _fly_interrupted(d, sim, stop_wait_s=1.0)
    msg = str(err)
    assert "the vehicle is in HOLD (the GCS stopped following it)" in msg
    assert "flight mode changed by someone else (RC or another GCS) (PX4: \"switched to " \
           "HOLD, no failsafe reported\", then HOLD)" in msg
    recs = read_log(d / "flight_log.jsonl")
    said = [r for r in recs if r["kind"] == "failsafe"]
    assert [r["cause"] for r in said] == ["mode_taken"]
    mode_t = next(r["t"] for r in recs if r["kind"] == "telemetry" and r["mode"] == "HOLD")
    assert said[0]["t"] - mode_t <= SAY_WITHIN_S
    assert not [r for r in recs if r["kind"] == "action" and r["name"] == "rtl"]
    end = next(r for r in recs if r["kind"] == "sortie_end")
    assert end["cause"] == "mode_taken" and end["interrupted"]
