"""Table 3 analogue: reconstruct the House from each planner's images and score the models.

    .venv/bin/python tools/bench_reconstruction.py                    # all methods
    .venv/bin/python tools/bench_reconstruction.py --methods circle30,global_ns --spatial

Paper §4.1.3: images rendered at the viewpoints of each method's path are reconstructed and the
point clouds compared with the ground-truth House (precision / completeness / F at 5 and 10 cm,
density against GSD = 2 cm). Methods:

- circle30 / circle20: the paper's orbit baselines (30 m altitude, 30 m radius; 20 m altitude,
  37 m radius; 100 oblique images pointing at the centre of the building), built here from that
  definition (``circle_plan``) because they need no planner;
- random, nbv, global_ns, global_b, global_bcs: ``gcs plan MISSION --out DIR --planner P`` with
  missions/house.toml (NS), house_b.toml (B) and house_bcs.toml (BCS).

Every method is evaluated by the same ``planning.evaluation`` pipeline (pycolmap on the CPU,
sparse points; see docs/evaluation.md), so rows compare on the same footing. Plans and
evaluations are kept under ``--out`` (``<method>/plan.json``, ``<method>/evaluation.json``) and
re-used with ``--reuse``. The table is printed and written to ``--out/table.md`` and
``--out/table.json``.
"""

from __future__ import annotations

import argparse
import json
import logging
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planning import evaluation as E
from planning.camera import yaw_pitch_from_forward
from planning.config import load_mission
from planning.errors import PlanningError
from planning.geodesy import LocalFrame
from planning.io_util import write_json, write_text
from planning.plan_file import write_plan_dir
from planning.plan_safety import checked
from planning.scene.synthetic import SyntheticScene

log = logging.getLogger("bench_reconstruction")

MISSIONS = ROOT / "missions"
# name: (row label, mission file, planner or circle (altitude_m, radius_m))
METHODS = {
    "circle30": ("Circle 30 m", "house.toml", (30.0, 30.0)),
    "circle20": ("Circle 20 m", "house.toml", (20.0, 37.0)),
    "random": ("Random", "house.toml", "random"),
    "nbv": ("Greedy NBV", "house.toml", "nbv"),
    "global_ns": ("Global (NS)", "house.toml", "global"),
    "global_b": ("Global (B)", "house_b.toml", "global"),
    "global_bcs": ("Global (BCS)", "house_bcs.toml", "global"),
}
CIRCLE_IMAGES = 100


def target_centre_enu(scene: SyntheticScene) -> np.ndarray:
    """Centre of the target's bounding box (the orbit's look-at point)."""
    tri = scene.triangles[scene.face_instance == scene.target_instance]
    v = scene.vertices[np.unique(tri)]
    return 0.5 * (v.min(axis=0) + v.max(axis=0))


def circle_plan(mission, scene: SyntheticScene, altitude_m: float, radius_m: float,
                n: int = CIRCLE_IMAGES) -> dict:
    """plan.json of an orbit: ``n`` images on a circle around the target, looking at its centre."""
    c = target_centre_enu(scene)
    az = np.radians(np.arange(n) * 360.0 / n)
    pos = np.column_stack([c[0] + radius_m * np.sin(az), c[1] + radius_m * np.cos(az),
                           np.full(n, altitude_m)])
    yaw, pitch = yaw_pitch_from_forward(c - pos)
    s = mission.scene
    frame = LocalFrame.from_origin(s.origin_lat_deg, s.origin_lon_deg, s.origin_alt_m)
    lat, lon, alt = frame.to_geodetic(pos)
    home = np.asarray(mission.vehicle.home_enu_m, float)
    hlat, hlon, halt = frame.to_geodetic(home[None])
    home_wp = {"enu_m": home.tolist(), "lat_deg": float(hlat[0]), "lon_deg": float(hlon[0]),
               "alt_m": float(halt[0]), "yaw_deg": 0.0, "gimbal_pitch_deg": 0.0,
               "capture": False, "kind": "home"}
    wps = [home_wp] + [{"enu_m": p.tolist(), "lat_deg": float(a), "lon_deg": float(b),
                        "alt_m": float(h), "yaw_deg": float(y), "gimbal_pitch_deg": float(t),
                        "capture": True, "kind": "view"}
                       for p, a, b, h, y, t in zip(pos, lat, lon, alt, yaw, pitch)] + [home_wp]
    path = np.array([w["enu_m"] for w in wps])
    cam = mission.camera
    return {"frame": {"origin_lat_deg": s.origin_lat_deg, "origin_lon_deg": s.origin_lon_deg,
                      "origin_alt_m": s.origin_alt_m},
            "waypoints": wps, "mission_file": str(mission.path.resolve()), "planner": "circle",
            "camera": {"sensor_width_mm": cam.sensor_width_mm,
                       "sensor_height_mm": cam.sensor_height_mm,
                       "focal_length_mm": cam.focal_length_mm,
                       "image_width_px": cam.image_width_px,
                       "image_height_px": cam.image_height_px},
            "metrics": {"path_length_m": float(np.linalg.norm(np.diff(path, axis=0),
                                                              axis=1).sum()),
                        "images": n, "restricted_length_m": {}, "prohibited_viewpoints": 0,
                        "predicted": {}, "timings_s": {},
                        "circle": {"altitude_m": altitude_m, "radius_m": radius_m}}}


def make_plan(method: str, out: Path, reuse: bool) -> Path:
    _, mission_file, how = METHODS[method]
    plan_dir = out / method
    if reuse and (plan_dir / "plan.json").exists():
        return plan_dir
    mission_path = MISSIONS / mission_file
    if isinstance(how, tuple):
        mission = load_mission(mission_path)
        scene = SyntheticScene.from_ply(mission.scene.ground_truth)
        write_plan_dir(plan_dir, checked(circle_plan(mission, scene, *how), mission,
                                         source=f"{method} orbit"))
        return plan_dir
    gcs = Path(sys.executable).with_name("gcs")
    cmd = [str(gcs), "plan", str(mission_path), "--out", str(plan_dir), "--planner", how,
           "--no-baselines", "--no-report"]
    log.info("%s: %s", method, " ".join(cmd))
    res = subprocess.run(cmd, check=False, capture_output=True, text=True)
    if res.returncode != 0:
        tail = (res.stderr or res.stdout).strip().splitlines()[-1:] or ["(no output)"]
        raise PlanningError(f"{method}: `{' '.join(cmd)}` failed: {tail[0]}")
    return plan_dir


def row(method: str, rec: dict) -> dict:
    s = rec["scores"]
    return {"method": METHODS[method][0], "images": rec["images"],
            "registered_pct": 100 * rec["registered_fraction"], "models": rec["models"],
            "density_gsd": 100 * s["density"]["gsd"], "density_15gsd": 100 * s["density"]["1.5gsd"],
            "precision_5": 100 * s["precision"]["5cm"], "precision_10": 100 * s["precision"]["10cm"],
            "completeness_5": 100 * s["completeness"]["5cm"],
            "completeness_10": 100 * s["completeness"]["10cm"],
            "f_5": 100 * s["f_score"]["5cm"], "f_10": 100 * s["f_score"]["10cm"],
            "target_points": s["num_target_points"],
            "reproj_px": rec["mean_reprojection_error_px"],
            "minutes": rec.get("wall_s", sum(rec["timings_s"].values())) / 60.0,
            "cpu_minutes": rec["cpu_s"] / 60.0 if "cpu_s" in rec else None}


COLUMNS = [("Method", "method", "{}"), ("Images", "images", "{}"),
           ("Reg. %", "registered_pct", "{:.0f}"), ("Models", "models", "{}"),
           ("Dens. GSD", "density_gsd", "{:.1f}"), ("Dens. 1.5·GSD", "density_15gsd", "{:.1f}"),
           ("Prec. 5 cm", "precision_5", "{:.1f}"), ("Prec. 10 cm", "precision_10", "{:.1f}"),
           ("Compl. 5 cm", "completeness_5", "{:.1f}"),
           ("Compl. 10 cm", "completeness_10", "{:.1f}"),
           ("F 5 cm", "f_5", "{:.1f}"), ("F 10 cm", "f_10", "{:.1f}"),
           ("Target pts", "target_points", "{}"), ("Reproj. px", "reproj_px", "{:.2f}"),
           ("Wall min", "minutes", "{:.1f}"), ("CPU min", "cpu_minutes", "{:.1f}")]


def markdown(rows: list[dict]) -> str:
    head = "| " + " | ".join(c[0] for c in COLUMNS) + " |"
    sep = "|" + "|".join("---" if i == 0 else "---:" for i in range(len(COLUMNS))) + "|"
    body = ["| " + " | ".join("-" if r.get(k) is None else f.format(r[k]) for _, k, f in COLUMNS)
            + " |" for r in rows]
    return "\n".join([head, sep, *body]) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", default=",".join(METHODS),
                    help=f"comma-separated subset of {', '.join(METHODS)}")
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "bench_reconstruction")
    ap.add_argument("--spatial", action="store_true", help="add GPS-prior spatial matching")
    ap.add_argument("--reuse", action="store_true",
                    help="re-use existing plans and evaluations under --out")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s: %(message)s")
    log.setLevel(logging.INFO)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        print(f"error: unknown method(s) {', '.join(unknown)}; allowed: {', '.join(METHODS)}",
              file=sys.stderr)
        return 2
    from rich.console import Console
    from rich.table import Table

    console = Console(width=180)  # the table is wide; never wrap it at 80 columns
    options = E.SfmOptions(spatial=args.spatial)
    gt_cache: dict[str, E.GroundTruthSurface] = {}
    rows, failed = [], []
    for method in methods:
        t0 = time.perf_counter()
        try:
            plan_dir = make_plan(method, args.out, args.reuse)
            ev_path = plan_dir / "evaluation.json"
            if args.reuse and ev_path.exists():
                rec = json.loads(ev_path.read_text())
            else:
                inp = E.load_plan_input(plan_dir)
                key = inp.scene_source
                if key not in gt_cache:
                    gt_cache[key] = E.visible_target_surface(inp.scene)
                rec = E.evaluate_plan_dir(inp, options, gt_cache[key])
                write_json(ev_path, rec)
        except PlanningError as e:
            console.print(f"[red]{method}: {e}[/]")
            failed.append(method)
            continue
        rows.append(row(method, rec))
        log.info("%s: %d images in %.1f min", method, rec["images"],
                 (time.perf_counter() - t0) / 60)
        console.print(f"{method}: done ({rows[-1]['images']} images, "
                      f"{(time.perf_counter() - t0) / 60:.1f} min)")
    t = Table(title="Reconstruction of the House (sparse SfM points, %)")
    for name, _, _ in COLUMNS:
        t.add_column(name, justify="left" if name == "Method" else "right",
                     no_wrap=name == "Method")
    for r in rows:
        t.add_row(*("-" if r.get(k) is None else f.format(r[k]) for _, k, f in COLUMNS))
    console.print(t)
    machine = f"{platform.machine()}, {platform.system()}, {__import__('os').cpu_count()} cores"
    md = markdown(rows)
    write_text(args.out / "table.md", md + f"\nMachine: {machine}. Matching: "
               f"{'sequential+spatial' if args.spatial else 'sequential'}.\n")
    write_json(args.out / "table.json", {"rows": rows, "machine": machine,
                                         "spatial": args.spatial, "failed": failed})
    console.print(f"wrote {args.out / 'table.md'} and {args.out / 'table.json'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
