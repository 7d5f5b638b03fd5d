"""Broken inputs for every `gcs` command, derived from valid ones (tests/e2e/fuzz/test_fuzz.py runs them).

:func:`build_base` writes one valid input of each kind (mission, proxy PLY, plan directory,
QGroundControl .plan, KML, OSM XML, LAS, CityJSON, exploration photos); :func:`build_cases`
derives the broken variants from them, each in its own folder, and returns one :class:`Case` per
command line. A case says what the one error line must name (file, key, value, what is
allowed); the runner checks exit code 2, exactly that one line, no traceback, and that the
case's folder (inputs and output location) is byte-for-byte unchanged.

Families (``Case.family``) are listed in the README's bad-input section. ``slow`` cases are the
long tail (more values of the same mutations, commands that import the heavy stacks); the
default run keeps one representative of each mutation per command.
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"
HOUSE = ROOT / "missions" / "house.toml"
DELFT = ROOT / "missions" / "delft.toml"


@dataclass(frozen=True)
class Case:
    """One command line that must fail cleanly.

    ``expect``: substrings the error line must contain (case-insensitive), e.g. the file name,
    the key and the offending value. ``watch``: folder that must be unchanged afterwards.
    ``xfail``: reason, where the fix belongs to code being rewritten elsewhere.
    ``in_process``: run by calling the CLI app in the test process (tests/e2e/fuzz/test_fuzz.py) rather
    than as a `gcs` process; set for input-reader cases (see ``IN_PROCESS_FAMILIES``)."""
    family: str
    name: str
    argv: tuple[str, ...]
    expect: tuple[str, ...]
    watch: Path
    slow: bool = False
    xfail: str | None = None
    timeout_s: float = 60.0
    in_process: bool = False

    @property
    def id(self) -> str:
        return f"{self.family}/{self.name}"


@dataclass
class Base:
    root: Path
    mission: Path = None          # house mission (fast optimisation)
    plan_dir: Path = None         # contract-exact plan directory (view_fixtures)
    other_plan_dir: Path = None   # a different plan (6 views)
    link_plan: Path = None        # a plan safe to fly (link_fixtures)
    qgc: Path = None              # QGroundControl .plan exported from plan_dir
    kml: Path = None
    osm: Path = None              # OSM XML around plan_dir's origin
    proxy: Path = None            # plan_dir's proxy
    plan_mission: Path = None     # plan_dir's mission
    las: Path = None              # LAS near the Delft origin (RD New)
    cityjson: Path = None
    photos: Path = None           # 3 exploration photos of the house mission's camera
    extra: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- valid inputs


def build_base(root: Path) -> Base:
    """Valid inputs of every kind (each one is accepted by its command; tested elsewhere)."""
    import laspy
    from pyproj import Transformer

    from gcs import export as E
    from planning.config import load_mission
    from planning.geodesy import LocalFrame
    from planning.proxy.photos import write_image
    from view_fixtures import ORIGIN, make_plan_dir

    root.mkdir(parents=True, exist_ok=True)
    b = Base(root)
    b.mission = root / "house.toml"
    b.mission.write_text(f'extends = "{HOUSE}"\n[optimization]\ntime_limit_s = 0.5\n')
    b.plan_dir = make_plan_dir(root / "plan")
    b.other_plan_dir = make_plan_dir(root / "plan6", n_views=6, seed=1)
    # A plan with a passed safety record: the link commands get past the unsafe-plan gate to
    # the URL and option checks.
    from link_fixtures import make_plan, write_plan_dir
    b.link_plan = write_plan_dir(root / "link_plan", make_plan(n_views=4))
    b.proxy = b.plan_dir / "proxy.ply"
    b.plan_mission = b.plan_dir / "mission.toml"
    b.qgc = root / "a.plan"
    E.write_qgc_plan(b.plan_dir, b.qgc)
    b.kml = root / "a.kml"
    E.write_kml(b.plan_dir, b.kml)

    frame = LocalFrame.from_origin(*ORIGIN)
    nodes, ways = [], []
    for i, (e, n) in enumerate([(-40.0, -13.0), (40.0, -13.0)]):
        lat, lon, _ = frame.to_geodetic(np.array([[e, n, 0.0]]))
        nodes.append(f'<node id="{i + 1}" version="1" lat="{lat[0]:.9f}" lon="{lon[0]:.9f}"/>')
    ways.append('<way id="1" version="1"><nd ref="1"/><nd ref="2"/>'
                '<tag k="highway" v="residential"/></way>')
    b.osm = root / "site.osm"
    b.osm.write_text('<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6">'
                     + "".join(nodes) + "".join(ways) + "</osm>\n")

    # LAS / CityJSON in RD New around the Delft mission origin.
    m = load_mission(DELFT)
    rd = Transformer.from_crs(4326, 28992, always_xy=True)
    x0, y0 = rd.transform(m.scene.origin_lon_deg, m.scene.origin_lat_deg)
    b.extra["rd"] = (x0, y0)
    rng = np.random.default_rng(0)
    xyz = np.column_stack([x0 + rng.uniform(-20, 20, 400), y0 + rng.uniform(-20, 20, 400),
                           rng.uniform(0, 10, 400)])
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.offsets = xyz.min(axis=0)
    header.scales = np.array([0.001, 0.001, 0.001])
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    las.classification = rng.choice([2, 6], 400).astype(np.uint8)
    b.las = root / "site.las"
    las.write(str(b.las))
    from scene_fixtures import cube_cityjson     # the import tests' valid CityJSON building
    b.cityjson = root / "cube.city.json"
    b.cityjson.write_text(json.dumps(cube_cityjson(x0, y0)))

    # Exploration photos: the house mission's camera, around its origin.
    hm = load_mission(b.mission)
    hframe = LocalFrame.from_origin(hm.scene.origin_lat_deg, hm.scene.origin_lon_deg,
                                    hm.scene.origin_alt_m)
    cam = hm.camera
    b.photos = root / "photos"
    for i in range(3):
        rgb = rng.integers(0, 255, (cam.image_height_px, cam.image_width_px, 3), dtype=np.uint8)
        write_image(b.photos, f"img_{i:04d}.jpg", rgb, (i * 5.0, 0.0, 60.0), 0.0, -90.0, cam,
                    hframe, labels=np.zeros(rgb.shape[:2], np.uint8))
    return b


# ----------------------------------------------------------------------------- helpers

# Families whose cases stop in an input reader before any work: the mission loader
# (planning.config.load_mission, called by `gcs plan` before anything heavy is imported), the
# proxy PLY reader (`gcs plan`, `gcs osm-overlay`), the QGroundControl .plan reader (`gcs
# import-plan`), the LAS / CityJSON / XYZ readers (`gcs import-proxy`) and the OSM readers (`gcs
# osm-overlay`). As processes they cost 0.5-1.5 s CPU each, nearly all of it Python start-up and
# imports, for a check that takes milliseconds. They run in the test process through the same
# CLI app (same argv, exit code, one line, unchanged folder; tests/e2e/fuzz/test_fuzz.py); the cases in
# ``KEEP_AS_PROCESS`` stay real `gcs` processes, so each reader's errors are still seen end to
# end (console script, stderr, exit status), and so do xfail cases (a reader that accepts the
# breakage goes on working, and only a process can be stopped at its timeout).
#
# Broken plan directories too, for the commands that only read and write files (the plan
# reader, planning.plan_file.read_plan): the link and simulator commands stay processes.
# family: the commands run in process (None: all).
IN_PROCESS_FAMILIES = {"mission-value": None, "mission-file": None, "proxy-ply": None,
                       "qgc-plan": None, "import-proxy": None, "osm": None,
                       "plan-dir": ("export", "report", "preview", "evaluate")}
KEEP_AS_PROCESS = {
    "mission-value": {"scene.origin_lat_deg=wrong-type", "scene.origin_lon_deg=nan",
                      "scene.origin_alt_m=huge", "scene.origin_lat_deg=inf"},
    "mission-file": {"empty", "binary", "truncated-50", "unknown-section", "missing-scene.proxy",
                     "proxy-missing", "extends-loop", "mission-is-folder", "mission-missing"},
    "proxy-ply": {"empty[plan]", "truncated[plan]", "nan-x[plan]", "no-label[osm-overlay]"},
    "qgc-plan": {"empty", "truncated", "home-nan", "missing"},
    "import-proxy": {"las-empty", "laz-real-truncated", "wrong-crs-4326", "cityjson-truncated",
                     "xyz-text-column", "missing-file"},
    "osm": {"empty", "truncated-xml", "pbf-real-truncated", "map-unknown-label"},
    "plan-dir": {"no-plan-json[export]", "truncated-plan-json[report]",
                 "waypoint-enu-nan[preview]", "no-plan-json[evaluate]", "dir-missing[report]"},
}


class _Builder:
    """Collects cases; ``folder()`` gives each case its own directory."""

    def __init__(self, root: Path, base: Base):
        self.root, self.base, self.cases, self._n = root, base, [], 0

    def folder(self) -> Path:
        self._n += 1
        d = self.root / f"c{self._n:04d}"
        d.mkdir(parents=True)
        return d

    def add(self, family: str, name: str, argv, expect, watch: Path, **kw) -> None:
        commands = IN_PROCESS_FAMILIES.get(family, ())
        kw.setdefault("in_process", (commands is None or str(argv[0]) in commands)
                      and not kw.get("xfail") and name not in KEEP_AS_PROCESS.get(family, ()))
        self.cases.append(Case(family, name, tuple(str(a) for a in argv),
                               tuple(str(e) for e in expect), watch, **kw))

    def copy_plan(self, d: Path, src: Path | None = None) -> Path:
        p = d / "plan"
        shutil.copytree(src or self.base.plan_dir, p)
        return p


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return str(v)


def _value_text(v) -> str:
    """How the offending value appears in the message (Python's repr / str of the float)."""
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, bool):
        return str(v)
    return str(float(v)) if isinstance(v, (int, float)) else repr(v)


# (section, key, lo, hi, integer): numeric keys of the mission file and their allowed ranges
# (planning/config.py); a value outside them must be refused naming the key.
NUMERIC_KEYS = [
    ("scene", "origin_lat_deg", -90, 90, False), ("scene", "origin_lon_deg", -180, 180, False),
    ("scene", "origin_alt_m", -500, 9000, False),
    ("target", "surface_spacing_m", 0.1, 10, False), ("target", "seed_radius_m", 0.1, 50, False),
    ("camera", "sensor_width_mm", 1, 100, False), ("camera", "sensor_height_mm", 1, 100, False),
    ("camera", "focal_length_mm", 1, 1000, False), ("camera", "image_width_px", 16, 100000, True),
    ("camera", "image_height_px", 16, 100000, True),
    ("requirements", "gsd_cm", 0, 100, False), ("requirements", "views_per_point", 1, 50, True),
    ("requirements", "alpha_min_deg", 0, 89, False),
    ("requirements", "alpha_max_deg", 1, 90, False),
    ("requirements", "min_overlap", 0, 0.99, False),
    ("viewpoints", "grid_spacing_m", 0.5, 50, False),
    ("viewpoints", "safety_buffer_m", 0.5, 100, False),
    ("viewpoints", "look_at_k", 0.1, 20, False), ("viewpoints", "box_margin_m", 0, 200, False),
    ("viewpoints", "min_ground_clearance_m", 0.5, 100, False),
    ("optimization", "lambda", 0, 1000, False),
    ("optimization", "max_length_m", 0, 100000, False),
    ("optimization", "time_limit_s", 0.1, 3600, False),
    ("optimization", "seed", 0, 2**31 - 1, True),
    ("vehicle", "speed_m_s", 0.1, 30, False), ("vehicle", "min_altitude_m", 0, 500, False),
    ("vehicle", "max_altitude_m", 1, 1000, False),
    ("vehicle", "usable_flight_time_s", 30, 36000, False),
    ("vehicle", "acceptance_radius_m", 0.1, 20, False), ("vehicle", "hold_s", 0, 60, False),
    ("vehicle", "max_mission_items", 16, 100000, True),
]


# ----------------------------------------------------------------------------- families


def _mission_values(B: _Builder) -> None:
    """Every numeric mission key: wrong type, NaN, ±inf, below and above its range, bool."""
    for i, (section, key, lo, hi, integer) in enumerate(NUMERIC_KEYS):
        # The default run takes one of the three per key, in turn; the slow run the rest.
        every = {"wrong-type": "abc", "nan": float("nan"), "huge": 10**12 if integer else 1e12}
        pick = list(every)[i % 3]
        fast = {pick: every.pop(pick)}
        slow = {**every, "inf": float("inf"), "-inf": float("-inf"), "bool": True,
                "negative": -1.0 if lo >= 0 else lo * 2 - 1.0,
                "unit-slip": (hi * 1000.0 if hi < 1e5 else 1e15)}
        if integer:
            slow["fraction"] = 2.5
        for slow_flag, muts in ((False, fast), (True, slow)):
            for mname, v in muts.items():
                if mname == "negative" and lo < 0:
                    continue
                d = B.folder()
                m = d / "m.toml"
                m.write_text(f'extends = "{B.base.mission}"\n[{section}]\n{key} = '
                             f"{_toml_value(v)}\n")
                expect = ["m.toml", f"{section}.{key}", "allowed"]
                if mname in ("nan", "inf", "-inf", "wrong-type"):
                    expect.append({"wrong-type": "'abc'"}.get(mname, mname))
                B.add("mission-value", f"{section}.{key}={mname}",
                      ["plan", m, "--out", d / "out", "--no-baselines", "--no-report"],
                      expect, d, slow=slow_flag)


def _mission_structure(B: _Builder) -> None:
    base_text = HOUSE.read_text()

    def case(name, text: str | bytes, expect, slow=False, fname="m.toml", named=True, **kw):
        """``named``: the line names the mission file itself (else another file it names)."""
        d = B.folder()
        m = d / fname
        (m.write_bytes if isinstance(text, bytes) else m.write_text)(text)
        B.add("mission-file", name, ["plan", m, "--out", d / "out", "--no-baselines",
                                     "--no-report"], [fname, *expect] if named else expect, d,
              slow=slow, **kw)

    standalone = base_text.replace('"scenes/', f'"{ROOT / "missions" / "scenes"}/')
    case("empty", "", ["missing"])
    case("binary", bytes(range(256)) * 4, ["TOML"])
    case("not-utf8", b"[scene]\nproxy = \"\xff\xfe\"\n", ["TOML"])
    for frac in (0.1, 0.3, 0.5, 0.7, 0.9):
        cut = standalone[: int(len(standalone) * frac)]
        # A cut inside a value is a TOML error; on a line boundary it is a missing key.
        case(f"truncated-{int(frac * 100)}", cut.rsplit("\n", 1)[0] + "\n[", ["TOML"],
             slow=frac not in (0.5,))
    case("unknown-section", f'extends = "{B.base.mission}"\n[gimbal]\npitch = 1\n',
         ["gimbal", "allowed"])
    for section in ("scene", "target", "camera", "requirements", "viewpoints", "airspace",
                    "optimization", "vehicle"):
        case(f"unknown-key-{section}", f'extends = "{B.base.mission}"\n[{section}]\n'
             "colour = 1\n", [f"{section}.colour", "unknown"], slow=section not in
             ("camera", "vehicle"))
        case(f"not-a-table-{section}", f'extends = "{B.base.mission}"\n{section} = 3\n',
             [section, "table"], slow=section not in ("scene", "target"))
    for key in ("proxy", "origin_lat_deg", "origin_lon_deg", "origin_alt_m"):
        text = "\n".join(l for l in standalone.splitlines() if not l.startswith(key + " "))
        case(f"missing-scene.{key}", text, [f"scene.{key}", "missing"],
             slow=key != "proxy")
    text = "\n".join(l for l in standalone.splitlines() if not l.startswith("seed_enu_m"))
    case("missing-target.seed_enu_m", text, ["target.seed_enu_m", "missing"])
    for key in ("focal_length_mm", "image_width_px"):
        text = "\n".join(l for l in standalone.splitlines() if not l.startswith(key))
        case(f"missing-camera.{key}", text, [f"camera.{key}", "missing"], slow=True)
    for name, v, expect in [("nan", "[nan, 0.0, 11.9]", ["nan", "[x, y, z]", "finite"]),
                            ("inf", "[0.0, inf, 11.9]", ["inf", "finite"]),
                            ("two", "[0.0, 11.9]", ["[0.0, 11.9]", "three"]),
                            ("four", "[0.0, 0.0, 11.9, 1.0]", ["three"]),
                            ("string", '"roof"', ["'roof'", "[x, y, z]"]),
                            ("strings", '["a", 0, 0]', ["'a'", "three"])]:
        case(f"seed-{name}", f'extends = "{B.base.mission}"\n[target]\nseed_enu_m = {v}\n',
             ["target.seed_enu_m", *expect], slow=name not in ("nan", "two"))
        case(f"home-{name}", f'extends = "{B.base.mission}"\n[vehicle]\nhome_enu_m = {v}\n',
             ["vehicle.home_enu_m", *expect], slow=True)
    for name, body, expect in [
            ("prohibited-unknown", '[airspace]\nprohibited = ["lava"]\n', ["lava", "prohibited"]),
            ("prohibited-not-list", '[airspace]\nprohibited = "street"\n', ["prohibited"]),
            ("restricted-unknown", '[airspace]\nrestricted = { lava = 10.0 }\n', ["lava"]),
            ("restricted-negative", '[airspace]\nrestricted = { street = -5.0 }\n',
             ["street", "-5.0", "allowed"]),
            ("restricted-nan", '[airspace]\nrestricted = { street = nan }\n', ["street", "nan"]),
            ("restricted-string", '[airspace]\nrestricted = { street = "12 m" }\n',
             ["street", "'12 m'"]),
            ("restricted-building", '[airspace]\nrestricted = { building = 10.0 }\n',
             ["building", "restricted"]),
            ("both", '[airspace]\nprohibited = ["street"]\nrestricted = { street = 10.0 }\n',
             ["street", "both"]),
            ("buffer-unknown", '[viewpoints]\nbuffers = { lava = 10.0 }\n', ["lava", "buffers"]),
            ("buffer-tiny", '[viewpoints]\nbuffers = { tree = 0.01 }\n', ["tree", "allowed"]),
            ("buffer-inf", '[viewpoints]\nbuffers = { tree = inf }\n', ["tree", "inf"]),
            ("alpha-order", '[requirements]\nalpha_min_deg = 60.0\nalpha_max_deg = 30.0\n',
             ["alpha_max_deg"]),
            ("altitude-order", '[vehicle]\nmin_altitude_m = 50.0\nmax_altitude_m = 20.0\n',
             ["max_altitude_m"]),
            ("proxy-not-string", '[scene]\nproxy = 5\n', ["scene.proxy"]),
            ("proxy-empty", '[scene]\nproxy = ""\n', ["scene.proxy"]),
            ("proxy-missing", '[scene]\nproxy = "nowhere.ply"\n', ["nowhere.ply", "not found"]),
            ("proxy-is-folder", f'[scene]\nproxy = "{B.root}"\n', [B.root.name]),
            ("ground-truth-number", '[scene]\nground_truth = 5\n', ["scene.ground_truth", "5"])]:
        case(name, f'extends = "{B.base.mission}"\n{body}', expect,
             named=name not in ("proxy-missing", "proxy-is-folder"),
             slow=name not in ("prohibited-unknown", "restricted-negative", "both",
                               "proxy-missing", "restricted-string"))
    case("extends-missing", 'extends = "nowhere.toml"\n', ["nowhere.toml", "not found"],
         named=False)
    case("extends-number", "extends = 3\n", ["extends"])
    d = B.folder()
    (d / "a.toml").write_text('extends = "b.toml"\n')
    (d / "b.toml").write_text('extends = "a.toml"\n')
    B.add("mission-file", "extends-loop", ["plan", d / "a.toml", "--out", d / "out"],
          ["a.toml", "extends", "loop"], d)
    d = B.folder()
    (d / "m.toml").mkdir()
    B.add("mission-file", "mission-is-folder", ["plan", d / "m.toml", "--out", d / "out"],
          ["m.toml"], d)
    d = B.folder()
    B.add("mission-file", "mission-missing", ["plan", d / "nope.toml", "--out", d / "out"],
          ["nope.toml", "not found"], d)


def _ply(path: Path, fields: list[tuple[str, str]], rows: np.ndarray | None, n: int,
         fmt: str = "binary_little_endian") -> None:
    """A PLY vertex element with ``fields`` [(name, numpy dtype)]."""
    from plyfile import PlyData, PlyElement
    v = np.zeros(n, dtype=fields)
    if rows is not None:
        for name in rows.dtype.names:
            if name in v.dtype.names:
                v[name] = rows[name][:n]
    PlyData([PlyElement.describe(v, "vertex")], text=(fmt == "ascii")).write(str(path))


def _proxy_files(B: _Builder) -> None:
    """A mission whose proxy PLY is broken: `gcs plan` and `gcs osm-overlay` read it."""
    from plyfile import PlyData
    src = ROOT / "missions" / "scenes" / "house_proxy.ply"
    rows = PlyData.read(str(src))["vertex"].data
    n = len(rows)
    xyzl = [("x", "f4"), ("y", "f4"), ("z", "f4"), ("label", "u1")]
    raw = src.read_bytes()

    def variant(name, write, expect, slow=False, xfail=None):
        for cmd in ("plan", "osm-overlay"):
            d = B.folder()
            p = d / "proxy.ply"
            write(p)
            if cmd == "plan":
                m = d / "m.toml"
                m.write_text(f'extends = "{B.base.mission}"\n[scene]\nproxy = "proxy.ply"\n')
                argv = ["plan", m, "--out", d / "out", "--no-baselines", "--no-report"]
            else:
                argv = ["osm-overlay", p, "--osm", B.base.osm, "--mission",
                        B.base.plan_mission, "--out", d / "out.ply"]
            B.add("proxy-ply", f"{name}[{cmd}]", argv, ["proxy.ply", *expect], d,
                  slow=slow or cmd == "osm-overlay", xfail=xfail)

    def labels_of(values):
        def w(p):
            r = rows.copy()
            lab = r["label"].copy()
            lab[:len(values)] = values
            r["label"] = lab
            _ply(p, xyzl, r, n)
        return w

    variant("empty", lambda p: p.write_bytes(b""), ["empty"])
    variant("not-ply", lambda p: p.write_text("x y z label\n0 0 0 1\n"), ["PLY"])
    variant("header-only", lambda p: p.write_bytes(raw[: raw.index(b"end_header") + 11]), [])
    variant("truncated", lambda p: p.write_bytes(raw[: len(raw) // 2]), [], slow=False)
    variant("no-label", lambda p: _ply(p, xyzl[:3], rows, n), ["label"])
    variant("no-z", lambda p: _ply(p, [xyzl[0], xyzl[1], xyzl[3]], rows, n), ["z"], slow=True)
    variant("zero-points", lambda p: _ply(p, xyzl, rows, 0), ["no points"])

    def nan_at(field, value):
        def w(p):
            r = rows.copy()
            col = r[field].copy()
            col[7] = value
            r[field] = col
            _ply(p, xyzl, r, n)
        return w
    variant("nan-x", nan_at("x", np.nan), ["non-finite"])
    variant("inf-z", nan_at("z", np.inf), ["non-finite"], slow=True)
    variant("huge-coordinate", nan_at("y", 3e38), ["3e+38", "allowed"], slow=True)
    variant("label-200", labels_of(np.full(100, 200, np.uint8)), ["200", "allowed", "0-6"])
    variant("label-7", labels_of(np.array([7], np.uint8)), ["7", "allowed"], slow=True)
    variant("label-255", labels_of(np.array([255], np.uint8)), ["255", "allowed"], slow=True)

    def float_labels(p):
        fields = [("x", "f4"), ("y", "f4"), ("z", "f4"), ("label", "f4")]
        r = np.zeros(n, dtype=fields)
        for k in ("x", "y", "z"):
            r[k] = rows[k]
        r["label"] = rows["label"].astype(np.float32) + 0.5
        _ply(p, fields, r, n)
    variant("fractional-labels", float_labels, ["label"], slow=True)

    def ascii_garbage(p):
        head = ("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                "property float z\nproperty uchar label\nend_header\n")
        p.write_text(head + "0 0 0 1\n1 one 0 1\n")
    variant("ascii-garbage", ascii_garbage, [], slow=True)


def _plan_options(B: _Builder) -> None:
    """`gcs plan` options and output paths that cannot be written."""
    d = B.folder()
    (d / "out").write_text("not a folder\n")
    B.add("output-path", "plan-out-is-file", ["plan", B.base.mission, "--out", d / "out",
                                              "--no-baselines", "--no-report"],
          ["out", "not a folder"], d)
    d = B.folder()
    (d / "f").write_text("x")
    B.add("output-path", "plan-out-under-file", ["plan", B.base.mission, "--out", d / "f" / "o",
                                                 "--no-baselines"], ["f"], d)
    d = B.folder()
    m = d / "m.toml"
    m.write_text(B.base.mission.read_text())
    B.add("output-path", "plan-out-is-mission", ["plan", m, "--out", m], ["m.toml"], d)
    d = B.folder()
    B.add("output-path", "plan-out-read-only", ["plan", B.base.mission, "--out",
                                                "/proc/gcs-fuzz-out"], ["/proc/gcs-fuzz-out"], d)
    for name, args, expect in [("lambda-negative", ["--lambda", "-1"], ["--lambda", "-1"]),
                               ("lambda-nan", ["--lambda", "nan"], ["--lambda", "nan"]),
                               ("lambda-text", ["--lambda", "abc"], ["--lambda", "abc"]),
                               ("planner-unknown", ["--planner", "magic"],
                                ["magic", "global"]),
                               ("unknown-option", ["--colour", "red"], ["--colour"])]:
        d = B.folder()
        B.add("plan-option", name, ["plan", B.base.mission, "--out", d / "out", *args], expect, d)


PLAN_FILE_XFAIL = ("a plan.json without a vehicle block is read with the default vehicle limits "
                   "(VehicleConfig); refusing it needs a contract decision (the schema makes "
                   "the block optional)")

# Plan-directory breakages: (name, function(plan_dir), expected words, unused); which readers
# do not notice one yet is PLAN_FILE_GAPS.
def _plan_dir_breakages(base: Base):
    def js(obj_fn):
        def f(p: Path):
            plan = json.loads((p / "plan.json").read_text())
            obj_fn(plan)
            (p / "plan.json").write_text(json.dumps(plan))
        return f

    def wp(field_name, value):
        def g(plan):
            plan["waypoints"][3][field_name] = value
        return g

    return [
        ("no-plan-json", lambda p: (p / "plan.json").unlink(), ["plan.json"], None),
        ("empty-plan-json", lambda p: (p / "plan.json").write_text(""), ["plan.json"], None),
        ("truncated-plan-json", lambda p: (p / "plan.json").write_text(
            (p / "plan.json").read_text()[:500]), ["plan.json"], None),
        ("binary-plan-json", lambda p: (p / "plan.json").write_bytes(bytes(range(256))),
         ["plan.json"], None),
        ("array-plan-json", lambda p: (p / "plan.json").write_text("[1, 2]"), ["plan.json"],
         None),
        ("no-waypoints", js(lambda pl: pl.pop("waypoints")), ["plan.json", "waypoints"], None),
        ("empty-waypoints", js(lambda pl: pl.update(waypoints=[])),
         ["plan.json", "waypoints"], None),
        ("waypoints-not-list", js(lambda pl: pl.update(waypoints={"a": 1})),
         ["plan.json", "waypoints"], None),
        ("waypoint-enu-nan", lambda p: (p / "plan.json").write_text(
            (p / "plan.json").read_text().replace('"enu_m": [', '"enu_m": [NaN, ', 1)),
         ["plan.json"], None),
        ("waypoint-enu-short", js(wp("enu_m", [1.0, 2.0])), ["plan.json", "enu_m"], None),
        ("waypoint-lat-string", js(wp("lat_deg", "north")), ["plan.json", "lat_deg"], None),
        ("waypoint-lat-range", js(wp("lat_deg", 123.0)), ["plan.json", "lat_deg"], None),
        ("waypoint-yaw-nan", lambda p: (p / "plan.json").write_text(
            (p / "plan.json").read_text().replace('"yaw_deg": ', '"yaw_deg": NaN, "x": ', 3)),
         ["plan.json", "yaw_deg"], None),
        ("waypoint-alt-huge", js(wp("alt_m", 1e9)), ["plan.json", "alt_m"], None),
        ("no-frame", js(lambda pl: pl.pop("frame")), ["plan.json", "frame"], None),
        ("frame-lat-string", js(lambda pl: pl["frame"].update(origin_lat_deg="x")),
         ["plan.json", "origin_lat_deg"], None),
        ("camera-not-table", js(lambda pl: pl.update(camera=5)), ["plan.json", "camera"], None),
        ("metrics-not-table", js(lambda pl: pl.update(metrics=[])), ["plan.json", "metrics"],
         None),
        ("npz-corrupt", lambda p: (p / "plan_data.npz").write_bytes(b"PK\x03\x04garbage"),
         ["plan_data.npz"], None),
        ("npz-truncated", lambda p: (p / "plan_data.npz").write_bytes(
            (p / "plan_data.npz").read_bytes()[:3000]), ["plan_data.npz"], None),
        ("npz-from-another-plan", lambda p: shutil.copy(base.other_plan_dir / "plan_data.npz",
                                                        p / "plan_data.npz"),
         ["plan_data.npz"], None),
        ("npz-is-folder", lambda p: ((p / "plan_data.npz").unlink(),
                                     (p / "plan_data.npz").mkdir()), ["plan_data.npz"], None),
        ("plan-json-is-folder", lambda p: ((p / "plan.json").unlink(),
                                           (p / "plan.json").mkdir()), ["plan.json"], None),
    ]


# (breakage, reader) pairs a reader still accepts (xfail: run, reported, an error if they pass).
# None today: the typed plan-file loader (planning/plan_file.py) refuses every breakage above for
# every reader. A plan.json without a `vehicle` block is not among them: the contract makes the
# block optional and readers use the default vehicle limits (planning.config.VehicleConfig).
PLAN_FILE_GAPS: dict[str, set[str]] = {}


def _xfail_of(breakage: str, reader: str) -> str | None:
    return PLAN_FILE_XFAIL if reader in PLAN_FILE_GAPS.get(breakage, ()) else None



PLAN_READERS = {
    # command: (argv after the plan dir given the case dir, fast?)
    "export": (lambda d: ["--qgc", d / "o.plan"], True),
    "preview": (lambda d: ["--static", "--out", d / "p.html"], True),
    "report": (lambda d: [], True),
    "upload": (lambda d: ["udpin://127.0.0.1:1"], True),
    "fly": (lambda d: ["udpin://127.0.0.1:1", "--no-live", "--no-prompt"], False),
    "explore": (lambda d: ["udpin://127.0.0.1:1", "--no-live", "--no-prompt"], False),
    "evaluate": (lambda d: ["--scene", "house"], False),
    "sim": (None, False),
}

# plan_data.npz is read by preview and report only (export, the link commands and evaluate
# work from plan.json), so only they are held to its breakages.
_NPZ = {"npz-corrupt", "npz-truncated", "npz-from-another-plan", "npz-is-folder"}
_NPZ_READERS = {"preview", "report"}


def _plan_dirs(B: _Builder) -> None:
    """Broken plan directories for every command that reads one."""
    fast_breaks = {"no-plan-json", "truncated-plan-json", "no-waypoints", "waypoint-enu-nan",
                   "waypoint-lat-string", "no-frame", "npz-corrupt", "npz-from-another-plan",
                   "empty-waypoints", "camera-not-table"}
    for name, breakit, expect, _ in _plan_dir_breakages(B.base):
        for cmd, (extra, fast_cmd) in PLAN_READERS.items():
            xfail = _xfail_of(name, cmd)
            if name in _NPZ and cmd not in _NPZ_READERS:
                continue
            d = B.folder()
            p = B.copy_plan(d)
            breakit(p)
            if cmd == "sim":
                argv = ["sim", "--plan", p, "--connect", "udpout://127.0.0.1:9",
                        "--photos", d / "photos"]
            else:
                argv = [cmd, p, *extra(d)]
            # The commands behind the heavy stacks get one representative in the default run.
            fast = (name in fast_breaks if fast_cmd else name == "no-plan-json")
            # A reader that accepts the breakage goes on working (renders, flies, simulates):
            # an expected failure needs no more than 20 s to show it is still one.
            B.add("plan-dir", f"{name}[{cmd}]", argv, list(expect), d, slow=not fast,
                  xfail=xfail, timeout_s=20.0 if xfail else 30.0 if cmd == "sim" else 60.0)
    # A plan directory that is missing or a file.
    for cmd, (extra, fast_cmd) in PLAN_READERS.items():
        for name in ("missing", "is-file"):
            d = B.folder()
            p = d / "plan"
            if name == "is-file":
                p.write_text("{}")
            argv = (["sim", "--plan", p, "--connect", "udpout://127.0.0.1:9", "--photos",
                     d / "photos"] if cmd == "sim" else [cmd, p, *extra(d)])
            B.add("plan-dir", f"dir-{name}[{cmd}]", argv, ["plan"], d, slow=not fast_cmd)


def _export_outputs(B: _Builder) -> None:
    p = B.base.plan_dir
    cases = []
    d = B.folder()
    (d / "o.plan").mkdir()
    cases.append(("qgc-is-folder", ["--qgc", d / "o.plan"], ["o.plan"], d))
    d = B.folder()
    (d / "f").write_text("x")
    cases.append(("qgc-under-file", ["--qgc", d / "f" / "o.plan"], ["f"], d))
    d = B.folder()
    cases.append(("kml-read-only", ["--kml", "/proc/gcs-fuzz.kml"], ["/proc/gcs-fuzz.kml"], d))
    d = B.folder()
    cases.append(("frame-unknown", ["--qgc", d / "o.plan", "--frame", "agl"], ["agl"], d))
    d = B.folder()
    cases.append(("gimbal-unknown", ["--qgc", d / "o.plan", "--gimbal", "servo"], ["servo"], d))
    d = B.folder()
    cases.append(("nothing-to-do", [], ["--qgc"], d))
    for name, args, expect, d in cases:
        B.add("output-path", f"export-{name}", ["export", p, *args], expect, d)
    # Outputs inside the input plan directory would replace the plan's own files.
    for name, args, victim in [("qgc-over-plan-json", ["--qgc"], "plan.json"),
                               ("kml-over-plan-data", ["--kml"], "plan_data.npz")]:
        d = B.folder()
        q = B.copy_plan(d)
        B.add("output-path", f"export-{name}", ["export", q, *args, q / victim], [victim], d)
    d = B.folder()
    q = B.copy_plan(d)
    B.add("output-path", "preview-out-over-plan-json",
          ["preview", q, "--static", "--out", q / "plan.json"], ["plan.json"], d)
    d = B.folder()
    q = B.copy_plan(d)
    (q / "report.html").mkdir()
    B.add("output-path", "report-html-is-folder", ["report", q], ["report.html"], d)
    d = B.folder()
    q = B.copy_plan(d)
    B.add("plan-option", "preview-color-by-unknown", ["preview", q, "--static", "--out",
                                                      d / "p.html", "--color-by", "rainbow"],
          ["rainbow"], d)
    d = B.folder()
    q = B.copy_plan(d)
    B.add("plan-option", "report-compare-missing", ["report", q, "--compare", d / "nowhere"],
          ["nowhere"], d)


def _qgc_plans(B: _Builder) -> None:
    """Corrupt QGroundControl .plan files for `gcs import-plan`."""
    good = json.loads(B.base.qgc.read_text())
    text = B.base.qgc.read_text()

    def doc(fn):
        def w(p):
            g = json.loads(text)
            fn(g)
            p.write_text(json.dumps(g))
        return w

    wp = next(i for i, it in enumerate(good["mission"]["items"])
              if it.get("command") == 16)          # the first NAV_WAYPOINT

    def item(k, v, i=wp):
        def fn(g):
            it = g["mission"]["items"][i]
            if k == "params":
                it["params"] = v
            else:
                it[k] = v
        return fn

    def param(j, v, i=wp):
        def fn(g):
            g["mission"]["items"][i]["params"][j] = v
        return fn
    assert good["mission"]["items"]
    variants = [
        ("empty", lambda p: p.write_text(""), ["a.plan"]),
        ("truncated", lambda p: p.write_text(text[: len(text) // 2]), ["a.plan"]),
        ("binary", lambda p: p.write_bytes(bytes(range(256)) * 3), ["a.plan"]),
        ("json-array", lambda p: p.write_text("[]"), ["a.plan"]),
        ("kml-instead", lambda p: shutil.copy(B.base.kml, p), ["a.plan"]),
        ("filetype", doc(lambda g: g.update(fileType="Mission")), ["fileType"]),
        ("version", doc(lambda g: g.update(version=7)), ["version"]),
        ("no-mission", doc(lambda g: g.pop("mission")), ["mission"]),
        ("items-not-list", doc(lambda g: g["mission"].update(items=5)), ["items"]),
        ("no-items", doc(lambda g: g["mission"].update(items=[])), ["items"]),
        ("home-missing", doc(lambda g: g["mission"].pop("plannedHomePosition")),
         ["plannedHomePosition"]),
        ("home-nan", lambda p: p.write_text(text.replace('"plannedHomePosition": [',
                                                         '"plannedHomePosition": [NaN, ', 1)),
         ["plannedHomePosition"]),
        ("home-lat-range", doc(lambda g: g["mission"]["plannedHomePosition"].__setitem__(0,
                                                                                         123.0)),
         ["plannedHomePosition"]),
        ("command-string", doc(item("command", "WAYPOINT")), ["command"]),
        ("params-short", doc(item("params", [0, 0])), ["params"]),
        ("param-lat-string", doc(param(4, "north")), ["params"]),
        ("param-lat-range", doc(param(4, 123.0)), ["params"]),
        ("param-alt-huge", doc(param(6, 1e9)), ["params"]),
        ("frame-unknown", doc(item("frame", 99)), ["frame"]),
        ("item-not-object", doc(lambda g: g["mission"]["items"].__setitem__(1, 5)), ["items"]),
        ("speed-negative", doc(lambda g: g["mission"].update(cruiseSpeed=-3)), ["cruiseSpeed"]),
        ("speed-zero", doc(lambda g: g["mission"].update(hoverSpeed=0, cruiseSpeed=0)),
         ["Speed"]),
        ("fence-not-list", doc(lambda g: g.setdefault("geoFence", {}).update(polygons=3)),
         ["polygons"]),
    ]
    fast = {"empty", "truncated", "kml-instead", "filetype", "no-mission", "home-nan",
            "command-string", "param-lat-string", "param-alt-huge", "speed-zero"}
    for name, write, expect in variants:
        d = B.folder()
        f = d / "a.plan"
        write(f)
        B.add("qgc-plan", name, ["import-plan", f, "--out", d / "out"], ["a.plan", *expect], d,
              slow=name not in fast)
    d = B.folder()
    shutil.copy(B.base.qgc, d / "a.plan")
    B.add("output-path", "import-plan-out-is-input", ["import-plan", d / "a.plan", "--out",
                                                      d / "a.plan"], ["a.plan"], d)
    d = B.folder()
    (d / "out").write_text("x")
    B.add("output-path", "import-plan-out-is-file", ["import-plan", B.base.qgc, "--out",
                                                     d / "out"], ["out"], d)
    d = B.folder()
    (d / "m.toml").write_text("[scene\n")
    B.add("qgc-plan", "mission-broken", ["import-plan", B.base.qgc, "--out", d / "out",
                                         "--mission", d / "m.toml"], ["m.toml", "TOML"], d)
    d = B.folder()
    B.add("qgc-plan", "missing", ["import-plan", d / "none.plan", "--out", d / "out"],
          ["none.plan", "not found"], d)


def _imports(B: _Builder) -> None:
    """`gcs import-proxy`: corrupt LAS / LAZ / CityJSON / XYZ, wrong CRS, bad options."""
    b = B.base
    las_raw = b.las.read_bytes()
    cj = json.loads(b.cityjson.read_text())

    def run(name, files_fn, expect, opts=(), slow=False, xfail=None, epsg="28992"):
        d = B.folder()
        files = files_fn(d)
        B.add("import-proxy", name, ["import-proxy", *files, "--epsg", epsg, "--mission", DELFT,
                                     "--out", d / "out.ply", *opts], expect, d, slow=slow,
              xfail=xfail)

    def write(fname, data):
        def f(d):
            p = d / fname
            (p.write_bytes if isinstance(data, bytes) else p.write_text)(data)
            return [p]
        return f

    def cj_with(fn):
        g = json.loads(json.dumps(cj))
        fn(g)
        return json.dumps(g)

    run("las-empty", write("a.las", b""), ["a.las"])
    run("las-truncated-header", write("a.las", las_raw[:100]), ["a.las"])
    run("las-truncated-points", write("a.las", las_raw[: len(las_raw) - 3000]), ["a.las"],
        slow=True)
    run("las-garbage", write("a.las", b"LASF" + bytes(range(256)) * 4), ["a.las"], slow=True)
    run("las-text", write("a.las", "hello\n"), ["a.las"], slow=True)
    real = SHARED_DATA / "delft" / "ahn3_cropped_1.laz"
    if real.is_file():
        raw = real.read_bytes()
        run("laz-real-truncated", write("a.laz", raw[: len(raw) // 3]), ["a.laz"])
        run("laz-real-header-only", write("a.laz", raw[:227]), ["a.laz"], slow=True)
    run("wrong-crs-4326", lambda d: [b.las], ["4326"], epsg="4326")
    run("wrong-crs-utm", lambda d: [b.las], ["site.las"], epsg="32631", slow=True)
    run("epsg-text", lambda d: [b.las], ["abc"], epsg="abc")
    run("epsg-unknown", lambda d: [b.las], ["999999"], epsg="999999", slow=True)
    run("epsg-negative", lambda d: [b.las], ["-5"], epsg="-5", slow=True)
    run("cityjson-truncated", write("a.city.json", b.cityjson.read_text()[:200]),
        ["a.city.json"])
    run("cityjson-empty", write("a.city.json", ""), ["a.city.json", "empty"], slow=True)
    run("cityjson-not-cityjson", write("a.city.json", '{"type": "FeatureCollection"}'),
        ["a.city.json", "CityJSON"], slow=True)
    run("cityjson-no-vertices", write("a.city.json", cj_with(lambda g: g.pop("vertices"))),
        ["a.city.json", "vertices"])
    run("cityjson-vertex-nan", write("a.city.json", cj_with(
        lambda g: g["vertices"].__setitem__(0, [float("nan"), 0, 0]))),
        ["a.city.json"])
    run("cityjson-bad-index", write("a.city.json", cj_with(
        lambda g: g["CityObjects"]["b1"]["geometry"][0]["boundaries"][0][0].__setitem__(
            0, [0, 3, 2, 99]))), ["a.city.json", "vertex"], slow=True)
    run("cityjson-boundaries-string", write("a.city.json", cj_with(
        lambda g: g["CityObjects"]["b1"]["geometry"][0].update(boundaries="cube"))),
        ["a.city.json", "b1"])
    run("cityjson-transform-bad", write("a.city.json", cj_with(
        lambda g: g["transform"].update(scale=[0, "a"]))), ["a.city.json", "transform"],
        slow=True)
    run("cityjson-objects-list", write("a.city.json", cj_with(
        lambda g: g.update(CityObjects=[]))), ["a.city.json", "CityObjects"], slow=True)
    real_cj = SHARED_DATA / "delft" / "cjio_delft_v2.city.json"
    if real_cj.is_file():
        run("cityjson-real-truncated", write("a.city.json",
                                             real_cj.read_bytes()[:real_cj.stat().st_size // 2]),
            ["a.city.json"], slow=True)
    real_seq = SHARED_DATA / "delft" / "3dbag_delft_99bldg_lod22.city.jsonl"
    if real_seq.is_file():
        lines = real_seq.read_text().splitlines()
        run("cityjsonseq-bad-line", write("a.city.jsonl", "\n".join(
            [lines[0], lines[1][: len(lines[1]) // 2]] + lines[2:4]) + "\n"), ["a.city.jsonl"])
        run("cityjsonseq-no-header", write("a.city.jsonl", "\n".join(lines[1:4]) + "\n"),
            ["a.city.jsonl"], slow=True)
    x0, y0 = b.extra["rd"]
    run("xyz-text-column", write("a.xyz", f"{x0} {y0} 1 1\n{x0} north 1 1\n"), ["a.xyz"])
    run("xyz-nan", write("a.xyz", f"{x0} {y0} nan 1\n{x0} {y0} 2 1\n"), ["a.xyz"], slow=True)
    run("xyz-label-200", write("a.xyz", f"{x0} {y0} 1 200\n{x0 + 1} {y0} 1 1\n"),
        ["a.xyz", "200"])
    run("xyz-empty", write("a.xyz", ""), ["a.xyz"], slow=True)
    run("unknown-extension", write("a.txt", "1 2 3\n"), ["a.txt"])
    run("missing-file", lambda d: [d / "none.las"], ["none.las"])
    run("file-is-folder", lambda d: [(d / "x.las").mkdir() or d / "x.las"], ["x.las"],
        slow=True)
    for name, opts, expect in [("class-map-text", ["--class-map", "one=tree"], ["one=tree"]),
                               ("class-map-label", ["--class-map", "1=lava"], ["lava"]),
                               ("class-map-range", ["--class-map", "300=tree"], ["300"]),
                               ("box-text", ["--box", "a,b,c,d"], ["--box"]),
                               ("box-order", ["--box", "10,0,0,10"], ["--box"]),
                               ("box-nan", ["--box", "nan,0,10,10"], ["--box"]),
                               ("radius-negative", ["--radius", "-5"], ["--radius"]),
                               ("radius-nan", ["--radius", "nan"], ["--radius"]),
                               ("voxel-negative", ["--voxel", "-1"], ["--voxel"]),
                               ("spacing-zero", ["--spacing", "0"], ["--spacing"]),
                               ("tall-tree-nan", ["--tall-unclassified-as-tree", "nan"],
                                ["--tall-unclassified-as-tree"]),
                               ("roads-missing", ["--roads", "/nonexistent/r.gpkg"],
                                ["r.gpkg"]),
                               ("osm-missing", ["--osm", "/nonexistent/x.osm"], ["x.osm"]),
                               ("roads-map-broken", ["--roads", b.osm, "--roads-map", b.las],
                                [])]:
        run(f"option-{name}", lambda d: [b.las], expect, opts=opts,
            slow=name not in ("class-map-label", "box-order", "radius-negative", "box-nan",
                              "radius-nan"))
    d = B.folder()
    (d / "out.ply").mkdir()
    B.add("output-path", "import-proxy-out-is-folder",
          ["import-proxy", b.las, "--epsg", "28992", "--mission", DELFT, "--out", d / "out.ply"],
          ["out.ply"], d)
    d = B.folder()
    shutil.copy(b.las, d / "site.las")
    B.add("output-path", "import-proxy-out-is-input",
          ["import-proxy", d / "site.las", "--epsg", "28992", "--mission", DELFT, "--out",
           d / "site.las"], ["site.las"], d)
    d = B.folder()
    B.add("output-path", "import-proxy-out-read-only",
          ["import-proxy", b.las, "--epsg", "28992", "--mission", DELFT, "--out",
           "/proc/gcs-fuzz.ply"], ["/proc/gcs-fuzz.ply"], d, slow=True)


def _osm(B: _Builder) -> None:
    """`gcs osm-overlay`: corrupt OSM XML / PBF, another area, bad mapping, bad outputs."""
    b = B.base
    xml = b.osm.read_text()

    def run(name, write_osm, expect, slow=False, mission=None, opts=(), out=None, xfail=None):
        d = B.folder()
        o = d / "x.osm"
        if write_osm is not None:
            write_osm(o)
        B.add("osm", name, ["osm-overlay", b.proxy, "--osm", o, "--mission",
                            mission or b.plan_mission, "--out", out or d / "out.ply", *opts],
              expect, d, slow=slow, xfail=xfail)

    run("empty", lambda p: p.write_text(""), ["x.osm"])
    run("truncated-xml", lambda p: p.write_text(xml[: len(xml) // 2]), ["x.osm"])
    run("not-xml", lambda p: p.write_bytes(bytes(range(256)) * 8), ["x.osm"], slow=True)
    run("las-instead", lambda p: shutil.copy(b.las, p), ["x.osm"], slow=True)
    run("missing", None, ["x.osm", "not found"])
    run("no-roads", lambda p: p.write_text('<?xml version="1.0"?><osm version="0.6"></osm>'),
        ["x.osm", "no nodes"], slow=True)
    run("bad-coordinates", lambda p: p.write_text(xml.replace('lat="', 'lat="9', 1)),
        ["x.osm"], slow=True)
    pbf = SHARED_DATA / "osm" / "test.osm.pbf"
    if pbf.is_file():
        raw = pbf.read_bytes()
        d = B.folder()
        o = d / "x.osm.pbf"
        o.write_bytes(raw[: len(raw) // 2])
        B.add("osm", "pbf-real-truncated", ["osm-overlay", b.proxy, "--osm", o, "--mission",
                                            b.plan_mission, "--out", d / "out.ply"],
              ["x.osm.pbf"], d)
        d = B.folder()
        B.add("osm", "pbf-real-another-area", ["osm-overlay", b.proxy, "--osm", pbf,
                                               "--mission", b.plan_mission, "--out",
                                               d / "out.ply"], ["another area"], d, slow=True)
    for name, text, expect in [("map-not-toml", "[highway\n", ["map.toml", "TOML"]),
                               ("map-unknown-label", '[highway]\nprimary = "lava"\n',
                                ["map.toml", "lava"]),
                               ("map-width-negative", '[width_m]\nprimary = -3.0\n',
                                ["map.toml", "primary"]),
                               ("map-width-string", '[width_m]\nprimary = "wide"\n',
                                ["map.toml", "primary"]),
                               ("map-unknown-section", '[colour]\na = 1\n',
                                ["map.toml", "colour"])]:
        d = B.folder()
        (d / "map.toml").write_text(text)
        B.add("osm", name, ["osm-overlay", b.proxy, "--osm", b.osm, "--mission",
                            b.plan_mission, "--out", d / "out.ply", "--osm-map", d / "map.toml"],
              expect, d, slow=name not in ("map-unknown-label", "map-width-negative"))
    d = B.folder()
    (d / "out.ply").mkdir()
    B.add("output-path", "osm-overlay-out-is-folder",
          ["osm-overlay", b.proxy, "--osm", b.osm, "--mission", b.plan_mission, "--out",
           d / "out.ply"], ["out.ply"], d)
    d = B.folder()
    (d / "m.toml").write_text("")
    B.add("osm", "mission-empty", ["osm-overlay", b.proxy, "--osm", b.osm, "--mission",
                                   d / "m.toml", "--out", d / "out.ply"], ["m.toml"], d)


def _photos(B: _Builder) -> None:
    """`gcs proxy`: broken exploration photo folders."""
    b = B.base

    def run(name, breakit, expect, slow=False, opts=("--labels-from-render",), xfail=None):
        d = B.folder()
        ph = d / "photos"
        shutil.copytree(b.photos, ph)
        breakit(ph)
        B.add("photos", name, ["proxy", ph, "--mission", b.mission, "--out", d / "out.ply",
                               *opts], expect, d, slow=slow, xfail=xfail)

    def first(ph):
        return ph / "img_0000.jpg"

    def resize(ph):
        from PIL import Image
        im = Image.open(first(ph))
        exif = im.info.get("exif", b"")
        im.resize((300, 200)).save(first(ph), format="JPEG", exif=exif)

    def corrupt_exif(ph):
        raw = first(ph).read_bytes()
        i = raw.find(b"Exif\x00\x00")
        # Garbage inside the TIFF structure (offsets point nowhere) and no sidecar to fall
        # back to.
        raw = raw[: i + 6] + b"MM\x00\x2a\xff\xff\xff\xff" + bytes(range(64)) + raw[i + 78:]
        first(ph).write_bytes(raw)
        first(ph).with_suffix(".json").unlink()

    def strip_gps(ph):
        from PIL import Image
        im = Image.open(first(ph))
        im.save(first(ph), format="JPEG")
        first(ph).with_suffix(".json").unlink()

    def far_away(ph):
        s = json.loads(first(ph).with_suffix(".json").read_text())
        s["lat_deg"] = s["lat_deg"] + 1.0
        first(ph).with_suffix(".json").write_text(json.dumps(s))
        from PIL import Image
        Image.open(first(ph)).save(first(ph), format="JPEG")

    def sidecar(fn):
        def f(ph):
            p = first(ph).with_suffix(".json")
            s = json.loads(p.read_text())
            fn(s)
            p.write_text(json.dumps(s))
            from PIL import Image
            Image.open(first(ph)).save(first(ph), format="JPEG")   # no EXIF to fall back on
        return f

    run("wrong-size", resize, ["img_0000.jpg", "300", "750"])
    run("corrupt-exif", corrupt_exif, ["img_0000.jpg"])
    run("no-gps", strip_gps, ["img_0000.jpg", "GPS"], slow=True)
    run("far-away", far_away, ["img_0000.jpg", "km"], slow=True)
    run("truncated-jpeg", lambda ph: first(ph).write_bytes(first(ph).read_bytes()[:2000]),
        ["img_0000.jpg"])
    run("empty-jpeg", lambda ph: first(ph).write_bytes(b""), ["img_0000.jpg", "empty"],
        slow=True)
    run("png-named-jpg", lambda ph: shutil.copy(ph / "labels" / "img_0000.png", first(ph)),
        ["img_0000.jpg"], slow=True)
    run("text-named-jpg", lambda ph: first(ph).write_text("photo"), ["img_0000.jpg"], slow=True)
    run("two-photos", lambda ph: (first(ph).unlink(), first(ph).with_suffix(".json").unlink()),
        ["photos", "at least 3"])
    run("no-photos", lambda ph: [p.unlink() for p in ph.glob("*.jpg")], ["photos", "JPEG"],
        slow=True)
    run("sidecar-not-json", lambda ph: first(ph).with_suffix(".json").write_text("{"),
        ["img_0000.json"])
    run("sidecar-yaw-string", sidecar(lambda s: s.update(yaw_deg="north")),
        ["img_0000", "yaw_deg"], slow=True)
    run("sidecar-lat-nan", lambda ph: first(ph).with_suffix(".json").write_text(
        first(ph).with_suffix(".json").read_text().replace('"lat_deg": ', '"lat_deg": NaN, '
                                                           '"x": ', 1)), ["img_0000"],
        slow=True)
    run("label-image-missing", lambda ph: (ph / "labels" / "img_0001.png").unlink(),
        ["img_0001", "label"])
    run("label-image-wrong-size", lambda ph: __import__("PIL.Image").Image.fromarray(
        np.zeros((10, 10), np.uint8)).save(ph / "labels" / "img_0001.png"),
        ["img_0001", "label"], slow=True)
    d = B.folder()
    B.add("photos", "folder-missing", ["proxy", d / "none", "--mission", b.mission, "--out",
                                       d / "out.ply"], ["none", "folder"], d)
    for name, opts, expect in [("cell-zero", ["--cell", "0"], ["--cell"]),
                               ("cell-nan", ["--cell", "nan"], ["--cell"])]:
        d = B.folder()
        B.add("photos", name, ["proxy", b.photos, "--mission", b.mission, "--out",
                               d / "out.ply", *opts], expect, d)
    d = B.folder()
    (d / "out.ply").mkdir()
    B.add("output-path", "proxy-out-is-folder", ["proxy", b.photos, "--mission", b.mission,
                                                 "--out", d / "out.ply",
                                                 "--labels-from-render"], ["out.ply"], d,
          slow=True)


def _link(B: _Builder) -> None:
    """`gcs upload / fly / explore / connect`: malformed vehicle URLs and link options (all
    refused before any connection is attempted: no vehicle needed, nothing waits)."""
    b = B.base
    urls = [("no-scheme", "localhost:14540"), ("unknown-scheme", "http://127.0.0.1:14540"),
            ("port-text", "udpin://0.0.0.0:port"), ("port-range", "udpin://0.0.0.0:99999"),
            ("empty", ""), ("no-port", "udpin://0.0.0.0"), ("tcp-no-host", "tcpout://:5760")]
    for name, url in urls:
        for cmd, extra in (("upload", []), ("fly", ["--no-live", "--no-prompt"]),
                           ("explore", ["--no-live", "--no-prompt"]), ("connect", None)):
            d = B.folder()
            argv = (["connect", url, "--timeout", "1"] if cmd == "connect"
                    else [cmd, b.link_plan, url, *extra])
            B.add("link-url", f"{name}[{cmd}]", argv, [url or "URL"], d,
                  slow=cmd != "upload" and name not in ("no-scheme", "port-text"))
    for name, opts, expect in [("sortie-zero", ["--sortie", "0"], ["--sortie"]),
                               ("sortie-99", ["--sortie", "99"], ["--sortie", "99"]),
                               ("frame-unknown", ["--frame", "agl"], ["agl"]),
                               ("gimbal-unknown", ["--gimbal", "servo"], ["servo"])]:
        d = B.folder()
        B.add("link-option", f"upload-{name}", ["upload", b.link_plan, "udpin://127.0.0.1:1",
                                                *opts], expect, d)
    d = B.folder()
    B.add("link-option", "connect-timeout-negative", ["connect", "udpin://0.0.0.0:14599",
                                                      "--timeout", "-1"], ["--timeout"], d)
    d = B.folder()
    B.add("link-option", "connect-timeout-nan", ["connect", "udpin://0.0.0.0:14599",
                                                 "--timeout", "nan"], ["--timeout"], d)


def _sim(B: _Builder) -> None:
    """`gcs sim`: bad scene, home, factors and connection (refused before it starts)."""
    for name, opts, expect in [
            ("scene-unknown", ["--scene", "castle"], ["castle"]),
            ("scene-missing-ply", ["--scene", "/nonexistent/gt.ply"], ["gt.ply"]),
            ("home-text", ["--home", "here"], ["--home", "here"]),
            ("home-two", ["--home", "48.1,11.5"], ["--home"]),
            ("home-lat-range", ["--home", "100,11.5,500"], ["--home", "100"]),
            ("home-nan", ["--home", "nan,11.5,500"], ["--home", "nan"]),
            ("speed-zero", ["--speed-factor", "0"], ["--speed-factor"]),
            ("speed-negative", ["--speed-factor", "-2"], ["--speed-factor"]),
            ("speed-nan", ["--speed-factor", "nan"], ["--speed-factor"]),
            ("photo-scale-zero", ["--photo-scale", "0"], ["--photo-scale"]),
            ("max-items-negative", ["--max-items", "-1"], ["--max-items"]),
            ("connect-malformed", ["--connect", "127.0.0.1"], ["127.0.0.1"]),
            ("connect-port-range", ["--connect", "udpout://127.0.0.1:70000"], ["70000"])]:
        d = B.folder()
        B.add("sim", name, ["sim", "--photos", d / "photos", *opts], expect, d,
              slow=name not in ("scene-unknown", "home-text", "speed-zero", "connect-malformed"),
              timeout_s=30.0)
    d = B.folder()
    (d / "gt.ply").write_bytes(b"ply\nformat ascii 1.0\nend_head")
    B.add("sim", "scene-corrupt-ply", ["sim", "--photos", d / "photos", "--scene", d / "gt.ply"],
          ["gt.ply"], d, slow=True, timeout_s=30.0)


def build_cases(root: Path, base: Base) -> list[Case]:
    B = _Builder(root, base)
    for family in (_mission_values, _mission_structure, _proxy_files, _plan_options,
                   _plan_dirs, _export_outputs, _qgc_plans, _imports, _osm, _photos, _link,
                   _sim):
        family(B)
    ids = [c.id for c in B.cases]
    assert len(ids) == len(set(ids)), "case ids must be distinct"
    return B.cases


# ----------------------------------------------------------------------------- snapshots


def tree_state(folder: Path) -> dict[str, tuple]:
    """Every entry under ``folder`` (hidden temp files included): kind, mode and content
    digest, so that any write, rename, chmod or leftover temp file shows."""
    import hashlib
    import os
    state: dict[str, tuple] = {}
    if not folder.exists():
        return state
    for dirpath, dirnames, filenames in os.walk(folder):
        for n in dirnames + filenames:
            p = Path(dirpath) / n
            st = p.lstat()
            rel = str(p.relative_to(folder))
            if p.is_symlink():
                state[rel] = ("link", os.readlink(p))
            elif p.is_dir():
                state[rel] = ("dir", st.st_mode)
            else:
                state[rel] = ("file", st.st_mode, hashlib.sha1(p.read_bytes()).hexdigest())
    return state

