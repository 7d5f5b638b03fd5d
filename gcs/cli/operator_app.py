"""Command `gcs app`: the operator app (a local web page) on a mission or a site folder."""

from __future__ import annotations

import asyncio
import signal
import threading
from pathlib import Path

import typer

from planning.errors import PlanningError

from .output import console, fail


def app_(site: Path = typer.Argument(Path("."), help="MISSION.toml or a site folder"),
         port: int = typer.Option(8765, help="TCP port (0: any free one)"),
         host: str = typer.Option("127.0.0.1", help="address to bind; other than "
                                  "127.0.0.1 requires the token printed at start"),
         open_: bool = typer.Option(False, "--open", help="open the page in a browser"),
         vehicle: str = typer.Option("udpin://0.0.0.0:14540", help="default vehicle URL")
         ) -> None:
    """Serve the operator app: site map and 3D view, target click, plan, fly, monitor."""
    from ..app.server import serve

    def announce(line: str) -> None:
        console.print(line, highlight=False, soft_wrap=True)
    _stop_on_termination()
    try:
        asyncio.run(serve(site, port, host, open_, vehicle, announce))
    except PlanningError as e:
        raise fail(e)
    except OSError as e:
        raise fail(f"cannot serve on {host}:{port}: {e.strerror or e}")
    except KeyboardInterrupt:
        pass


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def _stop_on_termination() -> None:
    """SIGTERM (a service manager, `kill`) and SIGHUP (the terminal closed) stop the app as
    Ctrl-C does: the server's cleanup kills its worker pool, stops a plan or proxy job and the
    3D viewer, and lands nothing half-written. Their default action ends the process at once
    and left the spawned workers behind, orphaned (issue 27)."""
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, _interrupt)


def register(app: typer.Typer) -> None:
    """Add `gcs app` to ``app``."""
    app.command("app")(app_)
