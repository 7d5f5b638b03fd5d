"""The site folder: the mission form ↔ ``mission.toml``, the plans beside it, confined paths.

A site folder holds what the CLI would hold: ``mission.toml`` (the form, every key written out,
no ``extends``, so ``gcs plan SITE/mission.toml`` re-runs exactly what the app planned),
``plans/NAME/`` (``gcs plan``'s output plus the ``mission.toml`` it was planned from, flight
log, photos) and ``app.json`` (which plan is selected for flight). Reopening the folder restores
all of it.

Validation is the mission loader's own (:func:`planning.config.load_mission`): the form is
written to a temp file beside the destination, loaded, and renamed over ``mission.toml`` only
when it loads; otherwise the temp file is removed and the loader's message is returned for the
field it names. One source of messages, nothing half-written.

Request paths and plan names are confined to the site folder (:meth:`Site.file`,
:func:`check_name`): a path that resolves outside it, a symlink out, or a name with anything
but letters, digits, ``-``, ``_``, ``.`` is refused.

For the operator: every field carries a hint with the loader's own range (read from the
mission dataclasses' field metadata, so the hint and the check cannot disagree); a decimal
comma is read as a decimal point where a number is typed (``2,5``; in an x, y, z field
``16,5, -10, 0``); :func:`plain_message` turns the loader's refusal into plain words that name
the key second ("GSD must be a number above 0 and at most 100, e.g. 2.0
(requirements.gsd_cm)").
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

from planning import config as C
from planning import labels as L
from planning.config import Mission, load_mission
from planning.errors import InputError
from planning.io_util import write_json

MISSION_NAME = "mission.toml"
PLANS = "plans"
STATE_NAME = "app.json"
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


@dataclass(frozen=True)
class Field:
    """One form field: ``key`` is the mission key (``section.key``); ``kind`` says how the
    page's text is parsed: number, vec3 ("x, y, z"), labels ("tree, car"), table
    ("tree = 10, car = 5"), path."""

    key: str
    label: str
    kind: str = "number"
    unit: str = ""
    hint: str = ""          # what the loader allows, in words (filled from its ranges)


_FIELDS = (
    Field("target.seed_enu_m", "target seed (click the map)", "vec3", "m"),
    Field("requirements.gsd_cm", "GSD", unit="cm"),
    Field("requirements.views_per_point", "views per point"),
    Field("requirements.min_overlap", "min. overlap"),
    Field("requirements.alpha_min_deg", "α min", unit="°"),
    Field("requirements.alpha_max_deg", "α max", unit="°"),
    Field("viewpoints.grid_spacing_m", "grid spacing", unit="m"),
    Field("viewpoints.safety_buffer_m", "safety buffer", unit="m"),
    Field("viewpoints.buffers", "buffers per label", "table", "m"),
    Field("viewpoints.min_ground_clearance_m", "ground clearance", unit="m"),
    Field("airspace.prohibited", "prohibited labels", "labels"),
    Field("airspace.restricted", "restricted labels", "table", "m above"),
    Field("optimization.lambda", "λ", unit="per m"),
    Field("optimization.max_length_m", "L_eucl", unit="m"),
    Field("optimization.time_limit_s", "search time cap", unit="s"),
    Field("vehicle.home_enu_m", "home (shift-click the map)", "vec3", "m"),
    Field("vehicle.speed_m_s", "speed", unit="m/s"),
    Field("vehicle.min_altitude_m", "min. altitude", unit="m"),
    Field("vehicle.max_altitude_m", "max. altitude", unit="m"),
    Field("vehicle.usable_flight_time_s", "usable flight time", unit="s"),
    Field("vehicle.max_mission_items", "max. mission items"),
)
# The dataclass of each form section: its fields' metadata hold the loader's ranges.
_SECTION_CLASS = {"target": C.TargetConfig, "requirements": C.Requirements,
                  "viewpoints": C.ViewpointConfig, "optimization": C.OptimizationConfig,
                  "vehicle": C.VehicleConfig}


def _range_of(key: str) -> tuple | None:
    """(lo, hi, lo_open, integer) the mission loader allows for ``key``, or None."""
    sec, name = key.split(".", 1)
    cls = _SECTION_CLASS.get(sec)
    if cls is None:
        return None
    for f in dataclasses.fields(cls):
        if f.metadata.get("key", f.name) == name and "range" in f.metadata:
            return f.metadata["range"]
    return None


def range_words(lo: float | None, hi: float | None, lo_open: bool = False,
                hi_open: bool = False) -> str:
    """A range in words: "from 0 to 0.99", "above 0 and at most 100", "at least 0.5"."""
    if lo is not None and hi is not None and not lo_open and not hi_open:
        return f"from {lo:g} to {hi:g}"
    parts = []
    if lo is not None:
        parts.append(f"{'above' if lo_open else 'at least'} {lo:g}")
    if hi is not None:
        parts.append(f"{'below' if hi_open else 'at most'} {hi:g}")
    return " and ".join(parts)


def _hint(f: Field) -> str:
    if f.kind == "vec3":
        return "x, y, z in metres (east, north, up)"
    if f.kind == "labels":
        return "label names, comma separated: " + ", ".join(
            n for k, n in sorted(L.NAMES.items()) if k != L.BUILDING)
    if f.kind == "table":
        lo = C.BUFFER_RANGE[0] if f.key == "viewpoints.buffers" else C.RESTRICTED_RANGE[0]
        return f"label = metres, comma separated; each at least {lo:g} m"
    r = _range_of(f.key)
    if r is None:
        return ""
    lo, hi, lo_open, integer = r
    return ("a whole number " if integer else "") + range_words(lo, hi, lo_open)


FIELDS = tuple(dataclasses.replace(f, hint=_hint(f)) for f in _FIELDS)
FIELD_KEYS = tuple(f.key for f in FIELDS)
_LABEL = {f.key: f.label.split(" (")[0] for f in FIELDS}


def mission_values(m: Mission) -> dict:
    """Every key of a loaded mission as TOML-ready values (label names, not ids)."""
    names = lambda ids: [L.name_of(i) for i in ids]          # noqa: E731
    table = lambda d: {L.name_of(k): float(v) for k, v in d.items()}   # noqa: E731
    c, r, v, a, o, h = (m.camera, m.requirements, m.viewpoints, m.airspace, m.optimization,
                        m.vehicle)
    scene = {"proxy": str(m.scene.proxy), "origin_lat_deg": m.scene.origin_lat_deg,
             "origin_lon_deg": m.scene.origin_lon_deg, "origin_alt_m": m.scene.origin_alt_m}
    if m.scene.ground_truth is not None:
        scene["ground_truth"] = str(m.scene.ground_truth)
    imp = getattr(m.scene, "proxy_import", None)
    if imp is not None:             # [scene.import], written as an inline table of [scene]
        scene["import"] = {k: ([str(x) for x in v] if isinstance(v, tuple) else
                               str(v) if isinstance(v, Path) else v)
                           for k, v in dataclasses.asdict(imp).items() if v is not None}
    return {
        "scene": scene,
        "target": {"seed_enu_m": list(m.target.seed_enu_m),
                   "surface_spacing_m": m.target.surface_spacing_m,
                   "seed_radius_m": m.target.seed_radius_m},
        "camera": {"sensor_width_mm": c.sensor_width_mm, "sensor_height_mm": c.sensor_height_mm,
                   "focal_length_mm": c.focal_length_mm, "image_width_px": c.image_width_px,
                   "image_height_px": c.image_height_px},
        "requirements": {"gsd_cm": r.gsd_cm, "views_per_point": r.views_per_point,
                         "alpha_min_deg": r.alpha_min_deg, "alpha_max_deg": r.alpha_max_deg,
                         "min_overlap": r.min_overlap},
        "viewpoints": {"grid_spacing_m": v.grid_spacing_m, "safety_buffer_m": v.safety_buffer_m,
                       "buffers": table(v.buffers), "look_at_k": v.look_at_k,
                       "box_margin_m": v.box_margin_m,
                       "min_ground_clearance_m": v.min_ground_clearance_m,
                       # Optional: absent means the largest buffer (planning.airspace.model).
                       **({} if v.survey_edge_buffer_m is None else
                          {"survey_edge_buffer_m": v.survey_edge_buffer_m})},
        "airspace": {"prohibited": names(a.prohibited), "restricted": table(a.restricted)},
        "optimization": {"lambda": o.lambda_, "max_length_m": o.max_length_m,
                         "time_limit_s": o.time_limit_s, "seed": o.seed},
        "vehicle": {"home_enu_m": list(h.home_enu_m), "speed_m_s": h.speed_m_s,
                    "min_altitude_m": h.min_altitude_m, "max_altitude_m": h.max_altitude_m,
                    "usable_flight_time_s": h.usable_flight_time_s,
                    "acceptance_radius_m": h.acceptance_radius_m, "hold_s": h.hold_s,
                    "max_mission_items": h.max_mission_items},
    }


def form_text(values: dict) -> dict[str, str]:
    """The form's text per field key, from mission values."""
    out = {}
    for f in FIELDS:
        sec, key = f.key.split(".")
        v = values[sec][key]
        if f.kind == "vec3" or f.kind == "labels":
            out[f.key] = ", ".join(_num_text(x) for x in v)
        elif f.kind == "table":
            out[f.key] = ", ".join(f"{k} = {_num_text(x)}" for k, x in v.items())
        else:
            out[f.key] = _num_text(v)
    return out


def _num_text(x) -> str:
    if isinstance(x, float) and x.is_integer() and abs(x) < 1e15:
        return f"{x:.1f}"
    return str(x)


_DECIMAL_COMMA = re.compile(r"^([+-]?)(\d+),(\d+)$")


def _decimal_comma(s: str) -> str:
    """"2,5" → "2.5"; "1,000" is left as typed (a thousands separator or a decimal comma:
    the loader refuses it and the operator retypes it)."""
    m = _DECIMAL_COMMA.match(s)
    if not m:
        return s
    sign, whole, frac = m.groups()
    if len(frac) == 3 and whole.lstrip("0"):
        return s
    return f"{sign}{whole}.{frac}"


def _scalar(text: str):
    """The page's text → int, float or (left as) the string, for the loader to judge; a
    decimal comma ("2,5") is a decimal point."""
    s = _decimal_comma(str(text).strip())
    for cast in (int, float):
        with contextlib.suppress(ValueError):
            return cast(s)
    return s


def parse_form(values: dict, form: dict[str, str]) -> dict:
    """Mission values with the form's fields applied (text parsed, not validated)."""
    out = {sec: dict(t) for sec, t in values.items()}
    for f in FIELDS:
        if f.key not in form:
            continue
        sec, key = f.key.split(".")
        text = str(form[f.key])
        parts = [p.strip() for p in text.split(",") if p.strip()]
        if f.kind == "vec3":
            v = [_scalar(p) for p in _vec3_parts(text, parts)]
        elif f.kind == "labels":
            v = parts
        elif f.kind == "table":
            v = {}
            name = None
            for p in parts:
                if "=" not in p and name is not None and p.isdigit():
                    v[name] = _scalar(f"{v[name]},{p}")     # "tree = 10,5": a decimal comma
                    continue
                name, _, metres = p.partition("=")
                name = name.strip()
                v[name] = _scalar(metres) if metres.strip() else ""
        else:
            v = _scalar(text)
        out[sec][key] = v
    return out


def _vec3_parts(text: str, parts: list[str]) -> list[str]:
    """The three components of an "x, y, z" text: split at the commas, or, where that does
    not give three, at ", " / ";" so that decimal commas ("16,5, -10, 0") stay inside."""
    if len(parts) == 3:
        return parts
    for sep in (";", ", "):
        alt = [p.strip() for p in text.split(sep) if p.strip()]
        if len(alt) == 3:
            return alt
    return parts


def plain_message(key: str | None, detail: str) -> str:
    """The mission loader's refusal of ``key`` in plain words, the key named second:
    "GSD must be a number above 0 and at most 100, e.g. 2.0 (requirements.gsd_cm)"."""
    if not key:
        return detail
    base = field_of(key)
    label = _LABEL.get(base, key)
    if base != key and key.startswith(base + "."):          # viewpoints.buffers.tree
        label += f" ({key[len(base) + 1:]})"
    r = _range_of(key) if key in FIELD_KEYS else None
    words = range_words(*r[:3]) if r else ""
    example = ""
    if r is not None:
        default = next(f.default for f in dataclasses.fields(_SECTION_CLASS[key.split(".")[0]])
                       if f.metadata.get("key", f.name) == key.split(".", 1)[1])
        example = f", e.g. {_num_text(default)}"
    m = re.match(r"^(.*?) (is not a number|is not an integer|is not finite|out of range)"
                 r"(?:; allowed (?:whole numbers )?(.*))?$", detail)
    if m:
        value, what, allowed = m.groups()
        rng = words or (allowed or "").replace(">=", "at least").replace("<=", "at most")\
            .replace(">", "above").replace("<", "below")
        kind = "a whole number" if "integer" in what or (r and r[3]) else "a number"
        if what == "out of range":
            text = f"{label} must be {rng}, not {value.strip(chr(39))}"
        else:
            text = f"{label} must be {kind} {rng}{example}".rstrip()
    elif detail.startswith("missing"):
        text = f"{label} is missing"
    else:
        text = f"{label}: {detail}"
    return f"{text} ({key})"


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if v != v else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v)                # a TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(str(k))} = {_toml_value(x)}"
                                for k, x in v.items()) + " }" if v else "{}"
    raise TypeError(f"cannot write {v!r} to TOML")


def toml_text(values: dict, folder: Path) -> str:
    """A mission TOML of ``values``; file paths relative to ``folder`` where they can be."""
    lines = ["# Written by `gcs app`; `gcs plan THIS_FILE --out DIR` plans the same mission.", ""]
    for sec, table in values.items():
        lines.append(f"[{sec}]")
        for k, v in table.items():
            if sec == "scene" and k in ("proxy", "ground_truth") and isinstance(v, str) and v:
                with contextlib.suppress(ValueError):
                    v = os.path.relpath(v, folder)
            lines.append(f"{k} = {_toml_value(v)}")
        lines.append("")
    return "\n".join(lines)


def field_of(key: str | None) -> str | None:
    """The form field an InputError's key belongs to (``viewpoints.buffers.tree`` → buffers)."""
    if not key:
        return None
    best = [f for f in FIELD_KEYS if key == f or key.startswith(f + ".")]
    return best[0] if best else key


def write_mission(values: dict, dest: Path) -> Mission:
    """Validate ``values`` with the mission loader and write them to ``dest`` atomically.

    Raises InputError (the loader's, naming ``dest`` and the key); then nothing is written."""
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(toml_text(values, dest.parent))
        try:
            load_mission(tmp)
        except InputError as exc:
            msg = str(exc).replace(str(Path(tmp).resolve()), str(dest)).replace(tmp, str(dest))
            err = InputError("x", key=exc.key)
            err.args, err.detail = (msg,), exc.detail
            raise err from None
        os.replace(tmp, dest)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    return load_mission(dest)


def check_name(name: str) -> str:
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise InputError(f"{name!r} is not allowed; use letters, digits, - _ . (at most 64)",
                         key="plan name")
    return name


class Site:
    """One site folder and the mission the form edits."""

    def __init__(self, arg: Path):
        arg = Path(arg).resolve()
        if arg.is_dir():
            self.root = arg
            path = arg / MISSION_NAME
            if not path.exists():
                tomls = sorted(arg.glob("*.toml"))
                if len(tomls) != 1:
                    raise InputError(f"no {MISSION_NAME} here (and not exactly one *.toml); "
                                     "open a mission file: gcs app MISSION.toml",
                                     source=str(arg))
                path = tomls[0]
        else:
            self.root, path = arg.parent, arg
        self.mission = load_mission(path)
        self.values = mission_values(self.mission)
        self.opened_from = path

    # -- paths ---------------------------------------------------------------------------------
    def file(self, rel: str) -> Path:
        """``rel`` inside the site folder, or InputError (never a path outside it)."""
        p = (self.root / rel).resolve()
        if p != self.root and self.root not in p.parents:
            raise InputError("outside the site folder", key=rel)
        return p

    @property
    def mission_path(self) -> Path:
        return self.root / MISSION_NAME

    @property
    def proxy_path(self) -> Path:
        return Path(self.values["scene"]["proxy"])

    def plan_dir(self, name: str) -> Path:
        return self.file(f"{PLANS}/{check_name(name)}")

    # -- mission -------------------------------------------------------------------------------
    def save(self, form: dict[str, str], dest: Path | None = None) -> Mission:
        """Validate the form and write it (default SITE/mission.toml); InputError otherwise."""
        values = parse_form(self.values, form)
        m = write_mission(values, dest or self.mission_path)
        if dest is None or dest == self.mission_path:
            self.mission, self.values = m, mission_values(m)
        return m

    def set_proxy(self, path: Path) -> Mission:
        """Point ``[scene] proxy`` of SITE/mission.toml at ``path`` (a proxy the app built),
        validated and written as :meth:`save` writes the form."""
        values = {sec: dict(t) for sec, t in self.values.items()}
        values["scene"]["proxy"] = str(path)
        m = write_mission(values, self.mission_path)
        self.mission, self.values = m, mission_values(m)
        return m

    def set_value(self, key: str, value) -> None:
        sec, k = key.split(".")
        self.values[sec][k] = value

    # -- plans ---------------------------------------------------------------------------------
    def plans(self) -> list[dict]:
        out = []
        for d in sorted((self.root / PLANS).glob("*/plan.json")):
            with contextlib.suppress(OSError, ValueError, KeyError):
                plan = json.loads(d.read_text())
                m = plan["metrics"]
                out.append({"name": d.parent.name, "planner": plan.get("planner"),
                            "lambda": plan.get("lambda"),
                            "path_length_m": m["path_length_m"], "images": m["images"],
                            "certainty": m.get("predicted", {}).get("certainty"),
                            "flight_time_s": m.get("flight_time_s"),
                            "baselines": m.get("baselines", {}),
                            "report": (d.parent / "report.png").exists(),
                            "photos": len(list((d.parent / "photos").glob("*.jpg"))),
                            "mtime": d.stat().st_mtime})
        return out

    def new_plan_name(self, planner: str, lambda_: float) -> str:
        base = f"{planner}-l{lambda_:g}" if planner == "global" else planner
        base = re.sub(r"[^A-Za-z0-9_.-]", "_", base)
        name, k = base, 2
        while (self.root / PLANS / name).exists():
            name, k = f"{base}-{k}", k + 1
        return name

    @property
    def selected(self) -> str | None:
        with contextlib.suppress(OSError, ValueError):
            name = json.loads((self.root / STATE_NAME).read_text()).get("selected_plan")
            if name and (self.root / PLANS / name / "plan.json").exists():
                return name
        return None

    def select(self, name: str) -> None:
        if not (self.plan_dir(name) / "plan.json").exists():
            raise InputError("no such plan", key=name)
        write_json(self.root / STATE_NAME, {"selected_plan": name})
