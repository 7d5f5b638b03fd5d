"""`gcs explore-plan`, `gcs render-exploration`, `gcs proxy`: exploration flight → proxy model.

Paper §3.2. ``explore-plan`` writes the nadir survey grid as a plan directory; the vehicle flies
it (or ``render-exploration`` renders its photos from a synthetic scene's ground truth, so the
path works without a vehicle); ``proxy`` turns the photos into a labelled proxy PLY that
``gcs plan`` reads: SfM (:mod:`planning.proxy.sfm`), labels voted from per-image segmentations
(:mod:`planning.semantics.voting`).

The work is done elsewhere: :func:`gcs.workflow.plan_exploration` (the survey grid, clipped
to the simulated world's extent, :func:`gcs.sim.world.scene_extent`, where there is one),
:func:`gcs.workflow.proxy_from_photos` (photos → proxy), and for the simulator options
:mod:`simworld.proxy_completeness` (proxy vs a ground truth), :mod:`simworld.exploration_photos`
(rendering). The commands are thin wrappers: errors the user can fix print one line and exit 2;
outputs are written atomically (files) or swapped in whole (image folders).
"""

from __future__ import annotations

import time
from pathlib import Path

import typer

from planning.config import load_mission
from planning.errors import InputError, PlanningError

from .output import console, fail


def explore_plan(
    mission_file: Path = typer.Argument(..., help="mission TOML"),
    out: Path = typer.Option(..., "--out", help="plan directory to write (DIR/plan.json)"),
    altitude: float | None = typer.Option(
        None, "--altitude", help="survey height above ground, m (default 70, or the "
        "vehicle ceiling when lower)"),
    front_overlap: float = typer.Option(0.8, "--front-overlap", help="along-track overlap"),
    side_overlap: float = typer.Option(0.7, "--side-overlap", help="across-track overlap"),
    half_size: float | None = typer.Option(
        None, "--half-size", help="survey a square of this half side (m) around the "
        "target seed (default: the planning box + the largest buffer, within the "
        "ground-truth scene extent)"),
) -> None:
    """Nadir survey grid (exploration flight, paper §3.2) as DIR/plan.json."""
    from rich.markup import escape

    from ..sim.world import scene_extent
    from ..workflow import plan_exploration

    try:
        s = plan_exploration(load_mission(mission_file), out, altitude_m=altitude,
                             front_overlap=front_overlap, side_overlap=side_overlap,
                             half_size_m=half_size, scene_extent=scene_extent).summary()
    except PlanningError as e:
        raise fail(e)
    if not s["safe"]:
        console.print(f"[bold red]not safe[/] against the mission's proxy: "
                      f"{escape('; '.join(s['safety']))} (gcs fly refuses it without "
                      "--accept-unsafe)", highlight=False)
    console.print(f"wrote [bold]{out / 'plan.json'}[/]: {s['images']} nadir photos at "
                  f"{s['altitude_m']:.0f} m (GSD {s['gsd_cm']:.1f} cm, overlap front "
                  f"{s['front_overlap']:.0%} / side {s['side_overlap']:.0%}), path "
                  f"{s['path_length_m']:.0f} m, ~{s['flight_time_s'] / 60:.1f} min")
    console.print(s["coverage"])


def render_exploration_cmd(
    mission_file: Path = typer.Argument(..., help="mission TOML"),
    out: Path = typer.Option(..., "--out", help="image folder to write"),
    scene: str | None = typer.Option(
        None, "--scene", help="synthetic scene (house | lshape | random); default: the "
        "mission's [scene] ground_truth"),
    plan_file: Path | None = typer.Option(
        None, "--plan", help="plan directory or plan.json to render (default: plan the "
        "exploration grid)"),
    altitude: float | None = typer.Option(None, "--altitude", help="as explore-plan"),
    half_size: float | None = typer.Option(None, "--half-size", help="as explore-plan"),
    gps_noise: float = typer.Option(0.0, "--gps-noise", help="GNSS error (m, 1 sigma) "
                                    "added to the recorded positions"),
) -> None:
    """Render the exploration flight's photos (JPEG + GPS EXIF + pose JSON + labels/)."""
    from planning.plan.exploration import default_area, exploration_plan
    from planning.plan_file import read_plan
    from simworld.exploration_photos import render_exploration, scene_for

    try:
        t0 = time.perf_counter()
        mission = load_mission(mission_file)
        if plan_file is not None:
            plan = read_plan(plan_file)
        else:
            s = scene_for(mission, scene)
            lo, hi = default_area(mission, (s.extent_min, s.extent_max), half_size)
            plan = exploration_plan(mission, lo, hi, altitude)
        n = render_exploration(mission, plan, out, scene, gps_noise)
    except PlanningError as e:
        raise fail(e)
    console.print(f"wrote {n} photos to [bold]{out}[/] in {time.perf_counter() - t0:.1f} s")


def proxy_cmd(
    images: Path = typer.Argument(..., help="folder of exploration photos (JPEG, GPS EXIF)"),
    mission_file: Path = typer.Option(..., "--mission", help="mission TOML (frame, camera)"),
    out: Path = typer.Option(..., "--out", help="proxy PLY to write"),
    labels_from_render: bool = typer.Option(
        False, "--labels-from-render", help="label with the rendered label images in "
        "IMAGES/labels/ instead of the segmentation network (synthetic scenes)"),
    cell: float = typer.Option(0.5, "--cell", help="height-field grid spacing, m"),
) -> None:
    """Photos → labelled proxy PLY: SfM (pycolmap), 2.5D height field, label voting."""
    from simworld.proxy_completeness import completeness_lines, ground_truth_figures
    from simworld.exploration_photos import scene_for

    from ..workflow import proxy_from_photos
    try:
        if not 0.05 <= cell <= 10.0:
            raise InputError(f"{cell} out of range; allowed 0.05 .. 10 m", key="--cell")
        built = proxy_from_photos(images, mission_file, out,
                                  labels_from_render=labels_from_render, cell_m=cell)
    except PlanningError as e:
        raise fail(e)
    f, mission = built.figures, built.mission
    console.print(
        f"wrote [bold]{out}[/] ({f['proxy_points']} points, labels from {f['labels_from']}) "
        f"and {built.views.name}: {f['registered']}/{f['images']} photos registered, "
        f"{f['sparse_points']} sparse points, GPS registration RMS "
        f"{f['registration_rms_m']:.3f} m, {f['mean_views']:.1f} views per point, "
        f"{f['timings_s']['total']:.1f} s")
    console.print("labels: " + ", ".join(f"{k} {v}" for k, v in f["labels"].items())
                  + (f" ({f['overruled_by_height']} points the photos called street, water, "
                     "parking or other stand > 2 m above the ground: relabelled building or "
                     "tree)"
                     if f.get("overruled_by_height") else ""))
    if mission.scene.ground_truth is not None and mission.scene.ground_truth.exists():
        try:
            g = ground_truth_figures(built.result.proxy, scene_for(mission, None))
        except PlanningError as e:      # the proxy is written; the comparison is a bonus
            console.print(f"(no ground-truth comparison: {e})")
            return
        d = g["distance_to_gt_m"]
        console.print(
            f"vs ground truth ({mission.scene.ground_truth.name}): distance median "
            f"{d['median']:.3f} m, p90 {d['p90']:.3f} m; label agreement "
            f"{g['label_agreement']:.3f} (" + ", ".join(
                f"{k} {v:.2f}" for k, v in g["recall_per_class"].items()) + ")")
        for line in completeness_lines(g["completeness"]):
            console.print(line)


def register(app: typer.Typer) -> None:
    """Add `gcs explore-plan`, `gcs render-exploration`, `gcs proxy` to ``app``."""
    app.command("explore-plan")(explore_plan)
    app.command("render-exploration")(render_exploration_cmd)
    app.command("proxy")(proxy_cmd)
