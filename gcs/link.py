"""The MAVLink link to one vehicle (MAVSDK 4.x asyncio API): connect, discover, readiness gates.

``async with open_link(url) as link:`` adds the connection, waits for the first autopilot
(discovery timeout) and hands out the plugins the other gcs modules use. ``await
link.wait_ready()`` runs the readiness gates — GPS 3D fix, home position, armable — each inside
``asyncio.timeout`` and each failing with a :class:`LinkError` that names the gate.

URLs (MAVSDK connection strings): ``udpin://0.0.0.0:14540`` (listen: PX4 SITL's API link, our
simulator's default), ``udpout://HOST:PORT`` (send first), ``tcpout://HOST:PORT``,
``serial:///dev/ttyUSB0:57600``. MAVSDK's own log goes to Python logging (``mavsdk`` logger)
instead of stdout.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import re
from dataclasses import dataclass
from typing import AsyncIterator

from .errors import LinkError

log = logging.getLogger(__name__)
_mavsdk_log = logging.getLogger("mavsdk")

URL_RE = re.compile(r"^(udpin|udpout|udp|tcpin|tcpout|tcp|serial|serial_flowcontrol)://.+$")
URL_HELP = ("use udpin://0.0.0.0:14540 (PX4 SITL or `gcs sim`), udpout://HOST:PORT, "
            "tcpout://HOST:PORT or serial:///dev/ttyUSB0:57600")
DISCOVER_TIMEOUT_S = 20.0
GATE_TIMEOUT_S = 30.0

_routed = False

# What to do when a readiness gate does not pass (PX4 refuses to arm for the same reasons).
_GATE_REMEDY = {
    "gps": ("no GPS 3D fix, so PX4 will neither arm nor fly a mission (\"Preflight: GPS fix "
            "too low\"): restore the GPS (receiver, antenna, open sky; PX4 SITL: param "
            "SIM_GPS_USED 10), wait for a 3D fix, then run the command again"),
    "home": ("no global position or home yet: wait for the position estimate (GPS fix, "
             "EKF), then run the command again"),
    "armable": "check the vehicle's pre-arm status (its status texts say what fails)",
}


def route_mavsdk_logs() -> None:
    """Send MAVSDK's C++ log lines to the ``mavsdk`` Python logger (not stdout)."""
    global _routed
    if _routed:
        return
    from mavsdk.logging import LogLevel, log_subscribe
    levels = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.INFO,
              LogLevel.WARN: logging.WARNING, LogLevel.ERROR: logging.ERROR}

    def handler(level, message, file, line) -> bool:
        # MAVSDK's INFO lines are chatty (every component seen); keep them at DEBUG.
        lv = levels.get(level, logging.INFO)
        _mavsdk_log.log(logging.DEBUG if lv == logging.INFO else lv, "%s", message)
        return True

    log_subscribe(handler)
    _routed = True


_NET_URL_RE = re.compile(r"^(udpin|udpout|udp|tcpin|tcpout|tcp)://([^:/]*):([^:/]*)$")


def check_url(url: str) -> str:
    """``url`` if MAVSDK can open it; else LinkError before anything waits on the network
    (a URL without a port or with a port out of range would only time out later)."""
    if not URL_RE.match(url):
        raise LinkError(f"unsupported connection URL {url!r}; {URL_HELP}")
    m = _NET_URL_RE.match(url)
    if url.startswith(("udp", "tcp")):
        if m is None:
            raise LinkError(f"connection URL {url!r} is not SCHEME://HOST:PORT; {URL_HELP}")
        scheme, host, port = m.groups()
        if not port.isdigit() or not 1 <= int(port) <= 65535:
            raise LinkError(f"connection URL {url!r}: port {port!r} is not 1..65535; {URL_HELP}")
        if not host and scheme not in ("udpin", "udp", "tcpin"):
            raise LinkError(f"connection URL {url!r}: no host to connect to; {URL_HELP}")
    return url


@dataclass
class Link:
    """One connected vehicle and its MAVSDK plugins."""

    url: str
    mavsdk: object
    system: object
    telemetry: object
    action: object
    mission_raw: object
    ftp: object
    param: object
    info: object
    direct: object
    # PX4 says why it will not fly a mission (feasibility check) in events, not status text
    events: object = None
    # (flight mode, UNIX s) the GCS last asked for (gcs.session.vehicle_action): the monitor
    # tells its own mode changes from someone else's (RC, another GCS) by it
    commanded_mode: tuple[str, float] | None = None

    async def wait_ready(self, *, timeout_s: float = GATE_TIMEOUT_S,
                         gates: tuple[str, ...] = ("gps", "home", "armable")) -> dict:
        """Block until each gate passes; returns the last health and GPS values seen."""
        seen: dict = {}
        for gate in gates:
            try:
                async with asyncio.timeout(timeout_s):
                    if gate == "gps":
                        async for gps in self.telemetry.subscribe_gps_info():
                            seen["satellites"] = gps.num_satellites
                            seen["fix_type"] = gps.fix_type.name
                            if gps.fix_type.value >= 3:
                                break
                    else:
                        async for h in self.telemetry.subscribe_health():
                            seen.update(global_position_ok=h.is_global_position_ok,
                                        home_ok=h.is_home_position_ok, armable=h.is_armable)
                            if (gate == "home" and h.is_home_position_ok
                                    and h.is_global_position_ok) or \
                                    (gate == "armable" and h.is_armable):
                                break
            except TimeoutError:
                raise LinkError(f"vehicle on {self.url} not ready after {timeout_s:.0f} s: "
                                f"gate {gate!r} never passed (last seen {seen}); "
                                f"{_GATE_REMEDY.get(gate, _GATE_REMEDY['armable'])}") from None
            log.info("gate %s passed", gate)
        return seen

    async def vehicle_info(self) -> dict:
        """Autopilot, vehicle type, components, version where the vehicle reports them."""
        out = {"url": self.url}
        with contextlib.suppress(Exception):
            out["system_id"] = await self.system.get_system_id()
            out["autopilot"] = getattr(await self.system.autopilot_type(), "name", "?")
            out["vehicle"] = getattr(await self.system.vehicle_type(), "name", "?")
            out["components"] = await self.system.component_ids()
            out["has_camera"] = await self.system.has_camera()
        with contextlib.suppress(Exception):
            async with asyncio.timeout(3):
                v = await self.info.get_version()
                out["flight_sw"] = f"{v.flight_sw_major}.{v.flight_sw_minor}.{v.flight_sw_patch}"
        return out

    async def is_connected(self) -> bool:
        return await self.system.is_connected()


@contextlib.asynccontextmanager
async def open_link(url: str, *, discover_timeout_s: float = DISCOVER_TIMEOUT_S
                    ) -> AsyncIterator[Link]:
    """Connect to ``url`` and yield a :class:`Link` to the first autopilot heard."""
    check_url(url)
    route_mavsdk_logs()
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkConnectionError
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.events import EventsAsync
    from mavsdk.asyncio.plugins.ftp import FtpAsync
    from mavsdk.asyncio.plugins.info import InfoAsync
    from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        try:
            await m.add_any_connection(url)
        except MavsdkConnectionError as exc:
            raise LinkError(f"cannot open {url}: {exc} (port in use? {URL_HELP})") from None
        system = await m.first_autopilot(timeout_s=discover_timeout_s)
        if system is None:
            raise LinkError(f"no vehicle heard on {url} within {discover_timeout_s:.0f} s: is it "
                            "running and sending to this port? (PX4 SITL and `gcs sim` send to "
                            "udpin://0.0.0.0:14540)")
        log.info("vehicle found on %s", url)
        link = Link(url, m, system, TelemetryAsync(system), ActionAsync(system),
                    MissionRawAsync(system), FtpAsync(system), ParamAsync(system),
                    InfoAsync(system), MavlinkDirectAsync(system), EventsAsync(system))
        yield link
