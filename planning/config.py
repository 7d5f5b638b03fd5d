"""Mission file (TOML) → frozen, validated dataclasses. The one place that reads a mission.

The mission file is a contract (README "Mission file"). Rules:
- unknown sections or keys, wrong types and out-of-range values raise :class:`InputError`
  naming the file and the key (``camera.focal_length_mm``) and what is allowed;
- each range is written once, on its dataclass field (:func:`_range`); the dataclasses check
  themselves in ``__post_init__`` (with the cross-field rules: alpha_min < alpha_max, min
  altitude < max altitude, a label not both prohibited and restricted), so a config built
  anywhere — a plan.json's vehicle block, the app's form, a test — obeys the same rules;
- relative paths are resolved against the mission file's folder;
- ``extends = "other.toml"`` at top level loads that file first and overrides it table by table
  (used for the NS / B / BS / BCS variants of one site).
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields, replace
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import labels as L
from .camera import CameraIntrinsics
from .errors import InputError
from .io_util import read_toml

if TYPE_CHECKING:
    from .geodesy import LocalFrame   # pyproj: imported when a frame is first built


@dataclass(frozen=True)
class ProxyImport:
    """``[scene.import]``: how to build the proxy when its file is missing (``gcs plan`` then
    runs what ``gcs import-proxy`` would, once, and writes ``scene.proxy``), so a mission over
    public lidar / city-model files plans with one command from a fresh clone."""
    files: tuple[Path, ...]
    epsg: str
    radius_m: float = 150.0
    voxel_m: float = 0.5
    spacing_m: float = 0.5
    tall_unclassified_as_tree_m: float | None = None
    roads: Path | None = None
    roads_attr: str = "function"
    roads_epsg: int | None = None
    osm: Path | None = None


def _range(lo: float | None = None, hi: float | None = None, lo_open: bool = False,
           integer: bool = False) -> dict:
    """Field metadata: the allowed range of a mission value, read by the dataclass's own check
    (:func:`_check_fields`, so a config built anywhere is checked) and by the TOML loader (so
    its messages name the file and state the same range)."""
    return {"range": (lo, hi, lo_open, integer)}


def _allowed(lo: float | None, hi: float | None, lo_open: bool = False) -> str:
    """The allowed range in words: ">= 0.1 and <= 10", "> 0", "a finite number"."""
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"<= {hi:g}")
    return " and ".join(parts) or "a finite number"


def _check_value(v: Any, lo: float | None, hi: float | None, lo_open: bool, integer: bool,
                 key: str) -> None:
    allowed = _allowed(lo, hi, lo_open)
    if integer:
        if isinstance(v, bool) or not isinstance(v, int):
            raise InputError(f"{v!r} is not an integer; allowed whole numbers {allowed}",
                             key=key)
    elif isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(f"{v!r} is not a number; allowed {allowed}", key=key)
    if not math.isfinite(v):
        raise InputError(f"{v} is not finite; allowed {allowed}", key=key)
    if (lo is not None and (v <= lo if lo_open else v < lo)) or (hi is not None and v > hi):
        raise InputError(f"{float(v) if not integer else v} out of range; allowed {allowed}",
                         key=key)


def _check_fields(obj: Any, section: str) -> None:
    """Every field with :func:`_range` metadata of ``obj`` within its range (``section.key``
    names it); numpy scalars are plain numbers here."""
    for f in fields(obj):
        r = f.metadata.get("range")
        if r is not None:
            v = getattr(obj, f.name)
            if hasattr(v, "item") and not isinstance(v, (bool, int, float)):
                v = v.item()
            _check_value(v, *r, key=f"{section}.{f.metadata.get('key', f.name)}")


@dataclass(frozen=True)
class SceneConfig:
    """``[scene]``: the proxy PLY (ENU metres about the origin) and the WGS84 origin of the local
    frame (deg, deg, m); ``ground_truth`` the mesh of a synthetic scene (renderer, simulator,
    evaluation); ``proxy_import`` how to build the proxy when its file is missing."""

    proxy: Path
    origin_lat_deg: float = field(metadata=_range(-90, 90))
    origin_lon_deg: float = field(metadata=_range(-180, 180))
    origin_alt_m: float = field(metadata=_range(-500, 9000))
    # Optional ground-truth mesh (synthetic scenes): renderer, simulator camera, evaluation.
    ground_truth: Path | None = None
    proxy_import: ProxyImport | None = None

    def __post_init__(self) -> None:
        _check_fields(self, "scene")


@dataclass(frozen=True)
class TargetConfig:
    """``[target]``: the operator's click on the building (``seed_enu_m``, ENU m) and the
    spacing of its surface points (m)."""

    seed_enu_m: tuple[float, float, float]
    # Spacing of the target's surface points S (m): resolution of the quality model.
    surface_spacing_m: float = field(default=0.6, metadata=_range(0.1, 10.0))
    # The seed must lie within this distance (m) of a building point of the proxy.
    seed_radius_m: float = field(default=2.0, metadata=_range(0.1, 50.0))

    def __post_init__(self) -> None:
        _check_vec3(self.seed_enu_m, "target.seed_enu_m")
        _check_fields(self, "target")


@dataclass(frozen=True)
class Requirements:
    """``[requirements]``: what the photos must give (paper §3.4): ``gsd_cm`` at d_max,
    ``views_per_point`` (v of Eq. 7), the incidence window ``alpha_min_deg`` ..
    ``alpha_max_deg`` (Eq. 6), and ``min_overlap`` of the images along a camera-graph edge."""

    gsd_cm: float = field(default=2.0, metadata=_range(0.0, 100.0, lo_open=True))
    views_per_point: int = field(default=3, metadata=_range(1, 50, integer=True))
    alpha_min_deg: float = field(default=15.0, metadata=_range(0.0, 89.0))
    alpha_max_deg: float = field(default=75.0, metadata=_range(1.0, 90.0))
    min_overlap: float = field(default=0.75, metadata=_range(0.0, 0.99))

    def __post_init__(self) -> None:
        _check_fields(self, "requirements")
        if self.alpha_min_deg >= self.alpha_max_deg:
            raise InputError(f"{self.alpha_max_deg} must be greater than alpha_min_deg "
                             f"{self.alpha_min_deg}", key="requirements.alpha_max_deg")


@dataclass(frozen=True)
class ViewpointConfig:
    """``[viewpoints]``: the viewpoint grid (``grid_spacing_m``) and what viewpoints and legs
    keep from obstacles (buffers per label, ground clearance, the survey's edge), in metres;
    ``look_at_k`` the exponent of Eq. 2."""

    grid_spacing_m: float = field(default=3.0, metadata=_range(0.5, 50.0))
    safety_buffer_m: float = field(default=3.0, metadata=_range(0.5, 100.0))
    # label id -> buffer (m); labels not listed use safety_buffer_m.
    buffers: dict[int, float] = field(default_factory=dict)
    # Eq. 2 exponent k: larger favours close surface points more strongly.
    look_at_k: float = field(default=2.0, metadata=_range(0.1, 20.0))
    # Extra margin of the planning box around the target, beyond 2·d_max horizontally.
    box_margin_m: float = field(default=0.0, metadata=_range(0.0, 200.0))
    # Clearance above the ground surface (proxy ground points) for every viewpoint.
    min_ground_clearance_m: float = field(default=3.0, metadata=_range(0.5, 100.0))
    # What viewpoints, legs and the take-off column keep from the edge of the surveyed area
    # (the proxy's extent), beyond which nothing is known. None: the largest buffer (any class
    # could stand just beyond). A smaller value accepts the risk (planning.airspace.model).
    survey_edge_buffer_m: float | None = None

    def __post_init__(self) -> None:
        _check_fields(self, "viewpoints")
        for label, metres in self.buffers.items():
            _check_value(metres, *BUFFER_RANGE, key=f"viewpoints.buffers.{L.name_of(label)}")
        if self.survey_edge_buffer_m is not None:
            _check_value(self.survey_edge_buffer_m, *SURVEY_EDGE_RANGE,
                         key="viewpoints.survey_edge_buffer_m")


@dataclass(frozen=True)
class AirspaceConfig:
    """``[airspace]``: ``prohibited`` labels (never flown over) and ``restricted`` label ->
    L_sem, the metres a plan may fly above it."""

    prohibited: tuple[int, ...] = ()
    # label id -> maximum metres flown above it (L_sem).
    restricted: dict[int, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for label, metres in self.restricted.items():
            _check_value(metres, *RESTRICTED_RANGE,
                         key=f"airspace.restricted.{L.name_of(label)}")
        both = set(self.prohibited) & set(self.restricted)
        if both:
            raise InputError(f"label {L.name_of(min(both))} is both prohibited and restricted",
                             key="airspace.restricted")
        if L.BUILDING in self.restricted:
            raise InputError("the building class cannot be restricted: the target stands on "
                             "it; prohibit other buildings instead", key="airspace.restricted")


@dataclass(frozen=True)
class OptimizationConfig:
    """``[optimization]``: λ of Eq. 8 (reward against metres), L_eucl (``max_length_m``), the
    search's time cap (s) and seed."""

    lambda_: float = field(default=1.0, metadata={**_range(0.0, 1000.0), "key": "lambda"})
    max_length_m: float = field(default=1000.0, metadata=_range(0.0, 100_000.0, lo_open=True))
    time_limit_s: float = field(default=10.0, metadata=_range(0.1, 3600.0))
    seed: int = field(default=0, metadata=_range(0, 2**31 - 1, integer=True))

    def __post_init__(self) -> None:
        _check_fields(self, "optimization")


@dataclass(frozen=True)
class VehicleConfig:
    """``[vehicle]``, also plan.json's ``vehicle`` block: home (ENU m), cruise speed (m/s),
    altitude limits (ENU z, m), usable battery time (s), waypoint acceptance radius (m), hold
    at each photo (s), and the most mission items the autopilot takes."""

    home_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    speed_m_s: float = field(default=3.0, metadata=_range(0.1, 30.0))
    min_altitude_m: float = field(default=2.0, metadata=_range(0.0, 500.0))
    max_altitude_m: float = field(default=120.0, metadata=_range(1.0, 1000.0))
    # Usable flight time of one battery (s), after the reserve; sorties are split to fit.
    usable_flight_time_s: float = field(default=1200.0, metadata=_range(30.0, 36_000.0))
    acceptance_radius_m: float = field(default=1.0, metadata=_range(0.1, 20.0))
    hold_s: float = field(default=1.0, metadata=_range(0.0, 60.0))
    max_mission_items: int = field(default=500, metadata=_range(16, 100_000, integer=True))

    def __post_init__(self) -> None:
        _check_vec3(self.home_enu_m, "vehicle.home_enu_m")
        _check_fields(self, "vehicle")
        if self.min_altitude_m >= self.max_altitude_m:
            raise InputError(f"{self.max_altitude_m} must be above min_altitude_m "
                             f"{self.min_altitude_m}", key="vehicle.max_altitude_m")


# Per-label buffers and restricted limits (m): no upper bound a mission could need.
BUFFER_RANGE = (0.5, None, False, False)
RESTRICTED_RANGE = (0.0, None, False, False)
# [viewpoints] survey_edge_buffer_m (m), when given (absent: the largest buffer).
SURVEY_EDGE_RANGE = (0.5, 100.0, False, False)


def _check_vec3(v: Any, key: str) -> None:
    if (not isinstance(v, (tuple, list)) or len(v) != 3
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                       and math.isfinite(x) for x in v)):
        raise InputError(f"{v!r} is not [x, y, z] of three finite numbers", key=key)


@dataclass(frozen=True)
class Mission:
    """A mission file as read by :func:`load_mission`: one frozen section per TOML table,
    each checked; ``path`` the file."""

    path: Path
    scene: SceneConfig
    target: TargetConfig
    camera: CameraIntrinsics
    requirements: Requirements
    viewpoints: ViewpointConfig
    airspace: AirspaceConfig
    optimization: OptimizationConfig
    vehicle: VehicleConfig

    @cached_property
    def frame(self) -> LocalFrame:
        """The mission's local ENU frame (origin from [scene]), built once."""
        s = self.scene
        from .geodesy import LocalFrame

        return LocalFrame.from_origin(s.origin_lat_deg, s.origin_lon_deg, s.origin_alt_m)

    @property
    def d_max_m(self) -> float:
        """d_max (m): the distance at which the camera gives ``requirements.gsd_cm`` (§3.4.1)."""
        return self.camera.distance_for_gsd(self.requirements.gsd_cm / 100.0)

    def buffer_for(self, label: int) -> float:
        """Safety buffer (m) for obstacles of ``label``; subtypes fall back to their base."""
        b = self.viewpoints.buffers
        if label in b:
            return b[label]
        base = L.BASE.get(label, label)
        return b.get(base, self.viewpoints.safety_buffer_m)

    def with_overrides(self, **optimization) -> "Mission":
        """The mission with ``[optimization]`` fields replaced (``lambda_=``, ``max_length_m=``,
        ...), checked like the file's."""
        return replace(self, optimization=replace(self.optimization, **optimization))


# ---------------------------------------------------------------------------------------------
# Parsing

_SECTIONS = {"scene", "target", "camera", "requirements", "viewpoints", "airspace",
             "optimization", "vehicle"}


class _Reader:
    """Pops keys from one TOML table, checking types and ranges, naming ``section.key``."""

    def __init__(self, src: str, section: str, table: Any):
        if not isinstance(table, dict):
            raise InputError(f"[{section}] must be a table", source=src, key=section)
        self.src, self.section, self.t = src, section, dict(table)

    def _key(self, k: str) -> str:
        return f"{self.section}.{k}"

    def has(self, k: str) -> bool:
        return k in self.t

    def number(self, k: str, default: float | None = None, *, lo: float | None = None,
               hi: float | None = None, lo_open: bool = False) -> float:
        if k not in self.t:
            if default is None:
                raise InputError("missing (required number)", source=self.src, key=self._key(k))
            return default
        v = self.t.pop(k)
        allowed = _allowed(lo, hi, lo_open)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InputError(f"{v!r} is not a number; allowed {allowed}", source=self.src,
                             key=self._key(k))
        v = float(v)
        if not math.isfinite(v):
            raise InputError(f"{v} is not finite; allowed {allowed}", source=self.src,
                             key=self._key(k))
        if ((lo is not None and (v <= lo if lo_open else v < lo))
                or (hi is not None and v > hi)):
            raise InputError(f"{v} out of range; allowed {allowed}", source=self.src,
                             key=self._key(k))
        return v

    def integer(self, k: str, default: int | None = None, *, lo: int | None = None,
                hi: int | None = None) -> int:
        if k in self.t and (isinstance(self.t[k], bool) or not isinstance(self.t[k], int)):
            raise InputError(f"{self.t[k]!r} is not an integer; allowed whole numbers "
                             f"{_allowed(lo, hi)}", source=self.src, key=self._key(k))
        return int(self.number(k, None if default is None else float(default), lo=lo, hi=hi))

    def field(self, cls: type, k: str, key: str | None = None):
        """Field ``k`` of config class ``cls``, typed and ranged by the field's own metadata
        (``key``: its TOML name where it differs); absent: the class's default."""
        f = next(f for f in fields(cls) if f.name == k)
        lo, hi, lo_open, integer = f.metadata["range"]
        name = key or k
        default = f.default if f.default is not MISSING else None
        if integer:
            return self.integer(name, default, lo=lo, hi=hi)
        return self.number(name, default, lo=lo, hi=hi, lo_open=lo_open)

    def vec3(self, k: str, default: tuple[float, float, float] | None = None
             ) -> tuple[float, float, float]:
        if k not in self.t:
            if default is None:
                raise InputError("missing (required [x, y, z] in metres)", source=self.src,
                                 key=self._key(k))
            return default
        v = self.t.pop(k)
        if (not isinstance(v, list) or len(v) != 3
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
                or not all(math.isfinite(float(x)) for x in v)):
            raise InputError(f"{v!r} is not [x, y, z] of three finite numbers", source=self.src,
                             key=self._key(k))
        return (float(v[0]), float(v[1]), float(v[2]))

    def path(self, k: str, base: Path, required: bool = True) -> Path | None:
        if k not in self.t:
            if required:
                raise InputError("missing (required file path)", source=self.src,
                                 key=self._key(k))
            return None
        v = self.t.pop(k)
        if not isinstance(v, str) or not v:
            raise InputError(f"{v!r} is not a file path", source=self.src, key=self._key(k))
        p = Path(v).expanduser()
        return p if p.is_absolute() else (base / p).resolve()

    def label_list(self, k: str) -> tuple[int, ...]:
        v = self.t.pop(k, [])
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise InputError(f"{v!r} is not a list of label names", source=self.src,
                             key=self._key(k))
        return tuple(self._label(x, k) for x in v)

    def label_table(self, k: str, *, lo: float = 0.0) -> dict[int, float]:
        v = self.t.pop(k, {})
        if not isinstance(v, dict):
            raise InputError(f"{v!r} is not a table label = metres", source=self.src,
                             key=self._key(k))
        out: dict[int, float] = {}
        for name, metres in v.items():
            sub = _Reader(self.src, f"{self.section}.{k}", {name: metres})
            out[self._label(name, f"{k}.{name}")] = sub.number(name, lo=lo)
        return out

    def _label(self, name: str, k: str) -> int:
        try:
            return L.parse(name)
        except KeyError as e:
            raise InputError(str(e.args[0]), source=self.src, key=self._key(k)) from None

    def done(self) -> None:
        if self.t:
            extra = ", ".join(sorted(self.t))
            raise InputError(f"unknown key(s) {extra}", source=self.src,
                             key=f"{self.section}.{sorted(self.t)[0]}")


def _read_toml(path: Path, seen: tuple[Path, ...] = ()) -> dict:
    src = str(path)
    if path in seen:
        raise InputError("extends loops back to itself", source=src, key="extends")
    data = read_toml(path, "mission file")
    parent = data.pop("extends", None)
    if parent is None:
        return _resolve_paths(data, path.parent)
    if not isinstance(parent, str):
        raise InputError(f"{parent!r} is not a file path", source=src, key="extends")
    base = _read_toml((path.parent / parent).resolve(), seen + (path,))
    for section, table in _resolve_paths(data, path.parent).items():
        if isinstance(table, dict) and isinstance(base.get(section), dict):
            merged = dict(base[section])
            merged.update(table)
            base[section] = merged
        else:
            base[section] = table
    return base


def _resolve_paths(data: dict, folder: Path) -> dict:
    """Resolve relative [scene] paths against the folder of the file they were written in."""
    scene = data.get("scene")
    if isinstance(scene, dict):
        scene = dict(scene)
        for k in ("proxy", "ground_truth"):
            v = scene.get(k)
            if isinstance(v, str) and v and not Path(v).expanduser().is_absolute():
                scene[k] = str((folder / scene[k]).resolve())
        imp = scene.get("import")
        if isinstance(imp, dict):
            imp = dict(imp)

            def absolute(v):
                if isinstance(v, str) and not Path(v).expanduser().is_absolute():
                    return str((folder / v).resolve())
                return v
            for k in ("roads", "osm"):
                imp[k] = absolute(imp.get(k))
            if isinstance(imp.get("files"), list):
                imp["files"] = [absolute(v) for v in imp["files"]]
            scene["import"] = {k: v for k, v in imp.items() if v is not None}
        data = dict(data, scene=scene)
    return data


def _proxy_import(src: str, table: Any, base: Path) -> ProxyImport:
    r = _Reader(src, "scene.import", table)
    files = r.t.pop("files", None)
    if (not isinstance(files, list) or not files
            or not all(isinstance(f, str) and f for f in files)):
        raise InputError(f"{files!r} is not a non-empty list of file paths (LAS/LAZ, PLY, XYZ, "
                         "CityJSON)", source=src, key="scene.import.files")
    epsg = r.t.pop("epsg", None)
    if isinstance(epsg, int) and not isinstance(epsg, bool):
        epsg = str(epsg)
    if not isinstance(epsg, str) or not epsg:
        raise InputError(f"{epsg!r} is not a CRS code (e.g. \"28992\")", source=src,
                         key="scene.import.epsg")
    d = ProxyImport(files=(), epsg="")
    roads_attr = r.t.pop("roads_attr", d.roads_attr)
    if not isinstance(roads_attr, str) or not roads_attr:
        raise InputError(f"{roads_attr!r} is not an attribute name", source=src,
                         key="scene.import.roads_attr")
    out = ProxyImport(
        files=tuple(Path(f).expanduser() if Path(f).expanduser().is_absolute()
                    else (base / f).resolve() for f in files),
        epsg=epsg,
        radius_m=r.number("radius_m", d.radius_m, lo=0.0, lo_open=True, hi=10000.0),
        voxel_m=r.number("voxel_m", d.voxel_m, lo=0.0, hi=50.0),
        spacing_m=r.number("spacing_m", d.spacing_m, lo=0.0, lo_open=True, hi=50.0),
        tall_unclassified_as_tree_m=(r.number("tall_unclassified_as_tree_m", lo=0.0, hi=500.0)
                                     if r.has("tall_unclassified_as_tree_m") else None),
        roads=r.path("roads", base, required=False),
        roads_attr=roads_attr,
        roads_epsg=r.integer("roads_epsg", lo=1, hi=999999) if r.has("roads_epsg") else None,
        osm=r.path("osm", base, required=False))
    r.done()
    return out


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission TOML file."""
    path = Path(path).resolve()
    src = str(path)
    data = _read_toml(path)
    unknown = set(data) - _SECTIONS
    if unknown:
        raise InputError(f"unknown section(s) {', '.join(sorted(unknown))}; allowed: "
                         f"{', '.join(sorted(_SECTIONS))}", source=src, key=sorted(unknown)[0])
    base = path.parent

    def build(cls, section: str, **kw):
        # Cross-field rules live in the dataclasses (a config built anywhere obeys them): their
        # errors get the file name here.
        try:
            return cls(**kw)
        except InputError as e:
            raise e.at(src) from None

    r = _Reader(src, "scene", data.get("scene", {}))
    imp_table = r.t.pop("import", None)
    scene = build(SceneConfig, "scene", proxy=r.path("proxy", base),
                  origin_lat_deg=r.field(SceneConfig, "origin_lat_deg"),
                  origin_lon_deg=r.field(SceneConfig, "origin_lon_deg"),
                  origin_alt_m=r.field(SceneConfig, "origin_alt_m"),
                  ground_truth=r.path("ground_truth", base, required=False),
                  proxy_import=None if imp_table is None
                  else _proxy_import(src, imp_table, base))
    r.done()

    r = _Reader(src, "target", data.get("target", {}))
    target = build(TargetConfig, "target", seed_enu_m=r.vec3("seed_enu_m"),
                   surface_spacing_m=r.field(TargetConfig, "surface_spacing_m"),
                   seed_radius_m=r.field(TargetConfig, "seed_radius_m"))
    r.done()

    r = _Reader(src, "camera", data.get("camera", {}))
    # Types here; the allowed ranges are the camera's own (CameraIntrinsics.__post_init__).
    camera = build(CameraIntrinsics, "camera",
                   sensor_width_mm=r.number("sensor_width_mm"),
                   sensor_height_mm=r.number("sensor_height_mm"),
                   focal_length_mm=r.number("focal_length_mm"),
                   image_width_px=r.integer("image_width_px"),
                   image_height_px=r.integer("image_height_px"))
    r.done()

    r = _Reader(src, "requirements", data.get("requirements", {}))
    req = build(Requirements, "requirements",
                **{k: r.field(Requirements, k) for k in
                   ("gsd_cm", "views_per_point", "alpha_min_deg", "alpha_max_deg",
                    "min_overlap")})
    r.done()

    r = _Reader(src, "viewpoints", data.get("viewpoints", {}))
    vp = build(ViewpointConfig, "viewpoints",
               buffers=r.label_table("buffers", lo=BUFFER_RANGE[0]),
               survey_edge_buffer_m=(r.number("survey_edge_buffer_m", lo=SURVEY_EDGE_RANGE[0],
                                              hi=SURVEY_EDGE_RANGE[1])
                                     if r.has("survey_edge_buffer_m") else None),
               **{k: r.field(ViewpointConfig, k) for k in
                  ("grid_spacing_m", "safety_buffer_m", "look_at_k", "box_margin_m",
                   "min_ground_clearance_m")})
    r.done()

    r = _Reader(src, "airspace", data.get("airspace", {}))
    air = build(AirspaceConfig, "airspace", prohibited=r.label_list("prohibited"),
                restricted=r.label_table("restricted", lo=RESTRICTED_RANGE[0]))
    r.done()

    r = _Reader(src, "optimization", data.get("optimization", {}))
    opt = build(OptimizationConfig, "optimization",
                lambda_=r.field(OptimizationConfig, "lambda_", key="lambda"),
                **{k: r.field(OptimizationConfig, k) for k in
                   ("max_length_m", "time_limit_s", "seed")})
    r.done()

    r = _Reader(src, "vehicle", data.get("vehicle", {}))
    veh = build(VehicleConfig, "vehicle",
                home_enu_m=r.vec3("home_enu_m", VehicleConfig().home_enu_m),
                **{k: r.field(VehicleConfig, k) for k in
                   ("speed_m_s", "min_altitude_m", "max_altitude_m", "usable_flight_time_s",
                    "acceptance_radius_m", "hold_s", "max_mission_items")})
    r.done()

    return Mission(path=path, scene=scene, target=target, camera=camera, requirements=req,
                   viewpoints=vp, airspace=air, optimization=opt, vehicle=veh)
