"""Multicopter point-mass kinematics for the simulated vehicle. Pure.

Position in ENU metres relative to home (x east, y north, z up). Horizontal and vertical motion
are limited separately, as a multicopter's position controller does (PX4 MPC_XY_VEL_MAX,
MPC_Z_VEL_MAX_UP/DN, MPC_ACC_HOR): the commanded velocity points at the target with the cruise
speed, reduced near the target to sqrt(2·a·d) so the vehicle brakes in time, and the velocity
changes by at most ``accel_m_s2 · dt`` per step.

The default acceleration is not PX4's MPC_ACC_HOR (3 m/s²) but what reproduces PX4's flight
times: PX4 also limits the jerk (MPC_JERK_AUTO 4 m/s³), and on the 3–5 m legs between
viewpoints, where the vehicle stops for every photo, that makes a rest-to-rest leg take
(32·d/j)^(1/3) ≈ 3.1 s for 3.7 m. A point mass does the same leg in that time at about
1.6 m/s²; at 3 m/s² it flew the House in 217 s of simulated time where PX4 took 358 s
(tools/bench_link.py). Heading turns toward a commanded yaw at
``yaw_rate_deg_s``. The battery drains linearly with time in the air.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

# Physics step (s of simulated time); the simulator sub-steps a tick at any speed factor.
DT_S = 0.05


@dataclass(frozen=True)
class Limits:
    cruise_m_s: float = 5.0
    max_speed_m_s: float = 12.0           # PX4 MPC_XY_VEL_MAX
    accel_m_s2: float = 1.6               # PX4's jerk-limited legs, see the module docstring
    climb_m_s: float = 3.0
    descent_m_s: float = 1.5
    land_m_s: float = 0.7
    yaw_rate_deg_s: float = 60.0          # PX4 MPC_YAWRAUTO_MAX
    # Seconds in the air from a full to an empty battery.
    battery_endurance_s: float = 1500.0


@dataclass(frozen=True)
class State:
    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    vz_m_s: float = 0.0
    yaw_deg: float = 0.0
    battery: float = 1.0          # fraction 0..1
    in_air: bool = False

    @property
    def pos(self) -> tuple[float, float, float]:
        return (self.x_m, self.y_m, self.z_m)

    @property
    def ground_speed_m_s(self) -> float:
        return math.hypot(self.vx_m_s, self.vy_m_s)


def _toward(v: float, v_des: float, dv_max: float) -> float:
    return v + max(-dv_max, min(dv_max, v_des - v))


def wrap_deg(a: float) -> float:
    """Angle in (-180, 180]."""
    a = math.fmod(a + 180.0, 360.0)
    return a + 180.0 if a <= 0 else a - 180.0


def step(s: State, target: tuple[float, float, float], lim: Limits, dt: float = DT_S,
         yaw_deg: float | None = None, vz_max_m_s: float | None = None) -> State:
    """Advance ``dt`` seconds toward ``target`` (ENU m); ``yaw_deg`` None keeps the heading."""
    dx, dy, dz = target[0] - s.x_m, target[1] - s.y_m, target[2] - s.z_m
    dh = math.hypot(dx, dy)
    a = lim.accel_m_s2
    v_h = min(lim.cruise_m_s, lim.max_speed_m_s, math.sqrt(2 * a * 0.8 * dh))
    vxd, vyd = (v_h * dx / dh, v_h * dy / dh) if dh > 1e-6 else (0.0, 0.0)
    vz_lim = (lim.climb_m_s if dz > 0 else lim.descent_m_s) if vz_max_m_s is None else vz_max_m_s
    vzd = math.copysign(min(vz_lim, math.sqrt(2 * a * 0.8 * abs(dz))), dz)
    # Scale the horizontal velocity change to the acceleration limit as one vector.
    ddx, ddy = vxd - s.vx_m_s, vyd - s.vy_m_s
    dn = math.hypot(ddx, ddy)
    k = min(1.0, a * dt / dn) if dn > 0 else 0.0
    vx, vy = s.vx_m_s + k * ddx, s.vy_m_s + k * ddy
    vz = _toward(s.vz_m_s, vzd, a * dt)
    x, y, z = s.x_m + vx * dt, s.y_m + vy * dt, s.z_m + vz * dt
    # No overshoot through the target (the discrete brake is not exact): a step that ends
    # beyond it ends on it, at rest along that axis.
    if dh > 1e-9 and (target[0] - x) * dx + (target[1] - y) * dy < 0:
        x, y, vx, vy = target[0], target[1], 0.0, 0.0
    if (target[2] - z) * dz < 0:
        z, vz = target[2], 0.0
    yaw = s.yaw_deg
    if yaw_deg is not None:
        err = wrap_deg(yaw_deg - s.yaw_deg)
        turn = max(-lim.yaw_rate_deg_s * dt, min(lim.yaw_rate_deg_s * dt, err))
        yaw = (s.yaw_deg + turn) % 360.0
    in_air = s.in_air or z > 0.05
    if z <= 0.0 and vz <= 0.0:          # on the ground
        z, vz = 0.0, 0.0
    battery = max(0.0, s.battery - dt / lim.battery_endurance_s) if in_air else s.battery
    return State(x, y, z, vx, vy, vz, yaw, battery, in_air)


def landed(s: State) -> State:
    """Touch-down: motionless on the ground."""
    return replace(s, z_m=0.0, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.0, in_air=False)


def distance_m(s: State, target: tuple[float, float, float]) -> float:
    return math.dist(s.pos, target)
