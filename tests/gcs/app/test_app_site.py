"""`gcs app` without a browser: the mission form round trip, confinement, the token (real process)."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from gcs.app.site import Site, form_text, mission_values, write_mission
from planning.config import load_mission
from planning.errors import InputError

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture
def site_dir(tmp_path) -> Path:
    d = tmp_path / "missions"
    shutil.copytree(ROOT / "missions", d)
    return d


@pytest.mark.parametrize("name", ["house.toml", "house_bcs.toml", "delft.toml"])
def test_written_mission_loads_to_the_same_mission(site_dir, name):
    """mission.toml written from the form is the mission the file (with extends) gave."""
    m = load_mission(site_dir / name)
    out = write_mission(mission_values(m), site_dir / "mission.toml")
    assert dataclasses.replace(out, path=m.path) == m
    assert "extends" not in (site_dir / "mission.toml").read_text()
    # Paths are written relative to the site folder, so the folder can move.
    if site_dir not in m.scene.proxy.parents:
        return
    moved = site_dir.parent / "moved"
    site_dir.rename(moved)
    again = load_mission(moved / "mission.toml")
    assert again.scene.proxy == moved / m.scene.proxy.relative_to(site_dir)


def test_form_edits_apply_and_bad_values_write_nothing(site_dir):
    s = Site(site_dir / "house_bs.toml")
    form = form_text(s.values)
    form["requirements.gsd_cm"] = "1.5"
    form["airspace.restricted"] = "street = 8, car = 2.5"
    form["viewpoints.buffers"] = "tree = 12"
    m = s.save(form)
    assert m.requirements.gsd_cm == 1.5
    assert {k: v for k, v in m.airspace.restricted.items()} == {2: 8.0, 5: 2.5}
    assert m.viewpoints.buffers == {4: 12.0}
    before = sorted((p.name, p.stat().st_mtime_ns) for p in site_dir.iterdir())
    for key, text, field in [("requirements.gsd_cm", "abc", "requirements.gsd_cm"),
                             ("viewpoints.buffers", "tree = -1", "viewpoints.buffers.tree"),
                             ("airspace.prohibited", "trees", "airspace.prohibited"),
                             ("vehicle.home_enu_m", "1, 2", "vehicle.home_enu_m")]:
        bad = dict(form, **{key: text})
        with pytest.raises(InputError) as exc:
            s.save(bad)
        assert exc.value.key.startswith(field) and str(site_dir / "mission.toml") in str(exc.value)
    assert sorted((p.name, p.stat().st_mtime_ns) for p in site_dir.iterdir()) == before
    assert load_mission(site_dir / "mission.toml").requirements.gsd_cm == 1.5


def test_paths_and_names_are_confined(site_dir):
    s = Site(site_dir / "house.toml")
    assert s.file("plans/x/plan.json") == site_dir.resolve() / "plans/x/plan.json"
    (site_dir / "out").symlink_to("/etc")
    for rel in ("../x", "/etc/passwd", "plans/../../x", "out/passwd"):
        with pytest.raises(InputError):
            s.file(rel)
    for name in ("../x", ".hidden", "a/b", "", "x" * 65):
        with pytest.raises(InputError):
            s.plan_dir(name)


def _get(url: str, headers=None) -> tuple[int, bytes]:
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=headers or {}),
                                    timeout=30) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def test_other_host_requires_the_printed_token(site_dir):
    """--host other than 127.0.0.1: every request needs the token printed at start."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "gcs.cli", "app", str(site_dir / "house.toml"),
                             "--port", "0", "--host", "127.0.0.2"], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env)
    try:
        url = token = None
        t0 = time.time()
        while token is None and time.time() - t0 < 60:
            line = proc.stdout.readline()
            m = re.search(r"(http://127\.0\.0\.2:\d+/)\?token=(\S+)", line)
            if m:
                url, token = m.groups()
        assert url and token
        assert _get(url + "api/state")[0] == 403
        assert _get(url + "api/state?token=wrong")[0] == 403
        status, body = _get(url + "api/state", {"X-GCS-Token": token})
        assert status == 200 and json.loads(body)["site"] == str(site_dir.resolve())
        assert _get(url + f"?token={token}")[0] == 200
        assert _get(url + "site/house.toml", {"X-GCS-Token": token})[0] == 200
        assert _get(url + "site/%2e%2e/%2e%2e/etc/passwd", {"X-GCS-Token": token})[0] in (400, 404)
        assert _get(url + "static/%2e%2e/server.py", {"X-GCS-Token": token})[0] in (403, 404)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(60)               # a loaded machine takes a while to stop meshcat too
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


def test_missing_mission_is_one_line_and_exit_2(tmp_path):
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "app", str(tmp_path / "none.toml")],
                       capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                       timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().startswith("error:") and "none.toml" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("planner, reasons, accept, flown", [
    ("exploration", ["not checked: the mission's proxy p.ply does not exist"], True, True),
    ("exploration", ["not checked: the mission's proxy p.ply does not exist"], False, False),
    ("exploration", ["waypoint 3 is 1.2 m from an obstacle"], True, False),
    ("global", ["not checked: the mission's proxy p.ply does not exist"], True, False),
    ("global", [], False, True),
])
def test_only_a_confirmed_unchecked_exploration_survey_is_flown_unsafe(planner, reasons,
                                                                      accept, flown):
    """The app's one exception to "an unsafe plan is never flown": an exploration survey that
    could not be checked (no proxy yet), after the operator's confirmation."""
    from gcs.app.vehicle import accepted_reasons
    from link_fixtures import make_plan
    from planning.errors import InfeasiblePlan
    from planning.plan_file import as_plan

    raw = make_plan(safe=not reasons)
    raw["planner"] = planner
    raw["safety"]["reasons"] = reasons
    plan = as_plan(raw)
    if flown:
        assert accepted_reasons(plan, accept) == reasons
    else:
        with pytest.raises(InfeasiblePlan) as exc:
            accepted_reasons(plan, accept)
        assert reasons[0] in str(exc.value) and "--accept-unsafe" not in str(exc.value)
