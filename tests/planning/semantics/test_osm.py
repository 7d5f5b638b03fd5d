"""OpenStreetMap overlay: road subtypes within each road's width, widths from tags, parking
areas, configurable mapping, bad input, and the real extract ../shared/data/osm/test.osm.pbf."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planning import labels as L
from planning.errors import InputError
from planning.geodesy import LocalFrame
from planning.proxy.model import ProxyModel
from planning.semantics import osm as O

from mission_text import mission_toml

ROOT = Path(__file__).resolve().parents[3]
PBF = ROOT.parent / "shared" / "data" / "osm" / "test.osm.pbf"
FRAME = LocalFrame.from_origin(47.3769, 8.5417, 408.0)


def osm_xml(tmp_path: Path) -> Path:
    """A trunk road along x (y = 0, no tags: 16 m wide), a residential street along y at
    x = 40 with width=5, a footway, and a parking area and a building as closed ways."""
    nodes, ways = [], []

    def node(e, n):
        lat, lon, _ = FRAME.to_geodetic(np.array([[e, n, 0.0]]))
        nodes.append(f'<node id="{len(nodes) + 1}" version="1" lat="{lat[0]:.9f}" '
                     f'lon="{lon[0]:.9f}"/>')
        return len(nodes)

    def way(pts, tags):
        ids = [node(*p) for p in pts]
        if tags.pop("_closed", False):
            ids.append(ids[0])
        nd = "".join(f'<nd ref="{i}"/>' for i in ids)
        tg = "".join(f'<tag k="{k}" v="{v}"/>' for k, v in tags.items())
        ways.append(f'<way id="{len(ways) + 1}" version="1">{nd}{tg}</way>')

    way([(-100, 0), (100, 0)], {"highway": "trunk"})
    way([(40, -100), (40, 100)], {"highway": "residential", "width": "5 m"})
    way([(-40, 20), (-40, 60)], {"highway": "footway"})
    way([(-30, -40), (-10, -40), (-10, -25), (-30, -25)], {"amenity": "parking",
                                                             "_closed": True})
    way([(10, 30), (25, 30), (25, 45), (10, 45)], {"building": "yes", "_closed": True})
    f = tmp_path / "site.osm"
    f.write_text('<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6">'
                 + "".join(nodes) + "".join(ways) + "</osm>\n")
    return f


def test_street_points_within_road_width_get_subtypes(tmp_path):
    feats = O.read_osm(osm_xml(tmp_path))
    assert len(feats.highways) == 3 and len(feats.parking) == 1 and len(feats.buildings) == 1
    widths = {hw: w for _, hw, w, _ in feats.highways}
    assert widths == {"trunk": 16.0, "residential": 5.0, "footway": 2.5}
    ov = O.to_enu(feats, FRAME)
    pts = np.array([
        [-60, 7.5, 0], [-60, 8.5, 0],          # inside / outside the trunk's 8 m half width
        [42.4, 60, 0], [42.6, 60, 0],          # inside / outside the residential 2.5 m
        [-40, 40, 0],                          # on the footway
        [-20, -30, 0],                         # in the parking area
        [-60, 0, 0],                           # on the trunk, but a car
        [0, 60, 0],                            # street far from any road
        [40, 0, 0],                            # crossing: the more restrictive trunk wins
    ], float)
    lab = np.full(len(pts), L.STREET, np.uint8)
    lab[6] = L.CAR
    out = O.apply_overlay(ProxyModel(pts, lab), ov).labels
    assert list(out) == [L.STREET_MAJOR, L.STREET, L.STREET_SIDE, L.STREET, L.FOOTWAY,
                         L.PARKING, L.CAR, L.STREET, L.STREET_MAJOR]
    # Buildings projected into ENU: the 15 x 15 m footprint.
    assert ov.buildings[0].area == pytest.approx(225.0, rel=1e-3)


def test_mapping_file_changes_classes_and_widths(tmp_path):
    feats_path = osm_xml(tmp_path)
    m = tmp_path / "map.toml"
    m.write_text('[highway]\ntrunk = "street_side"\nfootway = "none"\n[width_m]\ntrunk = 30\n')
    mapping = O.load_mapping(m)
    feats = O.read_osm(feats_path, mapping)
    assert {hw for _, hw, _, _ in feats.highways} == {"trunk", "residential"}
    ov = O.to_enu(feats, FRAME, mapping)
    out = O.apply_overlay(ProxyModel(np.array([[-60.0, 14.0, 0.0]]), [L.STREET]), ov).labels
    assert out[0] == L.STREET_SIDE
    m.write_text('[highway]\ntrunk = "autobahn"\n')
    with pytest.raises(InputError, match="highway.trunk: unknown label 'autobahn'"):
        O.load_mapping(m)
    m.write_text('[colours]\n')
    with pytest.raises(InputError, match="unknown key.*colours"):
        O.load_mapping(m)


def test_width_tag_parsing():
    m = O.OsmMapping()
    assert m.width_of("primary", "9.5", None) == 9.5
    assert m.width_of("primary", "7,5 m", None) == 7.5
    assert m.width_of("primary", "wide", "3") == pytest.approx(9.75)
    assert m.width_of("primary", None, None) == 12.0
    assert m.width_of("bus_guideway", None, None) == m.default_width_m


def test_bad_osm_input(tmp_path):
    empty = tmp_path / "empty.osm.pbf"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match="empty.osm.pbf: the OSM file is empty"):
        O.read_osm(empty)
    bad = tmp_path / "bad.osm.pbf"
    bad.write_bytes(bytes(range(256)) * 40)
    with pytest.raises(InputError, match="bad.osm.pbf: not a readable OSM file"):
        O.read_osm(bad)
    xml = tmp_path / "bad.osm"
    xml.write_text("<osm><node id='1' lat='1' lon='2'>")
    with pytest.raises(InputError, match="bad.osm"):
        O.read_osm(xml)
    with pytest.raises(InputError, match="OSM file not found"):
        O.read_osm(tmp_path / "missing.osm")


needs_pbf = pytest.mark.skipif(not PBF.is_file(), reason="real data ../shared/data/osm absent")


@needs_pbf
@pytest.mark.data
def test_real_extract_motorway_and_residential_subtypes():
    feats = O.read_osm(PBF)
    assert len(feats.highways) > 300 and len(feats.buildings) > 2000
    motorway = next(line for line, hw, _, _ in feats.highways if hw == "motorway")
    mid = motorway.interpolate(0.5, normalized=True)
    frame = LocalFrame.from_origin(mid.y, mid.x, 0.0)
    ov = O.to_enu(feats, frame, radius_m=400.0)
    assert set(np.unique(ov.roads.labels)) >= {L.STREET_MAJOR, L.STREET_SIDE, L.FOOTWAY}
    # Street points on a 4 m grid: on the motorway centre line -> major; far off -> unchanged.
    g = np.arange(-200, 201, 4.0)
    gx, gy = np.meshgrid(g, g)
    pts = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    pts = np.vstack([[0.0, 0.0, 0.0], pts])
    out = O.apply_overlay(ProxyModel(pts, np.full(len(pts), L.STREET)), ov).labels
    assert out[0] == L.STREET_MAJOR
    share = {k: float(np.mean(out == k)) for k in (L.STREET, L.STREET_MAJOR, L.STREET_SIDE)}
    assert 0.01 < share[L.STREET_MAJOR] < 0.3 and share[L.STREET_SIDE] > 0.01
    assert share[L.STREET] > 0.4                    # most of the grid is not on any road
    # Buildings are footprints in metres: typical houses of tens to hundreds of m².
    areas = np.array([b.area for b in ov.buildings])
    assert len(areas) > 20 and 30 < np.median(areas) < 2000


@needs_pbf
@pytest.mark.data
def test_cli_osm_overlay_writes_subtypes_and_fails_cleanly(tmp_path):
    feats = O.read_osm(PBF)
    line = next(line for line, hw, _, _ in feats.highways if hw == "secondary")
    mid = line.interpolate(0.5, normalized=True)
    mission = tmp_path / "m.toml"
    mission.write_text(mission_toml(origin=(mid.y, mid.x, 10.0), seed_enu_m=(0.0, 0.0, 5.0)))
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-60, 60, (500, 2)), np.zeros(500)])
    lab = np.where(rng.random(500) < 0.5, L.STREET, L.LOW_VEGETATION).astype(np.uint8)
    pts[0], lab[0] = (0, 0, 0), L.STREET
    ProxyModel(pts, lab).to_ply(tmp_path / "proxy.ply", extra={"views": np.arange(500,
                                                                                   dtype="u2")})
    out = tmp_path / "out.ply"
    cmd = [sys.executable, "-c", "from gcs.cli import app; app()", "osm-overlay",
           str(tmp_path / "proxy.ply"), "--osm", str(PBF), "--mission", str(mission),
           "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT, check=False)
    assert r.returncode == 0, r.stderr
    p = ProxyModel.from_ply(out)
    assert p.labels[0] == L.STREET_MAJOR                        # on the secondary road
    assert (p.labels[lab == L.LOW_VEGETATION] == L.LOW_VEGETATION).all()
    from plyfile import PlyData
    assert (PlyData.read(str(out))["vertex"]["views"] == np.arange(500)).all()   # kept
    # A site far from the extract: one line, exit 2, nothing written.
    mission.write_text(mission_toml(origin=(47.0, mid.x, 10.0), seed_enu_m=(0.0, 0.0, 5.0)))
    out2 = tmp_path / "out2.ply"
    r = subprocess.run(cmd[:-1] + [str(out2)], capture_output=True, text=True, timeout=120,
                       check=False, cwd=ROOT)
    assert r.returncode == 2 and "covers another area" in r.stderr
    assert not out2.exists()
