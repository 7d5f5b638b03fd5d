"""The dry run as docs/link.md tells a new user: `gcs sitl --plan DIR` in one process, then
`gcs fly DIR URL` (the URL it printed); Ctrl-C stops PX4. And the errors without a kit."""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from gcs.cli import app
from link_fixtures import make_plan, skip_without_px4, write_plan_dir

ROOT = Path(__file__).resolve().parents[3]
runner = CliRunner()


@pytest.mark.px4
@skip_without_px4()
def test_gcs_sitl_then_gcs_fly_flies_the_plan_and_ctrl_c_stops_px4(tmp_path):
    d = write_plan_dir(tmp_path / "plan", make_plan(n_views=4))
    sitl = subprocess.Popen([sys.executable, "-m", "gcs.cli", "sitl", "--plan", str(d),
                             "--payload", "--photos", str(tmp_path / "camera")],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env={**os.environ, "COLUMNS": "200"})
    try:
        url, lines, deadline = None, [], time.time() + 90
        while url is None and time.time() < deadline and sitl.poll() is None:
            line = sitl.stdout.readline()
            lines.append(line)
            m = re.search(r"connect with (udpin://0\.0\.0\.0:\d+)", line)
            url = m.group(1) if m else None
        assert url, "".join(lines)
        r = runner.invoke(app, ["fly", str(d), url, "--no-live", "--no-prompt"])
        assert r.exit_code == 0, r.output
        assert "vehicle parameters (read back): GF_MAX_VER_DIST=60.0" in \
            " ".join(r.output.split())
        assert re.search(r"items_reached +18\b", r.output)
        assert re.search(r"captures_confirmed +4\b", r.output)     # the camera beside PX4
        sitl.send_signal(signal.SIGINT)
        out, _ = sitl.communicate(timeout=60)     # PX4 gets 15 s for SIGTERM, then SIGKILL
    finally:
        if sitl.poll() is None:         # a failure above: SIGTERM still stops PX4 with it
            sitl.terminate()
            try:
                sitl.wait(30)
            except subprocess.TimeoutExpired:
                sitl.kill()
                sitl.wait()
    assert "PX4 SITL stopped" in out
    port = int(url.rsplit(":", 1)[1])
    from gcs.sitl import _port_free
    assert _port_free(port - 14540 + 18570)          # PX4 itself is gone too


def test_without_a_kit_or_a_home_one_clear_line(tmp_path, monkeypatch):
    monkeypatch.setenv("GCS_PX4_SITL", str(tmp_path / "nowhere"))
    r = runner.invoke(app, ["sitl", "--home", "48.1,11.5,519"])
    assert r.exit_code == 2
    assert "no PX4 SITL kit found ($GCS_PX4_SITL:" in " ".join(r.output.split())
    r = runner.invoke(app, ["sitl"])
    assert r.exit_code == 2 and "needs a home" in r.output
    r = runner.invoke(app, ["sitl", "--home", "48.1,11.5"])
    assert r.exit_code == 2 and "expected LAT,LON,ALT_AMSL" in r.output
