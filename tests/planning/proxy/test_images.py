"""Photos with pose: JPEG + GPS EXIF + sidecar round trip, and bad photos rejected clearly."""

from __future__ import annotations

import json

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
