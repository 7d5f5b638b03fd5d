"""The simulated vehicle's mission execution: the uploaded items flown one by one, as PX4 does.

Take-off, waypoints with yaw, hold and acceptance radius, speed changes, gimbal pitch/yaw,
single-shot captures, RTL and land; each completed item is reported to the GCS. A capture item
takes a photo: the scene rendered from the vehicle's pose and gimbal angles (:mod:`.camera`),
in a worker thread while the simulated clock waits. The upload itself is
:mod:`.mission_protocol`; the refusals before a flight (fence, ceiling) are in :mod:`.server`.
"""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import replace
from pathlib import Path
from typing import Protocol

from .. import mavlink_ids as mav
from .. import mission_items as M
from . import camera as cam
from . import vehicle as V
from .state import Autopilot, VehicleState

log = logging.getLogger(__name__)

YAW_ACCEPT_DEG = 12.0         # PX4 MIS_YAW_ERR
ALT_ACCEPT_M = 0.8            # PX4 NAV_MC_ALT_RAD
SETTLED_M_S = 0.3             # at rest, for waypoints with a hold


class FlightModes(Protocol):
    """What the mission runner needs of the flight (:class:`.flight.Flight`): the vehicle, the
    voice to the GCS, and the RTL and land modes that an RTL or land item hands over to."""

    v: VehicleState
    ap: Autopilot

    def rtl_step(self, dt: float) -> bool: ...

    def land_step(self, dt: float, xy) -> bool: ...

    async def disarm(self) -> None: ...


class MissionRunner:
    """Steps the current mission item of ``flight``'s vehicle and takes its photos."""

    def __init__(self, flight: FlightModes, scene, camera):
        self.flight = flight
        self.v = flight.v
        self.scene = scene
        self.camera = camera
        self._photo_task: asyncio.Task | None = None

    @property
    def photo_pending(self) -> bool:
        """A capture item's photo is being rendered."""
        return self._photo_task is not None and not self._photo_task.done()

    async def complete_item(self) -> None:
        v = self.v
        v.index += 1
        v.item_started = False
        v.hold_until = None
        await self.flight.ap.report(v.index, v.index - 1)

    async def step(self, dt: float) -> None:
        v, f = self.v, self.flight
        if v.index >= len(v.mission):
            v.s = V.step(v.s, v.s.pos, v.lim, dt)
            return
        it = v.mission[v.index]
        first = not v.item_started
        v.item_started = True
        c = it.command
        if c == M.NAV_TAKEOFF:
            # PX4: the take-off item's altitude, at least MIS_TAKEOFF_ALT
            target = (v.s.x_m, v.s.y_m, max(v.enu_of(it)[2], v.cfg.takeoff_min_m))
            v.s = V.step(v.s, target, v.lim, dt)
            if abs(v.s.z_m - target[2]) < 0.2:
                await self.complete_item()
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
                await self.complete_item()
        elif c == M.NAV_RETURN_TO_LAUNCH:
            if first:
                v.rtl_phase = ""
            if f.rtl_step(dt):
                await self.complete_item()
                await f.ap.status("Mission finished, landed")
                await f.disarm()
        elif c == M.NAV_LAND:
            xy = v.enu_of(it)[:2] if (it.x or it.y) else (v.s.x_m, v.s.y_m)
            if f.land_step(dt, xy):
                await self.complete_item()
                await f.disarm()
        elif c == M.IMAGE_START_CAPTURE:
            v.s = V.step(v.s, v.s.pos, v.lim, dt)
            if first:
                self._photo_task = asyncio.ensure_future(self.shot())
            elif self._photo_task is not None and self._photo_task.done():
                self._photo_task.result()
                self._photo_task = None
                await self.complete_item()
        else:
            if c == M.DO_CHANGE_SPEED and it.param2 > 0:
                v.lim = replace(v.lim, cruise_m_s=min(it.param2, v.lim.max_speed_m_s))
            elif c == M.DO_GIMBAL_MANAGER_PITCHYAW:
                v.gimbal_pitch_deg = max(-90.0, min(30.0, it.param1))
                yaw = it.param2 if math.isfinite(it.param2) else 0.0
                if int(it.x) & mav.GIMBAL_MANAGER_FLAGS_YAW_LOCK:
                    yaw = V.wrap_deg(yaw - v.s.yaw_deg)
                v.gimbal_yaw_rel_deg = yaw
            elif c == M.DO_MOUNT_CONTROL:
                v.gimbal_pitch_deg = max(-90.0, min(30.0, it.param1))
                v.gimbal_yaw_rel_deg = it.param3
            elif c != M.DO_GIMBAL_MANAGER_CONFIGURE:
                await f.ap.status(f"item {it.seq}: command {c} skipped",
                                  "WARNING")
            await self.complete_item()

    async def shot(self) -> Path | None:
        """A capture item: the camera takes a photo and announces it (CAMERA_IMAGE_CAPTURED),
        unless the camera fault drops this shot (``camera_drop_every``: nothing at all)."""
        v = self.v
        v.shots += 1
        n = v.cfg.camera_drop_every
        if n > 0 and v.shots % n == 0:
            log.warning("fault: the camera drops shot %d", v.shots)
            return None
        index = v.photo_index
        lat, lon, alt = v.geodetic()
        path = await self.photo()
        await self.flight.ap.photo_taken(path, index, (lat, lon, alt), v.s.z_m,
                                         (v.s.yaw_deg + v.gimbal_yaw_rel_deg) % 360.0,
                                         v.gimbal_pitch_deg)
        return path

    async def photo(self) -> Path:
        """Take a photo at the current pose; the render runs in a worker thread."""
        v = self.v
        lat, lon, alt = v.geodetic()
        e = v.scene_frame.to_enu(lat, lon, alt)[0]
        pose = cam.PhotoPose(index=v.photo_index, enu_m=(float(e[0]), float(e[1]), float(e[2])),
                             yaw_deg=(v.s.yaw_deg + v.gimbal_yaw_rel_deg) % 360.0,
                             pitch_deg=v.gimbal_pitch_deg)
        v.photo_index += 1
        path = await asyncio.to_thread(cam.take_photo, self.scene, self.camera, pose,
                                       v.scene_frame, Path(v.cfg.photo_dir))
        log.info("photo %s at %.6f %.6f %.1f m, yaw %.0f pitch %.0f", path.name, lat, lon, alt,
                 pose.yaw_deg, pose.pitch_deg)
        return path
