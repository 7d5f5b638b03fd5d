"""Benchmark sites built on the fly: a synthetic scene, its nadir proxy and a mission TOML.

Shared by tools/bench_plan.py; nothing here is committed under missions/ (the files go to a
cache folder, default build/bench_sites/). ``site_mission("farm", 0, 2.0)`` is the long farm
building of the planner's hard case: 2 m grid, GSD 1.5 cm, L_eucl 1500 m.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / "build" / "bench_sites"

# Per scene: the mission parameters of the benchmark case (GSD cm, L_eucl m).
CASES = {"house": (2.0, 1000.0), "lshape": (2.0, 1000.0), "farm": (1.5, 1500.0),
         "random_large": (1.5, 1500.0), "random": (2.0, 1000.0)}


def site_mission(scene: str, seed: int, grid_m: float, folder: Path = CACHE,
                 gsd_cm: float | None = None, max_length_m: float | None = None) -> Path:
    """Write (once) scene + proxy + mission for ``scene``/``seed`` at ``grid_m``; its path."""
    from planning.config import load_mission
    from planning.pipeline import suggest_home
    from planning.scene.proxy import ProxyModel
    from simworld.raycast_proxy import proxy_from_nadir_rays
    from simworld.synthetic import build_scene
    from planning.semantics.target import extract_target
    from planning.scene.airspace import build_airspace

    gsd, length = CASES[scene]
    gsd = gsd_cm or gsd
    length = max_length_m or length
    folder.mkdir(parents=True, exist_ok=True)
    stem = f"{scene}_{seed}"
    gt, proxy = folder / f"{stem}_gt.ply", folder / f"{stem}_proxy.ply"
    if scene in ("house", "lshape") and seed == 0:
        gt = ROOT / "missions" / "scenes" / f"{scene}_gt.ply"
        proxy = ROOT / "missions" / "scenes" / f"{scene}_proxy.ply"
    s = build_scene(scene, seed)
    if not proxy.exists():
        s.to_ply(gt)
        proxy_from_nadir_rays(s, seed=seed).to_ply(proxy)
    base = ROOT / "missions" / ("lshape.toml" if scene == "lshape" else "house.toml")
    head = (f'extends = "{base}"\n\n[scene]\nproxy = "{proxy}"\nground_truth = "{gt}"\n'
            'origin_lat_deg = 48.14894\norigin_lon_deg = 11.56793\norigin_alt_m = 519.0\n\n'
            f'[target]\nseed_enu_m = {[round(float(x), 3) for x in s.target_seed_enu]}\n\n'
            f'[requirements]\ngsd_cm = {gsd}\n\n[viewpoints]\ngrid_spacing_m = {grid_m}\n\n'
            f'[optimization]\nmax_length_m = {length}\n')
    path = folder / f"{stem}_g{grid_m:g}_gsd{gsd:g}_L{length:g}.toml"
    if path.exists():
        return path
    path.write_text(head)
    if scene not in ("house", "lshape") or seed != 0:
        m = load_mission(path)
        p = ProxyModel.from_ply(proxy)
        air = build_airspace(m, p, extract_target(p, m.target.seed_enu_m))
        lo = s.extent_min
        home = suggest_home(air, np.array([0.0, 0.5 * lo[1]]))
        if home is None:
            raise RuntimeError(f"{stem}: no open ground to take off from")
        path.write_text(head + f"\n[vehicle]\nhome_enu_m = {home.tolist()}\n")
    return path
