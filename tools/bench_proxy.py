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
    .venv/bin/python tools/bench_proxy.py --scene random --seeds 1,2,3,6   # layouts, one line each
    .venv/bin/python tools/bench_proxy.py --survey-edge 3,6,8,default   # what the edge buffer costs
    .venv/bin/python tools/bench_proxy.py --mission missions/lshape.toml --scene lshape \
        --full-survey --segmentation --plan --summary   # the survey the mission needs

``--seeds`` runs the operator's path on randomised layouts (network labels only): per seed a
mission extending ``--mission`` with the layout's ground truth, its target (the roof top at the
layout's target seed) and a home on open ground, then render -> ``gcs proxy`` -> ``gcs plan`` ->
the plan's smallest true distance per class against its buffer, or the refusal with its reason.

``--real PHOTOS --reference CLOUD.laz`` runs the operator's path on REAL photos (e.g.
../shared/data/real-drone/brighton_beach with ``--mission missions/brighton.toml``): ``gcs
proxy``'s pipeline with the network's labels (or ``--proxy`` to evaluate a proxy built before),
then against the independent reconstruction of the same photos: the constant height offset
between the two references (median over the proxy's points, removed), the median distance, the
share of the reference's canopy (> 4 m above its local ground) the proxy has within 1 m, the gap
area (0.5 m reference cells with no proxy point), the label shares, and ``gcs plan``'s answer on
it (a plan, or the refusal with its reason).

    .venv/bin/python tools/bench_proxy.py --mission missions/brighton.toml \
        --real ../shared/data/real-drone/brighton_beach/images \
        --reference ../shared/data/real-drone/brighton_beach/odm_model.laz

``--survey-edge`` plans on ``--mission``'s own proxy with each ``[viewpoints]
survey_edge_buffer_m`` (``default``: the largest buffer) and prints certainty, images and
length, or the refusal; a refused home is replaced by the suggested one when there is one.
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


from simworld.proxy_completeness import completeness_lines, ground_truth_figures
from planning.semantics.from_photos import build_proxy, segmentation_labeller, write_proxy
from simworld.exploration_photos import render_exploration, scene_for
from planning.config import load_mission
from planning.plan.exploration import default_area, exploration_plan
from planning.proxy.sfm import SfmOptions


def plan_with_suggested_home(m, proxy, out: dict):
    """``make_plan`` on mission ``m``; a home the occupancy of ``proxy`` refuses is replaced
    by the spot the refusal suggests (as the operator would), noted in ``out``
    (``home_refused``, ``home_enu_m``). Returns (result, the mission planned); raises the
    refusal when there is nothing to suggest."""
    from planning.errors import InputError
    from planning.airspace.home import suggest_home
    from planning.pipeline import make_plan
    from planning.airspace.model import build_airspace
    from planning.semantics.target import extract_target

    try:
        return make_plan(m, baselines=False), m
    except InputError as e:
        if e.key != "vehicle.home_enu_m":
            raise
        out["home_refused"] = str(e)
        air = build_airspace(m, proxy, extract_target(proxy, m.target.seed_enu_m))
        home = suggest_home(air, m.vehicle.home_enu_m)
        if home is None:
            raise
        out["home_enu_m"] = home.tolist()
        m = replace(m, vehicle=replace(m.vehicle, home_enu_m=tuple(home.tolist())))
        return make_plan(m, baselines=False), m


def plan_against_truth(mission, proxy_path, proxy, scene) -> dict:
    """Plan on the proxy (``proxy_path``, read as ``proxy``) with the mission's settings (a home the occupancy refuses is
    replaced by the spot the refusal suggests) and measure every airborne sample (0.25 m, the
    vertical take-off / landing over home excepted) against the true surfaces per class."""
    import numpy as np
    import open3d as o3d

    from planning import labels as L
    from planning.errors import PlanningError

    m = replace(mission, scene=replace(mission.scene, proxy=Path(proxy_path)))
    out: dict = {}
    try:
        res, m = plan_with_suggested_home(m, proxy, out)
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


def layout_mission(base: Path, scene_name: str, seed: int, folder: Path):
    """(mission, scene) for the layout ``scene_name`` / ``seed``: ``base``'s settings, the
    layout's ground truth, its target seed on the roof top (the ray-cast top surface at the
    layout's target xy) and the take-off spot the ray-cast proxy's occupancy suggests near
    ``base``'s home (layouts move trees and buildings)."""
    import numpy as np

    from planning.airspace.home import suggest_home
    from planning.airspace.model import build_airspace
    from planning.semantics.target import extract_target
    from simworld.raycast_proxy import proxy_from_nadir_rays
    from simworld.synthetic import build_scene

    folder.mkdir(parents=True, exist_ok=True)
    scene = build_scene(scene_name, seed)
    gt, ray_ply = folder / "gt.ply", folder / "raycast_proxy.ply"
    scene.to_ply(gt)
    ray = proxy_from_nadir_rays(scene, seed=seed)
    ray.to_ply(ray_ply)
    xy = scene.target_seed_enu[:2]
    z = float(ray.points_enu[np.hypot(*(ray.points_enu[:, :2] - xy).T) < 0.5, 2].max())
    head = (f'extends = "{Path(base).resolve()}"\n[scene]\nproxy = "{ray_ply}"\n'
            f'ground_truth = "{gt}"\n[target]\nseed_enu_m = [{xy[0]:.2f}, {xy[1]:.2f}, {z:.2f}]\n')
    path = folder / "mission.toml"
    path.write_text(head)
    m = load_mission(path)
    home = suggest_home(build_airspace(m, ray, extract_target(ray, m.target.seed_enu_m)),
                        m.vehicle.home_enu_m)
    path.write_text(head + f"[vehicle]\nhome_enu_m = {home.tolist()}\n")
    return load_mission(path), scene


def _world(args, scene):
    """The extent the default survey is clipped to: the synthetic world's, unless
    ``--full-survey`` (then None: the area the mission needs, box + largest buffer, as
    `gcs explore-plan` flies it on a real site; photos beyond the world see nothing)."""
    return None if args.full_survey else (scene.extent_min, scene.extent_max)


def run_layouts(args, commit: str) -> None:
    """``--seeds``: one JSON line per layout (module docstring)."""
    seg = segmentation_labeller()
    for seed in (int(v) for v in args.seeds.split(",")):
        line: dict = {"commit": commit, "scene": args.scene, "seed": seed}
        with tempfile.TemporaryDirectory(prefix="bench-proxy-") as tmp:
            t0 = time.perf_counter()
            try:
                mission, scene = layout_mission(Path(args.mission), args.scene, seed, Path(tmp))
            except Exception as e:     # a layout whose target touches the world's border
                print(json.dumps({**line, "skipped": str(e)}), flush=True)
                continue
            area = default_area(mission, _world(args, scene))
            n = render_exploration(mission, exploration_plan(mission, *area), Path(tmp) / "imgs",
                                   None)
            res = build_proxy(Path(tmp) / "imgs", mission, labeller=seg)
            write_proxy(res, Path(tmp) / "seg.ply")
            g = ground_truth_figures(res.proxy, scene)
            occ = g["completeness"]["occupancy"]
            line.update(photos=n, registered=res.figures["registered"],
                        overruled_by_height=res.figures["overruled_by_height"],
                        label_agreement=round(g["label_agreement"], 3),
                        building_recall=g["recall_per_class"].get("building"),
                        obstacle_missed_beyond_edges_m2=occ["obstacle_missed_beyond_edges_m2"],
                        plan=plan_against_truth(mission, Path(tmp) / "seg.ply", res.proxy,
                                                scene),
                        seconds=round(time.perf_counter() - t0))
        print(json.dumps(line, default=float), flush=True)


def run_survey_edge(args, commit: str) -> None:
    """``--survey-edge``: one JSON line per edge buffer (module docstring)."""
    from planning.errors import InputError
    from planning.proxy.model import ProxyModel

    base = load_mission(args.mission)
    proxy = ProxyModel.from_ply(base.scene.proxy)
    for v in args.survey_edge.split(","):
        edge = None if v == "default" else float(v)
        m = replace(base, viewpoints=replace(base.viewpoints, survey_edge_buffer_m=edge))
        line: dict = {"commit": commit, "mission": Path(args.mission).name,
                      "survey_edge_buffer_m": v}
        try:
            res, _ = plan_with_suggested_home(m, proxy, line)
            mt = res.plan["metrics"]
            line.update(certainty=round(mt["predicted"]["certainty"], 3), images=mt["images"],
                        path_length_m=round(mt["path_length_m"], 1))
        except InputError as e:
            line["refused"] = str(e)
        print(json.dumps(line), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(ROOT / "missions" / "house.toml"))
    ap.add_argument("--scene", default="house")
    ap.add_argument("--altitude", type=float, default=None)
    ap.add_argument("--half-size", type=float, default=None)
    ap.add_argument("--full-survey", action="store_true",
                    help="survey the planning box + largest buffer even where the synthetic "
                         "world ends sooner (the L-shape's 40 m world: 66 photos instead of 12; "
                         "photos beyond the world see nothing)")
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
    ap.add_argument("--seeds", default=None,
                    help="comma-separated layout seeds of --scene (e.g. random): photos -> proxy "
                         "(network labels) -> plan -> true distances, one JSON line per seed")
    ap.add_argument("--survey-edge", default=None,
                    help="comma-separated [viewpoints] survey_edge_buffer_m values (or "
                         "'default'): plan on the mission's proxy with each")
    ap.add_argument("--real", type=Path, default=None,
                    help="a folder of real photos: proxy from them, held against --reference")
    ap.add_argument("--reference", type=Path, default=None,
                    help="with --real: an independent point cloud of the same photos (LAS/LAZ)")
    args = ap.parse_args()
    if args.real:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                                capture_output=True, text=True).stdout.strip()
        run_real(args, commit)
        return
    if args.seeds or args.survey_edge:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                                capture_output=True, text=True).stdout.strip()
        (run_layouts if args.seeds else run_survey_edge)(args, commit)
        return

    mission = load_mission(args.mission)
    if args.ceiling is not None:
        mission = replace(mission, vehicle=replace(mission.vehicle, max_altitude_m=args.ceiling))
    scene = scene_for(mission, args.scene)
    area = default_area(mission, _world(args, scene), args.half_size)
    plan = exploration_plan(mission, *area, args.altitude)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip()
    out: dict = {"commit": commit,
                 "machine": f"{platform.machine()} {os.cpu_count()} cores, "
                            f"{platform.platform()}",
                 "altitude_m": plan["exploration"]["altitude_m"],
                 "gps_noise_m": args.gps_noise}
    if args.proxy is not None:
        from planning.proxy.model import ProxyModel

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


def _reference_enu(path: Path, mission):
    """(n, 3) ENU points of a LAS/LAZ cloud in the mission frame (its CRS from the header)."""
    import laspy
    import numpy as np
    from pyproj import Transformer

    las = laspy.read(path)
    crs = las.header.parse_crs()
    if crs is None:
        sys.exit(f"error: {path}: no CRS in the LAS header; the reference needs one")
    lon, lat = Transformer.from_crs(crs, 4326, always_xy=True).transform(
        np.asarray(las.x), np.asarray(las.y))
    return mission.frame.to_enu(lat, lon, np.asarray(las.z))


def real_figures(proxy, reference) -> dict:
    """The proxy against an independent reconstruction of the same photos (module docstring)."""
    import numpy as np
    from scipy.spatial import cKDTree

    from planning import labels as L
    from planning.proxy.heightfield import local_ground_z

    ref = np.asarray(reference, float)
    p = proxy.points_enu
    # The constant offset between the height references: median over the proxy's points of
    # the height difference to the reference's nearest point in plan view.
    _, i = cKDTree(ref[:, :2]).query(p[:, :2])
    offset = float(np.median(ref[i, 2] - p[:, 2]))
    ref = ref - [0.0, 0.0, offset]
    d, _ = cKDTree(ref).query(p)
    canopy = ref[ref[:, 2] - local_ground_z(ref) > 4.0]
    dc, _ = cKDTree(p).query(canopy) if len(canopy) else (np.zeros(0), None)
    cell = 0.5
    cells = lambda q: set(map(tuple, np.floor(q[:, :2] / cell).astype(np.int64)))  # noqa: E731
    ref_cells = cells(ref)
    labels, counts = np.unique(proxy.labels, return_counts=True)
    return {"height_offset_m": round(offset, 2), "median_distance_m": round(float(np.median(d)), 3),
            "reference_canopy_points": int(len(canopy)),
            "canopy_within_1m": round(float((dc < 1.0).mean()), 3) if len(canopy) else None,
            "gap_m2": round(len(ref_cells - cells(p)) * cell * cell, 1),
            "label_share": {L.name_of(k): round(int(c) / len(p), 3)
                            for k, c in zip(labels, counts)}}


def run_real(args, commit: str) -> None:
    """--real: photos -> proxy -> figures against --reference -> gcs plan's answer."""
    from planning import pipeline as P
    from planning.errors import PlanningError
    from planning.proxy.model import ProxyModel

    if args.reference is None:
        sys.exit("error: --real needs --reference (an independent cloud of the same photos)")
    mission = load_mission(args.mission)
    out: dict = {"commit": commit, "machine": f"{platform.machine()} {os.cpu_count()} cores",
                 "photos": str(args.real)}
    with tempfile.TemporaryDirectory(prefix="bench-real-") as tmp:
        if args.proxy is not None:
            proxy_path = args.proxy
        else:
            res = build_proxy(args.real, mission, labeller=segmentation_labeller())
            out["proxy"] = {k: v for k, v in res.figures.items() if k != "labels"}
            proxy_path = Path(tmp) / "proxy.ply"
            write_proxy(res, proxy_path)
        proxy = ProxyModel.from_ply(proxy_path)
        out["against_reference"] = real_figures(proxy, _reference_enu(args.reference, mission))
        try:
            r = P.make_plan(replace(mission, scene=replace(mission.scene, proxy=proxy_path)),
                            baselines=False)
            m = r.plan["metrics"]
            out["plan"] = {"images": m["images"], "path_length_m": m["path_length_m"],
                           "certainty": m["predicted"]["certainty"]}
        except PlanningError as e:
            out["plan"] = {"refused": str(e)}
    print(json.dumps(out, indent=1, default=float))
    if args.json:
        args.json.write_text(json.dumps(out, indent=1, default=float) + "\n")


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
