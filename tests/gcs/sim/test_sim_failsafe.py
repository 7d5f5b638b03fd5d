"""The simulated vehicle's failsafes as PX4 has them (gcs.sim.flight, no MAVLink): GPS lost in
the air → PX4's "switching to Descend" (no valid global position) and LAND where it is;
battery → a warning at the low level, HOLD for COM_FAIL_ACT_T then RTL at the critical one,
LAND at the emergency one; each said once, in PX4's words that the GCS's diagnosis
(gcs.failsafe.classify) names."""

import asyncio
from dataclasses import replace

import pytest

from gcs.failsafe import classify
from gcs.sim import flight as F
from gcs.sim import vehicle as V
from gcs.sim.config import SimConfig
from gcs.sim.state import VehicleState


class Voice:
    """The flight's Autopilot, recording what it says."""

    def __init__(self):
        self.texts: list[tuple[str, str]] = []
        self.modes: list[str] = []

    async def status(self, text, severity="INFO"):
        self.texts.append((text, severity))

    async def announce_mode(self, name):
        self.modes.append(name)

    async def announce_disarmed(self):
        self.modes.append("DISARMED")

    async def report(self, current, reached):
        pass


def _hovering(tmp_path, **cfg) -> tuple[F.Flight, Voice]:
    """Hovering 36 m from home at 10 m."""
    v = VehicleState(SimConfig(photo_dir=tmp_path, **cfg))
    voice = Voice()
    f = F.Flight(v, voice, None, None)
    v.armed, v.mode = True, "HOLD"
    v.s = V.State(x_m=30.0, y_m=20.0, z_m=10.0, in_air=True)
    v.hold_pos = v.s.pos
    return f, voice


def _run(f: F.Flight, sim_s: float) -> None:
    async def go():
        for _ in range(int(sim_s / V.DT_S)):
            await f.advance(V.DT_S)
    asyncio.run(go())


def test_gps_lost_in_the_air_is_a_blind_land_where_it_is(tmp_path):
    f, voice = _hovering(tmp_path)
    f.v.gps_ok = False
    _run(f, 30.0)
    assert voice.texts[0] == (F.TEXT_GPS_LOST, "CRITICAL")
    assert "No valid global position estimate" in F.TEXT_GPS_LOST
    assert voice.texts.count(voice.texts[0]) == 1
    assert voice.modes[:1] == ["LAND"] and voice.modes[-1] == "DISARMED"
    assert (f.v.s.x_m, f.v.s.y_m) == pytest.approx((30.0, 20.0), abs=0.5)   # not home
    assert classify(voice.texts[0][0]).name == "gps_lost"


# A battery found below a level says that level (a drop past two levels says the lower one).
@pytest.mark.parametrize("battery, texts, mode", [
    (F.BATTERY_LOW - 0.01, ["low"], None),                       # a warning: flies on
    (F.BATTERY_CRITICAL - 0.01, ["critical"], "HOLD"),           # RTL after the hold, below
    (F.BATTERY_EMERGENCY - 0.01, ["emergency"], "LAND"),
])
def test_battery_levels_as_px4s_com_low_bat_act_3(tmp_path, battery, texts, mode):
    f, voice = _hovering(tmp_path)
    f.v.s = replace(f.v.s, battery=battery)
    _run(f, 0.5)
    said = [t for t, _ in voice.texts]
    assert said == [F.TEXT_BATTERY[k] for k in texts]
    assert [classify(t).name for t in said] == [f"battery_{k}" for k in texts]
    assert voice.modes[:1] == ([mode] if mode else [])


def test_battery_critical_holds_for_px4s_com_fail_act_t_then_returns(tmp_path):
    f, voice = _hovering(tmp_path)
    f.v.mode = "MISSION"
    f.v.s = replace(f.v.s, battery=F.BATTERY_CRITICAL - 0.01)
    _run(f, F.FAIL_ACT_T_S - 0.5)
    assert voice.modes == ["HOLD"]
    _run(f, 1.0)
    assert voice.modes == ["HOLD", "RTL"]
    assert [t for t, _ in voice.texts] == [F.TEXT_BATTERY["critical"], F.TEXT_BATTERY_RTL]


def test_battery_drains_no_lower_than_its_minimum(tmp_path):
    f, voice = _hovering(tmp_path, battery_min=0.06)     # PX4 SITL: SIM_BAT_MIN_PCT 6
    f.v.lim = replace(f.v.lim, battery_endurance_s=5.0)
    _run(f, 10.0)
    assert f.v.s.battery == pytest.approx(0.06) or not f.v.armed
    assert [t for t, _ in voice.texts][:2] == [F.TEXT_BATTERY["low"], F.TEXT_BATTERY["critical"]]
    assert F.TEXT_BATTERY["emergency"] not in [t for t, _ in voice.texts]
