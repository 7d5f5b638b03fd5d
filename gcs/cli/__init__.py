"""`gcs` — the operator's command line (typer + rich).

One module per command group, each with ``register(app)`` adding its commands: :mod:`.plan`
(plan, scene, demo), :mod:`.view` (preview, report, export, import-plan), :mod:`.imports`
(import-proxy, osm-overlay), :mod:`.proxy` (explore-plan, render-exploration, proxy),
:mod:`.evaluate` (evaluate), :mod:`.link` (connect, upload, fly, explore, sitl, sim) and
:mod:`.operator_app` (app). They parse the options, call :mod:`gcs.workflow` (or another
library function) and print; their heavy dependencies (open3d, torch, pycolmap, mavsdk) are
imported inside the command functions, so that parsing the arguments and rejecting bad input
takes a fraction of a second.

One error boundary for every command (:meth:`_Gcs.__call__`, :func:`.output.exit_code_for`):
whatever escapes a command ends as exactly one line on stderr, never a traceback —

* bad input the user can fix (``PlanningError``, ``LinkError``, an ``OSError`` on a named
  file, a malformed option) prints ``error: <file>: <key>: <what is wrong and what is
  allowed>`` and exits 2;
* anything else is a bug of ours: one line ``error: internal error (...)`` and exit 1, the
  traceback only with ``--verbose``;
* Ctrl-C exits 130 quietly.

Nothing half-written is left behind because every writer goes through
:mod:`planning.io_util` (temp file in the destination folder, renamed on success).
"""

from __future__ import annotations

import logging
import signal
import sys
import threading

import typer
from typer import _click as click   # typer 0.29 vendors click; its exceptions are these

from . import evaluate, imports, link, operator_app, plan, proxy, view
from .output import (EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED, console, describe,
                     err_console, exit_code_for, fail, print_error)

__all__ = ["app", "console", "err_console", "describe", "exit_code_for", "fail",
           "EXIT_BAD_INPUT", "EXIT_INTERNAL", "EXIT_INTERRUPTED"]

log = logging.getLogger(__name__)


class _Gcs(typer.Typer):
    """The typer app with the one error boundary around every command (module docstring)."""

    def __call__(self, *args, **kwargs):
        kwargs.setdefault("standalone_mode", False)   # click errors come to us, not to rich
        # Ctrl-C stops every command (gcs sitl stops PX4, gcs app its servers) even where the
        # parent ignored SIGINT, as a non-interactive shell does for a job started with `&`:
        # an ignored disposition is inherited, and Python then installs no handler of its own
        # (measured: `gcs sitl` under a background CI job did not stop on SIGINT and left PX4
        # running on the next test's port).
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.default_int_handler)
        try:
            rv = typer.main.get_command(self)(*args, **kwargs)
        except click.exceptions.NoArgsIsHelpError as e:   # `gcs` alone: the help was shown
            sys.exit(e.exit_code)
        except click.ClickException as e:               # a bad option or argument
            cmd = e.ctx.command_path if getattr(e, "ctx", None) is not None else "gcs"
            print_error(f"{cmd}: {e.format_message()}{_given(e, args)} (see `{cmd} --help`)")
            sys.exit(EXIT_BAD_INPUT)
        except (typer.Abort, KeyboardInterrupt):
            sys.exit(EXIT_INTERRUPTED)
        except Exception as e:                          # noqa: BLE001 - the boundary
            sys.exit(exit_code_for(e))
        sys.exit(rv if isinstance(rv, int) else 0)


app = _Gcs(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
           help="Plan, check and fly drone photo missions for 3D building reconstruction.")


def _given(e, args) -> str:
    """", given 'abc'" for a bad option value (click's message does not repeat it)."""
    opts = getattr(getattr(e, "param", None), "opts", None) or []
    argv = list(args[0]) if args and args[0] is not None else sys.argv[1:]
    for i, a in enumerate(argv[:-1]):
        if a in opts:
            return f", given {argv[i + 1]!r}"
    for a in argv:
        for o in opts:
            if a.startswith(o + "="):
                return f", given {a[len(o) + 1:]!r}"
    return ""


@app.callback()
def _main(verbose: bool = typer.Option(False, "--verbose", "-v", help="debug logging")) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    # Python warnings of the libraries (PIL's "Corrupt EXIF data", ...) are not the
    # operator's to act on: logged, shown with --verbose only. Our own warnings are log lines.
    logging.captureWarnings(True)
    if not verbose:
        logging.getLogger("py.warnings").setLevel(logging.ERROR)


# The command groups, in the order `gcs --help` lists them.
for _group in (plan, view, imports, proxy, evaluate, link, operator_app):
    _group.register(app)
