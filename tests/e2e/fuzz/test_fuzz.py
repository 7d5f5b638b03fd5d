"""Bad input across every command, through the `gcs` command line (cases: tests/fuzz_cases.py).

For each case: exit code 2, exactly one output line ``error: ...`` naming what the case says
(file, key, value, what is allowed), no traceback, and the case's folder — its inputs and where
the output would go — byte-for-byte as before. The valid inputs the cases derive from must not
change either. Cases run two at a time (a thread pool launching processes, one per core); the
test prints the number of cases and every failure with its command line.

Cases marked ``xfail`` name the fix they wait for (code being rewritten elsewhere); they are
run and reported, and fail the test only if they unexpectedly pass (then drop the mark).

Cases whose command stops in an input reader (``Case.in_process``: the mission loader, the
proxy, QGroundControl, LAS / CityJSON, OSM and plan-directory readers, see
``fuzz_cases.IN_PROCESS_FAMILIES``)
call the same CLI app in this process, one after another, with the same argv and working
folder: the same checks apply to its exit status, to what it printed (Python's sys.stdout and
sys.stderr, C code's file descriptors 1 and 2, and the log records a process would have
printed, WARNING and above), and an exception escaping the app counts as a traceback. A few of
each family stay real processes (``KEEP_AS_PROCESS``), and so do the xfail cases (a reader that
accepts the breakage goes on working, under the process's timeout).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import io
import logging
import os
import re
import subprocess
import sys
import tempfile
import time
import traceback
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from unittest import mock

import pytest
from typer.main import get_command as _typer_get_command

from fuzz_cases import ROOT, Case, build_base, build_cases, tree_state

GCS = str(Path(sys.executable).parent / "gcs")
WORKERS = 2
_LIBC = ctypes.CDLL(None)


@pytest.fixture(scope="module")
def fuzz(tmp_path_factory):
    t0 = time.perf_counter()
    base = build_base(tmp_path_factory.mktemp("fuzz_base"))
    cases = build_cases(tmp_path_factory.mktemp("fuzz_cases"), base)
    print(f"\nfuzz: built {len(cases)} cases in {time.perf_counter() - t0:.1f} s")
    return base, cases


def _run_process(case: Case) -> tuple[int | None, str]:
    """`gcs ARGV` as a process: exit code (None: no answer in time) and stdout + stderr."""
    env = dict(os.environ, COLUMNS="100", NO_COLOR="1", TERM="dumb")
    try:
        r = subprocess.run([GCS, *case.argv], capture_output=True, text=True, cwd=ROOT,
                           timeout=case.timeout_s, env=env, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return None, ""
    return r.returncode, r.stdout + r.stderr


@functools.cache
def _click_command(app):
    return _typer_get_command(app)


def _run_in_process(case: Case) -> tuple[int | None, str]:
    """The CLI app the `gcs` script calls, here (main thread only: it redirects sys.stdout,
    sys.stderr, file descriptors 1 and 2 and the working folder). Returns the exit status and
    everything printed: Python's and C libraries' output, log records of WARNING and above (a
    process prints them on stderr, see gcs.cli._main) and the traceback of anything escaping
    the app."""
    import typer

    from gcs.cli import app

    buf = io.StringIO()
    fd_out = tempfile.TemporaryFile()           # what C code writes on file descriptors 1, 2
    sys.stdout.flush()
    sys.stderr.flush()
    saved_fds = os.dup(1), os.dup(2)
    os.dup2(fd_out.fileno(), 1)
    os.dup2(fd_out.fileno(), 2)
    handler = logging.StreamHandler(buf)
    handler.setLevel(logging.WARNING)
    root, py_warnings = logging.getLogger(), logging.getLogger("py.warnings")
    py_warnings_level = py_warnings.level
    root.addHandler(handler)
    code: int | None = 1
    try:
        # typer rebuilds the click command tree from the signatures on every call (~80 % of
        # an in-process case's time, profiled); a process builds it once too.
        with contextlib.chdir(ROOT), contextlib.redirect_stdout(buf), \
                contextlib.redirect_stderr(buf), \
                mock.patch.object(typer.main, "get_command", _click_command):
            try:
                app(list(case.argv), prog_name="gcs")
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
            except BaseException:           # noqa: BLE001 - a process would print it and die
                buf.write(traceback.format_exc())
    finally:
        _LIBC.fflush(None)                      # C stdio buffers, before the fds go back
        os.dup2(saved_fds[0], 1)
        os.dup2(saved_fds[1], 2)
        for fd in saved_fds:
            os.close(fd)
        # gcs.cli._main routes Python warnings into logging for the process's lifetime; this
        # process goes on running other tests.
        root.removeHandler(handler)
        logging.captureWarnings(False)
        py_warnings.setLevel(py_warnings_level)
    fd_out.seek(0)
    c_text = fd_out.read().decode("utf-8", "replace")
    fd_out.close()
    return code, buf.getvalue() + c_text


def check(case: Case) -> str | None:
    """Run one case; None if it failed cleanly as required, else what went wrong."""
    before = tree_state(case.watch)
    code, out = (_run_in_process if case.in_process else _run_process)(case)
    if code is None:
        return f"no answer within {case.timeout_s:.0f} s"
    out = out.strip()
    lines = [line for line in out.splitlines() if line.strip()]
    problems = []
    if code != 2:
        problems.append(f"exit code {code}")
    if "Traceback" in out:
        problems.append("traceback")
    if len(lines) != 1:
        problems.append(f"{len(lines)} output lines")
    elif not re.match(r"^error: \S", lines[0]):
        problems.append("the line does not start with 'error: '")
    else:
        missing = [e for e in case.expect if e.lower() not in lines[0].lower()]
        if missing:
            problems.append(f"the line does not name {missing}")
    after = tree_state(case.watch)
    if after != before:
        changed = sorted(set(before.items()) ^ set(after.items()))
        problems.append(f"folder changed: {[c[0] for c in changed][:4]}")
    if problems:
        return "; ".join(problems) + " | " + " / ".join(lines[:3])[:400]
    return None


def _run_all(cases: list[Case]) -> tuple[list[tuple[Case, str]], list[Case], float]:
    t0 = time.perf_counter()
    here = {i: check(c) for i, c in enumerate(cases) if c.in_process}
    wall_here = time.perf_counter() - t0
    with ThreadPoolExecutor(WORKERS) as pool:
        apart = dict(zip((i for i, c in enumerate(cases) if not c.in_process),
                         pool.map(check, [c for c in cases if not c.in_process])))
    results = [here[i] if i in here else apart[i] for i in range(len(cases))]
    wall = time.perf_counter() - t0
    failures = [(c, why) for c, why in zip(cases, results) if why and not c.xfail]
    xpassed = [c for c, why in zip(cases, results) if c.xfail and why is None]
    xfailed = [(c, why) for c, why in zip(cases, results) if c.xfail and why]
    by_family: dict[str, int] = {}
    for c in cases:
        by_family[c.family] = by_family.get(c.family, 0) + 1
    print(f"\nfuzz: {len(here)} input-reader cases in this process in {wall_here:.1f} s, "
          f"{len(apart)} as processes in {wall - wall_here:.1f} s")
    print(f"fuzz: {len(cases)} cases in {wall:.1f} s ({WORKERS} processes at a time): "
          + ", ".join(f"{k} {v}" for k, v in by_family.items()))
    for c, why in xfailed:
        print(f"  xfail {c.id}: {why}\n        waits for: {c.xfail}")
    for c in xpassed:
        print(f"  XPASS {c.id}: passes now, drop its xfail mark")
    for c, why in failures:
        print(f"  FAIL {c.id}: {why}\n       gcs {' '.join(c.argv)}")
    print(f"fuzz: {len(failures)} failures, {len(xfailed)} expected failures, "
          f"{len(xpassed)} unexpected passes")
    return failures, xpassed, wall


def _assert_clean(base_state_before, base, failures, xpassed):
    assert tree_state(base.root) == base_state_before, "a case changed the valid inputs"
    assert not failures, f"{len(failures)} case(s) did not fail cleanly (see the output)"
    assert not xpassed, f"{len(xpassed)} xfail case(s) pass now: drop their marks"


# About 1 min on two cores at load ~3 (105 processes of ~0.5-4 s CPU each; 101 input-reader
# cases in this process in 1.6 s); a loaded machine needs more than the suite's 600 s default.
# The long tail: 62 s (109 processes; 387 input-reader cases here in 5 s), same load.
@pytest.mark.timeout(1800)
def test_fuzz_fast(fuzz):
    base, cases = fuzz
    before = tree_state(base.root)
    fast = [c for c in cases if not c.slow]
    print(f"\nfuzz: {len(cases)} distinct cases in all, {len(fast)} in the default run")
    failures, xpassed, _ = _run_all(fast)
    _assert_clean(before, base, failures, xpassed)


@pytest.mark.slow
@pytest.mark.timeout(3600)
@pytest.mark.skipif(not os.environ.get("GCS_FUZZ_LONG_TAIL"),
                    reason="the fuzz's long tail (496 cases, 60-100 s): opt-in with "
                           "GCS_FUZZ_LONG_TAIL=1; every family runs in test_fuzz_fast")
def test_fuzz_long_tail(fuzz):
    base, cases = fuzz
    before = tree_state(base.root)
    failures, xpassed, _ = _run_all([c for c in cases if c.slow])
    _assert_clean(before, base, failures, xpassed)


def test_case_count_and_families(fuzz):
    """At least 300 distinct command lines, every command that reads input among them."""
    _, cases = fuzz
    assert len({c.argv for c in cases}) == len(cases) >= 300
    commands = {c.argv[0] for c in cases}
    assert commands >= {"plan", "proxy", "import-proxy", "osm-overlay", "import-plan", "export",
                        "preview", "report", "evaluate", "upload", "fly", "explore", "sim"}
    # Every case named to stay a real process exists (a misspelt name would run in process
    # and leave its reader without an end-to-end case), and each in-process family keeps some.
    from fuzz_cases import IN_PROCESS_FAMILIES, KEEP_AS_PROCESS
    names = {(c.family, c.name) for c in cases}
    for family, keep in KEEP_AS_PROCESS.items():
        assert {(family, n) for n in keep} <= names, (family, keep - {n for f, n in names
                                                                      if f == family})
    for family in IN_PROCESS_FAMILIES:
        fam = [c for c in cases if c.family == family]
        assert any(c.in_process for c in fam) and any(not c.in_process for c in fam), family
