"""The simulated vehicle: MAVSDK server components around the kinematics of :mod:`.vehicle`.

An autopilot component (TelemetryServer, ActionServer, ParamServer, FtpServer,
MavlinkDirectServer, which also carries the mission protocol of :mod:`.mission_protocol` in
place of MissionRawServer, see there why) and a camera component (CameraServer), on one MAVLink
connection. By default it sends to 127.0.0.1:14540, where PX4 SITL sends its API link, so
``gcs fly DIR udpin://0.0.0.0:14540`` flies either.

What it does, in simulated time (``speed_factor`` × wall time):
- executes the uploaded mission item by item (take-off, waypoints with yaw, hold and acceptance
  radius, speed changes, gimbal pitch/yaw, single-shot captures, RTL, land) and reports each
  completed item (MISSION_ITEM_REACHED, MISSION_CURRENT: the GCS's mission progress);
- takes a photo at each capture item by rendering the scene from its pose (:mod:`.camera`) and
  serves the photo folder over MAVLink FTP;
- HOLD, RTL and LAND on request; arm/disarm; the battery drains in the air and is swapped
  (full again) when it is disarmed on the ground;
- refuses a mission that leaves the uploaded inclusion fence or enters an exclusion (status
  text naming the item, mission mode denied), and a mission longer than ``max_mission_items``
  (MISSION_ACK NO_SPACE, as a flight controller with no room does);
- faults for tests: ``silent_after_s``/``silent_for_s`` drop the link for a while mid-mission
  (the vehicle flies on); ``reject_uploads`` answers every upload with MISSION_ACK DENIED.

Telemetry is published at ``telemetry_hz`` (wall clock): position, velocity, heading, home,
GPS, battery, landed state.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import re
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from planning.camera import CameraIntrinsics
from planning.geodesy import LocalFrame

from .. import mission_items as M
from ..geofence import Fence
from . import camera as cam
from . import vehicle as V
from .mission_protocol import MissionProtocol

log = logging.getLogger(__name__)

PX4_DEFAULT_HOME = (47.397742, 8.545594, 488.0)
DEFAULT_CAMERA = CameraIntrinsics(22.2, 14.8, 20.0, 750, 500)
# MAVLink enums: pymavlink's common.xml.
MAV_MISSION_NO_SPACE = mavlink.MAV_MISSION_NO_SPACE
MAV_MISSION_DENIED = mavlink.MAV_MISSION_DENIED
GIMBAL_MANAGER_FLAGS_YAW_LOCK = mavlink.GIMBAL_MANAGER_FLAGS_YAW_LOCK
TAKEOFF_DEFAULT_M = 2.5
SYS_STATUS_PREARM_CHECK = mavlink.MAV_SYS_STATUS_PREARM_CHECK
MAV_CMD_NAV_LAND = mavlink.MAV_CMD_NAV_LAND
MAV_CMD_DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
MAV_RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
MAV_RESULT_DENIED = mavlink.MAV_RESULT_DENIED
# PX4 custom (main, sub) modes as MAVSDK sends them in DO_SET_MODE param2/param3.
PX4_MODES = {(4, 2): "TAKEOFF", (4, 3): "HOLD", (4, 4): "MISSION", (4, 5): "RTL", (4, 6): "LAND"}
BATTERY_LOW = 0.20
YAW_ACCEPT_DEG = 12.0         # PX4 MIS_YAW_ERR
ALT_ACCEPT_M = 0.8            # PX4 NAV_MC_ALT_RAD
SETTLED_M_S = 0.3             # at rest, for waypoints with a hold
BATTERY_CRITICAL = 0.05


@dataclass(frozen=True)
class SimConfig:
    connect_url: str = "udpout://127.0.0.1:14540"
    home: tuple[float, float, float] = PX4_DEFAULT_HOME     # lat, lon, alt AMSL (ground)
    speed_factor: float = 1.0
    max_mission_items: int = 500
    photo_dir: Path = Path("sim_photos")
    scene: str | None = None              # "house", "lshape" or a ground-truth PLY
    scene_origin: tuple[float, float, float] | None = None   # scene ENU origin; default home
    camera: CameraIntrinsics = DEFAULT_CAMERA
    photo_scale: float = 1.0
    limits: V.Limits = field(default_factory=V.Limits)
    telemetry_hz: float = 20.0
    # PX4's parameters, served under PX4's names with PX4's defaults (a GCS sets them).
    rtl_return_alt_m: float = 30.0        # RTL_RETURN_ALT
    ceiling_m: float = 0.0                # GF_MAX_VER_DIST above home, 0 = none
    takeoff_min_m: float = TAKEOFF_DEFAULT_M   # MIS_TAKEOFF_ALT
    gf_action: int = 2                    # GF_ACTION (served; breaches are refused pre-flight)
    silent_after_s: float | None = None   # wall s after mission start
    silent_for_s: float = 10.0
    reject_uploads: bool = False


class _Vehicle:
    """Mutable flight state owned by the simulator's event loop (one task writes it)."""

    def __init__(self, cfg: SimConfig):
        self.cfg = cfg
        self.home = LocalFrame.from_origin(*cfg.home)
        self.scene_frame = LocalFrame.from_origin(*(cfg.scene_origin or cfg.home))
        self.s = V.State()
        self.lim = cfg.limits
        self.armed = False
        self.mode = "READY"               # READY HOLD MISSION RTL LAND TAKEOFF
        self.mission: list[M.RawItem] = []
        self.fence = Fence((), ())
        self.fence_problems: list[str] = []
        self.index = 0
        self.item_started = False
        self.hold_until: float | None = None
        self.hold_pos = (0.0, 0.0, 0.0)
        self.gimbal_pitch_deg = 0.0
        self.gimbal_yaw_rel_deg = 0.0
        # Continue numbering after photos already on the "SD card" (an earlier sortie/run).
        self.photo_index = 1 + max((int(p.stem[4:]) for p in Path(cfg.photo_dir).glob(
            "IMG_*.jpg") if p.stem[4:].isdigit()), default=-1)
        self.sim_time_s = 0.0
        self.rtl_phase = ""
        self.takeoff_alt_m = TAKEOFF_DEFAULT_M

    def enu_of(self, it: M.RawItem) -> tuple[float, float, float]:
        alt = it.z + self.cfg.home[2] if it.frame in (3, 6, 10) else it.z
        e = self.home.to_enu(it.x / 1e7, it.y / 1e7, alt)[0]
        return float(e[0]), float(e[1]), float(e[2])

    def geodetic(self) -> tuple[float, float, float]:
        lat, lon, alt = self.home.to_geodetic((self.s.x_m, self.s.y_m, self.s.z_m))
        return float(lat[0]), float(lon[0]), float(alt[0])


class Simulator:
    """Wires :class:`_Vehicle` to MAVSDK server plugins; ``await Simulator(cfg).run()``."""

    def __init__(self, cfg: SimConfig):
        self.cfg = cfg
        self.v = _Vehicle(cfg)
        self.scene = cam.load_scene(cfg.scene)
        self.camera = cam.scaled(cfg.camera, cfg.photo_scale)
        self.mission_started_wall: float | None = None
        self._photo_task: asyncio.Task | None = None
        Path(cfg.photo_dir).mkdir(parents=True, exist_ok=True)

    # ------------------------------------------------------------------ set-up
    async def run(self) -> None:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action_server import ActionServerAsync, AllowableFlightModes
        from mavsdk.asyncio.plugins.camera_server import CameraServerAsync
        from mavsdk.asyncio.plugins.ftp_server import FtpServerAsync
        from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkDirectServerAsync
        from mavsdk.asyncio.plugins.mission_raw_server import MissionRawServerAsync
        from mavsdk.asyncio.plugins.param_server import ParamServerAsync
        from mavsdk.asyncio.plugins.telemetry_server import TelemetryServerAsync

        from ..link import route_mavsdk_logs
        route_mavsdk_logs()
        self._AllowableFlightModes = AllowableFlightModes
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT)) as m:
            self.mavsdk = m
            self.conn = await m.add_any_connection(self.cfg.connect_url)
            sc = await m.server_component()
            self.tel = TelemetryServerAsync(sc)
            self.act = ActionServerAsync(sc)
            # Created and destroyed once: it makes the vehicle announce MISSION_INT support;
            # the mission protocol itself is ours (mission_protocol.py, why there).
            MissionRawServerAsync(sc).destroy()
            self.par = ParamServerAsync(sc)
            self.ftp = FtpServerAsync(sc)
            self.direct = MavlinkDirectServerAsync(sc)
            from mavsdk.plugins.mavlink_direct_server import MavlinkDirectServer
            self.proto = MissionProtocol(self.direct, MavlinkDirectServer(sc), self._accept,
                                         self._on_upload, self._on_set_current)
            cam_sc = await m.server_component_by_type(ComponentType.CAMERA)
            self.cam = CameraServerAsync(cam_sc) if cam_sc is not None else None
            await self.ftp.set_root_dir(str(Path(self.cfg.photo_dir).resolve()))
            await self.act.set_allow_takeoff(True)
            await self.act.set_armable(True, True)
            await self.act.set_disarmable(True, True)
            await self._allow_modes(True)
            await self.par.provide_param_float("RTL_RETURN_ALT", self.cfg.rtl_return_alt_m)
            await self.par.provide_param_float("GF_MAX_VER_DIST", self.cfg.ceiling_m)
            await self.par.provide_param_float("MIS_TAKEOFF_ALT", self.cfg.takeoff_min_m)
            await self.par.provide_param_int("GF_ACTION", self.cfg.gf_action)
            await self.par.provide_param_int("SIM_MAX_ITEMS", self.cfg.max_mission_items)
            if self.cam is not None:
                await self._camera_info()
            log.info("simulator on %s, home %s, speed ×%g", self.cfg.connect_url,
                     self.cfg.home, self.cfg.speed_factor)
            try:
                async with asyncio.TaskGroup() as tg:
                    tg.create_task(self._physics())
                    tg.create_task(self._telemetry())
                    tg.create_task(self._slow_telemetry())
                    tg.create_task(self._mission_current())
                    tg.create_task(self.proto.run())
                    tg.create_task(self._arm())
                    tg.create_task(self._commands(MAV_CMD_DO_SET_MODE))
                    tg.create_task(self._commands(MAV_CMD_NAV_LAND))
                    tg.create_task(self._takeoff())
                    tg.create_task(self._param_changes())
                    tg.create_task(self._param_changes_int())
                    if self.cam is not None:
                        tg.create_task(self._take_photo_requests())
                    if self.cfg.silent_after_s is not None:
                        tg.create_task(self._silence())
            finally:
                log.info("simulator stopped")

    async def _allow_modes(self, auto: bool) -> None:
        await self.act.set_allowable_flight_modes(self._AllowableFlightModes(
            can_auto_mode=auto, can_guided_mode=True, can_stabilize_mode=True,
            can_auto_rtl_mode=True, can_auto_takeoff_mode=True, can_auto_land_mode=True,
            can_auto_loiter_mode=True))

    async def _camera_info(self) -> None:
        from mavsdk.asyncio.plugins.camera_server import Information
        c = self.camera
        await self.cam.set_information(Information(
            vendor_name="gcs-sim", model_name="simulated camera", firmware_version="1.0",
            focal_length_mm=c.focal_length_mm, horizontal_sensor_size_mm=c.sensor_width_mm,
            vertical_sensor_size_mm=c.sensor_height_mm, horizontal_resolution_px=c.image_width_px,
            vertical_resolution_px=c.image_height_px, lens_id=0, definition_file_version=0,
            definition_file_uri=""))

    async def status(self, text: str, severity: str = "INFO") -> None:
        from mavsdk.asyncio.plugins.telemetry_server import StatusText, StatusTextType
        log.info("status: %s", text)
        with contextlib.suppress(Exception):
            await self.tel.publish_status_text(StatusText(StatusTextType[severity], text))

    # ------------------------------------------------------------------ requests
    async def _on_upload(self, items: list[M.RawItem], mission_type: int) -> None:
        if mission_type == M.MISSION_TYPE_FENCE:
            self.v.fence = Fence.from_items(items)
            log.info("fence: %d inclusion, %d exclusion polygon(s)",
                     len(self.v.fence.inclusions), len(self.v.fence.exclusions))
        elif mission_type == M.MISSION_TYPE_MISSION:
            self.v.mission = items
            self.v.index = 0
            self.v.item_started = False
            log.info("mission: %d items", len(items))
        else:
            return
        await self._check_fence()

    async def _check_fence(self) -> None:
        problems = self.v.fence.violations(self.v.mission) if self.v.mission else []
        if self.cfg.ceiling_m > 0:      # PX4 checks the items against GF_MAX_VER_DIST too
            problems += [f"item {it.seq} (command {it.command}) above the ceiling"
                         for it in self.v.mission if it.command in (M.NAV_WAYPOINT,
                                                                    M.NAV_TAKEOFF)
                         and self.v.enu_of(it)[2] > self.cfg.ceiling_m + 0.01]
        lat, lon, _ = self.cfg.home
        if self.v.mission and not self.v.fence.allows(lat, lon):
            problems.insert(0, "home is outside the geofence")
        # STATUSTEXT holds 50 characters: the short form goes to the GCS, the long one to the log.
        self.v.fence_problems = [_short_problem(p) for p in problems]
        if problems:
            log.warning("mission refused: %s", problems[0])
            # as PX4's navigator says it, at upload time
            await self.status(self.v.fence_problems[0], "CRITICAL")
            await self.status("mission check failed", "WARNING")
        await self._allow_modes(not problems)

    async def _accept(self, count: int, mission_type: int) -> int | None:
        """None accepts an upload; a MAV_MISSION_RESULT refuses it (in reply to the count)."""
        if self.cfg.reject_uploads:
            reason = MAV_MISSION_DENIED
        elif mission_type == M.MISSION_TYPE_MISSION and count > self.cfg.max_mission_items:
            reason = MAV_MISSION_NO_SPACE
        else:
            return None
        await self.status(f"Upload of {count} items refused (max {self.cfg.max_mission_items})",
                          "WARNING")
        return reason

    async def _send(self, name: str, to, fields: dict) -> None:
        from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkMessage
        await self.direct.send_message(MavlinkMessage(
            message_name=name, system_id=1, component_id=1, target_system_id=to.system_id,
            target_component_id=to.component_id, fields_json=json.dumps(fields)))

    async def _on_set_current(self, seq: int) -> None:
        log.info("current item set to %d by the GCS", seq)
        self.v.index = seq
        self.v.item_started = False
        self.v.hold_until = None
        await self.proto.report(seq, None, self.v.mode == "MISSION")

    async def _arm(self) -> None:
        async for _result, req in self.act.subscribe_arm_disarm():
            if req.arm and not self.v.armed:
                self.v.armed = True
                await self.act.set_armed_state(True)
                await self.status("Armed")
            elif not req.arm and self.v.armed and (not self.v.s.in_air or req.force):
                await self._disarm()

    async def _disarm(self) -> None:
        from mavsdk.asyncio.plugins.action_server import FlightMode
        self.v.armed = False
        self.v.mode = "READY"
        self.v.s = replace(V.landed(self.v.s), battery=1.0)      # battery swap on the ground
        await self.act.set_armed_state(False)
        await self.act.set_flight_mode_internal(FlightMode.READY)
        await self.status("Disarmed")

    async def _commands(self, command: int) -> None:
        """DO_SET_MODE and NAV_LAND answered here (MavlinkDirectServer): MAVSDK's ActionServer
        only accepts mission, manual, stabilized and offboard modes and never acks NAV_LAND."""
        async for msg in self.direct.subscribe_command(command):
            f = json.loads(msg.fields_json)
            if command == MAV_CMD_DO_SET_MODE:
                name = PX4_MODES.get((int(f.get("param2", 0)), int(f.get("param3", 0))))
                ok, why = await self._request_mode(name)
            else:
                ok, why = await self._request_mode("LAND")
            if not ok:
                await self.status(why, "CRITICAL")
            await self._send("COMMAND_ACK", msg, {
                "command": command, "result": MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED,
                "progress": 0, "result_param2": 0, "target_system": msg.system_id,
                "target_component": msg.component_id})

    async def _request_mode(self, name: str | None) -> tuple[bool, str]:
        if name is None:
            return False, "Flight mode not simulated"
        if name == self.v.mode:
            return True, ""
        if name == "MISSION":
            if self.v.fence_problems or not self.v.mission:
                return False, (self.v.fence_problems[0] if self.v.fence_problems
                               else "Mission refused: no mission")
            if self.v.index >= len(self.v.mission):
                self.v.index = 0
            self.mission_started_wall = self.mission_started_wall or time.monotonic()
        elif name == "TAKEOFF" and not self.v.armed:
            return False, "Takeoff refused: not armed"
        await self._set_mode(name)
        return True, ""

    async def _set_mode(self, name: str) -> None:
        from mavsdk.asyncio.plugins.action_server import FlightMode
        if name == "HOLD":
            # PX4 brakes and holds where it comes to rest (not where the switch happened,
            # which would mean overshooting and flying back)
            st, a = self.v.s, self.v.lim.accel_m_s2
            k = st.ground_speed_m_s / (2 * a)       # braking along the horizontal velocity
            self.v.hold_pos = (st.x_m + st.vx_m_s * k, st.y_m + st.vy_m_s * k,
                               st.z_m + st.vz_m_s * abs(st.vz_m_s) / (2 * a))
        if name == "RTL":
            self.v.rtl_phase = ""
        self.v.mode = name
        self.v.item_started = False if name == "MISSION" else self.v.item_started
        await self.act.set_flight_mode_internal(getattr(FlightMode, {"RTL": "RETURN_TO_LAUNCH"}.get(
            name, name)))
        log.info("mode %s", name)

    async def _takeoff(self) -> None:
        async for _result, _ in self.act.subscribe_takeoff():
            if self.v.armed:
                self.v.takeoff_alt_m = self.cfg.takeoff_min_m      # PX4: MIS_TAKEOFF_ALT
                await self._set_mode("TAKEOFF")

    async def _param_changes(self) -> None:
        fields = {"RTL_RETURN_ALT": "rtl_return_alt_m", "GF_MAX_VER_DIST": "ceiling_m",
                  "MIS_TAKEOFF_ALT": "takeoff_min_m"}
        async for p in self.par.subscribe_changed_param_float():
            if p.name in fields:
                self.cfg = replace(self.cfg, **{fields[p.name]: float(p.value)})
                log.info("param %s = %s", p.name, p.value)
                if p.name == "GF_MAX_VER_DIST":
                    await self._check_fence()

    async def _param_changes_int(self) -> None:
        async for p in self.par.subscribe_changed_param_int():
            if p.name == "GF_ACTION":
                self.cfg = replace(self.cfg, gf_action=int(p.value))

    async def _take_photo_requests(self) -> None:
        from mavsdk.asyncio.plugins.camera_server import CameraFeedback
        async for _index in self.cam.subscribe_take_photo():
            path = await self._photo()
            await self.cam.respond_take_photo(CameraFeedback.OK, self._capture_info(path))

    def _capture_info(self, path: Path):
        from mavsdk.asyncio.plugins.camera_server import CaptureInfo, Position, Quaternion
        lat, lon, alt = self.v.geodetic()
        return CaptureInfo(position=Position(lat, lon, alt, self.v.s.z_m),
                           attitude_quaternion=Quaternion(1.0, 0.0, 0.0, 0.0),
                           time_utc_us=int(time.time() * 1e6), is_success=True,
                           index=self.v.photo_index - 1, file_url=path.name)

    async def _silence(self) -> None:
        while self.mission_started_wall is None or \
                time.monotonic() - self.mission_started_wall < self.cfg.silent_after_s:
            await asyncio.sleep(0.1)
        log.warning("fault: link silent for %.0f s", self.cfg.silent_for_s)
        await self.mavsdk.remove_connection(self.conn)
        await asyncio.sleep(self.cfg.silent_for_s)
        self.conn = await self.mavsdk.add_any_connection(self.cfg.connect_url)
        log.warning("fault over: link back")

    # ------------------------------------------------------------------ telemetry
    async def _telemetry(self) -> None:
        from mavsdk.asyncio.plugins.telemetry_server import Heading, Position, VelocityNed
        period = 1.0 / self.cfg.telemetry_hz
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

    async def _slow_telemetry(self) -> None:
        from mavsdk.asyncio.plugins.telemetry_server import (Battery, FixType, GpsInfo,
                                                             LandedState, Position, RawGps,
                                                             VtolState)
        lat0, lon0, alt0 = self.cfg.home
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
                    GpsInfo(num_satellites=14, fix_type=FixType.FIX_3D))
                await self.tel.publish_battery(battery)
                await self._sys_status(s.battery)
                await self.tel.publish_extended_sys_state(VtolState.UNDEFINED, landed)
            await asyncio.sleep(0.5)

    async def _mission_current(self) -> None:
        """MISSION_CURRENT once a second, as PX4 sends it: a GCS that lost the link (or joined
        late) learns where the mission is. After the last item it stays on the last one."""
        while True:
            await asyncio.sleep(1.0)
            await self.proto.report(self.v.index, None, self.v.mode == "MISSION")

    async def _system_time(self) -> None:
        """SYSTEM_TIME with the simulated clock as time since boot, as PX4 SITL (lockstep)
        sends its simulated time: a GCS measures flight time on the vehicle's clock."""
        from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkMessage
        await self.direct.send_message(MavlinkMessage(
            message_name="SYSTEM_TIME", system_id=1, component_id=1, target_system_id=0,
            target_component_id=0, fields_json=json.dumps({
                "time_unix_usec": int(time.time() * 1e6),
                "time_boot_ms": int(self.v.sim_time_s * 1000)})))

    async def _sys_status(self, battery: float) -> None:
        """SYS_STATUS with every sensor and the pre-arm check healthy (MAVSDK's ``is_armable``
        reads the MAV_SYS_STATUS_PREARM_CHECK bit; TelemetryServer.publish_sys_status leaves it
        out)."""
        from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkMessage
        sensors = 1 | 2 | 4 | 8 | 32 | SYS_STATUS_PREARM_CHECK
        fields = {"onboard_control_sensors_present": sensors,
                  "onboard_control_sensors_enabled": sensors,
                  "onboard_control_sensors_health": sensors, "load": 200,
                  "voltage_battery": int((13.0 + 3.8 * battery) * 1000), "current_battery": -1,
                  "battery_remaining": int(round(battery * 100)), "drop_rate_comm": 0,
                  "errors_comm": 0, "errors_count1": 0, "errors_count2": 0, "errors_count3": 0,
                  "errors_count4": 0}
        await self.direct.send_message(MavlinkMessage(
            message_name="SYS_STATUS", system_id=1, component_id=1, target_system_id=0,
            target_component_id=0, fields_json=json.dumps(fields)))

    # ------------------------------------------------------------------ flight
    async def _physics(self) -> None:
        tick = 0.05
        while True:
            t0 = time.monotonic()
            sim_dt = tick * self.cfg.speed_factor
            n = max(1, math.ceil(sim_dt / V.DT_S))
            for _ in range(n):
                await self._advance(sim_dt / n)
            await asyncio.sleep(max(0.0, tick - (time.monotonic() - t0)))

    async def _advance(self, dt: float) -> None:
        v = self.v
        if self._photo_task is not None and not self._photo_task.done():
            return      # the simulated clock waits for the renderer (a camera takes ~0 s)
        v.sim_time_s += dt
        if not v.armed:
            return
        mode = v.mode
        if mode == "MISSION":
            await self._mission_step(dt)
        elif mode == "HOLD":
            v.s = V.step(v.s, v.hold_pos, v.lim, dt)
        elif mode == "TAKEOFF":
            target = (v.s.x_m, v.s.y_m, v.takeoff_alt_m)
            v.s = V.step(v.s, target, v.lim, dt)
            if abs(v.s.z_m - target[2]) < 0.1:
                await self._set_mode("HOLD")
        elif mode == "RTL":
            if await self._rtl_step(dt):
                await self._disarm()
        elif mode == "LAND":
            if await self._land_step(dt, (v.s.x_m, v.s.y_m)):
                await self._disarm()
        # Battery failsafe as PX4's COM_LOW_BAT_ACT "return at low, land at critical".
        if v.s.in_air and v.s.battery <= BATTERY_CRITICAL and mode != "LAND":
            await self.status("Battery critical: landing", "CRITICAL")
            await self._set_mode("LAND")
        elif v.s.in_air and v.s.battery <= BATTERY_LOW and mode not in ("RTL", "LAND") and not (
                mode == "MISSION" and v.index < len(v.mission)
                and v.mission[v.index].command == M.NAV_RETURN_TO_LAUNCH):
            await self.status(f"Battery low ({v.s.battery:.0%}): returning", "WARNING")
            await self._set_mode("RTL")

    async def _land_step(self, dt: float, xy) -> bool:
        v = self.v
        v.s = V.step(v.s, (xy[0], xy[1], -1.0), v.lim, dt, vz_max_m_s=v.lim.land_m_s)
        if v.s.z_m <= 0.0:
            v.s = V.landed(v.s)
            return True
        return False

    async def _rtl_step(self, dt: float) -> bool:
        """Climb to the RTL altitude, fly home, land. True when landed."""
        v = self.v
        alt = max(self.cfg.rtl_return_alt_m, v.s.z_m) if v.rtl_phase == "" else v.rtl_alt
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
            if await self._land_step(dt, (0.0, 0.0)):
                v.rtl_phase = ""
                return True
        return False

    async def _complete_item(self) -> None:
        v = self.v
        v.index += 1
        v.item_started = False
        v.hold_until = None
        await self.proto.report(v.index, v.index - 1, v.mode == "MISSION")

    async def _mission_step(self, dt: float) -> None:
        v = self.v
        if v.index >= len(v.mission):
            v.s = V.step(v.s, v.s.pos, v.lim, dt)
            return
        it = v.mission[v.index]
        first = not v.item_started
        v.item_started = True
        c = it.command
        if c == M.NAV_TAKEOFF:
            # PX4: the take-off item's altitude, at least MIS_TAKEOFF_ALT
            target = (v.s.x_m, v.s.y_m, max(self.v.enu_of(it)[2], self.cfg.takeoff_min_m))
            v.s = V.step(v.s, target, v.lim, dt)
            if abs(v.s.z_m - target[2]) < 0.2:
                await self._complete_item()
        elif c == M.NAV_WAYPOINT:
            target = v.enu_of(it)
            yaw = it.param4 if math.isfinite(it.param4) else None
            radius = it.param2 if it.param2 > 0 else 1.0
            v.s = V.step(v.s, target, v.lim, dt, yaw_deg=yaw)
            if v.hold_until is None:
                # PX4 (multicopter): inside the acceptance radius horizontally, within
                # NAV_MC_ALT_RAD vertically, heading within MIS_YAW_ERR; a waypoint with a
                # hold counts once the vehicle has come to rest there (PX4's waypoint times
                # on the House, tools/bench_link.py), then the hold runs
                yaw_ok = yaw is None or abs(V.wrap_deg(yaw - v.s.yaw_deg)) < YAW_ACCEPT_DEG
                near = math.hypot(v.s.x_m - target[0], v.s.y_m - target[1]) <= radius and \
                    abs(v.s.z_m - target[2]) <= ALT_ACCEPT_M
                settled = it.param1 <= 0 or v.s.ground_speed_m_s < SETTLED_M_S
                if near and yaw_ok and settled:
                    v.hold_until = v.sim_time_s + max(0.0, it.param1)
            if v.hold_until is not None and v.sim_time_s >= v.hold_until:
                await self._complete_item()
        elif c == M.NAV_RETURN_TO_LAUNCH:
            if first:
                v.rtl_phase = ""
            if await self._rtl_step(dt):
                await self._complete_item()
                await self.status("Mission finished, landed")
                await self._disarm()
        elif c == M.NAV_LAND:
            xy = v.enu_of(it)[:2] if (it.x or it.y) else (v.s.x_m, v.s.y_m)
            if await self._land_step(dt, xy):
                await self._complete_item()
                await self._disarm()
        elif c == M.IMAGE_START_CAPTURE:
            v.s = V.step(v.s, v.s.pos, v.lim, dt)
            if first:
                self._photo_task = asyncio.ensure_future(self._photo())
            elif self._photo_task is not None and self._photo_task.done():
                self._photo_task.result()
                self._photo_task = None
                await self._complete_item()
        else:
            if c == M.DO_CHANGE_SPEED and it.param2 > 0:
                v.lim = replace(v.lim, cruise_m_s=min(it.param2, v.lim.max_speed_m_s))
            elif c == M.DO_GIMBAL_MANAGER_PITCHYAW:
                v.gimbal_pitch_deg = max(-90.0, min(30.0, it.param1))
                yaw = it.param2 if math.isfinite(it.param2) else 0.0
                if int(it.x) & GIMBAL_MANAGER_FLAGS_YAW_LOCK:
                    yaw = V.wrap_deg(yaw - v.s.yaw_deg)
                v.gimbal_yaw_rel_deg = yaw
            elif c == M.DO_MOUNT_CONTROL:
                v.gimbal_pitch_deg = max(-90.0, min(30.0, it.param1))
                v.gimbal_yaw_rel_deg = it.param3
            elif c != M.DO_GIMBAL_MANAGER_CONFIGURE:
                await self.status(f"item {it.seq}: command {c} skipped",
                                  "WARNING")
            await self._complete_item()

    async def _photo(self) -> Path:
        """Take a photo at the current pose; the render runs in a worker thread."""
        v = self.v
        lat, lon, alt = v.geodetic()
        e = v.scene_frame.to_enu(lat, lon, alt)[0]
        pose = cam.PhotoPose(index=v.photo_index, enu_m=(float(e[0]), float(e[1]), float(e[2])),
                             yaw_deg=(v.s.yaw_deg + v.gimbal_yaw_rel_deg) % 360.0,
                             pitch_deg=v.gimbal_pitch_deg)
        v.photo_index += 1
        path = await asyncio.to_thread(cam.take_photo, self.scene, self.camera, pose,
                                       v.scene_frame, Path(self.cfg.photo_dir))
        log.info("photo %s at %.6f %.6f %.1f m, yaw %.0f pitch %.0f", path.name, lat, lon, alt,
                 pose.yaw_deg, pose.pitch_deg)
        return path


def _short_problem(problem: str) -> str:
    m = re.match(r"item (\d+) ", problem)
    # PX4 numbers the waypoints in this message from 1 (mission seq + 1)
    return f"Geofence violation for waypoint {int(m.group(1)) + 1}" if m else \
        "Mission refused: home outside fence"


async def run_simulator(cfg: SimConfig) -> None:
    await Simulator(cfg).run()
