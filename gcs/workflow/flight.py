"""Plan directory + vehicle → the vehicle checked, a sortie uploaded, the plan flown.

``gcs connect``, ``gcs upload``, ``gcs fly`` / ``gcs explore`` run these; the app's vehicle panel
does the same steps on the link it holds (``link=``). The steps themselves are the link layer's:
:mod:`gcs.link` (connection, readiness gates), :mod:`gcs.mission_items` (plan → sorties),
:mod:`gcs.session` (the safety checks, the flight), :mod:`gcs.upload` (upload with read-back).
A plan whose safety check failed is refused unless ``accept_unsafe`` says that the operator
accepted it (the CLI asks on the terminal first: :mod:`gcs.cli.link`).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:
    from planning.plan_file import Plan

    from ..mission_items import RawItem
    from ..session import FlyOptions
    from ..upload import UploadReport

Progress = Callable[[str], None]

# The figures of a flight the operator sees, in this order (session.fly's summary has more).
FLIGHT_FIGURES = ("sorties", "items_reached", "items_total", "captures_confirmed",
                  "captures_planned", "captures_missed", "photos_downloaded", "flight_time_s", "vehicle_flight_time_s",
                  "estimated_flight_time_s", "link_gaps", "log")


async def connect(url: str, timeout_s: float = 20.0) -> dict:
    """Connect to the vehicle at ``url``, pass the readiness gates (GPS fix, home, armable)
    within ``timeout_s`` and describe it: its identity (:meth:`gcs.link.Link.vehicle_info`),
    the gates passed and ``battery_pct``. Raises LinkError naming the gate that failed."""
    from ..link import open_link

    async with open_link(url, discover_timeout_s=timeout_s) as link:
        ready = await link.wait_ready(timeout_s=timeout_s)
        info = await link.vehicle_info()
        b = await link.telemetry.battery()
        return {**info, **ready, "battery_pct": round(b.remaining_percent, 1)}


@dataclass(frozen=True)
class Sorties:
    """A plan's mission items, one list per sortie, and its geofence, checked for flight."""
    items: list[list[RawItem]]
    fence: list[RawItem]


def prepare_sorties(plan: Plan, *, altitude_frame: str = "relative",
                    gimbal: str = "manager") -> Sorties:
    """The plan as MAVLink mission items (:func:`gcs.mission_items.build_sorties`) and its fence,
    re-checked (:func:`gcs.session.check_plan`: inside the fence, within the item limit and the
    battery, every capture present). Raises InfeasiblePlan; ValueError for a bad frame or gimbal
    mode (naming the allowed ones)."""
    from .. import mission_items as M
    from ..geofence import fence_items
    from ..session import check_plan

    sorties = M.build_sorties(plan, altitude_frame=altitude_frame, gimbal=gimbal)
    fence = fence_items(plan)
    check_plan(plan, sorties, fence)
    return Sorties(sorties, fence)


@dataclass(frozen=True)
class UploadOutput:
    """One sortie uploaded and read back identical by :func:`upload`."""
    sortie: int                     # 1-based
    sorties: int                    # how many the plan has
    items: list[RawItem]            # the sortie's mission items
    report: UploadReport            # item counts, upload and verification seconds
    params: dict                    # the vehicle parameters read back (None: it lacks one)

    @property
    def captures(self) -> int:
        """Photos the uploaded sortie takes."""
        from ..mission_items import capture_seqs
        return len(capture_seqs(self.items))


def params_line(got: dict) -> str:
    """The parameters read back, as the operator sees them."""
    return "vehicle parameters (read back): " + ", ".join(
        f"{k}={'missing' if v is None else v}" for k, v in got.items())


async def upload(plan: Plan, url: str, *, sortie: int = 1, altitude_frame: str = "relative",
                 gimbal: str = "manager", accept_unsafe: bool = False, link=None,
                 progress: Progress | None = None,
                 fraction: Callable[[float, str], None] | None = None) -> UploadOutput:
    """Upload sortie ``sortie`` (1-based) of ``plan`` with its geofence to the vehicle at
    ``url`` (or on the open ``link``), after pushing the parameters the plan relies on; both
    are read back and compared item by item. Raises InfeasiblePlan (unsafe and not accepted, or
    failing its re-check), LinkError, UploadRejected / VerifyMismatch.

    ``progress(line)``: the parameters read back (:func:`params_line`). ``fraction(done,
    what)``: the mission upload's progress, 0..1, ``what`` = "uploading N items"."""
    from .. import upload as U
    from ..errors import LinkError
    from ..link import open_link
    from ..session import require_safe

    require_safe(plan, accept_unsafe)
    prepared = prepare_sorties(plan, altitude_frame=altitude_frame, gimbal=gimbal)
    if not 1 <= sortie <= len(prepared.items):
        raise LinkError(f"--sortie {sortie}: the plan has {len(prepared.items)} sortie(s)")
    items = prepared.items[sortie - 1]
    on_fraction = None
    if fraction is not None:
        what = f"uploading {len(items)} items"
        on_fraction = lambda f: fraction(f, what)     # noqa: E731
    async with (contextlib.nullcontext(link) if link is not None else open_link(url)) as link:
        got = await U.push_params(link, U.plan_params(plan))
        if progress is not None:
            progress(params_line(got))
        if on_fraction is not None:
            on_fraction(0.0)
        rep = await U.upload(link, items, prepared.fence, progress=on_fraction)
    return UploadOutput(sortie, len(prepared.items), items, rep, got)


@dataclass(frozen=True)
class FlightOutput:
    """A flight flown by :func:`fly` (every sortie, or the resumed rest)."""
    plan_dir: Path
    summary: dict       # :func:`gcs.session.fly`'s summary (also the flight log's last record)

    def figures(self) -> list[tuple[str, object]]:
        """The summary's figures the operator sees (:data:`FLIGHT_FIGURES`), in order."""
        return [(k, len(v) if isinstance(v := self.summary[k], list) else v)
                for k in FLIGHT_FIGURES if k in self.summary]

    @property
    def photos_dir(self) -> Path:
        """Where the photos were downloaded to (with ``FlyOptions.download``)."""
        from ..photos import PHOTO_DIR
        return self.plan_dir / PHOTO_DIR


async def fly(plan_dir: Path, url: str, options: FlyOptions, *, plan: Plan | None = None,
              link=None, live_display=None) -> FlightOutput:
    """Fly every sortie of plan_dir/plan.json on the vehicle at ``url`` (or on the open
    ``link``): upload + verify, battery check, arm, start, watch until landed, optionally
    resume an interrupted sortie and download the photos (``options``); everything logged in
    the plan's flight log. ``plan``: the plan when the caller has read it already. A failure
    while flying ends in RTL and is raised (LinkError, UploadRejected, InfeasiblePlan).

    ``live_display``: the terminal the session draws its live view and parameter line on (the
    CLI's console; this layer prints nothing itself); ``options.observer(FlightState)`` is
    called on each monitor tick (the app's page, a 3D view)."""
    from ..session import fly as fly_session

    summary = await fly_session(plan_dir, url, options, live_display, plan=plan, link=link)
    return FlightOutput(Path(plan_dir), summary)
