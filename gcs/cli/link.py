"""`gcs connect`, `gcs upload`, `gcs fly`, `gcs explore`, `gcs sim`, `gcs sitl`: the link commands.

Thin wrappers over :mod:`gcs.workflow` (connect, upload, fly), :mod:`gcs.link`, :mod:`gcs.sim`
and :mod:`gcs.sitl`. A user-fixable problem (bad plan, no vehicle, rejected upload) prints one
line and exits 2.

A plan whose safety check failed (plan.json ``safety.safe`` false, or no safety record) is
refused before any connection is opened. ``--accept-unsafe`` lists the reasons and asks the
operator to type a confirmation on the terminal; where there is no terminal (a script, CI) it
refuses unless ``--yes`` confirms it as well, so an unsafe plan is never flown by a flag alone
that someone typed without seeing the reasons.
"""

from __future__ import annotations

import contextlib
import logging
import sys
from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape
from rich.table import Table

from planning.errors import PlanningError

from ..errors import LinkError
from .output import console, fail

# asyncio, mavsdk, pyproj (mission_items) are imported inside the commands: `gcs` starts, and
# rejects a bad command line, without them.

log = logging.getLogger(__name__)

URL_DEFAULT = "udpin://0.0.0.0:14540"
FRAME_HELP = "altitude frame of the mission items: relative (to home) or amsl"
GIMBAL_HELP = "gimbal items: manager (MAVLink gimbal v2) or mount (DO_MOUNT_CONTROL, older)"
UNSAFE_HELP = ("fly a plan whose safety check failed: lists the reasons and asks to confirm "
               "on the terminal")
YES_HELP = "with --accept-unsafe where there is no terminal (scripts): confirm without asking"
CONFIRM_TEXT = "fly unsafe"


def _run(coro):
    import asyncio

    try:
        return asyncio.run(coro)
    except (PlanningError, LinkError, ValueError) as exc:
        raise fail(exc) from None


def _table(rows) -> Table:
    t = Table(show_header=False, box=None)
    for k, v in rows:
        t.add_row(str(k), str(v))
    return t


def confirm_unsafe(plan_dir: Path, accept_unsafe: bool, yes: bool, console):
    """Read the plan and, before connecting, refuse it when unsafe (exit 2) or, with
    ``--accept-unsafe``, list its reasons and get the operator's confirmation. Returns (the
    plan, whether an unsafe plan was accepted)."""
    from ..session import load_plan, require_safe, unsafe_reasons

    try:
        plan = load_plan(plan_dir)
        reasons = unsafe_reasons(plan)
        if not reasons:
            return plan, False
        require_safe(plan, accept_unsafe)
    except PlanningError as exc:
        raise fail(exc) from None
    console.print("[bold red]This plan is not safe to fly:[/]")
    for r in reasons:
        console.print(f"  - {escape(r)}", highlight=False)
    if yes:
        console.print("accepted with --accept-unsafe --yes")
        return plan, True
    if not sys.stdin.isatty():
        raise fail("--accept-unsafe: no terminal to confirm on; add --yes to accept these "
                   "reasons from a script") from None
    answer = typer.prompt(f"Type '{CONFIRM_TEXT}' to fly it anyway", default="",
                          show_default=False)
    if answer.strip() != CONFIRM_TEXT:
        raise fail("not confirmed; nothing was sent to the vehicle") from None
    return plan, True


def connect(url: str = typer.Argument(URL_DEFAULT, help="MAVLink connection URL"),
            timeout: float = typer.Option(20.0, help="seconds to wait for the vehicle")):
    """Connect, pass the readiness gates (GPS fix, home, armable), show the vehicle."""
    import math

    from ..workflow import connect as connect_vehicle

    if not (math.isfinite(timeout) and 0 < timeout <= 3600):
        raise fail(f"--timeout: {timeout} out of range; allowed > 0 and <= 3600 s")
    console.print(_table(_run(connect_vehicle(url, timeout)).items()))


class _UploadBar:
    """The upload's transient progress bar, started when the upload itself starts (after the
    parameter line) and stopped when the command is done."""

    def __init__(self, stack: contextlib.ExitStack):
        self.stack, self.prog, self.task = stack, None, None

    def __call__(self, done: float, what: str) -> None:
        if self.prog is None:
            from rich.progress import Progress
            self.prog = self.stack.enter_context(Progress(console=console, transient=True))
            self.task = self.prog.add_task(what, total=1.0)
        self.prog.update(self.task, completed=done)


def upload(plan_dir: Path = typer.Argument(..., help="plan directory (plan.json)"),
           url: str = typer.Argument(URL_DEFAULT),
           sortie: int = typer.Option(1, help="which sortie (1-based)"),
           frame: str = typer.Option("relative", help=FRAME_HELP),
           gimbal: str = typer.Option("manager", help=GIMBAL_HELP),
           accept_unsafe: bool = typer.Option(False, "--accept-unsafe", help=UNSAFE_HELP),
           yes: bool = typer.Option(False, "--yes", help=YES_HELP)):
    """Upload one sortie with its geofence, read it back and compare item by item."""
    from ..workflow import upload as upload_sortie

    plan, accepted = confirm_unsafe(plan_dir, accept_unsafe, yes, console)

    async def go():
        with contextlib.ExitStack() as bar:     # the bar ends before an error is printed
            return await upload_sortie(plan, url, sortie=sortie, altitude_frame=frame,
                                       gimbal=gimbal, accept_unsafe=accepted,
                                       progress=console.print, fraction=_UploadBar(bar))
    up = _run(go())
    rep = up.report
    console.print(f"sortie {up.sortie}/{up.sorties}: {rep.mission_items} mission items and "
                  f"{rep.fence_items} fence items uploaded in {rep.upload_s:.2f} s, "
                  f"read back identical ({rep.verify_s:.2f} s); {up.captures} captures")


def _fly(plan_dir, url, frame, gimbal, resume, download, live, prompt, preview=False,
         accept_unsafe=False, yes=False, sitl=False, speed=10.0, px4=None, refly=False):
    """What `gcs fly` and `gcs explore` share: confirm, check the URL, start PX4 SITL and the
    3D view where asked, fly (:func:`gcs.workflow.fly`), stop them, print the summary."""
    from ..link import check_url
    from ..session import FlyOptions
    from ..workflow import fly as fly_plan

    plan, accepted = confirm_unsafe(plan_dir, accept_unsafe, yes, console)
    if not sitl:
        try:        # before the flight log is opened in the plan directory
            check_url(url)
        except LinkError as e:
            raise fail(e) from None
    px4_proc = None
    if sitl:            # the dry run has a camera and a gimbal: photos are confirmed
        from ..sitl import PayloadOptions
        px4_proc, url = _start_sitl(plan_dir, None, speed, px4, None, PayloadOptions(
            Path(plan_dir) / "sitl_camera", plan_dir=Path(plan_dir)))
    viewer = None
    if preview:
        from ..preview import LivePreview
        viewer = LivePreview(plan_dir)
        console.print(f"3D view: {viewer.url}")
    # No terminal, nobody to press Enter: sorties then follow each other (battery checked).
    opts = FlyOptions(altitude_frame=frame, gimbal=gimbal, resume=resume, refly_missed=refly,
                      download=download,
                      live=live and console.is_terminal,
                      prompt_between=prompt and sys.stdin.isatty(),
                      observer=viewer.follow if viewer is not None else None,
                      accept_unsafe=accepted, speed_factor=speed if sitl else 1.0)
    try:
        flown = _run(fly_plan(plan_dir, url, opts, plan=plan, live_display=console))
    finally:
        if viewer is not None:
            viewer.close()
        if px4_proc is not None:
            px4_proc.stop()
            console.print("PX4 SITL stopped")
    console.print(_table(flown.figures()))
    if not flown.summary["complete"]:       # flown to the end, but photos are missing
        console.print(flown.summary["remedy"], style="bold red", markup=False, highlight=False)
        raise typer.Exit(2)
    return flown


def fly(plan_dir: Path = typer.Argument(..., help="plan directory (plan.json)"),
        url: str = typer.Argument(URL_DEFAULT),
        frame: str = typer.Option("relative", help=FRAME_HELP),
        gimbal: str = typer.Option("manager", help=GIMBAL_HELP),
        resume: bool = typer.Option(False, help="continue the interrupted sortie "
                                    "(flight log) after a battery swap"),
        refly_missed: bool = typer.Option(False, "--refly-missed", help="fly only the "
                                          "captures whose photo the camera never confirmed "
                                          "(flight log)"),
        download: bool = typer.Option(False, help="download the photos afterwards"),
        live: bool = typer.Option(True, help="live view and keys p/r/h/l"),
        prompt: bool = typer.Option(True, help="ask for a battery swap between sorties"),
        preview: bool = typer.Option(False, help="live meshcat 3D view of the vehicle, "
                                     "reached items and photos"),
        accept_unsafe: bool = typer.Option(False, "--accept-unsafe", help=UNSAFE_HELP),
        yes: bool = typer.Option(False, "--yes", help=YES_HELP),
        sitl: bool = typer.Option(False, help="dry run: start PX4 SITL at the plan's home, "
                                  "fly on it (URL ignored), stop it at the end"),
        speed: float = typer.Option(10.0, help="with --sitl: PX4's simulation speed"),
        px4: Optional[Path] = typer.Option(None, help="with --sitl: the PX4 SITL kit's "
                                           "`run` script (default $GCS_PX4_SITL or "
                                           "../shared/px4-sitl/run)")):
    """Fly every sortie of a plan: upload+verify, checks, arm, start, monitor, log."""
    _fly(plan_dir, url, frame, gimbal, resume, download, live, prompt, preview,
         accept_unsafe, yes, sitl, speed, px4, refly_missed)


def explore(plan_dir: Path = typer.Argument(..., help="exploration plan directory"),
            url: str = typer.Argument(URL_DEFAULT),
            frame: str = typer.Option("relative", help=FRAME_HELP),
            resume: bool = typer.Option(False, help="continue an interrupted flight"),
            live: bool = typer.Option(True),
            prompt: bool = typer.Option(True),
            accept_unsafe: bool = typer.Option(False, "--accept-unsafe", help=UNSAFE_HELP),
            yes: bool = typer.Option(False, "--yes", help=YES_HELP)):
    """Fly the exploration plan, then download its photos to PLAN_DIR/photos (FTP)."""
    flown = _fly(plan_dir, url, frame, "manager", resume, True, live, prompt, False,
                 accept_unsafe, yes)
    console.print(f"photos in [bold]{flown.photos_dir}[/]: "
                  f"{flown.summary['photos_downloaded']} (`gcs proxy {flown.photos_dir} ...`)")


def _start_sitl(plan_dir, home, speed, px4, instance, payload=None):
    """Start PX4 SITL at the plan's home (or ``home``); print where to connect. ``payload``
    (:class:`gcs.sitl.PayloadOptions`): with the simulated camera and gimbal beside it."""
    from planning.errors import InputError

    from ..sitl import Sitl, parse_home, plan_home
    try:
        if plan_dir is not None and home is not None:
            raise InputError("give --plan DIR or --home LAT,LON,ALT, not both", key="home")
        where = plan_home(plan_dir) if plan_dir is not None else (
            parse_home(home) if home is not None else None)
        if where is None:
            raise InputError("PX4 SITL needs a home: --plan DIR (its first waypoint) or "
                             "--home LAT,LON,ALT_AMSL", key="home")
        proc = Sitl.start(where, speed=speed, kit=px4, instance=instance, payload=payload)
    except (PlanningError, LinkError) as exc:
        raise fail(exc) from None
    lat, lon, alt = where
    console.print(f"PX4 SITL instance {proc.instance} (×{speed:g}) ready at home "
                  f"{lat:.7f}, {lon:.7f}, {alt:.1f} m AMSL; connect with [bold]{proc.url}"
                  "[/]")
    if proc.payload is not None:
        p = proc.payload
        console.print(f"camera (component 100) and gimbal (154) of system {proc.instance + 1} "
                      f"beside it; photos in {p.photo_dir}, downloads over the camera's own "
                      f"link [bold]{p.ftp_url}[/] or through PX4 (FTP to component 100); "
                      f"payload log {p.log_path}")
    return proc, proc.url


def sitl(plan: Optional[Path] = typer.Option(None, help="plan directory: home = its first "
                                             "waypoint"),
         home: Optional[str] = typer.Option(None, help="lat,lon,alt_amsl (instead of "
                                            "--plan)"),
         speed: float = typer.Option(10.0, help="simulation speed (×10, ×20 on 2 cores)"),
         px4: Optional[Path] = typer.Option(None, help="the kit's `run` script (default "
                                            "$GCS_PX4_SITL, then ../shared/px4-sitl/run)"),
         instance: Optional[int] = typer.Option(None, help="PX4 instance (ports +I); "
                                                "default the first free one"),
         payload: bool = typer.Option(False, "--payload", help="with the simulated camera "
                                      "and gimbal on PX4's payload links (the gimbal manager "
                                      "on); camera and scene from --plan"),
         photos: Path = typer.Option(Path("sitl_photos"), help="with --payload: the camera's "
                                     "photo folder"),
         photo_scale: float = typer.Option(1.0, help="with --payload: render photos at this "
                                           "size factor"),
         drop_every: int = typer.Option(0, help="with --payload, a fault: the camera loses "
                                        "every N-th shot silently (0: none)")):
    """Start PX4 SITL (the real autopilot, SIH quad) at the plan's home until Ctrl-C."""
    import math
    import signal
    import time

    from ..sitl import PayloadOptions
    if payload and not (math.isfinite(photo_scale) and 0 < photo_scale <= 8):
        raise fail(f"--photo-scale: {photo_scale} out of range; allowed > 0 and <= 8")
    if payload and drop_every < 0:
        raise fail(f"--drop-every: {drop_every} out of range; allowed >= 0 (0: no fault)")

    def _stop(*_):
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, _stop)        # a SIGTERM stops PX4 too, as Ctrl-C does
    opts = PayloadOptions(photos, plan_dir=plan, photo_scale=photo_scale,
                          drop_every=drop_every) if payload else None
    proc, url = _start_sitl(plan, home, speed, px4, instance, payload=opts)
    fly_dir = plan if plan is not None else "DIR"
    console.print(f"fly it: [bold]gcs fly {fly_dir} {url}[/]; Ctrl-C stops PX4 "
                  f"(console: {proc.log_path})")
    try:
        # until Ctrl-C, or until PX4 or the payload beside it ends by itself
        while proc.proc.poll() is None and (proc.payload is None or
                                            proc.payload.proc.poll() is None):
            time.sleep(0.5)
        if proc.proc.poll() is not None:
            console.print(f"PX4 SITL exited ({proc.proc.returncode}): {proc.console_tail(4)}")
        else:
            console.print(f"the payload exited ({proc.payload.proc.returncode}); see "
                          f"{proc.payload.log_path}")
        raise typer.Exit(2)
    except KeyboardInterrupt:
        pass
    finally:
        proc.stop()
    console.print("PX4 SITL stopped")


def sim(plan: Optional[Path] = typer.Option(None, help="plan directory: home, scene frame, "
                                            "camera and ground-truth scene from it"),
        scene: Optional[str] = typer.Option(None, help="house | lshape | GT mesh .ply"),
        speed_factor: float = typer.Option(1.0, help="simulated seconds per second"),
        connect: str = typer.Option("udpout://127.0.0.1:14540",
                                    help="where to send (PX4 SITL's API port by default)"),
        home: Optional[str] = typer.Option(None, help="lat,lon,alt_amsl"),
        photos: Path = typer.Option(Path("sim_photos"), help="the vehicle's photo storage"),
        photo_scale: float = typer.Option(1.0, help="render photos at this size factor"),
        max_items: int = typer.Option(500, help="mission item limit of the vehicle"),
        payload_for: Optional[int] = typer.Option(None, help="instead of a vehicle: the "
                                                  "simulated camera and gimbal for the PX4 "
                                                  "SITL instance running as INSTANCE (started "
                                                  "with MNT_MODE_IN=4, MNT_MODE_OUT=2)")):
    """Run the simulated vehicle (MAVSDK server components) until Ctrl-C."""
    if payload_for is not None:
        _sim_payload(payload_for, plan, scene, photos, photo_scale)
    from ..sim.__main__ import main as sim_main, parse_args as sim_args
    argv = ["--connect", connect, "--speed-factor", str(speed_factor), "--photos",
            str(photos), "--photo-scale", str(photo_scale), "--max-items", str(max_items)]
    if plan is not None:
        argv += ["--plan", str(plan)]
    if scene is not None:
        argv += ["--scene", scene]
    if home is not None:
        argv += ["--home", home]
    sim_args(argv)          # bad options: one line, before the banner and the start
    console.print(f"simulated vehicle sending to {connect} (fly it with "
                  f"`gcs fly DIR {URL_DEFAULT}`); Ctrl-C stops it")
    raise typer.Exit(sim_main(argv))


def _sim_payload(instance: int, plan, scene, photos, photo_scale) -> None:
    """`gcs sim --payload-for I`: the payload (gcs.sim.payload) attached to a running PX4."""
    from ..sim.payload import main as payload_main, parse_args as payload_args
    from ..sitl import CAMERA_FTP_PORT
    argv = ["--instance", str(instance), "--photos", str(photos), "--photo-scale",
            str(photo_scale), "--ftp-port", str(CAMERA_FTP_PORT + instance)]
    if plan is not None:
        argv += ["--plan", str(plan)]
    if scene is not None:
        argv += ["--scene", scene]
    try:
        payload_args(argv)      # bad options: one line, before the banner and the start
    except PlanningError as exc:
        raise fail(exc) from None
    console.print(f"camera and gimbal for PX4 SITL instance {instance} (photos in {photos}; "
                  f"the camera's own link udpout://127.0.0.1:{CAMERA_FTP_PORT + instance}); "
                  "Ctrl-C stops them")
    raise typer.Exit(payload_main(argv))


def register(app: typer.Typer) -> None:
    """Add `gcs connect`, `upload`, `fly`, `explore`, `sitl` and `sim` to ``app``."""
    for command in (connect, upload, fly, explore, sitl, sim):
        app.command()(command)
