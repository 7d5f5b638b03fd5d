"""Benchmark: exploration photos → proxy (paper §3.2) on a synthetic scene, with figures.

Renders the exploration flight of a mission from the scene's ground truth, runs the proxy
pipeline (pycolmap SfM, height field, label voting) and prints: photos, registered, sparse /
proxy points, GPS registration RMS, distance of the proxy to the ground-truth surface, label
agreement with the ground truth, completeness (per true class, the share of the true top
surface the proxy has within 0.5 m / 2 m, and the obstacle area it misses — for the raw proxy
points and for the occupancy the planner flies by; `completeness` in the JSON) and timings. The issue's target: 10-30 photos → proxy in at
most 2 minutes on 2 cores.

    .venv/bin/python tools/bench_proxy.py                       # missions/house.toml, 60 m
    .venv/bin/python tools/bench_proxy.py --altitude 70 --ceiling 120 --segmentation
    .venv/bin/python tools/bench_proxy.py --gps-noise 1.5       # consumer GNSS error
    .venv/bin/python tools/bench_proxy.py --segmentation --summary   # the completeness lines
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


from planning.scene.completeness import completeness_lines, ground_truth_figures
from planning.scene.from_images import build_proxy, segmentation_labeller, write_proxy
from simworld.exploration_photos import render_exploration, scene_for
from planning.config import load_mission
from planning.exploration import default_area, exploration_plan
from planning.sfm import SfmOptions


def plan_against_truth(mission, proxy_path, proxy, scene) -> dict:
    """Plan on the proxy (``proxy_path``, read as ``proxy``) with the mission's settings (a home the occupancy refuses is
    replaced by the spot the refusal suggests) and measure every airborne sample (0.25 m, the
    vertical take-off / landing over home excepted) against the true surfaces per class."""
    import numpy as np
    import open3d as o3d

    from planning import labels as L
    from planning.errors import InputError, PlanningError
    from planning.pipeline import make_plan, suggest_home
    from planning.semantics.target import extract_target
    from planning.scene.airspace import build_airspace

    m = replace(mission, scene=replace(mission.scene, proxy=Path(proxy_path)))
    out: dict = {}
    try:
        try:
            res = make_plan(m, baselines=False)
        except InputError as e:
            if e.key != "vehicle.home_enu_m":
                raise
            out["home_refused"] = str(e)
            air = build_airspace(m, proxy, extract_target(proxy, m.target.seed_enu_m))
            home = suggest_home(air, m.vehicle.home_enu_m)
            if home is None:
                raise
            m = replace(m, vehicle=replace(m.vehicle, home_enu_m=tuple(home.tolist())))
            out["home_enu_m"] = home.tolist()
            res = make_plan(m, baselines=False)
    except PlanningError as e:
        return {**out, "refused": str(e)}
    t = res.trajectory
    pts = []
    for a, b, ka, kb in zip(t.positions[:-1], t.positions[1:], t.kind[:-1], t.kind[1:]):
        if "home" not in (ka, kb):
            n = max(2, int(np.ceil(np.linalg.norm(b - a) / 0.25)) + 1)
            pts.append(a + (b - a) * np.linspace(0, 1, n)[:, None])
    pts = np.concatenate(pts).astype(np.float32)
    classes = {"tree": (scene.face_labels == L.TREE, m.buffer_for(L.TREE)),
               "other obstacles": (np.isin(scene.face_labels, [L.BUILDING, L.CAR, L.OTHER])
                                   & (scene.face_instance > 0), m.viewpoints.safety_buffer_m),
               "ground": (scene.face_instance == 0, m.viewpoints.min_ground_clearance_m)}
    for name, (faces, buffer) in classes.items():
        if faces.any():
            rs = o3d.t.geometry.RaycastingScene()
            rs.add_triangles(o3d.core.Tensor(scene.vertices.astype(np.float32)),
                             o3d.core.Tensor(scene.triangles[faces].astype(np.uint32)))
            d = float(rs.compute_distance(o3d.core.Tensor(pts)).numpy().min())
            out[f"min_true_distance_{name}_m"] = {"distance": round(d, 2), "buffer": buffer}
    mt = res.plan["metrics"]
    out.update(path_length_m=round(mt["path_length_m"], 1), images=mt["images"],
               certainty=round(mt["predicted"]["certainty"], 3))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(ROOT / "missions" / "house.toml"))
    ap.add_argument("--scene", default="house")
    ap.add_argument("--altitude", type=float, default=None)
    ap.add_argument("--half-size", type=float, default=None)
    ap.add_argument("--gps-noise", type=float, default=0.0)
    ap.add_argument("--gps-sigma", type=float, default=None,
                    help="GPS prior standard deviation in bundle adjustment (m)")
    ap.add_argument("--no-gps-in-ba", action="store_true",
                    help="GPS only for the final similarity, not as bundle-adjustment priors")
    ap.add_argument("--ceiling", type=float, default=None,
                    help="override vehicle.max_altitude_m (house.toml caps at 60 m; the paper "
                         "flew at 70 m)")
    ap.add_argument("--segmentation", action="store_true",
                    help="also label with the segmentation network (if it is available)")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    ap.add_argument("--proxy", type=Path, default=None,
                    help="evaluate this existing proxy PLY (completeness, --plan) instead of "
                         "rendering and reconstructing one")
    ap.add_argument("--plan", action="store_true",
                    help="also plan on each proxy (the mission's settings) and measure the plan "
                         "against the TRUE surfaces: smallest distance per class vs its buffer")
    ap.add_argument("--summary", action="store_true",
                    help="print the completeness lines instead of the JSON")
    args = ap.parse_args()

    mission = load_mission(args.mission)
    if args.ceiling is not None:
        mission = replace(mission, vehicle=replace(mission.vehicle, max_altitude_m=args.ceiling))
    scene = scene_for(mission, args.scene)
    area = default_area(mission, (scene.extent_min, scene.extent_max), args.half_size)
    plan = exploration_plan(mission, *area, args.altitude)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip()
    out: dict = {"commit": commit,
                 "machine": f"{platform.machine()} {os.cpu_count()} cores, "
                            f"{platform.platform()}",
                 "altitude_m": plan["exploration"]["altitude_m"],
                 "gps_noise_m": args.gps_noise}
    if args.proxy is not None:
        from planning.scene.proxy import ProxyModel

        p = ProxyModel.from_ply(args.proxy)
        out["proxy"] = {"file": str(args.proxy), **ground_truth_figures(p, scene)}
        if args.plan:
            out["proxy"]["plan"] = plan_against_truth(mission, args.proxy, p, scene)
        _report(out, args, commit, ("proxy",))
        return
    with tempfile.TemporaryDirectory(prefix="bench-proxy-") as tmp:
        t0 = time.perf_counter()
        n = render_exploration(mission, plan, Path(tmp) / "imgs", args.scene, args.gps_noise)
        out["render_s"] = time.perf_counter() - t0
        out["render_s_per_photo"] = out["render_s"] / n
        opts = SfmOptions(gps_in_ba=not args.no_gps_in_ba,
                          **({} if args.gps_sigma is None else {"gps_sigma_m": args.gps_sigma}))
        res = build_proxy(Path(tmp) / "imgs", mission, labels_from_render=True, sfm_options=opts)
        out["labels_from_render"] = {**res.figures, **ground_truth_figures(res.proxy, scene)}
        if args.plan:
            write_proxy(res, Path(tmp) / "render.ply")
            out["labels_from_render"]["plan"] = plan_against_truth(
                mission, Path(tmp) / "render.ply", res.proxy, scene)
        if args.segmentation:
            try:
                import torch

                seg = segmentation_labeller()
                res2 = build_proxy(Path(tmp) / "imgs", mission, labeller=seg)
                out["labels_from_segmentation"] = {**res2.figures,
                                                   **ground_truth_figures(res2.proxy, scene)}
                out["labels_from_segmentation"]["torch_threads"] = torch.get_num_threads()
                if args.plan:
                    write_proxy(res2, Path(tmp) / "seg.ply")
                    out["labels_from_segmentation"]["plan"] = plan_against_truth(
                        mission, Path(tmp) / "seg.ply", res2.proxy, scene)
                out["labels_from_segmentation"]["read_and_label_s_per_photo"] = (
                    res2.figures["timings_s"]["read_and_label"] / n)
            except Exception as e:   # report, do not hide: the render figures still stand
                out["labels_from_segmentation"] = {"error": str(e)}
    _report(out, args, commit, ("labels_from_render", "labels_from_segmentation"))


def _report(out: dict, args, commit: str, keys) -> None:
    text = json.dumps(out, indent=1, default=float)
    if args.summary:

        for k in keys:
            if "completeness" in out.get(k, {}):
                print(f"{k} (commit {commit}):")
                for line in completeness_lines(out[k]["completeness"]):
                    print("  " + line)
                if "plan" in out[k]:
                    print("  plan: " + json.dumps(out[k]["plan"], default=float))
    else:
        print(text)
    if args.json:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
