"""The live preview: a meshcat view of a plan kept open while ``gcs fly`` (or ``gcs app``)
runs, with the vehicle, the reached waypoints and the photo positions added as they happen."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from planning.plan_file import read_plan_dir

from .scene import FRUSTUM_RGB, PHOTO_RGB, REACHED_RGB, VEHICLE_RGB, _hex, _translation
from .viewer import _Viewer

WAYPOINT_MATCH_M = 1.5       # a reached mission item is the plan waypoint this close to it


class LivePreview:
    """A live meshcat view of a plan, for ``gcs preview`` and for ``gcs fly`` to update.

    >>> with LivePreview(plan_dir) as lp:          # doctest: +SKIP
    ...     print(lp.url)
    ...     lp.update_vehicle([1.0, 2.0, 10.0], yaw_deg=90.0)
    ...     lp.mark_reached(3)                      # index into plan.json "waypoints"
    ...     lp.add_photo([1.0, 2.0, 10.0])

    Positions are ENU metres of the plan's frame; the link converts telemetry with
    ``planning.geodesy.LocalFrame.to_enu``.
    """

    def __init__(self, plan_dir: str | Path, color_by: str = "segments", viewer=None):
        self.plan = read_plan_dir(plan_dir)
        # ``viewer``: draw into an existing _Viewer (``gcs app`` keeps one); it stays open.
        self._own_viewer = viewer is None
        self._viewer = viewer if viewer is not None else _Viewer()
        self._photos: list[np.ndarray] = []
        self._reached: set[int] = set()
        # follow(): where the flight state was at the last tick.
        self._frame = None
        self._home_alt_m: float | None = None
        self._sortie = None
        self._items_done = 0
        self._captures_done = 0
        self._last_enu: np.ndarray | None = None
        self._last_yaw = 0.0
        try:
            self._viewer.draw(self.plan, color_by)
            self._draw_vehicle_model()
        except BaseException:
            if self._own_viewer:
                self._viewer.close()
            raise

    @property
    def url(self) -> str:
        return self._viewer.url

    @property
    def server_pid(self) -> int | None:
        return self._viewer.pid

    def _draw_vehicle_model(self) -> None:
        import meshcat.geometry as g

        body = self._viewer.vis["live/vehicle"]
        body["body"].set_object(g.Box([1.0, 1.0, 0.3]),
                                g.MeshBasicMaterial(color=_hex(VEHICLE_RGB)))
        # Nose along +y (north) at yaw 0, so a yaw rotation turns it to the heading.
        nose = np.array([[0, 0, 0], [0, 1.8, 0]], dtype=np.float32).T
        body["nose"].set_object(g.Line(g.PointsGeometry(nose),
                                       g.LineBasicMaterial(color=_hex(FRUSTUM_RGB))))
        body.set_property("visible", False)

    def update_vehicle(self, enu_m, yaw_deg: float) -> None:
        """Move the vehicle marker to ``enu_m`` (3,) heading ``yaw_deg`` (clockwise from N)."""
        p = np.asarray(enu_m, dtype=np.float64).reshape(3)
        a = -np.radians(float(yaw_deg))        # clockwise from north = negative about +z
        T = _translation(p)
        T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
        node = self._viewer.vis["live/vehicle"]
        node.set_transform(T)
        node.set_property("visible", True)

    def mark_reached(self, waypoint_index: int) -> None:
        """Mark waypoint ``waypoint_index`` (index into plan.json "waypoints") as reached."""
        import meshcat.geometry as g

        wps = self.plan.plan.waypoints
        i = int(waypoint_index)
        if not 0 <= i < len(wps) or i in self._reached:
            return
        self._reached.add(i)
        node = self._viewer.vis[f"live/reached/{i}"]
        node.set_object(g.Sphere(0.5), g.MeshBasicMaterial(color=_hex(REACHED_RGB)))
        node.set_transform(_translation(np.asarray(wps[i].enu_m, dtype=np.float64)))

    def add_photo(self, enu_m) -> None:
        """Add the position (3,) ENU where a photo was taken; all photos are one point cloud."""
        import meshcat.geometry as g

        self._photos.append(np.asarray(enu_m, dtype=np.float64).reshape(3))
        pts = np.asarray(self._photos, dtype=np.float32).T
        col = np.tile(np.array(PHOTO_RGB, np.float32)[:, None] / 255.0, (1, pts.shape[1]))
        self._viewer.vis["live/photos"].set_object(g.PointCloud(pts, col, size=0.8))

    def follow(self, state) -> None:
        """Update from a ``gcs.monitor.FlightState`` (read duck-typed); fits ``on_tick``.

        The vehicle marker goes to ``lat_deg/lon_deg/alt_m`` heading along its motion (or
        ``yaw_deg`` where the state has one); each newly reached position item of
        ``state.items`` marks the plan waypoint at its position; each new capture counted in
        ``state.captures`` adds a photo where the vehicle is (it holds at the viewpoint).
        """
        if self._frame is None:
            self._frame = self.plan.plan.frame
        sortie = getattr(state, "sortie", 0)
        if sortie != self._sortie:                 # a new sortie uploads new items
            self._sortie, self._items_done, self._captures_done = sortie, 0, 0
        lat, lon, alt = (float(getattr(state, k, np.nan)) for k in ("lat_deg", "lon_deg", "alt_m"))
        if np.isfinite([lat, lon, alt]).all():
            enu = self._frame.to_enu(lat, lon, alt)[0]
            yaw = float(getattr(state, "yaw_deg", np.nan))
            if not np.isfinite(yaw) and self._last_enu is not None:
                d = enu - self._last_enu
                yaw = (float(np.degrees(np.arctan2(d[0], d[1]))) % 360.0
                       if np.hypot(d[0], d[1]) > 0.2 else self._last_yaw)
            self._last_yaw = yaw if np.isfinite(yaw) else self._last_yaw
            self._last_enu = enu
            self.update_vehicle(enu, self._last_yaw)
            for _ in range(max(0, int(getattr(state, "captures", 0)) - self._captures_done)):
                self.add_photo(enu)
            self._captures_done = max(self._captures_done, int(getattr(state, "captures", 0)))
        items = list(getattr(state, "items", []) or [])
        reached = min(int(getattr(state, "reached", 0)), len(items))
        for it in items[self._items_done:reached]:
            i = self._waypoint_at(it)
            if i is not None:
                self.mark_reached(i)
        self._items_done = max(self._items_done, reached)

    def _waypoint_at(self, item) -> int | None:
        """Index of the plan waypoint at a position item's location (within 1.5 m), or None."""
        from ..mission_items import FRAME_GLOBAL_RELATIVE_ALT, NAV_COMMANDS

        if item.command not in NAV_COMMANDS or (item.x == 0 and item.y == 0):
            return None
        if self._home_alt_m is None:
            self._home_alt_m = self.plan.plan.home_geodetic[2]
        alt = item.z + self._home_alt_m if item.frame == FRAME_GLOBAL_RELATIVE_ALT else item.z
        p = self._frame.to_enu(item.x / 1e7, item.y / 1e7, alt)[0]
        d = np.linalg.norm(self.plan.plan.enu - p, axis=1)
        k = int(np.argmin(d))
        return k if d[k] <= WAYPOINT_MATCH_M else None

    @property
    def photos_enu(self) -> np.ndarray:
        return np.asarray(self._photos, dtype=np.float64).reshape(-1, 3)

    @property
    def reached(self) -> frozenset[int]:
        return frozenset(self._reached)

    def static_html(self) -> str:
        """The current live scene (vehicle, reached items, photos included) as static HTML."""
        return self._viewer.static_html()

    def close(self) -> None:
        if self._own_viewer:
            self._viewer.close()

    def __enter__(self) -> LivePreview:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
