"""The simulated vehicle's flight: what it does each physics step in each flight mode (take-off,
hold, mission, RTL, land), with PX4's failsafes, over its :class:`.state.VehicleState`.

Failsafes as PX4 1.16 has them by default, in the words it sends over MAVLink (PX4 SITL,
observed): GPS lost in the air → "Failsafe activated: Autopilot disengaged, switching to
Descend" with its reasons ("Navigation error: No valid global position estimate") and LAND
where it is (it has no position to return with; its console says "Failsafe: blind land");
battery (COM_LOW_BAT_ACT 3) → a warning at the low level, at the critical level HOLD for
COM_FAIL_ACT_T (5 s) then RTL, LAND at the emergency level.

:meth:`Flight.run` steps it in simulated time (``speed_factor`` × wall time) over the kinematics
of :mod:`.vehicle`; the mission items are flown by :mod:`.mission`. What the flight has to tell
the GCS (status text, mode changes, mission progress) goes through an :class:`.state.Autopilot`, which
the MAVSDK side (:mod:`.server`) implements.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from dataclasses import replace

from .. import mission_items as M
from . import vehicle as V
from .config import SimConfig
from .mission import MissionRunner
from .state import Autopilot, VehicleState

log = logging.getLogger(__name__)

# The levels of PX4's BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR (0.15, 0.07, 0.05 by
# default), but the return at 20 %: PX4 also returns when its remaining flight time is just
# enough to get home (COM_FLTT_LOW_ACT, "Remaining flight time low"), which this linear
# battery has no estimate of.
BATTERY_LOW, BATTERY_CRITICAL, BATTERY_EMERGENCY = SimConfig.battery_levels
TEXT_GPS_LOST = ("Failsafe activated: Autopilot disengaged, switching to Descend\n"
                 "- Navigation error: No valid position estimate\n"
                 "- Navigation error: No valid global position estimate\n")
TEXT_BATTERY = {"low": "Low battery level, return advised",
                "critical": "Critical battery level: switching to RTL in 5 seconds",
                "emergency": "Emergency battery level: switching to Land"}
TEXT_BATTERY_RTL = "Critical battery level: switching to RTL"
FAIL_ACT_T_S = 5.0            # PX4 COM_FAIL_ACT_T: HOLD this long before the failsafe's action
TICK_S = 0.05                 # wall seconds between physics ticks


class Flight:
    """The flight modes over :class:`VehicleState`; ``await flight.run()`` is the physics task."""

    def __init__(self, v: VehicleState, ap: Autopilot, scene, camera):
        self.v = v
        self.ap = ap
        self.mission = MissionRunner(self, scene, camera)

    async def run(self) -> None:
        while True:
            t0 = time.monotonic()
            sim_dt = TICK_S * self.v.cfg.speed_factor
            n = max(1, math.ceil(sim_dt / V.DT_S))
            for _ in range(n):
                await self.advance(sim_dt / n)
            await asyncio.sleep(max(0.0, TICK_S - (time.monotonic() - t0)))

    async def advance(self, dt: float) -> None:
        v = self.v
        if self.mission.photo_pending:
            return      # the simulated clock waits for the renderer (a camera takes ~0 s)
        v.sim_time_s += dt
        if not v.armed:
            return
        mode = v.mode
        if mode == "MISSION":
            await self.mission.step(dt)
        elif mode == "HOLD":
            v.s = V.step(v.s, v.hold_pos, v.lim, dt)
        elif mode == "TAKEOFF":
            target = (v.s.x_m, v.s.y_m, v.takeoff_alt_m)
            v.s = V.step(v.s, target, v.lim, dt)
            if abs(v.s.z_m - target[2]) < 0.1:
                await self.set_mode("HOLD")
        elif mode == "RTL":
            if self.rtl_step(dt):
                await self.disarm()
        elif mode == "LAND":
            if self.land_step(dt, (v.s.x_m, v.s.y_m)):
                await self.disarm()
        if not v.s.in_air:
            return
        if v.s.battery < v.cfg.battery_min:
            v.s = replace(v.s, battery=v.cfg.battery_min)
        if not v.gps_ok:
            if mode != "LAND":
                await self.ap.status(TEXT_GPS_LOST, "CRITICAL")
                await self.set_mode("LAND")
            return
        # Battery failsafe as PX4's COM_LOW_BAT_ACT 3: warn at low, return at critical, land at
        # emergency; each level said once per flight.
        low, crit, emerg = v.cfg.battery_levels
        level = ("emergency" if v.s.battery <= emerg else "critical"
                 if v.s.battery <= crit else "low" if v.s.battery <= low else "")
        if level and level not in v.battery_said:
            v.battery_said.add(level)
            await self.ap.status(TEXT_BATTERY[level], "WARNING" if level == "low" else
                                 "CRITICAL")
        finishing = (mode == "MISSION" and v.index < len(v.mission)
                     and v.mission[v.index].command == M.NAV_RETURN_TO_LAUNCH)
        if level == "emergency" and mode != "LAND":
            v.failsafe_action_at = None
            await self.set_mode("LAND")
        elif level == "critical" and mode not in ("RTL", "LAND") and not finishing:
            if v.failsafe_action_at is None:
                v.failsafe_action_at = v.sim_time_s + FAIL_ACT_T_S
                await self.set_mode("HOLD")
            elif v.sim_time_s >= v.failsafe_action_at:
                v.failsafe_action_at = None
                await self.ap.status(TEXT_BATTERY_RTL, "CRITICAL")
                await self.set_mode("RTL")

    async def set_mode(self, name: str) -> None:
        v = self.v
        if name == "HOLD":
            # PX4 brakes and holds where it comes to rest (not where the switch happened,
            # which would mean overshooting and flying back)
            st, a = v.s, v.lim.accel_m_s2
            k = st.ground_speed_m_s / (2 * a)       # braking along the horizontal velocity
            v.hold_pos = (st.x_m + st.vx_m_s * k, st.y_m + st.vy_m_s * k,
                          st.z_m + st.vz_m_s * abs(st.vz_m_s) / (2 * a))
        if name == "RTL":
            v.rtl_phase = ""
        v.mode = name
        v.item_started = False if name == "MISSION" else v.item_started
        await self.ap.announce_mode(name)
        log.info("mode %s", name)

    async def disarm(self) -> None:
        v = self.v
        v.armed = False
        v.mode = "READY"
        v.s = replace(V.landed(v.s), battery=1.0)      # battery swap on the ground
        v.battery_said = set()
        v.failsafe_action_at = None
        await self.ap.announce_disarmed()

    def land_step(self, dt: float, xy) -> bool:
        """Descend at the landing speed over ``xy`` (ENU m). True when landed."""
        v = self.v
        v.s = V.step(v.s, (xy[0], xy[1], -1.0), v.lim, dt, vz_max_m_s=v.lim.land_m_s)
        if v.s.z_m <= 0.0:
            v.s = V.landed(v.s)
            return True
        return False

    def rtl_step(self, dt: float) -> bool:
        """Climb to the RTL altitude, fly home, land. True when landed."""
        v = self.v
        alt = max(v.cfg.rtl_return_alt_m, v.s.z_m) if v.rtl_phase == "" else v.rtl_alt
        if v.rtl_phase == "":
            v.rtl_alt = alt
            v.rtl_phase = "climb"
            if math.hypot(v.s.x_m, v.s.y_m) < 5.0:       # near home: land straight away
                v.rtl_phase = "land"
        if v.rtl_phase == "climb":
            v.s = V.step(v.s, (v.s.x_m, v.s.y_m, alt), v.lim, dt)
            if abs(v.s.z_m - alt) < 0.3:
                v.rtl_phase = "return"
        elif v.rtl_phase == "return":
            v.s = V.step(v.s, (0.0, 0.0, alt), v.lim, dt)
            if math.hypot(v.s.x_m, v.s.y_m) < 0.5:
                v.rtl_phase = "land"
        elif v.rtl_phase == "land":
            if self.land_step(dt, (0.0, 0.0)):
                v.rtl_phase = ""
                return True
        return False
