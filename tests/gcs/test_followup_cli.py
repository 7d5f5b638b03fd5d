"""`gcs followup` as an operator runs it after a flight: the flight's photos in, the holes and a
follow-up plan out (issue 28), or one clear line and nothing written."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planning.pipeline import make_plan, write_plan_dir
from planning.plan_file import read_plan
from planning.proxy.photos import write_image

GCS = [str(Path(sys.executable).parent / "gcs")]


def run(*args, timeout=300):
    return subprocess.run([*GCS, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=dict(os.environ, COLUMNS="120"))


@pytest.fixture(scope="module")
def flown(house, tmp_path_factory):
    """The House plan, "flown" with every photo east of the building's west wall (the west
    side's photos lost): DIR/plan.json and DIR/photos/ as `gcs fly --download` leaves them."""
    mission, site = house
    d = tmp_path_factory.mktemp("flown")
    result = make_plan(mission, site=site, baselines=False)
    write_plan_dir(d, result)
    t = result.trajectory
    x = site.target.points[:, 0]
    pixels = np.zeros((8, 12, 3), np.uint8)
    kept = 0
    for k in np.flatnonzero(t.capture):
        if t.positions[k, 0] < x.min():
            continue                                    # lost with the west sortie
        write_image(d / "photos", f"IMG_{k:04d}.jpg", pixels, t.positions[k], t.yaw_deg[k],
                    t.pitch_deg[k], mission.camera, mission.frame)
        kept += 1
    assert 0 < kept < t.n_images
    return d, x


def test_followup_measures_the_holes_and_plans_the_west_side_again(flown, tmp_path):
    d, _ = flown
    out = tmp_path / "fu"
    r = run("followup", d, "--out", out)
    assert r.returncode == 0, r.stderr
    assert "holes:" in r.stdout and "west façade" in r.stdout
    holes = json.loads((out / "holes.json").read_text())
    assert holes["holes"] > 0 and holes["photos_scored"] > 0
    assert max(holes["by_part"], key=holes["by_part"].get) == "west façade"
    plan = read_plan(out)                               # a valid, checked plan
    assert plan.safety.safe
    # (Where it flies is planning's test, tests/planning/plan/test_holes.py: a real plan also
    # leaves holes all round, which the follow-up rightly takes too.)
    assert plan.metrics["images"] > 0
    doc = json.loads((out / "plan.json").read_text())
    assert doc["followup"]["holes"] == holes["holes"]
    with np.load(out / "holes.npz") as z:
        assert len(z["reason"]) == holes["surface_points"]
        assert int((z["reason"] > 0).sum()) == holes["holes"]


def test_photos_without_an_attitude_are_named_and_nothing_is_written(flown, tmp_path):
    d, _ = flown
    photos = tmp_path / "photos"
    photos.mkdir()
    src = sorted((d / "photos").glob("*.jpg"))[0]
    (photos / src.name).write_bytes(src.read_bytes())   # EXIF GPS, no sidecar, no XMP
    out = tmp_path / "fu"
    r = run("followup", d, "--out", out, "--photos", photos)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and src.name in lines[0] and "no camera attitude" in lines[0]
    assert not out.exists()
    r = run("followup", d, "--out", out, "--min-directions", "9")
    assert r.returncode == 2 and "--min-directions: 9 out of range" in r.stderr
    assert not out.exists()
