"""Mission TOML → plan directory: what ``gcs plan`` and the app's Plan button run.

:func:`plan_mission` reads and checks the inputs first (mission, output folder, proxy: a bad one
is named in a second, before the planning stack is imported), builds the proxy from the
mission's ``[scene.import]`` on a first run, runs :func:`planning.pipeline.make_plan`, writes
DIR/plan.json + DIR/plan_data.npz, optionally the certainty-vs-length frontier
(:func:`plan_frontier`) and the report (:mod:`gcs.report`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:
    from planning.pipeline import PlanResult

Progress = Callable[[str], None]

# The stage :func:`plan_frontier` reports as it starts (after the pipeline's own stages).
FRONTIER_STAGE = "frontier"


@dataclass(frozen=True)
class PlanOutput:
    """A plan written by :func:`plan_mission`."""
    out: Path                   # the plan directory (plan.json, plan_data.npz, report.*)
    plan: dict                  # plan.json as written
    result: PlanResult          # the pipeline's result (site, arrays, trajectory)
    frontier: dict | None       # DIR/frontier/frontier.json's content, when it was planned


def plan_mission(mission_path: Path, out: Path, *, planner: str = "global",
                 lambda_: float | None = None, baselines: bool = True, report: bool = True,
                 frontier: bool = False, progress: Progress | None = None) -> PlanOutput:
    """Plan the mission at ``mission_path`` and write the plan directory ``out`` (+ the report
    with ``report``; + the frontier with ``frontier``, global planner only). Raises
    PlanningError (the input's file, key and what is allowed) before writing anything.

    ``progress(stage)`` is called as each pipeline stage starts, then with
    :data:`FRONTIER_STAGE` as the frontier starts (``gcs app`` streams them to the page)."""
    from planning.config import load_mission
    from planning.io_util import check_output_dir

    # Bad input first, before the heavy planning stack (open3d) is imported.
    mission = load_mission(mission_path)
    check_output_dir(out, inputs=(mission_path,))
    if not mission.scene.proxy.exists() and mission.scene.proxy_import is not None:
        from .proxy import proxy_from_import
        proxy_from_import(mission)
    from planning.proxy.model import ProxyModel
    ProxyModel.from_ply(mission.scene.proxy)    # a bad proxy is named in a second, not after
    from planning.pipeline import make_plan, write_plan_dir

    result = make_plan(mission, planner=planner, lambda_=lambda_, baselines=baselines,
                       progress=progress)
    write_plan_dir(out, result)
    curve = plan_frontier(result, out, progress=progress) if frontier else None
    if report:
        from ..report import write_report

        write_report(out)
    return PlanOutput(Path(out), result.plan, result, curve)


def plan_frontier(result: PlanResult, out: Path, budgets_m: tuple[float, ...] | None = None,
                  progress: Progress | None = None) -> dict:
    """Plan the certainty-vs-length frontier beside ``result`` (the chosen plan, DIR/plan.json):
    one plan per length budget in DIR/frontier/L<budget>m/, the curve in
    DIR/frontier/frontier.json and DIR/frontier/frontier.png. Returns frontier.json's content:
    ``frontier`` (a row per budget: budget_m, path_length_m, images, certainty, flight_time_s,
    plan), ``chosen`` (the λ plan) and ``nbv_curve`` ((n, 2) length m, certainty)."""
    import numpy as np

    from planning.io_util import write_json
    from planning.pipeline import evaluate, frontier_results, plan_nbv, write_plan_dir

    from ..report import write_frontier_figure

    if progress is not None:
        progress(FRONTIER_STAGE)
    site = result.site
    rows = []
    for b, r in frontier_results(site, budgets_m):
        d = out / "frontier" / f"L{b:04.0f}m"
        write_plan_dir(d, r)
        m = r.plan["metrics"]
        rows.append({"budget_m": round(float(b), 1), "path_length_m": m["path_length_m"],
                     "images": m["images"], "certainty": m["predicted"]["certainty"],
                     "flight_time_s": m["flight_time_s"], "plan": str(d / "plan.json")})
    nbv = result.arrays.get("curve_nbv")
    if nbv is None:
        _, _, nbv = evaluate(site, plan_nbv(site))
    m = result.plan["metrics"]
    chosen = {"path_length_m": m["path_length_m"], "images": m["images"],
              "certainty": m["predicted"]["certainty"], "plan": str(out / "plan.json"),
              "lambda": result.plan["lambda"]}
    data = {"frontier": rows, "chosen": chosen, "nbv_curve": np.asarray(nbv).tolist()}
    write_json(out / "frontier" / "frontier.json", data)
    write_frontier_figure(out / "frontier" / "frontier.png", data)
    return data
