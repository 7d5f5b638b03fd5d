"""`gcs explore-plan`, `gcs render-exploration`, `gcs proxy`: exploration flight → proxy model.

Paper §3.2. ``explore-plan`` writes the nadir survey grid as a plan directory; the vehicle flies
it (or ``render-exploration`` renders its photos from a synthetic scene's ground truth, so the
path works without a vehicle); ``proxy`` turns the photos into a labelled proxy PLY that
``gcs plan`` reads: SfM (:mod:`planning.proxy.sfm`), labels voted from per-image segmentations
(:mod:`planning.semantics.voting`).

The work is done elsewhere: :mod:`planning.semantics.from_photos` (photos → proxy),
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


# ---------------------------------------------------------------------------------------------
# Commands


def write_exploration_plan(mission, out: Path, altitude_m: float | None = None,
                           front_overlap: float = 0.8, side_overlap: float = 0.7,
                           half_size_m: float | None = None):
    """What ``gcs explore-plan`` does (also ``gcs app``'s): the survey grid over the default
    area (clipped to the ground-truth scene where there is one), checked against the mission's
    proxy, written to ``out``. Returns (plan dict, typed plan, coverage note)."""
    from planning.plan.exploration import coverage_note, default_area, exploration_plan
    from planning.plan_file import write_plan_dir
    from planning.plan.safety import checked
    from simworld.exploration_photos import scene_for

    t0 = time.perf_counter()
    extent = None
    if half_size_m is None and mission.scene.ground_truth is not None:
        s = scene_for(mission, None)
        extent = (s.extent_min, s.extent_max)
    lo, hi = default_area(mission, extent, half_size_m)
    plan = exploration_plan(mission, lo, hi, altitude_m, front_overlap, side_overlap)
    plan["metrics"]["timings_s"]["explore_plan"] = time.perf_counter() - t0
    typed = checked(plan, mission, source="exploration plan")
    write_plan_dir(out, typed)
    return plan, typed, coverage_note(mission, lo, hi)


def register(app: typer.Typer) -> None:
    from .cli import console, fail

    @app.command("explore-plan")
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

        try:
            plan, typed, note = write_exploration_plan(load_mission(mission_file), out, altitude,
                                                       front_overlap, side_overlap, half_size)
            safety = typed.safety
        except PlanningError as e:
            raise fail(e)
        if not safety.safe:
            console.print(f"[bold red]not safe[/] against the mission's proxy: "
                          f"{escape('; '.join(safety.reasons))} (gcs fly refuses it without "
                          "--accept-unsafe)", highlight=False)
        m, ex = plan["metrics"], plan["exploration"]
        pr = m["predicted"]
        console.print(f"wrote [bold]{out / 'plan.json'}[/]: {m['images']} nadir photos at "
                      f"{ex['altitude_m']:.0f} m (GSD {pr['gsd_cm']:.1f} cm, overlap front "
                      f"{pr['front_overlap']:.0%} / side {pr['side_overlap']:.0%}), path "
                      f"{m['path_length_m']:.0f} m, ~{m['flight_time_s'] / 60:.1f} min")
        console.print(note)

    @app.command("render-exploration")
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

    @app.command("proxy")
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
        from planning.semantics.from_photos import build_proxy, write_proxy
        from simworld.exploration_photos import scene_for
        try:
            if not 0.05 <= cell <= 10.0:
                raise InputError(f"{cell} out of range; allowed 0.05 .. 10 m", key="--cell")
            mission = load_mission(mission_file)
            from planning.io_util import check_output_file
            check_output_file(out, inputs=(mission_file,))
            check_output_file(Path(out).with_suffix(".views.npz"))
            result = build_proxy(images, mission, labels_from_render, cell)
            side = write_proxy(result, out)
        except PlanningError as e:
            raise fail(e)
        f = result.figures
        console.print(
            f"wrote [bold]{out}[/] ({f['proxy_points']} points, labels from {f['labels_from']}) "
            f"and {side.name}: {f['registered']}/{f['images']} photos registered, "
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
                g = ground_truth_figures(result.proxy, scene_for(mission, None))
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
