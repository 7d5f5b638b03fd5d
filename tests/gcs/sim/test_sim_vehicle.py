"""Simulated multicopter kinematics (pure)."""

import math

import pytest

from gcs.sim import vehicle as V


def fly_to(s, target, lim, yaw=None, t_max=200.0):
    t, vmax = 0.0, 0.0
    while V.distance_m(s, target) > 0.05 and t < t_max:
        s = V.step(s, target, lim, yaw_deg=yaw)
        t += V.DT_S
        vmax = max(vmax, s.ground_speed_m_s)
    return s, t, vmax


def test_reaches_target_within_speed_limit_and_near_ideal_time():
    lim = V.Limits(cruise_m_s=5.0, accel_m_s2=3.0)
    s, t, vmax = fly_to(V.State(z_m=10.0, in_air=True), (100.0, 0.0, 10.0), lim)
    assert V.distance_m(s, (100.0, 0.0, 10.0)) <= 0.05
    assert vmax <= 5.0 + 1e-9
    # trapezoid: 100 m at 5 m/s + accel/brake phases ≈ 20 s + 5/3 s; braking margin adds a bit
    assert 21.0 <= t <= 26.0


def test_vertical_limits_and_ground():
    lim = V.Limits(climb_m_s=3.0, descent_m_s=1.5)
    s = V.State()
    zs = []
    for _ in range(200):
        s = V.step(s, (0, 0, 20.0), lim)
        zs.append(s.vz_m_s)
    assert max(zs) <= 3.0 + 1e-9 and s.in_air
    for _ in range(2000):
        s = V.step(s, (0, 0, -5.0), lim)
        assert s.vz_m_s >= -1.5 - 1e-9
    assert s.z_m == 0.0 and s.vz_m_s == 0.0


def test_no_overshoot_and_heading_turns_at_rate():
    lim = V.Limits(cruise_m_s=12.0, accel_m_s2=8.0, yaw_rate_deg_s=90.0)
    s = V.State(z_m=5, in_air=True)
    target = (3.0, 4.0, 5.0)
    for _ in range(400):
        s = V.step(s, target, lim, yaw_deg=180.0)
        assert s.x_m <= 3.0 + 1e-6 and s.y_m <= 4.0 + 1e-6
    assert s.yaw_deg == pytest.approx(180.0)
    s = V.step(V.State(yaw_deg=350.0), (0, 0, 0), lim, dt=0.1, yaw_deg=10.0)
    assert s.yaw_deg == pytest.approx(359.0)       # the short way round, 9° per 0.1 s


def test_battery_drains_only_in_the_air():
    lim = V.Limits(battery_endurance_s=100.0)
    s = V.State()
    s = V.step(s, (0, 0, 0), lim, dt=10.0)
    assert s.battery == 1.0
    s = V.State(z_m=10.0, in_air=True)
    for _ in range(200):                      # 10 s
        s = V.step(s, (0, 0, 10.0), lim)
    assert s.battery == pytest.approx(0.9, abs=1e-6)


def test_wrap():
    assert V.wrap_deg(190.0) == pytest.approx(-170.0)
    assert V.wrap_deg(-180.0) == pytest.approx(180.0)
    assert math.isclose(V.wrap_deg(360.0), 0.0, abs_tol=1e-12)
