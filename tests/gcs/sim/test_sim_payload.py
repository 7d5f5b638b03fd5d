"""The simulated camera and gimbal on PX4 SITL, pure parts: gimbal attitude, camera attitude in
NED, the shot rules and CAMERA_IMAGE_CAPTURED's fields (gcs.sim.gimbal, gcs.sim.payload)."""

import math

import pytest
from typer.testing import CliRunner

from gcs import mavlink_ids as mav
from gcs.cli import app
from gcs.sim import gimbal as G
from gcs.sim import payload as P
from gcs.sim.camera import attitude_quaternion
from planning.errors import InputError


def _rotate(q, v):
    """v (3,) rotated by the unit quaternion q (w, x, y, z): q ⊗ (0, v) ⊗ q*."""
    w, x, y, z = q
    return G.multiply(G.multiply(q, (0.0, *v)), (w, -x, -y, -z))[1:]


def _close(a, b, tol=1e-9):
    return all(abs(p - q) < tol for p, q in zip(a, b))


@pytest.mark.parametrize("yaw, pitch", [(0, 0), (90, -30), (359, -89.5), (200, 30), (45, -90),
                                        (300, -90)])
def test_euler_angles_come_back_from_the_quaternion(yaw, pitch):
    got = G.euler_deg(attitude_quaternion(yaw, pitch))
    assert got[1] == pytest.approx(pitch, abs=1e-6)
    assert (got[0] - yaw + 180) % 360 - 180 == pytest.approx(0, abs=1e-6)   # nadir included
    assert got[2] == pytest.approx(0, abs=1e-6)


def test_what_px4_sent_reads_as_the_missions_pitch():
    # GIMBAL_DEVICE_SET_ATTITUDE seen from PX4's gimbal manager for a -30° PITCHYAW item
    yaw, pitch, roll = G.euler_deg((0.9659258127212524, 0.0, -0.258819043636322, 0.0))
    assert (yaw, pitch, roll) == (pytest.approx(0), pytest.approx(-30, abs=1e-5),
                                  pytest.approx(0))
    assert G.euler_deg((math.nan,) * 4) is None and G.euler_deg((0, 0, 0, 0)) is None


def test_camera_looks_along_the_vehicle_heading_plus_gimbal_yaw_in_the_vehicle_frame():
    # heading east, gimbal 30° down, 0 yaw (follow): optical axis east and down in NED
    q = G.camera_quaternion(90.0, G.GimbalAttitude(-30.0, 0.0))
    assert _close(_rotate(q, (1, 0, 0)), (0, math.cos(math.radians(30)), 0.5))
    assert _close(q, attitude_quaternion(90.0, -30.0))
    # gimbal yawed 45° right of the nose: camera at 135°
    assert G.camera_angles(90.0, G.GimbalAttitude(-10.0, 45.0)) == \
        (pytest.approx(135.0), pytest.approx(-10.0))
    # the airframe's own roll and pitch never enter (a stabilised gimbal): only its heading does
    assert G.camera_angles(350.0, G.GimbalAttitude(-90.0, 20.0))[0] == pytest.approx(10.0)


def test_an_earth_frame_gimbal_ignores_the_vehicle_heading():
    g = G.GimbalAttitude(-45.0, -90.0, earth_frame=True)
    assert G.camera_angles(123.0, g) == (pytest.approx(270.0), pytest.approx(-45.0))
    assert g.status_flags & mav.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
    assert G.GimbalAttitude().status_flags & mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME


def test_a_demand_is_held_to_the_gimbals_range_and_nan_leaves_it_where_it_is():
    now = G.GimbalAttitude(-20.0, 0.0)
    assert G.commanded((math.nan,) * 4, 12, now) is now
    assert G.commanded(attitude_quaternion(0, -89.99), 0, now).pitch_deg == \
        pytest.approx(-89.99, abs=1e-4)
    assert G.commanded(attitude_quaternion(0, 60.0), 0, now).pitch_deg == G.PITCH_MAX_DEG
    # past nadir (pitch -100 at yaw 0) is the same look as yaw 180, pitch -80 (roll dropped)
    back = G.multiply(attitude_quaternion(0, -90), attitude_quaternion(0, -10))
    over = G.commanded(back, 0, now)
    assert (over.yaw_deg % 360, over.pitch_deg) == (pytest.approx(180), pytest.approx(-80))
    locked = G.commanded(attitude_quaternion(200.0, -30.0), mav.GIMBAL_DEVICE_FLAGS_YAW_LOCK, now)
    assert (locked.yaw_deg, locked.earth_frame) == (pytest.approx(-160.0), True)
    follow = G.commanded(attitude_quaternion(10.0, -30.0),
                         mav.GIMBAL_DEVICE_FLAGS_YAW_LOCK
                         | mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME, now)
    assert not follow.earth_frame                   # the explicit frame flag wins


def test_the_gimbal_turns_at_its_rate_the_short_way_round():
    a, b = G.GimbalAttitude(0.0, 170.0), G.GimbalAttitude(-60.0, -170.0)
    mid = G.slew(a, b, 0.1, rate_deg_s=100.0)
    assert (mid.pitch_deg, mid.yaw_deg) == (pytest.approx(-10.0), pytest.approx(-180.0))
    assert G.slew(a, b, 1.0, rate_deg_s=100.0) == b          # there, exactly
    assert G.slew(a, b, 0.0) == a
    assert G.slew(a, G.GimbalAttitude(0, 0, earth_frame=True), 0.0).earth_frame


def test_shot_commands_and_the_fault():
    assert P.shot_request(mav.DO_DIGICAM_CONTROL, {"param5": 1.0}) == P.SINGLE     # PX4's
    assert P.shot_request(mav.DO_DIGICAM_CONTROL, {"param5": 0.0}) == P.NO_SHOT
    assert P.shot_request(mav.IMAGE_START_CAPTURE, {"param3": 1.0}) == P.SINGLE
    assert P.shot_request(mav.IMAGE_START_CAPTURE, {"param2": 2.0, "param3": 0}) == P.INTERVAL
    assert [n for n in range(1, 10) if P.is_dropped(n, 3)] == [3, 6, 9]
    assert not any(P.is_dropped(n, 0) for n in range(1, 10))


def test_image_captured_fields_in_mavlink_units():
    q = attitude_quaternion(90.0, -30.0)
    f = P.image_captured_fields(time_boot_ms=1234, lat_deg=47.3978341, lon_deg=8.5456009,
                                alt_m=496.109, rel_alt_m=8.065, q=q, index=4,
                                file_url="IMG_00004.jpg", time_utc_us=1_700_000_000_000_000)
    assert (f["lat"], f["lon"], f["alt"], f["relative_alt"]) == (473978341, 85456009, 496109,
                                                                8065)
    assert (f["image_index"], f["capture_result"], f["camera_id"]) == (4, 1, 0)
    assert f["q"] == pytest.approx(list(q)) and f["file_url"] == "IMG_00004.jpg"


def test_bad_payload_options_are_one_line(tmp_path):
    with pytest.raises(InputError, match="--drop-every"):
        P.parse_args(["--drop-every", "-1"])
    with pytest.raises(InputError, match="--instance"):
        P.parse_args(["--instance", "40"])
    cfg, _ = P.parse_args(["--instance", "3", "--photos", str(tmp_path), "--drop-every", "3"])
    assert (cfg.system_id, cfg.drop_every, cfg.ftp_port) == (4, 3, None)
    r = CliRunner().invoke(app, ["sim", "--payload-for", "45"])
    assert r.exit_code == 2 and "--instance" in r.output
    r = CliRunner().invoke(app, ["sitl", "--payload", "--drop-every", "-1", "--home",
                                 "47.4,8.5,488"])
    assert r.exit_code == 2 and "--drop-every" in r.output
