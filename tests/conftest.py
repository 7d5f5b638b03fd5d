"""Shared fixtures: missions on the embedded scenes, prepared planning sites (cached)."""

from __future__ import annotations

import functools
from pathlib import Path

import pytest

from planning import tolerances

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
SCHEMA = SHARED / "contracts" / "plan.schema.json"

tolerances.strict = True


def write_mission(folder: Path, scene: str = "house", seed: int = 0, *, base: str | None = None,
                  extra: str = "") -> Path:
    """A mission for ``scene``/``seed`` in ``folder``, extending missions/<base>.toml.

    Seed 0 reuses the committed scene files; other seeds are built and ray-cast here."""
    from simworld.raycast_proxy import proxy_from_nadir_rays
    from simworld.synthetic import build_scene

    folder.mkdir(parents=True, exist_ok=True)
    base = base or scene
    if seed == 0:
        proxy = ROOT / "missions" / "scenes" / f"{scene}_proxy.ply"
        gt = ROOT / "missions" / "scenes" / f"{scene}_gt.ply"
    else:
        s = build_scene(scene, seed)
        proxy, gt = folder / f"{scene}_{seed}_proxy.ply", folder / f"{scene}_{seed}_gt.ply"
        s.to_ply(gt)
        proxy_from_nadir_rays(s, seed=seed).to_ply(proxy)
    path = folder / f"{scene}_{seed}.toml"
    head = (f'extends = "{ROOT / "missions" / (base + ".toml")}"\n\n'
            f'[scene]\nproxy = "{proxy}"\nground_truth = "{gt}"\n'
            f'origin_lat_deg = 48.14894\norigin_lon_deg = 11.56793\norigin_alt_m = 519.0\n')
    path.write_text(head + extra)
    if seed != 0:
        # Jittered layouts move trees and cars: take off from the nearest open ground.
        from planning.config import load_mission
        from planning.airspace.home import suggest_home
        from planning.proxy.model import ProxyModel
        from planning.semantics.target import extract_target
        from planning.airspace.model import build_airspace
        m = load_mission(path)
        p = ProxyModel.from_ply(proxy)
        air = build_airspace(m, p, extract_target(p, m.target.seed_enu_m))
        home = suggest_home(air, m.vehicle.home_enu_m)
        path.write_text(head + f"\n[vehicle]\nhome_enu_m = {home.tolist()}\n" + extra)
    return path


@functools.lru_cache(maxsize=8)
def _site(scene: str, seed: int, base: str, tmp: str):
    from planning.config import load_mission
    from planning.pipeline import prepare

    mission = load_mission(write_mission(Path(tmp) / f"{base}_{seed}", scene, seed, base=base))
    mission = mission.with_overrides(time_limit_s=1.5)
    return mission, prepare(mission)


@pytest.fixture(scope="session")
def site_factory(tmp_path_factory):
    tmp = str(tmp_path_factory.mktemp("sites"))

    def get(scene: str = "house", seed: int = 0, base: str | None = None):
        return _site(scene, seed, base or scene, tmp)
    return get


@pytest.fixture(scope="session")
def house(site_factory):
    return site_factory("house", 0)
