"""`gcs app` end to end: a real app process, real simulated vehicles, headless Chromium.

The app (``gcs app SITE/house.toml --port 0``) and each simulated vehicle (``python -m gcs.sim
--plan``) are separate processes on free ports; Playwright drives the Debian chromium. One plan
per module (the House takes ~10 s CPU): the module fixture clicks the house and plans it, the
flight tests fly that plan. Screenshots are kept under the pytest tmp dir (``app-shots``).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import tomllib
import urllib.request

import numpy as np
import pytest

from link_fixtures import Simulator, skip_without_px4, start_px4

ROOT = Path(__file__).resolve().parents[3]
CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]
PATH_RGB = (255, 0, 255)

pytestmark = [pytest.mark.browser, pytest.mark.sim, pytest.mark.slow,
              pytest.mark.skipif(not shutil.which(CHROMIUM), reason="Debian chromium missing")]
playwright_sync = pytest.importorskip("playwright.sync_api")


@pytest.fixture(scope="module")
def shots(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("app-shots")


@contextlib.contextmanager
def app_process(arg: Path):
    """``gcs app ARG --port 0`` as a real process; yields its URL."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "gcs.cli", "app", str(arg), "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                            cwd=ROOT)
    url = None
    t0 = time.time()
    while time.time() - t0 < 120:
        line = proc.stdout.readline()
        m = re.search(r"(http://127\.0\.0\.1:\d+/)", line)
        if m:
            url = m.group(1)
            break
        if proc.poll() is not None:
            break
    # Keep reading what the app prints (its log, the workers' pycolmap output): a pipe nobody
    # reads fills up at 64 KiB and then blocks the app's event loop in a write.
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    try:
        assert url, "the app did not print its URL"
        yield url
    except BaseException:
        print("app output (last 40 lines):", *lines[-40:], sep="\n")
        raise
    finally:
        proc.send_signal(signal.SIGINT)         # lets the app stop its meshcat server
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def browser():
    """One headless Chromium for the module (Playwright's sync API runs one at a time)."""
    with playwright_sync.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


@contextlib.contextmanager
def browser_page(browser, url: str):
    """A page of ``browser`` on the app, once the map is drawn; dialogs are accepted."""
    pg = browser.new_page(viewport={"width": 1400, "height": 1000})
    try:
        pg.on("dialog", lambda d: d.accept())       # the confirmations of fly / hold / RTL
        pg.on("console", lambda m: m.type == "error" and print("page:", m.text))
        pg.on("pageerror", lambda e: print("page error:", e))
        # Chromium renders the meshcat iframe's WebGL in software (SwiftShader) on a loaded
        # 2-core machine: a frame took up to 8 s in flight, and clicks wait for frames.
        pg.set_default_timeout(120_000)
        pg.goto(url)
        pg.wait_for_selector("#map[data-ready='1']", timeout=120_000)
        yield pg
    finally:
        pg.close()


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    """The app process on a copy of missions/; yields (url, site folder)."""
    site = tmp_path_factory.mktemp("site") / "missions"
    shutil.copytree(ROOT / "missions", site)
    with app_process(site / "house.toml") as url:
        yield url, site


@pytest.fixture(scope="module")
def page(browser, app):
    with browser_page(browser, app[0]) as pg:
        yield pg


def _iframe_rgb(page, path: Path) -> np.ndarray:
    from PIL import Image
    page.locator("#view").screenshot(path=str(path))
    return np.asarray(Image.open(path).convert("RGB")).astype(np.int64)


def _count(img: np.ndarray, rgb, tol: int = 30) -> int:
    return int((np.abs(img - np.array(rgb)).max(axis=2) <= tol).sum())


def _click_world(page, x: float, y: float, **kw) -> tuple[float, float]:
    """Click the map at ENU (x, y) using the page's own transform."""
    # Clicks are in viewport pixels: the whole map in view, not just a part of it.
    page.evaluate("document.getElementById('map').scrollIntoView({block: 'center'})")
    cx, cy = page.evaluate("""([x, y]) => {
        const c = document.getElementById('map'), b = c.getBoundingClientRect();
        const r = window.gcsMap.raster, s = window.gcsMap.scale;
        return [b.left + (x - r.x0) * s * b.width / c.width,
                b.top + (c.height - (y - r.y0) * s) * b.height / c.height]; }""", [x, y])
    # Chromium routes input by the compositor's hit-test data, which can lag the page: after a
    # full-page screenshot a click on the map went to the 3D view's (cross-site) iframe, seen
    # by listeners in both frames. So the pointer goes there first, and the click follows once
    # the map itself has seen it, as an operator clicks once the hover line answers.
    page.evaluate("""window.gcsMapSaw = null; document.getElementById('map').addEventListener(
        'mousemove', (e) => { window.gcsMapSaw = [e.clientX, e.clientY]; }, {once: true})""")
    for k in range(20):
        page.mouse.move(cx + k % 2, cy)             # a real move each time
        try:
            page.wait_for_function("window.gcsMapSaw", polling=50, timeout=500)
            break
        except playwright_sync.TimeoutError:
            continue
    else:
        raise AssertionError(f"the map never saw the pointer at ({cx:.0f}, {cy:.0f}) px")
    cx += k % 2
    page.mouse.click(cx, cy, **kw)
    return cx, cy


def _pick_target(page, x: float, y: float, shots: Path, timeout_ms: int = 120_000) -> None:
    """Click the map at ENU (x, y) and wait for the app's answer (target or error). A failure
    says which step stalled: the click never reached the page's handler, or the app did not
    answer; with what the page showed (its target line, its log) and a screenshot."""
    info = "document.getElementById('target-info')"
    page.evaluate(f"delete {info}.dataset.ok; document.getElementById('target-error')?.remove()")
    cx, cy = _click_world(page, x, y)

    def fail(what: str):
        page.screenshot(path=str(shots / "target_stalled.png"), full_page=True)
        log = page.evaluate("[...document.querySelectorAll('#log li')].slice(0, 8)"
                            ".map((li) => li.textContent)")
        # The app's own record of late event-loop wake-ups (a loop that does not answer in
        # 5 s says so too).
        stalls = page.evaluate("""() => Promise.race([
            fetch('/api/state').then((r) => r.json()).then((s) => s.loop_stalls.slice(-5)),
            new Promise((ok) => setTimeout(() => ok('no answer in 5 s'), 5000))])""")
        where = page.evaluate("""([x, y]) => { const e = document.elementFromPoint(x, y);
            const b = document.getElementById('map').getBoundingClientRect();
            return {hit: e && (e.id || e.tagName), map: [b.left, b.top, b.width, b.height],
                    view: [innerWidth, innerHeight, scrollX, scrollY]}; }""", [cx, cy])
        raise AssertionError(f"target at ({x}, {y}) clicked at ({cx:.0f}, {cy:.0f}) px, {where}: "
                             f"{what}; target line "
                             f"{page.text_content('#target-info')!r}; page log {log}; "
                             f"loop stalls {stalls}")
    done = f"{info}.dataset.ok || document.getElementById('target-error')"
    try:
        page.wait_for_function(f"{info}.dataset.pending || {done}", polling=100, timeout=10_000)
    except playwright_sync.TimeoutError:
        fail("the click did not reach the map's handler")
    try:
        page.wait_for_function(f"!{info}.dataset.pending && ({done})", polling=250,
                               timeout=timeout_ms)
    except playwright_sync.TimeoutError:
        fail(f"no answer from the app in {timeout_ms / 1000:.0f} s")


@pytest.fixture(scope="module")
def planned(page, app, shots):
    """Click the house, see the target, plan; returns (plan name, plan dir)."""
    url, site = app
    page.wait_for_timeout(2500)                     # the 3D view draws the site
    before = _iframe_rgb(page, shots / "3d_site.png")
    _pick_target(page, 1.0, 1.0, shots)
    assert page.get_attribute("#target-info", "data-ok") == "1", page.text_content("#target-info")
    page.screenshot(path=str(shots / "target.png"))
    t0 = time.time()
    page.click("#plan-btn")
    page.wait_for_selector("#plan-progress[data-done]", timeout=300_000)
    name = page.get_attribute("#plan-progress", "data-done")
    print(f"app plan wall {time.time() - t0:.1f} s")
    page.wait_for_selector("#metrics-table", timeout=30_000)
    page.wait_for_timeout(3000)                     # the 3D view draws the plan
    after = _iframe_rgb(page, shots / "3d_plan.png")
    page.screenshot(path=str(shots / "planned.png"), full_page=True)
    return name, site / "plans" / name, before, after


def test_bad_form_value_shows_the_loaders_message_and_writes_nothing(page, app, tmp_path):
    from planning.config import load_mission
    from planning.errors import InputError

    _, site = app
    before = {p: p.stat().st_mtime_ns for p in site.rglob("*")}
    page.fill("#f-requirements\\.gsd_cm", "-1")
    page.click("#save-btn")
    page.wait_for_function("document.getElementById('err-requirements.gsd_cm').textContent")
    shown = page.text_content("#err-requirements\\.gsd_cm")
    # The loader's message for the same value, in a mission of our own.
    bad = tmp_path / "bad.toml"
    bad.write_text((site / "house.toml").read_text().replace("gsd_cm = 2.0", "gsd_cm = -1"))
    with pytest.raises(InputError) as exc:
        load_mission(bad)
    expected = str(exc.value).split("requirements.gsd_cm: ", 1)[1]
    assert shown.endswith("requirements.gsd_cm: " + expected), shown
    page.click("#plan-btn")                         # Plan validates the same way
    page.wait_for_function("document.getElementById('form-msg').textContent.includes('gsd')")
    page.screenshot(path=str(tmp_path / "bad_form.png"))
    after = {p: p.stat().st_mtime_ns for p in site.rglob("*")}
    assert after == before, "a rejected form wrote to the site folder"
    page.fill("#f-requirements\\.gsd_cm", "2.0")


def _connect_upload_fly_to_the_end(page, url: str, shot: Path, gates_s: float,
                                   upload_s: float, start_s: float, flight_s: float) -> int:
    """Connect to ``url`` (every readiness gate passes), upload (verified), fly; a screenshot
    once past item 3, then wait until the flight's last item is reached. Returns the item
    count."""
    page.fill("#url", url)
    page.click("#connect-btn")
    for gate in ("link", "gps", "home", "armable", "home_distance"):
        page.wait_for_selector(f"#gates li[data-gate='{gate}'].ok", timeout=gates_s * 1000)
    page.click("#upload-btn")
    page.wait_for_selector("#upload-msg[data-verified='1']", timeout=upload_s * 1000)
    page.click("#fly-btn")
    page.wait_for_function("+document.getElementById('tel-item').dataset.current > 3",
                           timeout=start_s * 1000)
    page.screenshot(path=str(shot), full_page=True)
    page.wait_for_selector("#tel-item[data-complete='1']", timeout=flight_s * 1000)
    cur = int(page.get_attribute("#tel-item", "data-current"))
    total = int(page.get_attribute("#tel-item", "data-total"))
    assert cur >= total - 1
    return total


def test_click_plan_fly_download(page, app, planned, shots, tmp_path):
    name, plan_dir, before, after = planned
    plan = json.loads((plan_dir / "plan.json").read_text())
    # The same formats as the CLI, beside the mission it was planned from.
    assert (plan_dir / "plan_data.npz").exists() and (plan_dir / "mission.toml").exists()
    assert Path(plan["mission_file"]) == plan_dir / "mission.toml"
    assert page.locator("#plans tbody tr").count() >= 1
    assert str(plan["metrics"]["images"]) in page.text_content("#metrics-table")
    # The 3D view drew the path: magenta pixels appeared where the site had none.
    assert _count(after, PATH_RGB) > 300 > _count(before, PATH_RGB) + 100
    assert np.mean(np.abs(after - before).max(axis=2) > 30) > 0.02

    captures = sum(w["capture"] for w in plan["waypoints"])
    with Simulator(tmp_path, "--photo-scale", "0.25", plan_dir=plan_dir, speed_factor=20.0) as sim:
        _connect_upload_fly_to_the_end(page, sim.url, shots / "flying.png", gates_s=60,
                                       upload_s=60, start_s=60, flight_s=400)
        assert int(page.get_attribute("#tel-photos", "data-captures")) == captures
        page.click("#download-btn")
        page.wait_for_selector("#download-msg[data-count]", timeout=300_000)
        assert int(page.get_attribute("#download-msg", "data-count")) == captures
        assert len(list((plan_dir / "photos").glob("*.jpg"))) == captures
        page.screenshot(path=str(shots / "flown.png"), full_page=True)
        page.click("#disconnect-btn")
        page.wait_for_function("!document.querySelector(\"#gates li[data-gate='link'].ok\")")
    kinds = [json.loads(line)["kind"] for line in (plan_dir / "flight_log.jsonl").open()]
    assert "sortie_end" in kinds and "download" in kinds


def test_target_by_double_click_in_the_3d_view(page, planned, shots):
    """A double-click on the house in the meshcat view (a ray from its camera through the pixel,
    the first proxy point within 0.5 m) becomes the target seed, as a click on the map does."""
    view = next(f for f in page.frames if "view3d.html" in f.url)
    view.wait_for_function("window.viewer && window.viewer.scene_tree.find(['meshcat', "
                           "'proxy']).object.children.length > 0", timeout=60_000)
    roof = [0.0, 0.0, 11.9]                         # the ridge, where house.toml's seed is
    u, v = view.evaluate("(p) => window.gcsProject(p)", roof)
    page.evaluate("document.getElementById('view').scrollIntoView({block: 'center'}); "
                  "delete document.getElementById('target-info').dataset.ok")
    box = page.locator("#view").bounding_box()
    page.mouse.dblclick(box["x"] + u, box["y"] + v)
    page.wait_for_selector("#target-info[data-ok='1']", timeout=60_000)
    seed = [float(c) for c in page.input_value("#f-target\\.seed_enu_m").split(",")]
    # The picked point: on the house near the ridge, its own height (a map click takes the
    # highest point within 0.75 m instead).
    assert np.hypot(seed[0], seed[1]) < 3.0 and 6.0 < seed[2] < 12.5, seed
    page.screenshot(path=str(shots / "picked_3d.png"))


def _mode(page) -> str:
    return page.text_content("#tel-mode")


def test_pause_resume_rtl_and_telemetry_while_planning(page, app, planned, shots, tmp_path):
    """A second plan runs while the vehicle flies: telemetry keeps reaching the page within
    0.5 s, a third request is refused, Cancel stops the plan and leaves no folder; then pause,
    resume and RTL."""
    name, plan_dir, _, _ = planned
    with Simulator(tmp_path, "--photo-scale", "0.25", plan_dir=plan_dir, speed_factor=10.0) as sim:
        page.fill("#url", sim.url)
        page.click("#connect-btn")
        page.wait_for_selector("#gates li[data-gate='armable'].ok", timeout=60_000)
        # A plan that outlasts the checks below on any machine: the House on a 2 m grid takes
        # ~27 s on an idle 2-core VM (3 m: ~5 s, shorter than reaching item 3 plus 8 s).
        page.fill("#f-viewpoints\\.grid_spacing_m", "2.0")
        page.click("#plan-btn")
        page.wait_for_selector("#plan-progress[data-stage]", timeout=120_000)
        page.click("#fly-btn")
        page.wait_for_function("+document.getElementById('tel-item').dataset.current > 3",
                               timeout=60_000)
        page.evaluate("window.gcsStats.telemetry = []; window.gcsStats.sent = []")
        page.click("#plan-btn")                     # a second request while one runs
        page.wait_for_function("document.getElementById('plan-msg').textContent"
                               ".includes('is running')", timeout=30_000)
        page.wait_for_timeout(8000)
        times, sent = map(np.array, page.evaluate("[window.gcsStats.telemetry, "
                                                  "window.gcsStats.sent]"))
        stage = page.get_attribute("#plan-progress", "data-stage")
        assert page.get_attribute("#plan-progress", "data-done") is None, "the plan ended early"
        page.click("#cancel-btn")
        page.wait_for_selector("#plan-progress[data-cancelled]", timeout=30_000)
        cancelled = page.get_attribute("#plan-progress", "data-cancelled")
        assert cancelled != name and not (plan_dir.parent / cancelled).exists(), \
            "a cancelled plan left files"
        page.fill("#f-viewpoints\\.grid_spacing_m", "3.0")
        gaps = np.diff(times) / 1000.0
        stalls = [r for r in page.evaluate("fetch('/api/state').then((r) => r.json())")[
            "loop_stalls"] if r["t"] * 1000 >= sent[0]]
        print(f"telemetry while planning ({stage}) and flying: {len(times)} messages in "
              f"{(times[-1] - times[0]) / 1000:.1f} s, max gap at the page {gaps.max():.3f} s "
              f"(p99 {np.percentile(gaps, 99):.3f} s), between sends "
              f"{np.diff(sent).max() / 1000:.3f} s; event-loop stalls meanwhile: {stalls}")
        assert len(times) > 20
        # The app's own code never holds the loop: no stall of the loop watch that is not the
        # machine's load (the loop's thread waiting for a CPU) reaches 0.4 s ...
        from gcs.app.server import MACHINE_LOAD, WATCH_S
        own = [r for r in stalls if r["why"] != MACHINE_LOAD and r["late_s"] >= 0.4]
        assert not own, own
        # ... and every gap of 0.5 s or more at the page is one where the server could not
        # send because the machine did not run it (on a 2-core VM shared with other jobs at a
        # load average near 20: seen 0.52 s; on an idle laptop the gaps stay ~0.1 s).
        load = [(r["t"] - r["late_s"] - WATCH_S, r["t"]) for r in stalls
                if r["why"] == MACHINE_LOAD]
        for i in np.flatnonzero(gaps >= 0.5):
            a, b = sent[i] / 1000, sent[i + 1] / 1000
            assert b - a >= 0.4 and any(lo < b and hi > a for lo, hi in load), \
                (f"telemetry gap {gaps[i]:.2f} s at the page not explained by machine load "
                 f"(sends {b - a:.2f} s apart)")

        page.click("#hold-btn")
        page.wait_for_function("document.getElementById('tel-mode').textContent"
                               ".startsWith('HOLD')", timeout=30_000)
        held = int(page.get_attribute("#tel-item", "data-current"))
        page.wait_for_timeout(1500)
        assert int(page.get_attribute("#tel-item", "data-current")) == held
        page.screenshot(path=str(shots / "paused.png"), full_page=True)
        page.click("#resume-btn")
        page.wait_for_function("document.getElementById('tel-mode').textContent"
                               ".startsWith('MISSION')", timeout=30_000)
        page.wait_for_function(f"+document.getElementById('tel-item').dataset.current > {held}",
                               timeout=60_000)
        page.click("#rtl-btn")
        page.wait_for_function("document.getElementById('tel-mode').textContent"
                               ".startsWith('RETURN_TO_LAUNCH')", timeout=30_000)
        # The vehicle lands at home before the last item: fly() reports the early end.
        page.wait_for_function("document.getElementById('log').textContent.includes('ended "
                               "early')", timeout=120_000)
        page.click("#disconnect-btn")
    actions = [r.get("name") for r in map(json.loads, (plan_dir / "flight_log.jsonl").open())
               if r["kind"] == "action"]
    assert actions[-3:] == ["hold", "resume", "rtl"], actions


def _fly_and_download(page, sim, captures: int) -> None:
    """Connect, pass the gates, upload (verified), fly to the end, download every photo."""
    page.fill("#url", sim.url)
    page.click("#connect-btn")
    for gate in ("link", "gps", "home", "armable", "home_distance"):
        page.wait_for_selector(f"#gates li[data-gate='{gate}'].ok", timeout=60_000)
    page.click("#upload-btn")
    page.wait_for_selector("#upload-msg[data-verified='1']", timeout=60_000)
    page.click("#fly-btn")
    page.wait_for_selector("#tel-item[data-complete='1']", timeout=400_000)
    assert int(page.get_attribute("#tel-photos", "data-captures")) == captures
    page.click("#download-btn")
    page.wait_for_selector("#download-msg[data-count]", timeout=300_000)
    assert int(page.get_attribute("#download-msg", "data-count")) == captures
    page.click("#disconnect-btn")
    page.wait_for_function("!document.querySelector(\"#gates li[data-gate='link'].ok\")")


def test_exploration_from_nothing_but_a_mission_and_a_vehicle(browser, tmp_path, shots):
    """A site whose proxy does not exist yet: click the survey centre, plan the exploration
    (gcs explore-plan's code), fly it on the simulator (the unchecked survey confirmed), download
    the photos, build the proxy (gcs proxy's code, stages on the page); the proxy lies on the
    true surface, mission.toml points at it, the house can be clicked; reopening the folder
    restores it."""
    from planning.proxy.model import ProxyModel
    from simworld.render import renderer_for
    from simworld.synthetic import SyntheticScene

    site = tmp_path / "missions"
    shutil.copytree(ROOT / "missions", site)
    text = (site / "house.toml").read_text()
    assert 'proxy = "scenes/house_proxy.ply"' in text
    (site / "explore.toml").write_text(text.replace('proxy = "scenes/house_proxy.ply"',
                                                    'proxy = "explored.ply"'))
    with app_process(site / "explore.toml") as url, browser_page(browser, url) as page:
        assert page.get_attribute("#map", "data-blank") == "1"
        page.wait_for_function("document.getElementById('target-info').textContent"
                               ".includes('no proxy yet')")
        _click_world(page, 0.4, -0.3)               # the survey centre
        centre = [float(v) for v in page.input_value("#f-target\\.seed_enu_m").split(",")]
        assert np.allclose(centre, [0.4, -0.3, 0.0], atol=0.15), centre   # a pixel: 0.13 m
        # A small block (8 photos, as tests/planning/proxy/test_sfm.py's) keeps the test lean.
        page.fill("#x-altitude_m", "60")
        page.fill("#x-half_size_m", "15")
        page.click("#explore-btn")
        page.wait_for_selector("#explore-msg[data-name]", timeout=120_000)
        name = page.get_attribute("#explore-msg", "data-name")
        plan_dir = site / "plans" / name
        plan = json.loads((plan_dir / "plan.json").read_text())
        n = plan["metrics"]["images"]
        assert plan["planner"] == "exploration" and n == int(page.get_attribute(
            "#explore-msg", "data-images")) and 6 <= n <= 12
        assert not plan["safety"]["safe"] and plan["safety"]["reasons"][0].startswith(
            "not checked")
        assert plan["exploration"]["altitude_m"] == 60.0
        ex = plan["exploration"]                    # centred on the click
        assert np.allclose(np.add(ex["area_min_xy"], ex["area_max_xy"]) / 2, centre[:2])
        with Simulator(tmp_path, plan_dir=plan_dir, speed_factor=20.0) as sim:
            _fly_and_download(page, sim, n)
        assert len(list((plan_dir / "photos").glob("*.jpg"))) == n
        assert len(list((plan_dir / "photos" / "labels").glob("*.png"))) == n
        log = [json.loads(line) for line in (plan_dir / "flight_log.jsonl").open()]
        assert any(r["kind"] == "unsafe_accepted" for r in log)

        page.select_option("#proxy-labels", "render")
        page.evaluate("""window.gcsStages = []; new MutationObserver(() => window.gcsStages.push(
            document.getElementById('proxy-progress').dataset.stage)).observe(
            document.getElementById('proxy-progress'), {attributes: true})""")
        page.click("#proxy-btn")
        page.wait_for_selector("#proxy-progress[data-done]", timeout=400_000)
        stages = set(page.evaluate("window.gcsStages"))
        assert {"structure from motion (pycolmap)", "label voting"} <= stages, stages
        page.wait_for_selector("#map[data-blank='0']", timeout=120_000)
        page.screenshot(path=str(shots / "explored.png"), full_page=True)
        out = plan_dir / "proxy.ply"
        assert out.exists() and out.with_suffix(".views.npz").exists()
        mission = tomllib.loads((site / "mission.toml").read_text())
        assert (site / mission["scene"]["proxy"]).resolve() == out.resolve()
        proxy = ProxyModel.from_ply(out)
        assert len(proxy.labels) == int(page.get_attribute("#proxy-progress", "data-points"))
        gt = SyntheticScene.from_ply(site / "scenes" / "house_gt.ply")
        dist, _ = renderer_for(gt).closest(proxy.points_enu)
        assert np.median(dist) < 0.3, np.median(dist)
        _pick_target(page, 1.0, 1.0, shots)         # the house, on the new proxy
        assert page.get_attribute("#target-info", "data-ok") == "1", \
            page.text_content("#target-info")

    # Reopening the folder restores the state: the proxy, the exploration plan and its photos.
    with app_process(site) as url:
        state = json.loads(urllib.request.urlopen(url + "api/state", timeout=60).read())
    assert state["proxy"] == {"path": str(out), "exists": True}
    assert state["selected"] == name
    assert [p["photos"] for p in state["plans"] if p["name"] == name] == [n]


@contextlib.contextmanager
def _disconnected_after(page):
    """Disconnect the app's vehicle link at the end, also when the test failed (the next test
    connects to another vehicle); a flight still running is landed first."""
    try:
        yield
    finally:
        page.evaluate("""async () => {
            const post = (p) => fetch(p, {method: 'POST', body: '{}',
                                          headers: {'Content-Type': 'application/json'}});
            for (let k = 0; k < 30; k++) {
                const r = await (await post('/api/vehicle/disconnect')).json();
                if (!r.error) return;
                if (r.error.includes('in progress')) await post('/api/vehicle/land');
                await new Promise((ok) => setTimeout(ok, 2000));
            } }""")


@pytest.mark.px4
@skip_without_px4()
def test_click_plan_fly_on_px4_sitl(browser, planned, tmp_path, shots):
    """The same flow against the real autopilot (PX4 SITL, SIH quad, ×10) at the plan's home:
    gates, upload verified (PX4 reads the mission back), fly to the last item. Photos aside:
    PX4 without a simulated camera passes over the capture items (../shared/px4-sitl). Its own
    app process on a copy of the planned site (the module's app has flown the simulator)."""
    name, planned_dir, _, _ = planned
    site = tmp_path / "missions"
    shutil.copytree(planned_dir.parent.parent, site, ignore=shutil.ignore_patterns(
        "photos", "flight_log.jsonl"))
    from gcs.app.site import STATE_NAME
    # The app reopens on this plan, whatever the module's app selected last.
    (site / STATE_NAME).write_text(json.dumps({"selected_plan": name}))
    plan_dir = site / "plans" / name
    plan = json.loads((plan_dir / "plan.json").read_text())
    with (app_process(site) as url, browser_page(browser, url) as page,
          start_px4(plan, tmp_path, speed=10.0) as px4, _disconnected_after(page)):
        total = _connect_upload_fly_to_the_end(page, px4.url, shots / "flying_px4.png",
                                               gates_s=120, upload_s=300, start_s=120,
                                               flight_s=500)
    recs = [json.loads(line) for line in (plan_dir / "flight_log.jsonl").open()]
    assert [r["kind"] for r in recs if r["kind"] in ("params", "upload")] == ["params",
                                                                               "upload"]
    end = next(r for r in recs if r["kind"] == "sortie_end")
    assert not end["interrupted"] and end["reached"] == total
