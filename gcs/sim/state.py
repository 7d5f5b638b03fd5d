"""The simulated vehicle's state, and the voice it reports through.

:class:`VehicleState` is the mutable state the simulator's event loop owns (one task writes it:
the physics of :mod:`.flight` and :mod:`.mission`, the MAVLink side of :mod:`.server` and
:mod:`.telemetry` read it); :class:`Autopilot` is what the flight tells the GCS, which the MAVSDK
server components (:mod:`.server`) implement.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

from planning.geodesy import LocalFrame

from .. import mavlink_ids as mav
from .. import mission_items as M
from ..geofence import Fence
from . import vehicle as V
from .config import TAKEOFF_DEFAULT_M, SimConfig


class Autopilot(Protocol):
    """What the flight tells the GCS; the MAVSDK server components say it."""

    async def status(self, text: str, severity: str = "INFO") -> None: ...

    async def announce_mode(self, name: str) -> None: ...

    async def announce_disarmed(self) -> None: ...

    async def report(self, current: int, reached: int | None) -> None:
        """Mission progress: the current item, and the one just reached (None: none)."""

    async def photo_taken(self, path: Path, index: int, geodetic: tuple[float, float, float],
                          rel_alt_m: float, yaw_deg: float, pitch_deg: float) -> None:
        """The camera took photo ``index`` (file ``path``) there: CAMERA_IMAGE_CAPTURED."""


class VehicleState:
    """Mutable flight state owned by the simulator's event loop (one task writes it).

    ``cfg`` is the configuration with PX4's parameters as the GCS last set them.
    """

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
        self.shots = 0                    # capture commands the camera got (taken or not)
        self.sim_time_s = 0.0
        self.rtl_phase = ""               # "" (not started) climb return land
        self.rtl_alt = 0.0                # the RTL altitude, fixed when an RTL starts
        self.takeoff_alt_m = TAKEOFF_DEFAULT_M
        self.gps_ok = True                # False: the GPS receiver has no satellites (fault)
        self.battery_said: set[str] = set()   # battery failsafe levels announced this flight
        self.failsafe_action_at: float | None = None   # sim s: the failsafe's HOLD ends, RTL

    def enu_of(self, it: M.RawItem) -> tuple[float, float, float]:
        """ENU metres of a positional item: relative (and terrain, read as relative as PX4
        does without a terrain estimate) altitudes are above home, the others AMSL."""
        above_home = mav.FRAMES_RELATIVE | {mav.FRAME_GLOBAL_TERRAIN_ALT}
        alt = it.z + self.cfg.home[2] if it.frame in above_home else it.z
        e = self.home.to_enu(it.x / 1e7, it.y / 1e7, alt)[0]
        return float(e[0]), float(e[1]), float(e[2])

    def geodetic(self) -> tuple[float, float, float]:
        lat, lon, alt = self.home.to_geodetic((self.s.x_m, self.s.y_m, self.s.z_m))
        return float(lat[0]), float(lon[0]), float(alt[0])
