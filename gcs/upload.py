"""Upload what a sortie needs to the vehicle: parameters, fence, mission; read each back.

The fence goes first so a vehicle that checks missions against its fence (ours does, PX4 does
in its mission feasibility check) sees it before the mission. Rejections become
:class:`UploadRejected` with the vehicle's result (``TOO_MANY_MISSION_ITEMS``, ``DENIED`` …) and
the call; a read-back that differs becomes :class:`VerifyMismatch` naming the first differing
item and field. The comparison is what the MAVLink mission protocol promises to round-trip
(:func:`gcs.mission_items.item_differences`): PX4 answers with the ``_INT`` twin of the frame
sent and with its own flags on fence vertices.

PX4 accepts a mission that fails its feasibility check (an item outside the fence, …) with
MISSION_ACK ACCEPTED and says why only in status text ("Geofence violation for waypoint 12",
"mission check failed"), then refuses to switch to MISSION. :func:`upload` listens for those
texts while it uploads and turns them into ``UploadRejected("DENIED", "upload_mission", why)``,
so the user sees PX4's reason before anything arms.

Parameters (:func:`plan_params`, :func:`push_params`): the altitude ceiling has no fence item in
MAVLink, and PX4's RTL climbs to ``RTL_RETURN_ALT`` before it returns; both, the lowest take-off
altitude, the fence action, the gimbal manager's modes and the camera trigger are set through
MAVSDK's param plugin and read back. Our simulated vehicle serves the same parameters
(ParamServer) and obeys them, so the same code runs on both. A parameter PX4 reads only at boot
(``MNT_MODE_*``, ``TRIG_MODE``) that had another value is set but reported as not in force
(None) until the vehicle reboots.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from dataclasses import dataclass
from typing import Callable

from .errors import LinkError, UploadRejected, VerifyMismatch
from . import mission_items as M
from .mission_items import RawItem, item_differences

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class UploadReport:
    mission_items: int
    fence_items: int
    upload_s: float
    verify_s: float


def to_mavsdk(items: list[RawItem]) -> list:
    from mavsdk.asyncio.plugins.mission_raw import MissionItem
    return [MissionItem(i.seq, i.frame, i.command, i.current, i.autocontinue, i.param1, i.param2,
                        i.param3, i.param4, i.x, i.y, i.z, i.mission_type) for i in items]


def from_mavsdk(items) -> list[RawItem]:
    return [RawItem(i.seq, i.frame, i.command, i.current, i.autocontinue, i.param1, i.param2,
                    i.param3, i.param4, i.x, i.y, i.z, i.mission_type) for i in items]


def compare(sent: list[RawItem], got: list[RawItem], what: str) -> None:
    """Raise VerifyMismatch at the first item that differs."""
    if len(sent) != len(got):
        raise VerifyMismatch(f"{what}: sent {len(sent)} items, the vehicle holds {len(got)}; "
                             "upload again")
    for a, b in zip(sent, got):
        diff = item_differences(a, b)
        if diff:
            raise VerifyMismatch(f"{what}: item {a.seq} (command {a.command}) differs after "
                                 f"upload: {'; '.join(diff)} (sent, read back); upload again")


# Right after discovery MAVSDK may not know yet that the vehicle speaks MISSION_ITEM_INT (it
# learns it from AUTOPILOT_VERSION); that answer is worth waiting a moment for. A transfer
# that lost its way (PROTOCOL_ERROR: seen on PX4 SITL while MAVSDK fetched PX4's event
# metadata over MAVLink FTP at the same time) is started again; an upload replaces the whole
# plan, so repeating it is safe.
_RETRY_RESULTS = {"INT_MESSAGES_NOT_SUPPORTED", "BUSY", "PROTOCOL_ERROR"}
RETRIES = 5
RETRY_WAIT_S = 0.5


# A whole transfer that timed out (a lossy radio, a loaded machine) is tried once more.
TIMEOUT_RETRIES = 1


async def _call(make, call: str):
    """Await ``make()``; MissionRawError → UploadRejected, transient results retried."""
    from mavsdk.asyncio.plugins.mission_raw import MissionRawError
    timeouts = 0
    for attempt in range(RETRIES):
        try:
            return await make()
        except MissionRawError as exc:
            if exc.result.name == "TIMEOUT" and timeouts < TIMEOUT_RETRIES:
                timeouts += 1
                log.warning("%s: no answer in time, trying once more", call)
                continue
            if exc.result.name in _RETRY_RESULTS and attempt < RETRIES - 1:
                log.info("%s: %s, retrying", call, exc.result.name)
                await asyncio.sleep(RETRY_WAIT_S)
                continue
            raise UploadRejected(exc.result.name, call) from None


# Status texts by which a vehicle says it will not fly an accepted mission (PX4's navigator:
# "Geofence violation for waypoint 12", "mission check failed", "Mission rejected: …").
REFUSAL_WORDS = ("mission check failed", "geofence violation", "rejected", "refused",
                 "not feasible", "invalid")
# PX4 runs its feasibility check right after the upload; its text may trail the ack.
REFUSAL_WAIT_S = 0.5


class StatusTexts:
    """Collect what the vehicle says while a block runs (``async with``): STATUSTEXT, and PX4's
    events of level warning or worse (PX4 reports a failed mission check only as an event,
    e.g. ``navigator_mis_geofence_violation`` "Geofence violation for waypoint 12")."""

    def __init__(self, link):
        self.link = link
        self.texts: list[str] = []
        self._tasks: list[asyncio.Task] = []
        self._gens: list = []

    async def __aenter__(self) -> "StatusTexts":
        gen = self.link.telemetry.subscribe_status_text()
        self._gens.append(gen)

        async def texts():
            async for st in gen:
                self.texts.append(st.text.strip())
        self._tasks.append(asyncio.ensure_future(texts()))
        if getattr(self.link, "events", None) is not None:
            egen = self.link.events.subscribe_events()
            self._gens.append(egen)

            async def events():
                async for e in egen:
                    if getattr(e.log_level, "name", "") in _EVENT_LEVELS:
                        self.texts.append(str(e.message).strip())
            self._tasks.append(asyncio.ensure_future(events()))
        await asyncio.sleep(0.1)            # let the subscriptions start before the request
        # Whatever arrived already is about an earlier request (a new subscription may be
        # handed the latest event again): only what comes after the request counts.
        self.texts.clear()
        return self

    async def __aexit__(self, *exc) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        for g in self._gens:
            with contextlib.suppress(Exception):
                await g.aclose()

    def refusals(self, words=REFUSAL_WORDS) -> list[str]:
        return [t for t in self.texts if any(w in t.lower() for w in words)]


_EVENT_LEVELS = {"EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING"}


async def upload(link, mission: list[RawItem], fence: list[RawItem] | None = None, *,
                 verify: bool = True,
                 progress: Callable[[float], None] | None = None) -> UploadReport:
    """Upload ``fence`` (if any) and ``mission``; read both back when ``verify``. A mission the
    vehicle accepts but refuses in its status text or events raises UploadRejected with it."""
    from mavsdk.asyncio.plugins.mission_raw import MissionPlan
    t0 = time.perf_counter()
    if fence:
        await _call(lambda: link.mission_raw.upload_geofence(to_mavsdk(fence)),
                    "upload_geofence")
    # Listened to from the mission upload on: a new fence makes PX4 re-check the mission it
    # still holds, and its verdict on that old mission says nothing about this one.
    async with StatusTexts(link) as heard:
        if progress is None:
            await _call(lambda: link.mission_raw.upload_mission(to_mavsdk(mission)),
                        "upload_mission")
        else:
            async def stream():
                async for _, data in link.mission_raw.upload_mission_with_progress(
                        MissionPlan(to_mavsdk(mission))):
                    if data is not None and data.progress == data.progress:
                        progress(float(data.progress))
            await _call(stream, "upload_mission")
        t1 = time.perf_counter()
        if verify:
            got = from_mavsdk(await _call(link.mission_raw.download_mission,
                                          "download_mission"))
            compare(mission, got, "mission")
            if fence:
                got_f = from_mavsdk(await _call(link.mission_raw.download_geofence,
                                                "download_geofence"))
                compare(fence, got_f, "geofence")
        t2 = time.perf_counter()
        deadline = time.monotonic() + REFUSAL_WAIT_S
        while not heard.refusals() and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
    why = heard.refusals()
    if why:
        raise UploadRejected("DENIED", "upload_mission", "; ".join(dict.fromkeys(why)))
    log.info("uploaded %d mission + %d fence items in %.2f s, verified in %.2f s",
             len(mission), len(fence or ()), t1 - t0, t2 - t1)
    return UploadReport(len(mission), len(fence or ()), t1 - t0, t2 - t1)


# ------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class Param:
    """One vehicle parameter the plan needs: name, value, MAVLink type, why; ``boot``: the
    autopilot reads it only when it boots, so a value set now is not in force before a
    reboot."""

    name: str
    value: float
    kind: str           # "float" | "int"
    why: str
    boot: bool = False


# PX4 GF_ACTION: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land. A photo mission
# that leaves its fence has gone wrong in a way the operator did not plan: come home (at the
# RTL altitude, which clears the building) rather than hover at the fence edge.
GF_ACTION_RETURN = 3
PARAM_TOL = 1e-3

# What a photo mission needs of PX4 for its gimbal and a MAVLink camera (docs/payload.md).
# The gimbal manager, for the mission's DO_GIMBAL_MANAGER_PITCHYAW items (MNT_MODE_IN 4: MAVLink
# gimbal protocol v2 in; MNT_MODE_OUT 2: gimbal protocol v2 out to a gimbal device): PX4's
# start-up script starts the gimbal module only when MNT_MODE_IN is set at boot, and the module
# builds its input and output from both when it starts. The camera: PX4's navigator sends each
# single-shot capture item to the MAVLink camera (component 100) as DO_DIGICAM_CONTROL by
# itself; camera_trigger (started at boot when TRIG_MODE > 0, for cameras on a trigger pin)
# sends its own triggers on top (on PX4 SITL: three shots per capture item) and its
# camera_feedback announces photos from the autopilot that no camera took.
PAYLOAD_PARAMS = (
    Param("MNT_MODE_IN", 4, "int", "gimbal manager input: MAVLink gimbal protocol v2 (the "
          "mission's gimbal items); PX4 reads it at boot only: reboot after setting", True),
    Param("MNT_MODE_OUT", 2, "int", "gimbal manager output: MAVLink gimbal protocol v2 to the "
          "gimbal device; PX4 reads it at boot only: reboot after setting", True),
    Param("TRIG_MODE", 0, "int", "camera_trigger off: the mission's captures go to the MAVLink "
          "camera once each; PX4 reads it at boot only: reboot after setting", True),
)


def plan_params(plan) -> list[Param]:
    """The vehicle parameters a plan relies on (PX4 names; our simulator serves the same).

    - ``GF_MAX_VER_DIST``: the altitude ceiling above home (MAVLink fences have no ceiling
      item): the fence's ``max_altitude_m`` (AMSL) or the vehicle's ``max_altitude_m`` above
      home, the lower;
    - ``RTL_RETURN_ALT``: the transit altitude (highest waypoint + margin, under the ceiling), so
      an RTL from beside the building climbs clear of it before it returns;
    - ``MIS_TAKEOFF_ALT``: PX4's lowest take-off altitude; the plan's ``min_altitude_m``, so the
      take-off item's own altitude is what the vehicle flies;
    - ``GF_ACTION``: return when the fence is breached;
    - ``MNT_MODE_IN``, ``MNT_MODE_OUT``, ``TRIG_MODE``: PX4's gimbal manager between the
      mission's gimbal items and the gimbal, one shot per capture item for the MAVLink camera
      (:data:`PAYLOAD_PARAMS`; read at boot only).
    """
    from planning.plan_file import as_plan
    plan = as_plan(plan)
    alt = plan.home_geodetic[2]
    v = plan.vehicle
    ceiling = float(v.max_altitude_m)
    fence_max = plan.geofence.max_altitude_m if plan.geofence is not None else None
    if fence_max is not None:
        ceiling = min(ceiling, float(fence_max) - alt)
    # The transit altitude as the mission items use it (one definition, in mission_items).
    transit = M.transit_altitude_m(plan)
    return [Param("GF_MAX_VER_DIST", round(ceiling, 2), "float", "altitude ceiling above home"),
            Param("RTL_RETURN_ALT", round(math.ceil(transit * 10) / 10, 1), "float",
                  "RTL climbs to the transit altitude before returning"),
            Param("MIS_TAKEOFF_ALT", float(v.min_altitude_m), "float",
                  "lowest take-off altitude (the take-off item's own altitude is flown)"),
            Param("GF_ACTION", GF_ACTION_RETURN, "int", "fence breach: return to launch"),
            *PAYLOAD_PARAMS]


async def _param_call(fn, name: str, call: str, attempts: int = 4):
    """A param request; None when the vehicle has no such parameter. Right after discovery
    the parameter list may not be there yet: transient failures are retried."""
    from mavsdk.asyncio.plugins.param import ParamError
    for attempt in range(attempts):
        try:
            async with asyncio.timeout(5.0):
                return await fn()
        except ParamError as exc:
            result = getattr(exc.result, "name", str(exc.result))
            if result == "DOES_NOT_EXIST":
                return None
            if attempt == attempts - 1:
                raise UploadRejected(result, f"{call} {name}") from None
        except TimeoutError:
            if attempt == attempts - 1:
                raise LinkError(f"{call} {name}: no answer from the vehicle in 5 s; check the "
                                "link") from None
        await asyncio.sleep(0.5)


async def push_params(link, params: list[Param]) -> dict[str, float | None]:
    """Set each parameter and read it back; returns name → value read back (None: the vehicle
    has no such parameter, or a boot parameter had another value, so the one set now is not in
    force before a reboot; each logged as a warning). A read-back that differs raises
    VerifyMismatch."""
    out: dict[str, float | None] = {}
    for p in params:
        if p.kind == "int":
            setter, getter, value = link.param.set_param_int, link.param.get_param_int, \
                int(p.value)
        else:
            setter, getter, value = link.param.set_param_float, link.param.get_param_float, \
                float(p.value)
        def get(getter=getter, name=p.name):
            return getter(name)

        def put(setter=setter, name=p.name, value=value):
            return setter(name, value)
        before = await _param_call(get, p.name, "get_param")
        if before is None:
            log.warning("the vehicle has no parameter %s (%s): not set", p.name, p.why)
            out[p.name] = None
            continue
        await _param_call(put, p.name, "set_param")
        got = await _param_call(get, p.name, "get_param")
        if got is None or abs(float(got) - value) > PARAM_TOL * max(1.0, abs(value)):
            raise VerifyMismatch(f"parameter {p.name}: set {value}, the vehicle reads back "
                                 f"{got}; set it on the vehicle and try again")
        if p.boot and abs(float(before) - value) > PARAM_TOL * max(1.0, abs(value)):
            log.warning("param %s set to %s (was %s), not in force before the vehicle reboots: "
                        "%s", p.name, got, before, p.why)
            out[p.name] = None
            continue
        log.info("param %s = %s (was %s): %s", p.name, got, before, p.why)
        out[p.name] = float(got) if p.kind == "float" else int(got)
    return out
