"""City models (CityJSON / CityJSONSeq) → labelled surface samples, for :mod:`.imports`.

CityJSON / CityJSONSeq: surfaces of the highest LoD of each object are sampled on a regular
grid (``spacing_m``) with their outward normals. Building / BuildingPart -> building (ground
surfaces, invisible from the air, are skipped), Road / Railway / TransportSquare -> street,
PlantCover -> low_vegetation, SolitaryVegetationObject -> tree, WaterBody -> water, everything
else (TINRelief, LandUse, Bridge, GenericCityObject, ...) -> other.

Each surface is sampled on a regular grid in its own plane (holes cut out), small polygons give
one point and triangles are sampled together; the samples keep their outward normals (written
as the proxy PLY's normals).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import shapely

from .. import labels as L
from ..errors import InputError
from ..io_util import read_text
from .source import DROP, SourceCloud

CITYJSON_TO_LABEL: dict[str, int] = {
    "Building": L.BUILDING, "BuildingPart": L.BUILDING, "BuildingInstallation": L.BUILDING,
    "Road": L.STREET, "Railway": L.OTHER, "TransportSquare": L.STREET,
    "PlantCover": L.LOW_VEGETATION, "SolitaryVegetationObject": L.TREE,
    "WaterBody": L.WATER,
}
CITYJSON_GROUND_TYPES = ("Road", "TransportSquare", "PlantCover", "LandUse", "TINRelief",
                         "WaterBody", "Railway")


def read_cityjson(path: str | Path, spacing_m: float = 0.5,
                  types: dict[str, int] | None = None) -> SourceCloud:
    """CityJSON (.json) or CityJSONSeq (.jsonl) -> surface samples of its city objects.

    ``types`` maps CityObject types to labels (default :data:`CITYJSON_TO_LABEL`, unlisted
    types -> other); a type mapped to 255 is skipped.
    """
    src = str(path)
    types = CITYJSON_TO_LABEL if types is None else types
    out: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    tris: list[tuple[np.ndarray, int, bool]] = []      # triangles, sampled together below
    for objects, vertices in _cityjson_chunks(src):
        for oid, obj in objects.items():
            otype = obj.get("type", "")
            label = types.get(otype, L.OTHER)
            geoms = obj.get("geometry") or []
            # A parent whose parts carry geometry (3DBAG: Building with an LoD0 footprint,
            # BuildingParts with the LoD 1.2-2.2 solids) is represented by its parts.
            kids = [objects.get(c) for c in obj.get("children") or []]
            if label == DROP or not geoms or any(k and k.get("geometry") for k in kids):
                continue
            best = max(geoms, key=lambda g: float(g.get("lod", 0) or 0))
            surfaces = list(_surfaces(best, vertices, src, oid))
            if not surfaces:
                continue
            zmin = min(rings[0][:, 2].min() for rings, _ in surfaces)
            g = otype in CITYJSON_GROUND_TYPES
            for rings, semantic in surfaces:
                if semantic == "GroundSurface" or len(rings[0]) < 3:
                    continue
                n = _newell(rings[0])
                area2 = float(np.sqrt(n @ n))
                if area2 <= 1e-12:
                    continue
                n = n / area2
                # Without semantics, skip the downward bottom face of a solid.
                if semantic is None and n[2] < -0.9 and rings[0][:, 2].max() < zmin + 0.5:
                    continue
                if len(rings) == 1 and len(rings[0]) == 3:
                    tris.append((rings[0], label, g))
                    continue
                if 0.5 * area2 < spacing_m ** 2:   # smaller than one sample cell: one point
                    p, nrm = rings[0].mean(axis=0)[None, :], n[None, :]
                else:
                    p, nrm = _sample_polygon(rings, spacing_m, n)
                if len(p):
                    out.append((p, nrm, np.full(len(p), label, np.uint8), np.full(len(p), g)))
    if tris:
        p, nrm, idx = _sample_triangles(np.stack([t[0] for t in tris]), spacing_m)
        out.append((p, nrm, np.array([t[1] for t in tris], np.uint8)[idx],
                    np.array([t[2] for t in tris], bool)[idx]))
    if not out or sum(len(o[0]) for o in out) == 0:
        raise InputError("no city object surfaces found (expected CityObjects with geometry "
                         "boundaries)", source=src)
    pts = np.concatenate([o[0] for o in out])
    return SourceCloud(pts, np.concatenate([o[2] for o in out]),
                       np.concatenate([o[3] for o in out]), None,
                       np.concatenate([o[1] for o in out]))


def _newell(ring: np.ndarray) -> np.ndarray:
    """Normal vector of a planar ring (Newell's method), length = twice the ring's area;
    points to the side from which the ring runs counter-clockwise."""
    a = ring - ring[0]                       # relative: no cancellation at RD magnitudes
    b = np.concatenate((a[1:], a[:1]))
    return (np.cross(a, b)).sum(axis=0) if len(a) > 8 else np.array([
        float((a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]).sum()),
        float((a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]).sum()),
        float((a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum())])


def _sample_triangles(tri: np.ndarray, spacing_m: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stratified samples on (m, 3, 3) triangles, about one per spacing² (at least one each):
    points (k, 3), unit normals (k, 3), triangle index (k,). Deterministic (fixed seed)."""
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cr, axis=1)
    normal = cr / np.maximum(2 * area[:, None], 1e-12)
    count = np.maximum(1, np.round(area / spacing_m ** 2)).astype(np.int64)
    idx = np.repeat(np.arange(len(tri)), count)
    rng = np.random.default_rng(0)
    r1, r2 = rng.random(len(idx)), rng.random(len(idx))
    s = np.sqrt(r1)
    a, b, c = tri[idx, 0], tri[idx, 1], tri[idx, 2]
    pts = (1 - s)[:, None] * a + (s * (1 - r2))[:, None] * b + (s * r2)[:, None] * c
    keep = area[idx] > 0
    return pts[keep], normal[idx][keep], idx[keep]


def _cityjson_chunks(src: str):
    """Yield (CityObjects, vertices (n, 3) float in the CRS) per CityJSON file / Seq feature."""
    text = read_text(src, "city model file")
    docs = []
    try:
        stripped = text.lstrip()
        if not stripped:
            raise ValueError("empty file")
        try:
            docs = [json.loads(text)]
        except json.JSONDecodeError:
            docs = [json.loads(ln) for ln in text.splitlines() if ln.strip()]
    except (ValueError, json.JSONDecodeError) as e:
        raise InputError(f"not valid CityJSON / CityJSONSeq ({e}); allowed: a CityJSON object "
                         "or one JSON object per line", source=src) from None
    if not docs or not isinstance(docs[0], dict) or docs[0].get("type") != "CityJSON":
        raise InputError("not CityJSON: the first object must have \"type\": \"CityJSON\"",
                         source=src)
    transform = _cityjson_transform(docs[0].get("transform"), src)
    for i, d in enumerate(docs):
        if not isinstance(d, dict) or d.get("type") not in ("CityJSON", "CityJSONFeature"):
            raise InputError("every object must be CityJSON or CityJSONFeature", source=src)
        objects = d.get("CityObjects") or {}
        if not isinstance(objects, dict):
            raise InputError(f"{type(objects).__name__} instead of an object of city objects",
                             source=src, key="CityObjects")
        if not objects:
            continue
        if not isinstance(d.get("vertices"), list):
            raise InputError("missing or not a list of [x, y, z]; a CityJSON with city "
                             "objects needs its vertices", source=src,
                             key="vertices" if len(docs) == 1 else f"line {i + 1}: vertices")
        try:
            v = np.asarray(d["vertices"], dtype=np.float64).reshape(-1, 3)
        except (ValueError, TypeError):
            raise InputError("vertices must be [x, y, z] triples of numbers", source=src,
                             key="vertices") from None
        if not np.isfinite(v).all():
            bad = int(np.argwhere(~np.isfinite(v).all(axis=1))[0, 0])
            raise InputError(f"vertex {bad} is {v[bad].tolist()}; coordinates must be finite",
                             source=src, key="vertices")
        if transform is not None:
            v = v * transform[0] + transform[1]
        yield objects, v


def _cityjson_transform(t, src: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(scale, translate) of a CityJSON ``transform``; InputError unless three finite numbers
    each, scales non-zero."""
    if not t:
        return None
    try:
        scale = np.asarray(t["scale"], dtype=np.float64).reshape(3)
        translate = np.asarray(t["translate"], dtype=np.float64).reshape(3)
    except (KeyError, TypeError, ValueError):
        raise InputError(f"{t!r} must be {{scale: [sx, sy, sz], translate: [tx, ty, tz]}}",
                         source=src, key="transform") from None
    if not (np.isfinite(scale).all() and np.isfinite(translate).all() and (scale != 0).all()):
        raise InputError(f"{t!r}: scale and translate must be finite, scale non-zero",
                         source=src, key="transform")
    return scale, translate


def _surfaces(geom: dict, vertices: np.ndarray, src: str, oid: str):
    """Yield (rings [(k, 3) arrays, outer first], semantic type | None) of one geometry."""
    gtype = geom.get("type")
    b = geom.get("boundaries")
    sem = geom.get("semantics") or {}
    sem_surfaces, sem_values = sem.get("surfaces") or [], sem.get("values")

    def sem_of(idx):
        v = sem_values
        try:
            for i in idx:
                v = v[i] if isinstance(v, list) else None
        except (IndexError, TypeError):
            return None
        if v is None or not isinstance(v, int) or v >= len(sem_surfaces):
            return None
        return sem_surfaces[v].get("type")

    def ring(r):
        try:
            return vertices[np.asarray(r, dtype=np.int64)]
        except (IndexError, ValueError):
            raise InputError(f"city object {oid}: a boundary refers to a vertex that does not "
                             "exist", source=src) from None

    try:
        if gtype in ("MultiSurface", "CompositeSurface"):
            for i, poly in enumerate(b):
                yield [ring(r) for r in poly], sem_of((i,))
        elif gtype == "Solid":
            for s, shell in enumerate(b):
                for i, poly in enumerate(shell):
                    yield [ring(r) for r in poly], sem_of((s, i))
        elif gtype in ("MultiSolid", "CompositeSolid"):
            for m, solid in enumerate(b):
                for s, shell in enumerate(solid):
                    for i, poly in enumerate(shell):
                        yield [ring(r) for r in poly], sem_of((m, s, i))
    except TypeError:
        raise InputError(f"city object {oid}: malformed {gtype} boundaries", source=src) from None


def _sample_polygon(rings: list[np.ndarray], spacing_m: float, n: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Regular samples (k, 3) on a planar 3D polygon with holes and unit normal ``n`` (Newell:
    robust for non-convex rings; CityJSON outer rings run CCW seen from outside)."""
    outer = rings[0]
    # In-plane axes u, v.
    # u = helper x n with helper = z (or x for near-horizontal faces); v = n x u.
    u = np.array([-n[1], n[0], 0.0]) if abs(n[2]) < 0.9 else np.array([0.0, -n[2], n[1]])
    u /= np.sqrt(u @ u)
    v = np.array([n[1] * u[2] - n[2] * u[1], n[2] * u[0] - n[0] * u[2],
                  n[0] * u[1] - n[1] * u[0]])
    o = outer[0]
    to2d = lambda r: np.stack([(r - o) @ u, (r - o) @ v], axis=1)
    try:
        poly = shapely.Polygon(to2d(outer), [to2d(r) for r in rings[1:] if len(r) >= 3])
        if not poly.is_valid:
            poly = shapely.make_valid(poly)
    except (ValueError, shapely.errors.GEOSException):
        return np.zeros((0, 3)), np.zeros((0, 3))
    if poly.is_empty or poly.area <= 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    x0, y0, x1, y1 = poly.bounds
    gu = np.arange(x0 + spacing_m / 2, x1, spacing_m)
    gv = np.arange(y0 + spacing_m / 2, y1, spacing_m)
    if len(gu) and len(gv):
        uu, vv = np.meshgrid(gu, gv, indexing="ij")
        uu, vv = uu.ravel(), vv.ravel()
        inside = shapely.contains_xy(poly, uu, vv)
        uu, vv = uu[inside], vv[inside]
    else:
        uu = vv = np.zeros(0)
    if len(uu) == 0:  # smaller than one grid cell: keep one point so thin faces still count
        p = poly.representative_point()
        uu, vv = np.array([p.x]), np.array([p.y])
    pts = o + uu[:, None] * u + vv[:, None] * v
    return pts, np.tile(n, (len(pts), 1))
