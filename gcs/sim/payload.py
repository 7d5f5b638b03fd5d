"""The simulator's camera and gimbal on PX4 SITL: MAVLink components beside the real autopilot.

PX4 SITL alone takes no photo: it passes a mission's camera and gimbal items to whatever
listens on its payload links (the kit's ``px4-rc.mavlink``; ports shift by the instance I).
This module is that payload, as a drone's camera and gimbal are, with PX4's system id (I+1):

- the **camera** (component 100, MAV_TYPE_CAMERA) on PX4's payload link (an onboard link at
  4000 B/s; PX4 listens on 14280+I and sends to 14030+I, where the camera listens);
- the **gimbal device** (component 154, MAV_TYPE_GIMBAL) on PX4's gimbal link (PX4 listens on
  13030+I and sends to 13280+I).

What PX4 sends them, measured on the kit (gimbal manager on: ``MNT_MODE_IN=4``,
``MNT_MODE_OUT=2`` from boot): for each single-shot IMAGE_START_CAPTURE item its navigator
sends MAV_CMD_DO_DIGICAM_CONTROL (param5 = 1) to (I+1, 100), retransmitted while no COMMAND_ACK
comes; its gimbal manager asks for GIMBAL_DEVICE_INFORMATION (REQUEST_MESSAGE, broadcast,
repeated until answered), then sends GIMBAL_DEVICE_SET_ATTITUDE to (I+1, 154) for each
DO_GIMBAL_MANAGER_PITCHYAW item. PX4 forwards between its ``-f`` links, heartbeats included,
so a GCS on the API link (``udpin://0.0.0.0:14540+I``) sees both components, the camera's
CAMERA_IMAGE_CAPTURED, and can reach the camera's MAVLink FTP (``set_target_compid(100)``).

The camera (:class:`Camera`) answers DO_DIGICAM_CONTROL and single-shot IMAGE_START_CAPTURE
(acknowledged at once; a retransmission is only acknowledged again), renders each photo at the
pose PX4 reports over the link (MAVSDK Telemetry of the autopilot it sees there: position and
attitude at requested rates) combined with the gimbal's attitude (:mod:`.gimbal`), writes it
as every simulator photo is written (:mod:`.camera`, :func:`planning.proxy.photos.write_image`:
JPEG with GPS EXIF, pose sidecar, ``labels/``) plus DJI's XMP gimbal angles, and announces it
with CAMERA_IMAGE_CAPTURED. MAVSDK's CameraServer answers the camera protocol (CAMERA_INFORMATION
from the plan's camera, capture status) and sends the first ack of an IMAGE_START_CAPTURE
(IN_PROGRESS; ACCEPTED for an interval capture); it does not know DO_DIGICAM_CONTROL and
cannot lose a shot silently, so the shots, their final acks and CAMERA_IMAGE_CAPTURED are
MavlinkDirectServer's, one path for both commands. The photo folder is served over MAVLink FTP
on the payload link and, with ``ftp_port``, on the camera's own link (as a camera's Wi-Fi):
``udpin`` on that port, which a GCS reaches with ``udpout://127.0.0.1:PORT`` (~30× faster than
through PX4 at ×1, docs/payload.md).

The gimbal device (:class:`GimbalDevice`) answers GIMBAL_DEVICE_INFORMATION, follows
GIMBAL_DEVICE_SET_ATTITUDE within its limits and publishes GIMBAL_DEVICE_ATTITUDE_STATUS.

Fault for tests: ``drop_every=N`` — the N-th, 2N-th, … shot is acknowledged, then nothing:
no photo, no CAMERA_IMAGE_CAPTURED (a silent drop). Each shot is a ``shot`` record in
``shot_log`` (JSON lines, :class:`gcs.flightlog.FlightLog`) as it happens, and each command PX4
sent again because our ack came too late a ``repeat`` record.

``python -m gcs.sim.payload --instance I --photos DIR [--plan DIR] ...`` runs it (what
``gcs sitl --payload`` and ``tests/link_fixtures.start_px4(payload=True)`` start beside PX4).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

from planning.camera import CameraIntrinsics
from planning.geodesy import LocalFrame
from planning.proxy.photos import DroneXmp, write_image

from .. import mavlink_ids as mav
from ..sitl import GIMBAL_PORT, PAYLOAD_PORT, PAYLOAD_READY_LINE
from . import camera as cam
from . import gimbal as G
from .config import DEFAULT_CAMERA

log = logging.getLogger(__name__)

READY_LINE = PAYLOAD_READY_LINE      # logged once both components are up (tests wait for it)
TELEMETRY_HZ = 10.0                   # position and attitude rates asked of PX4 (sim time)
STATUS_HZ = 10.0                      # GIMBAL_DEVICE_ATTITUDE_STATUS (wall time)
# A command PX4 sends again (confirmation > 0) within this many wall seconds of a shot it
# caused is the same shot whose ack crossed the retransmission: acknowledged, not taken again.
RETRANSMIT_WINDOW_S = 2.0
MIN_INTERVAL_S = 0.2                  # an interval capture's shortest interval (wall)
AUTOPILOT_WAIT_S = 5.0                # per try while waiting for PX4's heartbeat on the link
SHOT_COMMANDS = {mav.DO_DIGICAM_CONTROL: "DO_DIGICAM_CONTROL",
                 mav.IMAGE_START_CAPTURE: "IMAGE_START_CAPTURE"}


@dataclass(frozen=True)
class PayloadConfig:
    """One payload beside PX4 instance ``instance`` (system id instance + 1)."""

    instance: int = 0
    photo_dir: Path = Path("payload_photos")
    camera: CameraIntrinsics = DEFAULT_CAMERA
    scene: str | None = None                      # "house", "lshape" or a ground-truth PLY
    # the scene's ENU origin (lat, lon, alt AMSL): the photos' frame; None: PX4's home
    scene_origin: tuple[float, float, float] | None = None
    photo_scale: float = 1.0
    drop_every: int = 0                           # fault: every N-th shot lost silently
    ftp_port: int | None = None                   # the camera's own link (udpin) for downloads
    shot_log: Path | None = None

    @property
    def system_id(self) -> int:
        return self.instance + 1


def is_dropped(shot: int, drop_every: int) -> bool:
    """Whether shot number ``shot`` (1, 2, …) is lost to the ``drop_every`` fault."""
    return drop_every > 0 and shot % drop_every == 0


SINGLE, INTERVAL, NO_SHOT = "single", "interval", "none"


def shot_request(command: int, fields: dict) -> str:
    """What a shot command's COMMAND_LONG ``fields`` ask for: :data:`SINGLE` (DO_DIGICAM_CONTROL
    with param5 = 1, IMAGE_START_CAPTURE of one image: param3 = 1), :data:`INTERVAL`
    (IMAGE_START_CAPTURE every param2 s, param3 images, 0: until IMAGE_STOP_CAPTURE) or
    :data:`NO_SHOT` (DO_DIGICAM_CONTROL's other uses, zoom or focus: accepted, ignored)."""
    if command == mav.DO_DIGICAM_CONTROL:
        return SINGLE if round(fields.get("param5", 0)) == 1 else NO_SHOT
    return SINGLE if round(fields.get("param3", 0)) == 1 else INTERVAL


def image_captured_fields(*, time_boot_ms: int, lat_deg: float, lon_deg: float, alt_m: float,
                          rel_alt_m: float, q: G.Quaternion, index: int, file_url: str,
                          time_utc_us: int) -> dict:
    """CAMERA_IMAGE_CAPTURED's fields (MAVLink units: 1e7 degrees, mm; ``q`` the camera's
    attitude in NED, w x y z; ``camera_id`` 0, deprecated: the component id tells cameras
    apart)."""
    return {"time_boot_ms": int(time_boot_ms) % 2**32, "time_utc": int(time_utc_us),
            "camera_id": 0, "lat": round(lat_deg * 1e7), "lon": round(lon_deg * 1e7),
            "alt": round(alt_m * 1000), "relative_alt": round(rel_alt_m * 1000),
            "q": [float(v) for v in q], "image_index": int(index), "capture_result": 1,
            "file_url": file_url}


@dataclass
class _Pose:
    """What PX4 last said over the payload link (degrees, metres AMSL / above home)."""

    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_m: float = 0.0
    rel_alt_m: float = 0.0
    yaw_deg: float = 0.0
    home: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class _Shot:
    """A shot as commanded: the pose at the command, before any rendering."""

    n: int
    command: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    rel_alt_m: float
    vehicle_yaw_deg: float
    gimbal: G.GimbalAttitude


def _message(name: str, sysid: int, compid: int, fields: dict, to=(0, 0)):
    from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkMessage
    return MavlinkMessage(message_name=name, system_id=sysid, component_id=compid,
                          target_system_id=to[0], target_component_id=to[1],
                          fields_json=json.dumps(fields))


async def _ack(direct, sysid: int, compid: int, msg, command: int, result: int) -> None:
    await direct.send_message(_message("COMMAND_ACK", sysid, compid, {
        "command": command, "result": result, "progress": 0, "result_param2": 0,
        "target_system": msg.system_id, "target_component": msg.component_id},
        to=(msg.system_id, msg.component_id)))


class GimbalDevice:
    """The gimbal device (component 154) on PX4's gimbal link; ``attitude`` is where it points."""

    def __init__(self, cfg: PayloadConfig):
        self.cfg = cfg
        self.ready = asyncio.Event()
        self._t0 = time.monotonic()
        # turning from _start (at _since, monotonic) towards _target (gimbal.slew)
        self._start = self._target = G.GimbalAttitude()
        self._since = self._t0

    @property
    def attitude(self) -> G.GimbalAttitude:
        """Where the gimbal points now."""
        return G.slew(self._start, self._target, time.monotonic() - self._since)

    def _boot_ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000)

    async def run(self) -> None:
        from mavsdk.asyncio import Configuration, Mavsdk
        from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkDirectServerAsync
        sysid = self.cfg.system_id
        async with Mavsdk(Configuration.create_manual(sysid, mav.COMP_ID_GIMBAL, True)) as m:
            await m.add_any_connection(f"udpin://0.0.0.0:{GIMBAL_PORT + self.cfg.instance}")
            self.direct = MavlinkDirectServerAsync(await m.server_component())
            self.ready.set()
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._requests())
                tg.create_task(self._set_attitude())
                tg.create_task(self._status())

    async def _requests(self) -> None:
        """REQUEST_MESSAGE: GIMBAL_DEVICE_INFORMATION (what PX4's gimbal manager asks); any
        other message is not this device's to give."""
        sysid = self.cfg.system_id
        async for msg in self.direct.subscribe_command(mav.REQUEST_MESSAGE):
            wanted = round(json.loads(msg.fields_json).get("param1", -1))
            ok = wanted == mav.MSG_ID_GIMBAL_DEVICE_INFORMATION
            await _ack(self.direct, sysid, mav.COMP_ID_GIMBAL, msg, mav.REQUEST_MESSAGE,
                       mav.RESULT_ACCEPTED if ok else mav.RESULT_UNSUPPORTED)
            if ok:
                await self.direct.send_message(_message(
                    "GIMBAL_DEVICE_INFORMATION", sysid, mav.COMP_ID_GIMBAL,
                    self.information(self._boot_ms())))

    @staticmethod
    def information(time_boot_ms: int) -> dict:
        """GIMBAL_DEVICE_INFORMATION: a pitch/yaw gimbal, limits in radians."""
        return {"time_boot_ms": time_boot_ms, "vendor_name": "gcs-sim", "model_name":
                "simulated gimbal", "custom_name": "", "firmware_version": 1,
                "hardware_version": 1, "uid": 0, "cap_flags": mav.GIMBAL_DEVICE_CAPS,
                "custom_cap_flags": 0, "roll_min": 0.0, "roll_max": 0.0,
                "pitch_min": math.radians(G.PITCH_MIN_DEG),
                "pitch_max": math.radians(G.PITCH_MAX_DEG),
                "yaw_min": -math.pi, "yaw_max": math.pi, "gimbal_device_id": 0}

    async def _set_attitude(self) -> None:
        sysid = self.cfg.system_id
        async for msg in self.direct.subscribe_message("GIMBAL_DEVICE_SET_ATTITUDE"):
            f = json.loads(msg.fields_json)
            if f.get("target_system", 0) not in (0, sysid) or \
                    f.get("target_component", 0) not in (0, mav.COMP_ID_GIMBAL):
                continue
            q = tuple(math.nan if v is None else float(v) for v in f.get("q", ()))
            if len(q) != 4:
                continue
            new = G.commanded(q, int(f.get("flags", 0)), self._target)
            if new == self._target:
                continue
            log.info("gimbal: to pitch %.1f°, yaw %.1f° (%s frame)", new.pitch_deg,
                     new.yaw_deg, "earth" if new.earth_frame else "vehicle")
            self._start, self._target, self._since = self.attitude, new, time.monotonic()

    async def _status(self) -> None:
        from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkDirectServerError
        sysid = self.cfg.system_id
        while True:
            a = self.attitude
            with contextlib.suppress(MavlinkDirectServerError):     # a link going down
                await self.direct.send_message(_message(
                    "GIMBAL_DEVICE_ATTITUDE_STATUS", sysid, mav.COMP_ID_GIMBAL, {
                        "target_system": 0, "target_component": 0,
                        "time_boot_ms": self._boot_ms(), "flags": a.status_flags,
                        "q": list(a.quaternion), "angular_velocity_x": 0.0,
                        "angular_velocity_y": 0.0, "angular_velocity_z": 0.0,
                        "failure_flags": 0, "gimbal_device_id": 0}))
            await asyncio.sleep(1.0 / STATUS_HZ)


class Camera:
    """The camera (component 100) on PX4's payload link; photos into ``cfg.photo_dir``."""

    def __init__(self, cfg: PayloadConfig, gimbal: GimbalDevice):
        self.cfg = cfg
        self.gimbal = gimbal
        self.scene = cam.load_scene(cfg.scene)
        self.camera = cam.scaled(cfg.camera, cfg.photo_scale)
        self.pose = _Pose()
        self.shots = 0                  # shots commanded (dropped ones included)
        self.photo_index = 0            # photos taken: the next CAMERA_IMAGE_CAPTURED index
        self.captured: dict[int, dict] = {}     # image index → its CAMERA_IMAGE_CAPTURED
        self.ready = asyncio.Event()
        self._last_shot: dict[int, float] = {}      # command → wall time of its last shot
        self._queue: asyncio.Queue[_Shot] = asyncio.Queue()
        self._interval: asyncio.Task | None = None      # an interval capture running
        self._t0 = time.monotonic()
        self._log = None
        Path(cfg.photo_dir).mkdir(parents=True, exist_ok=True)

    async def run(self) -> None:
        from mavsdk.asyncio import Configuration, Mavsdk
        from mavsdk.asyncio.plugins.camera_server import CameraServerAsync
        from mavsdk.asyncio.plugins.ftp_server import FtpServerAsync
        from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkDirectServerAsync

        from ..flightlog import FlightLog
        cfg = self.cfg
        config = Configuration.create_manual(cfg.system_id, mav.COMP_ID_CAMERA, True)
        with contextlib.ExitStack() as stack:
            if cfg.shot_log is not None:
                self._log = stack.enter_context(FlightLog(cfg.shot_log))
            async with Mavsdk(config) as m:
                await m.add_any_connection(f"udpin://0.0.0.0:{PAYLOAD_PORT + cfg.instance}")
                sc = await m.server_component()
                self.direct = MavlinkDirectServerAsync(sc)
                self.cam = CameraServerAsync(sc)
                await self.cam.set_information(self.information())
                ftp = FtpServerAsync(sc)
                await ftp.set_root_dir(str(Path(cfg.photo_dir).resolve()))
                async with contextlib.AsyncExitStack() as links:
                    if cfg.ftp_port is not None:
                        await links.enter_async_context(self._own_link(cfg.ftp_port))
                    tel = await self._autopilot_telemetry(m)
                    self.ready.set()
                    async with asyncio.TaskGroup() as tg:
                        tg.create_task(self._position(tel))
                        tg.create_task(self._attitude(tel))
                        tg.create_task(self._home(tel))
                        tg.create_task(self._capture_capability())
                        tg.create_task(self._stop_requests())
                        for command in SHOT_COMMANDS:
                            tg.create_task(self._commands(command))
                        tg.create_task(self._photographer())
                        tg.create_task(cam.serve_capture_requests(
                            self.direct, self.captured, cfg.system_id, mav.COMP_ID_CAMERA))

    def information(self):
        """CAMERA_INFORMATION (MAVSDK CameraServer) from the plan's camera, as photographed."""
        from mavsdk.asyncio.plugins.camera_server import Information
        c = self.camera
        return Information(vendor_name="gcs-sim", model_name="simulated camera",
                           firmware_version="1.0", focal_length_mm=c.focal_length_mm,
                           horizontal_sensor_size_mm=c.sensor_width_mm,
                           vertical_sensor_size_mm=c.sensor_height_mm,
                           horizontal_resolution_px=c.image_width_px,
                           vertical_resolution_px=c.image_height_px, lens_id=0,
                           definition_file_version=0, definition_file_uri="")

    @contextlib.asynccontextmanager
    async def _own_link(self, port: int):
        """The camera's own network link, as a camera's Wi-Fi: heartbeats and MAVLink FTP of
        the photo folder, without PX4 in between (a GCS: ``udpout://127.0.0.1:PORT``)."""
        from mavsdk.asyncio import Configuration, Mavsdk
        from mavsdk.asyncio.plugins.ftp_server import FtpServerAsync
        config = Configuration.create_manual(self.cfg.system_id, mav.COMP_ID_CAMERA, True)
        async with Mavsdk(config) as m:
            await m.add_any_connection(f"udpin://0.0.0.0:{port}")
            ftp = FtpServerAsync(await m.server_component())
            await ftp.set_root_dir(str(Path(self.cfg.photo_dir).resolve()))
            log.info("camera's own link: MAVLink FTP on udp port %d", port)
            yield

    async def _autopilot_telemetry(self, m):
        """MAVSDK Telemetry of the autopilot heard on the payload link, at the rates asked."""
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync, TelemetryError
        while (ap := await m.first_autopilot(timeout_s=AUTOPILOT_WAIT_S)) is None:
            log.info("camera: no autopilot heard on the payload link yet")
        tel = TelemetryAsync(ap)
        for name in ("set_rate_position", "set_rate_attitude_euler"):
            try:
                async with asyncio.timeout(10):
                    await getattr(tel, name)(TELEMETRY_HZ)
            except (TelemetryError, TimeoutError) as exc:
                log.warning("camera: %s refused (%s); PX4's default rate stays", name, exc)
        return tel

    async def _position(self, tel) -> None:
        async for p in tel.subscribe_position():
            self.pose.lat_deg, self.pose.lon_deg = p.latitude_deg, p.longitude_deg
            self.pose.alt_m, self.pose.rel_alt_m = p.absolute_altitude_m, p.relative_altitude_m

    async def _attitude(self, tel) -> None:
        async for a in tel.subscribe_attitude_euler():
            self.pose.yaw_deg = a.yaw_deg % 360.0

    async def _home(self, tel) -> None:
        async for h in tel.subscribe_home():
            self.pose.home = (h.latitude_deg, h.longitude_deg, h.absolute_altitude_m)

    async def _capture_capability(self) -> None:
        """Subscribed so that CameraServer's CAMERA_INFORMATION says the camera captures
        images (its capability flags follow its subscriptions) and so that it acknowledges an
        IMAGE_START_CAPTURE itself (IN_PROGRESS for one image, ACCEPTED for an interval)
        instead of refusing it; the photos are :meth:`_commands`', which hears the same
        command."""
        async for _ in self.cam.subscribe_take_photo():
            pass

    async def _commands(self, command: int) -> None:
        """Acknowledge each shot command at once (PX4 retransmits until acked), then queue the
        shot with the pose of this moment. An interval capture is CameraServer's to
        acknowledge (ACCEPTED, above); its shots are taken here, on the wall clock."""
        sysid = self.cfg.system_id
        async for msg in self.direct.subscribe_command(command):
            f = json.loads(msg.fields_json)
            kind = shot_request(command, f)
            now = time.monotonic()
            again = f.get("confirmation", 0) > 0 and \
                now - self._last_shot.get(command, -math.inf) < RETRANSMIT_WINDOW_S
            if again and self._log is not None:     # PX4 did not have the ack in time
                self._log.write("repeat", command=SHOT_COMMANDS[command],
                                confirmation=f.get("confirmation"))
            if command == mav.IMAGE_START_CAPTURE and not again:
                self._stop_interval()       # a new capture ends the interval, as CameraServer's
            if kind == INTERVAL:
                if not again:
                    self._interval = asyncio.ensure_future(self._interval_shots(
                        float(f.get("param2", 0)), round(f.get("param3", 0))))
                continue
            result = mav.RESULT_ACCEPTED
            if kind == SINGLE and not again and self.pose.lat_deg is None:
                result, kind = mav.RESULT_DENIED, NO_SHOT
                log.warning("camera: %s before any position from PX4: refused",
                            SHOT_COMMANDS[command])
            await _ack(self.direct, sysid, mav.COMP_ID_CAMERA, msg, command, result)
            if kind == SINGLE and not again:
                self._last_shot[command] = now
                self._shoot(command)

    def _shoot(self, command: int) -> None:
        """Queue a shot with the pose of this moment (PX4's last report, the gimbal now)."""
        self.shots += 1
        p = self.pose
        self._queue.put_nowait(_Shot(self.shots, command, p.lat_deg, p.lon_deg, p.alt_m,
                                     p.rel_alt_m, p.yaw_deg, self.gimbal.attitude))

    async def _interval_shots(self, interval_s: float, count: int) -> None:
        n = 0
        while count == 0 or n < count:
            if self.pose.lat_deg is not None:
                self._shoot(mav.IMAGE_START_CAPTURE)
                n += 1
            await asyncio.sleep(max(interval_s, MIN_INTERVAL_S))

    def _stop_interval(self) -> None:
        if self._interval is not None:
            self._interval.cancel()
            self._interval = None

    async def _stop_requests(self) -> None:
        """IMAGE_STOP_CAPTURE ends an interval capture (CameraServer acknowledges it; this
        only listens)."""
        async for msg in self.direct.subscribe_message("COMMAND_LONG"):
            if json.loads(msg.fields_json).get("command") == mav.IMAGE_STOP_CAPTURE:
                self._stop_interval()

    async def _photographer(self) -> None:
        """Take the queued shots in order: render (worker thread), write, announce."""
        while True:
            shot = await self._queue.get()
            if is_dropped(shot.n, self.cfg.drop_every):
                log.warning("fault: the camera drops shot %d (acknowledged, no photo)", shot.n)
                self._record(shot, None, None)
                continue
            index = self.photo_index
            self.photo_index += 1
            path = await asyncio.to_thread(self._write_photo, shot, index)
            yaw, pitch = G.camera_angles(shot.vehicle_yaw_deg, shot.gimbal)
            q = G.camera_quaternion(shot.vehicle_yaw_deg, shot.gimbal)
            fields = image_captured_fields(
                time_boot_ms=int((time.monotonic() - self._t0) * 1000), lat_deg=shot.lat_deg,
                lon_deg=shot.lon_deg, alt_m=shot.alt_m, rel_alt_m=shot.rel_alt_m, q=q,
                index=index, file_url=path.name, time_utc_us=int(time.time() * 1e6))
            self.captured[index] = fields       # a GCS that lost it asks for it again
            # CameraServer announces it and counts it in its CAMERA_CAPTURE_STATUS
            await cam.announce_photo(self.cam, fields)
            log.info("photo %s (shot %d) at %.7f %.7f %.1f m, yaw %.0f pitch %.0f", path.name,
                     shot.n, shot.lat_deg, shot.lon_deg, shot.alt_m, yaw, pitch)
            self._record(shot, index, path.name)

    def _frame(self) -> LocalFrame:
        origin = self.cfg.scene_origin or self.pose.home or \
            (self.pose.lat_deg, self.pose.lon_deg, self.pose.alt_m - self.pose.rel_alt_m)
        return LocalFrame.from_origin(*origin)

    def _write_photo(self, shot: _Shot, index: int) -> Path:
        frame = self._frame()
        enu = frame.to_enu(shot.lat_deg, shot.lon_deg, shot.alt_m)[0]
        yaw, pitch = G.camera_angles(shot.vehicle_yaw_deg, shot.gimbal)
        pose = cam.PhotoPose(index=index, enu_m=tuple(float(v) for v in enu), yaw_deg=yaw,
                             pitch_deg=pitch)
        rgb, labels = cam.render_photo(self.scene, self.camera, pose)
        xmp = DroneXmp("DJI", gimbal_pitch_deg=pitch, gimbal_yaw_deg=(yaw + 180) % 360 - 180,
                       gimbal_roll_deg=0.0,
                       flight_yaw_deg=(shot.vehicle_yaw_deg + 180) % 360 - 180,
                       relative_alt_m=shot.rel_alt_m, absolute_alt_m=shot.alt_m)
        return write_image(self.cfg.photo_dir, cam.photo_name(index), rgb, pose.enu_m, yaw,
                           pitch, self.camera, frame, labels=labels, xmp=xmp)

    def _record(self, shot: _Shot, index: int | None, name: str | None) -> None:
        if self._log is None:
            return
        yaw, pitch = G.camera_angles(shot.vehicle_yaw_deg, shot.gimbal)
        self._log.write("shot", shot=shot.n, command=SHOT_COMMANDS[shot.command],
                        dropped=index is None, image_index=index, file=name,
                        lat_deg=shot.lat_deg, lon_deg=shot.lon_deg, alt_m=shot.alt_m,
                        rel_alt_m=shot.rel_alt_m, vehicle_yaw_deg=shot.vehicle_yaw_deg,
                        yaw_deg=yaw, pitch_deg=pitch)


async def run_payload(cfg: PayloadConfig) -> None:
    """Both components until cancelled; logs :data:`READY_LINE` once they are up."""
    from ..link import route_mavsdk_logs
    route_mavsdk_logs()
    gimbal = GimbalDevice(cfg)
    camera = Camera(cfg, gimbal)

    async def announce():
        await gimbal.ready.wait()
        await camera.ready.wait()
        log.info("%s: PX4 instance %d (system %d), camera 100 on udp %d, gimbal 154 on udp "
                 "%d%s", READY_LINE, cfg.instance, cfg.system_id, PAYLOAD_PORT + cfg.instance,
                 GIMBAL_PORT + cfg.instance,
                 f", camera FTP on udp {cfg.ftp_port}" if cfg.ftp_port is not None else "")
    async with asyncio.TaskGroup() as tg:
        tg.create_task(gimbal.run())
        tg.create_task(camera.run())
        tg.create_task(announce())


# ------------------------------------------------------------------------- command line
def parse_args(argv=None) -> tuple[PayloadConfig, int]:
    """``python -m gcs.sim.payload`` options → (:class:`PayloadConfig`, log level); a bad value
    is an InputError naming the option."""
    from planning.errors import InputError
    p = argparse.ArgumentParser(prog="python -m gcs.sim.payload", description=__doc__.split(
        "\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--instance", type=int, default=0, help="PX4 SITL instance (ports +I)")
    p.add_argument("--photos", type=Path, default=Path("payload_photos"))
    p.add_argument("--plan", type=Path, help="plan directory: camera, scene and its frame")
    p.add_argument("--scene", help="house | lshape | ground-truth PLY (default: the plan's)")
    p.add_argument("--photo-scale", type=float, default=1.0)
    p.add_argument("--drop-every", type=int, default=0,
                   help="fault: every N-th shot is acknowledged but lost (0: none)")
    p.add_argument("--ftp-port", type=int, help="the camera's own link: MAVLink FTP on this "
                   "udp port (a GCS connects with udpout://127.0.0.1:PORT)")
    p.add_argument("--shot-log", type=Path, help="JSON lines, one per shot")
    p.add_argument("-v", "--verbose", action="store_true")
    a = p.parse_args(argv)
    for name, v, ok, allowed in (
            ("--instance", a.instance, 0 <= a.instance < 40, "0..39"),
            ("--photo-scale", a.photo_scale, math.isfinite(a.photo_scale)
             and 0 < a.photo_scale <= 8, "> 0 and <= 8"),
            ("--drop-every", a.drop_every, a.drop_every >= 0, ">= 0 (0: no fault)"),
            ("--ftp-port", a.ftp_port, a.ftp_port is None or 1 <= a.ftp_port <= 65535,
             "1..65535")):
        if not ok:
            raise InputError(f"{v} out of range; allowed {allowed}", source=name)
    cfg = PayloadConfig(instance=a.instance, photo_dir=a.photos, scene=a.scene,
                        photo_scale=a.photo_scale, drop_every=a.drop_every,
                        ftp_port=a.ftp_port, shot_log=a.shot_log)
    if a.plan is not None:
        from .__main__ import config_from_plan
        from .config import SimConfig
        sim = config_from_plan(a.plan, SimConfig(scene=a.scene))    # one reading of a plan
        cfg = replace(cfg, camera=sim.camera, scene=sim.scene,
                      scene_origin=sim.scene_origin)
    return cfg, (logging.DEBUG if a.verbose else logging.INFO)


def main(argv=None) -> int:
    from .__main__ import run_until_signal
    return run_until_signal(run_payload, *parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
