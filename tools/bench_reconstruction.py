"""Table 3 analogue: reconstruct the House from each planner's images and score the models.

    .venv/bin/python tools/bench_reconstruction.py                    # all methods, dense
    .venv/bin/python tools/bench_reconstruction.py --methods circle30,global_ns --sparse

Paper §4.1.3: images rendered at the viewpoints of each method's path are reconstructed and the
point clouds compared with the ground-truth House (precision / completeness / F at 5 and 10 cm,
density against GSD = 2 cm). Methods:

- circle30 / circle20: the paper's orbit baselines (30 m altitude, 30 m radius; 20 m altitude,
  37 m radius; 100 oblique images pointing at the centre of the building), built here from that
  definition (``circle_plan``) because they need no planner;
- random, nbv, global_ns, global_b, global_bcs: ``gcs plan MISSION --out DIR --planner P`` with
  missions/house.toml (NS), house_b.toml (B) and house_bcs.toml (BCS).

Every method is evaluated by the same ``simworld.evaluation`` pipeline (pycolmap SfM with
sequential matching, window 10, and again with spatial matches added; CPU plane-sweep dense
MVS, :mod:`planning.photogrammetry.dense`; see docs/evaluation.md), so rows compare on the same footing.
Equal image counts: each method with more photos than ``--equal`` (default: the Global (NS)
plan's count) is also scored on a subset of that size with the same poses — the first photos in
flight order (a flight stopped early) for planned paths, evenly spaced photos for the orbits —
its dense points recomputed with neighbours chosen inside the subset. Plans and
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

from simworld import evaluation as E
from planning.photogrammetry import reconstruction as R
from planning.camera import yaw_pitch_from_forward
from planning.config import load_mission
from planning.errors import PlanningError
from planning.geodesy import LocalFrame
from planning.io_util import write_json, write_text
from planning.plan_file import write_plan_dir
from planning.plan.safety import checked
from simworld.synthetic import SyntheticScene

log = logging.getLogger("bench_reconstruction")

MISSIONS = ROOT / "missions"
# name: (row label, mission file, planner or circle (altitude_m, radius_m))
METHODS = {
    "global_ns": ("Global (NS)", "house.toml", "global"),
    "global_b": ("Global (B)", "house_b.toml", "global"),
    "global_bcs": ("Global (BCS)", "house_bcs.toml", "global"),
    "circle30": ("Circle 30 m", "house.toml", (30.0, 30.0)),
    "circle20": ("Circle 20 m", "house.toml", (20.0, 37.0)),
    "nbv": ("Greedy NBV", "house.toml", "nbv"),
    "random": ("Random", "house.toml", "random"),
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


_MADE: set[str] = set()     # plans made by this run (the equal count needs Global (NS)'s first)


class _Saved:
    """A saved evaluation, for completing an older record: its plan input, the scene's visible
    target surface (cached per scene in ``gt_cache``) and its scored cloud (n, 3) ENU, each
    read once however many columns the record lacks."""

    def __init__(self, plan_dir: Path, gt_cache: dict):
        self.plan_dir, self._gt_cache, self._inp, self._pts = plan_dir, gt_cache, None, None

    @property
    def inp(self):
        if self._inp is None:
            self._inp = E.load_plan_input(self.plan_dir)
        return self._inp

    @property
    def gt(self):
        key = self.inp.scene_source
        if key not in self._gt_cache:
            self._gt_cache[key] = E.visible_target_surface(self.inp.scene)
        return self._gt_cache[key]

    @property
    def points(self) -> np.ndarray:
        if self._pts is None:
            import open3d as o3d
            self._pts = np.asarray(o3d.io.read_point_cloud(
                str(self.plan_dir / "evaluation" / "points_enu.ply")).points)
        return self._pts


def make_plan(method: str, out: Path, reuse: bool) -> Path:
    _, mission_file, how = METHODS[method]
    plan_dir = out / method
    if (reuse or method in _MADE) and (plan_dir / "plan.json").exists():
        return plan_dir
    _MADE.add(method)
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


def _scores_row(label: str, images: int, s: dict, d: dict | None) -> dict:
    return {"method": label, "images": images,
            "density_gsd": 100 * s["density"]["gsd"], "density_15gsd": 100 * s["density"]["1.5gsd"],
            "precision_5": 100 * s["precision"]["5cm"], "precision_10": 100 * s["precision"]["10cm"],
            "completeness_5": 100 * s["completeness"]["5cm"],
            "completeness_10": 100 * s["completeness"]["10cm"],
            "completeness_normal_5": 100 * s["completeness_normal"]["5cm"]
            if "completeness_normal" in s else None,
            "completeness_normal_10": 100 * s["completeness_normal"]["10cm"]
            if "completeness_normal" in s else None,
            "f_5": 100 * s["f_score"]["5cm"], "f_10": 100 * s["f_score"]["10cm"],
            "target_points": s["num_target_points"],
            "s_per_photo": d.get("seconds_per_image") if d else None,
            "valid_px": 100 * d["consistent_fraction"] if d else None}


def row(method: str, rec: dict) -> dict:
    r = _scores_row(METHODS[method][0], rec["images"], rec["scores"], rec.get("dense"))
    reg = rec.get("registration") or {}
    seq, spa = reg.get("sequential", rec), reg.get("sequential+spatial")
    r.update({"points_kind": rec["points_kind"],
              "reg_seq": f"{seq['registered']}/{seq['models']}",
              "reg_spatial": f"{spa['registered']}/{spa['models']}" if spa else None,
              "sparse_c10": 100 * rec["sparse_scores"]["completeness"]["10cm"]
              if "sparse_scores" in rec else None,
              "reproj_px": rec["mean_reprojection_error_px"],
              "minutes": rec.get("wall_s", sum(rec["timings_s"].values())) / 60.0,
              "cpu_minutes": rec["cpu_s"] / 60.0 if "cpu_s" in rec else None})
    for name, v in (rec.get("completeness_by_surface_10cm") or {}).items():
        r[f"c10_{name}"] = 100 * v["completeness"]
        r[f"share_{name}"] = 100 * v["share"]
    for name, v in (rec.get("coverage_ceiling") or {}).items():
        r[f"seen2_{name}"] = 100 * v["seen_2"]
    d = rec.get("dense") or {}
    r["raw_valid_px"] = 100 * d["raw_valid_fraction"] if "raw_valid_fraction" in d else None
    return r


def subset_rows(method: str, rec: dict) -> list[dict]:
    return [_scores_row(f"{METHODS[method][0]} @ {v['images']}", v["images"], v["scores"],
                        v.get("dense")) for v in (rec.get("subsets") or {}).values()]


def subset_names(method: str, plan_dir: Path, n: int) -> list[str] | None:
    """Equal-count subset of a plan's photos (see module docstring); None if it has <= n."""
    caps = E.load_plan_input(plan_dir).captures
    if len(caps) <= n:
        return None
    if isinstance(METHODS[method][2], tuple):
        idx = np.unique(np.round(np.linspace(0, len(caps), n, endpoint=False)).astype(int))
    else:
        idx = np.arange(n)
    return [caps.names[i] for i in idx]


COLUMNS = [("Method", "method", "{}"), ("Images", "images", "{}"),
           ("Seq. reg./models", "reg_seq", "{}"), ("+Spatial reg./models", "reg_spatial", "{}"),
           ("Dens. GSD", "density_gsd", "{:.1f}"), ("Dens. 1.5·GSD", "density_15gsd", "{:.1f}"),
           ("Prec. 5 cm", "precision_5", "{:.1f}"), ("Prec. 10 cm", "precision_10", "{:.1f}"),
           ("Compl. 5 cm", "completeness_5", "{:.1f}"),
           ("Compl. 10 cm", "completeness_10", "{:.1f}"),
           ("Compl. 5 cm, normals", "completeness_normal_5", "{:.1f}"),
           ("Compl. 10 cm, normals", "completeness_normal_10", "{:.1f}"),
           ("F 5 cm", "f_5", "{:.1f}"), ("F 10 cm", "f_10", "{:.1f}"),
           ("Target pts", "target_points", "{}"), ("Consistent px %", "valid_px", "{:.1f}"),
           ("Sparse compl. 10 cm", "sparse_c10", "{:.1f}"),
           ("Compl. 10 cm walls", "c10_walls", "{:.1f}"), ("roofs", "c10_roofs", "{:.1f}"),
           ("undersides", "c10_undersides", "{:.1f}"),
           ("Dense s/photo", "s_per_photo", "{:.1f}"),
           ("Wall min", "minutes", "{:.1f}"), ("CPU min", "cpu_minutes", "{:.1f}")]
# Where the completeness goes (dense rows): per orientation class, its share of the visible
# target, the share of it that >= 2 photos see (the ceiling for any stereo) and the completeness
# at 10 cm; the plane sweep's valid and consistent pixel shares.
GAP_COLUMNS = [("Method", "method", "{}"),
               ("Seen by ≥2 photos", "seen2_all", "{:.1f}"), ("Compl. 10 cm", "completeness_10",
                                                             "{:.1f}"),
               ("Walls: share", "share_walls", "{:.1f}"), ("seen ≥2", "seen2_walls", "{:.1f}"),
               ("compl.", "c10_walls", "{:.1f}"),
               ("Roofs: share", "share_roofs", "{:.1f}"), ("seen ≥2", "seen2_roofs", "{:.1f}"),
               ("compl.", "c10_roofs", "{:.1f}"),
               ("Undersides: share", "share_undersides", "{:.1f}"),
               ("seen ≥2", "seen2_undersides", "{:.1f}"), ("compl.", "c10_undersides", "{:.1f}"),
               ("Sweep valid px", "raw_valid_px", "{:.1f}"),
               ("Consistent px", "valid_px", "{:.1f}")]
SUBSET_COLUMNS = [c for c in COLUMNS if c[1] in (
    "method", "images", "density_gsd", "precision_5", "precision_10", "completeness_5",
    "completeness_10", "completeness_normal_5", "completeness_normal_10", "f_5", "f_10",
    "target_points", "valid_px", "s_per_photo")]


def markdown(rows: list[dict], columns=COLUMNS) -> str:
    head = "| " + " | ".join(c[0] for c in columns) + " |"
    sep = "|" + "|".join("---" if i == 0 else "---:" for i in range(len(columns))) + "|"
    body = ["| " + " | ".join("-" if r.get(k) is None else f.format(r[k]) for _, k, f in columns)
            + " |" for r in rows]
    return "\n".join([head, sep, *body]) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", default=",".join(METHODS),
                    help=f"comma-separated subset of {', '.join(METHODS)}")
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "bench_reconstruction")
    ap.add_argument("--no-spatial", action="store_true",
                    help="skip the second mapping with GPS-prior spatial matches")
    ap.add_argument("--sparse", action="store_true", help="score sparse SfM points (no MVS)")
    ap.add_argument("--equal", type=int, default=None,
                    help="equal image count for the subset rows (default: Global (NS)'s)")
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
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip() or "unknown"
    console.print(f"commit {commit}")
    options = R.ReconstructionOptions(spatial=not args.no_spatial)
    gt_cache: dict[str, E.GroundTruthSurface] = {}
    rows, sub_rows, failed = [], [], []
    equal = args.equal
    if equal is None:
        try:
            equal = len(E.load_plan_input(make_plan("global_ns", args.out, args.reuse)).captures)
        except PlanningError as e:
            console.print(f"[red]global_ns (for the equal count): {e}[/]")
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
                names = subset_names(method, plan_dir, equal) if equal and not args.sparse \
                    else None
                rec = E.evaluate_plan_dir(inp, options, gt_cache[key], dense=not args.sparse,
                                          subsets={f"n{equal}": names} if names else None)
                rec["commit"] = commit
                write_json(ev_path, rec)
        except PlanningError as e:
            console.print(f"[red]{method}: {e}[/]")
            failed.append(method)
            continue
        saved = _Saved(plan_dir, gt_cache)
        if rec.get("points_kind") == "dense" and "completeness_by_surface_10cm" not in rec:
            # Records written before this column existed: computed from the scored cloud.
            rec["completeness_by_surface_10cm"] = E.completeness_by_surface(
                saved.points, saved.inp.scene, saved.gt)
            write_json(ev_path, rec)
        if "completeness_normal" not in rec["scores"]:
            # Records written before the normal-aware completeness: computed from the cloud.
            rec["scores"]["completeness_normal"] = E.score_points(
                saved.points, saved.inp.scene, saved.gt, rec["scores"]["gsd_m"],
                points_kind=rec["points_kind"]).completeness_normal
            write_json(ev_path, rec)
        if rec.get("points_kind") == "dense" and "coverage_ceiling" not in rec:
            # Records written before the ceiling existed: computed from the plan's captures.
            inp = saved.inp
            rec["coverage_ceiling"] = E.coverage_ceiling(
                E.photos_seeing(saved.gt, inp.scene, inp.camera, inp.captures), saved.gt)
            write_json(ev_path, rec)
        rows.append(row(method, rec))
        sub_rows.extend(subset_rows(method, rec))
        log.info("%s: %d images in %.1f min", method, rec["images"],
                 (time.perf_counter() - t0) / 60)
        console.print(f"{method}: done ({rows[-1]['images']} images, "
                      f"{(time.perf_counter() - t0) / 60:.1f} min)")
    kind = "sparse SfM" if args.sparse else "dense MVS"
    t = Table(title=f"Reconstruction of the House ({kind} points, %), commit {commit}")
    for name, _, _ in COLUMNS:
        t.add_column(name, justify="left" if name == "Method" else "right",
                     no_wrap=name == "Method")
    for r in rows:
        t.add_row(*("-" if r.get(k) is None else f.format(r[k]) for _, k, f in COLUMNS))
    console.print(t)
    machine = f"{platform.machine()}, {platform.system()}, {__import__('os').cpu_count()} cores"
    md = markdown(rows)
    dense_rows = [r for r in rows if r.get("points_kind") == "dense"]
    if dense_rows:
        gap = markdown(dense_rows, GAP_COLUMNS)
        md += "\nWhere the completeness goes (per cent of the visible target):\n\n" + gap
        console.print(gap)
    if sub_rows:
        sub = markdown(sub_rows, SUBSET_COLUMNS)
        md += f"\nEqual image counts ({equal}):\n\n" + sub
        console.print(f"Equal image counts ({equal}):\n{sub}")
    write_text(args.out / "table.md", md + f"\nMachine: {machine}. Commit {commit}. Points: "
               f"{kind}. Registration: sequential (window 10), and with spatial matches.\n")
    write_json(args.out / "table.json", {"rows": rows, "subset_rows": sub_rows,
                                         "machine": machine, "commit": commit,
                                         "points": kind, "equal": equal, "failed": failed})
    console.print(f"wrote {args.out / 'table.md'} and {args.out / 'table.json'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
