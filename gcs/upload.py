"""Upload a sortie (fence + mission) to the vehicle, then read it back and compare item by item.

The fence goes first so a vehicle that checks missions against its fence (ours does, PX4 does
with GF_ACTION) sees it before the mission. Rejections become :class:`UploadRejected` with the
vehicle's result (``TOO_MANY_MISSION_ITEMS``, ``DENIED`` …) and the call; a read-back that
differs becomes :class:`VerifyMismatch` naming the first differing item.
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import dataclass
from typing import Callable

from .errors import UploadRejected, VerifyMismatch
from .mission_items import RawItem, same_item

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
        if not same_item(a, b):
            raise VerifyMismatch(f"{what}: item {a.seq} differs after upload (sent {a}, "
                                 f"read back {b}); upload again")


# Right after discovery MAVSDK may not know yet that the vehicle speaks MISSION_ITEM_INT (it
# learns it from AUTOPILOT_VERSION); that answer is worth waiting a moment for.
_RETRY_RESULTS = {"INT_MESSAGES_NOT_SUPPORTED", "BUSY"}
RETRIES = 5
RETRY_WAIT_S = 0.5


async def _call(make, call: str):
    """Await ``make()``; MissionRawError → UploadRejected, transient results retried."""
    from mavsdk.asyncio.plugins.mission_raw import MissionRawError
    for attempt in range(RETRIES):
        try:
            return await make()
        except MissionRawError as exc:
            if exc.result.name in _RETRY_RESULTS and attempt < RETRIES - 1:
                log.info("%s: %s, retrying", call, exc.result.name)
                await asyncio.sleep(RETRY_WAIT_S)
                continue
            raise UploadRejected(exc.result.name, call) from None


async def upload(link, mission: list[RawItem], fence: list[RawItem] | None = None, *,
                 verify: bool = True,
                 progress: Callable[[float], None] | None = None) -> UploadReport:
    """Upload ``fence`` (if any) and ``mission``; read both back when ``verify``."""
    from mavsdk.asyncio.plugins.mission_raw import MissionPlan
    t0 = time.perf_counter()
    if fence:
        await _call(lambda: link.mission_raw.upload_geofence(to_mavsdk(fence)),
                    "upload_geofence")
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
        got = from_mavsdk(await _call(link.mission_raw.download_mission, "download_mission"))
        compare(mission, got, "mission")
        if fence:
            got_f = from_mavsdk(await _call(link.mission_raw.download_geofence,
                                            "download_geofence"))
            compare(fence, got_f, "geofence")
    t2 = time.perf_counter()
    log.info("uploaded %d mission + %d fence items in %.2f s, verified in %.2f s",
             len(mission), len(fence or ()), t1 - t0, t2 - t1)
    return UploadReport(len(mission), len(fence or ()), t1 - t0, t2 - t1)
