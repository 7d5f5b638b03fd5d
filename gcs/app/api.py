"""The app's HTTP API: one description of every request body, and the one way bad input ends.

Each POST route's body is a pydantic model below (:data:`ENDPOINTS`): strict JSON types (a
number is not a string, ``true`` is not ``1``), extra keys refused, floats finite, ranges and
allowed values in the field. :func:`read` parses and validates a request's body against its
route's model in one step; ``GET /api/schema`` publishes the models as JSON Schema
(:func:`schema`), so a script or a tablet can drive the app from the same description.

Bad input ends in one JSON error body, as the command line ends in one line (``gcs.cli.output``):
``{"error": one line naming the field and what is allowed, "message": the same in plain words
for the operator (the field named second), "field": ..., "allowed": ...}``,
status 400 (404 for a plan or file name that does not exist or leaves the site folder).
:func:`validation_error` writes it for a model's refusal: the field's own schema says what is
allowed, so the message and the check cannot disagree. The mission form's texts are checked by
the mission loader itself (``gcs/app/site.py``); its InputError names the form key.
"""

from __future__ import annotations

import functools
import json
import math
from typing import Annotated, Literal

from aiohttp import web
from pydantic import (AfterValidator, BaseModel, ConfigDict, Field, StrictBool, StrictStr,
                      ValidationError)

from planning.errors import InputError

from ..errors import LinkError
from ..link import check_url
from .site import FIELD_KEYS, FIELDS, NAME_RE, range_words

# The planners ``gcs plan --planner`` knows (planning.pipeline.PLANNERS, which plan_mission
# checks again). Not imported: planning.pipeline pulls in open3d and plotly (~900 modules, ~1 s),
# and the app's own process never plans; tests/gcs/app/test_api.py holds the two equal.
PLANNERS = ("global", "nbv", "random", "circle")
# A click, a 3D pick: local ENU metres. The app's sites are a few hundred metres across; the
# bound refuses a typo or an overflow, not any place on a site.
ENU_LIMIT_M = 100_000.0
# One form field's text ("tree = 10, car = 5, ..." is the longest kind).
FORM_TEXT_MAX = 1000
# Exploration options: the planner's own ranges (planning/plan/exploration.py survey_grid:
# 0 <= overlap < 0.95, altitude > 0, half size > 0), and upper bounds no survey of a site needs
# (1 km altitude; 1 km half side: a 2 km square). The grid's photo count against the flight
# time (a low altitude over a large square) is the planner's to refuse: it needs the camera.
OVERLAP = dict(ge=0.0, lt=0.95)
EXPLORE_ALTITUDE_MAX_M = 1000.0
EXPLORE_HALF_SIZE_MAX_M = 1000.0
# The proxy's height-field cell: `gcs proxy --cell`'s range.
CELL_MIN_M, CELL_MAX_M = 0.05, 10.0


class UnknownName(InputError):
    """A plan or file name that is not in the site folder (or would leave it): 404."""


class Busy(LinkError):
    """The request waits for a job (a plan, a proxy build) or a vehicle operation: 409."""


class Body(BaseModel):
    """Strict JSON: exact types, no extra keys, finite numbers."""
    model_config = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False, frozen=True)


EnuM = Annotated[float, Field(ge=-ENU_LIMIT_M, le=ENU_LIMIT_M)]
FormKey = Literal[FIELD_KEYS]
FormText = Annotated[StrictStr, Field(max_length=FORM_TEXT_MAX)]
Form = Annotated[dict[FormKey, FormText], Field(
    description="the mission form: text per mission key, as typed into the page's fields; "
                "GET /api/state lists the fields and their texts; keys left out keep their "
                "value; the mission loader checks the texts and names the key it refuses")]
PlanName = Annotated[StrictStr, Field(
    description=f"the name of a plan's folder in SITE/plans, as GET /api/state lists them; "
                f"pattern {NAME_RE.pattern}")]


def _vehicle_url(url: str | None) -> str | None:
    if not url:
        return None                             # the app's --vehicle URL
    try:
        return check_url(url)
    except LinkError as exc:
        raise ValueError(str(exc)) from None


class Empty(Body):
    """No body, or ``{}``."""


class Target(Body):
    """A click on the map (x, y: the proxy's top there is the seed) or a pick in 3D (x, y, z:
    that point is the seed); the target is extracted around it."""
    x: EnuM = Field(description="east of the site origin, m")
    y: EnuM = Field(description="north of the site origin, m")
    z: EnuM | None = Field(None, description="up, m (a pick in 3D); null: the top at x, y")


class Mission(Body):
    """Validate the form and save it as SITE/mission.toml."""
    form: Form


class Plan(Body):
    """Save the form and plan it (one plan at a time; 409 while one runs)."""
    form: Form
    planner: Literal[PLANNERS] = Field("global", description="as gcs plan --planner")


class ExploreOptions(Body):
    """The options of gcs explore-plan; null or left out: its default."""
    altitude_m: Annotated[float, Field(gt=0.0, le=EXPLORE_ALTITUDE_MAX_M)] | None = Field(
        None, description="survey height above ground, m; default 70, or the vehicle ceiling "
                          "when lower")
    front_overlap: Annotated[float, Field(**OVERLAP)] = Field(0.8, description="along track")
    side_overlap: Annotated[float, Field(**OVERLAP)] = Field(0.7, description="across track")
    half_size_m: Annotated[float, Field(gt=0.0, le=EXPLORE_HALF_SIZE_MAX_M)] | None = Field(
        None, description="half side of the surveyed square around the target seed, m; "
                          "default: the area the planner will fly near")


class ExplorePlan(Body):
    """Save the form and plan the exploration survey into SITE/plans/explore[-N]/."""
    form: Form
    options: ExploreOptions = ExploreOptions()


class Proxy(Body):
    """``gcs proxy`` on the photos downloaded for plan ``name``."""
    name: PlanName
    labels_from_render: StrictBool = Field(
        False, description="labels from the simulator's rendered label images, not the "
                           "segmentation network")
    cell_m: Annotated[float, Field(ge=CELL_MIN_M, le=CELL_MAX_M)] = Field(
        0.5, description="height-field grid spacing, m, as gcs proxy --cell")


class Select(Body):
    """Select plan ``name`` for flight."""
    name: PlanName


class Connect(Body):
    """Connect to the vehicle."""
    url: Annotated[StrictStr | None, AfterValidator(_vehicle_url)] = Field(
        None, description="MAVSDK connection URL (udpin://0.0.0.0:14540, udpout://HOST:PORT, "
                          "tcpout://HOST:PORT, serial:///dev/ttyUSB0:57600); empty or null: "
                          "the app's --vehicle URL")


class Fly(Body):
    """Upload or fly the selected plan."""
    accept_unchecked: StrictBool = Field(
        False, description="fly an exploration survey the app could not check against a "
                           "proxy (there is none yet): the operator confirmed the airspace "
                           "over it is clear")
    refly_missed: StrictBool = Field(
        False, description="fly only the captures whose photo the camera never confirmed "
                           "(the plan's flight log; `gcs fly --refly-missed`)")


# Every POST route and its body: read() validates with these, /api/schema publishes them.
ENDPOINTS: dict[str, type[Body]] = {
    "POST /api/target": Target,
    "POST /api/mission": Mission,
    "POST /api/plan": Plan,
    "POST /api/plan/cancel": Empty,
    "POST /api/explore/plan": ExplorePlan,
    "POST /api/explore/proxy": Proxy,
    "POST /api/select": Select,
    "POST /api/vehicle/connect": Connect,
    "POST /api/vehicle/disconnect": Empty,
    "POST /api/vehicle/upload": Fly,
    "POST /api/vehicle/fly": Fly,
    "POST /api/vehicle/download": Empty,
    **{f"POST /api/vehicle/{a}": Empty for a in ("hold", "resume", "rtl", "land")},
}


async def read(request: web.Request) -> Body:
    """The request's body, validated by its route's model (no body reads as ``{}``).

    Raises ValidationError (→ :func:`validation_error`), HTTPNotFound for a route without a
    model, HTTPRequestEntityTooLarge past the app's client_max_size."""
    model = ENDPOINTS.get(f"{request.method} {request.path}")
    if model is None:
        raise web.HTTPNotFound()
    raw = await request.read()
    return model.model_validate_json(raw if raw.strip() else b"{}")


def schema() -> dict:
    """What GET /api/schema answers: every POST route's body as JSON Schema, and the errors."""
    return {
        "endpoints": {route: {"summary": " ".join(model.__doc__.split()),
                              "body": model.model_json_schema()}
                      for route, model in ENDPOINTS.items()},
        "errors": {
            "body": {"error": "one line: the field and what is allowed",
                     "message": "the same for the operator: plain words, the field named "
                                "second in brackets (GSD must be a number above 0 and at "
                                "most 100, e.g. 2.0 (requirements.gsd_cm))",
                     "field": "the body key (options.altitude_m), or the form key the mission "
                              "loader names (requirements.gsd_cm); absent when the whole body "
                              "is wrong", "allowed": "what the field takes (model errors)"},
            "400": "bad input: malformed JSON, a missing or unknown key, a wrong type, a "
                   "non-finite number, a value out of range, a value the mission loader or "
                   "the vehicle link refuses",
            "403": "no token (the app was started with --host)",
            "404": "a plan or file name not in the site folder, or one that would leave it",
            "409": "a plan or proxy job is running (or, for exploration and select, a vehicle "
                   "operation): wait for it or cancel it",
            "413": "a body over 1 MiB",
            "500": "a bug of the app (logged with its traceback)"},
    }


# ------------------------------------------------------------------------------ error bodies
def validation_error(exc: ValidationError) -> dict:
    """The error body for a model's refusal: its first error, the field named (the form's key
    for a form text) and what the field allows, from the model's own JSON Schema."""
    err = exc.errors(include_url=False)[0]
    loc = [str(p) for p in err["loc"]]
    kind, value = err["type"], err.get("input")
    model = _model_schema(exc.title)
    if kind == "json_invalid":
        line = (f"the body is not JSON ({err['ctx']['error']}); send a JSON object "
                "(GET /api/schema)")
        return {"error": line, "message": line}
    if not loc:
        keys = ", ".join(model.get("properties", {})) or "none"
        line = f"the body must be a JSON object, not {_shown(value)}; keys: {keys}"
        return {"error": line, "message": line,
                "allowed": f"an object with keys {keys}" if keys != "none" else "{}"}
    if loc[-1] == "[key]":                          # a dict's key (the form's)
        loc = loc[:-1]
        keys = _at(model, loc[:-1]).get("propertyNames", {}).get("enum", [])
        return _body(loc, "unknown key", "keys " + ", ".join(keys))
    if kind == "extra_forbidden":
        keys = ", ".join(_at(model, loc[:-1]).get("properties", {}))
        return _body(loc, "unknown key", f"keys {keys}" if keys else "no keys (send {} or "
                                                                    "no body)")
    here = _at(model, loc)
    allowed = _allowed(here)
    what = {"missing": "missing",
            "finite_number": f"{_shown(value)} is not a finite number",
            "value_error": str(err.get("ctx", {}).get("error", err["msg"])),
            "literal_error": f"{_shown(value)} is not allowed",
            "string_too_long": f"text of {len(value) if isinstance(value, str) else '?'} "
                               "characters is too long"}.get(kind)
    if what is None and kind.endswith("_type"):
        what = f"{_shown(value)} is not {_a(here)}"
    if what is None and kind in ("greater_than", "greater_than_equal", "less_than",
                                 "less_than_equal"):
        what = f"{_shown(value)} is out of range"
    if what is None:
        what = f"{_shown(value)}: {err['msg']}"
    if kind == "value_error":                       # the checker's own message says it all
        allowed = None
    field = loc[1] if loc[0] == "form" and len(loc) > 1 else ".".join(loc)
    label, words = label_of(field), _schema_range(here)
    plain = None
    if kind in ("finite_number", "greater_than", "greater_than_equal", "less_than",
                "less_than_equal") and words:
        plain = f"{label} must be a number {words}, not {_shown(value)}"
    elif kind.endswith("_type"):
        plain = f"{label} must be {_a(here)}" + (f" {words}" if words else "")
    elif kind == "literal_error":
        plain = f"{label} must be one of " + ", ".join(str(v) for v in here.get("enum", []))
    elif kind == "missing":
        plain = f"{label} is missing"
    elif kind == "value_error":
        plain = f"{label}: {what}"
    return _body(loc, what, allowed, plain)


def _body(loc: list[str], what: str, allowed: str | None, plain: str | None = None) -> dict:
    # A form text is named by its mission key, as the mission loader names it (the page shows
    # both beside that field); anything else by its path in the body.
    field = loc[1] if loc[0] == "form" and len(loc) > 1 else ".".join(loc)
    line = f"{field}: {what}" + (f"; allowed: {allowed}" if allowed else "")
    out = {"error": line, "field": field,
           "message": f"{plain or (label_of(field) + ': ' + what)} ({field})"}
    if allowed:
        out["allowed"] = allowed
    return out


# What the operator calls the body's fields (the page's own words for its controls).
LABELS = {"options.altitude_m": "survey altitude", "options.half_size_m": "survey half size",
          "options.front_overlap": "front overlap", "options.side_overlap": "side overlap",
          "cell_m": "proxy cell", "url": "vehicle URL", "name": "plan", "planner": "planner",
          "labels_from_render": "labels", "x": "east", "y": "north", "z": "up"}


def label_of(field: str) -> str:
    for f in FIELDS:
        if f.key == field:
            return f.label.split(" (")[0]
    return LABELS.get(field, field)


def _schema_range(s: dict) -> str:
    """A schema fragment's bounds in words: "from 0 to below 0.95", "above 0 and at most
    1000" (the branch of ``X | None`` that has them)."""
    for b in s.get("anyOf", [s]):
        lo = b.get("minimum", b.get("exclusiveMinimum"))
        hi = b.get("maximum", b.get("exclusiveMaximum"))
        if lo is not None or hi is not None:
            words = range_words(lo, hi, "exclusiveMinimum" in b, "exclusiveMaximum" in b)
            if lo is not None and hi is not None and "exclusiveMinimum" not in b \
                    and "exclusiveMaximum" in b:
                words = f"from {lo:g} to below {hi:g}"
            return words
    return ""


def hints() -> dict[str, str]:
    """field → its allowed range in words, for the page's controls that send body fields
    (the exploration options, the proxy cell): from the models' own JSON Schema."""
    out = {}
    for route, model in ENDPOINTS.items():
        sch = model.model_json_schema()
        for name in sch.get("properties", {}):
            here = _at(sch, [name])
            if here.get("type") == "object" or "properties" in here:
                for sub in here.get("properties", {}):
                    words = _schema_range(_at(sch, [name, sub]))
                    if words:
                        out[f"{name}.{sub}"] = words
            else:
                words = _schema_range(here)
                if words and name not in ("x", "y", "z"):
                    out[name] = words
    return out


def _shown(value) -> str:
    """A refused value as JSON writes it (null, true, "text"), shortened to one short line."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    try:
        text = json.dumps(value, ensure_ascii=False)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


@functools.cache
def _model_schema(title: str) -> dict:
    for model in ENDPOINTS.values():
        if model.__name__ == title:
            return model.model_json_schema()
    return {}


def _at(schema: dict, loc: list[str]) -> dict:
    """The JSON Schema of the value at ``loc`` in a model's ``schema`` ($refs followed)."""
    defs = schema.get("$defs", {})

    def deref(s: dict) -> dict:
        while "$ref" in s:
            s = {**defs[s["$ref"].rsplit("/", 1)[1]], **{k: v for k, v in s.items()
                                                         if k != "$ref"}}
        return s
    s = deref(schema)
    for part in loc:
        s = deref(s)
        if "anyOf" in s:                            # X | None: the object branch
            s = next((deref(b) for b in s["anyOf"] if deref(b).get("type") == "object"), s)
        props = s.get("properties", {})
        s = props.get(part) if part in props else s.get("additionalProperties", {})
        s = deref(s or {})
    return s


def _a(s: dict) -> str:
    """'a number', 'text', 'an object', ... for a schema's type."""
    if "anyOf" in s:
        return " or ".join(dict.fromkeys(_a(b) for b in s["anyOf"]))
    return {"number": "a number", "integer": "an integer", "string": "text",
            "boolean": "true or false", "null": "null", "object": "an object",
            "array": "a list"}.get(s.get("type"), "a valid value")


def _allowed(s: dict) -> str | None:
    """What a JSON Schema fragment allows, in words: 'a number >= 0.05 and <= 10 (height-field
    grid spacing, m ...)', 'one of global, nbv, random, circle', 'null or ...'."""
    if not s:
        return None
    if "anyOf" in s:
        text = " or ".join(_allowed({k: v for k, v in b.items()}) or "" for b in s["anyOf"])
    elif "enum" in s:
        text = "one of " + ", ".join(str(v) for v in s["enum"])
    else:
        bounds = [f"{op} {_num(s[k])}" for k, op in (
            ("minimum", ">="), ("exclusiveMinimum", ">"), ("maximum", "<="),
            ("exclusiveMaximum", "<")) if k in s]
        text = _a(s) + (" " + " and ".join(bounds) if bounds else "")
        if "maxLength" in s:
            text += f" of at most {s['maxLength']} characters"
        if s.get("type") == "object" and s.get("properties"):
            text += " with keys " + ", ".join(s["properties"])
    if s.get("description"):
        text += f" ({s['description']})"
    return text


def _num(v: float) -> str:
    return f"{v:g}"
