"""Commands `gcs plan`, `gcs scene` and `gcs demo`."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Optional

import numpy as np
import typer
from rich.table import Table

from planning.errors import PlanningError

log = logging.getLogger(__name__)
ROOT = Path(__file__).resolve().parents[1]


def _print_summary(console, plan: dict, out_dir: Path) -> None:
    m = plan["metrics"]
    p = m["predicted"]
    t = Table(title=f"{plan['planner']} plan → {out_dir / 'plan.json'}", show_header=False)
    t.add_row("path length", f"{m['path_length_m']:.0f} m")
    t.add_row("images", str(m["images"]))
    t.add_row("flight time (est.)", f"{m['flight_time_s'] / 60:.1f} min")
    t.add_row("certainty R(T)/J", f"{p['certainty']:.3f}  (Eq. 7 without segments: "
              f"{p['certainty_eq7']:.3f})")
    t.add_row("surface points seen", f"{p['fraction_seen']:.0%} of {p['surface_points']}")
    t.add_row("≥ 3 directions", f"{p['fraction_segments_ge_3']:.0%}")
    t.add_row("angle ≤ 15° / ≤ 30°", f"{p['fraction_angle_le_15']:.0%} / "
              f"{p['fraction_angle_le_30']:.0%}")
    t.add_row(f"distance ≤ d_max ({p['d_max_m']:.1f} m)", f"{p['fraction_distance_le_dmax']:.0%}")
    for label, metres in m["restricted_length_m"].items():
        t.add_row(f"above {label} (restricted)", f"{metres:.1f} m")
    t.add_row("viewpoints above prohibited", str(m["prohibited_viewpoints"]))
    g = m["graph"]
    t.add_row("camera graph", f"{g['nodes']} nodes, {g['edges']} edges, "
              f"{g['rewarding_nodes']} with reward")
    for name, b in m.get("baselines", {}).items():
        safe = "" if b.get("safe", True) else "  [unsafe]"
        t.add_row(f"baseline {name}", f"{b['path_length_m']:.0f} m, {b['images']:.0f} images, "
                  f"certainty {b['certainty']:.3f}{safe}")
    t.add_row("timings", ", ".join(f"{k} {v:.1f}s" for k, v in m["timings_s"].items()))
    console.print(t)


def run_frontier(result, out: Path, budgets_m=None, console=None) -> dict:
    """Plan the certainty-vs-length frontier beside ``result`` (the chosen plan, DIR/plan.json):
    one plan per length budget in DIR/frontier/L<budget>m/, the curve in
    DIR/frontier/frontier.json and DIR/frontier/frontier.png, a table on the console."""
    from planning.io_util import write_json
    from planning.pipeline import evaluate, frontier_results, plan_nbv, write_plan_dir

    site = result.site
    if console is not None:
        with console.status("planning the frontier"):
            plans = frontier_results(site, budgets_m)
    else:
        plans = frontier_results(site, budgets_m)
    rows = []
    for b, r in plans:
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
    from .report import write_frontier_figure
    write_frontier_figure(out / "frontier" / "frontier.png", data)
    if console is not None:
        t = Table(title=f"certainty vs length → {out / 'frontier'}")
        for col in ("budget", "length", "images", "flight time", "certainty", "NBV at length"):
            t.add_column(col, justify="right")
        c = np.asarray(nbv).reshape(-1, 2)
        for row in rows:
            k = np.searchsorted(c[:, 0], row["path_length_m"], side="right") - 1 if len(c) else -1
            t.add_row(f"{row['budget_m']:.0f} m", f"{row['path_length_m']:.0f} m",
                      str(row["images"]), f"{row['flight_time_s'] / 60:.1f} min",
                      f"{row['certainty']:.3f}", f"{c[k, 1]:.3f}" if k >= 0 else "–")
        t.add_row("chosen (λ)", f"{chosen['path_length_m']:.0f} m", str(chosen["images"]),
                  f"{m['flight_time_s'] / 60:.1f} min", f"{chosen['certainty']:.3f}", "")
        console.print(t)
    return data


def run_plan(mission_path: Path, out: Path, planner: str = "global",
             lambda_: Optional[float] = None, baselines: bool = True, report: bool = True,
             console=None, frontier: bool = False, progress=None) -> dict:
    """Plan a mission and write DIR/plan.json (+ data, + report); with ``frontier`` (global
    planner only) also the certainty-vs-length frontier (:func:`run_frontier`). Raises
    PlanningError.

    ``progress(stage)`` is called as each pipeline stage starts (``gcs app`` streams it)."""
    from planning.config import load_mission
    from planning.io_util import check_output_dir

    # Bad input first, before the heavy planning stack (open3d) is imported.
    mission = load_mission(mission_path)
    check_output_dir(out, inputs=(mission_path,))
    if not mission.scene.proxy.exists() and mission.scene.proxy_import is not None:
        from .cli_import import build_proxy
        build_proxy(mission)
    from planning.proxy.model import ProxyModel
    ProxyModel.from_ply(mission.scene.proxy)    # a bad proxy is named in a second, not after
    from planning.pipeline import make_plan, write_plan_dir

    if console is not None:
        with console.status("planning") as status:
            result = make_plan(mission, planner=planner, lambda_=lambda_, baselines=baselines,
                               progress=lambda s: status.update(f"planning: {s}"))
    else:
        result = make_plan(mission, planner=planner, lambda_=lambda_, baselines=baselines,
                           progress=progress)
    write_plan_dir(out, result)
    if frontier:
        run_frontier(result, out, console=console)
    if report:
        from .report import write_report

        write_report(out)
    return result.plan


def register(app: typer.Typer) -> None:
    from .cli import console, fail

    @app.command()
    def plan(mission: Path = typer.Argument(..., help="mission TOML file"),
             out: Path = typer.Option(..., "--out", help="plan directory to write"),
             planner: str = typer.Option("global", help="global | nbv | random | circle"),
             lambda_: Optional[float] = typer.Option(None, "--lambda",
                                                     help="path-length weight λ (Eq. 8)"),
             baselines: bool = typer.Option(True, help="also score the baselines"),
             report: bool = typer.Option(True, help="write report.html / report.png"),
             frontier: bool = typer.Option(
                 False, "--frontier", help="also plan at 10 length budgets up to L_eucl and "
                 "show certainty vs length (DIR/frontier/); DIR/plan.json stays the λ plan")
             ) -> None:
        """Plan the acquisition flight: writes DIR/plan.json and prints a summary."""
        if lambda_ is not None and not (0.0 <= lambda_ <= 1000.0):
            raise fail(f"--lambda: {lambda_} out of range; allowed 0..1000")
        if frontier and planner != "global":
            raise fail(f"--frontier: only with --planner global (got {planner!r})")
        try:
            p = run_plan(mission, out, planner, lambda_, baselines, report, console,
                         frontier=frontier)
        except PlanningError as e:
            raise fail(e)
        _print_summary(console, p, out)

    @app.command()
    def scene(name: str = typer.Argument(
            "house", help="house | lshape | random | farm | random_large"),
              out: Path = typer.Option(ROOT / "missions" / "scenes", "--out"),
              seed: int = typer.Option(0, help="layout seed (0 = the canonical scene)")) -> None:
        """Write a synthetic scene's ground-truth mesh and its exploration proxy (PLY)."""
        from simworld.raycast_proxy import proxy_from_nadir_rays
        from simworld.synthetic import build_scene

        try:
            s = build_scene(name, seed)
        except PlanningError as e:
            raise fail(e)
        stem = name if seed == 0 else f"{name}_{seed}"
        s.to_ply(out / f"{stem}_gt.ply")
        proxy = proxy_from_nadir_rays(s, seed=seed)
        proxy.to_ply(out / f"{stem}_proxy.ply")
        console.print(f"{stem}: {len(s.triangles)} faces → {out / (stem + '_gt.ply')}, "
                      f"{len(proxy)} proxy points → {out / (stem + '_proxy.ply')}")

    @app.command()
    def demo(out: Path = typer.Option(Path("out/demo"), "--out"),
             fly: bool = typer.Option(True, help="fly the plan on the built-in simulator"),
             speed_factor: float = typer.Option(10.0, help="simulator speed-up")) -> None:
        """Plan missions/house.toml, then fly it on the simulated vehicle."""
        mission = ROOT / "missions" / "house.toml"
        try:
            p = run_plan(mission, out, console=console)
        except PlanningError as e:
            raise fail(e)
        _print_summary(console, p, out)
        if not fly:
            return
        from .errors import LinkError
        from .simulator import demo_flight

        try:
            summary = demo_flight(out, speed_factor=speed_factor)
        except (LinkError, PlanningError) as e:
            raise fail(e)
        t = Table(title="simulated flight", show_header=False)
        for k, v in summary.items():
            t.add_row(str(k), str(v))
        console.print(t)
