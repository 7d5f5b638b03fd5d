"""`gcs app` end to end: a real app process, real simulated vehicles, headless Chromium.

The app (``gcs app SITE/house.toml --port 0``) and each simulated vehicle (``python -m gcs.sim
--plan``) are separate processes on free ports; Playwright drives the Debian chromium at a
1366×768 laptop's viewport. One plan per module (the House takes ~10 s CPU): the module fixture
clicks the house and plans it, the flight tests fly that plan. Screenshots are kept under the
pytest tmp dir (``app-shots``); with ``GCS_DOCS_SHOTS=1`` the ones docs/app.md shows are
written to docs/app/ as well (small palette PNGs).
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
COMPARE_RGB = (0, 166, 255)                 # the second plan of a comparison (static/map.js)
LAPTOP = {"width": 1366, "height": 768}
TABLET = {"width": 1280, "height": 800}
DOCS = ROOT / "docs" / "app"
DOC_SHOTS = ("planned", "compare", "flying", "confirm", "explored")    # docs/app.md shows them
HOLD_S = 1.0                                # static/confirm.js HOLD_MS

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


DIALOGS: list[str] = []


@contextlib.contextmanager
def browser_page(browser, url: str):
    """A page of ``browser`` on the app, once the map is drawn. The page confirms in-page: a
    browser dialog (confirm(), which stops the page's telemetry) is dismissed and recorded."""
    pg = browser.new_page(viewport=LAPTOP)
    try:
        pg.on("dialog", lambda d: (DIALOGS.append(d.message), d.dismiss()))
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


def _doc_shot(page, shots: Path, name: str) -> None:
    """A screenshot of the viewport as ``shots/NAME.png``; with GCS_DOCS_SHOTS=1 those of
    :data:`DOC_SHOTS` also as docs/app/NAME.png, in a 128-colour palette (~50-90 KB)."""
    from PIL import Image
    path = shots / f"{name}.png"
    page.screenshot(path=str(path))
    if os.environ.get("GCS_DOCS_SHOTS") == "1" and name in DOC_SHOTS:
        DOCS.mkdir(parents=True, exist_ok=True)
        Image.open(path).convert("RGB").quantize(128, dither=Image.Dither.NONE).save(
            DOCS / f"{name}.png", optimize=True)


def _hold_to_confirm(page, expect: str) -> None:
    """The in-page confirmation is open and says ``expect``: hold its button."""
    page.wait_for_selector("#confirm:not([hidden])", timeout=10_000)
    assert expect in page.text_content("#confirm-text"), page.text_content("#confirm-text")
    box = page.locator("#confirm-hold").bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.wait_for_timeout(HOLD_S * 1000 + 300)
    page.mouse.up()
    page.wait_for_selector("#confirm[hidden]", state="attached", timeout=5_000)


def _inside_viewport(page, *selectors: str) -> dict:
    """The selectors whose bounding box is not wholly inside the viewport (empty: all are),
    and whether the page scrolls."""
    return page.evaluate("""(sels) => {
        const out = {};
        for (const s of sels) {
            const b = document.querySelector(s).getBoundingClientRect();
            if (!(b.width > 0 && b.height > 0 && b.left >= 0 && b.top >= 0
                  && b.right <= innerWidth && b.bottom <= innerHeight))
                out[s] = [b.left, b.top, b.right, b.bottom];
        }
        const el = document.scrollingElement;
        if (el.scrollHeight > innerHeight || el.scrollWidth > innerWidth)
            out.scroll = [el.scrollWidth, el.scrollHeight];
        return out; }""", list(selectors))


COCKPIT = ("#map", "#strip", "#tel-mode", "#tel-photos", "#tel-battery", "#tel-finish",
           "#hold-btn", "#resume-btn", "#rtl-btn", "#land-btn")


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
    page.wait_for_selector("#verdict[data-level]", timeout=30_000)
    page.wait_for_selector("#metrics-table", state="attached")      # under "details"
    page.wait_for_timeout(3000)                     # the 3D view draws the plan
    after = _iframe_rgb(page, shots / "3d_plan.png")
    page.evaluate("document.getElementById('req-panel').open = false")    # the verdict in view
    _doc_shot(page, shots, "planned")
    page.evaluate("document.getElementById('req-panel').open = true")
    return name, site / "plans" / name, before, after


def test_bad_form_value_shows_the_loaders_message_and_writes_nothing(page, app, tmp_path):
    """A value the mission loader refuses: its reason in plain words under the field, the key
    named second (the loader's own line as the tooltip); Save and Plan write nothing. A decimal
    comma is a decimal point; the hints state the loader's real limits."""
    from planning.config import load_mission
    from planning.errors import InputError

    _, site = app
    assert page.text_content("#hint-requirements\\.min_overlap") == "from 0 to 0.99"
    assert "below 0.95" in page.text_content("#explore-hint")
    before = {p: p.stat().st_mtime_ns for p in site.rglob("*")}
    for typed, plain in (("-1", "GSD must be above 0 and at most 100, not -1"),
                         ("abc", "GSD must be a number above 0 and at most 100, e.g. 2.0")):
        page.fill("#f-requirements\\.gsd_cm", typed)
        page.click("#save-btn")
        page.wait_for_function("document.getElementById('err-requirements.gsd_cm').textContent"
                               f".startsWith({json.dumps(plain[:5])})")
        shown = page.text_content("#err-requirements\\.gsd_cm")
        assert shown.startswith(plain) and shown.endswith(" (requirements.gsd_cm)"), shown
        # The loader's line for the same value, in a mission of our own, is the tooltip.
        bad = tmp_path / "bad.toml"
        bad.write_text((site / "house.toml").read_text().replace(
            "gsd_cm = 2.0", f"gsd_cm = {typed if typed != 'abc' else json.dumps(typed)}"))
        with pytest.raises(InputError) as exc:
            load_mission(bad)
        reason = str(exc.value).split("requirements.gsd_cm: ", 1)[1]
        assert page.get_attribute("#err-requirements\\.gsd_cm", "title").endswith(
            "requirements.gsd_cm: " + reason)
    page.click("#plan-btn")                         # Plan validates the same way
    page.wait_for_function("document.getElementById('form-msg').textContent.includes('GSD')")
    page.screenshot(path=str(tmp_path / "bad_form.png"))
    after = {p: p.stat().st_mtime_ns for p in site.rglob("*")}
    assert after == before, "a rejected form wrote to the site folder"
    page.fill("#f-requirements\\.gsd_cm", "2,0")   # a decimal comma: saved as 2.0
    page.click("#save-btn")
    page.wait_for_function("document.getElementById('form-msg').textContent.startsWith('saved')")
    assert "gsd_cm = 2.0" in (site / "mission.toml").read_text()
    assert page.input_value("#f-requirements\\.gsd_cm") == "2.0"
    assert not DIALOGS


def _watch_phases(page) -> None:
    page.evaluate("""window.gcsPhases = []; new MutationObserver(() => {
        const p = document.getElementById('phase').dataset.phase;
        if (p && window.gcsPhases[window.gcsPhases.length - 1] !== p) window.gcsPhases.push(p);
        }).observe(document.getElementById('phase'), {attributes: true})""")


def _connect_upload_fly_to_the_end(page, url: str, shots: Path, shot: str, gates_s: float,
                                   upload_s: float, start_s: float, flight_s: float,
                                   in_flight=None) -> int:
    """Connect to ``url`` (every readiness gate passes), upload (verified), fly (confirmed
    in-page); ``in_flight(page)`` and a screenshot once past item 3, then wait until the
    flight's last item is reached. Returns the item count."""
    assert "connect the vehicle first" in page.get_attribute("#fly-btn", "title")
    page.fill("#url", url)
    page.click("#connect-btn")
    for gate in ("link", "gps", "home", "armable", "home_distance"):
        page.wait_for_selector(f"#gates li[data-gate='{gate}'].ok", timeout=gates_s * 1000)
    # Before arming: a mode the operator reads (not MAVSDK's UNKNOWN), Pause / RTL disabled
    # with the reason.
    assert "UNKNOWN" not in page.text_content("#tel-mode")
    assert page.get_attribute("#hold-btn", "title") == "the vehicle is not flying"
    page.click("#upload-btn")
    page.wait_for_selector("#upload-msg[data-verified='1']", timeout=upload_s * 1000)
    _watch_phases(page)
    page.click("#fly-btn")
    _hold_to_confirm(page, "Arm and fly")
    page.wait_for_function("+document.getElementById('tel-item').dataset.current > 3",
                           timeout=start_s * 1000)
    if in_flight is not None:
        in_flight(page)
    _doc_shot(page, shots, shot)
    page.wait_for_selector("#tel-item[data-complete='1']", timeout=flight_s * 1000)
    cur = int(page.get_attribute("#tel-item", "data-current"))
    total = int(page.get_attribute("#tel-item", "data-total"))
    assert cur >= total - 1
    # From Fly to the air, the page said what the flight was doing; at the end, that it is
    # complete.
    phases = page.evaluate("window.gcsPhases")
    assert any(p.startswith("checking that the vehicle is ready") for p in phases), phases
    assert any(p == "arming" for p in phases) and phases.index("arming") < len(phases) - 1
    page.wait_for_selector("#phase[data-level='good']", timeout=30_000)
    assert page.text_content("#phase").startswith("flight complete"), page.text_content("#phase")
    return total


def _cockpit_fits(page) -> None:
    """In flight: map, strip and Pause / Resume / RTL / Land in the viewport of a 1366×768
    laptop and a 1280×800 tablet, no page scroll; the form folded away and locked; the
    buttons follow the vehicle (Fly disabled with the reason, Pause enabled)."""
    for size in (LAPTOP, TABLET):
        page.set_viewport_size(size)
        page.wait_for_timeout(300)
        assert not _inside_viewport(page, *COCKPIT), (size, _inside_viewport(page, *COCKPIT))
    page.set_viewport_size(LAPTOP)
    # The strip's figures: time to finish, distance to home, battery with its time left.
    assert re.fullmatch(r"\d+:\d\d min", page.text_content("#tel-finish"))
    assert re.fullmatch(r"\d+ m", page.text_content("#tel-home"))
    assert re.fullmatch(r"\d+ % · ~\d+ min", page.text_content("#tel-battery"))
    assert page.evaluate("document.getElementById('req-panel').open") is False
    assert page.is_disabled("#f-requirements\\.gsd_cm")
    assert page.get_attribute("#fly-btn", "title") == "the vehicle flies"
    assert page.is_enabled("#hold-btn") and page.is_enabled("#rtl-btn")
    assert page.is_disabled("#plan-btn") and "locked" in page.get_attribute("#plan-btn", "title")


def test_plan_verdict_compare_and_a_refused_click(page, app, planned, shots):
    """The plan in the operator's terms: a verdict per requirement, green / amber / red (the
    share of the target at the required GSD, the predicted completeness, one model, minutes and
    batteries, restricted metres), the planner's warnings on the page, baselines by readable
    names; two plans ticked: both paths on the map and what changed; the path's altitude on the
    map over the roofs; a click the target extraction refuses keeps the target."""
    name, plan_dir, _, _ = planned
    _, site = app
    plan = json.loads((plan_dir / "plan.json").read_text())
    pred = plan["metrics"]["predicted"]
    rows = {r["data-key"]: r for r in page.eval_on_selector_all(
        "#verdict tr", "(rs) => rs.map((r) => ({'data-key': r.dataset.key, level: "
        "r.dataset.level, text: r.textContent}))")}
    assert {"gsd", "complete", "model", "time", "restricted", "length", "safety"} <= set(rows)
    share = round(100 * pred["fraction_distance_le_dmax"])
    assert f"{share} % of the target at ≤ 2 cm GSD" in rows["gsd"]["text"]
    assert rows["gsd"]["level"] == ("good" if share >= 90 else "warn" if share >= 70 else "bad")
    seg = np.load(plan_dir / "plan_data.npz")["surface_segments"]
    assert f"{round(100 * np.mean(seg >= 3))} % of the target seen from ≥ 3 directions" in \
        rows["complete"]["text"]
    assert rows["model"]["text"].endswith(f"yes: all {plan['metrics']['images']} photos connect")
    assert "1 battery" in rows["time"]["text"] and rows["time"]["level"] == "good"
    assert page.get_attribute("#verdict", "data-level") in ("good", "warn", "bad")
    # The House plan's one warning (the survey-edge buffer the mission accepts), on the page.
    warned = page.text_content("#plan-warnings")
    assert "survey_edge_buffer_m = 3 m" in warned, warned
    assert json.loads((plan_dir / "warnings.json").read_text())["warnings"]
    labels = page.eval_on_selector_all("#baselines tr",
                                       "(rs) => rs.map((r) => r.cells[0].textContent)")
    assert "orbit: 37 m radius at 20 m, 100 photos" in labels and not any("_" in t for t in labels)
    # Altitude on the map: the waypoints over the house's roofs are labelled above them.
    over = page.evaluate("window.gcsMap.altLabels.filter((l) => l.under === 'building')")
    assert over and all(lab["clearance"] > 0 for lab in over), over

    # A refused click: the reason beside it, the target (highlight and seed) as it was.
    seed = page.input_value("#f-target\\.seed_enu_m")
    _pick_target(page, 14.0, -14.0, shots)
    assert "is not on a building" in page.text_content("#target-error")
    assert page.evaluate("!!window.gcsMap.target.footprint")
    assert page.input_value("#f-target\\.seed_enu_m") == seed

    # A second plan beside it (the same plan at λ 0.5, 53 m longer, 15 more photos, shifted by
    # 4 m so that both paths show, planned from a mission with GSD 2.5 cm), then the page
    # reloaded: tick both.
    other = site / "plans" / f"{name}-lambda0.5"
    shutil.copytree(plan_dir, other, ignore=shutil.ignore_patterns("photos", "flight_log.jsonl"))
    mission = (other / "mission.toml").read_text()
    assert "gsd_cm = 2.0" in mission
    (other / "mission.toml").write_text(mission.replace("gsd_cm = 2.0", "gsd_cm = 2.5"))
    p2 = json.loads((other / "plan.json").read_text())
    p2["lambda"] = 0.5
    m2 = p2["metrics"]
    m2["path_length_m"] += 53.0
    m2["images"] += 15
    m2["flight_time_s"] += 72.0
    m2["predicted"]["certainty"] += 0.016
    for w in p2["waypoints"][1:-1]:
        w["enu_m"][0] += 4.0
    (other / "plan.json").write_text(json.dumps(p2))
    page.reload()
    page.wait_for_selector("#map[data-ready='1']", timeout=120_000)
    page.wait_for_selector("#verdict[data-level]", timeout=60_000)
    before = _count(np.asarray(_map_rgb(page, shots / "map_one.png")), COMPARE_RGB, tol=20)
    for n in (name, other.name):
        page.check(f"#plans tr[data-name='{n}'] .compare-box")
    page.wait_for_selector("#compare[data-a]", timeout=30_000)
    text = page.text_content("#compare")
    assert text.startswith("λ 1 → 0.5: +53 m, +15 photos, +1.2 min, certainty +0.016"), text
    after = _count(np.asarray(_map_rgb(page, shots / "map_compare.png")), COMPARE_RGB, tol=20)
    assert after > before + 200, (before, after)
    _doc_shot(page, shots, "compare")
    for n in (name, other.name):
        page.uncheck(f"#plans tr[data-name='{n}'] .compare-box")
    # Selecting a plan shows the values it was planned with in the form (not another's).
    for n, gsd in ((other.name, "2.5"), (name, "2.0")):
        page.click(f"#plans tr[data-name='{n}'] .select-btn")
        page.wait_for_function(f"document.getElementById('f-requirements.gsd_cm').value === "
                               f"'{gsd}'", timeout=30_000)
        assert f"plans/{n} was planned with" in page.text_content("#form-msg")
    page.wait_for_selector(f"#plans tr.selected[data-name='{name}']")
    shutil.rmtree(other)
    assert not DIALOGS


def _map_rgb(page, path: Path) -> np.ndarray:
    from PIL import Image
    page.locator("#map").screenshot(path=str(path))
    return np.asarray(Image.open(path).convert("RGB")).astype(np.int64)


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
        _connect_upload_fly_to_the_end(page, sim.url, shots, "flying", gates_s=60,
                                       upload_s=60, start_s=60, flight_s=400,
                                       in_flight=_cockpit_fits)
        assert int(page.get_attribute("#tel-photos", "data-captures")) == captures
        assert page.text_content("#tel-photos").startswith(f"{captures}/{captures}")
        # The battery gate follows the battery (it was read once, at connect).
        assert page.get_attribute("#tel-battery", "data-pct") is not None
        page.wait_for_function("document.querySelector(\"#gates li[data-gate='battery']\")"
                               ".textContent === 'battery: ' + "
                               "document.getElementById('tel-battery').dataset.pct + ' %'",
                               timeout=10_000)
        _watch_download = "window.gcsDl = []; new MutationObserver(() => window.gcsDl.push(" \
            "document.getElementById('download-msg').textContent)).observe(" \
            "document.getElementById('download-msg'), {childList: true, characterData: true, " \
            "subtree: true})"
        page.evaluate(_watch_download)
        page.click("#download-btn")
        page.wait_for_selector("#download-msg[data-count]", timeout=300_000)
        assert int(page.get_attribute("#download-msg", "data-count")) == captures
        assert any(f"/ {captures} photos" in t for t in page.evaluate("window.gcsDl"))
        assert len(list((plan_dir / "photos").glob("*.jpg"))) == captures

        def thumbnails() -> None:
            shown = page.locator("#photos img").count()
            assert shown == min(captures, 48)
            if captures > 48:
                assert f"show all {captures}" in page.text_content("#photos-more")
                page.click("#photos-more")
                assert page.locator("#photos img").count() == captures
        thumbnails()
        page.screenshot(path=str(shots / "flown.png"), full_page=True)
        # A reload shows the flown track, the thumbnails and the flight's state again.
        track = page.evaluate("window.gcsMap.track.length")
        page.reload()
        page.wait_for_selector("#map[data-ready='1']", timeout=120_000)
        page.wait_for_function("window.gcsMap.track.length > 10", timeout=30_000)
        assert page.evaluate("window.gcsMap.track.length") >= 0.5 * track
        thumbnails()
        assert page.get_attribute("#tel-item", "data-complete") == "1"
        assert page.text_content("#tel-photos").startswith(f"{captures}/{captures}")
        assert page.text_content("#phase").startswith("flight complete")
        page.click("#disconnect-btn")
        page.wait_for_function("!document.querySelector(\"#gates li[data-gate='link'].ok\")")
    kinds = [json.loads(line)["kind"] for line in (plan_dir / "flight_log.jsonl").open()]
    assert "sortie_end" in kinds and "download" in kinds
    assert not DIALOGS


def test_target_by_double_click_in_the_3d_view(page, planned, shots):
    """A double-click on the house in the meshcat view (a ray from its camera through the pixel,
    the first proxy point within 0.5 m) becomes the target seed, as a click on the map does."""
    if page.get_attribute("#view3d-btn", "aria-pressed") != "true":    # hidden in flight
        page.click("#view3d-btn")
        page.wait_for_timeout(1000)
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
    return page.get_attribute("#tel-mode", "data-mode")


def _wait_mode(page, mode: str, timeout_ms: int = 30_000) -> None:
    page.wait_for_function(f"document.getElementById('tel-mode').dataset.mode === '{mode}'",
                           timeout=timeout_ms)


def test_pause_resume_rtl_and_telemetry_while_planning(page, app, planned, shots, tmp_path):
    """A second plan runs while the vehicle flies: telemetry keeps reaching the page within
    0.5 s, a third request is refused (the Plan button says why), Cancel stops the plan and
    leaves no folder; then the terminal view's keys: p pauses (no confirmation), r resumes, h
    asks for RTL in-page, and while that confirmation is open the telemetry keeps coming."""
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
        _hold_to_confirm(page, "Arm and fly")
        page.wait_for_function("+document.getElementById('tel-item').dataset.current > 3",
                               timeout=60_000)
        page.evaluate("window.gcsStats.telemetry = []; window.gcsStats.sent = []")
        # A second request while one runs: the button says why it is off, the API refuses.
        assert page.is_disabled("#plan-btn")
        assert "is running" in page.get_attribute("#plan-btn", "title")
        refused = page.evaluate("""fetch('/api/plan', {method: 'POST', headers: {'Content-Type':
            'application/json'}, body: JSON.stringify({form: {}})}).then(async (r) =>
            [r.status, (await r.json()).error])""")
        assert refused[0] == 409 and "is running" in refused[1], refused
        page.wait_for_timeout(8000)
        times, sent = map(np.array, page.evaluate("[window.gcsStats.telemetry, "
                                                  "window.gcsStats.sent]"))
        stage = page.get_attribute("#plan-progress", "data-stage")
        assert page.get_attribute("#plan-progress", "data-done") is None, "the plan ended early"
        page.click("#plan-panel > summary")         # folded away in flight
        page.click("#cancel-btn")
        page.wait_for_selector("#plan-progress[data-cancelled]", timeout=30_000)
        cancelled = page.get_attribute("#plan-progress", "data-cancelled")
        assert cancelled != name and not (plan_dir.parent / cancelled).exists(), \
            "a cancelled plan left files"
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

        page.evaluate("document.activeElement && document.activeElement.blur()")   # not a field
        page.keyboard.press("p")                    # pause: no confirmation
        _wait_mode(page, "HOLD")
        assert page.is_disabled("#hold-btn") and page.is_enabled("#resume-btn")
        held = int(page.get_attribute("#tel-item", "data-current"))
        page.wait_for_timeout(1500)
        assert int(page.get_attribute("#tel-item", "data-current")) == held
        page.screenshot(path=str(shots / "paused.png"))
        page.keyboard.press("r")
        _wait_mode(page, "MISSION")
        page.wait_for_function(f"+document.getElementById('tel-item').dataset.current > {held}",
                               timeout=60_000)
        # RTL asks in-page; while the confirmation is open the page goes on: telemetry
        # arrives and the vehicle moves on the map (the browser's confirm() stopped it 3.2 s).
        page.keyboard.press("h")
        page.wait_for_selector("#confirm:not([hidden])", timeout=10_000)
        n0, enu0 = page.evaluate("[window.gcsStats.telemetry.length, window.gcsMap.vehicle.enu]")
        page.wait_for_timeout(3000)
        n1, enu1 = page.evaluate("[window.gcsStats.telemetry.length, window.gcsMap.vehicle.enu]")
        assert n1 - n0 >= 10, (n0, n1)
        assert np.hypot(enu1[0] - enu0[0], enu1[1] - enu0[1]) > 0.5, (enu0, enu1)
        assert _mode(page) == "MISSION"             # nothing sent before the hold
        _doc_shot(page, shots, "confirm")
        _hold_to_confirm(page, "Return to launch")
        _wait_mode(page, "RETURN_TO_LAUNCH")
        # The vehicle lands at home before the last item: fly() reports the early end.
        page.wait_for_function("document.getElementById('log').textContent.includes('ended "
                               "early')", timeout=120_000)
        page.wait_for_selector("#phase[data-level='bad']", timeout=30_000)
        page.click("#disconnect-btn")
    page.fill("#f-viewpoints\\.grid_spacing_m", "3.0")
    actions = [r.get("name") for r in map(json.loads, (plan_dir / "flight_log.jsonl").open())
               if r["kind"] == "action"]
    assert actions[-3:] == ["hold", "resume", "rtl"], actions
    assert not DIALOGS


def _fly_and_download(page, sim, captures: int) -> None:
    """Connect, pass the gates, upload (verified), fly to the end, download every photo."""
    page.fill("#url", sim.url)
    page.click("#connect-btn")
    for gate in ("link", "gps", "home", "armable", "home_distance"):
        page.wait_for_selector(f"#gates li[data-gate='{gate}'].ok", timeout=60_000)
    page.click("#upload-btn")
    _hold_to_confirm(page, "not checked")           # an unchecked survey: confirmed first
    page.wait_for_selector("#upload-msg[data-verified='1']", timeout=60_000)
    page.click("#fly-btn")
    _hold_to_confirm(page, "not checked")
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
        _doc_shot(page, shots, "explored")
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
    gates, upload verified (PX4 reads the mission back), fly to the last item with every photo
    confirmed by the simulated camera beside PX4 (gcs.sim.payload, photos at 1/4 size). Its
    own app process on a copy of the planned site (the module's app has flown the simulator)."""
    from gcs.sitl import PayloadOptions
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
          start_px4(plan, tmp_path, speed=10.0, payload=PayloadOptions(
              tmp_path / "camera", plan_dir=plan_dir, photo_scale=0.25)) as px4,
          _disconnected_after(page)):
        total = _connect_upload_fly_to_the_end(page, px4.url, shots, "flying_px4",
                                               gates_s=120, upload_s=300, start_s=120,
                                               flight_s=500)
    recs = [json.loads(line) for line in (plan_dir / "flight_log.jsonl").open()]
    assert [r["kind"] for r in recs if r["kind"] in ("params", "upload")] == ["params",
                                                                               "upload"]
    end = next(r for r in recs if r["kind"] == "sortie_end")
    assert not end["interrupted"] and end["reached"] == total
