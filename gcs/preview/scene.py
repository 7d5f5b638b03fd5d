"""What the preview draws, as meshcat objects in the plan's ENU frame (pure: no viewer needed).

:func:`scene_items` turns a plan directory (:mod:`planning.plan_file`) into a list of
:class:`SceneItem`: the proxy by label, the target surface by predicted quality, zones, the
camera graph, the path, the frustums and home. The display colours of every overlay, live ones
included, are here; the geometry comes from :mod:`.geometry`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from planning import labels as L
from planning.errors import InputError
from planning.plan_file import PlanDir, Zones

from .geometry import frustum_segments, prism_mesh, tube_mesh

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
ZONE_ABOVE_PATH_M = 3.0      # prohibited walls end this far above the path (or at the ceiling)
PROXY_POINT_SIZE_M = 0.35
SURFACE_POINT_SIZE_M = 0.3
COLOR_BY = ("segments", "gsd")
# More proxy points than this are thinned for display (24 bytes each in the page, base64 on top).
PROXY_MAX_POINTS = 400_000


# A plan directory is read by planning.plan_file.read_plan_dir (validated; plan_data.npz checked
# to belong to the plan).
def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and bool(np.isfinite(v))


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
