"""`gcs app` stopped by a service manager or a closed terminal leaves no process behind
(issue 27, item 6): SIGTERM and SIGHUP shut it down as Ctrl-C does."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import urllib.request

import psutil
import pytest

from conftest import ROOT, write_mission


def _start(tmp_path):
    mission = write_mission(tmp_path / "site", "house")
    proc = subprocess.Popen([sys.executable, "-m", "gcs.cli", "app", str(mission), "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)))
    t0 = time.time()
    url = None
    while url is None and time.time() - t0 < 90:
        m = re.search(r"(http://127\.0\.0\.1:\d+/)", proc.stdout.readline())
        url = m.group(1) if m else None
    assert url, "gcs app printed no URL"
    while time.time() - t0 < 120:                    # the site loads in the worker pool
        try:
            with urllib.request.urlopen(url + "api/map", timeout=10) as r:
                if r.status == 200:
                    break
        except OSError:
            pass
        time.sleep(0.5)
    else:
        pytest.fail("the site map never loaded")
    return proc


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_terminating_the_app_leaves_no_process_behind(tmp_path, sig):
    proc = _start(tmp_path)
    children = []
    try:
        # The worker pool and the 3D view's meshcat server (started as the site loads).
        t0 = time.time()
        while time.time() - t0 < 60:
            children = psutil.Process(proc.pid).children(recursive=True)
            if any("meshcat" in " ".join(c.cmdline()) for c in children):
                break
            time.sleep(0.5)
        names = [" ".join(c.cmdline()) for c in children]
        assert any("meshcat" in n for n in names) and any("multiprocessing" in n for n in names)
        proc.send_signal(sig)
        assert proc.wait(60) == 0
        gone, alive = psutil.wait_procs(children, timeout=15)
        assert not alive, [p.cmdline() for p in alive]
    finally:
        for p in [psutil.Process(proc.pid), *children] if proc.poll() is None else children:
            if p.is_running():
                p.kill()                                 # a failed run leaves nothing either
        proc.wait(10)
