"""MAVLink mission protocol, vehicle side, for the simulator (on MavlinkDirectServer).

MAVSDK's MissionRawServer answers every MISSION_COUNT itself, so a vehicle built on it cannot
refuse an upload the way a flight controller does (MISSION_ACK NO_SPACE / DENIED in reply to
the count): a NACK sent next to it races the server's own item requests and loses on a busy
machine. This module speaks the protocol instead (https://mavlink.io/en/services/mission.html):

- upload: MISSION_COUNT → (accept? else MISSION_ACK error) → MISSION_REQUEST_INT seq 0..n-1,
  re-requested when an item does not come within :data:`RETRY_S` → MISSION_ACK ACCEPTED;
- download: MISSION_REQUEST_LIST → MISSION_COUNT; MISSION_REQUEST_INT / MISSION_REQUEST →
  MISSION_ITEM_INT;
- MISSION_CLEAR_ALL, MISSION_SET_CURRENT and mav.DO_SET_MISSION_CURRENT;
- progress: :meth:`MissionProtocol.report` sends MISSION_CURRENT and MISSION_ITEM_REACHED.

What is read back is what PX4 stores, not what was sent: global frames come back as their
``_INT`` twins (3 → 6, 0 → 5, 10 → 11) and fence vertices with autocontinue 0 and current 1 on
the first (:func:`as_stored`); an item with a command the vehicle does not know is refused
with MISSION_ACK UNSUPPORTED, as PX4 does. Mission and fence (mission_type 0 and 1) are kept
apart. MissionRawServer is still created once
and destroyed at start-up: that is what makes the vehicle announce MISSION_INT support.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Awaitable, Callable

from .. import mavlink_ids as mav
from .. import mission_items as M

log = logging.getLogger(__name__)

RETRY_S = 0.3
GIVE_UP_S = 5.0
_FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3",
           "param4", "x", "y", "z", "mission_type")


@dataclass
class _Transfer:
    sender: tuple[int, int]
    mission_type: int
    count: int
    items: list = field(default_factory=list)
    last: float = field(default_factory=time.monotonic)
    started: float = field(default_factory=time.monotonic)


def _item(f: dict) -> M.RawItem:
    """MISSION_ITEM_INT fields (JSON; NaN travels as null) → RawItem."""
    def num(k):
        return math.nan if f.get(k) is None else float(f[k])
    return M.RawItem(int(f["seq"]), int(f["frame"]), int(f["command"]), int(f["current"]),
                     int(f["autocontinue"]), num("param1"), num("param2"), num("param3"),
                     num("param4"), int(f["x"]), int(f["y"]), num("z"),
                     int(f.get("mission_type", 0)))


# Commands the simulated vehicle executes or stores (anything else: mav.MISSION_UNSUPPORTED).
KNOWN_COMMANDS = frozenset({
    M.NAV_WAYPOINT, M.NAV_RETURN_TO_LAUNCH, M.NAV_LAND, M.NAV_TAKEOFF, M.DO_CHANGE_SPEED,
    M.DO_MOUNT_CONTROL, M.DO_GIMBAL_MANAGER_PITCHYAW, M.DO_GIMBAL_MANAGER_CONFIGURE,
    M.IMAGE_START_CAPTURE,
    5001, 5002, 5003, 5004, 5100})      # fence polygon / circle vertices, rally point


def as_stored(it: M.RawItem) -> M.RawItem:
    """The item as PX4 answers it on download (see the module docstring)."""
    from dataclasses import replace
    it = replace(it, frame=M.INT_FRAME_TWINS.get(it.frame, it.frame))
    if it.mission_type == M.MISSION_TYPE_FENCE:
        it = replace(it, autocontinue=0, current=int(it.seq == 0))
    return it


def _fields(it: M.RawItem) -> dict:
    out = {k: getattr(it, k) for k in _FIELDS}
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in out.items()}


class MissionProtocol:
    """Vehicle side of the mission protocol.

    ``accept(count, mission_type)`` returns None to accept an upload or a MAV_MISSION_RESULT
    to refuse it; ``on_upload(items, mission_type)`` gets every completed upload;
    ``on_set_current(seq)`` a jump the GCS asked for.
    """

    def __init__(self, direct, sender, accept: Callable[[int, int], Awaitable[int | None]],
                 on_upload: Callable[[list, int], Awaitable[None]],
                 on_set_current: Callable[[int], Awaitable[None]]):
        self.direct = direct            # MavlinkDirectServerAsync: subscriptions
        self.sender = sender            # MavlinkDirectServer (sync): sends
        self.accept = accept
        self.on_upload = on_upload
        self.on_set_current = on_set_current
        self.stored: dict[int, list[M.RawItem]] = {0: [], 1: [], 2: []}
        self.incoming: dict[int, _Transfer] = {}

    async def _send(self, name: str, to: tuple[int, int] | None, fields: dict) -> None:
        """To ``to`` (system, component) with the target fields filled in; None broadcasts."""
        from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkMessage
        if to is not None:
            fields = {"target_system": to[0], "target_component": to[1], **fields}
        # Sent from the event loop without the executor hop of the async wrapper: a send only
        # queues the message, and one hop per item doubled the time of a 500-item upload.
        with contextlib.suppress(Exception):      # link down: the GCS will retry
            self.sender.send_message(MavlinkMessage(
                message_name=name, system_id=1, component_id=1,
                target_system_id=to[0] if to else 0, target_component_id=to[1] if to else 0,
                fields_json=json.dumps(fields)))

    async def run(self) -> None:
        async with asyncio.TaskGroup() as tg:
            for name, fn in (("MISSION_COUNT", self._count), ("MISSION_ITEM_INT", self._item_in),
                             ("MISSION_REQUEST_LIST", self._request_list),
                             ("MISSION_REQUEST_INT", self._request),
                             ("MISSION_REQUEST", self._request),
                             ("MISSION_CLEAR_ALL", self._clear),
                             ("MISSION_SET_CURRENT", self._set_current_msg)):
                tg.create_task(self._listen(name, fn))
            tg.create_task(self._set_current_cmd())
            tg.create_task(self._retries())

    async def _listen(self, name: str, fn) -> None:
        gen = self.direct.subscribe_message(name)
        try:
            async for msg in gen:
                f = json.loads(msg.fields_json)
                if f.get("target_system", 1) not in (0, 1):
                    continue
                await fn((msg.system_id, msg.component_id), f)
        finally:
            with contextlib.suppress(Exception):
                await gen.aclose()

    # ------------------------------------------------------------------ upload
    async def _count(self, sender, f) -> None:
        mtype, count = int(f.get("mission_type", 0)), int(f["count"])
        refuse = await self.accept(count, mtype)
        if refuse is not None:
            self.incoming.pop(mtype, None)
            await self._send("MISSION_ACK", sender, {"type": refuse, "mission_type": mtype,
                                                     "opaque_id": 0})
            return
        if count == 0:
            await self._finish(_Transfer(sender, mtype, 0), sender)
            return
        self.incoming[mtype] = _Transfer(sender, mtype, count)
        await self._ask(self.incoming[mtype])

    async def _ask(self, t: _Transfer) -> None:
        t.last = time.monotonic()
        await self._send("MISSION_REQUEST_INT", t.sender,
                         {"seq": len(t.items), "mission_type": t.mission_type})

    async def _item_in(self, sender, f) -> None:
        mtype = int(f.get("mission_type", 0))
        t = self.incoming.get(mtype)
        if t is None or t.sender != sender:
            return
        seq = int(f["seq"])
        if seq != len(t.items):         # a duplicate after a retry: ask for what is missing
            await self._ask(t)
            return
        it = _item(f)
        if it.command not in KNOWN_COMMANDS:
            log.warning("upload refused: item %d has command %d, not supported", seq,
                        it.command)
            del self.incoming[mtype]
            await self._send("MISSION_ACK", sender, {"type": mav.MISSION_UNSUPPORTED,
                                                     "mission_type": mtype, "opaque_id": 0})
            return
        t.items.append(it)
        if len(t.items) < t.count:
            await self._ask(t)
        else:
            del self.incoming[mtype]
            await self._finish(t, sender)

    async def _finish(self, t: _Transfer, sender) -> None:
        self.stored[t.mission_type] = t.items
        await self._send("MISSION_ACK", sender, {"type": mav.MISSION_ACCEPTED,
                                                 "mission_type": t.mission_type,
                                                 "opaque_id": 0})
        await self.on_upload(t.items, t.mission_type)

    async def _retries(self) -> None:
        while True:
            await asyncio.sleep(RETRY_S / 2)
            now = time.monotonic()
            for mtype, t in list(self.incoming.items()):
                if now - t.started > GIVE_UP_S + RETRY_S * t.count:
                    log.warning("upload of %d items (type %d) abandoned at %d", t.count, mtype,
                                len(t.items))
                    del self.incoming[mtype]
                    await self._send("MISSION_ACK", t.sender, {
                        "type": mav.MISSION_ERROR, "mission_type": mtype, "opaque_id": 0})
                elif now - t.last > RETRY_S:
                    await self._ask(t)

    # ------------------------------------------------------------------ download
    async def _request_list(self, sender, f) -> None:
        mtype = int(f.get("mission_type", 0))
        await self._send("MISSION_COUNT", sender, {"count": len(self.stored[mtype]),
                                                   "mission_type": mtype, "opaque_id": 0})

    async def _request(self, sender, f) -> None:
        mtype, seq = int(f.get("mission_type", 0)), int(f["seq"])
        items = self.stored[mtype]
        if not 0 <= seq < len(items):
            await self._send("MISSION_ACK", sender, {"type": mav.MISSION_INVALID_SEQUENCE,
                                                     "mission_type": mtype, "opaque_id": 0})
            return
        await self._send("MISSION_ITEM_INT", sender, _fields(as_stored(items[seq])))

    async def _clear(self, sender, f) -> None:
        mtype = int(f.get("mission_type", 0))
        self.stored[mtype] = []
        await self._send("MISSION_ACK", sender, {"type": mav.MISSION_ACCEPTED,
                                                 "mission_type": mtype, "opaque_id": 0})
        await self.on_upload([], mtype)

    # ------------------------------------------------------------------ current item
    async def _set_current_msg(self, sender, f) -> None:
        await self.on_set_current(int(f["seq"]))

    async def _set_current_cmd(self) -> None:
        async for msg in self.direct.subscribe_command(mav.DO_SET_MISSION_CURRENT):
            f = json.loads(msg.fields_json)
            seq = int(f.get("param1", 0))
            ok = 0 <= seq < len(self.stored[0])
            if ok:
                await self.on_set_current(seq)
            await self._send("COMMAND_ACK", (msg.system_id, msg.component_id), {
                "command": mav.DO_SET_MISSION_CURRENT, "result": 0 if ok else 2,
                "progress": 0, "result_param2": 0})

    async def report(self, current: int, reached: int | None, active: bool) -> None:
        """MISSION_CURRENT (and MISSION_ITEM_REACHED when ``reached`` is given)."""
        n = len(self.stored[0])
        if not n:
            return
        if reached is not None:
            await self._send("MISSION_ITEM_REACHED", None, {"seq": reached})
        await self._send("MISSION_CURRENT", None, {
            "seq": min(current, n - 1), "total": n,
            "mission_state": 5 if current >= n else (3 if active else 4),
            "mission_mode": 1 if active else 0, "mission_id": 0, "fence_id": 0,
            "rally_points_id": 0})
