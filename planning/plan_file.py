"""plan.json + plan_data.npz: the one reader and writer of a plan directory.

Every command that writes a plan (``gcs plan`` and its baselines, ``gcs explore-plan``,
``gcs import-plan``) and every one that reads one (fly, upload, preview, report, export,
evaluate, the simulator, the benchmarks) goes through this module, so a plan on disk has one
meaning:

- **Typed.** :func:`read_plan` gives a frozen :class:`Plan`: the local frame (one
  :class:`~planning.geodesy.LocalFrame`, built once), the waypoints, the vehicle
  (:class:`~planning.config.VehicleConfig`, defaults filled in and home resolved), the camera
  (:class:`~planning.camera.CameraIntrinsics`), geofence, zones and safety record. The metrics
  are open-ended (each planner reports its own) and stay a mapping; the acquisition planner's
  are built once as a :class:`PlanMetrics` and written by its ``to_json``. Top-level keys this
  module does not know are kept as they are (``extra``), since the contract allows extra keys
  anywhere.
- **Validated on every read and every write** against ``plan.schema.json`` beside this module:
  the package's copy of ``../shared/contracts/plan.schema.json``, extended additively only (the
  ``safety`` block; tests/planning/test_plan_file.py holds the two together). jsonschema is a hard
  dependency: a reader that skips validation when a library is missing checks nothing. The
  schema checks the structure; the values it leaves open (camera ranges) are checked by the
  dataclasses themselves, one source of messages. Every error is one line naming the file and
  the key (``plan.json: waypoints[3].alt_m: missing``).
- **Atomic.** Each file goes to a temp file in the folder and is renamed over the old one
  (:func:`planning.io_util.atomic_path`); ``plan_data.npz`` first, ``plan.json`` last.
- **One plan's data.** ``plan_data.npz`` carries the identity of its plan (``plan_id``: SHA-256
  over the frame and waypoints as written, see :meth:`Plan.identity`); data from another plan —
  a copied file, a write that stopped between the two renames, a hand-edited path — is refused
  naming both identities. An npz written before identities existed is read with a warning.

With ``planning.tolerances.strict`` (the tests) the writer also re-checks what is costly:
every waypoint's latitude / longitude / altitude against its ENU position through the frame,
and a read-back of the written directory that must give the same plan.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import math
import zipfile
from dataclasses import asdict, dataclass, field, fields, replace
from functools import cached_property
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from . import tolerances
from .camera import CameraIntrinsics
from .config import VehicleConfig
from .errors import InputError
from .geodesy import LocalFrame
from .io_util import atomic_path

log = logging.getLogger(__name__)

PLAN_JSON = "plan.json"
PLAN_DATA = "plan_data.npz"
SCHEMA_PATH = Path(__file__).with_name("plan.schema.json")
# The npz key holding the plan's identity.
PLAN_ID_KEY = "plan_id"
# strict: a waypoint's lat/lon/alt and its ENU position agree to this (m) through the frame
# (positions are written to the millimetre; Earth curvature over a site is below a millimetre).
GEODETIC_AGREEMENT_M = 0.01


# ------------------------------------------------------------------------------ the types
@dataclass(frozen=True)
class Waypoint:
    """One waypoint in flight order. ``alt_m`` AMSL, yaw clockwise from north, gimbal pitch 0
    horizontal / -90 nadir; ``viewpoint``: camera-graph node or None; ``kind``: home | climb |
    view | transit (None where a foreign plan says nothing)."""

    enu_m: tuple[float, float, float]
    lat_deg: float
    lon_deg: float
    alt_m: float
    yaw_deg: float
    gimbal_pitch_deg: float
    capture: bool
    viewpoint: int | None = None
    kind: str | None = None

    def to_json(self) -> dict:
        """The waypoint's plan.json object (``kind`` only when known)."""
        d = {"enu_m": list(self.enu_m), "lat_deg": self.lat_deg, "lon_deg": self.lon_deg,
             "alt_m": self.alt_m, "yaw_deg": self.yaw_deg,
             "gimbal_pitch_deg": self.gimbal_pitch_deg, "capture": self.capture,
             "viewpoint": self.viewpoint}
        if self.kind is not None:
            d["kind"] = self.kind
        return d


Ring = tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class Geofence:
    """Inclusion polygon and exclusion polygons as (lat, lon) rings (and their ENU copies);
    ``max_altitude_m`` AMSL. An empty inclusion means the plan gives none."""

    inclusion: Ring = ()
    exclusions: tuple[Ring, ...] = ()
    inclusion_enu: Ring = ()
    exclusions_enu: tuple[Ring, ...] = ()
    max_altitude_m: float | None = None

    def to_json(self) -> dict:
        """The ``geofence`` object; the inclusion rings and the ceiling only when given."""
        d: dict[str, Any] = {}
        if self.inclusion:
            d["inclusion"] = _lists(self.inclusion)
        d["exclusions"] = [_lists(r) for r in self.exclusions]
        if self.inclusion_enu:
            d["inclusion_enu"] = _lists(self.inclusion_enu)
        d["exclusions_enu"] = [_lists(r) for r in self.exclusions_enu]
        if self.max_altitude_m is not None:
            d["max_altitude_m"] = self.max_altitude_m
        return d


@dataclass(frozen=True)
class Zone:
    """One prohibited or restricted zone: the label's name and its ENU polygon (m)."""

    label: str
    polygon_enu: Ring
    limit_m: float | None = None        # restricted zones: metres allowed above the label

    def to_json(self) -> dict:
        """The zone's plan.json object (``limit_m`` for restricted zones only)."""
        d: dict[str, Any] = {"label": self.label}
        if self.limit_m is not None:
            d["limit_m"] = self.limit_m
        d["polygon_enu"] = _lists(self.polygon_enu)
        return d


@dataclass(frozen=True)
class Zones:
    """Prohibited and restricted zones as ENU polygons (preview, report, geofence)."""

    prohibited: tuple[Zone, ...] = ()
    restricted: tuple[Zone, ...] = ()

    def to_json(self) -> dict:
        """The ``zones`` object."""
        return {"prohibited": [z.to_json() for z in self.prohibited],
                "restricted": [z.to_json() for z in self.restricted]}


@dataclass(frozen=True)
class Safety:
    """The plan's check against its mission's proxy (planning.plan.safety): ``safe`` or the
    ``reasons`` it is not; ``checked_against`` the proxy file, None when there was none."""

    safe: bool
    reasons: tuple[str, ...] = ()
    checked_against: str | None = None

    def to_json(self) -> dict:
        """The ``safety`` object."""
        return {"safe": self.safe, "reasons": list(self.reasons),
                "checked_against": self.checked_against}


@dataclass(frozen=True)
class GraphMetrics:
    """The camera graph a plan was searched on (:mod:`planning.tour.graph`), in counts."""

    nodes: int                 # viewpoints
    edges: int                 # view edges (overlap at least requirements.min_overlap)
    restricted_nodes: int      # viewpoints over a restricted label (or a subtype of one)
    restricted_edges: int      # view edges with metres above a restricted label
    rewarding_nodes: int       # viewpoints with a positive greedy reward

    def to_json(self) -> dict:
        """The ``metrics.graph`` object: the fields by name, in this order."""
        return asdict(self)


@dataclass(frozen=True)
class PlanMetrics:
    """``metrics`` of a plan from the acquisition planner (:func:`planning.pipeline.make_plan`
    and the frontier's plans), built once and written by :meth:`to_json`.

    Lengths in metres, times in seconds, labels by name (:func:`planning.labels.name_of`).
    ``restricted_length_m``: metres above each restricted label (its limit held);
    ``traversed_length_m``: metres above every label the path passes over (none at 0);
    ``prohibited_viewpoints``: captures above a prohibited label; ``predicted``: the quality
    model's figures (:func:`planning.plan.quality.assess`); ``baselines``: name -> the
    baseline's figures (:func:`planning.pipeline.run_baselines`, empty when not run);
    ``connectivity``: the capture overlap graph's (:func:`planning.plan.connectivity.
    connect_trajectory`), None where it was not computed (the frontier's plans).

    Other writers of plan.json (exploration, import) report their own metrics as mappings;
    :attr:`Plan.metrics` stays open-ended for them."""

    path_length_m: float
    images: int
    restricted_length_m: Mapping[str, float]
    traversed_length_m: Mapping[str, float]
    prohibited_viewpoints: int
    predicted: Mapping[str, Any]
    flight_time_s: float
    graph: GraphMetrics
    baselines: Mapping[str, Mapping[str, Any]]
    timings_s: Mapping[str, float]
    connectivity: Mapping[str, Any] | None = None

    def to_json(self) -> dict:
        """The ``metrics`` object of plan.json, in its key order, at the file's precision:
        lengths to the centimetre, the flight time to 0.1 s, timings to the millisecond."""
        d: dict[str, Any] = {
            "path_length_m": round(float(self.path_length_m), 2),
            "images": self.images,
            "restricted_length_m": _rounded(self.restricted_length_m, 2),
            "traversed_length_m": _rounded(self.traversed_length_m, 2),
            "prohibited_viewpoints": self.prohibited_viewpoints,
            "predicted": self.predicted,
            "flight_time_s": round(float(self.flight_time_s), 1),
            "graph": self.graph.to_json(),
            "baselines": self.baselines,
            "timings_s": _rounded(self.timings_s, 3),
        }
        if self.connectivity is not None:
            d["connectivity"] = self.connectivity
        return d


@dataclass(frozen=True, eq=False)
class Plan:
    """A plan as read from (or about to be written to) plan.json. See the module docstring."""

    frame: LocalFrame
    waypoints: tuple[Waypoint, ...]
    metrics: Mapping[str, Any]
    vehicle: VehicleConfig                  # home_enu_m always set (the first waypoint if absent)
    camera: CameraIntrinsics | None = None
    geofence: Geofence | None = None
    zones: Zones | None = None
    safety: Safety | None = None
    planner: str | None = None
    mission_file: str | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)   # other top-level keys, as read

    # -- derived, computed once
    @cached_property
    def enu(self) -> np.ndarray:
        """(n, 3) waypoint positions, ENU metres."""
        return np.array([w.enu_m for w in self.waypoints], dtype=np.float64).reshape(-1, 3)

    @cached_property
    def capture(self) -> np.ndarray:
        """(n,) bool: waypoints with a photo."""
        return np.array([w.capture for w in self.waypoints], dtype=bool)

    @property
    def images(self) -> int:
        """Number of photos (capture waypoints)."""
        return int(self.capture.sum())

    @property
    def home_enu(self) -> np.ndarray:
        """(3,) home, ENU metres (``vehicle.home_enu_m``)."""
        return np.asarray(self.vehicle.home_enu_m, dtype=np.float64)

    @cached_property
    def home_geodetic(self) -> tuple[float, float, float]:
        """Home as (lat_deg, lon_deg, alt_m AMSL)."""
        lat, lon, alt = self.frame.to_geodetic(self.home_enu)
        return float(lat[0]), float(lon[0]), float(alt[0])

    def captures(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(positions_enu (k, 3), yaw_deg (k,), pitch_deg (k,)) of the capture waypoints."""
        cap = [w for w in self.waypoints if w.capture]
        return (np.array([w.enu_m for w in cap], dtype=np.float64).reshape(-1, 3),
                np.array([w.yaw_deg for w in cap], dtype=np.float64),
                np.array([w.gimbal_pitch_deg for w in cap], dtype=np.float64))

    def with_safety(self, safety: Safety) -> "Plan":
        """The same plan with the safety record ``safety``."""
        return replace(self, safety=safety)

    # -- JSON
    def to_json(self) -> dict:
        """The plan.json document (not yet validated; :func:`write_plan_dir` validates)."""
        d: dict[str, Any] = {
            "frame": {"origin_lat_deg": self.frame.origin_lat_deg,
                      "origin_lon_deg": self.frame.origin_lon_deg,
                      "origin_alt_m": self.frame.origin_alt_m},
            "waypoints": [w.to_json() for w in self.waypoints],
            "metrics": _plain(self.metrics),
        }
        if self.mission_file is not None:
            d["mission_file"] = self.mission_file
        if self.planner is not None:
            d["planner"] = self.planner
        d.update(_plain(self.extra))
        if self.camera is not None:
            d["camera"] = asdict(self.camera)
        d["vehicle"] = {**asdict(self.vehicle), "home_enu_m": list(self.vehicle.home_enu_m)}
        if self.geofence is not None:
            d["geofence"] = self.geofence.to_json()
        if self.zones is not None:
            d["zones"] = self.zones.to_json()
        if self.safety is not None:
            d["safety"] = self.safety.to_json()
        return d

    @classmethod
    def from_json(cls, doc: Any, source: str = PLAN_JSON) -> "Plan":
        """Validate a plan.json document and build the plan; InputError names source and key."""
        validate(doc, source)
        try:
            return _build(doc)
        except InputError as e:
            raise e.at(source) from None

    def identity(self) -> str:
        """SHA-256 (hex) of the frame and waypoints as written: what plan_data.npz belongs to."""
        d = self.to_json()
        text = json.dumps({"frame": d["frame"], "waypoints": d["waypoints"]}, sort_keys=True,
                          separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode()).hexdigest()


def as_plan(plan: "Plan | Mapping", source: str = PLAN_JSON) -> Plan:
    """A :class:`Plan` as is; a plan.json mapping (a test's, a caller's) validated and built."""
    return plan if isinstance(plan, Plan) else Plan.from_json(plan, source)


# ------------------------------------------------------------------------------ validation
def schema() -> dict:
    """The package's plan.json schema (a copy of the shared contract, extended additively)."""
    return json.loads(SCHEMA_PATH.read_text())


@functools.lru_cache(maxsize=1)
def _validator():
    import jsonschema

    doc = schema()
    return jsonschema.validators.validator_for(doc)(doc)


def _where(path) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def validate(doc: Any, source: str = PLAN_JSON) -> None:
    """Raise InputError (source, key, what is wrong) unless ``doc`` follows plan.schema.json."""
    from jsonschema.exceptions import best_match

    if not isinstance(doc, Mapping):
        raise InputError("top level is not an object", source=source)
    err = best_match(_validator().iter_errors(doc))
    if err is None:
        return
    key = _where(err.absolute_path)
    if err.validator == "required" and isinstance(err.instance, dict):
        missing = [k for k in err.validator_value if k not in err.instance]
        key = f"{key}.{missing[0]}" if key else missing[0]
        raise InputError("missing (required by plan.schema.json)", source=source, key=key)
    raise InputError(err.message, source=source, key=key or None)


# ------------------------------------------------------------------------------ building
def _lists(ring) -> list:
    return [list(p) for p in ring]


def _ring(v, key: str) -> Ring:
    """[[a, b], ...] of finite numbers as a tuple ring; InputError naming ``key`` otherwise."""
    try:
        ring = tuple((_number(p[0], key), _number(p[1], key)) for p in (v or ()))
    except (TypeError, IndexError, KeyError):
        raise InputError(f"{v!r} is not a list of [a, b] vertices", key=key) from None
    return ring


def _rounded(values: Mapping[str, float], digits: int) -> dict:
    """``values`` as a dict of Python floats rounded to ``digits`` decimals."""
    return {k: round(float(v), digits) for k, v in values.items()}


def _plain(obj):
    """Mappings and tuples as plain dicts and lists (for json.dumps and comparisons)."""
    if isinstance(obj, Mapping):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


_KNOWN = {"frame", "waypoints", "metrics", "vehicle", "camera", "geofence", "zones", "safety",
          "planner", "mission_file"}


# Plausible waypoint values: geodetic ranges, and altitudes AMSL from the Dead Sea shore to well
# above any multicopter's service ceiling (a plan at 1e9 m is a broken file, not a mission).
_WAYPOINT_RANGES = {"lat_deg": (-90.0, 90.0), "lon_deg": (-180.0, 180.0),
                    "alt_m": (-1000.0, 20000.0)}


def _number(v, key: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError(f"{v!r} is not a finite number", key=key)
    return float(v)


def _build(doc: Mapping) -> Plan:
    fr = doc["frame"]
    frame = LocalFrame.from_origin(*(_number(fr[k], f"frame.{k}") for k in
                                     ("origin_lat_deg", "origin_lon_deg", "origin_alt_m")))
    wps = []
    for i, w in enumerate(doc["waypoints"]):
        vals = {k: _number(w[k], f"waypoints[{i}].{k}") for k in
                ("lat_deg", "lon_deg", "alt_m", "yaw_deg", "gimbal_pitch_deg")}
        for k, (lo, hi) in _WAYPOINT_RANGES.items():
            if not lo <= vals[k] <= hi:
                raise InputError(f"{vals[k]!r} out of range; allowed {lo:g} to {hi:g}",
                                 key=f"waypoints[{i}].{k}")
        vp = w.get("viewpoint")
        if vp is not None and (isinstance(vp, bool) or not isinstance(vp, int)):
            raise InputError(f"{vp!r} is not a graph node (integer) or null",
                             key=f"waypoints[{i}].viewpoint")
        kind = w.get("kind")
        if kind is not None and not isinstance(kind, str):
            raise InputError(f"{kind!r} is not a string", key=f"waypoints[{i}].kind")
        enu = tuple(_number(x, f"waypoints[{i}].enu_m") for x in w["enu_m"])
        wps.append(Waypoint(enu, capture=bool(w["capture"]), viewpoint=vp, kind=kind, **vals))

    v = doc.get("vehicle")
    if v is not None and not isinstance(v, Mapping):
        raise InputError("not an object", key="vehicle")
    v = dict(v or {})
    kw: dict[str, Any] = {}
    for f in fields(VehicleConfig):
        k = f.name
        if k == "home_enu_m" or k not in v:
            continue
        kw[k] = _number(v[k], f"vehicle.{k}")
        if k == "max_mission_items":
            if not kw[k].is_integer():
                raise InputError(f"{v[k]!r} is not an integer", key=f"vehicle.{k}")
            kw[k] = int(kw[k])
    home = v.get("home_enu_m")
    if home is None:
        home = wps[0].enu_m                       # plans go from home back to home
    elif not (isinstance(home, (list, tuple)) and len(home) == 3):
        raise InputError(f"{home!r} is not [x, y, z]", key="vehicle.home_enu_m")
    vehicle = VehicleConfig(home_enu_m=tuple(_number(x, "vehicle.home_enu_m") for x in home),
                            **kw)

    camera = None
    c = doc.get("camera")
    if c is not None:
        if not isinstance(c, Mapping):
            raise InputError("not an object", key="camera")
        names = [f.name for f in fields(CameraIntrinsics)]
        for k in names:
            if k not in c:
                raise InputError(f"missing; a camera needs {', '.join(names)}",
                                 key=f"camera.{k}")
        vals = {k: c[k] for k in names}
        for k in ("image_width_px", "image_height_px"):        # 750.0 in JSON is 750
            if isinstance(vals[k], float) and vals[k].is_integer():
                vals[k] = int(vals[k])
        camera = CameraIntrinsics(**vals)

    geofence = None
    g = doc.get("geofence")
    if g is not None:
        if not isinstance(g, Mapping):
            raise InputError("not an object", key="geofence")
        mx = g.get("max_altitude_m")
        for k in ("exclusions", "exclusions_enu"):
            if not isinstance(g.get(k) or [], list):
                raise InputError(f"{g[k]!r} is not a list of polygons", key=f"geofence.{k}")
        geofence = Geofence(_ring(g.get("inclusion"), "geofence.inclusion"),
                            tuple(_ring(r, f"geofence.exclusions[{i}]")
                                  for i, r in enumerate(g.get("exclusions") or ())),
                            _ring(g.get("inclusion_enu"), "geofence.inclusion_enu"),
                            tuple(_ring(r, f"geofence.exclusions_enu[{i}]")
                                  for i, r in enumerate(g.get("exclusions_enu") or ())),
                            None if mx is None else _number(mx, "geofence.max_altitude_m"))

    zones = None
    z = doc.get("zones")
    if z is not None:
        def zone(d, key):
            lim = d.get("limit_m")
            return Zone(str(d["label"]), _ring(d["polygon_enu"], f"{key}.polygon_enu"),
                        None if lim is None else _number(lim, f"{key}.limit_m"))
        try:
            zones = Zones(*(tuple(zone(d, f"zones.{kind}[{i}]")
                                  for i, d in enumerate(z.get(kind) or ()))
                            for kind in ("prohibited", "restricted")))
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise InputError(f"a zone needs label and polygon_enu [[x, y], ...] ({e})",
                             key="zones") from None

    safety = None
    s = doc.get("safety")
    if s is not None:
        safety = Safety(bool(s["safe"]), tuple(str(r) for r in s["reasons"]),
                        s["checked_against"])

    return Plan(frame=frame, waypoints=tuple(wps), metrics=dict(doc["metrics"]),
                vehicle=vehicle, camera=camera, geofence=geofence, zones=zones, safety=safety,
                planner=doc.get("planner"), mission_file=doc.get("mission_file"),
                extra={k: doc[k] for k in doc if k not in _KNOWN})


# ------------------------------------------------------------------------------ reading
def _json_path(where: str | Path) -> Path:
    p = Path(where)
    return p if p.suffix == ".json" else p / PLAN_JSON


def read_plan(where: str | Path) -> Plan:
    """Read and validate DIR/plan.json (or a plan.json path); one-line InputError otherwise."""
    path = _json_path(where)
    src = str(path)
    if path.parent != Path(".") and not path.parent.is_dir():
        raise InputError("not a plan directory (run `gcs plan MISSION --out DIR`)",
                         source=str(path.parent))
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError("missing: no plan.json here (run `gcs plan MISSION --out DIR`)",
                         source=src) from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read ({e})", source=src) from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"not readable JSON ({e})", source=src) from None
    return Plan.from_json(doc, src)


@dataclass(frozen=True, eq=False)
class PlanDir:
    """A plan directory as read: ``plan`` (plan.json, typed) and ``data`` (plan_data.npz, the
    arrays behind preview and report; empty when the plan has none)."""

    path: Path
    plan: Plan
    data: Mapping[str, np.ndarray]

    @cached_property
    def doc(self) -> dict:
        """plan.json as a plain mapping, for the open-ended parts (metrics, planner extras)."""
        return self.plan.to_json()

    def array(self, key: str, shape_tail: tuple[int, ...] = ()) -> np.ndarray | None:
        """An optional array, or None when absent or empty."""
        a = self.data.get(key)
        if a is None or a.size == 0:
            return None
        if shape_tail and a.shape[1:] != shape_tail:
            raise InputError(f"shape {a.shape}, expected (n, {', '.join(map(str, shape_tail))})",
                             source=str(self.path / PLAN_DATA), key=key)
        return a

    @property
    def path_enu(self) -> np.ndarray:
        """(P, 3) flown path: ``path_enu`` from the npz, else the waypoints in order."""
        p = self.array("path_enu", (3,))
        return self.plan.enu if p is None else p.astype(np.float64)


# Arrays that must have one row per row of another.
_PAIRED = (("proxy_points", "proxy_labels"), ("nodes_enu", "nodes_yaw_deg"),
           ("edges", "edge_w_sem"), ("surface_points", "surface_segments"))


def read_plan_dir(plan_dir: str | Path, *, data_required: bool = False) -> PlanDir:
    """Read DIR/plan.json and DIR/plan_data.npz (checked to belong to this plan)."""
    plan_dir = Path(plan_dir)
    plan = read_plan(plan_dir)
    npz = plan_dir / PLAN_DATA
    data: dict[str, np.ndarray] = {}
    if not npz.exists():
        if data_required:
            raise InputError("missing (written with plan.json by every command)", source=str(npz))
        log.warning("%s missing: waypoints only", npz)
        return PlanDir(plan_dir, plan, data)
    try:
        with np.load(npz, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise InputError(f"not a readable .npz archive ({e})", source=str(npz)) from None
    got = data.pop(PLAN_ID_KEY, None)
    want = plan.identity()
    if got is None:
        log.warning("%s carries no plan identity (written before plans had one): it cannot be "
                    "checked to belong to %s", npz, PLAN_JSON)
    elif str(got) != want:
        raise InputError(f"belongs to another plan ({str(got)[:12]}, plan.json is "
                         f"{want[:12]}): re-run the command that wrote this directory",
                         source=str(npz), key=PLAN_ID_KEY)
    for a, b in _PAIRED:
        if a in data and b in data and len(data[a]) != len(data[b]):
            raise InputError(f"{len(data[a])} rows but {b} has {len(data[b])}",
                             source=str(npz), key=a)
    e = data.get("edges")
    if e is not None and "nodes_enu" in data and e.size and (
            e.max() >= len(data["nodes_enu"]) or e.min() < 0):
        raise InputError("edge index outside nodes_enu", source=str(npz), key="edges")
    return PlanDir(plan_dir, plan, data)


# ------------------------------------------------------------------------------ writing
def write_plan_dir(out_dir: str | Path, plan: "Plan | Mapping",
                   arrays: Mapping[str, np.ndarray] | None = None) -> Path:
    """Write DIR/plan_data.npz (``arrays`` + the plan's identity; the waypoint path when no
    arrays are given) and DIR/plan.json, each atomically; returns plan.json's path.

    ``plan`` is validated first (a mapping is built into a :class:`Plan`), so nothing is
    written for an invalid plan."""
    out = Path(out_dir)
    plan = as_plan(plan, str(out / PLAN_JSON))
    doc = plan.to_json()
    validate(doc, str(out / PLAN_JSON))
    if tolerances.strict:
        _check_geodetic(plan)
    arrays = dict(arrays) if arrays is not None else {"path_enu": plan.enu}
    if PLAN_ID_KEY in arrays:
        raise ValueError(f"{PLAN_ID_KEY} is the writer's key in {PLAN_DATA}")
    arrays[PLAN_ID_KEY] = np.array(plan.identity())
    text = json.dumps(doc, indent=1, allow_nan=False) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / PLAN_DATA) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    with atomic_path(out / PLAN_JSON) as tmp:
        tmp.write_text(text)
    if tolerances.strict:
        back = read_plan_dir(out, data_required=True)
        if back.plan.to_json() != doc:
            raise AssertionError(f"{out / PLAN_JSON} does not read back as the plan written")
    return out / PLAN_JSON


def _check_geodetic(plan: Plan) -> None:
    """strict: every waypoint's lat/lon/alt is its ENU position in the plan's frame."""
    wps = plan.waypoints
    back = plan.frame.to_enu([w.lat_deg for w in wps], [w.lon_deg for w in wps],
                             [w.alt_m for w in wps])
    err = np.linalg.norm(back - plan.enu, axis=1)
    if err.size and err.max() > GEODETIC_AGREEMENT_M:
        k = int(np.argmax(err))
        raise AssertionError(f"waypoints[{k}]: lat/lon/alt lie {err[k]:.3f} m from enu_m "
                             f"{list(wps[k].enu_m)} in the plan's frame")
