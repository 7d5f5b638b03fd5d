"""`gcs` — the operator's command line (typer + rich).

Commands live next to the code they drive; each module named in ``_COMMAND_MODULES`` defines
``register(app)`` and adds its commands there. The command modules import their heavy
dependencies (open3d, torch, pycolmap, mavsdk) inside the command functions, so that parsing
the arguments and rejecting bad input takes a fraction of a second.

One error boundary for every command (:meth:`_Gcs.__call__`, :func:`exit_code_for`): whatever
escapes a command ends as exactly one line on stderr, never a traceback —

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

import errno
import importlib
import logging
import signal
import sys
import threading

import typer
from typer import _click as click   # typer 0.29 vendors click; its exceptions are these
from rich.console import Console

from planning.errors import PlanningError

from .errors import LinkError

log = logging.getLogger(__name__)

# Exit codes: 2 = the input is wrong (fix it and rerun), 1 = a bug (report it), 130 = Ctrl-C.
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 1
EXIT_INTERRUPTED = 130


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
            _print_error(f"{cmd}: {e.format_message()}{_given(e, args)} (see `{cmd} --help`)")
            sys.exit(EXIT_BAD_INPUT)
        except (typer.Abort, KeyboardInterrupt):
            sys.exit(EXIT_INTERRUPTED)
        except Exception as e:                          # noqa: BLE001 - the boundary
            sys.exit(exit_code_for(e))
        sys.exit(rv if isinstance(rv, int) else 0)


app = _Gcs(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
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


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _print_error(text: str) -> None:
    err_console.print("[bold red]error:[/] " + _one_line(text).replace("[", r"\["),
                      highlight=False, soft_wrap=True)


def describe(exc: BaseException) -> tuple[str, int]:
    """The one line (without ``error:``) and the exit code for an exception."""
    if isinstance(exc, (PlanningError, LinkError)):
        return str(exc), EXIT_BAD_INPUT
    if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
        where = exc.filename or "output"
        return f"{where}: disk full ({exc.strerror}); free space and rerun", EXIT_BAD_INPUT
    if isinstance(exc, OSError) and exc.filename is not None:
        # A file the user named (or a folder to write into) that cannot be used.
        what = exc.strerror or type(exc).__name__
        hint = {errno.EEXIST: "a file is in the way: give a new folder",
                errno.ENOTDIR: "a file is in the way: give a folder path",
                errno.EISDIR: "that is a folder: give a file path",
                errno.EACCES: "no permission: give a writable/readable path",
                errno.EPERM: "no permission: give a writable/readable path",
                errno.EROFS: "read-only file system: give a writable path",
                errno.ENOENT: "check the path"}.get(exc.errno, "")
        return f"{exc.filename}: {what}" + (f"; {hint}" if hint else ""), EXIT_BAD_INPUT
    text = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    return (f"internal error ({text}); this is a bug, please report it with the command "
            "line (rerun with --verbose for the traceback)", EXIT_INTERNAL)


def exit_code_for(exc: BaseException) -> int:
    """Print the one line for ``exc`` and return the exit code (the boundary's core)."""
    text, code = describe(exc)
    if code == EXIT_INTERNAL and logging.getLogger().isEnabledFor(logging.DEBUG):
        import traceback
        traceback.print_exception(exc)
    _print_error(text)
    return code


def fail(exc: BaseException | str, code: int = 2) -> "typer.Exit":
    """Print one clear line for a user-fixable error and return the Exit to raise."""
    _print_error(describe(exc)[0] if isinstance(exc, BaseException) else str(exc))
    return typer.Exit(code)


@app.callback()
def _main(verbose: bool = typer.Option(False, "--verbose", "-v", help="debug logging")) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    # Python warnings of the libraries (PIL's "Corrupt EXIF data", ...) are not the
    # operator's to act on: logged, shown with --verbose only. Our own warnings are log lines.
    logging.captureWarnings(True)
    if not verbose:
        logging.getLogger("py.warnings").setLevel(logging.ERROR)


for _name in _COMMAND_MODULES:
    importlib.import_module(_name).register(app)


if __name__ == "__main__":
    app()
