"""The meshcat viewer that draws a scene (:mod:`.scene`), and the static HTML written from it.

meshcat's zmq server is a child process that outlives the Visualizer; :class:`_Viewer` always
stops it by its pid. :func:`write_static_html` renders the scene with meshcat's own
``static_html`` (the viewer's JavaScript inlined, the scene as data: URLs, so the file opens
offline).
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import signal
import subprocess
from pathlib import Path

from planning.io_util import write_text
from planning.plan_file import PlanDir, read_plan_dir

from .scene import _camera_pose, _translation, scene_items

log = logging.getLogger(__name__)


class _Viewer:
    """A meshcat Visualizer with its own zmq server, stopped by pid on close."""

    def __init__(self):
        import meshcat

        out = io.StringIO()
        with contextlib.redirect_stdout(out):      # meshcat prints its URL; we log it
            self.vis = meshcat.Visualizer()
        self.proc: subprocess.Popen | None = self.vis.window.server_proc
        self.url: str = self.vis.url()
        log.info("meshcat server pid %s at %s", self.pid, self.url)

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def draw(self, pd: PlanDir, color_by: str = "segments") -> None:
        self.vis.delete()
        for it in scene_items(pd, color_by):
            node = self.vis[it.path]
            node.set_object(it.obj)
            if it.transform is not None:
                node.set_transform(it.transform)
            if not it.visible:
                node.set_property("visible", False)
        centre, offset = _camera_pose(pd)
        self.vis["/Cameras/default"].set_transform(_translation(centre))
        # The camera object sits in meshcat's y-up "rotated" frame: (x, y, z)_enu -> (x, z, -y).
        self.vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [float(offset[0]), float(offset[2]), float(-offset[1])])

    def static_html(self) -> str:
        return self.vis.static_html()

    def close(self) -> None:
        """Stop the zmq server child by pid (the Visualizer itself cannot)."""
        if self.proc is None:
            return
        proc, self.proc = self.proc, None
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)
        for s in (proc.stdout, proc.stderr):
            if s is not None:
                s.close()
        with contextlib.suppress(Exception):
            self.vis.window.zmq_socket.close(linger=0)


def write_static_html(plan_dir: str | Path, out: str | Path | None = None,
                      color_by: str = "segments") -> Path:
    """Render DIR/preview.html (self-contained, opens offline); returns its path."""
    pd = read_plan_dir(plan_dir)
    out = Path(out) if out is not None else pd.path / "preview.html"
    viewer = _Viewer()
    try:
        viewer.draw(pd, color_by)
        html = viewer.static_html()
    finally:
        viewer.close()
    write_text(out, html)
    log.info("wrote %s (%.1f MB)", out, len(html) / 1e6)
    return out
