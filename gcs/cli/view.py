"""`gcs preview`, `gcs report`, `gcs export`, `gcs import-plan`: see and exchange a plan.

Thin wrappers: each command reads its inputs, calls one library function and prints where the
result went (rich). Errors the user can fix print one line and exit 2
(:func:`gcs.cli.output.fail`).
"""

from __future__ import annotations

import time
from pathlib import Path

import typer

from planning.errors import PlanningError

from .output import console, fail


def _os_error(e: OSError) -> str:
    return f"{e.filename}: {e.strerror}" if e.filename else str(e)


def _plan_files(plan_dir: Path) -> tuple[Path, ...]:
    """The files of a plan directory an output must not replace."""
    return (Path(plan_dir) / "plan.json", Path(plan_dir) / "plan_data.npz")


def preview(
    plan_dir: Path = typer.Argument(..., help="plan directory (gcs plan ... --out DIR)"),
    static: bool = typer.Option(False, "--static",
                                help="write DIR/preview.html (self-contained) and exit"),
    out: Path | None = typer.Option(None, "--out", help="HTML file for --static"),
    color_by: str = typer.Option("segments", "--color-by",
                                 help="surface colour: segments | gsd"),
    seconds: float = typer.Option(0.0, "--seconds",
                                  help="live view: close after this long (0 = Ctrl-C)"),
) -> None:
    """3D preview in meshcat: proxy, surface quality, zones, graph, path, frustums."""
    from ..preview import LivePreview, write_static_html

    try:
        if static and out is not None:
            from planning.io_util import check_output_file
            check_output_file(out, inputs=_plan_files(plan_dir))
        if static:
            path = write_static_html(plan_dir, out, color_by)
            console.print(f"wrote [bold]{path}[/] (opens offline in any browser)")
            return
        with LivePreview(plan_dir, color_by) as lp:
            console.print(f"meshcat viewer: [bold]{lp.url}[/]  (Ctrl-C to stop)")
            t_end = time.monotonic() + seconds if seconds > 0 else float("inf")
            try:
                while time.monotonic() < t_end:
                    time.sleep(min(0.2, max(t_end - time.monotonic(), 0.0)))
            except KeyboardInterrupt:
                pass
    except PlanningError as e:
        raise fail(e)
    except OSError as e:                     # e.g. an output folder that is not writable
        raise fail(_os_error(e))


def report(
    plan_dir: Path = typer.Argument(..., help="plan directory"),
    compare: list[Path] = typer.Option(
        [], "--compare", help="another plan directory to compare with (repeatable)"),
) -> None:
    """Write DIR/report.html and DIR/report.png: metrics and quality plots."""
    from ..report import write_report

    try:
        from planning.io_util import check_output_file
        for name in ("report.html", "report.png"):     # before minutes of plotting
            check_output_file(Path(plan_dir) / name)
        html, png = write_report(plan_dir, tuple(compare))
    except PlanningError as e:
        raise fail(e)
    except OSError as e:                     # e.g. an output folder that is not writable
        raise fail(_os_error(e))
    console.print(f"wrote [bold]{html}[/] and [bold]{png}[/]")


def export(
    plan_dir: Path = typer.Argument(..., help="plan directory"),
    qgc: Path | None = typer.Option(None, "--qgc", help="QGroundControl .plan file"),
    kml: Path | None = typer.Option(None, "--kml", help="KML 2.2 file (Google Earth)"),
    altitude_frame: str = typer.Option("relative", "--frame",
                                       help="mission altitudes: relative | amsl"),
    gimbal: str = typer.Option("manager", "--gimbal", help="gimbal items: manager | mount"),
) -> None:
    """Export a plan for QGroundControl (.plan) and/or Google Earth (.kml)."""
    from .. import export as ex

    if qgc is None and kml is None:
        raise fail(PlanningError("nothing to do: give --qgc FILE and/or --kml FILE"))
    try:
        from planning.io_util import check_output_file
        for path in (qgc, kml):
            if path is not None:
                check_output_file(path, inputs=_plan_files(plan_dir))
        if qgc is not None:
            n = ex.write_qgc_plan(plan_dir, qgc, altitude_frame=altitude_frame,
                                  gimbal=gimbal)
            console.print(f"wrote [bold]{qgc}[/] ({n} mission items)")
        if kml is not None:
            ex.write_kml(plan_dir, kml)
            console.print(f"wrote [bold]{kml}[/]")
    except (PlanningError, ValueError) as e:
        raise fail(e)
    except OSError as e:
        raise fail(_os_error(e))


def import_plan(
    plan_file: Path = typer.Argument(..., help="QGroundControl .plan file"),
    out: Path = typer.Option(..., "--out", help="plan directory to write"),
    mission: Path | None = typer.Option(
        None, "--mission", help="mission TOML: put the plan in its frame and score it"),
) -> None:
    """Turn a plan made elsewhere (QGC waypoints, survey, Structure Scan) into DIR/plan.json."""
    from rich.markup import escape

    from planning.plan_file import read_plan

    from ..import_plan import import_qgc_plan

    try:
        from planning.io_util import check_output_dir
        check_output_dir(out, inputs=(plan_file,) + ((mission,) if mission else ()))
        path = import_qgc_plan(plan_file, out, mission_file=mission)
        safety = read_plan(path).safety
    except PlanningError as e:
        raise fail(e)
    except OSError as e:                     # e.g. an output folder that is not writable
        raise fail(_os_error(e))
    console.print(f"wrote [bold]{path}[/]; preview with `gcs preview {out}`")
    if not safety.safe:
        why = escape("; ".join(safety.reasons))
        console.print(f"[bold red]not safe to fly[/]: {why} (`gcs fly` refuses it without "
                      "--accept-unsafe)", highlight=False)


def register(app: typer.Typer) -> None:
    """Add `gcs preview`, `gcs report`, `gcs export`, `gcs import-plan` to ``app``."""
    app.command("preview")(preview)
    app.command("report")(report)
    app.command("export")(export)
    app.command("import-plan")(import_plan)
