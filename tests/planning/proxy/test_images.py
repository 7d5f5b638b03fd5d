"""Photos with pose: JPEG + GPS EXIF + sidecar round trip, and bad photos rejected clearly."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import piexif
import pytest
from PIL import Image

from planning.camera import CameraIntrinsics
from planning.errors import InputError
from planning.geodesy import LocalFrame
from planning.proxy import photos as I

from mission_text import mission_toml

CAM = CameraIntrinsics(22.2, 14.6, 30.0, 120, 80)
FRAME = LocalFrame.from_origin(48.148940, 11.567930, 519.0)


def _rgb(seed=0):
    return np.random.default_rng(seed).integers(0, 255, (80, 120, 3), dtype=np.uint8)


def test_round_trip_pose_and_labels(tmp_path):
    labels = np.random.default_rng(1).integers(0, 6, (80, 120)).astype(np.uint8)
    p = I.write_image(tmp_path, "img_0001.jpg", _rgb(), (12.3, -45.6, 70.0), 33.0, -90.0, CAM,
                      FRAME, labels=labels)
    pose = I.read_pose(p, FRAME)
    assert np.allclose(pose.position_enu, (12.3, -45.6, 70.0), atol=0.01)
    assert (pose.yaw_deg, pose.pitch_deg, pose.camera) == (33.0, -90.0, CAM)
    assert I.load_rgb(p).shape == (80, 120, 3)
    assert (I.read_label_image(tmp_path, "img_0001.jpg", (80, 120)) == labels).all()
    side = json.loads(p.with_suffix(".json").read_text())
    assert side["enu_m"] == pytest.approx([12.3, -45.6, 70.0])


def test_exif_gps_is_what_other_readers_see(tmp_path):
    p = I.write_image(tmp_path, "a.jpg", _rgb(), (-250.0, 130.0, 42.5), 0.0, -90.0, CAM, FRAME)
    lat, lon, alt = (float(v[0]) for v in FRAME.to_geodetic(np.array([[-250.0, 130.0, 42.5]])))
    # Decode with PIL (an independent EXIF reader), not our own parser.
    gps = Image.open(p).getexif().get_ifd(0x8825)
    dms = lambda t: float(t[0]) + float(t[1]) / 60 + float(t[2]) / 3600
    assert dms(gps[2]) == pytest.approx(lat, abs=1e-7) and gps[1] == "N"
    assert dms(gps[4]) == pytest.approx(lon, abs=1e-7) and gps[3] == "E"
    assert float(gps[6]) == pytest.approx(alt, abs=0.002)
    # Without the sidecar the position still comes from EXIF; orientation is unknown.
    p.with_suffix(".json").unlink()
    pose = I.read_pose(p, FRAME)
    assert np.allclose(pose.position_enu, (-250.0, 130.0, 42.5), atol=0.01)
    assert pose.yaw_deg is None and pose.camera is None


def test_sidecar_position_when_exif_has_no_gps(tmp_path):
    p = I.write_image(tmp_path, "a.jpg", _rgb(), (5.0, 6.0, 30.0), 90.0, -45.0, CAM, FRAME)
    piexif.remove(str(p))
    assert I.read_gps_exif(p) is None
    assert np.allclose(I.read_pose(p, FRAME).position_enu, (5.0, 6.0, 30.0), atol=0.01)


def test_photo_without_any_gps_names_the_file(tmp_path):
    p = tmp_path / "nogps.jpg"
    Image.fromarray(_rgb()).save(p)
    with pytest.raises(InputError, match=r"nogps\.jpg.*no GPS position"):
        I.read_pose(p, FRAME)


@pytest.mark.parametrize("content", [b"", b"\xff\xd8\xff\xe0 this is not a JPEG"])
def test_empty_or_corrupt_photo_names_the_file(tmp_path, content):
    p = tmp_path / "broken.jpg"
    p.write_bytes(content)
    with pytest.raises(InputError, match=r"broken\.jpg: .*(empty|not a readable image)"):
        I.load_rgb(p)


def test_truncated_jpeg_is_rejected(tmp_path):
    p = I.write_image(tmp_path, "t.jpg", _rgb(), (0, 0, 50.0), 0.0, -90.0, CAM, FRAME)
    p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2])
    with pytest.raises(InputError, match=r"t\.jpg"):
        I.load_rgb(p)


def test_folder_errors(tmp_path):
    with pytest.raises(InputError, match="no JPEG images"):
        I.list_images(tmp_path)
    with pytest.raises(InputError, match="folder not found"):
        I.list_images(tmp_path / "missing")
    I.write_image(tmp_path, "b.jpg", _rgb(), (0, 0, 50.0), 0.0, -90.0, CAM, FRAME)
    I.write_image(tmp_path, "a.jpg", _rgb(), (0, 0, 50.0), 0.0, -90.0, CAM, FRAME)
    assert [p.name for p in I.list_images(tmp_path)] == ["a.jpg", "b.jpg"]
    with pytest.raises(InputError, match=r"labels/a\.png.*render-exploration"):
        I.read_label_image(tmp_path, "a.jpg", (80, 120))


def test_bad_sidecar_is_named(tmp_path):
    p = I.write_image(tmp_path, "a.jpg", _rgb(), (0, 0, 50.0), 0.0, -90.0, CAM, FRAME)
    p.with_suffix(".json").write_text("{not json")
    with pytest.raises(InputError, match=r"a\.json: unreadable pose sidecar"):
        I.read_pose(p, FRAME)


def test_render_exploration_swaps_the_folder_whole(tmp_path, monkeypatch):
    from simworld import exploration_photos
    from planning.config import load_mission
    from planning.plan.exploration import exploration_plan

    m = tmp_path / "m.toml"
    m.write_text(mission_toml(proxy="p.ply", camera={"image_width_px": 150,
                                                     "image_height_px": 100}))
    mission = load_mission(m)
    plan = exploration_plan(mission, (-10, -10), (10, 10), 40.0)
    out = tmp_path / "photos"
    n = exploration_photos.render_exploration(mission, plan, out, "house")
    assert n == plan["metrics"]["images"]
    assert len(list(out.glob("*.jpg"))) == n == len(list((out / "labels").glob("*.png")))
    before = sorted(p.name for p in out.rglob("*"))
    # A failure half-way leaves the previous folder as it was and no temporary folder behind.
    calls = {"n": 0}
    real = I.write_image

    def flaky(*a, **k):
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("disk full")
        return real(*a, **k)

    monkeypatch.setattr(I, "write_image", flaky)
    with pytest.raises(OSError):
        exploration_photos.render_exploration(mission, plan, out, "house")
    assert sorted(p.name for p in out.rglob("*")) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.toml", "photos"]


# --- what real drones write --------------------------------------------------------------------
REAL = Path(__file__).resolve().parents[4] / "shared" / "data" / "real-drone" / "brighton_beach"

DJI_ATTRIBUTES = b"""<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF
 xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#"><rdf:Description rdf:about=""
 xmlns:drone-dji="http://www.dji.com/drone-dji/1.0/" drone-dji:GimbalPitchDegree="-62.30"
 drone-dji:GimbalYawDegree="-131.40" drone-dji:GimbalRollDegree="+0.00"
 drone-dji:FlightYawDegree="-130.10" drone-dji:RelativeAltitude="+39.80"
 drone-dji:AbsoluteAltitude="+198.31"/></rdf:RDF></x:xmpmeta>"""
PARROT_ELEMENTS = b"""<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF
 xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#"><rdf:Description rdf:about=""
 xmlns:drone-parrot="http://www.parrot.com/drone-parrot/1.0/">
 <drone-parrot:CameraPitchDegree>-90.0</drone-parrot:CameraPitchDegree>
 <drone-parrot:CameraYawDegree>12.5</drone-parrot:CameraYawDegree>
 <drone-parrot:CameraRollDegree>nan</drone-parrot:CameraRollDegree>
 </rdf:Description></rdf:RDF></x:xmpmeta>"""


def _photo_with_xmp(tmp_path, name, xmp: bytes, *, sidecar=False):
    p = I.write_image(tmp_path, name, _rgb(), (5.0, 6.0, 40.0), 90.0, -45.0, CAM, FRAME)
    if not sidecar:
        p.with_suffix(".json").unlink()
    exif = piexif.load(str(p))
    Image.open(p).save(p, format="JPEG", exif=piexif.dump(exif), xmp=xmp)
    return p


def test_gimbal_attitude_from_dji_and_parrot_xmp(tmp_path):
    dji = I.read_drone_xmp(_photo_with_xmp(tmp_path, "dji.jpg", DJI_ATTRIBUTES))
    assert (dji.vendor, dji.gimbal_pitch_deg, dji.gimbal_yaw_deg, dji.flight_yaw_deg,
            dji.relative_alt_m, dji.absolute_alt_m) == ("DJI", -62.3, -131.4, -130.1, 39.8,
                                                          198.31)
    p = _photo_with_xmp(tmp_path, "parrot.jpg", PARROT_ELEMENTS)
    parrot = I.read_drone_xmp(p)
    assert (parrot.vendor, parrot.gimbal_pitch_deg, parrot.gimbal_yaw_deg) == ("Parrot", -90.0,
                                                                                12.5)
    assert parrot.gimbal_roll_deg is None and parrot.relative_alt_m is None   # nan, absent
    pose = I.read_pose(tmp_path / "dji.jpg", FRAME)
    assert (pose.yaw_deg, pose.pitch_deg, pose.attitude_from) == (pytest.approx(228.6), -62.3,
                                                                  "xmp")
    # Our own sidecar (the exact pose the simulator flew) wins over the gimbal's XMP.
    p = _photo_with_xmp(tmp_path, "both.jpg", DJI_ATTRIBUTES, sidecar=True)
    pose = I.read_pose(p, FRAME)
    assert (pose.yaw_deg, pose.pitch_deg, pose.attitude_from) == (90.0, -45.0, "sidecar")


def test_photos_without_a_readable_drone_xmp_have_no_attitude(tmp_path):
    broken = DJI_ATTRIBUTES.replace(b"/></rdf:RDF>", b"></rdf:RDF>")          # not well-formed
    other = DJI_ATTRIBUTES.replace(b"www.dji.com/drone-dji", b"example.com/other")
    for name, xmp in (("broken.jpg", broken), ("other.jpg", other)):
        p = _photo_with_xmp(tmp_path, name, xmp)
        assert I.read_drone_xmp(p) is None
        assert I.read_pose(p, FRAME).attitude_from is None
    p = I.write_image(tmp_path, "plain.jpg", _rgb(), (5.0, 6.0, 40.0), 90.0, -45.0, CAM, FRAME)
    assert I.read_drone_xmp(p) is None


def test_written_drone_xmp_reads_back_and_gives_the_attitude_without_a_sidecar(tmp_path):
    """write_image(xmp=...) puts DJI's packet into the JPEG (the simulated camera on PX4 SITL
    writes it); our reader takes it back, and without the sidecar the pose comes from it."""
    xmp = I.DroneXmp("DJI", gimbal_pitch_deg=-30.0, gimbal_yaw_deg=-170.5, gimbal_roll_deg=0.0,
                     flight_yaw_deg=-170.5, relative_alt_m=8.07, absolute_alt_m=496.15)
    p = I.write_image(tmp_path, "x.jpg", _rgb(), (5.0, 6.0, 40.0), 189.5, -30.0, CAM, FRAME,
                      xmp=xmp)
    assert I.read_drone_xmp(p) == xmp
    assert b'drone-dji:GimbalPitchDegree="-30.00"' in p.read_bytes()
    p.with_suffix(".json").unlink()
    pose = I.read_pose(p, FRAME)
    assert (pose.yaw_deg, pose.pitch_deg, pose.attitude_from) == (189.5, -30.0, "xmp")
    parrot = I.DroneXmp("Parrot", gimbal_pitch_deg=-90.0, gimbal_yaw_deg=12.5)
    q = I.write_image(tmp_path, "y.jpg", _rgb(), (5.0, 6.0, 40.0), 12.5, -90.0, CAM, FRAME,
                      xmp=parrot)
    assert I.read_drone_xmp(q) == parrot
    with pytest.raises(ValueError, match="allowed: DJI, Parrot"):
        I.drone_xmp_bytes(I.DroneXmp("Skydio"))


def test_a_photo_from_another_camera_is_named_beside_the_mission_camera(tmp_path):
    p = I.write_image(tmp_path, "a.jpg", _rgb(), (5.0, 6.0, 40.0), 0.0, -90.0, CAM, FRAME)
    I.check_camera(p, (80, 120, 3), CAM, "m.toml")                       # the same camera
    wide = CameraIntrinsics(22.2, 14.6, 24.0, 120, 80)
    with pytest.raises(InputError, match=r"a\.jpg: photo was taken at focal length 30 mm .*"
                                         r"the mission camera is 24 mm, 120 x 80 px "
                                         r"\(\[camera\] in m\.toml\)"):
        I.check_camera(p, (80, 120, 3), wide, "m.toml")
    wider_frame = CameraIntrinsics(22.2, 12.5, 30.0, 120, 68)             # 16:9 against 3:2
    with pytest.raises(InputError, match=r"photo is 120 x 80 px .*mission camera is 30 mm, "
                                         r"120 x 68 px"):
        I.check_camera(p, (80, 120, 3), wider_frame, "m.toml")


@pytest.mark.data
def test_real_dji_photos_give_camera_attitude_and_altitudes():
    images = REAL / "images"
    if not images.is_dir():
        pytest.skip(f"real drone photos not present ({images})")
    paths = I.list_images(images)
    cams = {I.read_exif_camera(p) for p in paths}
    assert cams == {I.ExifCamera("DJI", "FC300S", 3.61, 4000, 2250)}
    xmps = [I.read_drone_xmp(p) for p in paths]
    assert all(x.vendor == "DJI" for x in xmps)
    # Nadir photos 40 m above take-off, on lines flown both ways (gimbal yaw ~45 and ~-132).
    assert all(-90.0 <= x.gimbal_pitch_deg <= -89.8 for x in xmps)
    assert all(abs(x.relative_alt_m - 40.0) < 0.5 for x in xmps)
    yaws = np.array([x.gimbal_yaw_deg % 360 for x in xmps])
    assert ((np.abs(yaws - 45) < 10) | (np.abs(yaws - 225) < 10)).all()
    assert (np.abs(yaws - 45) < 10).sum() >= 6 and (np.abs(yaws - 225) < 10).sum() >= 4
    frame = LocalFrame.from_origin(46.8423, -91.9945, 158.5)
    pose = I.read_pose(paths[0], frame)
    assert pose.attitude_from == "xmp" and pose.pitch_deg == pytest.approx(-89.9)
