"""Proxy models from existing geodata: lidar (LAS/LAZ), labelled point files, city models.

Paper §3.2 builds the proxy from exploration images; where a lidar survey or a city model of the
site already exists, the same labelled point cloud can be imported instead (``gcs import-proxy``).
Every reader returns points in the source CRS; :func:`to_mission_frame` reprojects them with
pyproj into the mission's local ENU frame and crops them to a disc (or box) around the mission
origin; :func:`voxel_thin` thins them to a proxy resolution keeping the majority label per voxel.

Heights: only the horizontal part of the source CRS is transformed; z is kept as a height in the
vertical datum the mission origin altitude is given in (AMSL). For NAP (NL), EGM / national
levelling datums this differs from AMSL by well under a metre — give ``origin_alt_m`` in the
data's vertical datum (e.g. ground height in NAP) and ENU z is height above that.

ASPRS (LAS 1.4) class -> proxy label (:data:`ASPRS_TO_LABEL`, overridable per class):

====================  ======================  ==========================================
ASPRS class            label                   why
====================  ======================  ==========================================
0 never classified     other
1 unclassified         other                   AHN3: mostly trees, also street furniture;
                                               see ``tall_unclassified_as_tree_m``
2 ground               other (ground)          bare earth: pavement and lawn alike; a road
                                               overlay (BGT / OSM) labels the roads on it
3 low vegetation       low_vegetation
4 medium vegetation    tree                    shrubs are obstacles, not lawn
5 high vegetation      tree
6 building             building
7 low point (noise)    dropped
9 water                water
10 rail                other
11 road surface        street (ground)
13-16 wires, towers    other                   obstacles
17 bridge deck         other
18 high noise          dropped
26 (AHN: civil works)  other                   bridges, walls
any other              other
====================  ======================  ==========================================

CityJSON / CityJSONSeq city models: :mod:`.cityjson`.
"""

from __future__ import annotations

import contextlib
import functools
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from pyproj import CRS, Transformer
from pyproj.exceptions import CRSError

from .. import labels as L
from ..errors import InputError
from ..geodesy import LocalFrame
from ..io_util import read_text
from .model import ProxyModel
from .source import DROP, SourceCloud

log = logging.getLogger(__name__)

ASPRS_TO_LABEL: dict[int, int] = {
    0: L.OTHER, 1: L.OTHER, 2: L.OTHER, 3: L.LOW_VEGETATION, 4: L.TREE, 5: L.TREE,
    6: L.BUILDING, 7: DROP, 8: L.OTHER, 9: L.WATER, 10: L.OTHER, 11: L.STREET, 12: L.OTHER,
    13: L.OTHER, 14: L.OTHER, 15: L.OTHER, 16: L.OTHER, 17: L.OTHER, 18: DROP, 26: L.OTHER,
}
ASPRS_GROUND = (2, 11)   # classes that are the ground surface (eligible for road overlays)

@dataclass(frozen=True, eq=False)
class ImportedProxy:
    """A proxy in the mission frame plus which of its points are ground (for road overlays)."""

    proxy: ProxyModel
    ground: np.ndarray   # (n,) bool


@dataclass(frozen=True)
class Crop:
    """Keep points within ``radius_m`` of the mission origin (horizontal), or inside the ENU box
    ``box_enu_m = (x_min, y_min, x_max, y_max)`` when given."""

    radius_m: float = 150.0
    box_enu_m: tuple[float, float, float, float] | None = None

    def mask(self, points_enu: np.ndarray) -> np.ndarray:
        """(n,) bool: the points ((n, 3) ENU m) inside the box, or within ``radius_m`` of the
        origin."""
        if self.box_enu_m is not None:
            x0, y0, x1, y1 = self.box_enu_m
            return ((points_enu[:, 0] >= x0) & (points_enu[:, 0] <= x1)
                    & (points_enu[:, 1] >= y0) & (points_enu[:, 1] <= y1))
        return np.hypot(points_enu[:, 0], points_enu[:, 1]) <= self.radius_m

    def describe(self) -> str:
        """The kept area in words, for messages."""
        if self.box_enu_m is not None:
            return "the box x {:g}..{:g}, y {:g}..{:g} m (ENU)".format(*self.box_enu_m)
        return f"{self.radius_m:g} m of the mission origin"


# ---------------------------------------------------------------------------------------------
# CRS


def source_crs(epsg: int | str, source: str = "--epsg") -> CRS:
    """The CRS of an EPSG code; InputError naming the code when the registry has no such CRS."""
    examples = "e.g. 28992 (RD New), 2056 (LV95), 25832 (UTM 32N), 4326 (WGS84 lon/lat)"
    try:
        code = int(str(epsg).upper().removeprefix("EPSG:"))
        crs = CRS.from_epsg(code)
    except (CRSError, ValueError):
        raise InputError(f"EPSG:{epsg} is not a coordinate reference system in the EPSG "
                         f"registry; give the data's code, {examples}", source=source) from None
    if crs.is_vertical and not crs.is_compound:
        raise InputError(f"EPSG:{code} ({crs.name}) is a vertical CRS only; give the horizontal "
                         f"(or compound) CRS of the data, {examples}", source=source)
    return crs


def _horizontal(crs: CRS) -> CRS:
    """Horizontal component of a compound CRS (e.g. 7415 = 28992 + NAP height)."""
    if crs.is_compound:
        for sub in crs.sub_crs_list:
            if not sub.is_vertical:
                return sub
    return crs


@functools.lru_cache(maxsize=16)
def _to_wgs84(crs: CRS) -> Transformer:
    return Transformer.from_crs(_horizontal(crs), CRS.from_epsg(4326), always_xy=True)


def to_lonlat(x: np.ndarray, y: np.ndarray, crs: CRS) -> tuple[np.ndarray, np.ndarray]:
    """(n,) source x/y -> (n,) lon, lat degrees (WGS84)."""
    t = _to_wgs84(crs)
    lon, lat = t.transform(np.asarray(x, float), np.asarray(y, float))
    return np.asarray(lon), np.asarray(lat)


def xy_to_enu(x: np.ndarray, y: np.ndarray, z: np.ndarray, crs: CRS,
              frame: LocalFrame) -> np.ndarray:
    """Source coordinates (n,) x, y (CRS axes) and z (m, height) -> (n, 3) ENU metres."""
    x = np.atleast_1d(np.asarray(x, float))
    if len(x) == 0:
        return np.zeros((0, 3))
    lon, lat = to_lonlat(x, y, crs)
    if not (np.isfinite(lon).all() and np.isfinite(lat).all()):
        raise InputError(f"coordinates cannot be transformed from {crs.to_string()}: they lie "
                         "outside the CRS's area of use (wrong --epsg?)", source="--epsg")
    return frame.to_enu(lat, lon, np.atleast_1d(np.asarray(z, float)))


def geometries_to_enu(geoms, crs: CRS | None, frame: LocalFrame) -> list:
    """Shapely geometries with x/y in ``crs`` (lon/lat degrees when None) -> the same
    geometries in ENU metres (x east, y north), all coordinates in one transform call."""
    arr = np.asarray(list(geoms), dtype=object)
    if len(arr) == 0:
        return []
    xy = shapely.get_coordinates(arr)
    if crs is None:
        lon, lat = xy[:, 0], xy[:, 1]
    else:
        lon, lat = to_lonlat(xy[:, 0], xy[:, 1], crs)
    enu = frame.to_enu(lat, lon, np.zeros(len(xy)))[:, :2]
    return list(shapely.set_coordinates(shapely.from_wkb(shapely.to_wkb(arr)), enu))


def to_mission_frame(cloud: SourceCloud, epsg: int | str, frame: LocalFrame, crop: Crop,
                     source: str) -> ImportedProxy:
    """Reproject a source cloud into ENU and crop it; InputError when nothing is left."""
    crs = source_crs(epsg)
    enu = xy_to_enu(cloud.points[:, 0], cloud.points[:, 1], cloud.points[:, 2], crs, frame)
    keep = crop.mask(enu)
    if not keep.any():
        lo, hi = enu[:, :2].min(axis=0), enu[:, :2].max(axis=0)
        raise InputError(
            f"no point lies within {crop.describe()}: the data spans x {lo[0]:.0f}..{hi[0]:.0f},"
            f" y {lo[1]:.0f}..{hi[1]:.0f} m in the mission frame; check --epsg (EPSG:{epsg}) "
            "and the mission's [scene] origin, or widen the crop", source=source)
    normals = None
    if cloud.normals is not None:
        # Normals are directions: rotate them with the local Jacobian of the transform.
        tip = xy_to_enu(cloud.points[keep, 0] + cloud.normals[keep, 0],
                        cloud.points[keep, 1] + cloud.normals[keep, 1],
                        cloud.points[keep, 2] + cloud.normals[keep, 2], crs, frame)
        d = tip - enu[keep]
        normals = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    sub = cloud.subset(keep)
    log.info("%s: %d of %d points within %s", source, len(sub), len(cloud), crop.describe())
    return ImportedProxy(ProxyModel(enu[keep], sub.labels, sub.colors, normals), sub.ground)


# ---------------------------------------------------------------------------------------------
# Readers (source CRS)


@contextlib.contextmanager
def _quiet(logger: str):
    lg = logging.getLogger(logger)
    level = lg.level
    lg.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        lg.setLevel(level)


def read_las(path: str | Path, class_map: dict[int, int] | None = None,
             tall_unclassified_as_tree_m: float | None = None) -> SourceCloud:
    """LAS/LAZ -> SourceCloud with ASPRS classes mapped by :data:`ASPRS_TO_LABEL`.

    ``class_map`` overrides single classes (``{1: L.TREE}``; value 255 drops the class).
    ``tall_unclassified_as_tree_m``: unclassified (1) points higher than this above the local
    ground (2 m cells of ground points) become tree — AHN3's class 1 is mostly tree crowns.
    """
    import laspy

    src = str(path)
    _check_las_header(src)
    try:
        # laspy logs its reader's errors before raising them; the InputError below says it.
        with _quiet("laspy"):
            las = laspy.read(src)
    except FileNotFoundError:
        raise InputError("lidar file not found", source=src) from None
    except Exception as e:  # laspy raises LaspyException, OSError, ValueError for bad files
        raise InputError(f"not a readable LAS/LAZ file ({type(e).__name__}: {e}); "
                         "allowed: LAS 1.0-1.4 or LAZ", source=src) from None
    n = len(las.points)
    if n == 0:
        raise InputError("the LAS file has no points", source=src)
    pts = np.stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)], axis=1)
    cls = np.asarray(las.classification, dtype=np.uint8)
    lut = np.full(256, L.OTHER, dtype=np.uint8)
    for k, v in {**ASPRS_TO_LABEL, **(class_map or {})}.items():
        lut[int(k)] = v
    labels = lut[cls]
    ground = np.isin(cls, ASPRS_GROUND)
    if tall_unclassified_as_tree_m is not None and ground.any():
        hag = height_above_ground(pts, ground)
        tall = (cls == 1) & (hag > tall_unclassified_as_tree_m)
        labels[tall & (labels == L.OTHER)] = L.TREE
        log.info("%s: %d unclassified points above %.1f m -> tree", src, int(tall.sum()),
                 tall_unclassified_as_tree_m)
    colors = None
    names = set(las.point_format.dimension_names)
    if {"red", "green", "blue"} <= names:
        rgb = np.stack([np.asarray(las.red), np.asarray(las.green), np.asarray(las.blue)], 1)
        if rgb.max() > 0:
            colors = (rgb >> 8 if rgb.max() > 255 else rgb).astype(np.uint8)
    keep = labels != DROP
    if not keep.any():
        raise InputError("every point is classified as noise (ASPRS 7/18)", source=src)
    cloud = SourceCloud(pts, labels, ground, colors)
    return cloud.subset(keep) if not keep.all() else cloud


def _check_las_header(src: str) -> None:
    """Validate the public header block (LAS 1.0-1.4 spec) before laspy sees the file: a
    corrupt header can make laspy loop over billions of bogus VLRs or points."""
    import struct

    try:
        with open(src, "rb") as fh:
            head = fh.read(375)
            size = fh.seek(0, 2)
    except FileNotFoundError:
        raise InputError("lidar file not found", source=src) from None
    except OSError as e:
        raise InputError(f"cannot read ({e.strerror})", source=src) from None
    bad = lambda why: InputError(f"not a readable LAS/LAZ file ({why}); allowed: LAS 1.0-1.4 "
                                 "or LAZ", source=src)
    if len(head) < 227 or head[:4] != b"LASF":
        raise bad("no LASF signature" if head[:4] != b"LASF" else "truncated header")
    major, minor = head[24], head[25]
    header_size, offset, n_vlr = struct.unpack_from("<HII", head, 94)
    fmt, rec_len, n_legacy = struct.unpack_from("<BHI", head, 104)
    n = n_legacy
    if minor >= 4 and len(head) >= 255:
        n = max(n, struct.unpack_from("<Q", head, 247)[0])
    compressed = bool(fmt & 0xC0)
    if major != 1 or minor > 4:
        raise bad(f"version {major}.{minor}")
    if not (227 <= header_size <= offset <= size) or n_vlr * 54 > offset - header_size:
        raise bad("header and VLR sizes do not fit the file")
    if (fmt & 0x3F) > 10 or rec_len == 0:
        raise bad(f"point format {fmt & 0x3F} / record length {rec_len}")
    budget = (size - offset) * (60 if compressed else 1)   # LAZ compresses well below 1:60
    if n * rec_len > budget:
        raise bad(f"the header promises {n} points, more than the file holds")


def height_above_ground(points: np.ndarray, ground: np.ndarray, cell_m: float = 2.0
                        ) -> np.ndarray:
    """(n,) height of each point above the lowest ground point of its cell (cells without
    ground take the nearest cell that has some)."""
    from scipy.spatial import cKDTree

    g = points[ground]
    ij = np.floor(g[:, :2] / cell_m).astype(np.int64)
    keys, inv = np.unique(ij, axis=0, return_inverse=True)
    zmin = np.full(len(keys), np.inf)
    np.minimum.at(zmin, inv.reshape(-1), g[:, 2])
    centres = (keys + 0.5) * cell_m
    _, nearest = cKDTree(centres).query(points[:, :2])
    return points[:, 2] - zmin[nearest]


_LABEL_FIELDS = ("label", "class", "classification", "scalar_label", "semantic")


def read_ply_points(path: str | Path) -> SourceCloud:
    """Point PLY with x y z and a per-vertex label (``label``/``class``/``classification``)
    in :mod:`planning.labels` ids; optional red green blue and nx ny nz."""
    from plyfile import PlyData

    src = str(path)
    try:
        ply = PlyData.read(src)
        v = ply["vertex"].data
    except FileNotFoundError:
        raise InputError("point file not found", source=src) from None
    except Exception as e:
        raise InputError(f"not a readable point PLY with a vertex element ({e})",
                         source=src) from None
    names = v.dtype.names or ()
    lab = next((k for k in _LABEL_FIELDS if k in names), None)
    if not {"x", "y", "z"} <= set(names) or lab is None:
        raise InputError("vertex properties x y z and a label (one of "
                         f"{', '.join(_LABEL_FIELDS)}) are required; found {', '.join(names)}",
                         source=src)
    if len(v) == 0:
        raise InputError("the PLY file has no points", source=src)
    pts = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)
    colors = (np.stack([v["red"], v["green"], v["blue"]], 1).astype(np.uint8)
              if {"red", "green", "blue"} <= set(names) else None)
    normals = (np.stack([v["nx"], v["ny"], v["nz"]], 1).astype(np.float64)
               if {"nx", "ny", "nz"} <= set(names) else None)
    return _labelled_cloud(pts, np.asarray(v[lab]), colors, normals, src)


def read_xyz(path: str | Path) -> SourceCloud:
    """Text points, one per line: ``x y z label [r g b]`` (spaces or commas; ``#`` comments)."""
    src = str(path)
    text = read_text(src, "point file")
    rows = [ln.split("#", 1)[0].replace(",", " ").split() for ln in text.splitlines()]
    rows = [r for r in rows if r]
    if not rows:
        raise InputError("the XYZ file has no points", source=src)
    widths = {len(r) for r in rows}
    if len(widths) != 1 or widths.pop() not in (4, 7):
        bad = next(i for i, r in enumerate(rows) if len(r) not in (4, 7) or len(r) != len(rows[0]))
        raise InputError(f"point {bad + 1}: every line must be 'x y z label' or "
                         "'x y z label r g b', all lines alike", source=src)
    try:
        a = np.array(rows, dtype=np.float64)
    except ValueError as e:
        raise InputError(f"non-numeric value ({e})", source=src) from None
    colors = a[:, 4:7].clip(0, 255).astype(np.uint8) if a.shape[1] == 7 else None
    return _labelled_cloud(a[:, :3], a[:, 3], colors, None, src)


def _labelled_cloud(pts, lab, colors, normals, src) -> SourceCloud:
    if not np.isfinite(pts).all():
        raise InputError("a coordinate is not finite (NaN/inf)", source=src)
    from .model import check_labels

    lab = check_labels(np.asarray(lab, dtype=np.float64), src)
    ground = np.isin(L.base_label(lab), (L.OTHER, L.STREET))
    return SourceCloud(pts, lab, ground, colors, normals)


# ---------------------------------------------------------------------------------------------
# Dispatch and thinning

FORMATS = {".las": "las", ".laz": "las", ".ply": "ply", ".xyz": "xyz", ".txt": "xyz",
           ".csv": "xyz", ".json": "cityjson", ".jsonl": "cityjson", ".cityjson": "cityjson"}


def read_source(path: str | Path, *, class_map: dict[int, int] | None = None,
                tall_unclassified_as_tree_m: float | None = None,
                spacing_m: float = 0.5) -> SourceCloud:
    """Read any supported file by its extension (see :data:`FORMATS`)."""
    p = Path(path)
    suffix = p.suffix.lower()
    kind = FORMATS.get(suffix)
    if kind is None:
        raise InputError(f"unknown file type {suffix or '(none)'}; allowed: "
                         f"{', '.join(sorted(FORMATS))} (.city.json / .city.jsonl for CityJSON)",
                         source=str(p))
    if not p.is_file():
        raise InputError("file not found", source=str(p))
    if kind == "las":
        return read_las(p, class_map, tall_unclassified_as_tree_m)
    if kind == "ply":
        return read_ply_points(p)
    if kind == "xyz":
        return read_xyz(p)
    from .cityjson import read_cityjson

    return read_cityjson(p, spacing_m)


def voxel_thin(imp: ImportedProxy, voxel_m: float) -> ImportedProxy:
    """One point per ``voxel_m`` cube: the point nearest the voxel centre, carrying the voxel's
    majority label (ties -> smaller id) and ground flag of that point."""
    if voxel_m <= 0 or len(imp.proxy) == 0:
        return imp
    p = imp.proxy.points_enu
    ijk = np.floor(p / voxel_m).astype(np.int64)
    _, vox = np.unique(ijk, axis=0, return_inverse=True)
    vox = vox.reshape(-1)
    pair, cnt = np.unique(vox.astype(np.int64) * 256 + imp.proxy.labels, return_counts=True)
    pv, pl = pair // 256, pair % 256
    best = np.lexsort((pl, -cnt, pv))          # per voxel: most points, then smaller id
    head = best[np.r_[True, pv[best][1:] != pv[best][:-1]]]
    majority = np.zeros(int(vox.max()) + 1, np.uint8)
    majority[pv[head]] = pl[head]
    d = np.linalg.norm(p - (ijk + 0.5) * voxel_m, axis=1)
    order = np.lexsort((d, vox))
    first = order[np.r_[True, vox[order][1:] != vox[order][:-1]]]
    sub = imp.proxy.subset(first)
    return ImportedProxy(ProxyModel(sub.points_enu, majority[vox[first]], sub.colors,
                                    sub.normals), imp.ground[first])


def estimate_normals(points_enu: np.ndarray, k: int = 12) -> np.ndarray:
    """(n, 3) unit normals from the k nearest neighbours (PCA), oriented upwards."""
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_enu))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(k))
    n = np.asarray(pc.normals).copy()
    # Orientation is ambiguous for PCA normals; point them upwards (roofs, ground).
    flip = n[:, 2] < -1e-3
    n[flip] *= -1
    return n


def import_proxy(paths: list[str | Path], epsg: int | str, frame: LocalFrame, crop: Crop, *,
                 voxel_m: float = 0.5, class_map: dict[int, int] | None = None,
                 tall_unclassified_as_tree_m: float | None = None,
                 spacing_m: float = 0.5, normals: bool = True) -> ImportedProxy:
    """Read, reproject, crop and thin one or more files into one proxy (the mission frame)."""
    source_crs(epsg)  # fail on a bad code before reading large files
    parts = []
    for path in paths:
        cloud = read_source(path, class_map=class_map,
                            tall_unclassified_as_tree_m=tall_unclassified_as_tree_m,
                            spacing_m=spacing_m)
        try:
            parts.append(to_mission_frame(cloud, epsg, frame, crop, str(path)))
        except InputError:
            if len(paths) == 1:
                raise
            log.warning("%s: no points within %s, skipped", path, crop.describe())
    if not parts:
        raise InputError(f"no file has points within {crop.describe()}; check --epsg "
                         f"(EPSG:{epsg}) and the mission origin", source=str(paths[0]))
    has_c = all(p.proxy.colors is not None for p in parts)
    has_n = all(p.proxy.normals is not None for p in parts)
    merged = ImportedProxy(
        ProxyModel(np.concatenate([p.proxy.points_enu for p in parts]),
                   np.concatenate([p.proxy.labels for p in parts]),
                   np.concatenate([p.proxy.colors for p in parts]) if has_c else None,
                   np.concatenate([p.proxy.normals for p in parts]) if has_n else None),
        np.concatenate([p.ground for p in parts]))
    out = voxel_thin(merged, voxel_m)
    if normals and out.proxy.normals is None and len(out.proxy) >= 12:
        px = out.proxy
        out = ImportedProxy(ProxyModel(px.points_enu, px.labels, px.colors,
                                       estimate_normals(px.points_enu)), out.ground)
    log.info("imported %d points (voxel %.2f m)", len(out.proxy), voxel_m)
    return out
