"""OpenStreetMap overlay: road subtypes for street-labelled proxy points (paper §3.2, §4.2.2).

Segmentation tells street from lawn but not a trunk road from a driveway. OSM does: highways
(centre lines, buffered by their width), parking areas and building footprints are read with
pyosmium, projected into the mission's ENU frame, and every street-labelled point within a
road's half width (or inside a parking area) gets the road's subtype:

======================  ==============================================================  =====
subtype                  OSM                                                             id
======================  ==============================================================  =====
street_major             highway = motorway, trunk, primary, secondary (+ ``_link``)     16
street_side              tertiary(_link), residential, service, living_street,           17
                         unclassified, road, track, busway
parking                  amenity = parking (areas), service = parking_aisle,             18
                         highway = services / rest_area
footway                  footway, path, pedestrian, cycleway, steps, bridleway           19
======================  ==============================================================  =====

Road width: the ``width`` tag (metres) when present, else ``lanes`` × 3.25 m, else the default
of its class (:data:`DEFAULT_WIDTH_M`). The mapping is configurable (:func:`load_mapping`, TOML
with ``[highway]`` name = label and ``[width_m]`` name = metres tables). Where roads overlap,
the most restrictive subtype wins (:data:`planning.semantics.roads.PRIORITY`).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import shapely

from .. import labels as L
from ..errors import InputError
from ..geodesy import LocalFrame
from ..io_util import read_toml
from ..proxy.imports import geometries_to_enu
from ..proxy.model import ProxyModel
from .roads import LabelledPolygons, default_eligible, label_points

log = logging.getLogger(__name__)

DEFAULT_HIGHWAY: dict[str, int] = {
    **{k: L.STREET_MAJOR for k in ("motorway", "trunk", "primary", "secondary", "motorway_link",
                                   "trunk_link", "primary_link", "secondary_link")},
    **{k: L.STREET_SIDE for k in ("tertiary", "tertiary_link", "residential", "service",
                                  "living_street", "unclassified", "road", "track", "busway")},
    **{k: L.PARKING for k in ("services", "rest_area")},
    **{k: L.FOOTWAY for k in ("footway", "path", "pedestrian", "cycleway", "steps",
                              "bridleway", "corridor")},
}
# Typical total carriageway width per class (m), used when a way has no width / lanes tag.
DEFAULT_WIDTH_M: dict[str, float] = {
    "motorway": 22.0, "trunk": 16.0, "primary": 12.0, "secondary": 10.0, "tertiary": 8.0,
    "motorway_link": 7.0, "trunk_link": 7.0, "primary_link": 7.0, "secondary_link": 6.5,
    "tertiary_link": 6.0, "residential": 7.0, "service": 4.5, "living_street": 6.0,
    "unclassified": 6.0, "road": 6.0, "track": 3.5, "busway": 7.0, "services": 10.0,
    "rest_area": 10.0, "footway": 2.5, "path": 2.0, "pedestrian": 6.0, "cycleway": 2.5,
    "steps": 2.5, "bridleway": 2.5, "corridor": 2.0,
}
LANE_WIDTH_M = 3.25


@dataclass(frozen=True)
class OsmMapping:
    """highway value -> label id; width per highway value (m); lane width (m)."""

    highway: dict[str, int] = field(default_factory=lambda: dict(DEFAULT_HIGHWAY))
    width_m: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_WIDTH_M))
    lane_width_m: float = LANE_WIDTH_M
    default_width_m: float = 5.0
    parking_label: int = L.PARKING

    def width_of(self, highway: str, width_tag: str | None, lanes_tag: str | None) -> float:
        """Carriageway width (m) of a way: its ``width`` tag (0.5-100 m), else its ``lanes`` tag
        (1-12) × ``lane_width_m``, else the typical width of its ``highway`` class."""
        w = _metres(width_tag)
        if w is not None and 0.5 <= w <= 100:
            return w
        lanes = _metres(lanes_tag)
        if lanes is not None and 1 <= lanes <= 12:
            return lanes * self.lane_width_m
        return self.width_m.get(highway, self.default_width_m)


def _metres(tag: str | None) -> float | None:
    if not tag:
        return None
    m = re.match(r"^\s*([0-9]+(?:[.,][0-9]+)?)\s*(m|metres|meters)?\s*$", tag)
    return float(m.group(1).replace(",", ".")) if m else None


@dataclass(frozen=True, eq=False)
class OsmFeatures:
    """OSM features in WGS84: highways (lon/lat LineStrings with class and width), parking and
    building areas (lon/lat Polygons)."""

    highways: tuple                # of (LineString lon/lat, highway value, width_m)
    parking: tuple                 # of Polygon lon/lat
    buildings: tuple               # of Polygon lon/lat


@dataclass(frozen=True, eq=False)
class OsmOverlay:
    """OSM features in ENU: road / parking polygons with subtype labels, building footprints."""

    roads: LabelledPolygons
    buildings: tuple               # of shapely Polygon, ENU metres


def read_osm(path: str | Path, mapping: OsmMapping | None = None) -> OsmFeatures:
    """Read highways, parking and buildings from .osm / .osm.pbf / .osm.bz2 with pyosmium."""
    import osmium

    mapping = mapping or OsmMapping()
    src = str(path)
    p = Path(src)
    if not p.is_file():
        raise InputError("OSM file not found", source=src)
    if p.stat().st_size == 0:
        raise InputError("the OSM file is empty; allowed: .osm (XML) or .osm.pbf", source=src)
    highways, parking, buildings = [], [], []
    n_nodes = 0
    try:
        fp = (osmium.FileProcessor(src)
              .with_locations()
              .with_areas(osmium.filter.KeyFilter("building", "amenity", "parking")))
        for obj in fp:
            if obj.is_node():
                n_nodes += 1
            elif obj.is_way():
                hw = obj.tags.get("highway")
                if hw is None or obj.tags.get("area") == "yes":
                    continue
                label = mapping.highway.get(hw)
                if obj.tags.get("service") == "parking_aisle":
                    label = mapping.parking_label
                if label is None:
                    continue
                coords = [(n.lon, n.lat) for n in obj.nodes if n.location.valid()]
                if len(coords) < 2:
                    continue
                width = mapping.width_of(hw, obj.tags.get("width"), obj.tags.get("lanes"))
                highways.append((shapely.LineString(coords), hw, width, label))
            elif obj.is_area():
                kind = ("building" if "building" in obj.tags
                        else "parking" if obj.tags.get("amenity") == "parking" else None)
                if kind is None:
                    continue
                for outer in obj.outer_rings():
                    shell = [(n.lon, n.lat) for n in outer]
                    holes = [[(n.lon, n.lat) for n in inner] for inner in obj.inner_rings(outer)]
                    if len(shell) < 4:
                        continue
                    poly = shapely.Polygon(shell, [h for h in holes if len(h) >= 4])
                    (buildings if kind == "building" else parking).append(poly)
    except (RuntimeError, osmium.InvalidLocationError) as e:  # "PBF error", "XML parsing
        # error", ... and a coordinate out of range ("wrong format for coordinate")
        raise InputError(f"not a readable OSM file ({e}); allowed: .osm (XML), .osm.pbf, "
                         ".osm.bz2", source=src) from None
    if n_nodes == 0:
        raise InputError("the OSM file has no nodes (empty or not OSM data)", source=src)
    log.info("%s: %d highways, %d parking areas, %d buildings", src, len(highways),
             len(parking), len(buildings))
    return OsmFeatures(tuple(highways), tuple(parking), tuple(buildings))


def to_enu(features: OsmFeatures, frame: LocalFrame, mapping: OsmMapping | None = None,
           radius_m: float | None = None) -> OsmOverlay:
    """Project features into ENU; roads become polygons of their width. Features wholly
    farther than ``radius_m`` from the origin are dropped."""
    mapping = mapping or OsmMapping()

    origin = shapely.Point(0, 0)
    near = (lambda g: True) if radius_m is None else \
        (lambda g: shapely.distance(g, origin) <= radius_m)
    lines = geometries_to_enu([h[0] for h in features.highways], None, frame)
    parks = geometries_to_enu(features.parking, None, frame)
    polys, labels, values = [], [], []
    for g, (_, hw, width, label) in zip(lines, features.highways):
        if near(g):
            polys.append(g.buffer(width / 2.0, cap_style="flat"))
            labels.append(label)
            values.append(hw)
    for g in parks:
        if near(g):
            polys.append(g)
            labels.append(mapping.parking_label)
            values.append("parking")
    buildings = tuple(g for g in geometries_to_enu(features.buildings, None, frame) if near(g))
    return OsmOverlay(LabelledPolygons(tuple(polys), np.asarray(labels, np.uint8), tuple(values)),
                      buildings)


def apply_overlay(proxy: ProxyModel, overlay: OsmOverlay, eligible: np.ndarray | None = None,
                  label_buildings: bool = False) -> ProxyModel:
    """Proxy with road subtypes on eligible points (default: street-labelled ones).

    ``label_buildings``: also label ``other`` points that stand above the ground inside an OSM
    building footprint as building (off by default: footprints are often offset by metres).
    """
    elig = default_eligible(proxy.labels) if eligible is None else np.asarray(eligible, bool)
    labels = label_points(proxy.points_enu, proxy.labels, elig, overlay.roads)
    if label_buildings and overlay.buildings:
        bl = LabelledPolygons(overlay.buildings, np.full(len(overlay.buildings), L.BUILDING,
                                                         np.uint8))
        ground_z = np.percentile(proxy.points_enu[:, 2], 5)
        cand = (labels == L.OTHER) & (proxy.points_enu[:, 2] > ground_z + 2.0)
        labels = label_points(proxy.points_enu, labels, cand, bl)
    changed = int((labels != proxy.labels).sum())
    log.info("OSM overlay relabelled %d of %d points", changed, len(proxy))
    return ProxyModel(proxy.points_enu, labels, proxy.colors, proxy.normals)


def load_mapping(path: str | Path) -> OsmMapping:
    """TOML: ``[highway]`` value = "label name" (merged over the default; "none" removes a
    class), ``[width_m]`` value = metres, optional ``lane_width_m``, ``default_width_m``."""
    src = str(path)
    t = read_toml(src, "OSM mapping file")
    unknown = set(t) - {"highway", "width_m", "lane_width_m", "default_width_m"}
    if unknown:
        raise InputError(f"unknown key(s) {', '.join(sorted(unknown))}; allowed: highway, "
                         "width_m, lane_width_m, default_width_m", source=src)
    m = OsmMapping()
    hw = dict(m.highway)
    for k, v in (t.get("highway") or {}).items():
        if not isinstance(v, str):
            raise InputError(f"{v!r} is not a label name", source=src, key=f"highway.{k}")
        if v.lower() == "none":
            hw.pop(k, None)
            continue
        try:
            hw[k] = L.parse(v)
        except KeyError as e:
            raise InputError(str(e.args[0]), source=src, key=f"highway.{k}") from None
    widths = dict(m.width_m)
    for k, v in (t.get("width_m") or {}).items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.5 <= v <= 100:
            raise InputError(f"{v!r} is not a width in metres (0.5..100)", source=src,
                             key=f"width_m.{k}")
        widths[k] = float(v)
    out = replace(m, highway=hw, width_m=widths)
    for k in ("lane_width_m", "default_width_m"):
        if k in t:
            v = t[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.5 <= v <= 100:
                raise InputError(f"{v!r} is not metres (0.5..100)", source=src, key=k)
            out = replace(out, **{k: float(v)})
    return out
