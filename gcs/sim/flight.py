"""The simulated vehicle's flight: what it does each physics step in each flight mode (take-off,
hold, mission, RTL, land), with PX4's battery failsafe, over its :class:`.state.VehicleState`.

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
from .mission import MissionRunner
from .state import Autopilot, VehicleState

log = logging.getLogger(__name__)

BATTERY_LOW = 0.20
BATTERY_CRITICAL = 0.05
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
        # Battery failsafe as PX4's COM_LOW_BAT_ACT "return at low, land at critical".
        if v.s.in_air and v.s.battery <= BATTERY_CRITICAL and mode != "LAND":
            await self.ap.status("Battery critical: landing", "CRITICAL")
            await self.set_mode("LAND")
        elif v.s.in_air and v.s.battery <= BATTERY_LOW and mode not in ("RTL", "LAND") and not (
                mode == "MISSION" and v.index < len(v.mission)
                and v.mission[v.index].command == M.NAV_RETURN_TO_LAUNCH):
            await self.ap.status(f"Battery low ({v.s.battery:.0%}): returning", "WARNING")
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
