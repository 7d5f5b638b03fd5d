"""Watch a flying sortie: telemetry streams → flight state, flight log and a live terminal view.

:func:`watch_sortie` runs the vehicle's streams (position, velocity, battery, flight mode,
armed, in-air, status text, mission progress) as tasks of one ``asyncio.TaskGroup`` and
returns when the sortie is over (every item done and the vehicle disarmed on the ground) or
raises ``TimeoutError``. Each stream's async generator is closed in ``finally``; cancellation is
re-raised.

PX4's failsafes: the vehicle's status texts, events and flight modes are fed to a
:class:`gcs.failsafe.Diagnoser`, which names the cause in one line (``failsafe`` record, the
logger, the console); a mode change nobody explains is someone else's (``mode_taken``).

Photos: a capture counts when the camera confirms it (CAMERA_IMAGE_CAPTURED from a camera
component, heard by :func:`listen_photos` from before the arming, matched to its capture item
by :class:`gcs.captures.CaptureLedger`; lost ones asked for again, :func:`request_photos`), not
when the mission passes the item; ``captures`` is the confirmed count, ``captures_reached`` the items
passed, ``missed`` the plan capture numbers whose photo did not come.

Link loss: when no position arrives for :data:`LINK_LOST_S`, a ``link_lost`` record is written
and the view says so; the vehicle flies on under its own failsafe. MAVSDK keeps listening on
the connection and rediscovers the vehicle when it is heard again; the first position after
the gap writes ``link_restored`` with the gap length, and items the vehicle completed meanwhile
are logged as ``inferred``.

:func:`render_view` turns a :class:`FlightState` into a rich renderable (pure).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from dataclasses import dataclass, field

from rich.console import Group
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

from . import mavlink_ids as mav
from . import mission_items as M
from .captures import CaptureLedger
from .failsafe import DESCENDING_MODES, LINK_BACK_WINDOW_S, Diagnoser, Failsafe, commanded
from .flightlog import FlightLog

log = logging.getLogger(__name__)

LINK_LOST_S = 2.0
TELEMETRY_LOG_HZ = 10.0
LANDED_CONFIRM_S = 1.0
REREQUEST_S = 2.0           # how often lost photo confirmations are asked for again
RECOVER_S = 4.0             # after landing, how long the GCS asks for the ones still missing
@dataclass
class FlightState:
    """What the operator sees; written only by the monitor's tasks."""

    sortie: int = 0
    sorties: int = 1
    items: list = field(default_factory=list)           # RawItem of the sortie on the vehicle
    origin: list = field(default_factory=list)          # per item: seq in the planned sortie
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_m: float = math.nan
    rel_alt_m: float = math.nan
    ground_speed_m_s: float = math.nan
    battery_pct: float = math.nan
    mode: str = "?"
    armed: bool = False
    in_air: bool = False
    current: int = 0
    total: int = 0
    reached: int = 0
    captures: int = 0                   # photos confirmed by the camera
    captures_total: int = 0
    captures_reached: int = 0           # capture items the mission passed
    missed: list = field(default_factory=list)       # plan capture numbers without a photo
    # the capture items and their confirmations; None: nothing is confirmed (no camera watched)
    ledger: CaptureLedger | None = None
    link_up: bool = True
    last_heard: float = field(default_factory=time.time)
    gaps: int = 0
    last_status: str = ""
    positions: int = 0
    started: float = field(default_factory=time.time)

    airborne_seen: bool = False
    restored_at: float = 0.0
    # The vehicle's own clock (SYSTEM_TIME.time_boot_ms, s): simulated time on PX4 SITL and on
    # our simulator, so a flight's length can be judged apart from how fast the machine ran.
    clock_first_s: float = math.nan
    clock_s: float = math.nan
    # PX4's failsafe that ended (or warned in) this sortie, as announced (Diagnoser); None: none
    failsafe: Failsafe | None = None
    # when the vehicle left MISSION for a mode in which it does not come down by itself
    off_mission_since: float | None = None

    def count_photos(self) -> None:
        """``captures`` and ``missed`` from the ledger."""
        if self.ledger is not None:
            self.captures = self.ledger.confirmed
            self.missed = [c.capture for c in self.ledger.missed]

    def close_captures(self) -> None:
        """The sortie is over: every reached capture not confirmed is missed for good."""
        if self.ledger is not None:
            self.ledger.close()
            self.count_photos()

    @property
    def vehicle_flight_s(self) -> float:
        """Vehicle-clock seconds from the mission start (first clock heard) to now / landed."""
        return self.clock_s - self.clock_first_s

    @property
    def landed(self) -> bool:
        """Disarmed on the ground after having flown."""
        return self.airborne_seen and not self.armed and not self.in_air

    @property
    def complete(self) -> bool:
        """Every item done (PX4 may leave ``current`` on its last item, the RTL)."""
        return self.total > 0 and self.current >= self.total - 1

    @property
    def done(self) -> bool:
        """The sortie is over: landed, with every item done or interrupted (battery RTL)."""
        return self.landed


def render_view(s: FlightState) -> Group:
    """A rich renderable of the flight state (pure)."""
    t = Table.grid(padding=(0, 2))
    t.add_column(justify="right", style="bold")
    t.add_column()
    cur = s.items[s.current] if 0 <= s.current < len(s.items) else None
    cur_txt = f"{s.current}/{s.total}" + (f"  (command {cur.command})" if cur else "")
    link = Text("up", style="green") if s.link_up else Text(
        f"LOST {time.time() - s.last_heard:.0f} s", style="bold red")
    rows = [("sortie", f"{s.sortie + 1}/{s.sorties}"), ("item", cur_txt),
            ("position", f"{s.lat_deg:.7f}, {s.lon_deg:.7f}"),
            ("altitude", f"{s.rel_alt_m:.1f} m rel, {s.alt_m:.1f} m AMSL"),
            ("speed", f"{s.ground_speed_m_s:.1f} m/s"), ("battery", f"{s.battery_pct:.0f} %"),
            ("mode", f"{s.mode}{'  armed' if s.armed else ''}{'  in air' if s.in_air else ''}"),
            ("link", link), ("vehicle says", s.last_status or "-"),
            ("keys", "p pause (hold)  r resume  h RTL  l land")]
    if s.failsafe is not None:
        rows.insert(-1, ("failsafe", Text(s.failsafe.line(), style="bold red")))
    for k, v in rows:
        t.add_row(k, v)
    bars = Table.grid(padding=(0, 2))
    bars.add_column(justify="right", style="bold")
    bars.add_column(width=40)
    bars.add_column()
    bars.add_row("items", ProgressBar(total=max(1, s.total), completed=s.reached),
                 f"{s.reached}/{s.total}")
    bars.add_row("photos", ProgressBar(total=max(1, s.captures_total), completed=s.captures),
                 Text(f"{s.captures}/{s.captures_total} confirmed")
                 + (Text(f"  {len(s.missed)} missed", style="bold red") if s.missed else ""))
    return Group(bars, t)


async def _stream(gen, on_value) -> None:
    """Feed every value of an async generator to ``on_value``; always close the generator."""
    try:
        async for v in gen:
            on_value(v)
    finally:
        with contextlib.suppress(Exception):
            await gen.aclose()


def position_handler(state: FlightState, flog: FlightLog):
    last_log = [0.0]

    def on_position(p) -> None:
        now = time.time()
        if not state.link_up:
            gap = now - state.last_heard
            state.link_up = True
            state.restored_at = now
            flog.write("link_restored", gap_s=round(gap, 2), sortie=state.sortie)
            log.warning("link restored after %.1f s", gap)
        state.last_heard = now
        state.positions += 1
        state.lat_deg, state.lon_deg = p.latitude_deg, p.longitude_deg
        state.alt_m, state.rel_alt_m = p.absolute_altitude_m, p.relative_altitude_m
        if now - last_log[0] >= 1.0 / TELEMETRY_LOG_HZ:
            last_log[0] = now
            flog.write("telemetry", lat_deg=state.lat_deg, lon_deg=state.lon_deg,
                       alt_m=round(state.alt_m, 2), rel_alt_m=round(state.rel_alt_m, 2),
                       ground_speed_m_s=round(state.ground_speed_m_s, 2),
                       battery_pct=round(state.battery_pct, 1), mode=state.mode,
                       armed=state.armed, in_air=state.in_air, current=state.current,
                       vehicle_clock_s=state.clock_s)
    return on_position


def progress_handler(state: FlightState, flog: FlightLog):
    def on_progress(p) -> None:
        state.total = p.total
        new = p.current
        # Completed while we could not hear the vehicle: reported in a jump after the gap.
        gap = not state.link_up or time.time() - state.restored_at < 1.0
        # Items between the last current and the new one were completed (reached) in order.
        for seq in range(state.reached, min(new, len(state.items))):
            it = state.items[seq]
            orig = state.origin[seq] if seq < len(state.origin) else seq
            rec = {"sortie": state.sortie, "seq": orig, "mission_seq": seq,
                   "command": it.command}
            if gap:
                rec["inferred"] = True
            flog.write("item", **rec)
            if it.command == M.IMAGE_START_CAPTURE:
                state.captures_reached += 1
                c = state.ledger.reached(seq) if state.ledger is not None else None
                flog.write("capture", sortie=state.sortie, seq=orig, n=state.captures_reached,
                           capture=None if c is None else c.capture)
        state.reached = max(state.reached, min(new, len(state.items)))
        state.current = new
    return on_progress


async def listen_photos(link, state: FlightState) -> None:
    """Feed every CAMERA_IMAGE_CAPTURED (and the camera's CAMERA_CAPTURE_STATUS) to the
    state's ledger until cancelled. Started before the vehicle is armed (a first photo can come
    before the watch of the sortie begins)."""
    def on_photo(msg) -> None:
        if state.ledger is not None:
            state.ledger.on_message(msg, state.current)
            state.count_photos()

    def on_status(msg) -> None:
        if state.ledger is not None:
            with contextlib.suppress(ValueError, KeyError, TypeError):
                state.ledger.image_count = int(json.loads(msg.fields_json)["image_count"])
    async with asyncio.TaskGroup() as tg:
        tg.create_task(_stream(link.direct.subscribe_message("CAMERA_IMAGE_CAPTURED"), on_photo))
        tg.create_task(_stream(link.direct.subscribe_message("CAMERA_CAPTURE_STATUS"),
                               on_status))


async def _request_message(link, camera: int | None, message_id: int, index: int = 0) -> None:
    from mavsdk.asyncio.plugins.mavlink_direct import MavlinkMessage
    comp = camera if camera is not None else mav.COMP_ID_CAMERA
    sysid = 1
    with contextlib.suppress(Exception):
        sysid = await link.system.get_system_id()
    fields = {"target_system": sysid, "target_component": comp,
              "command": mav.REQUEST_MESSAGE, "confirmation": 0, "param1": float(message_id),
              "param2": float(index), "param3": 0.0, "param4": 0.0, "param5": 0.0,
              "param6": 0.0, "param7": 0.0}
    with contextlib.suppress(Exception):
        await link.direct.send_message(MavlinkMessage(
            message_name="COMMAND_LONG", system_id=0, component_id=0, target_system_id=sysid,
            target_component_id=comp, fields_json=json.dumps(fields)))


async def request_photos(link, state: FlightState, *, ended: bool = False) -> list[int]:
    """Ask the camera again for the confirmations of overdue captures (MAV_CMD_REQUEST_MESSAGE:
    CAMERA_IMAGE_CAPTURED by image index, the camera protocol's way to recover lost ones;
    first its CAMERA_CAPTURE_STATUS when no index was heard). Answers arrive on
    :func:`listen_photos`'s streams. Returns the indices asked for."""
    lg = state.ledger
    if lg is None or not lg.unconfirmed(ended=ended):
        return []
    await _request_message(link, lg.camera, mav.MSG_ID_CAMERA_CAPTURE_STATUS)
    wanted = lg.wanted_indices(ended=ended)
    for i in wanted:
        await _request_message(link, lg.camera, mav.MSG_ID_CAMERA_IMAGE_CAPTURED, i)
    if wanted:
        log.info("asked the camera again for photo(s) %s", wanted)
    return wanted


async def recover_photos(link, state: FlightState, timeout_s: float = RECOVER_S) -> None:
    """The sortie is over: ask for the confirmations still missing until they come or
    ``timeout_s`` passes without one (a link gap may have swallowed them while the camera
    worked, or the camera is still writing its last photos)."""
    if state.ledger is None or not state.ledger.unconfirmed(ended=True):
        return
    # a camera may still be writing the last shots (a queue behind a fast flight): the window
    # starts again with every confirmation that comes
    lg = state.ledger
    heard, end = lg.confirmed, time.time() + timeout_s
    while time.time() < end and lg.unconfirmed(ended=True):
        await request_photos(link, state, ended=True)
        await asyncio.sleep(REREQUEST_S / 2)
        if lg.confirmed > heard:
            heard, end = lg.confirmed, time.time() + timeout_s
    state.count_photos()


_EVENT_LEVELS = {"EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING"}


async def watch_sortie(link, state: FlightState, flog: FlightLog, *, timeout_s: float,
                       on_tick=None, say=None, stop_wait_s: float = 30.0) -> FlightState:
    """Monitor until the sortie is over; ``on_tick(state)`` runs ~10×/s (live view).

    Over: landed and disarmed, or (after a failsafe or someone else's mode change) ``stop_wait_s``
    in a mode in which the vehicle does not come down by itself (HOLD, position control):
    the GCS stops following it, it does not fight whoever flies it. ``say(line)``: where
    the failsafe announcements go besides the log (the console)."""
    t = link.telemetry

    def set_(name, fn=lambda v: v):
        return lambda v: setattr(state, name, fn(v))

    def announce(f: Failsafe) -> None:
        state.failsafe = f
        now = time.time()
        seq = state.origin[state.current] if state.current < len(state.origin) else None
        flog.write("failsafe", sortie=state.sortie, current=state.current, seq=seq,
                   captures=state.captures, said_after_s=round(now - f.heard_t, 3),
                   **f.record())
        log.warning("%s", f.line())
        if say is not None:
            say(f.line())

    diag = Diagnoser(announce)
    if state.mode != "?":
        # MAVSDK reports a flight mode when the next HEARTBEAT comes (1 Hz), not when subscribed:
        # the mode the session saw before the watch began (MISSION, from the mission start)
        diag.on_mode(state.mode, time.time())

    def on_status(st) -> None:
        state.last_status = st.text
        flog.write("status_text", severity=st.type.name, text=st.text, sortie=state.sortie)
        diag.on_text(st.text, time.time())

    def on_event(e) -> None:
        level = getattr(e.log_level, "name", "")
        if level not in _EVENT_LEVELS:
            return
        flog.write("event", level=level, name=e.event_name, text=e.message, sortie=state.sortie)
        diag.on_text(e.message, time.time())

    def on_mode(m) -> None:
        now = time.time()
        state.mode = m.name
        # the mission's own RTL item, a mode the GCS asked for, the vehicle on the ground
        expected = (commanded(link, m.name, now) or not state.armed
                    or (m.name == "RETURN_TO_LAUNCH" and state.total > 0
                        and state.current >= state.total - 1))
        link_back = not state.link_up or (state.gaps > 0
                                          and now - state.restored_at < LINK_BACK_WINDOW_S)
        diag.on_mode(m.name, now, expected=expected, link_back=link_back,
                     flying=state.armed and state.in_air)

    def on_gps(g) -> None:
        if g.fix_type.value < 3 and state.armed and state.in_air:     # no 3D fix, flying
            diag.on_fact("gps_lost", f"GPS: {g.fix_type.name}, {g.num_satellites} satellites",
                         time.time())

    def on_in_air(v: bool) -> None:
        state.in_air = v
        state.airborne_seen = state.airborne_seen or v

    def on_clock(msg) -> None:
        with contextlib.suppress(ValueError, KeyError, TypeError):
            c = float(json.loads(msg.fields_json)["time_boot_ms"]) / 1000.0
            if state.done:
                return              # landed and disarmed: the flight's clock has stopped
            if not math.isfinite(state.clock_first_s):
                state.clock_first_s = c
            state.clock_s = c

    def on_velocity(v) -> None:
        state.ground_speed_m_s = math.hypot(v.north_m_s, v.east_m_s)


    asked = [0.0]

    async def watchdog() -> None:
        while True:                     # cancelled with the streams once the sortie is over
            await asyncio.sleep(0.1)
            if state.link_up and time.time() - state.last_heard > LINK_LOST_S:
                state.link_up = False
                state.gaps += 1
                flog.write("link_lost", last_heard_t=round(state.last_heard, 3),
                           sortie=state.sortie, current=state.current)
                log.warning("link lost (nothing heard for %.1f s); the vehicle flies on",
                            LINK_LOST_S)
            now = time.time()
            diag.tick(now, flying=state.armed and state.in_air)
            if state.ledger is not None and state.ledger.tick(now):
                state.count_photos()
            if state.ledger is not None and state.link_up and now - asked[0] >= REREQUEST_S \
                    and state.ledger.unconfirmed():
                asked[0] = now
                await request_photos(link, state)
            away = (state.failsafe is not None and state.in_air
                    and state.mode not in ("MISSION", *DESCENDING_MODES))
            state.off_mission_since = (state.off_mission_since or now) if away else None
            if on_tick is not None:
                on_tick(state)

    async def finished() -> None:
        # Landed for LANDED_CONFIRM_S with the link up: around a reconnection MAVSDK can report
        # disarmed / not in air for a moment before the vehicle's real state arrives.
        since = None
        while True:
            await asyncio.sleep(0.1)
            now = time.time()
            ok = state.done and state.link_up and now - state.restored_at > LANDED_CONFIRM_S
            since = (since or now) if ok else None
            if since is not None and now - since >= LANDED_CONFIRM_S:
                return
            if state.off_mission_since is not None and \
                    now - state.off_mission_since >= stop_wait_s:
                log.warning("the vehicle is in %s after %s: the GCS stops following it",
                            state.mode, state.failsafe.cause.what)
                return

    async with asyncio.timeout(timeout_s):
        async with asyncio.TaskGroup() as tg:
            streams = [
                tg.create_task(_stream(t.subscribe_position(), position_handler(state, flog))),
                tg.create_task(_stream(t.subscribe_velocity_ned(), on_velocity)),
                tg.create_task(_stream(t.subscribe_battery(),
                                       set_("battery_pct", lambda b: b.remaining_percent))),
                tg.create_task(_stream(t.subscribe_flight_mode(), on_mode)),
                tg.create_task(_stream(t.subscribe_armed(), set_("armed"))),
                tg.create_task(_stream(t.subscribe_in_air(), on_in_air)),
                tg.create_task(_stream(t.subscribe_status_text(), on_status)),
                tg.create_task(_stream(t.subscribe_gps_info(), on_gps)),
                *([tg.create_task(_stream(link.events.subscribe_events(), on_event))]
                  if getattr(link, "events", None) is not None else []),
                tg.create_task(_stream(link.mission_raw.subscribe_mission_progress(),
                                       progress_handler(state, flog))),
                tg.create_task(_stream(link.direct.subscribe_message("SYSTEM_TIME"), on_clock)),
                tg.create_task(watchdog()),
            ]
            try:
                await finished()
            finally:
                for task in streams:
                    task.cancel()
    return state
