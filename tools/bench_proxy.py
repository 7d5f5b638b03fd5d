"""Benchmark: exploration photos → proxy (paper §3.2) on a synthetic scene, with figures.

Renders the exploration flight of a mission from the scene's ground truth, runs the proxy
pipeline (pycolmap SfM, height field, label voting) and prints: photos, registered, sparse /
proxy points, GPS registration RMS, distance of the proxy to the ground-truth surface, label
agreement with the ground truth, and timings. The issue's target: 10-30 photos → proxy in at
most 2 minutes on 2 cores.

    .venv/bin/python tools/bench_proxy.py                       # missions/house.toml, 60 m
    .venv/bin/python tools/bench_proxy.py --altitude 70 --ceiling 120 --segmentation
    .venv/bin/python tools/bench_proxy.py --gps-noise 1.5       # consumer GNSS error
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np

from gcs.cli_proxy import _scene_for, build_proxy, render_exploration, segmentation_labeller
from planning import labels as L
from planning.config import load_mission
from planning.exploration import default_area, exploration_plan
from planning.scene.render import renderer_for
from planning.semantics.voting import agreement
from planning.sfm import SfmOptions


def figures_against_truth(result, scene) -> dict:
    pts = result.proxy.points_enu
    dist, face = renderer_for(scene).closest(pts)
    truth = scene.face_labels[face]
    per_class = {}
    for lab in np.unique(truth):
        sel = truth == lab
        per_class[L.name_of(lab)] = round(float(np.mean(result.proxy.labels[sel] == lab)), 3)
    return {"distance_to_gt_m": {"median": float(np.median(dist)),
                                 "p90": float(np.percentile(dist, 90)),
                                 "p95": float(np.percentile(dist, 95)),
                                 "ground_bias_m": float(np.median(pts[(truth == L.LOW_VEGETATION)
                                                                      | (truth == L.STREET), 2]))},
            "label_agreement": agreement(result.proxy.labels, truth),
            "recall_per_class": per_class}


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
    args = ap.parse_args()

    mission = load_mission(args.mission)
    if args.ceiling is not None:
        mission = replace(mission, vehicle=replace(mission.vehicle, max_altitude_m=args.ceiling))
    scene = _scene_for(mission, args.scene)
    area = default_area(mission, (scene.extent_min, scene.extent_max), args.half_size)
    plan = exploration_plan(mission, *area, args.altitude)
    out: dict = {"machine": f"{platform.machine()} {os.cpu_count()} cores, "
                            f"{platform.platform()}",
                 "altitude_m": plan["exploration"]["altitude_m"],
                 "gps_noise_m": args.gps_noise}
    with tempfile.TemporaryDirectory(prefix="bench-proxy-") as tmp:
        t0 = time.perf_counter()
        n = render_exploration(mission, plan, Path(tmp) / "imgs", args.scene, args.gps_noise)
        out["render_s"] = time.perf_counter() - t0
        out["render_s_per_photo"] = out["render_s"] / n
        opts = SfmOptions(gps_in_ba=not args.no_gps_in_ba,
                          **({} if args.gps_sigma is None else {"gps_sigma_m": args.gps_sigma}))
        res = build_proxy(Path(tmp) / "imgs", mission, labels_from_render=True, sfm_options=opts)
        out["labels_from_render"] = {**res.figures, **figures_against_truth(res, scene)}
        if args.segmentation:
            try:
                seg = segmentation_labeller()
                res2 = build_proxy(Path(tmp) / "imgs", mission, labeller=seg)
                out["labels_from_segmentation"] = {**res2.figures,
                                                   **figures_against_truth(res2, scene)}
            except Exception as e:   # report, do not hide: the render figures still stand
                out["labels_from_segmentation"] = {"error": str(e)}
    text = json.dumps(out, indent=1, default=float)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
