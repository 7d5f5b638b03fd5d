"""What the page shows of one plan folder, read from the files the CLI writes there.

* :func:`plan_geometry` — plan.json's waypoints, zones, home and metrics (the map and the
  metrics table), as before;
* :func:`plan_summary` — the plan in the operator's terms (:mod:`.verdict`): its title, the
  verdict against the mission it was planned from (``SITE/plans/NAME/mission.toml``, or the
  file plan.json names), the planner's warnings (``warnings.json``, :mod:`.jobs`), the
  baselines by readable names, the sorties (batteries), and that mission as the form's texts
  (selecting a plan shows the values it was planned with);
* :func:`plan_live` — what changes while and after it flies: the downloaded photos, and the
  flown track from the flight log (its ``telemetry`` records since the last ``session``), so a
  reloaded page, or a restarted app, shows the track and the thumbnails again.

Plain functions of a folder, called off the event loop (``asyncio.to_thread``).
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

from planning.errors import InputError, PlanningError
from planning.io_util import read_text

from ..flightlog import LOG_NAME
from . import verdict as V
from .jobs import WARNINGS_NAME

# The flown track sent to the page: points at least this far apart, at most this many.
TRACK_STEP_M = 0.3
TRACK_MAX = 4000


def read_plan_json(d: Path) -> dict:
    path = d / "plan.json"
    try:
        plan = json.loads(read_text(path, "plan.json"))
        if not isinstance(plan, dict) or not isinstance(plan["metrics"], dict):
            raise TypeError("not an object with metrics")
        return plan
    except (ValueError, KeyError, TypeError) as exc:
        raise _not_a_plan(path, exc) from None


def _not_a_plan(path: Path, exc: Exception) -> InputError:
    # A plan.json edited or cut short by hand: the site folder's input, not our bug.
    return InputError(f"not a plan.json as gcs plan writes it ({type(exc).__name__}: {exc}); "
                      "plan it again", source=str(path))


def plan_geometry(d: Path, name: str) -> dict:
    """What the map draws of the plan in ``d``: waypoints, zones, home, metrics."""
    plan = read_plan_json(d)
    try:
        return {"name": name, "waypoints": [
            {"enu_m": w["enu_m"], "capture": w["capture"], "yaw_deg": w["yaw_deg"],
             "kind": w["kind"]} for w in plan["waypoints"]],
            "zones": plan.get("zones", {}),
            "home": plan.get("vehicle", {}).get("home_enu_m"),
            "metrics": plan["metrics"], "planner": plan.get("planner"),
            "lambda": plan.get("lambda"), "safety": plan.get("safety"),
            "exploration": plan.get("exploration"),
            "photos": (d / "photos").is_dir(), "proxy": (d / "proxy.ply").exists()}
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise _not_a_plan(d / "plan.json", exc) from None


def _mission_of(d: Path, plan: dict):
    """The mission the plan was planned from (the app's copy, else the file plan.json names),
    or None where it cannot be read any more."""
    from planning.config import load_mission
    for path in (d / "mission.toml", plan.get("mission_file")):
        if path and Path(path).is_file():
            with contextlib.suppress(PlanningError, OSError, ValueError):
                return load_mission(path)
    return None


def summary_key(d: Path) -> tuple:
    """What :func:`plan_summary` depends on: the files' modification times."""
    def mt(p: Path):
        with contextlib.suppress(OSError):
            return p.stat().st_mtime_ns
        return None
    return tuple(mt(d / n) for n in ("plan.json", "plan_data.npz", "mission.toml",
                                     WARNINGS_NAME))


def plan_summary(d: Path) -> dict:
    """The plan in ``d`` in the operator's terms: ``title``, ``verdict``, ``warnings``,
    ``baselines`` (readable names), ``sorties``, ``form`` (its mission's texts, or None)."""
    from .site import form_text, mission_values

    plan = read_plan_json(d)
    mission = _mission_of(d, plan)
    v = mission.requirements.views_per_point if mission is not None else None
    completeness = None
    with contextlib.suppress(Exception):         # an old or foreign plan: no per-point data
        import numpy as np
        with np.load(d / "plan_data.npz") as z:
            if v and "surface_segments" in z.files:
                seg = z["surface_segments"]
                completeness = float(np.mean(seg >= v)) if len(seg) else None
    sorties = None
    with contextlib.suppress(Exception):         # the page still shows the rest
        from .. import mission_items as M
        from planning.plan_file import read_plan
        sorties = len(M.build_sorties(read_plan(d)))
    verdict = V.plan_verdict(
        plan, views_per_point=v, sorties=sorties, completeness=completeness,
        max_length_m=(mission.optimization.max_length_m
                      if mission is not None and plan.get("planner") == "global" else None))
    warnings: list[str] = []
    with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
        warnings = [str(w) for w in json.loads((d / WARNINGS_NAME).read_text())["warnings"]]
    baselines = [{"name": k, "label": V.baseline_label(k, b),
                  "path_length_m": b.get("path_length_m"), "images": b.get("images"),
                  "certainty": b.get("certainty"), "safe": b.get("safe"),
                  "unsafe_reason": b.get("unsafe_reason")}
                 for k, b in (plan["metrics"].get("baselines") or {}).items()
                 if isinstance(b, dict)]
    form = None
    if mission is not None:
        with contextlib.suppress(Exception):
            form = form_text(mission_values(mission))
    return {"title": V.plan_title(plan), "verdict": verdict, "warnings": warnings,
            "baselines": baselines, "sorties": sorties, "form": form}


def flown_track(d: Path) -> list[list[float]]:
    """The track of the plan's last flight (ENU m), from its flight log's ``telemetry``
    records since the last ``session`` record: points TRACK_STEP_M apart, at most TRACK_MAX."""
    import numpy as np
    from planning.geodesy import LocalFrame

    log = d / LOG_NAME
    if not log.is_file():
        return []
    rows: list[tuple[float, float, float]] = []
    with contextlib.suppress(OSError), log.open(errors="replace") as fh:
        for line in fh:
            with contextlib.suppress(ValueError, KeyError, TypeError, AttributeError):
                r = json.loads(line)
                if r.get("kind") == "session":
                    rows = []
                elif r.get("kind") == "telemetry" and r.get("in_air"):
                    rows.append((float(r["lat_deg"]), float(r["lon_deg"]), float(r["alt_m"])))
    if not rows:
        return []
    f = read_plan_json(d)["frame"]
    frame = LocalFrame.from_origin(f["origin_lat_deg"], f["origin_lon_deg"], f["origin_alt_m"])
    a = np.asarray(rows)
    a = a[np.isfinite(a).all(axis=1)]
    if not len(a):
        return []
    enu = frame.to_enu(a[:, 0], a[:, 1], a[:, 2])
    keep, last = [], None
    for k, p in enumerate(enu):
        if last is None or np.hypot(*(p[:2] - last[:2])) > TRACK_STEP_M:
            keep.append(k)
            last = p
    enu = enu[keep]
    if len(enu) > TRACK_MAX:
        enu = enu[np.linspace(0, len(enu) - 1, TRACK_MAX).astype(int)]
    return np.round(enu, 2).tolist()


def plan_live(d: Path) -> dict:
    """``photo_files`` (the downloaded JPEGs, sorted) and ``track_enu`` (:func:`flown_track`)."""
    photos = sorted(p.name for p in (d / "photos").glob("*.jpg")) if (d / "photos").is_dir() \
        else []
    return {"photo_files": photos, "track_enu": flown_track(d)}
