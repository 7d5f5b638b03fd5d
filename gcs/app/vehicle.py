"""The vehicle side of the app: one MAVSDK link on the app's event loop.

Connect opens :func:`gcs.link.open_link` and keeps it for the session; the readiness gates
(link, GPS fix, home, armable, battery, home distance to the selected plan) are run one by one
with :meth:`gcs.link.Link.wait_ready` so the page sees each pass. While connected, the
telemetry streams (position, heading, battery, flight mode, armed, in air) feed a state that a
publisher sends to the page at :data:`TELEMETRY_HZ` and to the 3D view at :data:`VIEW_HZ`.

Flight logic is :mod:`gcs.session`'s, not a copy: Upload is :func:`gcs.upload.upload` (with
its read-back verification) after :func:`gcs.session.check_plan` / ``check_home``; Fly is
:func:`gcs.session.fly` on the app's open link (its ``observer`` hands the monitor's
FlightState to the page); Pause / Resume / RTL / Land are :func:`gcs.session.vehicle_action`,
logged in the plan's flight log; Download is :func:`gcs.photos.download_photos`, whose
``download`` log records drive the progress on the page.

What the operator sees beside the raw telemetry, computed here once for every page (and so
the same after a reload, from :meth:`VehicleSession.snapshot`): the flight's phase before the
first item (the flight log's records as ``session.fly`` writes them: readiness, parameters,
upload, battery, arming, take-off — :data:`PHASES`), and after it (complete, or ended early and
why); the battery gate following the battery; the battery's time left (its share of the
plan's usable flight time), the distance to home and the time to finish (the remaining items
at the plan's speed, :func:`time_to_finish_table`); the last flight's summary; what was
uploaded.

Unsafe plans are never flown from the app; the one exception is what the exploration flight
is for: an exploration survey whose only reason is "not checked" (the site has no proxy yet, so
there is nothing to check it against) is uploaded and flown when the operator confirms it on the
page (``accept_unchecked``; the flight log records ``unsafe_accepted`` as for ``gcs explore
--accept-unsafe``). A plan whose check failed is refused whatever the page sends.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from .. import mission_items as M
from planning.errors import PlanningError
from planning.plan.flight_time import CAPTURE_S, leg_times_s
from planning.plan_file import as_plan

from ..errors import LinkError
from ..flightlog import LOG_NAME, FlightLog
from ..geofence import fence_items
from ..link import check_url, open_link
from ..monitor import LINK_LOST_S, _stream
from ..upload import upload

log = logging.getLogger(__name__)

DEFAULT_URL = "udpin://0.0.0.0:14540"
TELEMETRY_HZ = 10.0
VIEW_HZ = 5.0
GATES = ("link", "gps", "home", "armable", "battery", "home_distance")
# How long Connect waits to hear the vehicle: the operator may press Connect and then power the
# vehicle on (and a simulator loading its scene on a busy laptop took over 20 s, the CLI's
# default); Disconnect stops the wait.
DISCOVER_S = 120.0
# Message rates asked of the vehicle (Hz of its clock), as a GCS does: PX4 sends position at
# up to 50 Hz on the API link, ×10 in SITL at ×10, and the app and the flight monitor each
# subscribe to it; on a 2-core laptop MAVSDK then dropped thousands of callbacks ("a subscriber
# is not keeping up") and the PX4 upload took 47 s. 10 Hz is what the page shows.
STREAM_RATES_HZ = {"position": 10.0, "velocity_ned": 10.0, "battery": 1.0, "in_air": 2.0}
ACTIONS = ("hold", "resume", "rtl", "land")
# What the flight does after the flight log's record of this kind (``session.fly`` writes them
# as it goes): the page shows it from the moment Fly is pressed until the vehicle is in the air.
PHASES = {"session": "checking that the vehicle is ready (GPS, home, take-off spot)",
          "vehicle": "setting the vehicle's parameters",
          "params": "uploading the mission (read back and compared)",
          "upload": "checking the battery",
          "sortie_start": "arming",
          "start": "mission started: taking off"}
FOLLOW_LOG_S = 0.2


def time_to_finish_table(plan, items: list) -> list[float]:
    """(len(items) + 1,) estimated seconds from "item k is the current one" to landed at home
    (the last entry 0), as :func:`gcs.mission_items.sortie_time_s` estimates a sortie: the legs
    between its position items at the plan's speed, stopping where it holds, plus holds and
    captures. The leg into the current item counts in full (an upper bound by one leg)."""
    plan = as_plan(plan)
    home = np.asarray(plan.home_enu, float)
    home_alt = plan.home_geodetic[2]
    per_item = np.zeros(len(items) + 1)
    geo, owner, stops = [], [], [True]
    for k, it in enumerate(items):
        if it.command in (M.NAV_WAYPOINT, M.NAV_TAKEOFF):
            alt = it.z + home_alt if it.frame == M.FRAME_GLOBAL_RELATIVE_ALT else it.z
            geo.append((it.x / 1e7, it.y / 1e7, alt))
            hold = it.param1 if it.command == M.NAV_WAYPOINT else 0.0
            stops.append(it.command == M.NAV_TAKEOFF or hold > 0)
            owner.append(k)
            per_item[k] += hold
        elif it.command == M.IMAGE_START_CAPTURE:
            per_item[k] += CAPTURE_S
    if geo:
        g = np.asarray(geo)
        pts = np.vstack([home, plan.frame.to_enu(g[:, 0], g[:, 1], g[:, 2]), home])
        legs = leg_times_s(pts, np.asarray(stops + [True]), float(plan.vehicle.speed_m_s))
        np.add.at(per_item, owner, legs[:-1])          # the leg into each position item
        per_item[max(len(items) - 1, 0)] += legs[-1]   # the way home (the RTL item)
    per_item[len(items)] = 0.0
    return np.cumsum(per_item[::-1])[::-1].round(1).tolist()


class _CountingLog:
    """A FlightLog that also reports each ``download`` record (download progress)."""

    def __init__(self, flog: FlightLog, on_download):
        self.flog, self.on_download = flog, on_download

    def write(self, kind: str, **fields) -> dict:
        rec = self.flog.write(kind, **fields)
        if kind == "download":
            self.on_download(fields)
        return rec


def accepted_reasons(plan, accept_unchecked: bool) -> list[str]:
    """The unsafe reasons the operator may accept for ``plan`` (empty: it is safe); raises the
    CLI's refusal (InfeasiblePlan) for anything but an unchecked exploration survey, or for one
    that the operator has not confirmed."""
    from ..session import require_safe, unsafe_reasons
    reasons = unsafe_reasons(plan)
    unchecked = (plan.planner == "exploration" and plan.safety is not None
                 and all(r.startswith("not checked") for r in reasons))
    if reasons and not (accept_unchecked and unchecked):
        try:
            require_safe(plan)
        except PlanningError as exc:
            hint = ("confirm the unchecked exploration flight on the page" if unchecked else
                    "the app flies no unsafe plan")
            exc.args = (str(exc).split(" (--accept-unsafe")[0] + f" ({hint})",)
            raise
    return reasons


class VehicleSession:
    """The link, its telemetry and the vehicle operations; ``publish(dict)`` reaches the page."""

    def __init__(self, publish, frame_of, view=None):
        self.publish, self.frame_of, self.view = publish, frame_of, view
        self.url: str | None = None
        self.link = None
        self.task: asyncio.Task | None = None
        self.op: asyncio.Task | None = None
        self.op_name: str | None = None
        self.gates: dict[str, str] = {}
        self.tel = dict(lat_deg=math.nan, lon_deg=math.nan, alt_m=math.nan, rel_alt_m=math.nan,
                        heading_deg=math.nan, battery_pct=math.nan, mode="?", armed=False,
                        in_air=False)
        self.last_heard = 0.0
        self.flight = None                  # gcs.monitor.FlightState while flying
        self._failsafe_shown = None         # the gcs.failsafe.Failsafe last sent to the page
        self.last_status = ""
        self.plan_dir: Path | None = None   # the plan selected for flight
        self._view_busy = False
        # of the selected plan: usable flight time (s), home (ENU m), photos planned
        self.plan_facts: dict = {}
        self.phase: dict | None = None      # {"text", "level": busy | good | bad, "t"}
        self.summary: dict | None = None    # the last flight's (session.fly's summary)
        self.uploaded: dict | None = None   # the last verified upload
        self.download: dict | None = None   # {"photos", "expected", "done"}
        self._finish: tuple | None = None   # (the FlightState's items, time_to_finish_table)
        self._fly_plan = None

    # -- status --------------------------------------------------------------------------------
    @property
    def state(self) -> str:
        if self.task is None:
            return "disconnected"
        return "connected" if self.link is not None else "connecting"

    def snapshot(self) -> dict:
        f = self.flight
        return {"state": self.state, "url": self.url, "gates": dict(self.gates),
                "op": self.op_name, "flight": None if f is None else {
                    "current": f.current, "total": f.total, "reached": f.reached,
                    "captures": f.captures, "captures_total": f.captures_total,
                    # planned photos the camera never confirmed (gcs.monitor, where it says)
                    "missed": len(f.missed) if isinstance(getattr(f, "missed", None),
                                                          (list, tuple, set)) else None,
                    "sortie": f.sortie, "sorties": f.sorties, "gaps": f.gaps,
                    "finish_s": self._finish_s()},
                "phase": self.phase, "summary": self.summary, "uploaded": self.uploaded,
                "download": self.download, "plan": self.plan_facts,
                "telemetry": {k: self.tel[k] for k in ("mode", "armed", "in_air",
                                                       "battery_pct", "rel_alt_m")}}

    async def set_plan(self, plan_dir: Path | None) -> None:
        """The plan selected for flight: its folder, and what the telemetry is read against
        (usable flight time, home, photos planned)."""
        self.plan_dir = plan_dir
        self.plan_facts = {}
        if plan_dir is None:
            return

        def read() -> dict:
            with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
                plan = json.loads((plan_dir / "plan.json").read_text())
                v = plan.get("vehicle") or {}
                return {"name": plan_dir.name, "usable_flight_time_s":
                        v.get("usable_flight_time_s"), "home_enu_m": v.get("home_enu_m"),
                        "images": plan["metrics"].get("images")}
            return {"name": plan_dir.name}
        self.plan_facts = await asyncio.to_thread(read)

    def _set_phase(self, text: str, level: str = "busy") -> None:
        self.phase = {"text": text, "level": level, "t": time.time()}
        self.publish({"type": "phase", **self.phase})

    def _finish_s(self) -> float | None:
        f = self.flight
        if f is None or self._finish is None or self._finish[0] is not getattr(f, "items", None):
            return None
        table = self._finish[1]
        return table[min(max(int(f.current), 0), len(table) - 1)]

    def _gate(self, name: str, value: str) -> None:
        self.gates[name] = value
        self.publish({"type": "gate", "gate": name, "value": value})

    def _error(self, where: str, exc: BaseException) -> None:
        msg = str(exc) or type(exc).__name__
        log.error("%s: %s", where, msg)
        self.publish({"type": "error", "where": where, "message": msg})

    # -- connect -------------------------------------------------------------------------------
    def connect(self, url: str) -> None:
        check_url(url)
        if self.task is not None:
            raise LinkError(f"already {self.state} to {self.url}; disconnect first")
        self.url, self.gates = url, {g: "pending" for g in GATES}
        self.task = asyncio.create_task(self._run(url))

    async def disconnect(self) -> None:
        if self.op is not None and not self.op.done():
            raise LinkError(f"{self.op_name} in progress; land before disconnecting")
        task, self.task = self.task, None
        if task is not None:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
        self.gates, self.flight, self.phase = {}, None, None
        self.publish({"type": "vehicle", **self.snapshot()})

    async def _run(self, url: str) -> None:
        try:
            async with open_link(url, discover_timeout_s=DISCOVER_S) as link:
                self.link = link
                self.last_heard = time.time()
                self._gate("link", "ok")
                self.publish({"type": "vehicle", **self.snapshot()})
                async with asyncio.TaskGroup() as tg:
                    tg.create_task(self._rates(link))
                    tg.create_task(self._streams(link))
                    tg.create_task(self._publisher())
                    tg.create_task(self._gates(link))
        except asyncio.CancelledError:
            raise
        except Exception as exc:            # LinkError and MAVSDK's own: shown, logged
            self._gate("link", f"failed: {exc}")
            self._error("connect", exc)
        finally:
            self.link = None
            if self.task is asyncio.current_task():
                self.task = None
            self.publish({"type": "vehicle", **self.snapshot()})

    async def _rates(self, link) -> None:
        """Ask for STREAM_RATES_HZ; a vehicle that refuses keeps its own rates (logged)."""
        for name, hz in STREAM_RATES_HZ.items():
            try:
                async with asyncio.timeout(5):
                    await getattr(link.telemetry, f"set_rate_{name}")(hz)
            except asyncio.CancelledError:
                raise
            except Exception as exc:         # noqa: BLE001 - the simulator may not support it
                log.info("vehicle kept its %s rate (%s)", name, exc)

    async def _gates(self, link) -> None:
        for gate in ("gps", "home", "armable"):
            try:
                seen = await link.wait_ready(gates=(gate,))
            except LinkError as exc:
                self._gate(gate, f"failed: {exc}")
                return
            extra = f" ({seen.get('satellites')} satellites)" if gate == "gps" else ""
            self._gate(gate, "ok" + extra)
        with contextlib.suppress(Exception):
            b = await link.telemetry.battery()
            self._gate("battery", f"{b.remaining_percent:.0f} %")
        await self.check_home_distance()

    async def check_home_distance(self) -> None:
        from ..session import check_home, load_plan
        if self.link is None or self.plan_dir is None:
            return
        try:
            d = await check_home(self.link, load_plan(self.plan_dir))
            self._gate("home_distance", f"ok ({d:.1f} m from the plan's home)")
        except Exception as exc:
            self._gate("home_distance", f"failed: {exc}")

    async def _streams(self, link) -> None:
        t, tel = link.telemetry, self.tel

        def on_pos(p) -> None:
            self.last_heard = time.time()
            tel.update(lat_deg=p.latitude_deg, lon_deg=p.longitude_deg,
                       alt_m=p.absolute_altitude_m, rel_alt_m=p.relative_altitude_m)

        def setter(key, fn):
            return lambda v: tel.__setitem__(key, fn(v))

        def on_status(st) -> None:
            self.last_status = st.text
            self.publish({"type": "status_text", "text": st.text})

        async def guarded(gen, fn):
            try:
                await _stream(gen, fn)
            except asyncio.CancelledError:
                raise
            except Exception as exc:        # one stream failing must not end the link
                log.warning("telemetry stream ended: %s", exc)

        async with asyncio.TaskGroup() as tg:
            tg.create_task(guarded(t.subscribe_position(), on_pos))
            tg.create_task(guarded(t.subscribe_heading(), setter("heading_deg",
                                                                 lambda h: h.heading_deg)))
            tg.create_task(guarded(t.subscribe_battery(), setter("battery_pct",
                                                                 lambda b: b.remaining_percent)))
            tg.create_task(guarded(t.subscribe_flight_mode(), setter("mode", lambda m: m.name)))
            tg.create_task(guarded(t.subscribe_armed(), setter("armed", bool)))
            tg.create_task(guarded(t.subscribe_in_air(), setter("in_air", bool)))
            tg.create_task(guarded(t.subscribe_status_text(), on_status))

    async def _publisher(self) -> None:
        period, every = 1.0 / TELEMETRY_HZ, max(1, round(TELEMETRY_HZ / VIEW_HZ))
        k = 0
        while True:
            await asyncio.sleep(period)
            tel = dict(self.tel)
            enu = None
            frame = self.frame_of()
            if frame is not None and all(math.isfinite(tel[c]) for c in
                                         ("lat_deg", "lon_deg", "alt_m")):
                enu = [round(float(v), 2) for v in
                       frame.to_enu(tel["lat_deg"], tel["lon_deg"], tel["alt_m"])[0]]
            age = time.time() - self.last_heard
            f = self.flight
            pct, facts = tel["battery_pct"], self.plan_facts
            usable, home = facts.get("usable_flight_time_s"), facts.get("home_enu_m")
            # The readiness gate's battery follows the battery (it was read once, at connect).
            if math.isfinite(pct) and self.gates.get("battery", "").endswith("%") \
                    and self.gates["battery"] != f"{pct:.0f} %":
                self._gate("battery", f"{pct:.0f} %")
            msg = {"type": "telemetry", "t": time.time(), **tel, "enu": enu,
                   "link_up": age < LINK_LOST_S, "heard_s_ago": round(age, 2),
                   "op": self.op_name, "flight": self.snapshot()["flight"],
                   "battery_left_s": (round(pct / 100.0 * usable) if math.isfinite(pct)
                                      and usable else None),
                   "home_dist_m": (round(math.hypot(enu[0] - home[0], enu[1] - home[1]), 1)
                                   if enu is not None and home else None)}
            self.publish(msg)
            k += 1
            if self.view is not None and k % every == 0 and not self._view_busy:
                ns = SimpleNamespace(lat_deg=tel["lat_deg"], lon_deg=tel["lon_deg"],
                                     alt_m=tel["alt_m"], yaw_deg=tel["heading_deg"],
                                     sortie=getattr(f, "sortie", 0),
                                     items=list(getattr(f, "items", []) or []),
                                     reached=getattr(f, "reached", 0),
                                     captures=getattr(f, "captures", 0))
                self._view_busy = True
                task = asyncio.ensure_future(self.view.follow(ns))
                task.add_done_callback(self._view_done)

    def _view_done(self, task: asyncio.Task) -> None:
        self._view_busy = False
        if not task.cancelled() and task.exception() is not None:
            log.warning("3D view update failed: %s", task.exception())

    # -- operations ----------------------------------------------------------------------------
    def _start_op(self, name: str, coro) -> None:
        if self.link is None:
            coro.close()
            raise LinkError("no vehicle connected; connect first")
        if self.op is not None and not self.op.done():
            coro.close()
            raise LinkError(f"{self.op_name} is in progress; wait for it to finish")
        if self.plan_dir is None:
            coro.close()
            raise LinkError("no plan selected for flight; plan or select one")
        self.op_name = name

        async def run():
            try:
                await coro
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                self._error(name, exc)
            finally:
                self.op_name = None
                self.publish({"type": "vehicle", **self.snapshot()})
        self.op = asyncio.create_task(run())

    def start_upload(self, accept_unchecked: bool = False) -> None:
        self._start_op("upload", self._upload(self.plan_dir, accept_unchecked))

    async def _upload(self, plan_dir: Path, accept_unchecked: bool = False) -> None:
        from ..session import check_home, check_plan, load_plan
        plan = load_plan(plan_dir)
        accepted_reasons(plan, accept_unchecked)      # an unsafe plan is not flown
        sorties = M.build_sorties(plan)
        fence = fence_items(plan)
        check_plan(plan, sorties, fence)
        await check_home(self.link, plan)
        self.publish({"type": "sorties", "sorties": [
            {"sortie": k + 1, "items": len(s), "captures": len(M.capture_seqs(s)),
             "estimated_s": round(M.sortie_time_s(plan, s), 1)} for k, s in enumerate(sorties)]})
        self.uploaded = None
        rep = await upload(self.link, sorties[0], fence, progress=lambda f: self.publish(
            {"type": "upload", "progress": round(f, 3)}))
        self.uploaded = {"plan": plan_dir.name, "mission_items": rep.mission_items,
                         "fence_items": rep.fence_items, "t": time.time()}
        self.publish({"type": "upload", "progress": 1.0, "verified": True,
                      "plan": plan_dir.name,
                      "mission_items": rep.mission_items, "fence_items": rep.fence_items,
                      "upload_s": round(rep.upload_s, 2), "verify_s": round(rep.verify_s, 2)})

    def start_fly(self, accept_unchecked: bool = False, refly_missed: bool = False) -> None:
        self._start_op("fly", self._fly(self.plan_dir, accept_unchecked, refly_missed))

    async def _fly(self, plan_dir: Path, accept_unchecked: bool = False,
                   refly_missed: bool = False) -> None:
        from ..session import FlyOptions, fly, load_plan

        self._set_phase("checking the plan")
        plan = load_plan(plan_dir)
        accepted = accepted_reasons(plan, accept_unchecked)
        opts = FlyOptions(observer=self._on_tick, accept_unsafe=bool(accepted),
                          refly_missed=refly_missed)
        self.flight, self.summary, self.download = None, None, None
        self._failsafe_shown, self._finish, self._fly_plan = None, None, plan
        log_path = plan_dir / LOG_NAME
        follow = asyncio.create_task(self._follow_log(
            log_path, log_path.stat().st_size if log_path.exists() else 0))
        try:
            summary = await fly(plan_dir, self.url, opts, plan=plan, link=self.link)
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            self._set_phase(f"flight ended: {exc}", "bad")
            raise
        finally:
            follow.cancel()
            await asyncio.gather(follow, return_exceptions=True)
        self.summary = summary
        done = summary.get("complete") and summary["items_reached"] >= summary["items_total"]
        missed = summary.get("captures_missed") or []
        if missed and summary["items_reached"] >= summary["items_total"]:
            self._set_phase(f"flown to the end, but {len(missed)} of "
                            f"{summary['captures_planned']} photos were not confirmed by the "
                            "camera: check it, then \"Fly the missed photos\"", "bad")
        else:
            self._set_phase(f"flight complete: {summary['items_reached']}/{summary['items_total']} "
                        f"items, {summary['captures_confirmed']}/{summary['captures_planned']} "
                        "photos confirmed; download the photos" if done else
                        f"flight ended at item {summary['items_reached']}/"
                        f"{summary['items_total']}", "good" if done else "bad")
        self.publish({"type": "flown", "summary": summary, "flight": self.snapshot()["flight"]})

    async def _follow_log(self, path: Path, offset: int) -> None:
        """The flight's phase from the flight log as ``session.fly`` writes it (one JSON line
        per record, flushed): :data:`PHASES` until the vehicle is in the air; the log's
        warnings to the page."""
        buf = b""
        while True:
            await asyncio.sleep(FOLLOW_LOG_S)
            with contextlib.suppress(OSError):
                with path.open("rb") as fh:
                    fh.seek(offset)
                    chunk = fh.read()
                offset += len(chunk)
                buf += chunk
            *lines, buf = buf.split(b"\n")
            for line in lines:
                with contextlib.suppress(ValueError, AttributeError):
                    rec = json.loads(line)
                    kind = rec.get("kind")
                    if kind == "action" and rec.get("name") == "start":
                        kind = "start"
                    if kind in PHASES:
                        self._set_phase(PHASES[kind])
                    elif kind == "warning":
                        self.publish({"type": "status_text",
                                      "text": f"warning: {rec.get('message')}"})

    def _on_tick(self, state) -> None:
        """The monitor's tick while flying: the flight state for the page, and PX4's failsafe,
        once named (gcs.failsafe), sent to the page the moment it is (the line the terminal
        prints: cause, PX4's words, its reaction)."""
        self.flight = state
        items = getattr(state, "items", None)
        if items and self._fly_plan is not None and (self._finish is None
                                                     or self._finish[0] is not items):
            try:
                self._finish = (items, time_to_finish_table(self._fly_plan, items))
            except Exception as exc:            # noqa: BLE001 - a display figure, logged
                log.warning("time to finish not computed: %s", exc)
                self._finish = (items, [None] * (len(items) + 1))
        if (self.phase is not None and self.phase["text"] == PHASES["start"]
                and getattr(state, "in_air", False) and getattr(state, "current", 0) > 1):
            self._set_phase("flying the mission", "good")
        f = getattr(state, "failsafe", None)
        if f is not None and f is not self._failsafe_shown:
            self._failsafe_shown = f
            self.publish({"type": "failsafe", "line": f.line(), **f.record()})

    async def action(self, name: str) -> bool:
        from ..session import vehicle_action
        if name not in ACTIONS:
            raise LinkError(f"unknown action {name!r}; allowed: {', '.join(ACTIONS)}")
        if self.link is None:
            raise LinkError("no vehicle connected")
        with FlightLog(self.plan_dir / LOG_NAME) if self.plan_dir else contextlib.nullcontext(
                SimpleNamespace(write=lambda *a, **k: None)) as flog:
            ok = await vehicle_action(self.link, flog, name, "operator (gcs app)")
        self.publish({"type": "action", "name": name, "ok": ok})
        return ok

    def start_download(self) -> None:
        self._start_op("download", self._download(self.plan_dir))

    async def _download(self, plan_dir: Path) -> None:
        from ..photos import PHOTO_DIR, download_photos
        # The photos to expect: those the last flight confirmed, else the plan's.
        s = self.summary if self.summary and self.summary.get("plan_dir") == str(plan_dir) \
            else None
        expected = s["captures_taken"] if s else self.plan_facts.get("images")
        self.download = {"photos": 0, "expected": expected, "done": False}

        def on_file(rec: dict) -> None:
            if rec.get("file", "").lower().endswith((".jpg", ".jpeg")):
                self.download["photos"] += 1
                self.publish({"type": "download", "photos": self.download["photos"],
                              "expected": expected, "file": rec["file"]})
        with FlightLog(plan_dir / LOG_NAME) as flog:
            counts = await download_photos(self.link, plan_dir / PHOTO_DIR,
                                           _CountingLog(flog, on_file))
        photos = sorted(p.name for p in (plan_dir / PHOTO_DIR).glob("*.jpg"))
        self.download = {"photos": len(photos), "expected": expected, "done": True}
        self.publish({"type": "downloaded", "counts": counts, "photos": photos,
                      "plan": plan_dir.name, "expected": expected})
