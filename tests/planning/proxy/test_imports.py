"""Proxy imports: LAS/LAZ class mapping, reprojection into the mission ENU frame, cropping,
thinning, PLY / XYZ / CityJSON readers, bad input, and the real Delft lidar + 3DBAG data."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import laspy
import numpy as np
import pytest
from pyproj import Transformer

from planning import labels as L
from planning.errors import InputError
from planning.geodesy import LocalFrame
from planning.proxy import imports as I
from planning.proxy.cityjson import read_cityjson
from planning.proxy.model import ProxyModel
from scene_fixtures import cube_cityjson

ROOT = Path(__file__).resolve().parents[3]
DATA = ROOT.parent / "shared" / "data" / "delft"
DELFT_MISSION = ROOT / "missions" / "delft.toml"
# Delft mission origin (missions/delft.toml) and its RD New coordinates.
ORIGIN = (52.01191259769962, 4.366652486469554, 0.33)
FRAME = LocalFrame.from_origin(*ORIGIN)
RD = Transformer.from_crs(4326, 28992, always_xy=True)
X0, Y0 = RD.transform(ORIGIN[1], ORIGIN[0])

needs_data = pytest.mark.skipif(not (DATA / "ahn3_cropped_1.laz").is_file(),
                                reason="real data ../shared/data/delft not present")


def write_las(path: Path, xyz: np.ndarray, classes: np.ndarray) -> Path:
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.offsets = xyz.min(axis=0) if len(xyz) else np.zeros(3)
    header.scales = np.array([0.001, 0.001, 0.001])
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    las.classification = classes.astype(np.uint8)
    las.write(str(path))
    return path


# ------------------------------------------------------------------------------------ LAS


def test_las_reprojects_rd_offsets_into_enu_preserving_distances(tmp_path):
    # Points 30 m east and 40 m north of the origin in RD: RD is conformal with scale ~0.9999
    # and its grid north differs from true north by < 1.5 deg here.
    off = np.array([[0.0, 0.0], [30.0, 0.0], [0.0, 40.0], [-50.0, -20.0]])
    xyz = np.column_stack([X0 + off[:, 0], Y0 + off[:, 1], [0.33, 5.33, 10.33, 2.0]])
    f = write_las(tmp_path / "a.las", xyz, np.array([2, 6, 5, 2]))
    imp = I.import_proxy([f], 28992, FRAME, I.Crop(100.0), voxel_m=0, normals=False)
    enu = imp.proxy.points_enu
    assert np.abs(enu[0]).max() < 0.01                      # the origin maps to (0, 0, 0)
    for k in (1, 2, 3):
        assert np.linalg.norm(enu[k, :2]) == pytest.approx(np.linalg.norm(off[k]), rel=5e-4)
        ang = np.degrees(np.arctan2(enu[k, 1], enu[k, 0]) - np.arctan2(off[k, 1], off[k, 0]))
        assert 0.01 < abs(ang) < 1.5                       # rotated by the grid convergence
    # Heights: z kept relative to the origin altitude (within the curvature drop, < 1 mm).
    assert enu[:, 2] == pytest.approx([0.0, 5.0, 10.0, 1.67], abs=2e-3)
    assert list(imp.proxy.labels) == [L.OTHER, L.BUILDING, L.TREE, L.OTHER]
    assert list(imp.ground) == [True, False, False, True]


def test_las_class_mapping_noise_dropped_and_overrides(tmp_path):
    classes = np.array([0, 1, 2, 3, 4, 5, 6, 7, 9, 11, 18, 26])
    xyz = np.column_stack([X0 + np.arange(12), np.full(12, Y0), np.ones(12)])
    f = write_las(tmp_path / "c.las", xyz, classes)
    cloud = I.read_las(f)
    assert len(cloud) == 10                                   # 7 and 18 are noise
    assert list(cloud.labels) == [L.OTHER, L.OTHER, L.OTHER, L.LOW_VEGETATION, L.TREE, L.TREE,
                                  L.BUILDING, L.WATER, L.STREET, L.OTHER]
    over = I.read_las(f, class_map={1: L.TREE, 26: 255})
    assert len(over) == 9 and over.labels[1] == L.TREE


def test_tall_unclassified_points_become_trees_low_ones_stay_other(tmp_path):
    g = np.array([[X0 + x, Y0 + y, 0.0] for x in range(0, 10, 2) for y in range(0, 10, 2)])
    u = np.array([[X0 + 4, Y0 + 4, 6.0], [X0 + 5, Y0 + 5, 0.8]])     # crown / street furniture
    xyz = np.vstack([g, u])
    f = write_las(tmp_path / "t.laz", xyz, np.r_[np.full(len(g), 2), 1, 1])
    cloud = I.read_las(f, tall_unclassified_as_tree_m=2.5)
    assert list(cloud.labels[-2:]) == [L.TREE, L.OTHER]


def test_crop_and_voxel_thinning_keep_majority_label(tmp_path):
    rng = np.random.default_rng(1)
    # One 1 m voxel with 5 building points and 2 tree points; one far point outside the crop.
    inside = np.column_stack([X0 + 0.1 + rng.random(7) * 0.8, Y0 + 0.1 + rng.random(7) * 0.8,
                              0.33 + 0.1 + rng.random(7) * 0.8])
    far = np.array([[X0 + 300.0, Y0, 0.33]])
    f = write_las(tmp_path / "v.las", np.vstack([inside, far]), np.r_[[6] * 5, [5] * 2, 6])
    imp = I.import_proxy([f], 28992, FRAME, I.Crop(50.0), voxel_m=1.0, normals=False)
    assert len(imp.proxy) == 1
    assert imp.proxy.labels[0] == L.BUILDING
    box = I.import_proxy([f], 28992, FRAME, I.Crop(box_enu_m=(250, -10, 350, 10)), voxel_m=0,
                         normals=False)
    assert len(box.proxy) == 1 and box.proxy.points_enu[0, 0] > 250


# -------------------------------------------------------------------------- bad input


def test_corrupt_and_empty_las_raise_input_error_naming_the_file(tmp_path):
    bad = tmp_path / "bad.laz"
    bad.write_bytes(b"LASF" + bytes(range(256)) * 3)
    with pytest.raises(InputError, match="bad.laz.*not a readable LAS"):
        I.read_las(bad)
    empty = write_las(tmp_path / "empty.las", np.zeros((0, 3)), np.zeros(0))
    with pytest.raises(InputError, match="empty.las.*no points"):
        I.read_las(empty)


def test_unknown_epsg_and_site_outside_frame(tmp_path):
    f = write_las(tmp_path / "a.las", np.array([[X0, Y0, 0.0], [X0 + 1, Y0, 0.0]]),
                  np.array([2, 2]))
    with pytest.raises(InputError, match="EPSG:99999 is not a coordinate reference system"):
        I.import_proxy([f], 99999, FRAME, I.Crop())
    # The same numbers read as UTM 31N lie hundreds of km from Delft.
    with pytest.raises(InputError, match="no point lies within 150 m.*--epsg"):
        I.import_proxy([f], 32631, FRAME, I.Crop())
    with pytest.raises(InputError, match="EPSG:5709 .* is a vertical CRS only"):
        I.import_proxy([f], 5709, FRAME, I.Crop())            # NAP height alone
    with pytest.raises(InputError, match="unknown file type .foo"):
        I.read_source(tmp_path / "x.foo")


# ------------------------------------------------------------------------ PLY / XYZ


def test_xyz_and_ply_with_labels_roundtrip(tmp_path):
    txt = tmp_path / "p.xyz"
    txt.write_text(f"# x y z label\n{X0} {Y0} 1.33 1\n{X0 + 3},{Y0},0.33,17\n")
    c = I.read_xyz(txt)
    assert list(c.labels) == [L.BUILDING, L.STREET_SIDE] and list(c.ground) == [False, True]
    ply = tmp_path / "p.ply"
    ProxyModel(c.points, c.labels).to_ply(ply)           # x y z label, in RD
    imp = I.import_proxy([ply], 28992, FRAME, I.Crop(), voxel_m=0, normals=False)
    assert list(imp.proxy.labels) == [L.BUILDING, L.STREET_SIDE]
    assert imp.proxy.points_enu[1, 0] == pytest.approx(3.0, abs=0.01)
    txt.write_text(f"{X0} {Y0} 1.0 1\n{X0} {Y0} 1.0\n")
    with pytest.raises(InputError, match="p.xyz.*point 2"):
        I.read_xyz(txt)
    txt.write_text(f"{X0} {Y0} 1.0 300\n")
    with pytest.raises(InputError, match="p.xyz: label: label value.*300.*allowed: 0-6"):
        I.read_xyz(txt)


# --------------------------------------------------------------------------- CityJSON


def test_cityjson_cube_sampled_on_visible_faces_with_outward_normals(tmp_path):
    f = tmp_path / "cube.city.json"
    f.write_text(json.dumps(cube_cityjson(X0, Y0)))
    c = read_cityjson(f, spacing_m=0.5)
    assert len(c) == 5 * 64                    # bottom skipped; 8 x 8 samples per 4 x 4 face
    assert (c.labels == L.BUILDING).all()
    centre = c.points.mean(axis=0) * 0 + (X0 + 2, Y0 + 2, 0.33 + 2)
    outward = np.einsum("ij,ij->i", c.points - centre, c.normals)
    assert (outward > 0).all()
    imp = I.import_proxy([f], 28992, FRAME, I.Crop(), voxel_m=0)
    top = imp.proxy.points_enu[imp.proxy.normals[:, 2] > 0.99]
    assert len(top) == 64 and top[:, 2] == pytest.approx(4.0, abs=0.01)


def test_cityjson_bad_input(tmp_path):
    f = tmp_path / "bad.city.json"
    f.write_text("{\"type\": \"CityJSON\", \"CityObjects\": ")
    with pytest.raises(InputError, match="bad.city.json.*not valid CityJSON"):
        read_cityjson(f)
    f.write_text(json.dumps({"type": "FeatureCollection", "features": []}))
    with pytest.raises(InputError, match="not CityJSON"):
        read_cityjson(f)
    d = cube_cityjson(X0, Y0)
    d["CityObjects"]["b1"]["geometry"][0]["boundaries"][0][0][0] = [0, 3, 2, 99]
    f.write_text(json.dumps(d))
    with pytest.raises(InputError, match="b1: a boundary refers to a vertex"):
        read_cityjson(f)
    f.write_text("")
    with pytest.raises(InputError, match="empty file"):
        read_cityjson(f)


# -------------------------------------------------------------------------- real data


@pytest.fixture(scope="module")
def delft_lidar():
    return I.import_proxy([DATA / "ahn3_cropped_1.laz", DATA / "ahn3_cropped_2.laz"], 28992,
                          FRAME, I.Crop(60.0), voxel_m=0.5, tall_unclassified_as_tree_m=2.5,
                          normals=False)


@needs_data
@pytest.mark.data
def test_delft_lidar_target_roof_at_seed_and_3dbag_roofs_on_lidar(delft_lidar):
    from scipy.spatial import cKDTree

    p = delft_lidar.proxy
    assert set(np.unique(p.labels)) >= {L.OTHER, L.BUILDING, L.TREE}
    # The mission seed [0, 0, 8.3] is on a lidar roof: building points right there.
    near = (np.hypot(p.points_enu[:, 0], p.points_enu[:, 1]) < 2.0)
    assert (p.labels[near] == L.BUILDING).mean() > 0.9
    assert np.median(p.points_enu[near, 2]) == pytest.approx(8.3, abs=0.4)
    ground = p.points_enu[delft_lidar.ground]
    assert np.median(ground[:, 2]) == pytest.approx(0.0, abs=0.5)
    # An independent source: 3DBAG LoD2.2 roofs, reprojected the same way, lie on the lidar
    # building points (median gap of a few decimetres: sampling and model generalisation).
    bag = I.import_proxy([DATA / "3dbag_delft_99bldg_lod22.city.jsonl"], 28992, FRAME,
                         I.Crop(55.0), voxel_m=0, spacing_m=1.0, normals=False)
    roof = bag.proxy.points_enu[bag.proxy.normals[:, 2] > 0.5]       # flat and pitched roofs
    assert len(roof) > 100
    d, _ = cKDTree(p.points_enu[p.labels == L.BUILDING]).query(roof)
    assert np.median(d) < 0.4
    # Walls stand on the ground: the lowest 3DBAG points are at lidar ground height.
    assert np.percentile(bag.proxy.points_enu[:, 2], 2) == pytest.approx(0.0, abs=0.7)


@needs_data
@pytest.mark.data
def test_cjio_cityjson_v2_delft_has_buildings_roads_and_vegetation():
    c = read_cityjson(DATA / "cjio_delft_v2.city.json", spacing_m=2.0)
    ids = set(np.unique(c.labels))
    assert {L.BUILDING, L.STREET, L.LOW_VEGETATION, L.WATER} <= ids
    imp = I.to_mission_frame(c, 7415, FRAME, I.Crop(60.0), "cjio")    # compound RD + NAP
    b = imp.proxy.points_enu[imp.proxy.labels == L.BUILDING]
    assert len(b) > 200 and b[:, 2].max() > 5.0


def run_gcs(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", "from gcs.cli import app; app()",
                           *map(str, args)], cwd=ROOT, capture_output=True, text=True,
                          timeout=900, check=False)


def test_scene_import_recipe_is_validated_naming_the_key(tmp_path):
    from planning.config import load_mission
    m = tmp_path / "m.toml"
    m.write_text(f'extends = "{DELFT_MISSION}"\n[scene.import]\nfiles = []\n')
    with pytest.raises(InputError, match="non-empty list") as e:
        load_mission(m)
    assert e.value.key == "scene.import.files"
    m.write_text(f'extends = "{DELFT_MISSION}"\n[scene.import]\nfiles = ["a.laz"]\n'
                 'epsg = "28992"\nvoxel = 0.5\n')
    with pytest.raises(InputError, match="unknown key") as e:
        load_mission(m)
    assert e.value.key == "scene.import.voxel"
    # Paths are resolved against the file that wrote them (missions/, not tmp_path).
    spec = load_mission(DELFT_MISSION).scene.proxy_import
    assert spec.files[0] == (ROOT.parent / "shared" / "data" / "delft" /
                             "ahn3_cropped_1.laz").resolve()
    assert spec.epsg == "28992" and spec.radius_m == 80.0


@needs_data
@pytest.mark.data
def test_cli_import_delft_with_bgt_roads_and_bad_epsg_writes_nothing(tmp_path):
    out = tmp_path / "proxy.ply"
    laz = [DATA / "ahn3_cropped_1.laz", DATA / "ahn3_cropped_2.laz"]
    r = run_gcs("import-proxy", *laz, "--epsg", "99999", "--mission", DELFT_MISSION,
                "--out", out)
    assert r.returncode == 2 and "EPSG:99999" in r.stderr and len(r.stderr.splitlines()) == 1
    assert not out.exists() and not list(tmp_path.iterdir())
    r = run_gcs("import-proxy", *laz, "--epsg", "28992", "--mission", DELFT_MISSION,
                "--radius", "40", "--voxel", "0.8", "--tall-unclassified-as-tree", "2.5",
                "--roads", DATA / "bgt" / "bgt_wegdeel.sqlite", "--out", out)
    assert r.returncode == 0, r.stderr
    p = ProxyModel.from_ply(out)
    ids = set(np.unique(p.labels))
    assert {L.BUILDING, L.TREE, L.STREET_SIDE, L.FOOTWAY, L.PARKING} <= ids
    assert p.normals is not None
    # Road subtypes only on the ground: nothing high is a road.
    roads = np.isin(p.labels, (L.STREET_SIDE, L.FOOTWAY, L.PARKING))
    assert np.percentile(p.points_enu[roads, 2], 99) < 2.0


@needs_data
@pytest.mark.data
@pytest.mark.slow
def test_delft_mission_plans_end_to_end_from_imported_lidar_and_bgt(tmp_path):
    """missions/delft.toml as documented: one `gcs plan` builds the proxy from AHN3 + BGT roads
    ([scene.import]) on the first run, then plans; a second run reuses the proxy."""
    proxy = tmp_path / "proxy.ply"
    mission = tmp_path / "delft.toml"
    mission.write_text(f'extends = "{DELFT_MISSION}"\n[scene]\nproxy = "proxy.ply"\n'
                       "[optimization]\ntime_limit_s = 5.0\nmax_length_m = 500.0\n")
    r = run_gcs("plan", mission, "--out", tmp_path / "plan", "--no-report", "--no-baselines")
    assert r.returncode == 0, r.stderr
    assert "building it from" in r.stderr and proxy.is_file()
    built = ProxyModel.from_ply(proxy)
    assert {L.BUILDING, L.TREE, L.STREET_SIDE, L.PARKING} <= set(np.unique(built.labels))
    plan = json.loads((tmp_path / "plan" / "plan.json").read_text())
    m = plan["metrics"]
    views = [w for w in plan["waypoints"] if w.get("capture")]
    assert len(views) >= 30 and m["path_length_m"] <= 500.0 + 1e-6
    assert m["prohibited_viewpoints"] == 0                  # never over a neighbour's roof
    assert m["predicted"]["certainty"] > 0.15
    # Road subtypes from BGT reached the planner as restricted zones with their limits.
    limits = {z["label"]: z["limit_m"] for z in plan["zones"]["restricted"]}
    assert limits.get("street_side") == 40.0 and limits.get("parking") == 40.0
    # Every capture stays within the vehicle ceiling and well clear of the ground.
    z = np.array([w["enu_m"][2] for w in views])
    assert z.min() >= 2.0 and z.max() <= 60.0
