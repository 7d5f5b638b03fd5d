"""`gcs evaluate DIR`: render a plan's images, reconstruct them with COLMAP and score the model.

Paper §4.1.3 (Table 3) for one plan on a synthetic scene; the pipeline is
:mod:`simworld.evaluation` (rendering, scoring) around :mod:`planning.photogrammetry.reconstruction` (COLMAP,
dense stereo); user documentation docs/evaluation.md. Writes ``DIR/evaluation.json``
atomically (and the work products to ``DIR/evaluation/``); bad input prints one line, exits 2 and
writes nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from .output import console, fail


def score_table(record: dict, title: str) -> Table:
    """Rich table of one evaluation record (the row of Table 3 plus the SfM figures)."""
    from simworld.evaluation import NORMAL_MAX_ANGLE_DEG

    s = record["scores"]
    t = Table(title=title, show_header=True)
    t.add_column("quantity")
    t.add_column("value", justify="right")
    pct = lambda v: f"{100 * v:.1f} %"
    rows = [
        ("images", f"{record['images']}"),
        ("registered", (f"{record['registered']} ({pct(record['registered_fraction'])}), "
                        f"largest model {pct(record['registered_fraction_largest'])}")),
        ("models", f"{record['models']}"),
        ("points", (f"{s['num_points']} {record['points_kind']}, "
                    f"{s['num_target_points']} on target")),
        ("mean reprojection error",
         "-" if record["mean_reprojection_error_px"] is None
         else f"{record['mean_reprojection_error_px']:.2f} px"),
        ("registration RMSE to plan",
         "-" if record["alignment_rmse_m"] is None else f"{record['alignment_rmse_m']:.3f} m"),
    ]
    for name in ("precision", "completeness", "f_score"):
        for k, v in s[name].items():
            rows.append((f"{name.replace('_', '-')} @ {k}", pct(v)))
        if name == "completeness":
            for k, v in s.get("completeness_normal", {}).items():
                rows.append((f"completeness @ {k}, normals within {NORMAL_MAX_ANGLE_DEG:g}°", pct(v)))
    g = 100 * s["gsd_m"]
    rows.append((f"density NN < GSD ({g:.1f} cm)", pct(s["density"]["gsd"])))
    rows.append((f"density NN < 1.5 GSD ({1.5 * g:.1f} cm)", pct(s["density"]["1.5gsd"])))
    for name, r in (record.get("registration") or {}).items():
        rows.append((f"registered, {name} matching",
                     f"{r['registered']} of {r['images']} in {r['models']} model(s), largest "
                     f"{pct(r['registered_fraction_largest'])}"))
    d = record.get("dense")
    if d:
        rows.append(("dense stereo", f"{d['points']} fused points, "
                                     f"{pct(d['consistent_fraction'])} of pixels consistent, "
                                     f"{d['seconds_per_image']:.1f} s per photo"))
    sp = record.get("sparse_scores")
    if sp and record["points_kind"] != "sparse":
        rows.append(("sparse points: completeness @ 10cm",
                     f"{pct(sp['completeness']['10cm'])} ({sp['num_target_points']} on target)"))
    for k, v in rows:
        t.add_row(k, v)
    return t


def evaluate(
    plan_dir: Path = typer.Argument(..., help="plan directory (gcs plan ... --out DIR)"),
    scene: Optional[str] = typer.Option(
        None, "--scene", help="embedded ground-truth scene (house | lshape | random); "
                              "default: the mission's [scene] ground_truth"),
    seed: int = typer.Option(0, "--seed", help="seed of the embedded scene"),
    spatial: bool = typer.Option(True, "--spatial/--no-spatial",
                                 help="also map with GPS-prior spatial matches added "
                                      "(both registrations are reported)"),
    overlap: int = typer.Option(10, "--overlap", min=1,
                                help="temporal neighbours matched per image (window)"),
    dense: bool = typer.Option(True, "--dense/--sparse",
                               help="score dense MVS points (CPU plane sweep) or the "
                                    "sparse SfM points"),
    photos: Optional[Path] = typer.Option(
        None, "--photos", help="evaluate the photos a flight produced (e.g. DIR/photos after "
                               "`gcs fly --download`), with their poses as flown, instead of "
                               "rendering the planned poses"),
    gsd_cm: Optional[float] = typer.Option(None, "--gsd-cm",
                                           help="density reference (default: mission's)"),
) -> None:
    """Render the plan's images (or take a flight's, --photos), reconstruct (pycolmap SfM +
    CPU dense MVS), score vs GT."""
    from planning.errors import PlanningError
    from simworld.evaluation import evaluate_plan_dir, load_plan_input
    from planning.photogrammetry.reconstruction import ReconstructionOptions
    from planning.io_util import write_json

    try:
        inp = load_plan_input(plan_dir, scene, seed, gsd_cm, photos)
        with console.status(f"evaluating {len(inp.captures)} images ..."):
            record = evaluate_plan_dir(
                inp, ReconstructionOptions(spatial=spatial, sequential_overlap=overlap),
                dense=dense)
        write_json(plan_dir / "evaluation.json", record)
    except PlanningError as e:
        raise fail(e)
    console.print(score_table(record, f"Reconstruction of {plan_dir} (sequential matching, "
                                      f"window {record['sequential_overlap']}, "
                                      f"{record['points_kind']} points)"))
    console.print(f"wrote [bold]{plan_dir / 'evaluation.json'}[/] and "
                  f"[bold]{plan_dir / 'evaluation'}/[/]")


def register(app: typer.Typer) -> None:
    """Add `gcs evaluate` to ``app``."""
    app.command("evaluate")(evaluate)
