"""The simulated vehicle: MAVSDK server components around the flight of :mod:`.flight`.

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
  (the vehicle flies on); ``reject_uploads`` answers every upload with MISSION_ACK DENIED;
  ``gps_lost_after_s``/``gps_lost_for_s`` take every satellite away (no 3D fix, not armable;
  in the air PX4's blind land, :mod:`.flight`); ``mode_change_after_s``/``mode_change_to``
  switch the flight mode as a pilot's RC switch or another GCS would (no status text); PX4
  SITL's own fault parameters are served and obeyed too (``SIM_GPS_USED`` satellites,
  ``SIM_BAT_DRAIN`` s, ``SIM_BAT_MIN_PCT``), so a test injects a fault the same way on both.

Telemetry is published at ``telemetry_hz`` (wall clock): position, velocity, heading, home,
GPS, battery, landed state (:mod:`.telemetry`).

Where the parts are: :mod:`.config` (:class:`SimConfig`), :mod:`.vehicle` (kinematics),
:mod:`.flight` (the vehicle's state, flight modes, battery failsafe), :mod:`.mission` (the
mission items, photos), :mod:`.camera` (rendering a photo), :mod:`.mission_protocol` (uploads),
:mod:`.telemetry`; here the set-up and the GCS's requests: arm, modes, parameters, the checks
of an upload, photo requests, link faults.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import re
import time
from dataclasses import replace
from pathlib import Path

from .. import mavlink_ids as mav
from .. import mission_items as M
from ..geofence import Fence
from . import camera as cam
from .config import SimConfig
from .flight import Flight
from .mission_protocol import MissionProtocol
from .state import VehicleState
from .telemetry import Telemetry

__all__ = ["SimConfig", "Simulator", "run_simulator"]

log = logging.getLogger(__name__)

# PX4 custom (main, sub) modes as MAVSDK sends them in DO_SET_MODE param2/param3.
PX4_MODES = {(4, 2): "TAKEOFF", (4, 3): "HOLD", (4, 4): "MISSION", (4, 5): "RTL", (4, 6): "LAND"}


class Simulator:
    """Wires the :class:`~.flight.Flight` to MAVSDK server plugins (it is the flight's
    :class:`~.flight.Autopilot`); ``await Simulator(cfg).run()``."""

    def __init__(self, cfg: SimConfig):
        self.v = VehicleState(cfg)
        self.scene = cam.load_scene(cfg.scene)
        self.camera = cam.scaled(cfg.camera, cfg.photo_scale)
        self.flight = Flight(self.v, self, self.scene, self.camera)
        self.mission_started_wall: float | None = None
        Path(cfg.photo_dir).mkdir(parents=True, exist_ok=True)

    @property
    def cfg(self) -> SimConfig:
        """The configuration, with PX4's parameters as the GCS last set them (the vehicle's)."""
        return self.v.cfg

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
            telemetry = Telemetry(self.tel, self.direct, self.v)
            from mavsdk.plugins.mavlink_direct_server import MavlinkDirectServer
            self.proto = MissionProtocol(self.direct, MavlinkDirectServer(sc), self._accept,
                                         self._on_upload, self._on_set_current)
            cam_sc = await m.server_component_by_type(ComponentType.CAMERA)
            self.cam = CameraServerAsync(cam_sc) if cam_sc is not None else None
            # the camera's own voice: CAMERA_IMAGE_CAPTURED for the mission's photos
            self.cam_direct = MavlinkDirectServerAsync(cam_sc) if cam_sc is not None else None
            self.captured: dict[int, dict] = {}     # image index → its CAMERA_IMAGE_CAPTURED
            # the photos are the camera's too (a MAVLink camera serves its own storage)
            self.cam_ftp = FtpServerAsync(cam_sc) if cam_sc is not None else None
            await self.ftp.set_root_dir(str(Path(self.cfg.photo_dir).resolve()))
            if self.cam_ftp is not None:
                await self.cam_ftp.set_root_dir(str(Path(self.cfg.photo_dir).resolve()))
            await self.act.set_allow_takeoff(True)
            await self.act.set_armable(True, True)
            await self.act.set_disarmable(True, True)
            await self._allow_modes(True)
            await self.par.provide_param_float("RTL_RETURN_ALT", self.cfg.rtl_return_alt_m)
            await self.par.provide_param_float("GF_MAX_VER_DIST", self.cfg.ceiling_m)
            await self.par.provide_param_float("MIS_TAKEOFF_ALT", self.cfg.takeoff_min_m)
            await self.par.provide_param_int("GF_ACTION", self.cfg.gf_action)
            await self.par.provide_param_int("SIM_MAX_ITEMS", self.cfg.max_mission_items)
            # PX4's payload set-up, as this vehicle has it: gimbal manager with gimbal protocol
            # v2 in and out, no trigger-pin camera_trigger (its camera is a MAVLink camera)
            await self.par.provide_param_int("MNT_MODE_IN", 4)
            await self.par.provide_param_int("MNT_MODE_OUT", 2)
            await self.par.provide_param_int("TRIG_MODE", 0)
            # its battery failsafe, as PX4's parameters say it (gcs.session reads them)
            for name, level in zip(BATTERY_PARAMS, self.cfg.battery_levels):
                await self.par.provide_param_float(name, level)
            await self.par.provide_param_int("COM_LOW_BAT_ACT", 3)
            # PX4 SITL's fault parameters (SIH), obeyed as PX4 does: a test injects a fault the
            # same way on both vehicles
            await self.par.provide_param_int("SIM_GPS_USED", 10)
            await self.par.provide_param_float("SIM_BAT_DRAIN", self.cfg.limits.battery_endurance_s)
            await self.par.provide_param_float("SIM_BAT_MIN_PCT", 100.0 * self.cfg.battery_min)
            if self.cam is not None:
                await self._camera_info()
            log.info("simulator on %s, home %s, speed ×%g", self.cfg.connect_url,
                     self.cfg.home, self.cfg.speed_factor)
            try:
                async with asyncio.TaskGroup() as tg:
                    tg.create_task(self.flight.run())
                    tg.create_task(telemetry.fast())
                    tg.create_task(telemetry.slow())
                    tg.create_task(self._mission_current())
                    tg.create_task(self.proto.run())
                    tg.create_task(self._arm())
                    tg.create_task(self._commands(mav.DO_SET_MODE))
                    tg.create_task(self._commands(mav.NAV_LAND))
                    tg.create_task(self._takeoff())
                    tg.create_task(self._param_changes())
                    tg.create_task(self._param_changes_int())
                    if self.cam is not None:
                        tg.create_task(self._take_photo_requests())
                        tg.create_task(cam.serve_capture_requests(
                            self.cam_direct, self.captured, 1, mav.COMP_ID_CAMERA))
                    if self.cfg.silent_after_s is not None:
                        tg.create_task(self._silence())
                    if self.cfg.gps_lost_after_s is not None:
                        tg.create_task(self._gps_fault())
                    if self.cfg.mode_change_after_s is not None:
                        tg.create_task(self._mode_fault())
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

    # ------------------------------------------------------------------ the flight's Autopilot
    async def status(self, text: str, severity: str = "INFO") -> None:
        from mavsdk.asyncio.plugins.telemetry_server import StatusText, StatusTextType
        log.info("status: %s", text)
        with contextlib.suppress(Exception):
            if len(text) < STATUSTEXT_LEN:
                await self.tel.publish_status_text(StatusText(StatusTextType[severity], text))
            else:
                await self._status_chunks(text, severity)

    async def _status_chunks(self, text: str, severity: str) -> None:
        """A text longer than one STATUSTEXT in chunks (MAVLink 2: one ``id``, ``chunk_seq``
        0, 1, …; the last shorter than 50 characters), as PX4 sends its long messages;
        MAVSDK puts them together again."""
        self._text_id = getattr(self, "_text_id", 0) % 65535 + 1
        for k in range(len(text) // STATUSTEXT_LEN + 1):
            await self.direct.send_message(_mavlink(
                "STATUSTEXT", {"severity": MAV_SEVERITY[severity], "id": self._text_id,
                               "chunk_seq": k,
                               "text": text[k * STATUSTEXT_LEN:(k + 1) * STATUSTEXT_LEN]}))

    async def announce_mode(self, name: str) -> None:
        from mavsdk.asyncio.plugins.action_server import FlightMode
        await self.act.set_flight_mode_internal(getattr(FlightMode, {"RTL": "RETURN_TO_LAUNCH"}.get(
            name, name)))

    async def announce_disarmed(self) -> None:
        from mavsdk.asyncio.plugins.action_server import FlightMode
        await self.act.set_armed_state(False)
        await self.act.set_flight_mode_internal(FlightMode.READY)
        await self.status("Disarmed")

    async def report(self, current: int, reached: int | None) -> None:
        await self.proto.report(current, reached, self.v.mode == "MISSION")

    async def photo_taken(self, path: Path, index: int, geodetic: tuple[float, float, float],
                          rel_alt_m: float, yaw_deg: float, pitch_deg: float) -> None:
        """CAMERA_IMAGE_CAPTURED from the camera component (a MAVLink camera confirms each
        photo so; the GCS counts a photo only then), kept for re-requests."""
        if self.cam is None:
            return
        lat, lon, alt = geodetic
        fields = {"time_boot_ms": int(self.v.sim_time_s * 1000), "time_utc": int(time.time() * 1e6),
                  "camera_id": 0, "lat": int(round(lat * 1e7)), "lon": int(round(lon * 1e7)),
                  "alt": int(round(alt * 1000)), "relative_alt": int(round(rel_alt_m * 1000)),
                  "q": list(cam.attitude_quaternion(yaw_deg, pitch_deg)), "image_index": index,
                  "capture_result": 1, "file_url": path.name}
        self.captured[index] = fields
        with contextlib.suppress(Exception):
            await cam.announce_photo(self.cam, fields)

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
            reason = mav.MISSION_DENIED
        elif mission_type == M.MISSION_TYPE_MISSION and count > self.cfg.max_mission_items:
            reason = mav.MISSION_NO_SPACE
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
        await self.report(seq, None)

    async def _arm(self) -> None:
        async for _result, req in self.act.subscribe_arm_disarm():
            if req.arm and not self.v.armed:
                self.v.armed = True
                await self.act.set_armed_state(True)
                await self.status("Armed")
            elif not req.arm and self.v.armed and (not self.v.s.in_air or req.force):
                await self.flight.disarm()

    async def _commands(self, command: int) -> None:
        """DO_SET_MODE and NAV_LAND answered here (MavlinkDirectServer): MAVSDK's ActionServer
        only accepts mission, manual, stabilized and offboard modes and never acks NAV_LAND."""
        async for msg in self.direct.subscribe_command(command):
            f = json.loads(msg.fields_json)
            if command == mav.DO_SET_MODE:
                name = PX4_MODES.get((int(f.get("param2", 0)), int(f.get("param3", 0))))
                ok, why = await self._request_mode(name)
            else:
                ok, why = await self._request_mode("LAND")
            if not ok:
                await self.status(why, "CRITICAL")
            await self._send("COMMAND_ACK", msg, {
                "command": command, "result": mav.RESULT_ACCEPTED if ok else mav.RESULT_DENIED,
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
        if not self.v.gps_ok and name in ("MISSION", "RTL", "TAKEOFF"):
            return False, "Preflight Fail: GPS fix too low"
        await self.flight.set_mode(name)
        return True, ""

    async def _takeoff(self) -> None:
        async for _result, _ in self.act.subscribe_takeoff():
            if self.v.armed:
                self.v.takeoff_alt_m = self.cfg.takeoff_min_m      # PX4: MIS_TAKEOFF_ALT
                await self.flight.set_mode("TAKEOFF")

    async def _param_changes(self) -> None:
        fields = {"RTL_RETURN_ALT": "rtl_return_alt_m", "GF_MAX_VER_DIST": "ceiling_m",
                  "MIS_TAKEOFF_ALT": "takeoff_min_m"}
        async for p in self.par.subscribe_changed_param_float():
            if p.name in fields:
                self.v.cfg = replace(self.v.cfg, **{fields[p.name]: float(p.value)})
                log.info("param %s = %s", p.name, p.value)
                if p.name == "GF_MAX_VER_DIST":
                    await self._check_fence()
            elif p.name == "SIM_BAT_DRAIN" and p.value > 0:
                self.v.lim = replace(self.v.lim, battery_endurance_s=float(p.value))
            elif p.name in BATTERY_PARAMS:
                levels = list(self.v.cfg.battery_levels)
                levels[BATTERY_PARAMS.index(p.name)] = float(p.value)
                self.v.cfg = replace(self.v.cfg, battery_levels=tuple(levels))
            elif p.name == "SIM_BAT_MIN_PCT":
                self.v.cfg = replace(self.v.cfg, battery_min=max(0.0, min(1.0, p.value / 100)))

    async def _param_changes_int(self) -> None:
        async for p in self.par.subscribe_changed_param_int():
            if p.name == "GF_ACTION":
                self.v.cfg = replace(self.v.cfg, gf_action=int(p.value))
            elif p.name == "SIM_GPS_USED":      # satellites; PX4's EKF2_REQ_NSATS is 6
                await self._set_gps(p.value >= 6)

    async def _take_photo_requests(self) -> None:
        from mavsdk.asyncio.plugins.camera_server import CameraFeedback
        async for _index in self.cam.subscribe_take_photo():
            path = await self.flight.mission.photo()
            await self.cam.respond_take_photo(CameraFeedback.OK, self._capture_info(path))

    def _capture_info(self, path: Path):
        from mavsdk.asyncio.plugins.camera_server import CaptureInfo, Position, Quaternion
        lat, lon, alt = self.v.geodetic()
        return CaptureInfo(position=Position(lat, lon, alt, self.v.s.z_m),
                           attitude_quaternion=Quaternion(1.0, 0.0, 0.0, 0.0),
                           time_utc_us=int(time.time() * 1e6), is_success=True,
                           index=self.v.photo_index - 1, file_url=path.name)

    async def _after_start(self, after_s: float) -> None:
        """Return ``after_s`` wall seconds after the first mission start."""
        while self.mission_started_wall is None or \
                time.monotonic() - self.mission_started_wall < after_s:
            await asyncio.sleep(0.05)

    async def _gps_fault(self) -> None:
        await self._after_start(self.cfg.gps_lost_after_s)
        await self._set_gps(False)
        if self.cfg.gps_lost_for_s is None:
            return
        await asyncio.sleep(self.cfg.gps_lost_for_s)
        await self._set_gps(True)

    async def _set_gps(self, ok: bool) -> None:
        """The GPS receiver with (ok) or without satellites; without, not armable."""
        log.warning("fault over: GPS fix back" if ok else "fault: GPS lost")
        self.v.gps_ok = ok
        await self.act.set_armable(ok, True)

    async def _mode_fault(self) -> None:
        await self._after_start(self.cfg.mode_change_after_s)
        log.warning("fault: flight mode switched to %s by someone else", self.cfg.mode_change_to)
        await self.flight.set_mode(self.cfg.mode_change_to)

    async def _silence(self) -> None:
        await self._after_start(self.cfg.silent_after_s)
        log.warning("fault: link silent for %.0f s", self.cfg.silent_for_s)
        await self.mavsdk.remove_connection(self.conn)
        await asyncio.sleep(self.cfg.silent_for_s)
        self.conn = await self.mavsdk.add_any_connection(self.cfg.connect_url)
        log.warning("fault over: link back")

    # ------------------------------------------------------------------ mission progress
    async def _mission_current(self) -> None:
        """MISSION_CURRENT once a second, as PX4 sends it: a GCS that lost the link (or joined
        late) learns where the mission is. After the last item it stays on the last one."""
        while True:
            await asyncio.sleep(1.0)
            await self.report(self.v.index, None)


STATUSTEXT_LEN = 50
BATTERY_PARAMS = ("BAT_LOW_THR", "BAT_CRIT_THR", "BAT_EMERGEN_THR")   # SimConfig.battery_levels
MAV_SEVERITY = {"EMERGENCY": 0, "ALERT": 1, "CRITICAL": 2, "ERROR": 3, "WARNING": 4,
                "NOTICE": 5, "INFO": 6, "DEBUG": 7}


def _mavlink(name: str, fields: dict):
    """A broadcast MAVLink message from the autopilot (MavlinkDirectServer)."""
    from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkMessage
    return MavlinkMessage(message_name=name, system_id=1, component_id=1, target_system_id=0,
                          target_component_id=0, fields_json=json.dumps(fields))


def _short_problem(problem: str) -> str:
    m = re.match(r"item (\d+) ", problem)
    # PX4 numbers the waypoints in this message from 1 (mission seq + 1)
    return f"Geofence violation for waypoint {int(m.group(1)) + 1}" if m else \
        "Mission refused: home outside fence"


async def run_simulator(cfg: SimConfig) -> None:
    await Simulator(cfg).run()
