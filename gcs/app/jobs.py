"""CPU work of the app, run in spawned worker processes (never on the event loop).

Each function here is a top-level function of plain arguments returning plain JSON-able data,
so it can cross a process boundary. The proxy is cached per worker (path, mtime): the first
call of a site loads the PLY, later clicks reuse it.

* :func:`site_raster` — the top-down map: per 0.5 m cell the label and height of the highest
  proxy point (what a nadir photo shows), for the page's canvas.
* :func:`target_at` — a click on the map → ``target.seed_enu_m`` → the extracted, completed
  target (planning.semantics.target.extract_target, the CLI's own code and messages).
* :func:`plan_in_worker` — ``gcs plan``'s own :func:`gcs.workflow.plan_mission` with its stage
  progress sent to a queue; the app starts it in its own process so that Cancel can stop it.
* :func:`explore_plan` — ``gcs explore-plan``'s :func:`gcs.workflow.plan_exploration`: the nadir
  survey grid as a plan directory.
* :func:`proxy_in_worker` — ``gcs proxy``'s :func:`gcs.workflow.proxy_from_photos`: the
  exploration photos → the labelled proxy PLY and its ``.views.npz``, stages on a queue, in its
  own process (SfM takes a minute; Cancel stops it).
* :func:`blank_raster` — the map of a site with no proxy yet: the survey area, all unmapped, so
  the operator sees the exploration plan and the vehicle before anything is mapped.

A simulated site's world ends at its ground truth's extent: the survey area is clipped to it
by the CLI's own function (:func:`gcs.sim.world.scene_extent`).

The planner's warnings (``log.warning`` in planning/ and gcs/: a buffer reduced at the survey
edge, a tour search cut at its time cap, an exploration altitude lowered to the ceiling, ...)
are what ``gcs plan`` prints in the terminal; here :func:`captured_warnings` collects them in
the worker, sends each to the page as it comes (("warning", text) on the job's queue) and
writes them beside the plan (``SITE/plans/NAME/warnings.json``, :data:`WARNINGS_NAME`), so the
page shows them with the plan, also after a restart.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import os
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

MAP_CELL_M = 0.5
# A click takes the height of the highest proxy point this close to it horizontally (m), so
# a click on a roof becomes a seed on the roof (the CLI's seed is a 3D point).
CLICK_RADIUS_M = 0.75
TARGET_POINTS_SHOWN = 4000
WARNINGS_NAME = "warnings.json"
# The loggers whose warnings are the planner's (and the CLI workflow's) findings.
WARNING_LOGGERS = ("planning", "gcs")


@contextlib.contextmanager
def captured_warnings(queue=None):
    """Collect the WARNING (and worse) records of :data:`WARNING_LOGGERS` while the block runs:
    yields the list of their messages (each once), and puts ("warning", message) on ``queue``
    as each comes."""
    seen: list[str] = []

    class Collect(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            if not record.name.startswith(WARNING_LOGGERS):
                return
            text = record.getMessage()
            if text not in seen:
                seen.append(text)
                if queue is not None:
                    queue.put(("warning", text))

    handler = Collect(logging.WARNING)
    root = logging.getLogger()
    root.addHandler(handler)
    try:
        yield seen
    finally:
        root.removeHandler(handler)


def write_warnings(out_dir: str | Path, warnings: list[str]) -> None:
    from planning.io_util import write_json
    write_json(Path(out_dir) / WARNINGS_NAME, {"warnings": list(warnings)})


@functools.lru_cache(maxsize=4)
def _proxy(path: str, mtime_ns: int):
    from planning.proxy.model import ProxyModel
    return ProxyModel.from_ply(path)


def load_proxy(path: str | Path):
    path = str(path)
    return _proxy(path, os.stat(path).st_mtime_ns)


def site_raster(proxy_path: str, cell_m: float = MAP_CELL_M) -> dict:
    """Top-down raster of the proxy: ``labels`` / ``heights`` row-major from (x0, y0), -1 / null
    where no point falls; raises PlanningError (unreadable proxy) with the loader's message."""
    from planning import labels as L

    p = load_proxy(proxy_path)
    xyz, lab = p.points_enu, p.labels
    lo = np.floor(xyz[:, :2].min(axis=0) / cell_m) * cell_m
    ij = np.floor((xyz[:, :2] - lo) / cell_m).astype(np.int64)
    nx, ny = (ij.max(axis=0) + 1).tolist()
    flat = ij[:, 1] * nx + ij[:, 0]
    order = np.lexsort((xyz[:, 2], flat))         # by cell, then height: last one is the top
    last = np.r_[flat[order][1:] != flat[order][:-1], True]
    top = order[last]
    labels = np.full(nx * ny, -1, np.int64)
    heights = np.full(nx * ny, np.nan)
    labels[flat[top]] = lab[top]
    heights[flat[top]] = xyz[top, 2]
    present = sorted(int(v) for v in np.unique(lab))
    return {"x0": float(lo[0]), "y0": float(lo[1]), "cell_m": cell_m, "nx": nx, "ny": ny,
            "labels": labels.tolist(),
            "heights": [None if not np.isfinite(h) else round(float(h), 2) for h in heights],
            "names": {str(k): L.name_of(k) for k in present},
            "colors": {str(k): list(L.COLORS.get(k, (160, 160, 160))) for k in present},
            "points": len(lab)}


def seed_at(proxy_path: str, x: float, y: float) -> list[float]:
    """The 3D seed for a click at (x, y): the top of the proxy there (z 0 where nothing is)."""
    p = load_proxy(proxy_path)
    d = np.hypot(p.points_enu[:, 0] - x, p.points_enu[:, 1] - y)
    near = d <= CLICK_RADIUS_M
    z = float(p.points_enu[near, 2].max()) if near.any() else 0.0
    return [round(float(x), 2), round(float(y), 2), round(z, 2)]


def target_at(proxy_path: str, seed: list[float], surface_spacing_m: float,
              seed_radius_m: float) -> dict:
    """extract_target at ``seed``: footprint rings, a sample of its surface points, counts; or
    ``{"error": message}`` with the message the CLI prints for the same seed."""
    from planning.errors import PlanningError
    from planning.semantics.target import extract_target

    p = load_proxy(proxy_path)
    try:
        t = extract_target(p, seed, surface_spacing_m=surface_spacing_m,
                           seed_radius_m=seed_radius_m, source=proxy_path)
    except PlanningError as exc:
        return {"seed": seed, "error": str(exc)}
    polys = getattr(t.footprint, "geoms", [t.footprint])
    rings = [[[round(x, 2), round(y, 2)] for x, y in g.exterior.coords] for g in polys]
    k = max(1, len(t.points) // TARGET_POINTS_SHOWN)
    return {"seed": seed, "footprint": rings, "points": np.round(t.points[::k], 2).tolist(),
            "surface_points": int(len(t.points)), "completed": int(t.completed.sum()),
            "proxy_points": int(len(t.point_index)), "ground_z": round(t.ground_z, 2),
            "top_z": round(t.top_z, 2)}


def plan_in_worker(mission_path: str, out_dir: str, planner: str, lambda_: float | None,
                   baselines: bool, queue) -> None:
    """``gcs plan MISSION --out DIR`` in this process; ("stage", name) per pipeline stage, then
    ("done", None) or ("error", message) on ``queue``."""
    from gcs.workflow import plan_mission

    def job():
        with captured_warnings(queue) as warnings:
            plan_mission(Path(mission_path), Path(out_dir), planner=planner, lambda_=lambda_,
                         baselines=baselines, report=True,
                         progress=lambda stage: queue.put(("stage", stage)))
        write_warnings(out_dir, warnings)
        return {"warnings": warnings}

    _run_reporting(job, "planning", queue)


def _run_reporting(job, what: str, queue) -> None:
    """Run ``job()`` in a worker; ("done", its result) on ``queue``, or ("error", message):
    a PlanningError's own line, anything else named and logged with its traceback."""
    from planning.errors import PlanningError

    try:
        result = job()
    except PlanningError as exc:
        queue.put(("error", str(exc)))
        return
    except Exception as exc:                 # noqa: BLE001 - shown on the page, logged here
        log.exception("%s failed", what)
        queue.put(("error", f"{what} failed: {type(exc).__name__}: {exc}"))
        return
    queue.put(("done", result))


def warm() -> bool:
    """Import the planning stack once, so the first click does not pay for it."""
    import planning.semantics.target  # noqa: F401
    import planning.proxy.model  # noqa: F401
    return True


def proxy_arrays(proxy_path: str, max_points: int = 400_000):
    """(n, 3) float32 points and (n,) labels of the proxy, every k-th beyond ``max_points``."""
    p = load_proxy(proxy_path)
    k = max(1, int(np.ceil(len(p.labels) / max_points)))
    return p.points_enu[::k].astype(np.float32), p.labels[::k].copy()


def blank_raster(mission_path: str, cell_m: float = 1.0) -> dict:
    """The map before any proxy exists: the default survey area (``gcs explore-plan``'s) grown
    by a quarter on each side, every cell unmapped (a ground truth the mission names but that
    is not there yet clips nothing: the map shows before the site is complete)."""
    from gcs.sim.world import scene_extent
    from planning.config import load_mission
    from planning.plan.exploration import default_area

    m = load_mission(mission_path)
    lo, hi = default_area(m, scene_extent(m, missing_ok=True), None)
    pad = 0.25 * float(np.max(hi - lo))
    lo = np.floor((lo - pad) / cell_m) * cell_m
    nx, ny = (np.ceil((hi + pad - lo) / cell_m).astype(int)).tolist()
    return {"x0": float(lo[0]), "y0": float(lo[1]), "cell_m": cell_m, "nx": nx, "ny": ny,
            "labels": [-1] * (nx * ny), "heights": [None] * (nx * ny), "names": {},
            "colors": {}, "points": 0, "blank": True}


def explore_plan(mission_path: str, out_dir: str, altitude_m: float | None,
                 front_overlap: float, side_overlap: float, half_size_m: float | None) -> dict:
    """``gcs explore-plan MISSION --out DIR`` (same options); returns the summary the page
    shows: photos, altitude, GSD, overlaps, length, time, safety and the coverage note."""
    from gcs.sim.world import scene_extent
    from gcs.workflow import plan_exploration
    from planning.config import load_mission

    with captured_warnings() as warnings:
        summary = plan_exploration(load_mission(mission_path), Path(out_dir),
                                   altitude_m=altitude_m, front_overlap=front_overlap,
                                   side_overlap=side_overlap, half_size_m=half_size_m,
                                   scene_extent=scene_extent).summary()
    write_warnings(out_dir, warnings)
    return {**summary, "warnings": warnings}


def proxy_in_worker(mission_path: str, images: str, out: str, labels_from_render: bool,
                    cell_m: float, queue) -> None:
    """``gcs proxy IMAGES --mission MISSION --out OUT [--labels-from-render] --cell CELL`` in
    this process; ("stage", name) as it goes, then ("done", figures) or ("error", message)."""
    from gcs.workflow import proxy_from_photos

    def job():
        with captured_warnings(queue):
            return proxy_from_photos(images, mission_path, out,
                                     labels_from_render=labels_from_render, cell_m=cell_m,
                                     progress=lambda stage: queue.put(("stage", stage))).figures

    _run_reporting(job, "building the proxy", queue)
