"""Atomic writes: nothing half-written is ever left where a reader looks."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Iterator


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temp path in the destination folder; rename over ``path`` on success only."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix,
                               dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)   # mkstemp makes 0600; finished files get normal modes
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def read_toml(path: str | Path, what: str = "file") -> dict:
    """Parse a TOML file; InputError naming the file (missing, unreadable, invalid)."""
    import tomllib

    from .errors import InputError
    src = str(path)
    try:
        with open(src, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(f"{what} not found", source=src) from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"not valid TOML ({e})", source=src) from None
    except UnicodeDecodeError as e:
        raise InputError(f"not valid TOML (not UTF-8 text: byte {e.start})", source=src) from None
    except IsADirectoryError:
        raise InputError(f"is a folder; expected a {what} (TOML)", source=src) from None
    except OSError as e:
        raise InputError(f"cannot read ({e.strerror})", source=src) from None


def read_text(path: str | Path, what: str = "file") -> str:
    """The text of a file; InputError naming it (missing, unreadable, not UTF-8 text)."""
    from .errors import InputError
    src = str(path)
    try:
        return Path(src).read_text()
    except FileNotFoundError:
        raise InputError(f"{what} not found", source=src) from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read as text ({e})", source=src) from None


def write_json(path: str | Path, obj) -> None:
    """Write ``obj`` as indented JSON (NaN refused) to ``path``, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=1, allow_nan=False) + "\n")


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path``, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path``, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


# ---------------------------------------------------------------------------------------------
# Output paths, checked before any work is done (a bad --out found after a five-minute plan
# wastes the five minutes, and one found half-way leaves a folder half-written).


def _writable_ancestor(path: Path, src: str) -> None:
    """The nearest existing ancestor of ``path`` is a folder we can create files in."""
    from .errors import InputError
    anc = path.parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise InputError(f"{anc} is a file, not a folder; give a path in a folder", source=src)
    try:
        with tempfile.TemporaryFile(dir=anc):
            pass
    except OSError as e:
        raise InputError(f"cannot create files in {anc} ({e.strerror}); give a writable "
                         "folder", source=src) from None


def _same(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == Path(b).resolve()
    except OSError:
        return False


def check_output_dir(path: str | Path, inputs=()) -> None:
    """InputError unless ``path`` is an existing folder or one that can be created, and is
    none of ``inputs`` (files the command reads)."""
    from .errors import InputError
    path, src = Path(path), str(path)
    for inp in inputs:
        if _same(path, inp):
            raise InputError("the output folder is the input file; give a new folder",
                             source=src)
    if path.exists() and not path.is_dir():
        raise InputError("not a folder (a file is in the way); give a new or existing folder",
                         source=src)
    if path.is_dir():
        try:
            with tempfile.TemporaryFile(dir=path):
                pass
        except OSError as e:
            raise InputError(f"cannot write here ({e.strerror}); give a writable folder",
                             source=src) from None
    else:
        _writable_ancestor(path, src)


def check_output_file(path: str | Path, inputs=()) -> None:
    """InputError unless ``path`` can be written as a file without replacing one of
    ``inputs`` (the files the command reads: writing over them would destroy the input)."""
    from .errors import InputError
    path, src = Path(path), str(path)
    for inp in inputs:
        if _same(path, inp):
            raise InputError(f"would overwrite the input {Path(inp).name}; give another "
                             "output file", source=src)
    if path.is_dir():
        raise InputError("is a folder; give a file path", source=src)
    _writable_ancestor(path, src)
