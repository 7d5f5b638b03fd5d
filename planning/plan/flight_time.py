"""Flight-time estimate of a waypoint sequence, as a multicopter autopilot flies it.

One model for the plan's ``metrics.flight_time_s`` (:mod:`planning.pipeline`) and for the
per-sortie estimate that splits a plan by battery (:func:`gcs.mission_items.sortie_time_s`).

A capture waypoint is a stop: the autopilot brakes to rest, holds (``vehicle.hold_s``), takes
the photo and accelerates again. Straight legs at cruise speed alone under-estimate that badly
on a plan of short hops between viewpoints: on PX4 SITL (SIH quad) a 3.7 m leg between two
captures took about 4 s against 1.2 s at 3 m/s, and the House plan flew 19-25 % longer than the
cruise-only estimate (docs/link.md). So each horizontal leg follows a trapezoidal speed profile:
from rest (if its start is a stop) up to cruise, and down to rest (if its end is a stop), at
:data:`EFFECTIVE_ACCEL_M_S2`; a leg too short to reach cruise is a triangle. Legs through
transit waypoints keep their speed (fly-through). A leg's time is the longer of its horizontal
and vertical times (climbs at :data:`VERTICAL_SPEED_M_S`).
"""

from __future__ import annotations

import numpy as np

# Effective horizontal acceleration (m/s²) of a waypoint-to-waypoint leg. Not PX4's MPC_ACC_HOR
# (3 m/s²): its jerk limit (MPC_JERK_AUTO) makes the speed ramp slower on average. 1.6 m/s² is
# what reproduces PX4 SITL's measured waypoint timing (the simulated vehicle uses the same value,
# gcs/sim/vehicle.py).
EFFECTIVE_ACCEL_M_S2 = 1.6
# Vertical speed (m/s) of climbs and descents (PX4 MPC_Z_VEL_MAX_UP is 3 m/s, down 1.5).
VERTICAL_SPEED_M_S = 1.5
# Time for one single-shot capture after the hold (trigger + write), s.
CAPTURE_S = 1.0


def leg_times_s(points_enu: np.ndarray, stops: np.ndarray, speed_m_s: float,
                accel_m_s2: float = EFFECTIVE_ACCEL_M_S2,
                vertical_speed_m_s: float = VERTICAL_SPEED_M_S) -> np.ndarray:
    """(n-1,) seconds for each leg between consecutive ``points_enu`` (n, 3).

    ``stops`` (n,) bool: the vehicle is at rest at that point (captures, take-off, landing).
    """
    p = np.asarray(points_enu, float).reshape(-1, 3)
    stop = np.asarray(stops, bool).reshape(-1)
    if len(p) < 2:
        return np.zeros(0)
    d = np.diff(p, axis=0)
    horiz = np.hypot(d[:, 0], d[:, 1])
    v, a = float(speed_m_s), float(accel_m_s2)
    ramps = stop[:-1].astype(float) + stop[1:].astype(float)     # 0, 1 or 2 ramps per leg
    ramp_d = v * v / (2.0 * a)                                   # distance of one ramp
    # Cruise reached: every ramp costs v/(2a) more than flying its distance at cruise.
    t_cruise = horiz / v + ramps * v / (2.0 * a)
    # Too short to reach cruise: accelerate to the peak speed and (if stopping) brake again.
    short = horiz < ramps * ramp_d
    with np.errstate(invalid="ignore", divide="ignore"):
        t_short = np.where(ramps == 2, 2.0 * np.sqrt(horiz / a), np.sqrt(2.0 * horiz / a))
    t_h = np.where(short, t_short, t_cruise)
    t_v = np.abs(d[:, 2]) / float(vertical_speed_m_s)
    return np.maximum(t_h, t_v)


def flight_time_s(points_enu: np.ndarray, stops: np.ndarray, speed_m_s: float, *,
                  hold_s: float | np.ndarray = 0.0, captures: int = 0) -> float:
    """Seconds to fly ``points_enu`` in order: :func:`leg_times_s`, plus ``hold_s`` at every
    stop (a scalar for each stop, or (n,) per point) and :data:`CAPTURE_S` per capture."""
    stop = np.asarray(stops, bool).reshape(-1)
    holds = (np.asarray(hold_s, float) if np.ndim(hold_s)
             else np.where(stop, float(hold_s), 0.0))
    return float(leg_times_s(points_enu, stop, speed_m_s).sum() + holds.sum()
                 + CAPTURE_S * captures)
