"""The 3D view: one meshcat viewer for the app, embedded in the page as an iframe.

meshcat serves its viewer (``meshcat/viewer/dist``: index.html + main.min.js) from its own local
tornado server, so nothing comes from a CDN. Its Python side talks to that server over a
blocking zmq REQ socket; every call therefore runs on one dedicated thread (a single-worker
executor), which also keeps the socket to one thread, and the event loop never blocks on a
large scene. The plan is drawn by :mod:`gcs.preview`'s own :class:`LivePreview` (proxy by label,
surface quality, zones, path tube, frusta, home), which also follows the vehicle in flight.
"""

from __future__ import annotations

import asyncio
import logging
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

TARGET_RGB = (255, 150, 40)      # not the path's magenta: the tests tell them apart
SITE_POINT_SIZE_M = 0.35


class View3D:
    def __init__(self):
        self._exec = ThreadPoolExecutor(max_workers=1, thread_name_prefix="meshcat")
        self._viewer = None
        self.live = None            # LivePreview of the selected plan
        self.url: str | None = None     # meshcat's own viewer page
        self.ws_url: str | None = None  # its websocket, which the app bridges to the page
        self._target = None

    async def _run(self, fn, *args):
        return await asyncio.get_running_loop().run_in_executor(self._exec, fn, *args)

    async def start(self) -> str:
        from gcs.preview.viewer import _Viewer

        def make():
            self._viewer = _Viewer()
            return self._viewer.url
        self.url = await self._run(make)
        from urllib.parse import urlsplit
        self.ws_url = f"ws://{urlsplit(self.url).netloc}/"
        return self.url

    async def show_site(self, proxy_points: np.ndarray, proxy_labels: np.ndarray) -> None:
        """The proxy coloured by label, before any plan exists."""
        def draw():
            import meshcat.geometry as g
            from planning import labels as L
            vis = self._viewer.vis
            vis.delete()
            col = L.colors_for(proxy_labels).astype(np.float32) / 255.0
            vis["proxy"].set_object(g.PointCloud(proxy_points.astype(np.float32).T, col.T,
                                                 size=SITE_POINT_SIZE_M))
            c = proxy_points.mean(axis=0)
            span = float(np.ptp(proxy_points[:, :2], axis=0).max())
            vis["/Cameras/default"].set_transform(_translation(c))
            vis["/Cameras/default/rotated/<object>"].set_property(
                "position", [0.0, 0.6 * span, 0.6 * span])
            self._draw_target()
        await self._run(draw)

    async def show_target(self, points_enu) -> None:
        self._target = None if points_enu is None else np.asarray(points_enu, np.float32)
        await self._run(self._draw_target)

    def _draw_target(self) -> None:
        import meshcat.geometry as g
        node = self._viewer.vis["target"]
        if self._target is None or len(self._target) == 0:
            node.delete()
            return
        col = np.tile(np.array(TARGET_RGB, np.float32)[:, None] / 255.0,
                      (1, len(self._target)))
        node.set_object(g.PointCloud(self._target.T, col, size=0.45))

    async def show_plan(self, plan_dir: Path) -> None:
        """Draw a plan (gcs.preview's scene) and follow the vehicle on it from now on."""
        from gcs.preview import LivePreview

        def draw():
            self.live = LivePreview(plan_dir, viewer=self._viewer)
        await self._run(draw)

    async def follow(self, state) -> None:
        if self.live is not None:
            await self._run(self.live.follow, state)

    async def close(self) -> None:
        if self._viewer is not None:
            await self._run(self._viewer.close)
        self._exec.shutdown(wait=False)


def _translation(p) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = np.asarray(p, dtype=np.float64)
    return T
