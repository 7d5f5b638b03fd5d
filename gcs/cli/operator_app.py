"""Command `gcs app`: the operator app (a local web page) on a mission or a site folder."""

from __future__ import annotations

import asyncio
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
    try:
        asyncio.run(serve(site, port, host, open_, vehicle, announce))
    except PlanningError as e:
        raise fail(e)
    except OSError as e:
        raise fail(f"cannot serve on {host}:{port}: {e.strerror or e}")
    except KeyboardInterrupt:
        pass


def register(app: typer.Typer) -> None:
    """Add `gcs app` to ``app``."""
    app.command("app")(app_)
