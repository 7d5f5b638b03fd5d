"""Target extraction and completion (paper §3.2, last paragraph).

1. Region growing from the operator's seed over building-labelled proxy points: connected
   components of the radius graph, the radius set from the median point spacing. Adjacency is
   horizontal (2.5D): a nadir proxy leaves a vertical gap between a roof and a lower attached
   roof (the garage under the house's eaves), which 3D growing would not bridge; separate
   buildings stand apart on the ground, so they stay separate. The seed is on a building when
   most proxy points around the one nearest to it are (:data:`SEED_LABEL_RADIUS_M`): a photo
   proxy's labels err cell by cell (a random layout's ridge line labelled "other" under the
   click refused the plan), a click on a tree still fails. The roof is what stands more than
   GROUND_LABEL_MAX_RISE_M above the ground around it: the growing runs over those points,
   and building points lower down count only within :data:`WALL_FOOT_M` of that roof (façades,
   wall feet), so a yard the network called building does not join (random layout seed 2).
2. Completion: a nadir proxy misses most façades. We rasterise the target's footprint, take its
   outline (shapely), and sample the outline vertically from the ground up to the local eave
   height, so hidden façades get surface points with outward horizontal normals. Observed
   façade points close to the outline are replaced by these samples (they carry the same
   surface, with worse normals).
3. Roof and other observed points get PCA normals (open3d), oriented up / away from the
   footprint interior. All surface points are thinned to ``surface_spacing_m``.

Limit (as in the paper): the completion assumes vertical walls under the roof outline; the
façade under an overhang is placed at the eave line, i.e. a little outside the true wall.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import open3d as o3d
import shapely
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from shapely.geometry import MultiPolygon, Polygon

from .. import labels as L
from ..errors import InputError
from ..proxy.heightfield import GROUND_LABELS
from ..proxy.model import ProxyModel
from ..tolerances import GROUND_LABEL_MAX_RISE_M

log = logging.getLogger(__name__)

# PCA normal radius in proxy point spacings (clipped to 0.5-1.5 m): ~100 points on a plane, so
# the rim of a small roof box or dormer still gets its plate's normal, while a 0.15 m proxy
# keeps a ~1 m radius that does not smear the two planes of a gable ridge.
NORMAL_RADIUS_SPACINGS = 6.0
# The seed is on a building when most proxy points within this distance (m) of the point
# nearest to it are building-labelled: two 0.5 m cells, so a one-cell label error under the
# click does not decide.
SEED_LABEL_RADIUS_M = 1.0
# Building points below the roof's ground-clearance level count for the target only within this
# distance (m, horizontally) of its roof: facade and wall-foot points under eaves (overhangs of
# up to 0.8 m), not a yard the segmentation called building.
WALL_FOOT_M = 1.0


@dataclass(frozen=True, eq=False)
class Target:
    """The object to reconstruct.

    point_index: (k,) indices of the target's proxy points; points / normals: (J, 3) surface
    points S with outward unit normals; completed: (J,) bool, True for samples added by
    completion; footprint: shapely (Multi)Polygon in ENU xy; ground_z: ground level (m);
    top_z: highest point (m)."""

    point_index: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    completed: np.ndarray
    footprint: Polygon | MultiPolygon
    ground_z: float
    top_z: float

    @property
    def bbox(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi), each (3,) ENU m: the footprint's xy bounds, from ``ground_z`` to ``top_z``."""
        lo = np.array([*self.footprint.bounds[:2], self.ground_z])
        hi = np.array([*self.footprint.bounds[2:], self.top_z])
        return lo, hi


def point_spacing(points: np.ndarray) -> float:
    """Median nearest-neighbour distance (m)."""
    if len(points) < 2:
        return 1.0
    d, _ = cKDTree(points).query(points, k=2)
    return float(np.median(d[:, 1]))


def grow_region(points: np.ndarray, seed_index: int, radius_m: float) -> np.ndarray:
    """Indices of the connected component of ``seed_index`` in the radius graph of ``points``."""
    pairs = cKDTree(points).query_pairs(radius_m, output_type="ndarray")
    n = len(points)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    return np.flatnonzero(comp == comp[seed_index])


def extract_target(proxy: ProxyModel, seed_enu, *, surface_spacing_m: float = 0.6,
                   seed_radius_m: float = 2.0, source: str = "proxy") -> Target:
    """The building under the operator's click ``seed_enu`` ((3,) ENU m) and its surface S,
    completed and thinned to ``surface_spacing_m`` (module docstring). InputError
    (``target.seed_enu_m``) when the seed lies more than ``seed_radius_m`` from the proxy or
    not on a building, or the building has too few points; ``source`` names the proxy in
    the messages."""
    seed = np.asarray(seed_enu, float)
    base = L.base_label(proxy.labels)
    tree = cKDTree(proxy.points_enu)
    d, nearest = tree.query(seed)
    if not np.isfinite(d) or d > seed_radius_m:
        raise InputError(f"seed {seed.round(2).tolist()} is {d:.1f} m from the nearest proxy "
                         f"point (allowed: within {seed_radius_m} m); click on the building",
                         key="target.seed_enu_m")
    bidx = np.flatnonzero(base == L.BUILDING)
    if len(bidx) == 0:
        raise InputError("the proxy has no building-labelled points", source=source)
    db, nb = cKDTree(proxy.points_enu[bidx]).query(seed)
    # On a building when most proxy points around the clicked one are: one mislabelled cell
    # under the click (a ridge line the network called "other") does not refuse the target,
    # a click on a tree beside the wall still does.
    around = np.asarray(tree.query_ball_point(proxy.points_enu[nearest], r=SEED_LABEL_RADIUS_M))
    share = float(np.mean(base[around] == L.BUILDING))
    if share <= 0.5 or db > seed_radius_m:
        raise InputError(f"seed {seed.round(2).tolist()} is not on a building: the nearest "
                         f"point is {L.name_of(proxy.labels[nearest])} at {d:.1f} m, "
                         f"{share:.0%} of the points within {SEED_LABEL_RADIUS_M:g} m of it are "
                         f"building, the nearest building point {db:.1f} m away (allowed: "
                         f"{seed_radius_m} m)", key="target.seed_enu_m")
    bpts = proxy.points_enu[bidx]
    spacing = point_spacing(bpts)
    radius = float(np.clip(2.5 * spacing, 0.3, 3.0))
    cb = grow_region(bpts[:, :2], int(nb), radius)
    ground_z = _ground_level(proxy, base, tree, bpts[cb])
    # Building-labelled ground (a photo proxy's paved yard the network called building) joins
    # the roof horizontally and drags the target over the yard, up to the next building. The
    # roof is what stands above the ground: grow over those points, then take back the
    # building points below them within WALL_FOOT_M (facade and wall foot under the eaves).
    up = bpts[:, 2] > ground_z + GROUND_LABEL_MAX_RISE_M
    if up[nb] and not up[cb].all():
        ui = np.flatnonzero(up)
        roof = ui[grow_region(bpts[ui, :2], int(np.searchsorted(ui, nb)), radius)]
        low = cb[~up[cb]]
        gap, _ = cKDTree(bpts[roof, :2]).query(bpts[low, :2], distance_upper_bound=WALL_FOOT_M)
        kept = np.union1d(roof, low[gap <= WALL_FOOT_M])
        if len(kept) < len(cb):
            log.info("target: %d building-labelled points at ground level away from the roof "
                     "left out", len(cb) - len(kept))
            cb = kept
            ground_z = _ground_level(proxy, base, tree, bpts[cb])
    comp = bidx[cb]
    # Canonical (lexicographic) point order: every later step -- neighbourhoods, thinning --
    # then gives the same target whatever order the proxy file lists its points in.
    comp = comp[np.lexsort(proxy.points_enu[comp].T[::-1])]
    pts = proxy.points_enu[comp]
    if len(comp) < 10:
        raise InputError(f"the building under the seed has only {len(comp)} proxy points; "
                         "too few to plan for", key="target.seed_enu_m")
    log.info("target: %d points (spacing %.2f m, growing radius %.2f m)", len(comp), spacing,
             radius)
    hi = pts.max(axis=0)

    footprint = _footprint(pts[:, :2], cell=max(0.25, 1.5 * spacing))
    wall_pts, wall_n = _sample_outline(footprint, pts, ground_z, surface_spacing_m)

    # Observed façade points (steep normals near the outline) are samples of the surface the
    # completion covers; under eaves they even lie inside the occupancy model's solid, where
    # no camera could see them. Drop them in favour of the completed façade.
    normals = _pca_normals(pts, footprint, radius_m=float(np.clip(NORMAL_RADIUS_SPACINGS * spacing,
                                                                  0.5, 1.5)))
    dist_outline = shapely.distance(shapely.points(pts[:, :2]), footprint.boundary)
    is_wall = (dist_outline < 1.5) & (np.abs(normals[:, 2]) < 0.5)
    keep, keep_n = pts[~is_wall], normals[~is_wall]

    pts_all = np.concatenate([keep, wall_pts])
    n_all = np.concatenate([keep_n, wall_n])
    completed = np.concatenate([np.zeros(len(keep), bool), np.ones(len(wall_pts), bool)])
    sel = _thin(pts_all, surface_spacing_m)
    return Target(point_index=comp, points=pts_all[sel], normals=n_all[sel],
                  completed=completed[sel], footprint=footprint, ground_z=ground_z,
                  top_z=float(hi[2]))


def _ground_level(proxy: ProxyModel, base: np.ndarray, tree: cKDTree, pts: np.ndarray
                  ) -> float:
    """Ground level (m) around ``pts``: the median of ground-labelled proxy points in a ring of
    8 m around their box, else their lowest z."""
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    ring = tree.query_ball_point(0.5 * (lo + hi), r=float(np.linalg.norm(hi[:2] - lo[:2])) / 2 + 8)
    ring = np.asarray(ring, dtype=np.int64)
    ground_pts = proxy.points_enu[ring][np.isin(base[ring], list(GROUND_LABELS))]
    return float(np.median(ground_pts[:, 2])) if len(ground_pts) >= 5 else float(lo[2])


def _footprint(xy: np.ndarray, cell: float) -> Polygon | MultiPolygon:
    """Union of occupied raster cells, closed and hole-filled, as a simplified polygon."""
    lo = xy.min(axis=0) - 2 * cell
    ij = np.floor((xy - lo) / cell).astype(np.int64)
    shape = ij.max(axis=0) + 3
    occ = np.zeros(shape, bool)
    occ[ij[:, 0], ij[:, 1]] = True
    occ = ndimage.binary_closing(occ, structure=np.ones((3, 3)), iterations=2)
    occ = ndimage.binary_fill_holes(occ)
    lab, n = ndimage.label(occ)
    if n > 1:  # keep the parts that carry most of the points
        sizes = ndimage.sum(occ, lab, range(1, n + 1))
        occ = np.isin(lab, 1 + np.flatnonzero(sizes >= 0.05 * sizes.max()))
    ii, jj = np.nonzero(occ)
    # One vectorised call (the same boxes; one Python box per cell took 30 s on a city block).
    # Not coverage_union_all: faster still, but it dissolved cells touching at a corner
    # differently on Delft (76 more surface points).
    cells = shapely.box(lo[0] + ii * cell, lo[1] + jj * cell, lo[0] + (ii + 1) * cell,
                        lo[1] + (jj + 1) * cell)
    poly = shapely.union_all(cells).simplify(cell * 0.75)
    if isinstance(poly, Polygon):
        poly = Polygon(poly.exterior)          # no holes: courtyards are rare and unseen
    return shapely.make_valid(poly)


def _eave_height(outline, pts: np.ndarray, query_xy: np.ndarray) -> np.ndarray:
    """Highest target point within 1.5 m (horizontally) of each query location."""
    tree = cKDTree(pts[:, :2])
    out = np.empty(len(query_xy))
    for k, nb in enumerate(tree.query_ball_point(query_xy, r=1.5)):
        out[k] = pts[nb, 2].max() if nb else -np.inf
    return out


def _sample_outline(footprint, pts: np.ndarray, ground_z: float, spacing: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Vertical façade samples along every exterior ring, with outward normals."""
    polys = footprint.geoms if hasattr(footprint, "geoms") else [footprint]
    out_p, out_n = [], []
    for poly in polys:
        ring = shapely.geometry.polygon.orient(poly, sign=1.0).exterior   # counter-clockwise
        length = ring.length
        s = np.arange(0.5 * spacing, length, spacing)
        xy = np.array([ring.interpolate(t).coords[0] for t in s])
        ahead = np.array([ring.interpolate((t + 0.05) % length).coords[0] for t in s])
        behind = np.array([ring.interpolate((t - 0.05) % length).coords[0] for t in s])
        tangent = ahead - behind
        tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-9)
        normal = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)  # right of CCW = outward
        top = _eave_height(ring, pts, xy)
        for p, n, zt in zip(xy, normal, top):
            if not np.isfinite(zt):
                continue
            zs = np.arange(ground_z + 0.5 * spacing, zt - 0.25 * spacing, spacing)
            out_p.append(np.column_stack([np.full(len(zs), p[0]), np.full(len(zs), p[1]), zs]))
            out_n.append(np.tile([n[0], n[1], 0.0], (len(zs), 1)))
    if not out_p:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return np.concatenate(out_p), np.concatenate(out_n)


def _pca_normals(pts: np.ndarray, footprint, radius_m: float) -> np.ndarray:
    """Unit normals from PCA over every point within ``radius_m``.

    A fixed radius, not the k nearest: on the regular grids of lidar and ray-cast proxies many
    neighbours are equidistant, and which of them a k-nearest query keeps depends on point
    order and on the KD-tree's tie-breaking (it differed between machines); all points within a
    radius are the same set everywhere.
    """
    if len(pts) == 0:
        return np.zeros((0, 3))
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamRadius(radius=radius_m))
    n = np.asarray(pc.normals).copy()
    # Mostly horizontal surfaces face up; steep ones face out of the footprint.
    flat = np.abs(n[:, 2]) >= 0.3
    n[flat & (n[:, 2] < 0)] *= -1
    steep = np.flatnonzero(~flat)
    if len(steep):
        probe = pts[steep, :2] + 0.7 * n[steep, :2] / np.maximum(
            np.linalg.norm(n[steep, :2], axis=1, keepdims=True), 1e-9)
        inward = shapely.contains_xy(footprint, probe[:, 0], probe[:, 1])
        n[steep[inward]] *= -1
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)


def _thin(pts: np.ndarray, spacing: float) -> np.ndarray:
    """Indices keeping one point per ``spacing`` voxel (first occurrence, deterministic)."""
    key = np.floor(pts / spacing).astype(np.int64)
    key -= key.min(axis=0)
    span = key.max(axis=0) + 1
    flat = (key[:, 0] * span[1] + key[:, 1]) * span[2] + key[:, 2]
    _, first = np.unique(flat, return_index=True)
    return np.sort(first)
