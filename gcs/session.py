"""A flight session: plan directory + vehicle URL → sorties uploaded, flown, logged, photos fetched.

:func:`fly` is what ``gcs fly`` / ``gcs explore`` run: read the plan once into a typed
:class:`planning.plan_file.Plan` (passed on to everything below), refuse it when its safety
record is not ``safe`` unless the operator accepted it (:func:`require_safe`, before any link is
opened; the acceptance is logged), re-check it (items inside the geofence, captures complete,
every sortie within the item limit and the battery), connect
and pass the readiness gates, then per sortie: upload + verify, battery check, arm, start,
watch (:mod:`gcs.monitor`) until the vehicle has landed and disarmed. A failure while the
vehicle flies ends in RTL, logged (``action``), and the error is raised — unless PX4's own
failsafe has taken over (the monitor named it): then PX4 decides (an RTL without GPS, or a climb
on an empty battery, would be worse than its blind land or return). A sortie that ends before
its last item (a failsafe, someone else's mode change) raises :class:`SortieInterrupted`: one
line with the cause in PX4's words, the photos confirmed, the remedy and the item to resume
from, also in the flight log (``sortie_end``) and the summary. ``resume=True`` reads the flight
log and continues the interrupted sortie at its first item not reached (after a battery swap),
entering it from the transit altitude; it first checks the vehicle is ready again (GPS fix) and
stands on the take-off spot (:func:`check_position`), or says why not.

Photos count when the camera confirms them (:mod:`gcs.captures`): a sortie's captures without
a confirmation are ``captures_missed`` (with their items) in the summary and the log, and the
flight is not ``complete``; ``refly_missed=True`` (``gcs fly --refly-missed``) flies only those
again (:func:`gcs.mission_items.refly_sorties`).

After landing the photos are fetched over MAVLink FTP (:func:`gcs.photos.download_photos`).
:func:`gcs.simulator.demo_flight` flies a plan this way on our simulator (``gcs demo``).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Mapping

from planning.errors import InfeasiblePlan, InputError
from planning.plan_file import Plan, as_plan, read_plan

from . import mission_items as M
from .captures import Capture, CaptureLedger, listed_captures, missed_captures, sortie_captures
from .errors import LinkError, UploadRejected
from .flightlog import LOG_NAME, FlightLog, read_log, resume_point
from .geofence import Fence, fence_items
from .link import open_link
from .monitor import (FlightState, listen_photos, progress_handler, recover_photos,
                      render_view, watch_sortie)
from .photos import PHOTO_DIR, download_photos
from .upload import StatusTexts, plan_params, push_params, upload

log = logging.getLogger(__name__)

# Margin on the battery: a sortie starts only with this much more charge than it is estimated
# to use (the usable flight time already excludes the reserve).
BATTERY_MARGIN = 1.1
RTL_TIMEOUT_S = 5.0
# The vehicle's home may differ from the plan's by GNSS error and where it was put down.
HOME_TOLERANCE_M = 15.0


class SortieInterrupted(LinkError):
    """A sortie ended before its last item: the vehicle landed early (PX4's failsafe, someone
    else's mode change) or is in someone else's hands. ``record`` holds what the flight log's
    ``sortie_end`` and the summary say: the cause, the item to resume from, the photos
    confirmed."""

    def __init__(self, message: str, record: dict):
        super().__init__(message)
        self.record = record


@dataclass(frozen=True)
class FlyOptions:
    altitude_frame: str = "relative"
    gimbal: str = "manager"
    resume: bool = False
    refly_missed: bool = False      # fly only the captures the camera did not confirm (log)
    download: bool = False
    download_labels: bool = True    # the simulator's rendered label images, where it has them
    live: bool = False              # rich live view + keys (a terminal)
    prompt_between: bool = False    # ask for a battery swap between sorties
    speed_factor: float = 1.0       # of the vehicle's clock (simulator), for time-outs only
    ready_timeout_s: float = 30.0
    sortie_timeout_s: float | None = None   # default: 3 × estimate / speed factor + 120 s
    discover_timeout_s: float = 20.0
    observer: object = None         # callable(FlightState) per monitor tick, e.g. LivePreview.follow
    accept_unsafe: bool = False     # fly a plan whose safety check failed (the CLI confirms it)
    # after a failsafe or someone else's mode change, how long (wall s) the GCS follows a
    # vehicle that hovers off the mission before it stops watching (it never fights the pilot)
    stop_wait_s: float = 30.0


def load_plan(plan_dir: Path) -> Plan:
    """plan_dir/plan.json read once into a typed Plan (planning.plan_file: schema-validated,
    InputError naming the file and key otherwise); everything downstream takes this Plan."""
    return read_plan(plan_dir)


def unsafe_reasons(plan: Plan) -> list[str]:
    """Why the plan may not be flown as it is (empty: its safety check passed)."""
    if plan.safety is None:
        return ["plan.json carries no safety record (written by hand or before plans were "
                "checked): re-run the command that wrote it"]
    return [] if plan.safety.safe else list(plan.safety.reasons or ("marked unsafe",))


def require_safe(plan: Plan, accept_unsafe: bool = False) -> list[str]:
    """Refuse an unsafe plan (InfeasiblePlan, before any link is opened) unless the operator
    accepted it; returns the reasons accepted (empty for a safe plan)."""
    reasons = unsafe_reasons(plan)
    if reasons and not accept_unsafe:
        raise InfeasiblePlan("the plan is not safe to fly: " + "; ".join(reasons)
                             + " (--accept-unsafe to fly it anyway, after confirming)")
    return reasons


def check_plan(plan: Plan, sorties: list[list[M.RawItem]], fence: list[M.RawItem], *,
               captures: int | None = None) -> None:
    """Re-check the invariants that make a plan safe to fly (raise InfeasiblePlan).
    ``captures``: how many capture items the sorties must hold (default: the plan's images)."""
    f = Fence.from_items(fence)
    lat, lon, _ = plan.home_geodetic
    if not f.allows(lat, lon):
        raise InfeasiblePlan("home is outside the geofence's inclusion polygon; move home")
    v = plan.vehicle
    for k, items in enumerate(sorties):
        bad = f.violations(items)
        if bad:
            raise InfeasiblePlan(f"sortie {k + 1}: {bad[0]}")
        if len(items) > int(v.max_mission_items):
            raise InfeasiblePlan(f"sortie {k + 1} has {len(items)} items, more than "
                                 f"max_mission_items {v.max_mission_items}")
        t = M.sortie_time_s(plan, items)
        if t > float(v.usable_flight_time_s):
            raise InfeasiblePlan(f"sortie {k + 1} needs ~{t:.0f} s, more than the usable "
                                 f"flight time {v.usable_flight_time_s:.0f} s")
    planned = plan.images if captures is None else captures
    flown = sum(len(M.capture_seqs(s)) for s in sorties)
    if planned != flown:
        raise InfeasiblePlan(f"{planned} captures planned but {flown} in the mission items")


async def check_home(link, plan: Plan | Mapping) -> float:
    """The vehicle's home must be the plan's: items are relative to it and the fence around
    it. Returns the horizontal distance (m); raises LinkError beyond HOME_TOLERANCE_M."""
    plan = as_plan(plan)
    h = await link.telemetry.home()
    lat, lon, _ = plan.home_geodetic
    e = plan.frame.to_enu(h.latitude_deg, h.longitude_deg, h.absolute_altitude_m)[0]
    dist = float(((e[0] - plan.home_enu[0]) ** 2 + (e[1] - plan.home_enu[1]) ** 2) ** 0.5)
    if dist > HOME_TOLERANCE_M:
        raise LinkError(f"the vehicle's home ({h.latitude_deg:.6f}, {h.longitude_deg:.6f}) is "
                        f"{dist:.0f} m from the plan's home ({lat:.6f}, {lon:.6f}); put the "
                        "vehicle on the take-off spot (PX4 SITL: PX4_HOME_LAT/LON/ALT, see "
                        "docs/link.md)")
    return dist


async def check_position(link, plan: Plan | Mapping, *, rehomes: bool = True,
                         flog: FlightLog | None = None) -> float:
    """The vehicle must stand on the plan's take-off spot: PX4 resets its home where it arms,
    and a vehicle that its failsafe landed elsewhere (blind land) would take the mission, its
    fence and its RTL from there. Returns the horizontal distance (m); LinkError beyond
    HOME_TOLERANCE_M. ``rehomes`` False (a vehicle that keeps its home when armed elsewhere:
    our simulator, which reports a GENERIC autopilot): a ``warning`` instead."""
    plan = as_plan(plan)
    p = await link.telemetry.position()
    e = plan.frame.to_enu(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)[0]
    dist = float(((e[0] - plan.home_enu[0]) ** 2 + (e[1] - plan.home_enu[1]) ** 2) ** 0.5)
    if dist > HOME_TOLERANCE_M:
        lat, lon, _ = plan.home_geodetic
        where = (f"the vehicle stands {dist:.0f} m from the plan's take-off spot "
                 f"({p.latitude_deg:.6f}, {p.longitude_deg:.6f} against {lat:.6f}, {lon:.6f}; "
                 f"more than {HOME_TOLERANCE_M:.0f} m)")
        if rehomes:
            raise LinkError(f"{where}: carry it back to the take-off spot (PX4 sets its home "
                            "where it arms), then run the command again")
        msg = f"{where}; it keeps its home where it is armed, so it flies on from there"
        log.warning(msg)
        if flog is not None:
            flog.write("warning", message=msg)
    return dist


async def check_params(link, plan: Plan | Mapping, flog: FlightLog, console=None) -> dict:
    """Push the parameters the plan relies on (ceiling, RTL altitude, take-off altitude, fence
    action; :func:`gcs.upload.plan_params`), read each back and report it: logger, flight log
    (``params``) and console. A parameter the vehicle lacks is a ``warning`` record; an RTL
    altitude below the plan's highest waypoint (left as it was) too."""
    plan = as_plan(plan)
    wanted = plan_params(plan)
    got = await push_params(link, wanted)
    flog.write("params", **got)
    for p in wanted:
        if got.get(p.name) is None:
            flog.write("warning", message=f"the vehicle has no parameter {p.name} ({p.why}): "
                                          "not enforced on board")
    rtl = got.get("RTL_RETURN_ALT")
    top = max(w.alt_m for w in plan.waypoints) - plan.home_geodetic[2]
    if rtl is not None and rtl < top:
        # PX4's RTL (its failsafes' and the mission's last item) would fly home through the
        # building's height: a mission PX4 would end dangerously is not started
        msg = (f"RTL_RETURN_ALT {rtl:.1f} m is below the plan's highest waypoint ({top:.1f} m "
               f"above home; the transit altitude is {M.transit_altitude_m(plan):.1f} m): an "
               "RTL from beside the building would fly home through it; set RTL_RETURN_ALT on "
               "the vehicle to at least the transit altitude, then run the command again")
        flog.write("error", message=msg)
        raise LinkError(msg)
    if console is not None:
        console.print("vehicle parameters (read back): " + ", ".join(
            f"{k}={'missing' if v is None else v}" for k, v in got.items()))
    return got


# PX4's battery failsafe (COM_LOW_BAT_ACT): 0 warns only, 1 returns, 2 lands, 3 returns at the
# critical level and lands at the emergency one; it always lands at the emergency level.
FAILSAFE_BATTERY_PARAMS = ("BAT_CRIT_THR", "BAT_EMERGEN_THR", "COM_LOW_BAT_ACT")


async def battery_floor_pct(link) -> tuple[float, str]:
    """The battery level (%) at which the vehicle ends a mission by itself, and why: PX4's
    critical level (BAT_CRIT_THR) when COM_LOW_BAT_ACT returns or lands there, else its
    emergency level (BAT_EMERGEN_THR, it lands); (0, why) for a vehicle with neither.

    The plan's ``usable_flight_time_s`` is the time a full battery flies down to that level
    (the reserve below it is the autopilot's), so a sortie needing ``f`` of it starts only with
    ``floor + (100 - floor) · f · BATTERY_MARGIN`` %."""
    from .upload import _param_call
    vals = {}
    for name in FAILSAFE_BATTERY_PARAMS:
        get = link.param.get_param_int if name.startswith("COM") else link.param.get_param_float
        try:
            vals[name] = await _param_call(lambda g=get, n=name: g(n), name, "get_param")
        except (LinkError, UploadRejected):
            vals[name] = None
    act, crit, emerg = vals["COM_LOW_BAT_ACT"], vals["BAT_CRIT_THR"], vals["BAT_EMERGEN_THR"]
    if crit is not None and act in (1, 2, 3):
        return 100.0 * float(crit), f"BAT_CRIT_THR {crit:.2f} with COM_LOW_BAT_ACT {act}"
    if emerg is not None:
        return 100.0 * float(emerg), f"BAT_EMERGEN_THR {emerg:.2f}"
    return 0.0, "no battery failsafe parameters on the vehicle"


async def capture_feedback_wired(link) -> bool:
    """PX4's CAM_CAP_FBACK is 1: a camera on a trigger pin has its hot-shoe wired back, so the
    autopilot's CAMERA_IMAGE_CAPTURED is the camera's own feedback (:mod:`gcs.captures`)."""
    from .upload import _param_call
    try:
        v = await _param_call(lambda: link.param.get_param_int("CAM_CAP_FBACK"),
                              "CAM_CAP_FBACK", "get_param")
    except (LinkError, UploadRejected):
        return False
    return v == 1


def battery_needed_pct(floor_pct: float, estimated_s: float, usable_s: float) -> float:
    """Battery (%) a sortie of ``estimated_s`` needs at its start: the vehicle's own floor
    (:func:`battery_floor_pct`) plus its share of the usable time, with BATTERY_MARGIN."""
    return min(100.0, floor_pct + (100.0 - floor_pct) * estimated_s / usable_s * BATTERY_MARGIN)


async def _battery_swap_prompt(done: int) -> None:
    """Wait for Enter between sorties; end of input (the operator stops here) is an error that
    says how to go on, with sortie ``done`` logged as ended."""
    try:
        await asyncio.to_thread(input, f"Sortie {done} done. Swap the battery, then press Enter "
                                "to fly the next one.")
    except EOFError:
        raise LinkError(f"stopped after sortie {done} at the battery swap; run `gcs fly DIR URL "
                        f"--resume` to fly sortie {done + 1} and on") from None


async def wait_mode(link, mode: str, timeout_s: float) -> bool:
    """True once the vehicle reports flight mode ``mode`` within ``timeout_s``."""
    with contextlib.suppress(TimeoutError):
        async with asyncio.timeout(timeout_s):
            async for m in link.telemetry.subscribe_flight_mode():
                if m.name == mode:
                    return True
    return False


class _Keys:
    """Single-key commands from a terminal: p hold, r resume, h RTL, l land."""

    ACTIONS = {"p": "hold", "r": "resume", "h": "rtl", "l": "land"}

    def __init__(self, link, flog: FlightLog):
        self.link, self.flog = link, flog
        self.fd = None
        self.old = None
        self.tasks: set[asyncio.Task] = set()

    def __enter__(self) -> "_Keys":
        if not sys.stdin.isatty():
            return self
        import termios
        import tty
        self.fd = sys.stdin.fileno()
        self.old = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)
        asyncio.get_running_loop().add_reader(self.fd, self._on_key)
        return self

    def __exit__(self, *exc) -> None:
        if self.fd is None:
            return
        import termios
        asyncio.get_running_loop().remove_reader(self.fd)
        termios.tcsetattr(self.fd, termios.TCSADRAIN, self.old)

    def _on_key(self) -> None:
        name = self.ACTIONS.get(os.read(self.fd, 1).decode(errors="ignore").lower())
        if name:
            t = asyncio.ensure_future(self.do(name, "operator"))
            self.tasks.add(t)
            t.add_done_callback(self.tasks.discard)

    async def do(self, name: str, reason: str) -> None:
        await vehicle_action(self.link, self.flog, name, reason)


# Action → (call, the flight mode that shows it took effect).
_ACTIONS = {"hold": (lambda link: link.action.hold(), "HOLD"),
            "resume": (lambda link: link.mission_raw.start_mission(), "MISSION"),
            "rtl": (lambda link: link.action.return_to_launch(), "RETURN_TO_LAUNCH"),
            "land": (lambda link: link.action.land(), "LAND")}


async def vehicle_action(link, flog: FlightLog, name: str, reason: str) -> bool:
    """Send hold / resume / rtl / land; logged. A refused command whose flight mode shows up
    anyway within 1.5 s counts as done (MAVSDK's ActionServer, which our simulator is built on,
    refuses HOLD in its own ack while the vehicle switches)."""
    call, mode = _ACTIONS[name]
    # The monitor tells this mode change from someone else's (RC, another GCS) by it.
    with contextlib.suppress(AttributeError):
        link.commanded_mode = (mode, time.time())
    try:
        await call(link)
        flog.write("action", name=name, reason=reason)
        return True
    except Exception as exc:        # MAVSDK raises one error class per plugin
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(1.5):
                async for m in link.telemetry.subscribe_flight_mode():
                    if m.name == mode:
                        flog.write("action", name=name, reason=reason, acknowledged=False)
                        return True
        flog.write("action", name=name, reason=reason, failed=str(exc))
        log.error("%s refused by the vehicle: %s", name, exc)
        return False


async def _safe_action(link, flog: FlightLog, reason: str) -> None:
    """RTL after a failure in flight; logged whether or not the vehicle accepts it."""
    try:
        async with asyncio.timeout(RTL_TIMEOUT_S):
            ok = await vehicle_action(link, flog, "rtl", reason)
        log.error("%s RTL: %s", "sent" if ok else "could not send", reason)
    except BaseException as exc:       # noqa: BLE001 - best effort while failing
        flog.write("action", name="rtl", reason=reason, failed=repr(exc))
        log.error("RTL after failure not acknowledged (%r); the vehicle's failsafe decides", exc)


async def _wait_battery(link, needed_pct: float, timeout_s: float) -> float:
    async with asyncio.timeout(timeout_s):
        async for b in link.telemetry.subscribe_battery():
            if b.remaining_percent >= needed_pct:
                return b.remaining_percent


# How long a started mission may take to show up as the MISSION flight mode.
MISSION_MODE_TIMEOUT_S = 5.0


async def command(link, fn, call: str, *, expect_mode: str | None = None) -> None:
    """A vehicle command; its refusal becomes UploadRejected with the vehicle's result and the
    status text it sent with it (why), where one came within a second. With ``expect_mode``
    an acknowledged command whose flight mode never shows up is a refusal too (PX4 acks the
    mission start of a mission that failed its check, then says "Switching to Mission is
    currently not available")."""
    async with StatusTexts(link) as heard:
        def why() -> str:
            return (heard.refusals(("refus", "reject", "deni", "not available", "fail"))
                    or heard.texts or [""])[-1]
        try:
            await fn()
        except Exception as exc:
            result = getattr(getattr(exc, "result", None), "name", type(exc).__name__)
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(1.0):
                    while not heard.refusals(("refus", "reject", "deni")):
                        await asyncio.sleep(0.05)
            raise UploadRejected(result, call, why()) from None
        if expect_mode is not None and not await wait_mode(link, expect_mode,
                                                           MISSION_MODE_TIMEOUT_S):
            raise UploadRejected("DENIED", call, why() or f"the vehicle never switched to "
                                 f"{expect_mode}")


async def _fly_sortie(link, plan, flog, k, n_sorties, items, origin, opts: FlyOptions,
                      console=None, captures: list[Capture] | None = None,
                      autopilot_feedback: bool = False) -> FlightState:
    fence = fence_items(plan)
    rep = await upload(link, items, fence)
    flog.write("upload", sortie=k, mission_items=rep.mission_items, fence_items=rep.fence_items,
               upload_s=round(rep.upload_s, 3), verify_s=round(rep.verify_s, 3))
    est = M.sortie_time_s(plan, items)
    usable = float(plan.vehicle.usable_flight_time_s)
    floor, why = await battery_floor_pct(link)
    needed = battery_needed_pct(floor, est, usable)
    try:
        pct = await _wait_battery(link, needed, 5.0 if not opts.prompt_between else 60.0)
    except TimeoutError:
        b = await link.telemetry.battery()
        raise LinkError(f"battery at {b.remaining_percent:.0f} %, sortie {k + 1} needs about "
                        f"{needed:.0f} % (~{est:.0f} s of the usable {usable:.0f} s, above "
                        f"the {floor:.0f} % at which the vehicle ends the mission itself: "
                        f"{why}): swap the battery, then `gcs fly DIR URL --resume`") from None
    flog.write("sortie_start", sortie=k, items=len(items),
               captures=len(M.capture_seqs(items)), estimated_s=round(est, 1),
               battery_needed_pct=round(needed, 1), battery_floor_pct=round(floor, 1),
               start_seq=origin[0] if origin and origin[0] is not None else 0,
               battery_pct=round(pct, 1))
    state = FlightState(sortie=k, sorties=n_sorties, items=items, origin=origin,
                        total=len(items), captures_total=len(M.capture_seqs(items)),
                        ledger=CaptureLedger(captures or [], flog, k,
                                             autopilot_feedback=autopilot_feedback))
    t0 = time.time()
    keys = _Keys(link, flog)
    live = None
    photos = asyncio.ensure_future(listen_photos(link, state))
    try:
        await command(link, link.action.arm, "arm")
        state.armed = True
        await command(link, link.mission_raw.start_mission, "start_mission",
                      expect_mode="MISSION")
        flog.write("action", name="start", reason="sortie", sortie=k)
        state.mode = "MISSION"          # command() saw it
        timeout = opts.sortie_timeout_s or 3.0 * est / max(opts.speed_factor, 1e-3) + 120.0
        on_tick = None
        if opts.live and console is not None:
            from rich.live import Live
            live = Live(render_view(state), console=console, refresh_per_second=4)
            live.start()
            on_tick = lambda s: live.update(render_view(s))     # noqa: E731
        if opts.observer is not None:
            first = on_tick

            def on_tick(s, _first=first):
                if _first is not None:
                    _first(s)
                try:
                    opts.observer(s)
                except Exception:                                   # a viewer never stops a flight
                    log.exception("flight observer failed")
        say = None
        if console is not None:       # PX4's words verbatim, not read as rich markup
            def say(line: str) -> None:
                console.print(line, style="bold red", markup=False, highlight=False)
        with keys if opts.live else contextlib.nullcontext():
            try:
                await watch_sortie(link, state, flog, timeout_s=timeout, on_tick=on_tick,
                                   say=say, stop_wait_s=opts.stop_wait_s)
                await recover_photos(link, state)
            except TimeoutError:
                raise LinkError(f"sortie {k + 1} not finished after {timeout:.0f} s (link "
                                f"{'up' if state.link_up else 'lost'}, item {state.current}/"
                                f"{state.total}); the vehicle's failsafe is in charge") from None
    except BaseException as exc:
        # After PX4's own failsafe an RTL from the GCS would overrule it (a return without
        # GPS, a climb on an empty battery): PX4 decides.
        if (state.in_air or state.armed) and state.failsafe is None:
            await _safe_action(link, flog, f"{type(exc).__name__}: {exc}")
        raise
    finally:
        photos.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await photos
        if live is not None:
            live.stop()
    if not state.complete:
        state.close_captures()
        raise _interrupted(flog, state, k, time.time() - t0)
    # Landed and disarmed: whatever the vehicle did not report is done too (PX4 stays on RTL).
    progress_handler(state, flog)(SimpleNamespace(current=len(items), total=len(items)))
    state.close_captures()
    flog.write("sortie_end", sortie=k, reached=state.reached, captures=state.captures,
               captures_reached=state.captures_reached, missed=state.missed,
               flight_s=round(time.time() - t0, 2),
               vehicle_flight_s=round(state.vehicle_flight_s, 2), gaps=state.gaps,
               interrupted=False)
    return state


def _missed_records(state: FlightState) -> list[dict]:
    """The sortie's missed captures as the summary lists them."""
    if state.ledger is None:
        return []
    return [{"sortie": state.sortie, **c.record(), "why": c.missed} for c in state.ledger.missed]


def _interrupted(flog: FlightLog, state: FlightState, k: int, flight_s: float
                 ) -> SortieInterrupted:
    """The sortie ended before its last item: ``sortie_end`` (interrupted, with the cause, the
    item to resume from and the photos confirmed) written, and the error that says it."""
    # the first planned item not reached (a resumed sortie's own take-off and entry have none)
    nxt = next((o for o in state.origin[state.reached:] if o is not None), None)
    f = state.failsafe
    where = "landed" if state.landed else f"is in {state.mode} (the GCS stopped following it)"
    if f is not None:
        why = f"{f.cause.what} (PX4: \"{f.said}\", then {f.mode})"
        remedy = f.cause.remedy
    else:
        why = ("no failsafe the GCS recognised (the vehicle's last status text: "
               f"\"{state.last_status or '-'}\")")
        remedy = "find out why from the flight log's status_text records"
    rec = {"cause": f.cause.name if f is not None else "unknown",
           "failsafe": f.record() if f is not None else None,
           "resume_item": [k, nxt], "captures_confirmed": state.captures,
           "captures_planned": state.captures_total,
           "captures_missed": _missed_records(state),
           "captures_reached": state.captures_reached}
    flog.write("sortie_end", sortie=k, reached=state.reached, captures=state.captures,
               missed=state.missed, flight_s=round(flight_s, 2), vehicle_flight_s=round(state.vehicle_flight_s, 2),
               gaps=state.gaps, interrupted=True, **rec)
    return SortieInterrupted(
        f"sortie {k + 1} ended early, the vehicle {where} at item {state.current}/"
        f"{state.total}: {why}; {state.captures} of {state.captures_total} photos of the sortie "
        f"confirmed; {remedy}, then run `gcs fly DIR URL --resume` to continue at item {nxt}",
        {**rec, "reached": state.reached})


def _count_captures(summary: dict, reached: int, confirmed: int, missed: list[dict]) -> None:
    summary["captures_reached"] += reached
    summary["captures_confirmed"] += confirmed
    summary["captures_taken"] = summary["captures_confirmed"]
    summary["captures_missed"] += missed


def _missed_remedy(summary: dict) -> str:
    """One line for a flight that came back without some of its photos."""
    m = summary["captures_missed"]
    which = ", ".join(str(r["capture"]) for r in m[:12]) + (" …" if len(m) > 12 else "")
    return (f"{len(m)} of {summary['captures_planned']} photos were not confirmed by the camera "
            f"(captures {which}; why: {m[0]['why']}): check the camera, then run "
            "`gcs fly DIR URL --refly-missed` to take only those again")


async def fly(plan_dir: Path, url: str, opts: FlyOptions = FlyOptions(), console=None, *,
              plan: Plan | None = None, link=None) -> dict:
    """Fly every sortie of plan_dir/plan.json on the vehicle at ``url``; returns the summary.
    ``plan``: that plan when the caller has read it already (it is read once). ``link``: an
    open :class:`gcs.link.Link` to fly on instead of connecting to ``url`` (``gcs app`` holds
    one link for the whole session)."""
    plan_dir = Path(plan_dir)
    plan = plan if plan is not None else load_plan(plan_dir)
    accepted = require_safe(plan, opts.accept_unsafe)
    sorties = M.build_sorties(plan, altitude_frame=opts.altitude_frame, gimbal=opts.gimbal)
    check_plan(plan, sorties, fence_items(plan))
    log_path = plan_dir / LOG_NAME
    start = (0, 0)
    refly: list[tuple[list[M.RawItem], list[int]]] | None = None
    if opts.refly_missed:
        if opts.resume:
            raise InputError("--resume and --refly-missed cannot be combined: resume the "
                             "interrupted flight first, then fly the missed photos",
                             key="refly_missed")
        todo = missed_captures(read_log(log_path))
        if not todo:
            raise InputError("nothing to fly again: every capture the flight log shows "
                             "reached was confirmed by the camera (or none was logged)",
                             source=str(log_path))
        refly = M.refly_sorties(plan, todo, altitude_frame=opts.altitude_frame,
                                gimbal=opts.gimbal)
        sorties = [r[0] for r in refly]
        check_plan(plan, sorties, fence_items(plan), captures=len(todo))
    elif opts.resume:
        rp = resume_point(read_log(log_path))
        if rp is None:
            raise InputError("nothing to resume: the last flight of this plan finished (or "
                             "none was logged)", source=str(log_path))
        start = rp
        if start[0] >= len(sorties):
            raise InputError("nothing to resume: every sortie was flown", source=str(log_path))
    n_images = sum(len(M.capture_seqs(s)) for s in sorties)
    # captures_taken: the confirmed photos under the name older summaries used
    summary = {"plan_dir": str(plan_dir), "url": url, "sorties": len(sorties),
               "items_total": sum(len(s) for s in sorties), "items_reached": 0,
               "captures_planned": n_images, "captures_reached": 0, "captures_confirmed": 0,
               "captures_missed": [], "captures_taken": 0, "photos_downloaded": 0,
               "flight_time_s": 0.0, "vehicle_flight_time_s": 0.0, "link_gaps": 0,
               "log": str(log_path), "complete": False,
               "estimated_flight_time_s": round(sum(M.sortie_time_s(plan, s) for s in sorties),
                                                1)}
    with FlightLog(log_path) as flog:
        flog.write("session", plan=str(plan_dir / "plan.json"), url=url, sorties=len(sorties),
                   images=n_images, resume=list(start) if opts.resume else None,
                   refly=[c for r in refly for c in r[1]] if refly is not None else None,
                   altitude_frame=opts.altitude_frame, gimbal=opts.gimbal)
        if accepted:
            flog.write("unsafe_accepted", reasons=accepted)
        try:
            async with (contextlib.nullcontext(link) if link is not None else
                        open_link(url, discover_timeout_s=opts.discover_timeout_s)) as link:
                try:
                    ready = await link.wait_ready(timeout_s=opts.ready_timeout_s)
                    info = await link.vehicle_info()
                    flog.write("vehicle", **info, ready=ready)
                    await check_home(link, plan)
                    await check_position(link, plan, flog=flog,
                                         rehomes=info.get("autopilot") != "GENERIC")
                except LinkError as exc:
                    if not opts.resume:
                        raise
                    raise LinkError(f"cannot resume at sortie {start[0] + 1}, item {start[1]}: "
                                    f"{exc}") from None
                summary["params"] = await check_params(link, plan, flog, console)
                camera = [None]         # the component that confirmed photos (downloads)
                hotshoe = await capture_feedback_wired(link)
                for k in range(start[0], len(sorties)):
                    items, origin = sorties[k], list(range(len(sorties[k])))
                    if opts.resume and k == start[0] and start[1] > 0:
                        items, origin = M.resume_items(plan, sorties[k], start[1],
                                                       altitude_frame=opts.altitude_frame,
                                                       gimbal=opts.gimbal)
                    caps = (listed_captures(plan, items, refly[k][1]) if refly is not None
                            else sortie_captures(plan, sorties, k, items, origin))
                    if k > start[0] and opts.prompt_between:
                        await _battery_swap_prompt(k)
                    st = await _fly_sortie(link, plan, flog, k, len(sorties), items, origin,
                                           opts, console, caps, hotshoe)
                    camera[0] = st.ledger.camera if st.ledger.camera is not None else camera[0]
                    summary["items_reached"] += st.reached
                    _count_captures(summary, st.captures_reached, st.captures,
                                    _missed_records(st))
                    summary["flight_time_s"] += time.time() - st.started
                    if math.isfinite(st.vehicle_flight_s):     # vehicles without SYSTEM_TIME
                        summary["vehicle_flight_time_s"] += st.vehicle_flight_s
                    summary["link_gaps"] += st.gaps
                if opts.download:
                    got = await download_photos(link, plan_dir / PHOTO_DIR, flog,
                                                labels=opts.download_labels,
                                                component=camera[0])
                    summary["photos_downloaded"] = got["present"]
                    summary["download"] = got
            # every sortie flown to its end, and every photo confirmed by the camera
            summary["complete"] = not summary["captures_missed"]
            if summary["captures_missed"]:
                summary["remedy"] = _missed_remedy(summary)
            summary["flight_time_s"] = round(summary["flight_time_s"], 2)
            summary["vehicle_flight_time_s"] = round(summary["vehicle_flight_time_s"], 2)
        except BaseException as exc:
            if isinstance(exc, SortieInterrupted):
                r = exc.record
                summary["items_reached"] += r["reached"]
                _count_captures(summary, r.get("captures_reached", 0), r["captures_confirmed"],
                                r.get("captures_missed", []))
                summary.update(cause=r["cause"], failsafe=r["failsafe"],
                               resume_item=r["resume_item"])
            flog.write("error", message=f"{type(exc).__name__}: {exc}")
            raise
        finally:
            flog.write("summary", **summary)
    return summary
