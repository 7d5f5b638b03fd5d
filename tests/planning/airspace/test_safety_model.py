"""The occupancy model's guarantees, found wanting in review and pinned here."""

from dataclasses import replace

import numpy as np
import pytest

from planning import labels as L
from planning.config import load_mission
from planning.errors import InfeasiblePlan, InputError
from planning.pipeline import make_plan
from planning.proxy.heightfield import HeightField, dilate_half_ball
from planning.proxy.model import ProxyModel
from planning.plan.trajectory import check_safety

from conftest import ROOT


@pytest.mark.parametrize("b", [0.7, 3.0, 10.0])
def test_clearance_keeps_the_buffer_for_points_anywhere_in_their_cells(b):
    rng = np.random.default_rng(0)
    c = 0.5
    z = np.full((61, 61), -np.inf)
    z[30, 30] = 10.0                                   # one column, cell [15, 15.5)^2
    clear = dilate_half_ball(z, b, c)
    # Random query points anywhere; accepted ones are at least b from the column's square.
    q = rng.uniform(0, 30.5, (20000, 3)) * [1, 1, 0.8]
    i, j = np.floor(q[:, 0] / c).astype(int), np.floor(q[:, 1] / c).astype(int)
    ok = q[:, 2] > clear[i, j]
    dx = np.maximum(np.maximum(15.0 - q[:, 0], q[:, 0] - 15.5), 0)
    dy = np.maximum(np.maximum(15.0 - q[:, 1], q[:, 1] - 15.5), 0)
    dz = np.maximum(q[:, 2] - 10.0, 0)
    dist = np.sqrt(dx**2 + dy**2 + dz**2)
    assert ok.sum() > 1000 and dist[ok].min() >= b - 1e-9


def test_unmapped_airspace_is_never_clear():
    rng = np.random.default_rng(1)
    p = ProxyModel(np.column_stack([rng.uniform(0, 20, 4000), rng.uniform(0, 20, 4000),
                                    np.zeros(4000)]), np.full(4000, L.LOW_VEGETATION))
    f = HeightField.from_proxy(p, (-10, -10), (30, 30))
    clear = f.clearance(lambda l: 3.0, 3.0)
    assert np.isinf(f.clearance_at(clear, np.array([[-5.0, 5.0], [25.0, 5.0]]))).all()
    assert f.clearance_at(clear, np.array([[10.0, 10.0]]))[0] == pytest.approx(3.0, abs=0.01)


def test_street_limit_counts_its_subtypes():
    p = ProxyModel(np.array([[x, y, 0.0] for x in np.arange(0, 20, 0.25)
                             for y in np.arange(0, 10, 0.25)]),
                   np.full(80 * 40, L.STREET_MAJOR))
    f = HeightField.from_proxy(p, (0, 0), (20, 10))
    m = f.label_lengths(np.array([[2.0, 5, 10]]), np.array([[12.0, 5, 10]]), (L.STREET,))
    assert m[0, 0] == pytest.approx(10.0, abs=0.3)


def test_street_under_a_parked_car_or_a_crown_counts_as_street():
    # A 20 x 10 m street; a car (x 8-12) and a tree crown (x 14-17) hide it from the nadir
    # flight; a house beside the street (y 10-16) stands on its own ground.
    pts, lab = [], []
    for x in np.arange(0, 20, 0.25):
        for y in np.arange(0, 16, 0.25):
            if y >= 10:
                pts.append([x, y, 6.0]), lab.append(L.BUILDING)
            elif 8 <= x < 12 and 3 <= y < 7:
                pts.append([x, y, 1.5]), lab.append(L.CAR)
            elif 14 <= x < 17 and 2 <= y < 8:
                pts.append([x, y, 7.0]), lab.append(L.TREE)
            else:
                pts.append([x, y, 0.0]), lab.append(L.STREET_SIDE)
    f = HeightField.from_proxy(ProxyModel(np.array(pts), np.array(lab, np.uint8)), (0, 0),
                               (20, 16))
    a, b = np.array([[1.0, 5, 10], [1.0, 13, 10]]), np.array([[19.0, 5, 10], [19.0, 13, 10]])
    m = f.label_lengths(a, b, (L.STREET, L.CAR), margin_m=0.0)     # the label areas themselves
    assert m[0, 0] == pytest.approx(18.0, abs=0.3)          # the whole leg, car and crown too
    assert m[0, 1] == pytest.approx(4.0, abs=0.3)           # ... 4 m of it above the car
    assert m[1, 0] == pytest.approx(0.0, abs=1e-9)          # the roof is not street
    # As counted (restricted margin 1.5 m): the car's area grows by 1.5-2 m on each side; the
    # roof leg 3 m from the street stays outside it.
    m = f.label_lengths(a, b, (L.STREET, L.CAR))
    assert 4.0 + 2 * 1.5 <= m[0, 1] <= 4.0 + 2 * 2.0 + 0.2
    assert m[1, 0] == pytest.approx(0.0, abs=1e-9)
    over = f.over(L.STREET)
    i, j, _ = f.cell_index(np.array([[10.0, 5.0], [15.5, 5.0], [10.0, 13.0]]))
    assert over[i, j].tolist() == [True, True, False]


def test_home_within_a_tree_buffer_is_refused_with_a_suggestion(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text(f'extends = "{ROOT / "missions/house.toml"}"\n'
                 '[vehicle]\nhome_enu_m = [-13.0, -7.0, 0.0]\n')     # 4 m from a crown
    with pytest.raises(InputError, match="take-off column.*e\\.g\\.") as e:
        make_plan(load_mission(p), baselines=False)
    assert e.value.key == "vehicle.home_enu_m"
    p.write_text(f'extends = "{ROOT / "missions/house.toml"}"\n'
                 '[vehicle]\nhome_enu_m = [-30.0, -7.0, 0.0]\n')     # off the map
    with pytest.raises(InputError, match="outside the mapped"):
        make_plan(load_mission(p), baselines=False)


def test_check_safety_enforces_the_length_budget(site_factory):
    mission, site = site_factory("house", 0, "house")
    traj = make_plan(mission, baselines=False, site=site).trajectory
    short = mission.with_overrides(max_length_m=traj.length_m / 2)
    with pytest.raises(InfeasiblePlan, match="max_length_m"):
        check_safety(short, site.airspace, traj)
    check_safety(mission, site.airspace, replace(traj))
