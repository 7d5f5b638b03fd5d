"""Proxy from photos: rendered House exploration → pycolmap SfM → ENU height field → labels.

One module-scoped run (8 photos of a 30 x 30 m block at 60 m) feeds the accuracy, coverage and
label tests; bad inputs go through the real `gcs proxy` command.
"""

from __future__ import annotations

import re
import shutil

import numpy as np
import piexif
import pytest
from PIL import Image

from planning import labels as L
from planning.config import load_mission
from planning.plan.exploration import default_area, exploration_plan
from planning.geodesy import LocalFrame
from planning.proxy.photos import write_image
from planning.proxy.model import ProxyModel
from simworld.render import renderer_for
from simworld.synthetic import build_scene
from planning.semantics.voting import agreement

from mission_text import mission_toml

VEHICLE = {"home_enu_m": [-13.0, -7.0, 0.0], "max_altitude_m": 60.0}
MISSION = mission_toml(vehicle=VEHICLE)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from planning.semantics.from_photos import build_proxy, write_proxy
    from simworld.exploration_photos import render_exploration

    d = tmp_path_factory.mktemp("sfm")
    (d / "m.toml").write_text(MISSION)
    m = load_mission(d / "m.toml")
    plan = exploration_plan(m, *default_area(m, half_size_m=15.0))
    n = render_exploration(m, plan, d / "imgs", "house")
    res = build_proxy(d / "imgs", m, labels_from_render=True)
    write_proxy(res, d / "proxy.ply")
    return {"dir": d, "mission": m, "n": n, "res": res, "scene": build_scene("house")}


def test_all_photos_register_at_their_gps_positions(run):
    f = run["res"].figures
    assert run["n"] == 8 and f["registered"] == 8
    assert f["registration_rms_m"] < 0.1


def test_proxy_lies_on_the_ground_truth_surface(run):
    p = run["res"].proxy
    dist, _ = renderer_for(run["scene"]).closest(p.points_enu)
    assert len(p.points_enu) > 2000
    assert np.median(dist) < 0.15
    assert np.percentile(dist, 90) < 0.30


def test_proxy_covers_the_target_roof(run):
    scene = run["scene"]
    roof = (scene.face_instance == scene.target_instance) & (scene.face_normals()[:, 2] > 0.3)
    pts, _, _ = scene.sample_surface(0.5, mask=roof, seed=1)
    top = pts[pts[:, 2] > 7.05]                          # the gable roof, not the garage
    from scipy.spatial import cKDTree

    d, _ = cKDTree(run["res"].proxy.points_enu).query(top)
    assert (d < 0.6).mean() > 0.85


def test_voted_labels_agree_with_ground_truth(run):
    p = run["res"].proxy
    _, face = renderer_for(run["scene"]).closest(p.points_enu)
    truth = run["scene"].face_labels[face]
    assert agreement(p.labels, truth) > 0.9
    bld = truth == L.BUILDING
    assert (p.labels[bld] == L.BUILDING).mean() > 0.9
    assert run["res"].views.mean() > 3


def test_written_proxy_and_visibility_sidecar(run):
    d = run["dir"]
    p = ProxyModel.from_ply(d / "proxy.ply")
    assert len(p) == len(run["res"].proxy.points_enu)
    side = np.load(d / "proxy.views.npz")
    ip = side["vis_indptr"]
    assert len(ip) == len(p) + 1 and ip[-1] == len(side["vis_cams"])
    assert side["vis_cams"].max() < len(side["image_names"])
    from plyfile import PlyData

    views = PlyData.read(str(d / "proxy.ply"))["vertex"]["views"]
    assert (views == np.diff(ip)).all()


# --------------------------------------------------------------------------- bad input (§8)


def _gcs(args):
    from typer.testing import CliRunner

    from gcs.cli import app

    return CliRunner().invoke(app, [str(a) for a in args])


def _copy_photos(run, tmp_path, labels=True):
    dst = tmp_path / "imgs"
    shutil.copytree(run["dir"] / "imgs", dst)
    if not labels:
        shutil.rmtree(dst / "labels")
    return dst


def _fails(r, out, *needles):
    assert r.exit_code == 2, r.output
    line = " ".join(r.output.split())
    for s in needles:
        assert s in line, line
    assert not out.exists() and not out.with_suffix(".views.npz").exists()


def test_corrupt_photo(run, tmp_path):
    imgs = _copy_photos(run, tmp_path)
    (imgs / "img_0003.jpg").write_bytes(b"\xff\xd8\xff garbage")
    out = tmp_path / "p.ply"
    _fails(_gcs(["proxy", imgs, "--mission", run["dir"] / "m.toml", "--out", out,
                 "--labels-from-render"]), out, "img_0003.jpg", "not a readable image")


def test_empty_folder_and_photo_without_gps(run, tmp_path):
    out = tmp_path / "p.ply"
    (tmp_path / "empty").mkdir()
    _fails(_gcs(["proxy", tmp_path / "empty", "--mission", run["dir"] / "m.toml", "--out", out]),
           out, "no JPEG images")
    imgs = _copy_photos(run, tmp_path)
    piexif.remove(str(imgs / "img_0005.jpg"))
    (imgs / "img_0005.json").unlink()
    _fails(_gcs(["proxy", imgs, "--mission", run["dir"] / "m.toml", "--out", out,
                 "--labels-from-render"]), out, "img_0005.jpg", "no GPS position")


def test_missing_rendered_labels_fail_before_sfm(run, tmp_path):
    imgs = _copy_photos(run, tmp_path, labels=False)
    out = tmp_path / "p.ply"
    _fails(_gcs(["proxy", imgs, "--mission", run["dir"] / "m.toml", "--out", out,
                 "--labels-from-render"]), out, "labels/img_0000.png", "render-exploration")


def test_photos_that_do_not_register(run, tmp_path):
    """Untextured photos of nothing (flat grey, as from a lens cap) at valid GPS positions."""
    m = run["mission"]
    frame = LocalFrame.from_origin(48.148940, 11.567930, 519.0)
    imgs = tmp_path / "grey"
    for i in range(4):
        rgb = np.full((500, 750, 3), 128, np.uint8)
        rgb[200:300, 300 + 10 * i:400 + 10 * i] = 140             # one soft blob, no texture
        write_image(imgs, f"g{i}.jpg", rgb, (5.0 * i, 0.0, 60.0), 0.0, -90.0, m.camera, frame,
                    labels=np.zeros((500, 750), np.uint8))
    out = tmp_path / "p.ply"
    _fails(_gcs(["proxy", imgs, "--mission", run["dir"] / "m.toml", "--out", out,
                 "--labels-from-render"]), out, "registered only 0 of 4 images")


def test_photos_of_another_site(run, tmp_path):
    imgs = _copy_photos(run, tmp_path)
    far = LocalFrame.from_origin(52.0, 4.36, 0.0)               # Delft, not Munich
    m = run["mission"]
    rgb = np.asarray(Image.open(imgs / "img_0000.jpg"))
    (imgs / "img_0000.json").unlink()
    write_image(imgs, "img_0000.jpg", rgb, (0.0, 0.0, 60.0), 0.0, -90.0, m.camera, far)
    (imgs / "img_0000.json").unlink()
    out = tmp_path / "p.ply"
    _fails(_gcs(["proxy", imgs, "--mission", run["dir"] / "m.toml", "--out", out,
                 "--labels-from-render"]), out, "img_0000.jpg", "km from the mission origin")


def _block_model():
    """A synthetic SfM result: 8 nadir cameras in two lines over flat ground, expressed in an
    arbitrary similarity frame (as SfM returns it). Returns (model, true centres, R_true)."""
    from scipy.spatial.transform import Rotation

    from planning.camera import rotation_world_from_camera
    from planning.proxy.sfm import SparseModel

    xs, ys = np.meshgrid([-5.0, 5.0], [-8.0, -3.0, 3.0, 8.0], indexing="ij")
    centres = np.stack([xs.ravel(), ys.ravel(), np.full(8, 60.0)], 1)
    R_true = np.repeat(rotation_world_from_camera(0.0, -90.0)[None], 8, axis=0)
    ground = np.random.default_rng(0).uniform(-15, 15, (200, 3)) * [1, 1, 0]
    g = Rotation.from_euler("xyz", [20, -35, 110], degrees=True).as_matrix()
    to_model = lambda x: 0.37 * x @ g.T + [3.0, -1.0, 7.0]
    names = tuple(f"i{k}.jpg" for k in range(8))
    model = SparseModel(image_names=names, centres_enu=to_model(centres),
                        R_world_from_camera=g @ R_true, points_enu=to_model(ground),
                        colors=np.zeros((200, 3), np.uint8), errors_px=np.zeros(200),
                        track_indptr=np.arange(201), track_images=np.zeros(200, np.int64),
                        input_names=names, registration_rms_m=float("nan"))
    return model, centres, R_true


def test_registration_levels_a_block_tilted_by_gps_height_noise():
    """Two flight lines 10 m apart whose GPS heights err by +0.5 / -0.5 m: the Sim3 alone tilts
    the ground by ~5.7°; the recorded nadir gimbal axes level it again."""
    from planning.proxy.sfm import register_to_enu

    model, centres, R_true = _block_model()
    names = model.image_names
    gps = centres + np.where(centres[:, [0]] < 0, 0.5, -0.5) * [0, 0, 1]
    by_name = dict(zip(names, gps))
    tilted = register_to_enu(model, by_name)
    assert np.ptp(tilted.points_enu[:, 2]) > 2.0
    axes = dict(zip(names, R_true[:, :, 2]))
    level = register_to_enu(model, by_name, axes)
    assert np.ptp(level.points_enu[:, 2]) < 0.05
    assert np.allclose(level.R_world_from_camera[:, :, 2], [0, 0, -1], atol=1e-3)


def test_registration_ignores_one_wild_gps_fix():
    from planning.proxy.sfm import register_to_enu

    model, centres, _ = _block_model()
    gps = centres.copy()
    gps[3] += [40.0, -25.0, 10.0]                              # a multipath fix
    reg = register_to_enu(model, dict(zip(model.image_names, gps)))
    assert np.allclose(reg.centres_enu, centres, atol=1e-6)
    assert np.abs(reg.points_enu[:, 2]).max() < 1e-6
    assert reg.registration_rms_m < 1e-6


def test_photo_of_the_wrong_size_and_too_few_photos(run, tmp_path):
    imgs = _copy_photos(run, tmp_path)
    m = run["mission"]
    frame = LocalFrame.from_origin(48.148940, 11.567930, 519.0)
    (imgs / "img_0002.json").unlink()
    write_image(imgs, "img_0002.jpg", np.zeros((480, 640, 3), np.uint8), (0, 0, 60.0), 0.0,
                -90.0, m.camera, frame)
    out = tmp_path / "p.ply"
    _fails(_gcs(["proxy", imgs, "--mission", run["dir"] / "m.toml", "--out", out,
                 "--labels-from-render"]), out, "img_0002.jpg", "640 x 480 px",
           "750 x 500 px")
    few = tmp_path / "few"
    few.mkdir()
    for name in ("img_0000", "img_0001"):
        shutil.copy(run["dir"] / "imgs" / f"{name}.jpg", few)
    _fails(_gcs(["proxy", few, "--mission", run["dir"] / "m.toml", "--out", out]), out,
           "2 photo(s)", "at least 3")


def test_gcs_proxy_command_writes_the_proxy_and_compares_with_ground_truth(run, tmp_path):
    run["scene"].to_ply(tmp_path / "gt.ply")
    mission = tmp_path / "m.toml"
    mission.write_text(mission_toml(scene={"ground_truth": "gt.ply"}, vehicle=VEHICLE))
    out = tmp_path / "out" / "proxy.ply"
    r = _gcs(["proxy", run["dir"] / "imgs", "--mission", mission, "--out", out,
              "--labels-from-render"])
    assert r.exit_code == 0, r.output
    text = " ".join(r.output.split())
    assert "8/8 photos registered" in text and "label agreement 0.9" in text
    # Completeness too (issue 16): what the proxy lacks of the true top surface, per class.
    m = re.search(r"completeness of the planner occupancy .*? building (\d+)%/(\d+)%", text)
    assert m and int(m.group(2)) >= 70, text        # 78 % on this 8-photo block (border roofs)
    assert "obstacles missed" in text
    p = ProxyModel.from_ply(out)
    assert len(p) > 2000 and out.with_suffix(".views.npz").exists()
    # No temporary files left next to the outputs.
    assert sorted(x.name for x in out.parent.iterdir()) == ["proxy.ply", "proxy.views.npz"]
