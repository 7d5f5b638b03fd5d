"""Mission file contract: defaults, extends, relative paths, and one clear error per bad key."""

import json
from pathlib import Path

import pytest

from planning import labels as L
from planning.config import (
    AirspaceConfig,
    OptimizationConfig,
    Requirements,
    VehicleConfig,
    ViewpointConfig,
    load_mission,
)
from planning.errors import InputError

ROOT = Path(__file__).resolve().parents[2]


def test_house_mission_has_the_paper_values():
    m = load_mission(ROOT / "missions/house.toml")
    assert m.requirements.gsd_cm == 2.0 and m.viewpoints.grid_spacing_m == 3.0
    assert m.viewpoints.safety_buffer_m == 3.0 and m.requirements.min_overlap == 0.75
    assert (m.requirements.alpha_min_deg, m.requirements.alpha_max_deg) == (15.0, 75.0)
    assert m.optimization.lambda_ == 1.0 and m.optimization.max_length_m == 1000.0
    assert m.d_max_m == pytest.approx(20.27, abs=0.01)        # ≈ 20 m as in the paper
    assert m.buffer_for(L.TREE) == 10.0 and m.buffer_for(L.CAR) == 3.0
    assert m.scene.proxy.is_file() and m.scene.ground_truth.is_file()


def test_bcs_variant_extends_house():
    m = load_mission(ROOT / "missions/house_bcs.toml")
    assert set(m.airspace.prohibited) == {L.BUILDING, L.CAR}
    assert m.airspace.restricted == {L.STREET: 12.0}
    assert m.camera.focal_length_mm == 30.0
    assert m.scene.proxy == (ROOT / "missions/scenes/house_proxy.ply").resolve()


def _write(tmp_path, text):
    p = tmp_path / "m.toml"
    p.write_text(f'extends = "{ROOT / "missions/house.toml"}"\n' + text)
    return p


@pytest.mark.parametrize("text, key", [
    ("[camera]\nfocal_length_mm = -3\n", "camera.focal_length_mm"),
    ("[camera]\nimage_width_px = 10.5\n", "camera.image_width_px"),
    ("[requirements]\ngsd_cm = 0\n", "requirements.gsd_cm"),
    ("[requirements]\nalpha_min_deg = 80\n", "requirements.alpha_max_deg"),
    ("[viewpoints]\ngrid_spacing = 3\n", "viewpoints.grid_spacing"),
    ("[viewpoints]\nbuffers = { dragon = 4 }\n", "viewpoints.buffers.dragon"),
    ("[airspace]\nprohibited = [\"street\"]\nrestricted = { street = 3 }\n", "airspace.restricted"),
    ("[vehicle]\nhome_enu_m = [0, 0]\n", "vehicle.home_enu_m"),
    ("[vehicle]\nmin_altitude_m = 50\nmax_altitude_m = 40\n", "vehicle.max_altitude_m"),
    ("[optimization]\nlambda = nan\n", "optimization.lambda"),
    ("[weather]\nwind = 3\n", "weather"),
])
def test_bad_values_name_the_key(tmp_path, text, key):
    with pytest.raises(InputError) as e:
        load_mission(_write(tmp_path, text))
    assert e.value.key == key
    assert str(tmp_path / "m.toml") in str(e.value)


def test_relative_paths_resolve_against_the_file(tmp_path):
    sub = tmp_path / "site"
    sub.mkdir()
    p = _write(sub, '[scene]\nproxy = "p.ply"\n')
    assert load_mission(p).scene.proxy == (sub / "p.ply").resolve()


def test_unreadable_files(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_mission(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[scene\n")
    with pytest.raises(InputError, match="not valid TOML"):
        load_mission(bad)


@pytest.mark.parametrize("build, key", [
    (lambda: VehicleConfig(speed_m_s=50.0), "vehicle.speed_m_s"),
    (lambda: VehicleConfig(min_altitude_m=50.0, max_altitude_m=40.0), "vehicle.max_altitude_m"),
    (lambda: VehicleConfig(max_mission_items=8.5), "vehicle.max_mission_items"),
    (lambda: VehicleConfig(home_enu_m=(0.0, float("nan"), 0.0)), "vehicle.home_enu_m"),
    (lambda: Requirements(alpha_min_deg=60.0, alpha_max_deg=30.0), "requirements.alpha_max_deg"),
    (lambda: ViewpointConfig(buffers={L.TREE: 0.1}), "viewpoints.buffers.tree"),
    (lambda: OptimizationConfig(lambda_=-1.0), "optimization.lambda"),
    (lambda: AirspaceConfig(prohibited=(L.STREET,), restricted={L.STREET: 10.0}),
     "airspace.restricted"),
])
def test_configs_built_anywhere_are_checked(build, key):
    # Not only the TOML loader: a config made in code (a plan's vehicle block, the app's form)
    # obeys the same ranges and cross-field rules, and the error names the key.
    with pytest.raises(InputError) as e:
        build()
    assert e.value.key == key


def test_a_plans_vehicle_block_is_checked(tmp_path):
    from planning.plan_file import read_plan
    from link_fixtures import make_plan

    plan = make_plan(vehicle={"speed_m_s": 80.0})
    (tmp_path / "plan.json").write_text(json.dumps(plan))
    with pytest.raises(InputError, match=r"80\.0 out of range; allowed >= 0\.1 and <= 30"):
        read_plan(tmp_path)
