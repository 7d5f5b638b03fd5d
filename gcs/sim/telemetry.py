"""The simulated vehicle's telemetry, published on the MAVSDK TelemetryServer and as raw MAVLink.

At ``telemetry_hz`` (wall clock): position, velocity, heading and SYSTEM_TIME (the simulated
clock). Twice a second: home, GPS (no fix while the GPS fault is on), battery, SYS_STATUS
(pre-arm check healthy, or GPS and pre-arm failed without a fix) and the landed state. Read from the :class:`~.state.VehicleState` the flight writes.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time

from .. import mavlink_ids as mav
from .state import VehicleState

# The sensors a multicopter reports in SYS_STATUS, all present, enabled and healthy, with the
# pre-arm check passed.
SENSORS = (mav.SENSOR_3D_GYRO | mav.SENSOR_3D_ACCEL | mav.SENSOR_3D_MAG
           | mav.SENSOR_ABSOLUTE_PRESSURE | mav.SENSOR_GPS | mav.SYS_STATUS_PREARM_CHECK)


class Telemetry:
    """The publishers, over the server components ``tel`` (TelemetryServer) and ``direct``
    (MavlinkDirectServer)."""

    def __init__(self, tel, direct, v: VehicleState):
        self.tel = tel
        self.direct = direct
        self.v = v

    async def fast(self) -> None:
        from mavsdk.asyncio.plugins.telemetry_server import Heading, Position, VelocityNed
        period = 1.0 / self.v.cfg.telemetry_hz
        while True:
            t0 = time.monotonic()
            s = self.v.s
            lat, lon, alt = self.v.geodetic()
            with contextlib.suppress(Exception):
                await self.tel.publish_position(Position(lat, lon, alt, s.z_m),
                                                VelocityNed(s.vy_m_s, s.vx_m_s, -s.vz_m_s),
                                                Heading(s.yaw_deg))
                await self._system_time()
            await asyncio.sleep(max(0.0, period - (time.monotonic() - t0)))

    async def slow(self) -> None:
        from mavsdk.asyncio.plugins.telemetry_server import (Battery, FixType, GpsInfo,
                                                             LandedState, Position, RawGps,
                                                             VtolState)
        lat0, lon0, alt0 = self.v.cfg.home
        while True:
            s = self.v.s
            lat, lon, alt = self.v.geodetic()
            landed = (LandedState.IN_AIR if s.in_air else LandedState.ON_GROUND)
            if self.v.mode == "LAND" or self.v.rtl_phase == "land":
                landed = LandedState.LANDING if s.in_air else landed
            battery = Battery(voltage_v=13.0 + 3.8 * s.battery, remaining_percent=s.battery)
            with contextlib.suppress(Exception):
                await self.tel.publish_home(Position(lat0, lon0, alt0, 0.0))
                await self.tel.publish_raw_gps(
                    RawGps(timestamp_us=int(time.time() * 1e6), latitude_deg=lat,
                           longitude_deg=lon, absolute_altitude_m=alt, hdop=0.8, vdop=1.0,
                           velocity_m_s=s.ground_speed_m_s, cog_deg=s.yaw_deg,
                           altitude_ellipsoid_m=alt, horizontal_uncertainty_m=0.5,
                           vertical_uncertainty_m=0.8, velocity_uncertainty_m_s=0.2,
                           heading_uncertainty_deg=1.0, yaw_deg=s.yaw_deg),
                    GpsInfo(num_satellites=14, fix_type=FixType.FIX_3D) if self.v.gps_ok
                    else GpsInfo(num_satellites=0, fix_type=FixType.NO_FIX))
                await self.tel.publish_battery(battery)
                await self._sys_status(s.battery, self.v.gps_ok)
                await self.tel.publish_extended_sys_state(VtolState.UNDEFINED, landed)
            await asyncio.sleep(0.5)

    async def _system_time(self) -> None:
        """SYSTEM_TIME with the simulated clock as time since boot, as PX4 SITL (lockstep)
        sends its simulated time: a GCS measures flight time on the vehicle's clock."""
        from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkMessage
        await self.direct.send_message(MavlinkMessage(
            message_name="SYSTEM_TIME", system_id=1, component_id=1, target_system_id=0,
            target_component_id=0, fields_json=json.dumps({
                "time_unix_usec": int(time.time() * 1e6),
                "time_boot_ms": int(self.v.sim_time_s * 1000)})))

    async def _sys_status(self, battery: float, gps_ok: bool = True) -> None:
        """SYS_STATUS with every sensor and the pre-arm check healthy (MAVSDK's ``is_armable``
        reads the MAV_SYS_STATUS_PREARM_CHECK bit; TelemetryServer.publish_sys_status leaves it
        out); without GPS, the GPS unhealthy and the pre-arm check failed, as PX4 reports it."""
        from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkMessage
        sensors = SENSORS
        health = sensors if gps_ok else sensors & ~(mav.SENSOR_GPS | mav.SYS_STATUS_PREARM_CHECK)
        fields = {"onboard_control_sensors_present": sensors,
                  "onboard_control_sensors_enabled": sensors,
                  "onboard_control_sensors_health": health, "load": 200,
                  "voltage_battery": int((13.0 + 3.8 * battery) * 1000), "current_battery": -1,
                  "battery_remaining": int(round(battery * 100)), "drop_rate_comm": 0,
                  "errors_comm": 0, "errors_count1": 0, "errors_count2": 0, "errors_count3": 0,
                  "errors_count4": 0}
        await self.direct.send_message(MavlinkMessage(
            message_name="SYS_STATUS", system_id=1, component_id=1, target_system_id=0,
            target_component_id=0, fields_json=json.dumps(fields)))
