"""Road-type overlay from polygon files (GeoPackage, SpatiaLite / OGR-SQLite, GeoJSON).

Paper §3.2: road types are hard to tell apart in images, so a map overlay adds them as subtypes
of the street class (ids 16+, :mod:`planning.labels`), which the mission's airspace policy can
restrict or prohibit (§4.2.2: the trunk road is not overflown). Where no OpenStreetMap extract
exists, a national road map does the same job: each polygon carries an attribute (BGT
``function``: "rijbaan lokale weg", "voetpad", "parkeervlak", ...) that :data:`DEFAULT_MAPPING`
(or a user mapping) turns into a subtype. Eligible proxy points (ground points, or points
already labelled street) whose horizontal position falls inside a polygon get its subtype.
Where polygons overlap, the most restrictive subtype wins (:data:`PRIORITY`).
"""

from __future__ import annotations

import json
import logging
import sqlite3
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from shapely import wkb

from .. import labels as L
from ..errors import InputError
from ..geodesy import LocalFrame
from ..io_util import read_toml
from ..proxy.imports import geometries_to_enu, source_crs

log = logging.getLogger(__name__)

# Attribute value (lower case) -> label. BGT wegdeel "function" values (Dutch, as in the
# Delft data) and OSM-like English values; extend or replace with --roads-map FILE.toml.
DEFAULT_MAPPING: dict[str, int] = {
    # BGT (NL) wegdeel.function
    "rijbaan autosnelweg": L.STREET_MAJOR, "rijbaan autoweg": L.STREET_MAJOR,
    "rijbaan regionale weg": L.STREET_MAJOR, "ov-baan": L.STREET_MAJOR,
    "rijbaan lokale weg": L.STREET_SIDE, "inrit": L.STREET_SIDE, "woonerf": L.STREET_SIDE,
    "baan voor vliegverkeer": L.STREET_MAJOR, "spoorbaan": L.STREET_MAJOR,
    "parkeervlak": L.PARKING,
    "voetpad": L.FOOTWAY, "voetpad op trap": L.FOOTWAY, "voetgangersgebied": L.FOOTWAY,
    "fietspad": L.FOOTWAY, "ruiterpad": L.FOOTWAY, "overweg": L.STREET_SIDE,
    # Generic / OSM-like
    "motorway": L.STREET_MAJOR, "trunk": L.STREET_MAJOR, "primary": L.STREET_MAJOR,
    "secondary": L.STREET_MAJOR, "major": L.STREET_MAJOR,
    "tertiary": L.STREET_SIDE, "residential": L.STREET_SIDE, "service": L.STREET_SIDE,
    "living_street": L.STREET_SIDE, "unclassified": L.STREET_SIDE, "side": L.STREET_SIDE,
    "parking": L.PARKING,
    "footway": L.FOOTWAY, "path": L.FOOTWAY, "pedestrian": L.FOOTWAY, "cycleway": L.FOOTWAY,
    "steps": L.FOOTWAY,
}
# Most restrictive first: where polygons overlap, the first of these wins.
PRIORITY: tuple[int, ...] = (L.STREET_MAJOR, L.PARKING, L.STREET_SIDE, L.FOOTWAY, L.STREET)


@dataclass(frozen=True, eq=False)
class LabelledPolygons:
    """Polygons (shapely, in ENU metres unless stated) each with a label id."""

    polygons: tuple                # of shapely Polygon / MultiPolygon
    labels: np.ndarray             # (k,) uint8
    values: tuple[str, ...] = ()   # source attribute value per polygon (for logs)

    def __len__(self) -> int:
        return len(self.polygons)


@dataclass(frozen=True, eq=False)
class SourcePolygons:
    """Polygons as read, in the file's CRS (``epsg`` None when the file does not say)."""

    polygons: tuple
    values: tuple[str, ...]
    epsg: int | None


# ---------------------------------------------------------------------------------------------
# Reading


def read_polygons(path: str | Path, attr: str, layer: str | None = None) -> SourcePolygons:
    """Polygons and their ``attr`` value from .gpkg, .sqlite (SpatiaLite or OGR WKB) or
    .geojson / .json. Non-polygon geometries are skipped."""
    p = Path(path)
    src = str(p)
    if not p.is_file():
        raise InputError("road polygon file not found", source=src)
    suffix = p.suffix.lower()
    if suffix in (".geojson", ".json"):
        return _read_geojson(src, attr)
    if suffix in (".gpkg", ".sqlite", ".db", ".spatialite"):
        return _read_sqlite(src, attr, layer)
    raise InputError(f"unknown road file type {suffix}; allowed: .gpkg, .sqlite, .geojson, "
                     ".json", source=src)


def _read_geojson(src: str, attr: str) -> SourcePolygons:
    try:
        doc = json.loads(Path(src).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"not valid GeoJSON ({e})", source=src) from None
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        raise InputError("GeoJSON must be a FeatureCollection", source=src)
    epsg = 4326  # RFC 7946; the legacy "crs" member may say otherwise
    name = ((doc.get("crs") or {}).get("properties") or {}).get("name", "")
    if name:
        code = name.rsplit(":", 1)[-1]
        epsg = 4326 if code.upper() == "CRS84" else int(code) if code.isdigit() else epsg
    polys, values = [], []
    for i, f in enumerate(doc.get("features") or []):
        try:
            g = shapely.geometry.shape(f["geometry"])
        except (KeyError, TypeError, ValueError, AttributeError, shapely.errors.GEOSException):
            raise InputError(f"feature {i}: geometry is missing or malformed", source=src) from None
        props = f.get("properties") or {}
        if attr not in props:
            raise InputError(f"feature {i} has no attribute {attr!r}; it has "
                             f"{', '.join(sorted(props)) or 'none'}", source=src, key=attr)
        if g.geom_type in ("Polygon", "MultiPolygon"):
            polys.append(g)
            values.append(str(props[attr]))
    return SourcePolygons(tuple(polys), tuple(values), epsg)


def _geometry_from_blob(blob: bytes):
    """GeoPackage ("GP" header), SpatiaLite (0x00 .. 0x7C .. 0xFE) or plain WKB -> shapely."""
    if blob[:2] == b"GP":
        flags = blob[3]
        env = (flags >> 1) & 0x07
        size = 8 + {0: 0, 1: 32, 2: 48, 3: 48, 4: 64}.get(env, 0)
        return wkb.loads(bytes(blob[size:]))
    if len(blob) > 43 and blob[0] == 0x00 and blob[38] == 0x7C and blob[-1] == 0xFE:
        return _spatialite_polygons(bytes(blob))
    return wkb.loads(bytes(blob))


def _spatialite_polygons(blob: bytes):
    """SpatiaLite BLOB-Geometry (start 0x00, endian, srid, MBR, 0x7C, class, body, 0xFE) of a
    (Multi)Polygon, XY/XYZ/XYM/XYZM, uncompressed; other classes -> None (skipped)."""
    e = "<" if blob[1] == 0x01 else ">"
    pos = 39

    def read(fmt):
        nonlocal pos
        vals = struct.unpack_from(e + fmt, blob, pos)
        pos += struct.calcsize(e + fmt)
        return vals

    def polygon(dims):
        rings = []
        for _ in range(read("i")[0]):
            n = read("i")[0]
            xy = np.array(read(f"{n * dims}d")).reshape(n, dims)[:, :2]
            rings.append(xy)
        return shapely.Polygon(rings[0], rings[1:]) if rings else None

    cls = read("i")[0]
    dims = {0: 2, 1: 3, 2: 3, 3: 4}.get(cls // 1000, 0)
    base = cls % 1000
    if dims == 0 or cls >= 1_000_000:
        return None                     # compressed geometries: not supported, skipped
    if base == 3:
        return polygon(dims)
    if base == 6:
        parts = []
        for _ in range(read("i")[0]):
            if blob[pos] != 0x69:
                raise ValueError("bad SpatiaLite entity marker")
            pos += 1
            sub = read("i")[0]
            parts.append(polygon({0: 2, 1: 3, 2: 3, 3: 4}[sub // 1000]))
        return shapely.MultiPolygon([p for p in parts if p is not None])
    return None


def _read_sqlite(src: str, attr: str, layer: str | None) -> SourcePolygons:
    try:
        con = sqlite3.connect(f"file:{src}?mode=ro", uri=True)
        tables = {r[0] for r in con.execute("select name from sqlite_master where type='table'")}
    except sqlite3.DatabaseError as e:
        raise InputError(f"not a readable SQLite / GeoPackage file ({e})", source=src) from None
    try:
        if "gpkg_geometry_columns" in tables:
            rows = con.execute("select g.table_name, g.column_name, s.organization_coordsys_id "
                               "from gpkg_geometry_columns g left join gpkg_spatial_ref_sys s "
                               "on g.srs_id = s.srs_id").fetchall()
        elif "geometry_columns" in tables:
            rows = con.execute("select f_table_name, f_geometry_column, srid "
                               "from geometry_columns").fetchall()
        else:
            raise InputError("no geometry table (expected GeoPackage gpkg_geometry_columns or "
                             "SpatiaLite geometry_columns)", source=src)
        if layer is not None:
            rows = [r for r in rows if r[0] == layer]
            if not rows:
                raise InputError(f"no layer {layer!r}", source=src, key="layer")
        if not rows:
            raise InputError("the file has no geometry layer", source=src)
        table, column, srid = rows[0]
        cols = [r[1] for r in con.execute(f"pragma table_info('{table}')")]
        match = {c.lower(): c for c in cols}
        if attr.lower() not in match:
            raise InputError(f"layer {table!r} has no attribute {attr!r}; it has "
                             f"{', '.join(c for c in cols if c != column)}", source=src, key=attr)
        data = con.execute(f"select \"{column}\", \"{match[attr.lower()]}\" from '{table}' "
                           f"where \"{column}\" is not null").fetchall()
    except sqlite3.DatabaseError as e:
        raise InputError(f"cannot read the geometry layer ({e})", source=src) from None
    finally:
        con.close()
    polys, values = [], []
    for i, (blob, value) in enumerate(data):
        try:
            g = _geometry_from_blob(blob)
        except (shapely.errors.GEOSException, ValueError, TypeError, IndexError, struct.error):
            raise InputError(f"row {i}: geometry blob is not GeoPackage, SpatiaLite or WKB",
                             source=src) from None
        if g is not None and g.geom_type in ("Polygon", "MultiPolygon") and not g.is_empty:
            polys.append(g)
            values.append("" if value is None else str(value))
    try:
        epsg = int(srid) if srid is not None and int(srid) > 0 else None
    except (TypeError, ValueError):
        epsg = None
    return SourcePolygons(tuple(polys), tuple(values), epsg)


def load_mapping(path: str | Path) -> dict[str, int]:
    """TOML file ``"attribute value" = "label name"`` lines -> mapping (replaces the default)."""
    src = str(path)
    table = read_toml(src, "mapping file")
    table = table.get("roads", table)
    out = {}
    for k, v in table.items():
        if not isinstance(v, str):
            raise InputError(f"{v!r} is not a label name", source=src, key=k)
        try:
            out[k.strip().lower()] = L.parse(v)
        except KeyError as e:
            raise InputError(str(e.args[0]), source=src, key=k) from None
    return out


# ---------------------------------------------------------------------------------------------
# Projection and labelling (pure)


def polygons_to_enu(src: SourcePolygons, frame: LocalFrame, mapping: dict[str, int] | None = None,
                    epsg: int | None = None, source: str = "roads") -> LabelledPolygons:
    """Map attribute values to labels (unmapped values are skipped, logged) and reproject the
    polygons into ENU. ``epsg`` overrides the file's CRS."""
    mapping = DEFAULT_MAPPING if mapping is None else mapping
    code = epsg if epsg is not None else src.epsg
    if code is None:
        raise InputError("the file does not state its CRS; pass --roads-epsg", source=source)
    crs = source_crs(code, source=source)
    polys, labels, values, unmapped = [], [], [], {}
    for g, value in zip(src.polygons, src.values):
        lab = mapping.get(value.strip().lower())
        if lab is None:
            unmapped[value] = unmapped.get(value, 0) + 1
            continue
        polys.append(g)
        labels.append(lab)
        values.append(value)
    polys = geometries_to_enu(polys, crs, frame)
    if unmapped:
        log.warning("%s: %d polygons with unmapped values skipped: %s", source,
                    sum(unmapped.values()), ", ".join(f"{k!r}x{v}" for k, v in unmapped.items()))
    return LabelledPolygons(tuple(polys), np.asarray(labels, np.uint8), tuple(values))


def label_points(points_enu: np.ndarray, labels: np.ndarray, eligible: np.ndarray,
                 polygons: LabelledPolygons) -> np.ndarray:
    """(n,) labels with every eligible point inside a polygon set to that polygon's label;
    overlaps resolved by :data:`PRIORITY`. Returns a new array."""
    out = np.asarray(labels, dtype=np.uint8).copy()
    idx = np.flatnonzero(np.asarray(eligible, bool))
    if len(polygons) == 0 or len(idx) == 0:
        return out
    pts = shapely.points(np.asarray(points_enu, float)[idx, :2])
    tree = shapely.STRtree(list(polygons.polygons))
    pi, gi = tree.query(pts, predicate="intersects")
    if len(pi) == 0:
        return out
    rank = {lab: r for r, lab in enumerate(PRIORITY)}
    r = np.array([rank.get(int(lab), len(PRIORITY)) for lab in polygons.labels])[gi]
    # For each point the polygon of best (lowest) rank.
    order = np.lexsort((r, pi))
    first = order[np.r_[True, pi[order][1:] != pi[order][:-1]]]
    out[idx[pi[first]]] = polygons.labels[gi[first]]
    return out


def default_eligible(labels: np.ndarray) -> np.ndarray:
    """Points a road overlay may relabel when nothing else says: those labelled street (or a
    street subtype) — as the paper refines segmented road points."""
    return L.base_label(labels) == L.STREET
