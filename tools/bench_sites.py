"""Benchmark sites built on the fly: a synthetic scene, its nadir proxy and a mission TOML.

Shared by tools/bench_plan.py; nothing here is committed under missions/ (the files go to a
cache folder, default build/bench_sites/). ``site_mission("farm", 0, 2.0)`` is the long farm
building of the planner's hard case: 2 m grid, GSD 1.5 cm, L_eucl 1500 m.

``block_S`` (e.g. ``block_60``, ``block_120``) is the scale case: a city perimeter block of
terraced buildings, S × S m outside, 12 m deep, around a courtyard with trees, streets with
parked cars on all four sides. The lots touch, so the target (region growing over building
points) is the whole block: several buildings' worth of façades, roofs and candidates. Lots
are 9–16 m wide with walls 8–16 m, gable roofs along the street or flat roofs with cornices,
so the block has steps between neighbours as a real one does. The scene is built here, from
the synthetic scenes' primitives, rather than in the scene library: it exists for the
benchmark only, and the library's scenes stay byte-identical.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / "build" / "bench_sites"

# Per scene: the mission parameters of the benchmark case (GSD cm, L_eucl m).
CASES = {"house": (2.0, 1000.0), "lshape": (2.0, 1000.0), "farm": (1.5, 1500.0),
         "random_large": (1.5, 1500.0), "random": (2.0, 1000.0)}
# City blocks: GSD 2 cm; L_eucl grows with the block's perimeter (80 m per 1 m of side).
BLOCK_DEPTH_M, BLOCK_STREET_M, BLOCK_MARGIN_M = 12.0, 10.0, 26.0


def _case(scene: str) -> tuple[float, float]:
    if scene.startswith("block_"):
        return 2.0, 80.0 * float(scene.split("_", 1)[1])
    return CASES[scene]


def city_block_scene(side_m: float, seed: int):
    """The perimeter block ``block_<side_m>`` (module docstring): a SyntheticScene."""
    from planning import labels as L
    from simworld.synthetic import _Builder

    rng = np.random.default_rng(seed + 7000)
    b = _Builder(rng=np.random.default_rng(seed + 7100))
    h = side_m / 2
    d, st = BLOCK_DEPTH_M, BLOCK_STREET_M
    half = h + st + BLOCK_MARGIN_M

    def ground_label(x, y):
        lab = np.full(x.shape, L.OTHER)                       # pavements and yards
        ring = (np.maximum(np.abs(x), np.abs(y)) > h + 2.0) & \
            (np.maximum(np.abs(x), np.abs(y)) < h + st - 2.0)
        lab[ring] = L.STREET
        lab[np.maximum(np.abs(x), np.abs(y)) < h - d - 2.0] = L.LOW_VEGETATION  # courtyard
        return lab

    b.ground(-np.ceil(half), np.ceil(half), -np.ceil(half), np.ceil(half), ground_label)
    # Lots along each side, counter-clockwise from the south-west corner; a side's lots run
    # from its corner to the next side's corner lot (a d × d corner belongs to the side
    # that starts there). In a lot's frame u runs along the street, w inwards from it.
    inst = b.new_instance()
    seed_xyz = None
    for side in range(4):
        u = 0.0
        while u < side_m - d - 1e-6:
            width = min(float(rng.uniform(9.0, 16.0)), side_m - d - u)
            if side_m - d - u - width < 6.0:          # no sliver lot before the corner
                width = side_m - d - u
            wall = float(rng.uniform(8.0, 16.0))
            # Lot rectangle in world coordinates (the four sides are rotations of the south).
            corners = np.array([[u, 0.0], [u + width, d]]) - h
            rot = {0: np.eye(2), 1: np.array([[0, -1], [1, 0]]), 2: -np.eye(2),
                   3: np.array([[0, 1], [-1, 0]])}[side]
            xy = corners @ rot.T
            lo, hi = xy.min(axis=0), xy.max(axis=0)
            col = tuple(int(c) for c in rng.integers(150, 235, 3))
            roof = tuple(int(c) for c in rng.choice([(150, 60, 45), (90, 90, 100),
                                                     (60, 60, 65), (170, 100, 60)]))
            if rng.random() < 0.6:
                # Gable roof, ridge along the street, no overhang (terraced neighbours).
                axis = 0 if side in (0, 2) else 1
                b.box((lo[0], lo[1], 0), (hi[0], hi[1], wall), L.BUILDING, inst, col)
                b.gable_roof((lo[0], lo[1], wall), (hi[0], hi[1]), wall + d / 2 * 0.7, axis,
                             L.BUILDING, inst, roof)
                top = wall + d / 2 * 0.7
            else:
                b.box((lo[0], lo[1], 0), (hi[0], hi[1], wall), L.BUILDING, inst, col)
                b.box((lo[0], lo[1], wall), (hi[0], hi[1], wall + 0.4), L.BUILDING, inst, roof)
                top = wall + 0.4
            if seed_xyz is None:
                seed_xyz = (0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), top - 0.1)
            u += width
    # Courtyard trees, and cars parked along the outer kerb.
    inner = h - d - 4.0
    for _ in range(max(2, int(side_m // 15))):
        if inner > 3.0:
            x, y = rng.uniform(-inner, inner, 2)
            b.tree(float(x), float(y), float(rng.uniform(3.0, 5.0)), float(rng.uniform(2.0, 3.5)))
    for _ in range(int(side_m // 10)):
        t = float(rng.uniform(-h, h))
        side = int(rng.integers(0, 4))
        k = h + st - 3.0
        x, y, hd = [(t, -k, 0.0), (k, t, 90.0), (-t, k, 180.0), (-k, -t, 270.0)][side]
        b.car(x, y, hd)
    return b.finish(f"block_{side_m:g}", seed, inst, seed_xyz, (-half, -half, 0),
                    (half, half, 40))


def _build(scene: str, seed: int):
    if scene.startswith("block_"):
        return city_block_scene(float(scene.split("_", 1)[1]), seed)
    from simworld.synthetic import build_scene
    return build_scene(scene, seed)


def site_mission(scene: str, seed: int, grid_m: float, folder: Path = CACHE,
                 gsd_cm: float | None = None, max_length_m: float | None = None,
                 surface_spacing_m: float | None = None) -> Path:
    """Write (once) scene + proxy + mission for ``scene``/``seed`` at ``grid_m``; its path.
    ``surface_spacing_m``: the target's surface sampling if not the base mission's 0.6 m."""
    from planning.config import load_mission
    from planning.airspace.home import suggest_home
    from planning.proxy.model import ProxyModel
    from simworld.raycast_proxy import proxy_from_nadir_rays
    from planning.semantics.target import extract_target
    from planning.airspace.model import build_airspace

    gsd, length = _case(scene)
    gsd = gsd_cm or gsd
    length = max_length_m or length
    folder.mkdir(parents=True, exist_ok=True)
    stem = f"{scene}_{seed}"
    gt, proxy = folder / f"{stem}_gt.ply", folder / f"{stem}_proxy.ply"
    if scene in ("house", "lshape") and seed == 0:
        gt = ROOT / "missions" / "scenes" / f"{scene}_gt.ply"
        proxy = ROOT / "missions" / "scenes" / f"{scene}_proxy.ply"
    s = _build(scene, seed)
    if not proxy.exists():
        s.to_ply(gt)
        # Two rows of nadir images cover the scene when the altitude is about its width
        # (simworld.raycast_proxy.nadir_grid); 70 m as for the other scenes otherwise.
        width = float(s.extent_max[1] - s.extent_min[1])
        proxy_from_nadir_rays(s, altitude_m=max(70.0, 1.1 * width), seed=seed).to_ply(proxy)
    base = ROOT / "missions" / ("lshape.toml" if scene == "lshape" else "house.toml")
    head = (f'extends = "{base}"\n\n[scene]\nproxy = "{proxy}"\nground_truth = "{gt}"\n'
            'origin_lat_deg = 48.14894\norigin_lon_deg = 11.56793\norigin_alt_m = 519.0\n\n'
            f'[target]\nseed_enu_m = {[round(float(x), 3) for x in s.target_seed_enu]}\n\n'
            f'[requirements]\ngsd_cm = {gsd}\n\n[viewpoints]\ngrid_spacing_m = {grid_m}\n\n'
            f'[optimization]\nmax_length_m = {length}\n')
    tag = ""
    if surface_spacing_m:
        head = head.replace("\n\n[requirements]",
                            f"\nsurface_spacing_m = {surface_spacing_m}\n\n[requirements]")
        tag = f"_s{surface_spacing_m:g}"
    path = folder / f"{stem}_g{grid_m:g}_gsd{gsd:g}_L{length:g}{tag}.toml"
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


def grid_variant(base: Path, grid_m: float, folder: Path = CACHE) -> Path:
    """A mission that ``extends`` ``base`` with the viewpoint grid at ``grid_m`` (e.g. Delft
    at 2 m): written once into ``folder``; its path."""
    base = Path(base).resolve()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{base.stem}_g{grid_m:g}.toml"
    text = f'extends = "{base}"\n\n[viewpoints]\ngrid_spacing_m = {grid_m}\n'
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
    return path
