"""What every command prints: the two consoles and the one line an error ends in.

:func:`describe` turns an exception into that line and the exit code — 2 for bad input the user
can fix (``PlanningError``, ``LinkError``, an ``OSError`` on a named file), 1 for anything else
(a bug of ours) — and :func:`fail` prints it for a command that stops on purpose. The boundary
that applies them to whatever escapes a command is :class:`gcs.cli._Gcs`.
"""

from __future__ import annotations

import errno
import logging

import typer
from rich.console import Console

from planning.errors import PlanningError

from ..errors import LinkError

# Exit codes: 2 = the input is wrong (fix it and rerun), 1 = a bug (report it), 130 = Ctrl-C.
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 1
EXIT_INTERRUPTED = 130

console = Console()
err_console = Console(stderr=True)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def print_error(text: str) -> None:
    """``error: <text>`` on stderr, as one line (rich markup in ``text`` is printed as is)."""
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
    print_error(text)
    return code


def fail(exc: BaseException | str, code: int = 2) -> "typer.Exit":
    """Print one clear line for a user-fixable error and return the Exit to raise."""
    print_error(describe(exc)[0] if isinstance(exc, BaseException) else str(exc))
    return typer.Exit(code)
