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


from gcs.cli_proxy import (
    _scene_for,
    build_proxy,
    ground_truth_figures,
    render_exploration,
    segmentation_labeller,
)
from planning.config import load_mission
from planning.exploration import default_area, exploration_plan
from planning.sfm import SfmOptions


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
        out["labels_from_render"] = {**res.figures, **ground_truth_figures(res.proxy, scene)}
        if args.segmentation:
            try:
                import torch

                seg = segmentation_labeller()
                res2 = build_proxy(Path(tmp) / "imgs", mission, labeller=seg)
                out["labels_from_segmentation"] = {**res2.figures,
                                                   **ground_truth_figures(res2.proxy, scene)}
                out["labels_from_segmentation"]["torch_threads"] = torch.get_num_threads()
                out["labels_from_segmentation"]["read_and_label_s_per_photo"] = (
                    res2.figures["timings_s"]["read_and_label"] / n)
            except Exception as e:   # report, do not hide: the render figures still stand
                out["labels_from_segmentation"] = {"error": str(e)}
    text = json.dumps(out, indent=1, default=float)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
