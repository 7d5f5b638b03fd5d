"""The simulated vehicle's configuration: one frozen :class:`SimConfig` (``python -m gcs.sim``
builds it from its options, tests build it in code), with PX4's defaults where PX4 has one."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from planning.camera import CameraIntrinsics

from . import vehicle as V

PX4_DEFAULT_HOME = (47.397742, 8.545594, 488.0)
DEFAULT_CAMERA = CameraIntrinsics(22.2, 14.8, 20.0, 750, 500)
TAKEOFF_DEFAULT_M = 2.5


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
    # GPS fault: the receiver loses every satellite this many wall s after the mission start
    # (PX4 SITL: param SIM_GPS_USED 0), for gps_lost_for_s (None: until the simulator stops)
    gps_lost_after_s: float | None = None
    gps_lost_for_s: float | None = None
    # someone else (RC, another GCS) switches the flight mode this many wall s after the start
    mode_change_after_s: float | None = None
    mode_change_to: str = "HOLD"
    # the battery drains no lower than this fraction (PX4 SITL's SIM_BAT_MIN_PCT / 100; 0: empty)
    battery_min: float = 0.0
    reject_uploads: bool = False
    # PX4's BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR as this vehicle has them (fractions;
    # the defaults are gcs.sim.flight's, see there why the critical one is not PX4's 0.07)
    battery_levels: tuple[float, float, float] = (0.25, 0.20, 0.05)
    # camera fault: every N-th shot is lost without a word (no photo, no CAMERA_IMAGE_CAPTURED);
    # 0: none
    camera_drop_every: int = 0
