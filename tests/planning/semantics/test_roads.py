"""Road-polygon overlay: GeoJSON / GeoPackage / SpatiaLite readers, attribute mapping,
labelling of eligible points with priorities, bad input, and the real BGT road polygons."""

from __future__ import annotations

import json
import sqlite3
import struct
from pathlib import Path

import numpy as np
import pytest
import shapely
from pyproj import Transformer

from planning import labels as L
from planning.errors import InputError
from planning.geodesy import LocalFrame
from planning.semantics import roads as R

ROOT = Path(__file__).resolve().parents[3]
BGT = ROOT.parent / "shared" / "data" / "delft" / "bgt"
ORIGIN = (52.01191259769962, 4.366652486469554, 0.33)
FRAME = LocalFrame.from_origin(*ORIGIN)


def square_lonlat(e0, n0, e1, n1):
    """ENU rectangle -> lon/lat ring (via the frame, so the test does not depend on pyproj
    conventions for EPSG:4326 axis order)."""
    xy = np.array([[e0, n0], [e1, n0], [e1, n1], [e0, n1], [e0, n0]], float)
    lat, lon, _ = FRAME.to_geodetic(np.column_stack([xy, np.zeros(len(xy))]))
    return [[float(a), float(b)] for a, b in zip(lon, lat)]


def geojson(tmp_path, features) -> Path:
    f = tmp_path / "roads.geojson"
    f.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": props,
         "geometry": {"type": "Polygon", "coordinates": [ring]}} for ring, props in features]}))
    return f


def test_geojson_polygons_label_only_eligible_points_with_priority(tmp_path):
    f = geojson(tmp_path, [
        (square_lonlat(-10, -2, 10, 2), {"function": "rijbaan lokale weg"}),   # side road
        (square_lonlat(-2, -10, 2, 10), {"function": "motorway"}),             # crossing
        (square_lonlat(20, 20, 30, 30), {"function": "voetpad"}),
        (square_lonlat(40, 40, 50, 50), {"function": "berm"}),                 # unmapped
    ])
    src = R.read_polygons(f, "function")
    assert src.epsg == 4326 and len(src.polygons) == 4
    polys = R.polygons_to_enu(src, FRAME)
    assert len(polys) == 3                                  # "berm" skipped
    assert polys.polygons[0].area == pytest.approx(80.0, rel=1e-3)
    pts = np.array([[-8, 0, 0], [0, 0, 0], [0, 8, 0], [25, 25, 0], [45, 45, 0], [-8, 0, 6]],
                   float)
    lab = np.array([L.STREET, L.STREET, L.OTHER, L.STREET, L.STREET, L.BUILDING], np.uint8)
    eligible = lab != L.BUILDING
    out = R.label_points(pts, lab, eligible, polys)
    assert list(out) == [L.STREET_SIDE, L.STREET_MAJOR, L.STREET_MAJOR, L.FOOTWAY, L.STREET,
                         L.BUILDING]
    # Default eligibility: street-labelled points only (the paper's refinement of road points).
    out2 = R.label_points(pts, lab, R.default_eligible(lab), polys)
    assert out2[2] == L.OTHER and out2[1] == L.STREET_MAJOR


def test_mapping_file_replaces_default(tmp_path):
    m = tmp_path / "map.toml"
    m.write_text('[roads]\n"Rijbaan Lokale Weg" = "street_major"\nberm = "low_vegetation"\n')
    mapping = R.load_mapping(m)
    assert mapping == {"rijbaan lokale weg": L.STREET_MAJOR, "berm": L.LOW_VEGETATION}
    m.write_text('berm = "meadow"\n')
    with pytest.raises(InputError, match="map.toml: berm: unknown label 'meadow'; allowed:"):
        R.load_mapping(m)


def _gpkg(path: Path, polys_rd, values) -> Path:
    con = sqlite3.connect(path)
    con.executescript(
        "create table gpkg_spatial_ref_sys (srs_name text, srs_id integer primary key, "
        "organization text, organization_coordsys_id integer, definition text);"
        "insert into gpkg_spatial_ref_sys values ('RD', 28992, 'EPSG', 28992, '');"
        "create table gpkg_geometry_columns (table_name text, column_name text, "
        "geometry_type_name text, srs_id integer, z integer, m integer);"
        "insert into gpkg_geometry_columns values ('wegdeel', 'geom', 'POLYGON', 28992, 0, 0);"
        "create table wegdeel (fid integer primary key, geom blob, function text);")
    for p, v in zip(polys_rd, values):
        # GeoPackage header: magic, version 0, flags (little endian, envelope xy), srs id, env.
        env = struct.pack("<4d", p.bounds[0], p.bounds[2], p.bounds[1], p.bounds[3])
        blob = b"GP" + bytes([0, 0b00000011]) + struct.pack("<i", 28992) + env + p.wkb
        con.execute("insert into wegdeel (geom, function) values (?, ?)", (blob, v))
    con.commit()
    con.close()
    return path


def _spatialite(path: Path, polys_rd, values) -> Path:
    con = sqlite3.connect(path)
    con.executescript(
        "create table geometry_columns (f_table_name text, f_geometry_column text, "
        "geometry_type integer, coord_dimension integer, srid integer, spatial_index_enabled "
        "integer);"
        "insert into geometry_columns values ('roads', 'geometry', 6, 2, 28992, 0);"
        "create table roads (pk integer primary key, geometry blob, kind text);")
    for p, v in zip(polys_rd, values):
        # SpatiaLite BLOB: 0x00, endian, srid, MBR, 0x7C, MULTIPOLYGON(6), n, entities, 0xFE.
        body = struct.pack("<i", 6) + struct.pack("<i", 1) + b"\x69" + struct.pack("<i", 3)
        rings = [np.asarray(p.exterior.coords)]
        body += struct.pack("<i", len(rings))
        for r in rings:
            body += struct.pack("<i", len(r)) + struct.pack(f"<{2 * len(r)}d", *r.ravel())
        head = b"\x00\x01" + struct.pack("<i", 28992) + struct.pack("<4d", *p.bounds) + b"\x7c"
        con.execute("insert into roads (geometry, kind) values (?, ?)", (head + body + b"\xfe", v))
    con.commit()
    con.close()
    return path


@pytest.mark.parametrize("writer,attr", [(_gpkg, "function"), (_spatialite, "kind")])
def test_geopackage_and_spatialite_blobs_read_and_project(tmp_path, writer, attr):
    rd = Transformer.from_crs(4326, 28992, always_xy=True)
    x0, y0 = rd.transform(ORIGIN[1], ORIGIN[0])
    polys = [shapely.box(x0 - 5, y0 - 3, x0 + 5, y0 + 3),
             shapely.box(x0 + 20, y0, x0 + 24, y0 + 40)]
    f = writer(tmp_path / "roads.gpkg", polys, ["parkeervlak", "fietspad"])
    src = R.read_polygons(f, attr)
    assert src.epsg == 28992 and src.values == ("parkeervlak", "fietspad")
    enu = R.polygons_to_enu(src, FRAME)
    assert list(enu.labels) == [L.PARKING, L.FOOTWAY]
    # RD is conformal with scale ~0.9999 here: areas agree to 0.05 %.
    assert enu.polygons[0].area == pytest.approx(60.0, rel=5e-4)
    assert enu.polygons[0].centroid.distance(shapely.Point(0, 0)) < 0.05
    with pytest.raises(InputError, match="has no attribute 'functie'; it has"):
        R.read_polygons(f, "functie")


def test_bad_road_files(tmp_path):
    bad = tmp_path / "x.gpkg"
    bad.write_bytes(b"not a database at all" * 50)
    with pytest.raises(InputError, match="x.gpkg: not a readable SQLite"):
        R.read_polygons(bad, "function")
    j = tmp_path / "r.geojson"
    j.write_text("{\"type\": \"FeatureCollection\", ")
    with pytest.raises(InputError, match="r.geojson: not valid GeoJSON"):
        R.read_polygons(j, "function")
    with pytest.raises(InputError, match="unknown road file type .shp"):
        (tmp_path / "r.shp").write_bytes(b"")
        R.read_polygons(tmp_path / "r.shp", "function")
    src = R.SourcePolygons((shapely.box(0, 0, 1, 1),), ("voetpad",), None)
    with pytest.raises(InputError, match="does not state its CRS; pass --roads-epsg"):
        R.polygons_to_enu(src, FRAME)


@pytest.mark.data
@pytest.mark.skipif(not (BGT / "bgt_wegdeel.sqlite").is_file(),
                    reason="real data ../shared/data/delft/bgt not present")
def test_real_bgt_wegdeel_functions_map_to_subtypes():
    src = R.read_polygons(BGT / "bgt_wegdeel.sqlite", "function")
    assert len(src.polygons) == 151 and src.epsg == 28992
    enu = R.polygons_to_enu(src, FRAME)
    assert len(enu) == 151                                 # every BGT function is mapped
    counts = {int(k): int(v) for k, v in zip(*np.unique(enu.labels, return_counts=True))}
    assert counts == {L.STREET_SIDE: 32, L.PARKING: 36, L.FOOTWAY: 83}
    # Polygons lie around the mission origin (the data's crop is ~0.26 x 0.23 km).
    c = np.array([[p.centroid.x, p.centroid.y] for p in enu.polygons])
    assert np.abs(c).max() < 300 and np.abs(np.median(c, axis=0)).max() < 80
