"""Where the simulated camera looks: the gimbal's attitude and the camera's attitude in NED.

MAVLink's gimbal protocol v2 (GIMBAL_DEVICE_SET_ATTITUDE, GIMBAL_DEVICE_ATTITUDE_STATUS) gives
the gimbal's attitude as a quaternion (w, x, y, z) whose reference frame depends on the flags:
NED turned to the vehicle's heading ("vehicle frame", yaw follows the vehicle: the default and
what PX4's gimbal manager sends for a mission's DO_GIMBAL_MANAGER_PITCHYAW), or NED itself
("earth frame", yaw locked to north: ``YAW_LOCK`` or ``YAW_IN_EARTH_FRAME``). Roll and pitch
are against the horizon in both: the gimbal is stabilised, the airframe's roll and pitch do
not reach the camera. Hence (MAVLink: ``q_earth = q_delta_yaw * q_vehicle``)

    q_camera_ned = q_z(vehicle yaw) ⊗ q_gimbal      (vehicle frame)
    q_camera_ned = q_gimbal                         (earth frame)

Angles are Z-Y-X Tait-Bryan in degrees, the project's convention and MAVLink's: yaw clockwise
from north, pitch 0 horizontal and -90 nadir (the camera's x axis is its optical axis). The
gimbal here has pitch and yaw axes (pitch :data:`PITCH_MIN_DEG` .. :data:`PITCH_MAX_DEG`) and
no roll axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .. import mavlink_ids as mav
from .camera import attitude_quaternion

PITCH_MIN_DEG = -90.0            # straight down
PITCH_MAX_DEG = 30.0             # above the horizon, as a drone gimbal's mechanical stop
# How fast the gimbal turns (wall clock, a drone gimbal's order of speed). PX4 sends a mission's
# next gimbal item right after a shot; a gimbal that jumped there could be seen by a shot whose
# command was handled a millisecond later, one that turns is still (within 0.1°) where it was.
SLEW_DEG_S = 120.0
# |sin pitch| beyond this is gimbal lock: only yaw + roll is defined there (roll taken as 0).
_LOCK_SIN = 1.0 - 1e-9

Quaternion = tuple[float, float, float, float]      # (w, x, y, z)


def multiply(a: Quaternion, b: Quaternion) -> Quaternion:
    """Hamilton product a ⊗ b (apply b first, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def euler_deg(q: Quaternion) -> tuple[float, float, float] | None:
    """(yaw_deg in [0, 360), pitch_deg, roll_deg) of a rotation; None for a quaternion that
    holds NaN or is zero (PX4 sends NaN for "no attitude demanded")."""
    if not all(math.isfinite(v) for v in q):
        return None
    n = math.sqrt(sum(v * v for v in q))
    if n < 1e-9:
        return None
    w, x, y, z = (v / n for v in q)
    s = max(-1.0, min(1.0, 2.0 * (w * y - x * z)))
    pitch = math.asin(s)
    if abs(s) > _LOCK_SIN:          # looking straight up or down: roll 0, all turn is yaw
        roll, yaw = 0.0, 2.0 * math.atan2(z, w)
    else:
        roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return math.degrees(yaw) % 360.0, math.degrees(pitch), math.degrees(roll)


def _wrap180(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


@dataclass(frozen=True)
class GimbalAttitude:
    """The gimbal's attitude: pitch against the horizon, yaw against the vehicle's heading
    (``earth_frame`` False) or north (True), degrees; no roll axis."""

    pitch_deg: float = 0.0
    yaw_deg: float = 0.0            # [-180, 180)
    earth_frame: bool = False

    @property
    def quaternion(self) -> Quaternion:
        """(w, x, y, z) in its own frame (GIMBAL_DEVICE_ATTITUDE_STATUS ``q``)."""
        return attitude_quaternion(self.yaw_deg, self.pitch_deg)

    @property
    def status_flags(self) -> int:
        """GIMBAL_DEVICE_FLAGS for GIMBAL_DEVICE_ATTITUDE_STATUS: roll and pitch held to the
        horizon, and the frame its yaw is in."""
        frame = (mav.GIMBAL_DEVICE_FLAGS_YAW_LOCK | mav.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
                 if self.earth_frame else mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME)
        return mav.GIMBAL_DEVICE_FLAGS_ROLL_LOCK | mav.GIMBAL_DEVICE_FLAGS_PITCH_LOCK | frame


def commanded(q: Quaternion, flags: int, current: GimbalAttitude) -> GimbalAttitude:
    """The attitude the gimbal takes for GIMBAL_DEVICE_SET_ATTITUDE (``q``, ``flags``): pitch
    clamped to the mechanical range, roll dropped (no roll axis). A NaN ``q`` (PX4's "no
    demand", sent before a mission gives one) leaves the gimbal where it is."""
    e = euler_deg(q)
    if e is None:
        return current
    yaw, pitch, _roll = e
    earth = bool(flags & (mav.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
                          | mav.GIMBAL_DEVICE_FLAGS_YAW_LOCK)) and \
        not flags & mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
    return GimbalAttitude(max(PITCH_MIN_DEG, min(PITCH_MAX_DEG, pitch)), _wrap180(yaw), earth)


def slew(start: GimbalAttitude, target: GimbalAttitude, dt_s: float,
         rate_deg_s: float = SLEW_DEG_S) -> GimbalAttitude:
    """Where the gimbal is ``dt_s`` after it set out from ``start`` for ``target``: each axis
    turns at ``rate_deg_s`` (yaw the short way round). A change of yaw frame is taken at once
    (turning between frames would need the vehicle's heading)."""
    step = max(0.0, rate_deg_s * dt_s)
    d_pitch = target.pitch_deg - start.pitch_deg
    d_yaw = _wrap180(target.yaw_deg - start.yaw_deg)
    if start.earth_frame != target.earth_frame or (abs(d_pitch) <= step and abs(d_yaw) <= step):
        return target
    return GimbalAttitude(start.pitch_deg + max(-step, min(step, d_pitch)),
                          _wrap180(start.yaw_deg + max(-step, min(step, d_yaw))),
                          target.earth_frame)


def camera_quaternion(vehicle_yaw_deg: float, gimbal: GimbalAttitude) -> Quaternion:
    """The camera's attitude in NED (CAMERA_IMAGE_CAPTURED ``q``, w x y z) on a stabilised
    gimbal: see the module docstring."""
    if gimbal.earth_frame:
        return gimbal.quaternion
    return multiply(attitude_quaternion(vehicle_yaw_deg, 0.0), gimbal.quaternion)


def camera_angles(vehicle_yaw_deg: float, gimbal: GimbalAttitude) -> tuple[float, float]:
    """(yaw_deg in [0, 360), pitch_deg) of the camera in NED, as a photo's pose has them."""
    yaw, pitch, _roll = euler_deg(camera_quaternion(vehicle_yaw_deg, gimbal))
    return yaw, pitch
