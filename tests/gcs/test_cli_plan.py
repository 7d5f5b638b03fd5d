"""`gcs plan` as an operator runs it: real process, one clear line on bad input, nothing
half-written."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT

GCS = [str(Path(sys.executable).parent / "gcs")]


def run(*args, cwd=ROOT, timeout=300):
    env = dict(os.environ, COLUMNS="120")
    return subprocess.run([*GCS, *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)


def _mission(tmp_path, extra):
    p = tmp_path / "m.toml"
    fast = "" if "[optimization]" in extra else "[optimization]\ntime_limit_s = 0.5\n"
    p.write_text(f'extends = "{ROOT / "missions/house.toml"}"\n' + fast + extra)
    return p


@pytest.mark.parametrize("extra, expect", [
    ('[target]\nseed_enu_m = [-14.0, -15.0, 0.0]\n', "not on a building"),
    ('[camera]\nfocal_length_mm = 0.2\n', "camera.focal_length_mm"),
    ('[scene]\nproxy = "nowhere.ply"\n', "proxy file not found"),
    ('[vehicle]\nhome_enu_m = [4.0, 10.5, 0.0]\n', "vehicle.home_enu_m"),     # under a tree
    ('[airspace]\nprohibited = ["low_vegetation", "street"]\n[vehicle]\nmax_altitude_m = 14.0\n',
     "viewpoint"),
    ('[optimization]\nmax_length_m = 20.0\n', "max_length_m"),
])
def test_bad_input_is_one_clear_line_and_writes_nothing(tmp_path, extra, expect):
    out = tmp_path / "out"
    r = run("plan", _mission(tmp_path, extra), "--out", out, "--no-baselines", "--no-report")
    assert r.returncode == 2, r.stdout + r.stderr
    lines = [l for l in r.stderr.strip().splitlines() if l.strip()]
    assert expect in " ".join(lines) and lines[0].startswith("error:")
    assert "Traceback" not in r.stderr
    assert not (out / "plan.json").exists()


def test_empty_and_nan_proxies(tmp_path):
    import numpy as np
    from plyfile import PlyData, PlyElement
    v = np.zeros(4, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("label", "u1")])
    v["z"][2] = np.nan
    PlyData([PlyElement.describe(v, "vertex")]).write(str(tmp_path / "nan.ply"))
    r = run("plan", _mission(tmp_path, '[scene]\nproxy = "nan.ply"\n'), "--out", tmp_path / "o")
    assert r.returncode == 2 and "non-finite" in r.stderr
    (tmp_path / "empty.ply").write_bytes(b"")
    r = run("plan", _mission(tmp_path, '[scene]\nproxy = "empty.ply"\n'), "--out", tmp_path / "o")
    assert r.returncode == 2 and "empty.ply" in r.stderr


def test_target_touching_the_scene_border(tmp_path):
    # Crop the House proxy just east of the garage: the target touches the mapped border.
    from planning.proxy.model import ProxyModel
    p = ProxyModel.from_ply(ROOT / "missions/scenes/house_proxy.ply")
    p.subset(p.points_enu[:, 0] < 14.0).to_ply(tmp_path / "crop.ply")
    r = run("plan", _mission(tmp_path, '[scene]\nproxy = "crop.ply"\n'), "--out", tmp_path / "o")
    assert r.returncode == 2 and "border" in r.stderr


@pytest.mark.slow
def test_plan_lshape_end_to_end(tmp_path):
    out = tmp_path / "plan"
    r = run("plan", ROOT / "missions/lshape.toml", "--out", out, "--no-baselines")
    assert r.returncode == 0, r.stderr
    plan = json.loads((out / "plan.json").read_text())
    assert plan["metrics"]["images"] > 20 and plan["waypoints"][0]["kind"] == "home"
    assert "certainty" in r.stdout
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == []
