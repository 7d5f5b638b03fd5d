"""How complete a proxy is against a ground truth: what it has of the true top surface, and
which obstacles it misses (issue 16).

Accuracy figures (distance of proxy points to the true surface) cannot see what is missing:
a proxy that lacks a whole tree scores perfectly. Completeness looks from the truth instead:
the true top surface (what a nadir flight can see, one height per 0.5 m cell, ray-cast from
above) is compared with the proxy's height in the same cell. Per true class it gives the share
of the top-surface area that the proxy has within 0.5 m / 2 m of the true height, and the share
lying more than 2 m above the proxy (missed: a plan on that proxy flies too low there); over
all obstacles (true cells standing above the ground) the area missed so.

Two proxy heights are compared, both as arrays: the raw proxy (highest point per cell, nothing
where there is none) and the occupancy the planner flies by
(:class:`planning.proxy.heightfield.HeightField`: holes filled or kept unknown); an unknown
cell is not a miss there (the planner keeps the largest buffer from it) and is counted apart.

:func:`true_top_surface` rasterises a synthetic scene (open3d ray casting); :func:`completeness`
is pure over the rasters.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

from planning import labels as L

if TYPE_CHECKING:
    from planning.proxy.model import ProxyModel

# Tolerances of "has the true height" (m) and the rise above the ground from which a true cell
# is an obstacle (m): more than a kerb or a lawn's relief, less than a car (1.5 m).
WITHIN_M = (0.5, 2.0)
OBSTACLE_RISE_M = 0.5
# Misses within this distance (m) of surface of their class that the proxy has count as soft
# edges, farther as lost objects (``obstacle_missed_beyond_edges_m2``).
EDGE_M = 1.0


def true_top_surface(scene, lo_xy, hi_xy, cell_m: float = 0.5
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(top_z, top_label, ground_z), each (nx, ny), of ``scene`` over the box ``lo_xy`` ..
    ``hi_xy`` (cell (i, j) centred at lo + (i + ½, j + ½)·cell): the first surface a vertical
    ray from above hits, its label, and the ground's height there (instance 0). NaN / 0 where
    the ray hits nothing (beyond the scene)."""
    import open3d as o3d

    lo, hi = np.asarray(lo_xy, float), np.asarray(hi_xy, float)
    nx = max(1, int(np.ceil((hi[0] - lo[0]) / cell_m)))
    ny = max(1, int(np.ceil((hi[1] - lo[1]) / cell_m)))
    xs = lo[0] + (np.arange(nx) + 0.5) * cell_m
    ys = lo[1] + (np.arange(ny) + 0.5) * cell_m
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    top = float(scene.vertices[:, 2].max()) + 10.0
    rays = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, top),
                            np.zeros((gx.size, 2)), -np.ones(gx.size)]).astype(np.float32)

    def cast(faces):
        rs = o3d.t.geometry.RaycastingScene()
        rs.add_triangles(o3d.core.Tensor(scene.vertices.astype(np.float32)),
                         o3d.core.Tensor(scene.triangles[faces].astype(np.uint32)))
        hit = rs.cast_rays(o3d.core.Tensor(rays))
        t = hit["t_hit"].numpy()
        prim = hit["primitive_ids"].numpy().astype(np.int64)
        ok = np.isfinite(t)
        z = np.where(ok, top - t, np.nan)
        return z, np.where(ok, np.flatnonzero(faces)[np.where(ok, prim, 0)], -1)

    z, face = cast(np.ones(len(scene.triangles), bool))
    ground, _ = cast(scene.face_instance == 0)
    lab = np.where(face >= 0, scene.face_labels[np.maximum(face, 0)], 0).astype(np.uint8)
    return z.reshape(nx, ny), lab.reshape(nx, ny), ground.reshape(nx, ny)


def completeness(true_top_z: np.ndarray, true_label: np.ndarray, true_ground_z: np.ndarray,
                 proxy_top_z: np.ndarray, known: np.ndarray | None = None,
                 cell_m: float = 0.5) -> dict:
    """Completeness of ``proxy_top_z`` (nx, ny; NaN or -inf = the proxy has nothing there)
    against the true top surface (see module docstring). ``known`` (nx, ny) bool: cells the
    planner models (False = unknown, kept the largest buffer from; not a miss); None = every
    cell at face value (a cell without a proxy height is missing).

    Returns ``per_class`` {name: {"area_m2", "within_0.5m", "within_2m", "missed_2m"}} (shares
    of that class's true top area), ``obstacle_area_m2``, ``obstacle_missed_m2`` (true
    obstacle cells more than 2 m above the proxy), ``obstacle_missed_beyond_edges_m2`` (of
    those, the cells farther than :data:`EDGE_M` from surface of their class that the proxy
    has: lost objects rather than soft edges), ``unknown_m2`` (true cells the planner does
    not model) and the same shares over all cells (``all``)."""
    tz = np.asarray(true_top_z, float)
    pz = np.asarray(proxy_top_z, float)
    lab = np.asarray(true_label)
    has = np.isfinite(pz)
    valid = np.isfinite(tz)
    # None: every cell at face value, a cell without a proxy height is simply missing.
    known = np.ones(tz.shape, bool) if known is None else np.asarray(known, bool)
    a = cell_m * cell_m
    diff = np.where(has, tz - np.where(has, pz, 0.0), np.inf)   # > 0: truth above the proxy
    unknown = valid & ~known
    missed = valid & known & (diff > WITHIN_M[-1])

    def shares(m):
        n = int(m.sum())
        if n == 0:
            return {"area_m2": 0.0}
        out = {"area_m2": round(n * a, 2)}
        for t in WITHIN_M:
            out[f"within_{t:g}m"] = round(float(np.mean(np.abs(diff[m]) <= t)), 4)
        out[f"missed_{WITHIN_M[-1]:g}m"] = round(float(np.mean(missed[m])), 4)
        return out

    per_class = {}
    # A miss within EDGE_M of surface of the same class that the proxy has (within 2 m) is a
    # soft edge — the height field resolves edges to its sparse point spacing, which the stated
    # tolerance of the safety tests covers; a miss farther is a lost object (or a lost part).
    far = np.zeros(tz.shape, bool)
    for k in np.unique(lab[valid]):
        cls = valid & (lab == k)
        per_class[L.name_of(int(k))] = shares(cls)
        good = cls & (np.abs(diff) <= WITHIN_M[-1])
        if (missed & cls).any():
            dist = (ndimage.distance_transform_edt(~good) * cell_m if good.any()
                    else np.full(tz.shape, np.inf))
            far |= missed & cls & (dist > EDGE_M + 1e-9)
    obstacle = valid & (tz > np.nan_to_num(true_ground_z, nan=0.0) + OBSTACLE_RISE_M)
    return {"per_class": per_class, "all": shares(valid),
            "obstacle_area_m2": round(float(obstacle.sum() * a), 2),
            "obstacle_missed_m2": round(float((obstacle & missed).sum() * a), 2),
            "obstacle_missed_beyond_edges_m2": round(float((obstacle & far).sum() * a), 2),
            "unknown_m2": round(float(unknown.sum() * a), 2)}


def raw_top(points_enu: np.ndarray, lo_xy, shape: tuple[int, int], cell_m: float = 0.5
            ) -> np.ndarray:
    """(nx, ny) highest proxy point per cell of the raster at ``lo_xy``; NaN where none."""
    p = np.asarray(points_enu, float).reshape(-1, 3)
    ij = np.floor((p[:, :2] - np.asarray(lo_xy, float)) / cell_m).astype(np.int64)
    ok = (ij[:, 0] >= 0) & (ij[:, 0] < shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < shape[1])
    top = np.full(shape[0] * shape[1], -np.inf)
    np.maximum.at(top, ij[ok, 0] * shape[1] + ij[ok, 1], p[ok, 2])
    return np.where(np.isfinite(top), top, np.nan).reshape(shape)


# ---------------------------------------------------------------------------------------------
# The figures `gcs proxy --truth` and tools/bench_proxy.py print


def ground_truth_figures(proxy: ProxyModel, scene) -> dict:
    """How the proxy compares with a ground truth ``scene`` (a labelled mesh with
    ``vertices``, ``triangles``, ``face_labels``: a synthetic scene, or a surveyed model):
    distance of its points to the surface, median height of the ground points, label agreement
    (overall and per true class: the share of points of that class labelled correctly) — all of
    which only judge the points the proxy has — and its completeness (:func:`proxy_completeness`: what it lacks)."""
    import open3d as o3d

    from planning.semantics.voting import agreement

    pts = proxy.points_enu
    rs = o3d.t.geometry.RaycastingScene()
    rs.add_triangles(o3d.core.Tensor(scene.vertices.astype(np.float32)),
                     o3d.core.Tensor(scene.triangles.astype(np.uint32)))
    ans = rs.compute_closest_points(o3d.core.Tensor(np.ascontiguousarray(pts, np.float32)))
    dist = np.linalg.norm(ans["points"].numpy().astype(np.float64) - pts, axis=1)
    face = ans["primitive_ids"].numpy().astype(np.int64)
    truth = scene.face_labels[face]
    ground = np.isin(truth, (L.LOW_VEGETATION, L.STREET))
    return {"distance_to_gt_m": {"median": float(np.median(dist)),
                                 "p90": float(np.percentile(dist, 90)),
                                 "p95": float(np.percentile(dist, 95))},
            "ground_bias_m": float(np.median(pts[ground, 2])) if ground.any() else float("nan"),
            "label_agreement": agreement(proxy.labels, truth),
            "recall_per_class": {L.name_of(k): round(float(np.mean(proxy.labels[truth == k] == k)),
                                                     3) for k in np.unique(truth)},
            "completeness": proxy_completeness(proxy, scene)}


def proxy_completeness(proxy: ProxyModel, scene, cell_m: float = 0.5) -> dict:
    """:func:`completeness` of the raw proxy (highest point per cell) and of the occupancy the planner flies by, over the proxy's extent within the scene."""
    from planning.proxy.heightfield import HeightField

    lo = np.maximum(proxy.points_enu.min(axis=0)[:2], scene.extent_min[:2])
    hi = np.minimum(proxy.points_enu.max(axis=0)[:2], scene.extent_max[:2])
    lo = np.floor(lo / cell_m) * cell_m
    tz, tl, tg = true_top_surface(scene, lo, hi, cell_m)
    raw = raw_top(proxy.points_enu, lo, tz.shape, cell_m)
    hf = HeightField.from_proxy(proxy, lo, hi, cell_m)
    known = hf.mapped & (~hf.unknown if hf.unknown is not None else True)
    return {"proxy": completeness(tz, tl, tg, raw, cell_m=cell_m),
            "occupancy": completeness(tz, tl, tg, hf.top_z, known, cell_m=cell_m)}


def completeness_lines(c: dict) -> list[str]:
    """Operator-readable lines of :func:`proxy_completeness`."""
    lines = []
    for name, what in (("proxy", "proxy points"), ("occupancy", "planner occupancy")):
        g = c[name]
        per = ", ".join(f"{k} {v['within_0.5m']:.0%}/{v['within_2m']:.0%}"
                        f" (missed {v['missed_2m']:.1%})"
                        for k, v in g["per_class"].items() if v["area_m2"] > 0)
        lines.append(f"completeness of the {what} (share of the true top surface within 0.5 m / "
                     f"2 m, and > 2 m above it): {per}; obstacles missed "
                     f"{g['obstacle_missed_m2']:.1f} of {g['obstacle_area_m2']:.0f} m² "
                     f"({g['obstacle_missed_beyond_edges_m2']:.1f} m² farther than 1 m from "
                     f"what the proxy has of them), unknown {g['unknown_m2']:.1f} m²")
    return lines


