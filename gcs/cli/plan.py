"""Commands `gcs plan`, `gcs followup`, `gcs scene` and `gcs demo`: :func:`gcs.workflow.plan_mission`
and its summary table; the holes after a flight and their follow-up plan
(:mod:`gcs.workflow.followup`); a synthetic scene's files; the House plan flown on the simulated
vehicle."""

from __future__ import annotations

import contextlib
import logging
from pathlib import Path
from typing import Iterator, Optional

import numpy as np
import typer
from rich.table import Table

from planning.errors import PlanningError

from ..workflow import FRONTIER_STAGE, PlanOutput, plan_mission
from .output import console, fail

log = logging.getLogger(__name__)
ROOT = Path(__file__).resolve().parents[2]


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


def _frontier_table(p: PlanOutput) -> Table:
    """The frontier's plans beside the chosen one, with NBV's certainty at each length."""
    data, m = p.frontier, p.plan["metrics"]
    chosen = data["chosen"]
    t = Table(title=f"certainty vs length → {p.out / 'frontier'}")
    for col in ("budget", "length", "images", "flight time", "certainty", "NBV at length"):
        t.add_column(col, justify="right")
    c = np.asarray(data["nbv_curve"]).reshape(-1, 2)
    for row in data["frontier"]:
        k = np.searchsorted(c[:, 0], row["path_length_m"], side="right") - 1 if len(c) else -1
        t.add_row(f"{row['budget_m']:.0f} m", f"{row['path_length_m']:.0f} m",
                  str(row["images"]), f"{row['flight_time_s'] / 60:.1f} min",
                  f"{row['certainty']:.3f}", f"{c[k, 1]:.3f}" if k >= 0 else "–")
    t.add_row("chosen (λ)", f"{chosen['path_length_m']:.0f} m", str(chosen["images"]),
              f"{m['flight_time_s'] / 60:.1f} min", f"{chosen['certainty']:.3f}", "")
    return t


@contextlib.contextmanager
def _stage_status() -> Iterator:
    """A ``progress(stage)`` for :func:`plan_mission` that shows the stage on a spinner (from the
    first stage on, until the plan is written): "planning: <stage>", "planning the frontier"."""
    status = None

    def show(stage: str) -> None:
        nonlocal status
        text = "planning the frontier" if stage == FRONTIER_STAGE else f"planning: {stage}"
        if status is None:
            status = console.status(text)
            status.start()
        else:
            status.update(text)
    try:
        yield show
    finally:
        if status is not None:
            status.stop()


def _plan_and_show(mission: Path, out: Path, **options) -> PlanOutput:
    """Plan with the spinner, then print the frontier (if planned) and the summary."""
    try:
        with _stage_status() as show:
            p = plan_mission(mission, out, progress=show, **options)
    except PlanningError as e:
        raise fail(e)
    if p.frontier is not None:
        console.print(_frontier_table(p))
    _print_summary(console, p.plan, out)
    return p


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
    _plan_and_show(mission, out, planner=planner, lambda_=lambda_, baselines=baselines,
                   report=report, frontier=frontier)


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


def demo(out: Path = typer.Option(Path("out/demo"), "--out"),
         fly: bool = typer.Option(True, help="fly the plan on the built-in simulator"),
         speed_factor: float = typer.Option(10.0, help="simulator speed-up")) -> None:
    """Plan missions/house.toml, then fly it on the simulated vehicle."""
    _plan_and_show(ROOT / "missions" / "house.toml", out)
    if not fly:
        return
    from ..errors import LinkError
    from ..simulator import demo_flight

    try:
        summary = demo_flight(out, speed_factor=speed_factor)
    except (LinkError, PlanningError) as e:
        raise fail(e)
    t = Table(title="simulated flight", show_header=False)
    for k, v in summary.items():
        t.add_row(str(k), str(v))
    console.print(t)


def followup(plan_dir: Path = typer.Argument(..., help="the flown plan's directory (plan.json)"),
             out: Path = typer.Option(..., "--out", help="folder for the follow-up plan and "
                                      "holes.json"),
             photos: Optional[Path] = typer.Option(None, help="the flight's photos (default "
                                                   "DIR/photos, where `gcs fly --download` "
                                                   "puts them)"),
             min_directions: Optional[int] = typer.Option(
                 None, help="directions that cover a point (default 2: a stereo pair)"),
             budget: Optional[float] = typer.Option(
                 None, "--budget", help="the follow-up's length budget, m (default L_eucl)")
             ) -> None:
    """After the flight: the target surface its photos leave as holes, and a follow-up plan
    that flies them (OUT/plan.json, OUT/holes.json)."""
    from ..workflow.followup import plan_followup

    if budget is not None and not budget > 0:
        raise fail(f"--budget: {budget} out of range; allowed > 0 m")
    try:
        with console.status("follow-up: reading the flight") as status:
            f = plan_followup(plan_dir, out, photo_dir=photos, min_directions=min_directions,
                              budget_m=budget, progress=lambda s: status.update(f"follow-up: {s}"))
    except PlanningError as e:
        raise fail(e)
    h = f.holes
    console.print(f"holes: {h['holes']} of {h['surface_points']} surface points "
                  f"({h['hole_share']:.1%}) from {h['photos_scored']} photos"
                  + "".join(f"; {k} {v}" for k, v in h["by_reason"].items()))
    if h["by_part"]:
        console.print("  by part: " + ", ".join(f"{k} {v}" for k, v in h["by_part"].items()))
    if h.get("unreachable"):
        console.print(f"  no safe viewpoint closes {h['unreachable']} of them: "
                      + ", ".join(f"{k} {v}" for k, v in h["unreachable_by_part"].items()))
    if f.plan is None:
        console.print("nothing to fly" + (": no holes" if not h["holes"] else
                                          ": no safe viewpoint closes any hole")
                      + f" ({out / 'holes.json'})")
        return
    _print_summary(console, f.plan, out)


def register(app: typer.Typer) -> None:
    """Add `gcs plan`, `gcs followup`, `gcs scene` and `gcs demo` to ``app``."""
    app.command()(plan)
    app.command()(followup)
    app.command()(scene)
    app.command()(demo)
