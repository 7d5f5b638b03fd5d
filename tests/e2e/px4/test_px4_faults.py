"""PX4's failsafes on the real autopilot (issue 25): PX4 SITL (SIH quad) ×10 flies a short orbit;
right after its first photo a fault is injected through PX4's own simulation parameters
(``SIM_GPS_USED``, ``SIM_BAT_DRAIN`` / ``SIM_BAT_MIN_PCT``: the kit's SIH build does not
acknowledge MAV_CMD_INJECT_FAILURE), or someone else switches the flight mode. Checked: what
`gcs fly` says (PX4's cause in its own words, within 2 s of PX4 reporting it), that it ends
without a hang and without overruling PX4, what the flight log holds, and what `--resume` does
afterwards. One PX4 per test: a fault leaves the vehicle where PX4's failsafe put it."""

import asyncio
import dataclasses
import time

import pytest

from gcs import mission_items as M
from gcs.errors import LinkError
from gcs.flightlog import read_log
from gcs.link import open_link
from gcs.failsafe import classify
from gcs.session import FlyOptions, SortieInterrupted, fly
from link_fixtures import make_plan, run, skip_without_px4, start_px4, write_plan_dir

pytestmark = [pytest.mark.px4, skip_without_px4()]

SPEED = 10.0
SAY_WITHIN_S = 2.0          # PX4's report → the GCS's line naming it (the issue's bound)
OPTS = FlyOptions(speed_factor=SPEED, discover_timeout_s=60, ready_timeout_s=60)


@pytest.fixture
def px4(tmp_path):
    sitl = start_px4(make_plan(), tmp_path, speed=SPEED, payload=True)
    try:
        yield sitl
    finally:
        sitl.stop()


async def _after_first_photo(log_path, task) -> None:
    async with asyncio.timeout(120):
        while not (log_path.exists() and '"kind":"capture"' in log_path.read_text()):
            assert not task.done(), task.result()
            await asyncio.sleep(0.05)


async def _interrupted(link, d, inject, opts=OPTS) -> tuple[SortieInterrupted, float]:
    """Fly the plan on ``link``; after the first photo ``await inject(link)``; the flight's
    SortieInterrupted and when the fault was injected."""
    task = asyncio.ensure_future(fly(d, link.url, opts, link=link))
    await _after_first_photo(d / "flight_log.jsonl", task)
    t_fault = time.time()
    await inject(link)
    with pytest.raises(SortieInterrupted) as e:
        await task
    return e.value, t_fault


async def _param(link, name: str, value) -> None:
    """Set a PX4 parameter, tried again on a time-out (a loaded machine delays PX4's answer)."""
    from mavsdk.asyncio.plugins.param import ParamError
    setter = link.param.set_param_int if isinstance(value, int) else link.param.set_param_float
    for attempt in range(3):
        try:
            return await setter(name, value)
        except ParamError:
            if attempt == 2:
                raise
            await asyncio.sleep(0.5)


def _named(recs, cause: str, t_fault: float) -> dict:
    """The first failsafe record of ``cause``, said within SAY_WITHIN_S of PX4's report (its
    status text or event, where one came, else its telemetry), after the fault."""
    said = next(r for r in recs if r["kind"] == "failsafe" and r["cause"] == cause)
    assert said["heard_t"] >= t_fault - 0.05
    assert 0.0 <= said["said_after_s"] <= SAY_WITHIN_S
    assert said["t"] - said["heard_t"] == pytest.approx(said["said_after_s"], abs=0.01)
    texts = [r for r in recs if r["kind"] in ("status_text", "event") and r["t"] <= said["t"]
             and (c := classify(r["text"])) is not None and c.name == cause]
    if texts:
        assert said["t"] - texts[0]["t"] <= SAY_WITHIN_S
    return said


def test_gps_lost_blind_land_named_logged_and_resume_refused_until_ready(px4, tmp_path):
    d = write_plan_dir(tmp_path / "plan", make_plan(n_views=4))

    async def go():
        async with open_link(px4.url, discover_timeout_s=60) as link:
            err, t_fault = await _interrupted(
                link, d, lambda link: _param(link, "SIM_GPS_USED", 0))
            outcomes = []
            for sats in (0, 10):    # still no GPS; then the GPS back (PX4's default: 10)
                await _param(link, "SIM_GPS_USED", sats)
                try:
                    await fly(d, link.url, dataclasses.replace(
                        OPTS, resume=True, ready_timeout_s=3 if sats == 0 else 60), link=link)
                    outcomes.append("flown")
                except LinkError as exc:
                    outcomes.append(str(exc))
            return err, t_fault, outcomes

    err, t_fault, (no_gps, gps_back) = run(go())
    msg = str(err)
    assert "GPS lost (PX4: \"" in msg and "restore the GPS fix" in msg
    assert "swap the battery" not in msg and "Geofence" not in msg.split("; ")[0]
    recs = read_log(d / "flight_log.jsonl")
    said = _named(recs, "gps_lost", t_fault)
    # PX4 1.16 over MAVLink: an event "Failsafe activated: Autopilot disengaged, switching to
    # Descend" listing "Navigation error: No valid global position estimate" (its console
    # says "Failsafe: blind land"); then, landed, "Preflight: GPS fix too low" and "Geofence:
    # approaching or outside geofence", the texts the issue's GCS took for the cause
    assert said["mode"] == "LAND"
    # in PX4's words when its event arrived; MAVSDK can lose events on a loaded machine
    # ("Events got lost"), and then GPS_RAW_INT's lost fix named it
    assert ("no valid global position estimate" in said["said"].lower()
            or said["said"].startswith("GPS: NO_GPS, 0 satellites")), said
    assert not [r for r in recs if r["kind"] == "action" and r["name"] == "rtl"]
    end = next(r for r in recs if r["kind"] == "sortie_end")
    photos = len([r for r in recs if r["kind"] == "capture"])
    assert end["interrupted"] and end["cause"] == "gps_lost" and photos >= 1
    assert end["captures_confirmed"] == photos
    nxt = end["resume_item"][1]
    assert msg.endswith(f"--resume` to continue at item {nxt}")
    assert no_gps.startswith(f"cannot resume at sortie 1, item {nxt}: ")
    assert "gate 'gps' never passed" in no_gps and "SIM_GPS_USED 10" in no_gps
    # PX4 landed where it lost the GPS, beside the first viewpoint, not at home: a take-off
    # there would make that spot PX4's home, its RTL target
    assert "from the plan's take-off spot" in gps_back and "carry it back" in gps_back


def test_battery_critical_return_named_then_resume_flies_the_rest(px4, tmp_path):
    plan = make_plan(n_views=4)
    d = write_plan_dir(tmp_path / "plan", plan)

    async def drain(link):          # to 6 %: below BAT_CRIT_THR (7 %), above the emergency 5 %
        await _param(link, "SIM_BAT_MIN_PCT", 6.0)

    async def go():
        async with open_link(px4.url, discover_timeout_s=60) as link:
            err, t_fault = await _interrupted(link, d, drain)
            # the battery swap: PX4 SITL's battery is full again once disarmed; its floor back
            # at the kit's 50 % so the rest of the sortie does not drain it again
            await _param(link, "SIM_BAT_MIN_PCT", 50.0)
            summary = await fly(d, link.url, dataclasses.replace(OPTS, resume=True), link=link)
            return err, t_fault, summary

    err, t_fault, summary = run(go())
    msg = str(err)
    assert "the vehicle landed at item" in msg and "battery at its critical level (PX4: " in msg
    assert "then RETURN_TO_LAUNCH)" in msg and "swap the battery, then run" in msg
    recs = read_log(d / "flight_log.jsonl")
    _named(recs, "battery_critical", t_fault)
    crit = [r["mode"] for r in recs if r["kind"] == "failsafe" and r["cause"] ==
            "battery_critical"]
    assert crit[-1] == "RETURN_TO_LAUNCH"       # PX4: HOLD for COM_FAIL_ACT_T, then RTL
    low = [r for r in recs if r["kind"] == "failsafe" and r["cause"] == "battery_low"]
    assert all(r["mode"] == "MISSION" for r in low)
    assert not [r for r in recs if r["kind"] == "action" and r["name"] == "rtl"]
    end = next(r for r in recs if r["kind"] == "sortie_end")
    assert end["cause"] == "battery_critical" and end["interrupted"]
    # resumed from the item after the last one reached: every photo of the plan, once
    assert summary["complete"]
    seqs = [r["seq"] for r in recs if r["kind"] == "capture"]
    assert sorted(seqs) == M.capture_seqs(M.build_items(plan)) and len(set(seqs)) == len(seqs)


def test_someone_elses_hold_is_named_and_not_fought(px4, tmp_path):
    """Another GCS (here a HOLD sent on the same MAVLink connection, past the session) stops
    the mission: named within the wait, followed for stop_wait_s, no RTL sent over it."""
    d = write_plan_dir(tmp_path / "plan", make_plan(n_views=4))

    async def go():
        async with open_link(px4.url, discover_timeout_s=60) as link:
            err, t_fault = await _interrupted(link, d, lambda link: link.action.hold(),
                                              dataclasses.replace(OPTS, stop_wait_s=1.0))
            mode = (await link.telemetry.flight_mode()).name
            await link.action.return_to_launch()        # the other GCS brings it home
            return err, t_fault, mode

    err, t_fault, mode = run(go())
    assert mode == "HOLD"
    msg = str(err)
    assert "the vehicle is in HOLD (the GCS stopped following it)" in msg
    assert "flight mode changed by someone else (RC or another GCS)" in msg
    recs = read_log(d / "flight_log.jsonl")
    said = [r for r in recs if r["kind"] == "failsafe"]
    assert [r["cause"] for r in said] == ["mode_taken"]
    assert said[0]["t"] - t_fault <= 1.0 + SAY_WITHIN_S     # PX4's mode report: ≤ 1 s (1 Hz)
    assert not [r for r in recs if r["kind"] == "action" and r["name"] == "rtl"]
