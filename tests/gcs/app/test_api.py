"""The app's HTTP API against bad input (issue 29), in the style of tests/e2e/fuzz/test_fuzz.py.

One real app (:class:`gcs.app.server.App`: its process pool, meshcat server and site load) on a
copy of ``missions/`` with a small plan in ``SITE/plans/orbit`` (tests/view_fixtures.py, with
one photo), served in this process by aiohttp's TestServer in an event loop of its own thread.

Broken requests are derived from one valid request per endpoint (:data:`VALID`, one for every
route of ``gcs.app.api.ENDPOINTS``): malformed JSON, a body that is not an object, an unknown,
missing or mistyped key, a non-finite or out-of-range number, a value that is not allowed, a
form text the mission loader refuses, a plan or file name that does not exist or leaves the
site folder, a body over the size limit, wrong methods and routes. Each must get its status
(400; 404 for names; 405, 413), a JSON error body whose one line names the field and what is
allowed, and no case may change the site folder (byte for byte, modes included); none may get
a 500, and the app still serves the page afterwards. The bodies the models refuse are refused
by the JSON Schema that ``GET /api/schema`` publishes too, and the valid ones pass it.

With a token (as ``gcs app --host`` runs), every route, the two websockets included, refuses a
request without it. Valid requests keep their answers (the plan and proxy jobs are accepted,
then cancelled).
"""

from __future__ import annotations

import asyncio
import copy
import json
import logging
import secrets
import shutil
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import aiohttp
import jsonschema
import pytest
from aiohttp.test_utils import TestServer
from yarl import URL

from fuzz_cases import tree_state
from gcs.app import api
from gcs.app.server import App, make_app
from gcs.app.site import Site, form_text

ROOT = Path(__file__).resolve().parents[3]
PLAN = "orbit"
FAR = 1e6                       # beyond api.ENU_LIMIT_M: refused by the models


# --------------------------------------------------------------------------------- the app
class Served:
    """The app in an event loop of its own thread; :meth:`call` runs a coroutine there."""

    def __init__(self, site_arg: Path):
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()
        self.core = App(Site(site_arg), token=None)

        async def start():
            server = TestServer(make_app(self.core), host="127.0.0.1")
            await server.start_server()
            return server, aiohttp.ClientSession()
        self.server, self.http = self.call(start())

    def call(self, coro, timeout: float = 120.0):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def url(self, path: str) -> URL:
        return URL(str(self.server.make_url("")).rstrip("/") + path, encoded=True)

    async def send(self, method: str, path: str, body: bytes | None = None,
                   headers: dict | None = None) -> tuple[int, str, str]:
        """(status, content type, text) of one request; ``path`` is sent as written."""
        async with self.http.request(method, self.url(path), data=body,
                                     headers=headers or {}) as r:
            return r.status, r.content_type, (await r.read()).decode(errors="replace")

    def request(self, method: str, path: str, body=None, headers=None) -> tuple[int, object]:
        """One request with a JSON ``body`` (None: no body); (status, JSON answer or text)."""
        raw = None if body is None else json.dumps(body).encode()
        status, ctype, text = self.call(self.send(method, path, raw, headers))
        return status, json.loads(text) if ctype == "application/json" else text

    def close(self) -> None:
        async def stop():
            await self.http.close()
            await self.server.close()
        try:
            self.call(stop())
        finally:
            self.loop.call_soon_threadsafe(self.loop.stop)
            self.thread.join(30)


def _wait(pred, timeout_s: float, what: str) -> None:
    t0 = time.monotonic()
    while not pred():
        assert time.monotonic() - t0 < timeout_s, f"{what}: not within {timeout_s:.0f} s"
        time.sleep(0.05)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """A copy of missions/ (the House: its proxy, a target on it) with plan ``orbit`` and one
    downloaded photo."""
    from view_fixtures import make_plan_dir

    d = tmp_path_factory.mktemp("app_api") / "missions"
    shutil.copytree(ROOT / "missions", d)
    make_plan_dir(d / "plans" / PLAN, baselines=False, n_views=6)
    (d / "plans" / PLAN / "photos").mkdir()
    (d / "plans" / PLAN / "photos" / "IMG_0001.jpg").write_bytes(b"\xff\xd8\xff\xd9")
    return d


@pytest.fixture(scope="module")
def served(site):
    s = Served(site / "house.toml")
    try:
        # The site loads as the page finds it: the map raster, the seed's target extracted.
        _wait(lambda: s.core.raster is not None and s.core.target is not None, 120,
              "the site did not load")
        yield s
    finally:
        s.close()


def valid_bodies(form: dict[str, str]) -> dict[str, dict]:
    """One valid body per POST route (what the page sends)."""
    return {
        "POST /api/target": {"x": 0.0, "y": 0.0, "z": 11.9},
        "POST /api/mission": {"form": form},
        "POST /api/plan": {"form": form, "planner": "global"},
        "POST /api/plan/cancel": {},
        "POST /api/explore/plan": {"form": form, "options": {
            "altitude_m": 60.0, "front_overlap": 0.8, "side_overlap": 0.7,
            "half_size_m": 15.0}},
        "POST /api/explore/proxy": {"name": PLAN, "labels_from_render": False, "cell_m": 0.5},
        "POST /api/select": {"name": PLAN},
        "POST /api/vehicle/connect": {"url": "udpin://0.0.0.0:14540"},
        "POST /api/vehicle/disconnect": {},
        "POST /api/vehicle/upload": {"accept_unchecked": False},
        "POST /api/vehicle/fly": {"accept_unchecked": True},
        "POST /api/vehicle/download": {},
        **{f"POST /api/vehicle/{a}": {} for a in ("hold", "resume", "rtl", "land")},
    }


# ------------------------------------------------------------------------------- the cases
@dataclass(frozen=True)
class Req:
    """One broken request and what its answer must be.

    ``field``: the answer's ``field`` (also named in its line); ``expect``: substrings of the
    line (case-insensitive); ``allowed``: the line says what is allowed; ``schema``: the route
    whose published JSON Schema must refuse the body too."""
    family: str
    name: str
    method: str
    path: str
    body: bytes | None
    status: tuple[int, ...]
    field: str | None = None
    expect: tuple[str, ...] = ()
    allowed: bool = False
    schema: str | None = None

    @property
    def id(self) -> str:
        return f"{self.family} {self.method} {self.path}: {self.name}"


# Keys a body cannot leave out; the rest have defaults.
REQUIRED = {"POST /api/target": ("x", "y"), "POST /api/mission": ("form",),
            "POST /api/plan": ("form",), "POST /api/explore/plan": ("form",),
            "POST /api/explore/proxy": ("name",), "POST /api/select": ("name",)}
NULLABLE = {"z", "options.altitude_m", "options.half_size_m", "url"}
OUT_OF_RANGE = {
    "x": (FAR, -FAR), "y": (FAR,), "z": (-FAR,),
    "options.altitude_m": (0.0, -60.0, 5000.0), "options.half_size_m": (0.0, -1.0, 1e5),
    "options.front_overlap": (-0.1, 0.95, 2.0), "options.side_overlap": (-1e-9, 1.0),
    "cell_m": (0.0, 0.01, 10.5, 1e9),
}
NOT_ALLOWED = {"planner": ("bogus", "GLOBAL", "")}
BAD_URLS = ("x", "http://example.com", "udp://host", "udpout://host", "udpin://0.0.0.0:0",
            "tcpout://:5760", "serial:")
BAD_NAMES = ("no-such-plan", "../orbit", "../../etc/passwd", "/etc/passwd", ".hidden", "",
             "a/b", "orbit/../../x", "x" * 65, "plans", "orbit\u0000")
# Form texts the mission loader refuses (the key it names is the field).
LOADER_BAD = (("requirements.gsd_cm", "abc"), ("requirements.gsd_cm", "-1"),
              ("requirements.gsd_cm", "nan"), ("requirements.gsd_cm", "1e999"),
              ("requirements.min_overlap", "1.5"), ("vehicle.home_enu_m", "1, 2"),
              ("target.seed_enu_m", "a, b, c"), ("viewpoints.buffers", "tree = -1"),
              ("airspace.prohibited", "trees"), ("vehicle.speed_m_s", "0"),
              ("optimization.lambda", "inf"), ("vehicle.max_altitude_m", ""))
RAW = "\x00raw:"                 # a value written into the JSON text as it stands


def _dump(body) -> bytes:
    text = json.dumps(body)
    # A raw JSON literal the json module cannot write (1e400 overflows, NaN is written as is).
    return text.replace(f'"{json.dumps(RAW)[1:-1]}1e400"', "1e400").encode()


def _leaves(body: dict, prefix: str = ""):
    """(path, value) of every key, objects included (the form's texts are its own family)."""
    for k, v in body.items():
        path = prefix + k
        yield path, v
        if isinstance(v, dict) and k != "form":
            yield from _leaves(v, path + ".")


def _with(body: dict, path: str, value=None, drop: bool = False) -> dict:
    out = copy.deepcopy(body)
    *parents, last = path.split(".") if not path.startswith("form.") else ["form", path[5:]]
    d = out
    for p in parents:
        d = d[p]
    if drop:
        del d[last]
    else:
        d[last] = value
    return out


def _wrong_types(value, nullable: bool) -> list:
    if isinstance(value, bool):
        bad = [1, "true", [], {}]
    elif isinstance(value, float):
        bad = [str(value), True, [], {"v": value}]
    elif isinstance(value, str):
        bad = [1, True, [value], {}]
    else:                                           # an object
        bad = [[], "x", 1]
    return bad if nullable else bad + [None]


def build_cases(valid: dict[str, dict]) -> list[Req]:
    cases: list[Req] = []

    def add(family, name, route, body, status, **kw):
        method, path = route.split(" ", 1)
        cases.append(Req(family, name, method, path, body, status, **kw))

    for route, body in valid.items():
        text = json.dumps(body)
        # -- malformed JSON
        malformed = {"not-json": b"{bad", "truncated": text[:max(1, len(text) // 2)].encode(),
                     "trailing": (text + " x").encode(), "unclosed": b"[",
                     "single-quotes": text.replace('"', "'").encode(),
                     "not-utf8": b"\xff\xfe{}", "lone-surrogate": b'{"\\ud800": 1}',
                     "js-undefined": b"undefined", "bom": b"\xef\xbb\xbf" + text.encode(),
                     "deep": b"[" * 100_000 + b"]" * 100_000,
                     "comment": b"{} // nothing"}
        for name, raw in malformed.items():
            if raw != text.encode():
                add("malformed", name, route, raw, (400,), expect=("not json",))
        # -- not an object
        for name, v in (("list", [body]), ("string", "body"), ("number", 1), ("null", None),
                        ("true", True)):
            add("not-object", name, route, _dump(v), (400,),
                expect=("must be a json object",), schema=route)
        add("not-object", "NaN", route, b"NaN", (400,), expect=("must be a json object",))
        # -- unknown keys
        add("unknown-key", "top", route, _dump({**body, "bogus": 1}), (400,), field="bogus",
            expect=("unknown key",), allowed=True, schema=route)
        for path, v in _leaves(body):
            nullable = path in NULLABLE
            if path in REQUIRED.get(route, ()):
                add("missing", path, route, _dump(_with(body, path, drop=True)), (400,),
                    field=path, expect=("missing",), allowed=True, schema=route)
            if isinstance(v, dict) and path != "form":
                add("unknown-key", path, route, _dump(_with(body, path + ".bogus", 1)),
                    (400,), field=path + ".bogus", expect=("unknown key",), allowed=True,
                    schema=route)
            for bad in _wrong_types(v, nullable):
                add("wrong-type", f"{path}={json.dumps(bad)}", route,
                    _dump(_with(body, path, bad)), (400,), field=path, expect=("is not",),
                    allowed=True, schema=route)
            if isinstance(v, float) and not isinstance(v, bool):
                for bad in (float("nan"), float("inf"), float("-inf"), RAW + "1e400",
                            10 ** 400):
                    add("non-finite", f"{path}={bad!r}", route, _dump(_with(body, path, bad)),
                        (400,), field=path, expect=("not a finite number",), allowed=True)
            for bad in OUT_OF_RANGE.get(path, ()):
                add("out-of-range", f"{path}={bad!r}", route, _dump(_with(body, path, bad)),
                    (400,), field=path, expect=("out of range",), allowed=True, schema=route)
            for bad in NOT_ALLOWED.get(path, ()):
                add("not-allowed", f"{path}={bad!r}", route, _dump(_with(body, path, bad)),
                    (400,), field=path, expect=("not allowed", "global, nbv"), allowed=True,
                    schema=route)
            if path == "name":
                for bad in BAD_NAMES:
                    add("name", repr(bad), route, _dump(_with(body, path, bad)), (404,),
                        field="name", expect=("no plan",))
            if path == "url":
                for bad in BAD_URLS:
                    add("url", bad, route, _dump(_with(body, path, bad)), (400,), field="url",
                        expect=("url", "udpin://"))
        # -- the mission form
        if "form" in body:
            form = body["form"]
            add("form", "unknown form key", route,
                _dump(_with(body, "form.requirements.bogus", "1")), (400,),
                field="requirements.bogus", expect=("unknown key", "requirements.gsd_cm"),
                allowed=True, schema=route)
            for bad in (2.0, None, ["2.0"], {}):
                add("form", f"gsd={json.dumps(bad)}", route,
                    _dump(_with(body, "form.requirements.gsd_cm", bad)), (400,),
                    field="requirements.gsd_cm", expect=("is not text",), allowed=True,
                    schema=route)
            add("form", "text too long", route,
                _dump(_with(body, "form.requirements.gsd_cm", "1" * 5000)), (400,),
                field="requirements.gsd_cm", expect=("too long",), allowed=True, schema=route)
            for key, text in LOADER_BAD:
                assert key in form
                add("loader", f"{key}={text!r}", route, _dump(_with(body, "form." + key, text)),
                    (400,), field=key, expect=(key,))
        # -- too large (the app's client_max_size is 1 MiB)
        add("size", "2 MiB", route, b'{"x": "' + b"a" * (2 << 20) + b'"}', (413,),
            expect=("body size",))

    # -- explore: the planner refuses after the form was saved; mission.toml is put back
    explore = valid["POST /api/explore/plan"]
    above = _with(_with(explore, "options.altitude_m", 500.0), "form.requirements.gsd_cm",
                  "2.5")
    add("planner", "above the ceiling, form changed", "POST /api/explore/plan", _dump(above),
        (400,), expect=("ceiling", "vehicle.max_altitude_m"))
    # -- routes, methods and paths
    for name in BAD_NAMES[:2] + ("%2e%2e", "..%2F..%2Fetc", ".hidden", "x" * 65, "plans%00"):
        add("path", f"plans/{name}", "GET /api/plans/" + name, None, (404,))
    for rel in ("%2e%2e/%2e%2e/etc/passwd", "..%2F..%2Fetc%2Fpasswd", "plans/../../x",
                "plans/orbit/photos/IMG_9999.jpg", "plans/orbit/photos", "/etc/passwd",
                "%00", "plans/orbit/photos/%2e%2e/%2e%2e/%2e%2e/%2e%2e/etc/passwd"):
        add("path", f"site/{rel}", "GET /site/" + rel, None, (404,))
    for rel in ("%2e%2e/server.py", "..%2Fserver.py", "%2e%2e/%2e%2e/site.py"):
        add("path", f"static/{rel}", "GET /static/" + rel, None, (403, 404))
    for route in ("POST /api/vehicle/bogus", "POST /api/vehicle/", "POST /api/nothing",
                  "POST /api/plan/x"):
        add("route", route, route, b"{}", (404,))
    for route in ("GET /api/target", "PUT /api/plan", "DELETE /api/plans/orbit",
                  "POST /api/state", "GET /api/vehicle/connect"):
        add("method", route, route, b"{}" if route[0] != "G" else None, (405,))
    for route in ("GET /ws", "GET /view3d/ws"):                 # no websocket upgrade
        add("socket", route, route, None, (400,))
    return cases


# ------------------------------------------------------------------------------ the checks
def _problems(req: Req, status: int, ctype: str, text: str, schemas: dict) -> list[str]:
    out = []
    if status not in req.status:
        out.append(f"status {status}, not {req.status}")
    if not req.path.startswith(("/api/", "/site/")):
        return out
    if ctype != "application/json":
        return out + [f"content type {ctype}"]
    body = json.loads(text)
    line = body.get("error")
    if not isinstance(line, str) or not line.strip() or "\n" in line:
        return out + [f"no one-line error: {text[:200]}"]
    # The operator's line (issue 27): plain words, the key named second, in brackets.
    message = body.get("message")
    if not isinstance(message, str) or not message.strip() or "\n" in message:
        out.append(f"no one-line message: {text[:200]}")
    if req.field is not None:
        if body.get("field") != req.field:
            out.append(f"field {body.get('field')!r}, not {req.field!r}")
        if req.field not in line:
            out.append(f"the line does not name {req.field!r}")
        if isinstance(message, str) and f"({req.field}" not in message:
            out.append(f"the message does not name {req.field!r} second: {message!r}")
    missing = [e for e in req.expect if e.lower() not in line.lower()]
    if missing:
        out.append(f"the line does not say {missing}")
    if req.allowed and ("allowed" not in line or not body.get("allowed")):
        out.append("the answer does not say what is allowed")
    if req.schema is not None:
        doc = json.loads(req.body)
        if jsonschema.Draft202012Validator(schemas[req.schema]).is_valid(doc):
            out.append("the published JSON Schema accepts the body")
    return out


async def _run_all(served: Served, cases: list[Req]) -> list[tuple[int, str, str]]:
    return [await served.send(c.method, c.path, c.body) for c in cases]


def test_broken_requests_get_one_clear_error_and_change_nothing(served, site):
    t0 = time.perf_counter()
    status, state = served.request("GET", "/api/state")
    assert status == 200
    valid = valid_bodies(state["form"])
    assert set(valid) == set(api.ENDPOINTS), "every endpoint has its valid request here"
    status, published = served.request("GET", "/api/schema")
    assert status == 200
    schemas = {route: e["body"] for route, e in published["endpoints"].items()}
    for route, body in valid.items():               # the description takes the valid bodies
        jsonschema.validate(body, schemas[route])
    cases = build_cases(valid)
    before = tree_state(site)
    results = served.call(_run_all(served, cases), timeout=300)
    wall = time.perf_counter() - t0
    failures = []
    by_family: dict[str, int] = {}
    for case, (status, ctype, text) in zip(cases, results):
        by_family[case.family] = by_family.get(case.family, 0) + 1
        why = _problems(case, status, ctype, text, schemas)
        if why:
            failures.append(f"{case.id}: {'; '.join(why)} | {text[:300]}")
    print(f"\napi fuzz: {len(cases)} broken requests over {len(valid)} POST routes and the "
          f"GET routes in {wall:.1f} s: " + ", ".join(f"{k} {v}" for k, v in by_family.items()))
    for f in failures:
        print("  FAIL", f)
    after = tree_state(site)
    changed = sorted(set(before.items()) ^ set(after.items()))
    assert not changed, f"the site folder changed: {[c[0] for c in changed][:6]}"
    assert not [r for r in results if r[0] >= 500], "a broken request got a 5xx"
    assert not failures, f"{len(failures)} of {len(cases)} requests not refused as they must be"
    assert len(cases) >= 200 and served.core.job is None
    # The app goes on serving the page.
    status, ctype, text = served.call(served.send("GET", "/"))
    assert status == 200 and "<title>gcs app</title>" in text
    assert served.call(served.send("GET", "/static/app.js"))[0] == 200
    status, state = served.request("GET", "/api/state")
    assert status == 200 and state["form"] == valid["POST /api/mission"]["form"]


def test_valid_requests_are_answered_as_before(served, site):
    """The page's own requests: the mission saved, a target by click and by 3D pick, a plan
    and a proxy build accepted (then cancelled), the exploration survey planned and selected,
    a plan selected and drawn, a photo served, the vehicle's own refusals."""
    form = served.request("GET", "/api/state")[1]["form"]
    valid = valid_bodies(form)
    mission = (site / "mission.toml")
    status, r = served.request("POST", "/api/mission", {"form": {**form,
                                                                 "requirements.gsd_cm": "2.5"}})
    assert status == 200 and r["form"]["requirements.gsd_cm"] == "2.5"
    assert "gsd_cm = 2.5" in mission.read_text()
    assert served.request("POST", "/api/mission", valid["POST /api/mission"])[0] == 200
    status, t = served.request("POST", "/api/target", valid["POST /api/target"])
    assert status == 200 and t["seed"] == [0.0, 0.0, 11.9] and t["surface_points"] > 0
    status, t = served.request("POST", "/api/target", {"x": 0.0, "y": 0.0})
    assert status == 200 and t["seed"][2] > 5.0                 # the roof under the click

    plans = site / "plans"
    before = {p.name for p in plans.iterdir()}
    status, r = served.request("POST", "/api/plan", valid["POST /api/plan"])
    assert status == 200 and r["ok"] and r["name"] not in before
    try:
        # While it runs: a second plan is refused as busy (409), a broken one as broken (400).
        status, busy = served.request("POST", "/api/plan", valid["POST /api/plan"])
        assert status == 409 and "is running" in busy["error"]
        status, bad = served.request("POST", "/api/plan", {"form": form, "planner": "x"})
        assert status == 400 and bad["field"] == "planner"
    finally:
        assert served.request("POST", "/api/plan/cancel", {})[0] == 200
    _wait(lambda: served.core.job is None, 60, "the cancelled plan did not end")
    assert {p.name for p in plans.iterdir()} == before, "the cancelled plan left its folder"

    status, r = served.request("POST", "/api/explore/proxy", valid["POST /api/explore/proxy"])
    assert status == 200 and r["name"] == PLAN
    assert served.request("POST", "/api/plan/cancel")[0] == 200     # no body: as {}
    _wait(lambda: served.core.job is None, 60, "the cancelled proxy build did not end")

    # The exploration survey the page plans (60 m, ±15 m: the browser test's), selected.
    status, x = served.request("POST", "/api/explore/plan", valid["POST /api/explore/plan"])
    assert status == 200 and x["name"] == "explore" and 4 <= x["images"] <= 16
    assert x["altitude_m"] == 60.0 and (plans / "explore" / "plan.json").is_file()
    assert served.request("GET", "/api/state")[1]["selected"] == "explore"

    status, r = served.request("POST", "/api/select", valid["POST /api/select"])
    assert status == 200 and r["selected"] == PLAN
    status, g = served.request("GET", f"/api/plans/{PLAN}")
    assert status == 200 and g["name"] == PLAN and g["photos"] and len(g["waypoints"]) == 10
    # ... and in the operator's terms (issue 27): the verdict, the photos, the form it was
    # planned with, two plans compared.
    assert g["title"] and g["verdict"]["level"] in ("good", "warn", "bad")
    assert g["photo_files"] == ["IMG_0001.jpg"] and g["track_enu"] == []
    status, c = served.request("GET", f"/api/compare?a={PLAN}&b=explore")
    assert status == 200 and c["text"].startswith(f"{g['title']} → exploration survey at 60 m")
    assert served.request("GET", "/api/compare?a=orbit&b=nothing")[0] == 404
    listed = {p["name"]: p for p in served.request("GET", "/api/state")[1]["plans"]}
    assert listed[PLAN]["level"] == g["verdict"]["level"] and listed["explore"]["title"]
    assert served.call(served.send("GET", f"/site/plans/{PLAN}/photos/IMG_0001.jpg"))[0] == 200
    # Not connected: the vehicle's own refusals, as before (400, the link's message).
    status, r = served.request("POST", "/api/vehicle/upload", {})
    assert status == 400 and "no vehicle connected" in r["error"]
    status, r = served.request("POST", "/api/vehicle/land")
    assert status == 400 and "no vehicle connected" in r["error"]


def test_a_bug_is_a_500_logged_with_its_traceback(served, monkeypatch, caplog):
    def broken():
        raise RuntimeError("boom")
    monkeypatch.setattr(served.core, "state", broken)
    with caplog.at_level(logging.ERROR, logger="gcs.app.server"):
        status, r = served.request("GET", "/api/state")
    assert status == 500 and "internal error (RuntimeError: boom)" in r["error"]
    rec = [x for x in caplog.records if x.name == "gcs.app.server" and x.exc_info]
    assert rec and "GET /api/state" in rec[0].getMessage()
    assert rec[0].exc_info[0] is RuntimeError


def test_with_a_token_every_route_refuses_a_request_without_it(served, site):
    """``gcs app --host``: the token on every route, the websockets included; with it the
    routes answer (header, or ``?token=`` once and then the cookie)."""
    token = secrets.token_urlsafe(18)
    form = form_text(served.core.site.values)
    posts = [(r.split(" ", 1)[1], json.dumps(b).encode()) for r, b in valid_bodies(form).items()]
    gets = [(p, None) for p in ("/", "/api/state", "/api/map", "/api/schema",
                                f"/api/plans/{PLAN}", f"/api/compare?a={PLAN}&b={PLAN}",
                                "/site/house.toml", "/static/app.js", "/meshcat/index.html",
                                "/api/nothing")]
    before = tree_state(site)

    async def refused(headers: dict) -> list[str]:
        wrong = []
        for path, body in posts + gets:
            status, _, _ = await served.send("GET" if body is None else "POST", path, body,
                                             headers)
            if status != 403:
                wrong.append(f"{path}: {status}")
        for path in ("/ws", "/view3d/ws"):
            try:
                async with served.http.ws_connect(served.url(path), headers=headers):
                    wrong.append(f"{path}: connected")
            except aiohttp.WSServerHandshakeError as exc:
                if exc.status != 403:
                    wrong.append(f"{path}: {exc.status}")
        return wrong

    async def allowed() -> None:
        h = {"X-GCS-Token": token}
        assert (await served.send("GET", "/api/state", None, h))[0] == 200
        for path in ("/ws", "/view3d/ws"):
            async with served.http.ws_connect(served.url(path), headers=h) as ws:
                assert not ws.closed
        # ?token= once sets the cookie; then the cookie alone is enough.
        jar = aiohttp.CookieJar(unsafe=True)
        async with aiohttp.ClientSession(cookie_jar=jar) as http:
            async with http.get(served.url(f"/?token={token}")) as r:
                assert r.status == 200
            async with http.get(served.url("/api/state")) as r:
                assert r.status == 200

    served.core.token = token
    try:
        for headers in ({}, {"X-GCS-Token": "wrong"}, {"X-GCS-Token": token[:-1]},
                        {"X-GCS-Token": "é" * 24}, {"Cookie": "gcs_token=wrong"}):
            wrong = served.call(refused(headers))
            assert not wrong, f"accepted without the token ({headers}): {wrong}"
        assert served.call(served.send("GET", "/api/state?token=wrong"))[0] == 403
        served.call(allowed())
    finally:
        served.core.token = None
    assert tree_state(site) == before


def test_the_planners_are_the_pipelines():
    from planning.pipeline import PLANNERS
    assert api.PLANNERS == PLANNERS
