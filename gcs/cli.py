"""`gcs` — the operator's command line (typer + rich).

Commands live next to the code they drive; each module named in ``_COMMAND_MODULES`` defines
``register(app)`` and adds its commands there. Errors the user can fix (PlanningError,
LinkError) print one red line and exit 2; nothing half-written is left behind.
"""

from __future__ import annotations

import importlib
import logging

import typer
from rich.console import Console

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Plan, check and fly drone photo missions for 3D building reconstruction.")
console = Console()
err_console = Console(stderr=True)

# One line per command module.
_COMMAND_MODULES = (
    "gcs.cli_plan",
    "gcs.cli_view",
    "gcs.cli_import",
    "gcs.cli_proxy",
    "gcs.cli_eval",
    "gcs.cli_link",
    "gcs.cli_app",
)


def fail(exc: BaseException, code: int = 2) -> "typer.Exit":
    """Print one clear line for a user-fixable error and return the Exit to raise."""
    err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
    return typer.Exit(code)


@app.callback()
def _main(verbose: bool = typer.Option(False, "--verbose", "-v", help="debug logging")) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")


for _name in _COMMAND_MODULES:
    importlib.import_module(_name).register(app)


if __name__ == "__main__":
    app()
