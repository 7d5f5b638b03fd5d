"""gcs.preview: scene geometry, plan-dir validation, static HTML (offline), live updates, and a
headless-Chromium screenshot that must show the path and the label colours."""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import umsgpack
from view_fixtures import make_plan_dir

from gcs import preview as P
from planning import labels as L
from planning.camera import forward_from_yaw_pitch
from planning.errors import InputError
from planning.plan_file import read_plan_dir

CHROMIUM = "/usr/bin/chromium"


@pytest.fixture(scope="module")
def plan_dir(tmp_path_factory) -> Path:
    return make_plan_dir(tmp_path_factory.mktemp("plan"))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie still answers kill(0); its state in /proc says it is gone.
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False


def _commands(html: str) -> list[dict]:
    """Decode the meshcat commands embedded in a static HTML file (msgpack in data: URLs)."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


# ------------------------------------------------------------------------------ geometry
def test_tube_mesh_surrounds_each_segment_at_its_radius():
    pts = np.array([[0.0, 0, 0], [10, 0, 0], [10, 0, 0], [10, 5, 5]])   # one repeated point
    v, f = P.tube_mesh(pts, 0.5)
    assert len(v) == 2 * 8 and len(f) == 2 * 8             # zero-length segment dropped
    a, b = pts[0], pts[1]
    first = v[:8]
    d = (b - a) / np.linalg.norm(b - a)
    off = first - a - ((first - a) @ d)[:, None] * d
    np.testing.assert_allclose(np.linalg.norm(off[:4], axis=1), 0.5)
    assert f.max() < len(v)


def test_frustum_opens_along_the_optical_axis():
    pos = np.array([[1.0, 2.0, 10.0]])
    for yaw, pitch in ((0.0, 0.0), (90.0, -30.0), (225.0, -90.0)):
        seg = P.frustum_segments(pos, [yaw], [pitch], None, depth_m=2.0)
        corners = seg[[1, 5, 9, 13]]                       # apex->corner ends
        centre = corners.mean(0)
        fwd = forward_from_yaw_pitch(yaw, pitch)
        np.testing.assert_allclose((centre - pos[0]) / np.linalg.norm(centre - pos[0]), fwd,
                                   atol=1e-9)


def test_prism_caps_cover_a_concave_polygon_exactly():
    ell = np.array([[0, 0], [6, 0], [6, 2], [2, 2], [2, 5], [0, 5]], dtype=float)  # area 18
    v, f = P.prism_mesh(ell, 0.0, 3.0)
    tri = v[f]
    horiz = np.abs(tri[:, 0, 2] - tri[:, 1, 2]) + np.abs(tri[:, 1, 2] - tri[:, 2, 2]) == 0
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
    assert area[horiz].sum() == pytest.approx(2 * 18.0)    # top and bottom cap
    assert area[~horiz].sum() == pytest.approx(3.0 * 22.0)  # walls: height x perimeter


def test_scene_items_colour_the_proxy_by_label_and_hide_the_graph(plan_dir):
    pd = read_plan_dir(plan_dir)
    items = {it.path: it for it in P.scene_items(pd)}
    for name in ("proxy", "surface", "path", "frustums", "home", "graph/edges"):
        assert name in items
    assert not items["graph/edges"].visible and items["path"].visible
    assert any(k.startswith("zones/prohibited/") for k in items)
    assert any(k.startswith("zones/restricted/") for k in items)
    col = items["proxy"].obj.geometry.color.T
    np.testing.assert_allclose(col * 255, L.colors_for(pd.data["proxy_labels"]), atol=0.01)
    n_capture = pd.plan.images
    assert items["frustums"].obj.geometry.position.shape[1] == 20 * n_capture
    np.testing.assert_allclose(items["home"].transform[:3, 3], pd.plan.vehicle.home_enu_m)


def test_surface_colours_follow_segments(plan_dir):
    pd = read_plan_dir(plan_dir)
    c = P.surface_colors(pd, "segments")
    seg = pd.data["surface_segments"]
    np.testing.assert_allclose(c[seg == 0][0] * 255, P.SEGMENT_RGB[0])
    np.testing.assert_allclose(c[seg >= 3][0] * 255, P.SEGMENT_RGB[3])
    g = P.surface_colors(pd, "gsd")
    assert g.shape == (len(seg), 3) and np.isfinite(g).all()
    with pytest.raises(InputError, match="allowed: segments, gsd"):
        P.surface_colors(pd, "nonsense")


# ----------------------------------------------------------------------- bad plan dirs
@pytest.mark.parametrize("breakage, message", [
    ("nodir", "not a plan directory"),
    ("nojson", "plan.json: missing"),
    ("badjson", "plan.json: not readable JSON"),
    ("nokey", "plan.json: waypoints: missing"),
    ("badwp", "waypoints[1].lat_deg: missing"),
    ("badnpz", "plan_data.npz: not a readable .npz archive"),
    ("badedge", "plan_data.npz: edges: edge index outside nodes_enu"),
])
def test_bad_plan_dir_names_the_file_and_key(tmp_path, breakage, message):
    d = make_plan_dir(tmp_path / "p")
    plan = json.loads((d / "plan.json").read_text())
    if breakage == "nodir":
        d = tmp_path / "absent"
    elif breakage == "nojson":
        (d / "plan.json").unlink()
    elif breakage == "badjson":
        (d / "plan.json").write_text('{"frame": ')
    elif breakage == "nokey":
        del plan["waypoints"]
        (d / "plan.json").write_text(json.dumps(plan))
    elif breakage == "badwp":
        del plan["waypoints"][1]["lat_deg"]
        (d / "plan.json").write_text(json.dumps(plan))
    elif breakage == "badnpz":
        (d / "plan_data.npz").write_bytes(b"PK\x03\x04 truncated")
    elif breakage == "badedge":
        data = dict(np.load(d / "plan_data.npz"))
        data["edges"] = data["edges"] + 1000
        np.savez(d / "plan_data.npz", **data)
    with pytest.raises(InputError, match=re.escape(message)):
        P.write_static_html(d)
    assert not (d / "preview.html").exists()


# ---------------------------------------------------------------- static and live viewer
def test_static_html_is_self_contained_and_holds_the_scene(plan_dir, tmp_path):
    out = P.write_static_html(plan_dir, tmp_path / "p.html")
    html = out.read_text()
    urls = set(re.findall(r"https?://[^\s\"'<>)]+", html))
    assert all(u.startswith("http://www.w3.org/") for u in urls), urls   # XML namespaces only
    assert not re.search(r"<script[^>]+src=", html) and "<link" not in html
    cmds = _commands(html)
    paths = {c.get("path") for c in cmds}
    assert {"/meshcat/proxy", "/meshcat/path", "/meshcat/frustums"} <= paths
    hidden = [c for c in cmds if c["type"] == "set_property" and c["property"] == "visible"]
    assert {c["path"] for c in hidden} == {"/meshcat/graph/edges", "/meshcat/graph/nodes"}


def test_live_preview_updates_and_stops_its_server(plan_dir):
    with P.LivePreview(plan_dir) as lp:
        pid = lp.server_pid
        assert lp.url.startswith("http://127.0.0.1:") and _alive(pid)
        lp.update_vehicle([3.0, 4.0, 8.0], yaw_deg=90.0)
        lp.mark_reached(2)
        lp.mark_reached(2)
        lp.add_photo([3.0, 4.0, 8.0])
        lp.add_photo([5.0, 4.0, 8.0])
        cmds = _commands(lp.static_html())
    assert not _alive(pid)
    tf = [c for c in cmds if c["type"] == "set_transform" and c["path"] == "/meshcat/live/vehicle"]
    M = np.asarray(tf[-1]["matrix"], dtype=float).reshape(4, 4).T   # three.js: column-major
    np.testing.assert_allclose(M[:3, 3], [3, 4, 8])
    np.testing.assert_allclose(M[:3, :3] @ [0, 1, 0], [1, 0, 0], atol=1e-6)  # nose -> east
    reached = [c for c in cmds if c.get("path", "").startswith("/meshcat/live/reached/")]
    assert {c["path"] for c in reached} == {"/meshcat/live/reached/2"}
    photos = [c for c in cmds if c.get("path") == "/meshcat/live/photos"][-1]
    pos = photos["object"]["geometries"][0]["data"]["attributes"]["position"]
    xyz = np.frombuffer(pos["array"].data, dtype=np.float32).reshape(-1, 3)
    np.testing.assert_allclose(xyz, [[3, 4, 8], [5, 4, 8]])
    assert lp.photos_enu.shape == (2, 3) and lp.reached == {2}


def test_live_preview_stops_its_server_when_the_plan_is_bad(tmp_path):
    with pytest.raises(InputError):
        P.LivePreview(tmp_path)              # no plan.json: fails before any server starts


# ------------------------------------------------------------------------------ browser
def _screenshot(html: Path, png: Path, profile: Path) -> np.ndarray:
    from PIL import Image

    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--no-first-run", f"--user-data-dir={profile}", "--virtual-time-budget=5000",
           "--proxy-server=127.0.0.1:9",            # any network request would fail
           "--window-size=1000,700", f"--screenshot={png}", html.as_uri()]
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    return np.asarray(Image.open(png).convert("RGB")).astype(np.int64)


@pytest.mark.browser
@pytest.mark.skipif(not shutil.which(CHROMIUM), reason="Debian package chromium not installed")
def test_browser_draws_path_and_labels(plan_dir, tmp_path):
    from gcs.preview.viewer import _Viewer

    empty_html = tmp_path / "empty.html"
    viewer = _Viewer()                        # meshcat's own background, grid and axes only
    try:
        empty_html.write_text(viewer.static_html())
    finally:
        viewer.close()
    html = P.write_static_html(plan_dir, tmp_path / "preview.html")
    ref = _screenshot(empty_html, tmp_path / "empty.png", tmp_path / "prof1")
    img = _screenshot(html, tmp_path / "scene.png", tmp_path / "prof2")
    changed = np.abs(img - ref).max(axis=2) > 30
    assert changed.mean() > 0.10, f"only {changed.mean():.1%} of pixels differ from background"

    def count(rgb, tol=20):
        return int(((np.abs(img - np.array(rgb)).max(axis=2) <= tol) & changed).sum())

    assert count(P.PATH_RGB) > 500                       # the path tube
    assert count(L.COLORS[L.LOW_VEGETATION]) > 500       # lawn points of the proxy
    assert count(P.HOME_RGB) > 50                        # home marker
    assert count(L.COLORS[L.BUILDING], tol=40) > 200     # roof points / prohibited building


def test_live_preview_follows_the_monitors_flight_state(plan_dir):
    """The link's FlightState drives the view: vehicle pose, reached waypoints, photos."""
    from gcs.mission_items import build_items
    from gcs.monitor import FlightState

    pd = read_plan_dir(plan_dir)
    items = build_items(pd.plan)
    wps = pd.plan.waypoints
    first_view = next(i for i, w in enumerate(wps) if w.capture)
    # Items up to and including the first viewpoint's capture.
    n = next(k for k, it in enumerate(items) if it.command == 2000) + 1
    with P.LivePreview(plan_dir) as lp:
        s = FlightState(sortie=1, items=items, total=len(items))
        w = wps[first_view]
        s.lat_deg, s.lon_deg, s.alt_m = w.lat_deg, w.lon_deg, w.alt_m - 3.0
        lp.follow(s)
        s.alt_m, s.reached, s.captures = w.alt_m, n, 1
        lp.follow(s)
        lp.follow(s)                                   # same state again: nothing new
        assert first_view in lp.reached
        assert lp.reached <= set(range(first_view + 1))
        np.testing.assert_allclose(lp.photos_enu, [w.enu_m], atol=0.01)
        cmds = _commands(lp.static_html())
    tf = [c for c in cmds if c["type"] == "set_transform" and c["path"] == "/meshcat/live/vehicle"]
    M = np.asarray(tf[-1]["matrix"], dtype=float).reshape(4, 4).T
    np.testing.assert_allclose(M[:3, 3], w.enu_m, atol=0.01)
