"""3D preview of a plan directory in meshcat: what will be flown, where, and how well it sees.

The scene is built as a list of :class:`SceneItem` (meshcat path, meshcat object, visible) by
pure functions over a plan directory read by :mod:`planning.plan_file` (docs/CONTRACTS.md), in the
mission's ENU frame (meshcat is z-up like ENU, so no axis swap):

- ``proxy``        the proxy cloud coloured by semantic label (paper Fig. 3 palette);
- ``surface``      the target's surface points coloured by predicted quality (distinct
                   observation segments, paper Fig. 10a, or achieved GSD);
- ``zones``        prohibited (red) and restricted (orange) zones as translucent prisms;
- ``graph``        camera-graph edges coloured by w_sem (hidden at start; toggle it in the
                   viewer's "Scene" menu) and ``nodes`` coloured by reward (hidden);
- ``path``         the flight path as a tube, ``frustums`` one camera pyramid per capture,
                   ``home`` a marker at the home point.

:func:`write_static_html` renders the scene with meshcat's own ``static_html`` (the viewer's
JavaScript inlined, the scene as data: URLs, so the file opens offline).
:class:`LivePreview` keeps a viewer open and adds the vehicle, reached items and photo
positions while ``gcs fly`` runs. meshcat's zmq server is a child process that outlives the
Visualizer; it is always stopped here by its pid.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import signal
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from planning import labels as L
from planning.camera import CameraIntrinsics, rotation_world_from_camera
from planning.errors import InputError
from planning.io_util import write_text
from planning.plan_file import PlanDir, Zones, read_plan_dir

log = logging.getLogger(__name__)

# Display colours (RGB 0-255) of the plan overlays; chosen apart from the label palette so a
# screenshot can tell them apart.
PATH_RGB = (255, 0, 255)
FRUSTUM_RGB = (20, 20, 20)
HOME_RGB = (0, 200, 255)
PROHIBITED_RGB = (230, 0, 0)
RESTRICTED_RGB = (255, 140, 0)
VEHICLE_RGB = (255, 255, 0)
REACHED_RGB = (0, 255, 0)
PHOTO_RGB = (255, 255, 255)
# Distinct observation segments 0, 1, 2, >=3 (viridis ends: dark purple = unseen, yellow = ok).
SEGMENT_RGB = ((68, 1, 84), (59, 82, 139), (33, 145, 140), (253, 231, 37))

PATH_TUBE_RADIUS_M = 0.2
RESTRICTED_SLAB_M = 1.0
ZONE_ABOVE_PATH_M = 3.0
WAYPOINT_MATCH_M = 1.5       # a reached mission item is the plan waypoint this close to it      # prohibited walls end this far above the path (or at the ceiling)
FRUSTUM_DEPTH_M = 2.5
PROXY_POINT_SIZE_M = 0.35
SURFACE_POINT_SIZE_M = 0.3
COLOR_BY = ("segments", "gsd")
# More proxy points than this are thinned for display (24 bytes each in the page, base64 on top).
PROXY_MAX_POINTS = 400_000


# A plan directory is read by planning.plan_file.read_plan_dir (validated; plan_data.npz checked
# to belong to the plan).
def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and bool(np.isfinite(v))


# ------------------------------------------------------------------------------- geometry
def tube_mesh(points_enu: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """A square-section tube along a polyline: (4·2·S, 3) vertices, (8·S, 3) triangles.

    Lines in WebGL are one pixel wide whatever linewidth says; a tube stays visible at any
    zoom. Zero-length segments are dropped.
    """
    p = np.asarray(points_enu, dtype=np.float64).reshape(-1, 3)
    a, b = p[:-1], p[1:]
    d = b - a
    keep = np.linalg.norm(d, axis=1) > 1e-9
    a, b, d = a[keep], b[keep], d[keep]
    if len(a) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    helper = np.where(np.abs(d[:, 2:3]) > 0.9, [[1.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]])
    u = np.cross(d, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(d, u)
    offs = np.stack([u + v, u - v, -u - v, -u + v], axis=1) * (radius_m / np.sqrt(2))  # (S,4,3)
    verts = np.concatenate([a[:, None] + offs, b[:, None] + offs], axis=1)           # (S,8,3)
    quad = []
    for k in range(4):
        k2 = (k + 1) % 4
        quad += [(k, k2, 4 + k2), (k, 4 + k2, 4 + k)]
    base = (np.arange(len(a)) * 8)[:, None, None]
    faces = (base + np.array(quad)[None]).reshape(-1, 3)
    return verts.reshape(-1, 3), faces


def frustum_segments(positions_enu: np.ndarray, yaw_deg: np.ndarray, pitch_deg: np.ndarray,
                     camera: CameraIntrinsics | None, depth_m: float = FRUSTUM_DEPTH_M
                     ) -> np.ndarray:
    """(n·16, 3) line-segment endpoints: apex-to-corner edges and the image rectangle.

    The top edge of each image rectangle is drawn twice as a small tick above it so the
    operator sees which way is up.
    """
    pos = np.asarray(positions_enu, dtype=np.float64).reshape(-1, 3)
    if len(pos) == 0:
        return np.zeros((0, 3))
    hx, hy = camera.half_fov_rad if camera else (np.radians(35.0), np.radians(25.0))
    R = rotation_world_from_camera(np.asarray(yaw_deg, float), np.asarray(pitch_deg, float))
    corners_cam = np.array([[-np.tan(hx), -np.tan(hy), 1.0], [np.tan(hx), -np.tan(hy), 1.0],
                            [np.tan(hx), np.tan(hy), 1.0], [-np.tan(hx), np.tan(hy), 1.0]])
    corners = pos[:, None] + depth_m * np.einsum("nij,kj->nki", R, corners_cam)   # (n,4,3)
    tip = pos + depth_m * (R @ np.array([0.0, -1.6 * np.tan(hy), 1.0]))           # up tick
    segs = []
    for k in range(4):
        segs += [pos, corners[:, k]]
        segs += [corners[:, k], corners[:, (k + 1) % 4]]
    segs += [corners[:, 0], tip, tip, corners[:, 1]]
    return np.stack(segs, axis=1).reshape(-1, 3)


def prism_mesh(polygon_xy: np.ndarray, z0_m: float, z1_m: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """A vertical prism over a simple polygon: vertices (2n, 3) and triangles (caps + walls)."""
    import shapely

    poly = np.asarray(polygon_xy, dtype=np.float64).reshape(-1, 2)
    if len(poly) > 1 and np.allclose(poly[0], poly[-1]):
        poly = poly[:-1]
    n = len(poly)
    if n < 3:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    try:
        tris = shapely.constrained_delaunay_triangles(shapely.make_valid(shapely.Polygon(poly)))
    except shapely.errors.GEOSException as e:      # a self-intersecting ring: walls only
        log.warning("zone polygon not triangulated (%s); drawing its walls only", e)
        tris = shapely.GeometryCollection()
    index = {tuple(np.round(p, 9)): i for i, p in enumerate(poly)}
    cap = []
    for t in shapely.get_parts(tris):
        c = np.asarray(t.exterior.coords)[:3]
        cap.append([index.get(tuple(np.round(q, 9)), -1) for q in c])
    cap = np.array([c for c in cap if min(c) >= 0], dtype=np.int64).reshape(-1, 3)
    verts = np.concatenate([np.c_[poly, np.full(n, z0_m)], np.c_[poly, np.full(n, z1_m)]])
    i = np.arange(n)
    j = (i + 1) % n
    walls = np.concatenate([np.stack([i, j, j + n], 1), np.stack([i, j + n, i + n], 1)])
    return verts, np.concatenate([cap, cap + n, walls])


def _hex(rgb: tuple[int, int, int]) -> int:
    return (int(rgb[0]) << 16) | (int(rgb[1]) << 8) | int(rgb[2])


def surface_colors(pd: PlanDir, color_by: str = "segments") -> np.ndarray | None:
    """(J, 3) float colours in [0, 1] of the surface points, or None without surface data."""
    if color_by not in COLOR_BY:
        raise InputError(f"{color_by!r} not allowed; allowed: {', '.join(COLOR_BY)}",
                         key="--color-by")
    if color_by == "segments":
        seg = pd.array("surface_segments")
        if seg is None:
            return None
        lut = np.array(SEGMENT_RGB, dtype=np.float64) / 255.0
        return lut[np.clip(seg.astype(np.int64), 0, 3)]
    gsd = pd.array("surface_gsd_cm")
    if gsd is None:
        return None
    import matplotlib

    req = _required_gsd_cm(pd)
    # Green at the required GSD or finer, red at twice it or coarser; grey where unseen.
    t = np.clip((np.nan_to_num(gsd, nan=np.inf) / req - 1.0), 0.0, 1.0)
    c = matplotlib.colormaps["RdYlGn_r"](t)[:, :3]
    c[~np.isfinite(gsd)] = 0.3
    return c


def _required_gsd_cm(pd: PlanDir) -> float:
    """GSD the plan was made for: from d_max and the camera, else 2 cm."""
    d_max = (pd.plan.metrics.get("predicted") or {}).get("d_max_m")
    cam = pd.plan.camera
    if _is_number(d_max) and cam is not None:
        return float(cam.gsd_at(d_max)) * 100.0
    return 2.0


@dataclass(frozen=True, eq=False)
class SceneItem:
    """One meshcat object at ``path`` (under /meshcat) and whether it starts visible."""

    path: str
    obj: Any
    visible: bool = True
    transform: np.ndarray | None = None     # (4, 4) pose in ENU, identity when None


def scene_items(pd: PlanDir, color_by: str = "segments") -> list[SceneItem]:
    """Everything the preview draws, as meshcat objects in ENU (pure: no viewer needed)."""
    import meshcat.geometry as g

    items: list[SceneItem] = []
    f32 = lambda a: np.asarray(a, dtype=np.float32)

    pts, lab = pd.array("proxy_points", (3,)), pd.array("proxy_labels")
    if pts is not None and lab is not None:
        if len(pts) > PROXY_MAX_POINTS:             # keep the page light: every k-th point
            k = int(np.ceil(len(pts) / PROXY_MAX_POINTS))
            log.info("preview shows every %d-th of %d proxy points", k, len(pts))
            pts, lab = pts[::k], lab[::k]
        col = L.colors_for(lab).astype(np.float32) / 255.0
        items.append(SceneItem("proxy", g.PointCloud(f32(pts).T, col.T, size=PROXY_POINT_SIZE_M)))

    surf = pd.array("surface_points", (3,))
    scol = surface_colors(pd, color_by)
    if surf is not None and scol is not None:
        items.append(SceneItem("surface", g.PointCloud(f32(surf).T, f32(scol).T,
                                                       size=SURFACE_POINT_SIZE_M)))

    path = pd.path_enu
    top_m = _zone_top_m(pd, path)
    ground_m = float(np.percentile(pts[:, 2], 2)) if pts is not None else 0.0
    zones = pd.plan.zones or Zones()
    for kind, rgb, opacity in (("prohibited", PROHIBITED_RGB, 0.2),
                               ("restricted", RESTRICTED_RGB, 0.2)):
        for k, z in enumerate(getattr(zones, kind)):
            poly = np.asarray(z.polygon_enu, dtype=np.float64).reshape(-1, 2)
            # Prohibited: a wall up to the ceiling; restricted (allowed for limit_m): a slab.
            v, f = prism_mesh(poly, ground_m, top_m if kind == "prohibited"
                              else ground_m + RESTRICTED_SLAB_M)
            if len(f) == 0:
                continue
            name = f"zones/{kind}/{k}_{z.label or 'zone'}"
            items.append(SceneItem(name, g.Mesh(
                g.TriangularMeshGeometry(v, f),
                g.MeshBasicMaterial(color=_hex(rgb), opacity=opacity, transparent=True,
                                    depthWrite=False))))
            ring = np.r_[v[: len(poly)], v[:1]]
            items.append(SceneItem(name + "_outline", g.Line(
                g.PointsGeometry(f32(ring).T), g.LineBasicMaterial(color=_hex(rgb)))))

    nodes, edges = pd.array("nodes_enu", (3,)), pd.array("edges", (2,))
    if nodes is not None and edges is not None:
        w = pd.array("edge_w_sem")
        w = np.zeros(len(edges)) if w is None else np.asarray(w, dtype=np.float64)
        t = w / w.max() if w.max() > 0 else w
        ecol = np.c_[0.55 + 0.45 * t, 0.55 * (1 - t), 0.55 * (1 - t)]        # grey -> red
        seg = nodes[edges.reshape(-1)]
        items.append(SceneItem("graph/edges", g.LineSegments(
            g.PointsGeometry(f32(seg).T, f32(np.repeat(ecol, 2, axis=0)).T),
            g.LineBasicMaterial(vertexColors=True)), visible=False))
    if nodes is not None:
        r = pd.array("node_reward")
        import matplotlib

        t = np.zeros(len(nodes)) if r is None else (r - r.min()) / max(np.ptp(r), 1e-12)
        ncol = matplotlib.colormaps["viridis"](t)[:, :3]
        items.append(SceneItem("graph/nodes", g.PointCloud(f32(nodes).T, f32(ncol).T, size=0.4),
                               visible=False))

    v, f = tube_mesh(path, PATH_TUBE_RADIUS_M)
    if len(f):
        items.append(SceneItem("path", g.Mesh(g.TriangularMeshGeometry(v, f),
                                              g.MeshBasicMaterial(color=_hex(PATH_RGB)))))

    pos, yaw, pitch = pd.plan.captures()
    if len(pos):
        segs = frustum_segments(pos, yaw, pitch, pd.plan.camera)
        items.append(SceneItem("frustums", g.LineSegments(
            g.PointsGeometry(f32(segs).T), g.LineBasicMaterial(color=_hex(FRUSTUM_RGB)))))

    items.append(SceneItem("home", g.Mesh(g.Sphere(0.8),
                                          g.MeshBasicMaterial(color=_hex(HOME_RGB))),
                           transform=_translation(pd.plan.home_enu)))
    return items


def _zone_top_m(pd: PlanDir, path_enu: np.ndarray) -> float:
    """Height (ENU z) the prohibited walls reach: the fence ceiling, at most a little above
    the path (higher walls would only hide the path)."""
    gf = pd.plan.geofence
    ceiling = gf.max_altitude_m if gf is not None else None
    if ceiling is not None:
        top = float(ceiling) - pd.plan.frame.origin_alt_m
        if top > 0:
            return min(top, float(path_enu[:, 2].max()) + ZONE_ABOVE_PATH_M)
    return float(path_enu[:, 2].max()) + ZONE_ABOVE_PATH_M


def _translation(p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def _camera_pose(pd: PlanDir) -> tuple[np.ndarray, np.ndarray]:
    """Orbit target (scene centre) and camera offset from it, both ENU, for a 3/4 view."""
    surf = pd.array("surface_points", (3,))
    ref = surf if surf is not None else pd.path_enu
    centre = (ref.min(0) + ref.max(0)) / 2
    extent = float(np.ptp(pd.path_enu[:, :2], axis=0).max()) if len(pd.path_enu) > 1 else 20.0
    r = max(extent, 10.0) * 1.3
    return centre, np.array([-0.55 * r, -0.85 * r, 0.75 * r])


# --------------------------------------------------------------------------------- viewer
class _Viewer:
    """A meshcat Visualizer with its own zmq server, stopped by pid on close."""

    def __init__(self):
        import meshcat

        out = io.StringIO()
        with contextlib.redirect_stdout(out):      # meshcat prints its URL; we log it
            self.vis = meshcat.Visualizer()
        self.proc: subprocess.Popen | None = self.vis.window.server_proc
        self.url: str = self.vis.url()
        log.info("meshcat server pid %s at %s", self.pid, self.url)

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def draw(self, pd: PlanDir, color_by: str = "segments") -> None:
        self.vis.delete()
        for it in scene_items(pd, color_by):
            node = self.vis[it.path]
            node.set_object(it.obj)
            if it.transform is not None:
                node.set_transform(it.transform)
            if not it.visible:
                node.set_property("visible", False)
        centre, offset = _camera_pose(pd)
        self.vis["/Cameras/default"].set_transform(_translation(centre))
        # The camera object sits in meshcat's y-up "rotated" frame: (x, y, z)_enu -> (x, z, -y).
        self.vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [float(offset[0]), float(offset[2]), float(-offset[1])])

    def static_html(self) -> str:
        return self.vis.static_html()

    def close(self) -> None:
        """Stop the zmq server child by pid (the Visualizer itself cannot)."""
        if self.proc is None:
            return
        proc, self.proc = self.proc, None
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)
        for s in (proc.stdout, proc.stderr):
            if s is not None:
                s.close()
        with contextlib.suppress(Exception):
            self.vis.window.zmq_socket.close(linger=0)


def write_static_html(plan_dir: str | Path, out: str | Path | None = None,
                      color_by: str = "segments") -> Path:
    """Render DIR/preview.html (self-contained, opens offline); returns its path."""
    pd = read_plan_dir(plan_dir)
    out = Path(out) if out is not None else pd.path / "preview.html"
    viewer = _Viewer()
    try:
        viewer.draw(pd, color_by)
        html = viewer.static_html()
    finally:
        viewer.close()
    write_text(out, html)
    log.info("wrote %s (%.1f MB)", out, len(html) / 1e6)
    return out


class LivePreview:
    """A live meshcat view of a plan, for ``gcs preview`` and for ``gcs fly`` to update.

    >>> with LivePreview(plan_dir) as lp:          # doctest: +SKIP
    ...     print(lp.url)
    ...     lp.update_vehicle([1.0, 2.0, 10.0], yaw_deg=90.0)
    ...     lp.mark_reached(3)                      # index into plan.json "waypoints"
    ...     lp.add_photo([1.0, 2.0, 10.0])

    Positions are ENU metres of the plan's frame; the link converts telemetry with
    ``planning.geodesy.LocalFrame.to_enu``.
    """

    def __init__(self, plan_dir: str | Path, color_by: str = "segments", viewer=None):
        self.plan = read_plan_dir(plan_dir)
        # ``viewer``: draw into an existing _Viewer (``gcs app`` keeps one); it stays open.
        self._own_viewer = viewer is None
        self._viewer = viewer if viewer is not None else _Viewer()
        self._photos: list[np.ndarray] = []
        self._reached: set[int] = set()
        # follow(): where the flight state was at the last tick.
        self._frame = None
        self._home_alt_m: float | None = None
        self._sortie = None
        self._items_done = 0
        self._captures_done = 0
        self._last_enu: np.ndarray | None = None
        self._last_yaw = 0.0
        try:
            self._viewer.draw(self.plan, color_by)
            self._draw_vehicle_model()
        except BaseException:
            if self._own_viewer:
                self._viewer.close()
            raise

    @property
    def url(self) -> str:
        return self._viewer.url

    @property
    def server_pid(self) -> int | None:
        return self._viewer.pid

    def _draw_vehicle_model(self) -> None:
        import meshcat.geometry as g

        body = self._viewer.vis["live/vehicle"]
        body["body"].set_object(g.Box([1.0, 1.0, 0.3]),
                                g.MeshBasicMaterial(color=_hex(VEHICLE_RGB)))
        # Nose along +y (north) at yaw 0, so a yaw rotation turns it to the heading.
        nose = np.array([[0, 0, 0], [0, 1.8, 0]], dtype=np.float32).T
        body["nose"].set_object(g.Line(g.PointsGeometry(nose),
                                       g.LineBasicMaterial(color=_hex(FRUSTUM_RGB))))
        body.set_property("visible", False)

    def update_vehicle(self, enu_m, yaw_deg: float) -> None:
        """Move the vehicle marker to ``enu_m`` (3,) heading ``yaw_deg`` (clockwise from N)."""
        p = np.asarray(enu_m, dtype=np.float64).reshape(3)
        a = -np.radians(float(yaw_deg))        # clockwise from north = negative about +z
        T = _translation(p)
        T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
        node = self._viewer.vis["live/vehicle"]
        node.set_transform(T)
        node.set_property("visible", True)

    def mark_reached(self, waypoint_index: int) -> None:
        """Mark waypoint ``waypoint_index`` (index into plan.json "waypoints") as reached."""
        import meshcat.geometry as g

        wps = self.plan.plan.waypoints
        i = int(waypoint_index)
        if not 0 <= i < len(wps) or i in self._reached:
            return
        self._reached.add(i)
        node = self._viewer.vis[f"live/reached/{i}"]
        node.set_object(g.Sphere(0.5), g.MeshBasicMaterial(color=_hex(REACHED_RGB)))
        node.set_transform(_translation(np.asarray(wps[i].enu_m, dtype=np.float64)))

    def add_photo(self, enu_m) -> None:
        """Add the position (3,) ENU where a photo was taken; all photos are one point cloud."""
        import meshcat.geometry as g

        self._photos.append(np.asarray(enu_m, dtype=np.float64).reshape(3))
        pts = np.asarray(self._photos, dtype=np.float32).T
        col = np.tile(np.array(PHOTO_RGB, np.float32)[:, None] / 255.0, (1, pts.shape[1]))
        self._viewer.vis["live/photos"].set_object(g.PointCloud(pts, col, size=0.8))

    def follow(self, state) -> None:
        """Update from a ``gcs.monitor.FlightState`` (read duck-typed); fits ``on_tick``.

        The vehicle marker goes to ``lat_deg/lon_deg/alt_m`` heading along its motion (or
        ``yaw_deg`` where the state has one); each newly reached position item of
        ``state.items`` marks the plan waypoint at its position; each new capture counted in
        ``state.captures`` adds a photo where the vehicle is (it holds at the viewpoint).
        """
        if self._frame is None:
            self._frame = self.plan.plan.frame
        sortie = getattr(state, "sortie", 0)
        if sortie != self._sortie:                 # a new sortie uploads new items
            self._sortie, self._items_done, self._captures_done = sortie, 0, 0
        lat, lon, alt = (float(getattr(state, k, np.nan)) for k in ("lat_deg", "lon_deg", "alt_m"))
        if np.isfinite([lat, lon, alt]).all():
            enu = self._frame.to_enu(lat, lon, alt)[0]
            yaw = float(getattr(state, "yaw_deg", np.nan))
            if not np.isfinite(yaw) and self._last_enu is not None:
                d = enu - self._last_enu
                yaw = (float(np.degrees(np.arctan2(d[0], d[1]))) % 360.0
                       if np.hypot(d[0], d[1]) > 0.2 else self._last_yaw)
            self._last_yaw = yaw if np.isfinite(yaw) else self._last_yaw
            self._last_enu = enu
            self.update_vehicle(enu, self._last_yaw)
            for _ in range(max(0, int(getattr(state, "captures", 0)) - self._captures_done)):
                self.add_photo(enu)
            self._captures_done = max(self._captures_done, int(getattr(state, "captures", 0)))
        items = list(getattr(state, "items", []) or [])
        reached = min(int(getattr(state, "reached", 0)), len(items))
        for it in items[self._items_done:reached]:
            i = self._waypoint_at(it)
            if i is not None:
                self.mark_reached(i)
        self._items_done = max(self._items_done, reached)

    def _waypoint_at(self, item) -> int | None:
        """Index of the plan waypoint at a position item's location (within 1.5 m), or None."""
        from .mission_items import FRAME_GLOBAL_RELATIVE_ALT, NAV_COMMANDS

        if item.command not in NAV_COMMANDS or (item.x == 0 and item.y == 0):
            return None
        if self._home_alt_m is None:
            self._home_alt_m = self.plan.plan.home_geodetic[2]
        alt = item.z + self._home_alt_m if item.frame == FRAME_GLOBAL_RELATIVE_ALT else item.z
        p = self._frame.to_enu(item.x / 1e7, item.y / 1e7, alt)[0]
        d = np.linalg.norm(self.plan.plan.enu - p, axis=1)
        k = int(np.argmin(d))
        return k if d[k] <= WAYPOINT_MATCH_M else None

    @property
    def photos_enu(self) -> np.ndarray:
        return np.asarray(self._photos, dtype=np.float64).reshape(-1, 3)

    @property
    def reached(self) -> frozenset[int]:
        return frozenset(self._reached)

    def static_html(self) -> str:
        """The current live scene (vehicle, reached items, photos included) as static HTML."""
        return self._viewer.static_html()

    def close(self) -> None:
        if self._own_viewer:
            self._viewer.close()

    def __enter__(self) -> LivePreview:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
