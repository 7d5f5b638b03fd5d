"""The app's web server (aiohttp): routes, the websocket hub, planning jobs, security.

One event loop runs the web server, the MAVSDK link and its telemetry (:mod:`.vehicle`). CPU
work never runs on it: target extraction and the map raster in a one-process pool (spawned,
warm, proxy cached), planning in a spawned process of its own per plan so that Cancel can stop
it (a ProcessPoolExecutor task cannot be stopped once it runs). One plan at a time: a second
request while one runs is refused with a message naming the running plan.

Exploration (paper §3.2, the CLI's ``explore-plan`` → ``explore`` → ``proxy``): the survey grid
is planned in the pool into ``SITE/plans/explore[-N]/`` and selected; the vehicle panel uploads,
flies and downloads it like any plan (the photos land in that plan's ``photos/``, as ``gcs
explore`` puts them); Build proxy runs ``gcs proxy``'s code in a spawned process of its own
(the same one-job-at-a-time slot as planning, Cancel included) and writes
``plans/explore/proxy.ply`` + ``proxy.views.npz`` beside the photos they came from, then points
``SITE/mission.toml``'s ``[scene] proxy`` at it and reloads the site. A site folder can thus start
from a mission with no proxy file at all: the map then shows the survey area, unmapped.

Security: binds 127.0.0.1 unless ``--host`` is given; then every request must carry the token
printed at start (``?token=`` once, which sets a cookie, or the ``X-GCS-Token`` header). Files
are served only from the app's static folder and from inside the site folder
(:meth:`.site.Site.file`); requests never reach a shell; the vehicle is commanded only through
the routes below (connect, upload, fly, the four actions, download).

Bad input (:mod:`.api`): every POST body is validated by its endpoint's model before anything
runs, and one middleware (:func:`_boundary`) turns what a request can get wrong into one JSON
error body — 400 for the body or a value the mission loader or the link refuses, 404 for a plan
or file name not in the site folder, 409 while a job runs — and anything else into a 500 that
is logged with its traceback (a bug of ours). A refused request leaves the site folder as it
was.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import logging
import math
import multiprocessing as mp
import queue as queue_mod
import secrets
import shutil
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from aiohttp import WSMsgType, web
from pydantic import ValidationError

from planning.errors import InputError, PlanningError
from planning.io_util import write_bytes

from ..errors import LinkError
from . import api, jobs, plan_info, verdict
from .site import FIELD_KEYS, FIELDS, PLANS, Site, field_of, form_text, plain_message
from .vehicle import ACTIONS, DEFAULT_URL, VehicleSession
from .view3d import View3D

log = logging.getLogger(__name__)

STATIC = Path(__file__).resolve().parent / "static"
MESHCAT_VIEWER = Path(__import__("meshcat").__file__).resolve().parent / "viewer" / "dist"
CLIENT_QUEUE = 500
# The loop watch: wakes every WATCH_S and records a stall when it wakes more than STALL_S late.
WATCH_S, STALL_S = 0.05, 0.25
MACHINE_LOAD = "waiting for a CPU (machine load)"
LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


@dataclass
class PlanJob:
    """A CPU job in its own process: a plan (``kind`` "plan") or a proxy build ("proxy")."""
    name: str
    process: object
    queue: object
    kind: str = "plan"
    started: float = field(default_factory=time.time)
    stage: str = "starting"
    cancelled: bool = False


class App:
    def __init__(self, site: Site, token: str | None, vehicle_url: str = DEFAULT_URL):
        self.site, self.token, self.vehicle_url = site, token, vehicle_url
        self.clients: set[asyncio.Queue] = set()
        self.events: list[dict] = []
        self.job: PlanJob | None = None
        self._launching = False          # start_plan between its check and the spawn
        self.target: dict | None = None
        self.raster: dict | None = None
        self.pool: ProcessPoolExecutor | None = None
        self.view = View3D()
        self.vehicle = VehicleSession(self.publish, self.frame, self.view)
        self._frame = None
        self.stalls: list[dict] = []     # the loop watch's records, newest last
        # plan name -> (plan_info.summary_key, plan_info.plan_summary): the verdicts, read once
        self._summaries: dict[str, tuple] = {}
        self._background: set[asyncio.Task] = set()

    # -- plumbing ------------------------------------------------------------------------------
    def frame(self):
        from planning.geodesy import LocalFrame
        s = self.site.values["scene"]
        key = (s["origin_lat_deg"], s["origin_lon_deg"], s["origin_alt_m"])
        if self._frame is None or self._frame[0] != key:
            self._frame = (key, LocalFrame.from_origin(*key))
        return self._frame[1]

    def publish(self, msg: dict) -> None:
        if msg.get("type") not in ("telemetry", "upload", "download"):
            self.events = (self.events + [msg])[-200:]
        for q in list(self.clients):
            if q.full():            # a stalled page loses old messages, never stalls the loop
                with contextlib.suppress(asyncio.QueueEmpty):
                    q.get_nowait()
            q.put_nowait(msg)

    async def run_cpu(self, fn, *args):
        return await asyncio.get_running_loop().run_in_executor(self.pool, fn, *args)

    async def startup(self, app: web.Application) -> None:
        self.pool = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn"))
        await self.view.start()
        asyncio.create_task(self._load_site())
        self._watch_task = asyncio.create_task(self._loop_watch())

    async def _loop_watch(self) -> None:
        """Record when the event loop wakes late, and why, from what the loop's own thread did
        meanwhile (Linux ``/proc/thread-self/schedstat``: CPU time, time waiting for a CPU):
        running (busy on the loop: our code), runnable but not run (waiting for a CPU: the
        machine's load, nothing the app can change), or neither (blocked: a blocking call on the
        loop, or the GIL held by another thread of the app); and whether the app's other
        threads (meshcat, MAVSDK's callbacks) had the CPU meanwhile."""
        def sched() -> tuple[float, float | None]:
            try:
                cpu_ns, wait_ns, _ = open("/proc/thread-self/schedstat").read().split()
                return int(cpu_ns) / 1e9, int(wait_ns) / 1e9
            except (OSError, ValueError):
                return time.thread_time(), None
        while True:
            t0, (cpu0, wait0), proc0 = time.perf_counter(), sched(), time.process_time()
            await asyncio.sleep(WATCH_S)
            late = time.perf_counter() - t0 - WATCH_S
            if late <= STALL_S:
                continue
            cpu1, wait1 = sched()
            cpu, wait = cpu1 - cpu0, None if wait0 is None else wait1 - wait0
            others = time.process_time() - proc0 - cpu     # the app's other threads' CPU
            why = ("busy on the event loop" if cpu > 0.5 * late else
                   "other threads of the app ran" if others > 0.5 * late else
                   "unknown (no schedstat)" if wait is None else
                   MACHINE_LOAD if wait > 0.5 * late else
                   "blocked (a blocking call on the loop, or the GIL held by another thread)")
            rec = {"t": time.time(), "late_s": round(late, 3), "loop_cpu_s": round(cpu, 3),
                   "other_threads_cpu_s": round(others, 3),
                   "cpu_wait_s": None if wait is None else round(wait, 3), "why": why,
                   "job": None if self.job is None else f"{self.job.kind} {self.job.stage}"}
            self.stalls = (self.stalls + [rec])[-50:]
            log.warning("event loop woke %.2f s late: %s (its thread ran %.2f s, waited for a "
                        "CPU %s s)", late, why, cpu, "?" if wait is None else f"{wait:.2f}")

    async def _load_site(self) -> None:
        proxy = str(self.site.proxy_path)
        if not self.site.proxy_path.exists():
            # Nothing mapped yet: the exploration flight makes the proxy (Exploration panel).
            mission = (self.site.mission_path if self.site.mission_path.exists()
                       else self.site.opened_from)
            try:
                self.raster = await self.run_cpu(jobs.blank_raster, str(mission))
            except PlanningError as exc:
                self.publish({"type": "error", "where": "site", "message": str(exc)})
                return
            self.target = None
            name = self.site.selected
            if name:
                await self._select(name)
            self.publish({"type": "site_ready", "proxy": False,
                          "message": f"no proxy yet ({proxy} does not exist): plan and fly the "
                                     "exploration, then build the proxy"})
            return
        try:
            self.raster = await self.run_cpu(jobs.site_raster, proxy)
            pts, lab = await self.run_cpu(jobs.proxy_arrays, proxy)
            await self.view.show_site(pts, lab)
            name = self.site.selected
            if name:
                await self._select(name)
            seed = self.site.values["target"]["seed_enu_m"]
            await self._target(list(seed))
        except PlanningError as exc:
            self.publish({"type": "error", "where": "site", "message": str(exc)})
            return
        self.publish({"type": "site_ready", "proxy": True})

    async def cleanup(self, app: web.Application) -> None:
        if getattr(self, "_watch_task", None) is not None:
            self._watch_task.cancel()
        if self.job is not None:
            self._kill_job()
        v = self.vehicle
        for task in (v.op, v.task):     # a flight still watched: fly() sends RTL as it ends
            if task is not None and not task.done():
                task.cancel()
                with contextlib.suppress(BaseException):
                    async with asyncio.timeout(10):
                        await asyncio.gather(task, return_exceptions=True)
        await self.view.close()
        if self.pool is not None:
            # Ctrl-C must stop the app now, not when a worker finishes its job: interpreter exit
            # joins the pool, so its workers are killed (Python 3.11's ProcessPoolExecutor has
            # no terminate_workers(); CPU jobs write nothing that a kill could leave half-done —
            # plans run in their own process and are written atomically).
            workers = list(getattr(self.pool, "_processes", {}).values())
            self.pool.shutdown(wait=False, cancel_futures=True)
            for proc in workers:
                with contextlib.suppress(Exception):
                    proc.kill()

    # -- plans in the operator's terms ----------------------------------------------------------
    def _summarize(self, name: str) -> dict | None:
        """plan_info.plan_summary of plan ``name``, recomputed only when its files changed."""
        d = self.site.root / PLANS / name
        key = plan_info.summary_key(d)
        got = self._summaries.get(name)
        if got is None or got[0] != key:
            try:
                got = (key, plan_info.plan_summary(d))
            except PlanningError as exc:
                got = (key, {"title": name, "verdict": None, "warnings": [], "error": str(exc)})
            self._summaries[name] = got
        return got[1]

    async def refresh_plans(self) -> None:
        """Every plan's summary up to date (off the loop: it reads their folders)."""
        names = [p["name"] for p in await asyncio.to_thread(self.site.plans)]
        await asyncio.to_thread(lambda: [self._summarize(n) for n in names])

    def plans(self) -> list[dict]:
        """The site's plans (:meth:`.site.Site.plans`) with what the list shows of each:
        ``title``, the verdict's ``level`` and ``headline``, the number of ``warnings``."""
        out = []
        for p in self.site.plans():
            got = self._summaries.get(p["name"])
            if got is not None:
                s = got[1]
                v = s.get("verdict") or {}
                p.update(title=s.get("title"), level=v.get("level"),
                         headline=v.get("headline"), warnings=len(s.get("warnings") or []),
                         numbers=v.get("numbers"))
            out.append(p)
        return out

    def state(self) -> dict:
        return {"site": str(self.site.root), "mission": str(self.site.mission_path),
                "fields": [f.__dict__ for f in FIELDS], "form": form_text(self.site.values),
                "hints": api.hints(),
                "plans": self.plans(), "selected": self.site.selected,
                "job": None if self.job is None else {"name": self.job.name,
                                                      "kind": self.job.kind,
                                                      "stage": self.job.stage},
                "vehicle": self.vehicle.snapshot(), "vehicle_url": self.vehicle_url,
                "view_url": self.view.url, "target": self.target,
                "site_ready": self.raster is not None, "actions": ACTIONS,
                "loop_stalls": self.stalls,
                "proxy": {"path": str(self.site.proxy_path),
                          "exists": self.site.proxy_path.exists()}}

    # -- target --------------------------------------------------------------------------------
    async def _target(self, seed: list[float]) -> dict:
        t = self.site.values["target"]
        res = await self.run_cpu(jobs.target_at, str(self.site.proxy_path), seed,
                                 t["surface_spacing_m"], t["seed_radius_m"])
        if "error" not in res:
            self.site.set_value("target.seed_enu_m", res["seed"])
            self.target = res
            await self.view.show_target(res["points"])
        return res

    # -- plans ---------------------------------------------------------------------------------
    def _refuse_if_busy(self) -> None:
        if self.job is not None or self._launching:
            what = (f"{self.job.kind} {self.job.name!r} is running ({self.job.stage})"
                    if self.job else "a job is starting")
            raise api.Busy(f"{what}; wait for it or cancel it")

    def known_plan(self, name: str) -> Path:
        """SITE/plans/NAME of a plan that exists; :class:`.api.UnknownName` (404) otherwise,
        also for a name that would leave the site folder."""
        try:
            d = self.site.plan_dir(name)
        except InputError:
            d = None
        if d is None or not (d / "plan.json").is_file():
            plans = sorted(p.parent.name for p in (self.site.root / PLANS).glob("*/plan.json"))
            raise api.UnknownName(f"no plan {name!r} in {self.site.root / PLANS}; plans: "
                                  + (", ".join(plans) or "none yet"), key="name")
        return d

    async def start_plan(self, form: dict, planner: str) -> str:
        """Save ``form``, then plan it with ``planner`` (:data:`.api.PLANNERS`) in a process of
        its own; returns the plan's name."""
        self._refuse_if_busy()
        # Writing the mission files and spawning the planner take a while on a busy machine
        # (0.8 s seen at the page): off the loop, so telemetry keeps flowing.
        self._launching = True
        try:
            name, out, p, q = await asyncio.to_thread(self._launch_plan, form, planner)
        finally:
            self._launching = False
        self.job = PlanJob(name, p, q)
        self.publish({"type": "plan_started", "name": name, "planner": planner})
        asyncio.create_task(self._watch(self.job, out))
        return name

    def _launch_plan(self, form: dict, planner: str):
        self.site.save(form)
        name = self.site.new_plan_name(planner, self.site.mission.optimization.lambda_)
        out = self.site.plan_dir(name)
        out.mkdir(parents=True)
        try:
            self.site.save(form, dest=out / "mission.toml")
        except PlanningError:
            shutil.rmtree(out, ignore_errors=True)
            raise
        ctx = mp.get_context("spawn")
        q = ctx.Queue()
        p = ctx.Process(target=jobs.plan_in_worker, daemon=True,
                        args=(str(out / "mission.toml"), str(out), planner, None, True, q))
        p.start()
        return name, out, p, q

    # -- exploration ---------------------------------------------------------------------------
    async def explore_plan(self, form: dict, options: api.ExploreOptions) -> dict:
        """``gcs explore-plan`` over the form's mission into plans/explore[-N]/, selected.
        Refused by the planner (an altitude above the vehicle's ceiling, ...), it leaves
        SITE/mission.toml as it was."""
        self._refuse_if_busy()
        if self.vehicle.op is not None and not self.vehicle.op.done():
            raise api.Busy(f"{self.vehicle.op_name} in progress; plan the exploration after it")
        o = options
        self._launching = True
        try:
            with self._mission_restored_on_error():
                await asyncio.to_thread(self.site.save, form)
                name = self.site.new_plan_name("explore", 0.0)
                out = self.site.plan_dir(name)
                try:
                    summary = await self.run_cpu(
                        jobs.explore_plan, str(self.site.mission_path), str(out), o.altitude_m,
                        o.front_overlap, o.side_overlap, o.half_size_m)
                except BaseException:
                    shutil.rmtree(out, ignore_errors=True)
                    raise
        finally:
            self._launching = False
        self.site.select(name)
        await self._select(name)
        await self.refresh_plans()
        msg = {"type": "explore_planned", "name": name, **summary, "plans": self.plans()}
        self.publish(msg)
        return msg

    @contextlib.contextmanager
    def _mission_restored_on_error(self):
        """SITE/mission.toml (bytes and mode) and the form's values as they were, when the
        block raises: a refused request changes nothing in the site folder."""
        path, site = self.site.mission_path, self.site
        st = path.stat() if path.exists() else None
        before = path.read_bytes() if st else None
        kept = site.mission, site.values
        try:
            yield
        except BaseException:
            site.mission, site.values = kept
            if before is None:
                path.unlink(missing_ok=True)
            elif not path.exists() or path.read_bytes() != before:
                write_bytes(path, before)
                path.chmod(st.st_mode & 0o7777)
            raise

    def start_proxy(self, name: str, labels_from_render: bool, cell_m: float) -> str:
        """``gcs proxy plans/NAME/photos --out plans/NAME/proxy.ply`` in its own process."""
        self._refuse_if_busy()
        d = self.known_plan(name)
        photos = d / "photos"
        if not photos.is_dir():
            raise InputError("no photos downloaded for this plan yet; fly it, then Download",
                             source=str(photos))
        ctx = mp.get_context("spawn")
        q = ctx.Queue()
        out = d / "proxy.ply"
        p = ctx.Process(target=jobs.proxy_in_worker, daemon=True,
                        args=(str(self.site.mission_path), str(photos), str(out),
                              labels_from_render, cell_m, q))
        p.start()
        self.job = PlanJob(name, p, q, kind="proxy")
        self.publish({"type": "proxy_started", "name": name,
                      "labels": "render" if labels_from_render else "segmentation"})
        asyncio.create_task(self._watch(self.job, out))
        return name

    async def _proxy_done(self, job: PlanJob, out: Path, figures: dict, wall: float) -> None:
        try:
            await asyncio.to_thread(self.site.set_proxy, out)
        except PlanningError as exc:     # the proxy is written; mission.toml is left as it was
            self.publish({"type": "proxy_error", "name": job.name, "message": str(exc)})
            return
        self.raster = None
        self.publish({"type": "proxy_done", "name": job.name, "path": str(out), "wall_s": wall,
                      "figures": figures})
        await self._load_site()

    async def _watch(self, job: PlanJob, out: Path) -> None:
        loop = asyncio.get_running_loop()
        result = None
        while result is None:
            try:
                kind, value = await loop.run_in_executor(None, job.queue.get, True, 0.25)
            except queue_mod.Empty:
                if job.cancelled:
                    result = ("cancelled", "cancelled by the operator")
                elif not job.process.is_alive():
                    result = ("error", f"the planning process ended (exit code "
                                       f"{job.process.exitcode})")
                continue
            if kind == "stage":
                job.stage = value
                self.publish({"type": job.kind + "_stage", "name": job.name, "stage": value,
                              "elapsed_s": round(time.time() - job.started, 1)})
            elif kind == "warning":             # the planner's log.warning, as it comes
                self.publish({"type": job.kind + "_warning", "name": job.name,
                              "message": value})
            else:
                result = (kind, value)
        await loop.run_in_executor(None, job.process.join, 10)
        self.job = None
        kind, value = result
        wall = round(time.time() - job.started, 2)
        if kind != "done":
            if job.kind == "plan":
                shutil.rmtree(out, ignore_errors=True)      # nothing half-written stays
            # (a proxy is written atomically, PLY and npz together: a killed build left none)
            self.publish({"type": job.kind + "_" + ("cancelled" if kind == "cancelled"
                                                    else "error"),
                          "name": job.name, "message": value, "wall_s": wall})
            return
        if job.kind == "proxy":
            log.info("proxy of %s built in %.1f s", job.name, wall)
            await self._proxy_done(job, out, value, wall)
            return
        log.info("plan %s done in %.1f s", job.name, wall)
        # A plan that ends while the vehicle flies (or uploads, downloads) is not selected:
        # the operation goes on with the plan it started with; the operator selects it after.
        v = self.vehicle
        if v.op is None or v.op.done():
            self.site.select(job.name)
            await self._select(job.name)
        await self.refresh_plans()
        self.publish({"type": "plan_done", "name": job.name, "wall_s": wall,
                      "selected": self.site.selected,
                      "warnings": (value or {}).get("warnings", []), "plans": self.plans()})

    def _kill_job(self) -> None:
        job = self.job
        job.cancelled = True
        if job.process.is_alive():
            job.process.terminate()

    async def _select(self, name: str, wait_3d: bool = True) -> None:
        """Plan ``name`` for flight: the vehicle's, the 3D view's. ``wait_3d`` False: the 3D
        view draws it meanwhile (meshcat's one thread draws in order, so the last selection
        is what it shows): an operator's Select answers at once, not after the drawing."""
        d = self.site.plan_dir(name)
        await self.vehicle.set_plan(d)
        if wait_3d:
            await self.view.show_plan(d)
        else:
            task = asyncio.create_task(self.view.show_plan(d))
            self._background.add(task)              # a task nobody holds may be collected
            task.add_done_callback(self._background.discard)
            task.add_done_callback(_log_failure("drawing the plan in 3D"))
        await self.vehicle.check_home_distance()

    async def plan_geometry(self, name: str) -> dict:
        """What the page shows of plan ``name``: what the map draws (waypoints, zones, home,
        metrics), the plan in the operator's terms (title, verdict, warnings, baselines by
        name, sorties, the form it was planned with) and what it flew (photos, track)."""
        d = self.known_plan(name)

        def read():
            return {**plan_info.plan_geometry(d, name), **self._summarize(name),
                    **plan_info.plan_live(d)}
        return await asyncio.to_thread(read)


def _log_failure(what: str):
    def done(task: asyncio.Task) -> None:
        if not task.cancelled() and task.exception() is not None:
            log.warning("%s failed: %s", what, task.exception())
    return done


# ------------------------------------------------------------------------------------ routes
def jsonable(obj):
    """``obj`` with every non-finite float as None: JSON has no NaN, and the page's JSON.parse
    refuses a whole message with one in it (telemetry before the first battery or heading
    report, a plan metric that is NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    return obj


def dumps(obj) -> str:
    return json.dumps(jsonable(obj), allow_nan=False)


def _json(body, status: int = 200) -> web.Response:
    return web.json_response(body, status=status, dumps=dumps)


def _json_error(exc: Exception, status: int = 400) -> web.Response:
    """PlanningError / LinkError as the error body: its message, and the field its key names
    (the form's key for the mission loader's errors, so the page shows it under that field)."""
    body = {"error": str(exc)}
    key = getattr(exc, "key", None)
    if key:
        body["field"] = field_of(key)
    # For the operator: plain words, the key second; without the file (the page knows it).
    detail = getattr(exc, "detail", None)
    if key and detail:
        body["message"] = (plain_message(key, detail) if field_of(key) in FIELD_KEYS else
                           f"{api.label_of(key)}: {detail} ({key})")
    else:
        body["message"] = str(exc)
    return _json(body, status=status)


def _boundary(core: App):
    """The middleware around every route, the API's one error boundary (as ``gcs.cli``'s is
    the command line's): the token first (when the app binds beyond localhost: 403 without it,
    a cookie once it came in the query), then what the handler raised —

    - a body its model refuses (:func:`.api.validation_error`): 400 naming the field and what
      is allowed;
    - :class:`.api.UnknownName`: 404; :class:`.api.Busy` (a job or a vehicle operation runs):
      409; any other PlanningError / LinkError: 400; each with its message and the field of
      its key;
    - an HTTP error of aiohttp's (no such route 404, wrong method 405, body too large 413)
      under ``/api/``: the same status with a JSON error body;
    - anything else is a bug of ours: 500, logged with its traceback.
    """
    @web.middleware
    async def boundary(request: web.Request, handler):
        if core.token is not None:
            given = (request.query.get("token") or request.headers.get("X-GCS-Token")
                     or request.cookies.get("gcs_token") or "")
            if not hmac.compare_digest(given.encode(errors="replace"), core.token.encode()):
                return web.Response(status=403, text="token required (printed by gcs app)")
        try:
            resp = await handler(request)
        except ValidationError as exc:
            resp = _json(api.validation_error(exc), status=400)
        except api.UnknownName as exc:
            resp = _json_error(exc, 404)
        except api.Busy as exc:
            resp = _json_error(exc, 409)
        except (PlanningError, LinkError) as exc:
            resp = _json_error(exc, 400)
        except web.HTTPException as exc:
            if not request.path.startswith("/api/") or exc.status < 400:
                raise
            line = exc.text or exc.reason
            resp = _json({"error": line, "message": line}, status=exc.status)
            if "Allow" in exc.headers:
                resp.headers["Allow"] = exc.headers["Allow"]
        except Exception as exc:
            if request.writer is not None and request.writer.output_size > 0:
                raise                   # a websocket's answer is under way: aiohttp logs it
            log.exception("internal error on %s %s", request.method, request.path)
            line = (f"internal error ({type(exc).__name__}: {exc}); this is a bug of the app, "
                    "the app's log has its traceback")
            resp = _json({"error": line, "message": line}, status=500)
        if core.token is not None and request.query.get("token"):
            resp.set_cookie("gcs_token", core.token, httponly=True, samesite="Strict")
        return resp
    return boundary


def _page_routes(core: App, routes: web.RouteTableDef) -> None:
    """The page, the app's state, the map raster, the API's description."""
    @routes.get("/")
    async def index(request):
        return web.FileResponse(STATIC / "index.html")

    @routes.get("/api/state")
    async def state(request):
        await core.refresh_plans()
        return _json(core.state())

    @routes.get("/api/map")
    async def map_(request):
        if core.raster is None:
            return _json({"error": "the site is still loading"}, status=503)
        return _json(core.raster)

    @routes.get("/api/schema")
    async def schema(request):
        return _json(api.schema())


def _site_routes(core: App, routes: web.RouteTableDef) -> None:
    """The target (a click on the map or a pick in 3D) and the mission form."""
    @routes.post("/api/target")
    async def target(request):
        b = await api.read(request)
        if b.z is not None:                         # a pick in 3D: the point itself
            seed = [round(b.x, 2), round(b.y, 2), round(b.z, 2)]
        else:                                       # a click on the map: the top there
            seed = await core.run_cpu(jobs.seed_at, str(core.site.proxy_path), b.x, b.y)
        return _json(await core._target(seed))

    @routes.post("/api/mission")
    async def mission(request):
        b = await api.read(request)
        core.site.save(b.form)
        return _json({"ok": True, "path": str(core.site.mission_path),
                      "form": form_text(core.site.values)})


def _plan_routes(core: App, routes: web.RouteTableDef) -> None:
    """Planning and its Cancel, the exploration survey and the proxy build, the plans kept and
    the one selected for flight."""
    @routes.post("/api/plan")
    async def plan(request):
        b = await api.read(request)
        name = await core.start_plan(b.form, b.planner)
        return _json({"ok": True, "name": name})

    @routes.post("/api/plan/cancel")
    async def cancel(request):
        await api.read(request)
        if core.job is None:
            raise LinkError("no plan is running")
        core._kill_job()
        return _json({"ok": True})

    @routes.post("/api/explore/plan")
    async def explore_plan(request):
        b = await api.read(request)
        return _json(await core.explore_plan(b.form, b.options))

    @routes.post("/api/explore/proxy")
    async def explore_proxy(request):
        b = await api.read(request)
        name = core.start_proxy(b.name, b.labels_from_render, b.cell_m)
        return _json({"ok": True, "name": name})

    @routes.get("/api/compare")
    async def compare(request):
        """What changed from plan ``a`` to plan ``b`` (both in SITE/plans)."""
        names = [request.query.get(k, "") for k in ("a", "b")]
        for n in names:
            core.known_plan(n)
        sa, sb = await asyncio.to_thread(lambda: [core._summarize(n) for n in names])
        if not (sa.get("verdict") and sb.get("verdict")):
            raise InputError("no figures to compare in one of the plans", key="name")
        return _json({"a": names[0], "b": names[1], **verdict.compare(
            sa["verdict"]["numbers"], sb["verdict"]["numbers"], sa["title"], sb["title"])})

    @routes.get("/api/plans/{name}")
    async def plan_geometry(request):
        return _json(await core.plan_geometry(request.match_info["name"]))

    @routes.post("/api/select")
    async def select(request):
        name = (await api.read(request)).name
        core.known_plan(name)
        if core.vehicle.op is not None and not core.vehicle.op.done():
            raise api.Busy(f"{core.vehicle.op_name} in progress; select after it")
        core.site.select(name)
        await core._select(name, wait_3d=False)
        return _json({"ok": True, "selected": name})


def _vehicle_routes(core: App, routes: web.RouteTableDef) -> None:
    """Connect, disconnect, and the operations on the vehicle (upload, fly, download, the four
    actions); ``{op}`` comes after connect and disconnect, which it would match too."""
    @routes.post("/api/vehicle/connect")
    async def connect(request):
        core.vehicle.connect((await api.read(request)).url or core.vehicle_url)
        return _json({"ok": True})

    @routes.post("/api/vehicle/disconnect")
    async def disconnect(request):
        await api.read(request)
        await core.vehicle.disconnect()
        return _json({"ok": True})

    @routes.post("/api/vehicle/{op}")
    async def vehicle_op(request):
        op = request.match_info["op"]
        b = await api.read(request)                 # an op without a model: 404
        v = core.vehicle
        if op == "upload":
            v.start_upload(b.accept_unchecked)
        elif op == "fly":
            v.start_fly(b.accept_unchecked, b.refly_missed)
        elif op == "download":
            v.start_download()
        else:                                       # one of ACTIONS (api.ENDPOINTS has no other)
            return _json({"ok": await v.action(op)})
        return _json({"ok": True})


def _file_routes(core: App, routes: web.RouteTableDef) -> None:
    """Files from inside the site folder only (:meth:`.site.Site.file` refuses the rest): a
    path that is not a file there, or leaves the site folder, is 404."""
    @routes.get("/site/{path:.*}")
    async def site_file(request):
        rel = request.match_info["path"]
        try:
            p = core.site.file(rel)
        except (InputError, ValueError):            # ValueError: a NUL in the path
            p = None
        if p is None or not p.is_file():
            raise api.UnknownName(f"no file {rel!r} in the site folder {core.site.root}",
                                  key="path")
        return web.FileResponse(p)


def _socket_routes(core: App, routes: web.RouteTableDef) -> None:
    """The two websockets: the 3D view's (to meshcat) and the page's (the app's messages)."""
    @routes.get("/view3d/ws")
    async def view_ws(request):
        return await _view_socket(core, request)

    @routes.get("/ws")
    async def ws(request):
        return await _page_socket(core, request)


async def _view_socket(core: App, request: web.Request) -> web.WebSocketResponse:
    """The 3D view's websocket, bridged to the meshcat server (which refuses pages of another
    origin): meshcat's binary scene commands down, its replies up."""
    import aiohttp
    sock = web.WebSocketResponse(max_msg_size=0)
    await sock.prepare(request)
    async with aiohttp.ClientSession() as http, http.ws_connect(
            core.view.ws_url, max_msg_size=0) as up:
        async def down():
            async for m in up:
                if m.type == WSMsgType.BINARY:
                    await sock.send_bytes(m.data)
                elif m.type == WSMsgType.TEXT:
                    await sock.send_str(m.data)
            await sock.close()
        task = asyncio.create_task(down())
        try:
            async for m in sock:
                if m.type == WSMsgType.TEXT:
                    await up.send_str(m.data)
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
    return sock


async def _page_socket(core: App, request: web.Request) -> web.WebSocketResponse:
    """The page's websocket: every message :meth:`App.publish` sends, through a bounded queue
    per page (a stalled page loses old messages, never stalls the loop)."""
    sock = web.WebSocketResponse(heartbeat=20)
    await sock.prepare(request)
    q: asyncio.Queue = asyncio.Queue(CLIENT_QUEUE)
    core.clients.add(q)

    async def sender():
        while True:
            await sock.send_str(dumps(await q.get()))
    task = asyncio.create_task(sender())
    try:
        async for msg in sock:
            if msg.type == WSMsgType.ERROR:
                break
    finally:
        core.clients.discard(q)
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
    return sock


# The routes in the order they are matched (aiohttp tries them in registration order).
ROUTE_GROUPS = (_page_routes, _site_routes, _plan_routes, _vehicle_routes, _file_routes,
                _socket_routes)


def make_app(core: App) -> web.Application:
    """The aiohttp application of ``core``: the security middleware, the routes
    (:data:`ROUTE_GROUPS`), the static folder and meshcat's viewer, startup and cleanup."""
    routes = web.RouteTableDef()
    for group in ROUTE_GROUPS:
        group(core, routes)
    app = web.Application(middlewares=[_boundary(core)], client_max_size=1 << 20)
    app.add_routes(routes)
    app.router.add_static("/static", STATIC, follow_symlinks=False)
    app.router.add_static("/meshcat", MESHCAT_VIEWER, follow_symlinks=False)
    app.on_startup.append(core.startup)
    app.on_cleanup.append(core.cleanup)
    return app


async def serve(site_arg: Path, port: int, host: str, open_browser: bool,
                vehicle_url: str = DEFAULT_URL, announce=print) -> None:
    """Run the app until cancelled (Ctrl-C). ``announce(line)`` prints the URL (+ token)."""
    site = Site(site_arg)
    token = None if host in LOCAL_HOSTS else secrets.token_urlsafe(18)
    core = App(site, token, vehicle_url)
    runner = web.AppRunner(make_app(core), access_log=None)
    await runner.setup()
    tcp = web.TCPSite(runner, host, port)
    await tcp.start()
    real_port = tcp._server.sockets[0].getsockname()[1]
    shown = "127.0.0.1" if host in LOCAL_HOSTS else host
    url = f"http://{shown}:{real_port}/" + (f"?token={token}" if token else "")
    announce(f"gcs app: {url}  (site {site.root})")
    if token:
        announce(f"token: {token}  (required on every request: --host {host})")
    if open_browser:
        import webbrowser
        webbrowser.open(url)
    try:
        await asyncio.Event().wait()
    finally:
        await runner.cleanup()
