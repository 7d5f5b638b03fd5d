"""Large and long target buildings in the synthetic generator ("farm", "random_large")."""

import numpy as np
import pytest

from planning import labels as L
from simworld.synthetic import build_scene


def _target_box(s):
    v = s.vertices[s.triangles[s.face_instance == s.target_instance]].reshape(-1, 3)
    return v.min(axis=0), v.max(axis=0)


def test_farm_is_the_long_low_building_with_a_road_and_trees():
    s = build_scene("farm", 0)
    lo, hi = _target_box(s)
    # 60 x 16 m walls plus 0.8 m overhangs; ridge at 9 m.
    assert hi[0] - lo[0] == pytest.approx(61.6) and hi[1] - lo[1] == pytest.approx(17.6)
    assert hi[2] == pytest.approx(9.0)
    assert (s.face_labels == L.STREET).any() and (s.face_labels == L.TREE).any()
    assert np.all(s.extent_min[:2] < lo[:2] - 20) and np.all(s.extent_max[:2] > hi[:2] + 15)


@pytest.mark.parametrize("seed", range(6))
def test_random_large_targets_are_large_and_deterministic(seed):
    s = build_scene("random_large", seed)
    lo, hi = _target_box(s)
    length, width = hi[0] - lo[0], hi[1] - lo[1]
    assert 30.0 <= length <= 80.0 + 2.5 and 10.0 <= width <= 25.0 + 2.5
    assert 4.0 <= hi[2] <= 21.5
    assert np.array_equal(s.vertices, build_scene("random_large", seed).vertices)
    # The roof seed lies on the target and the road runs beside it.
    assert lo[2] <= s.target_seed_enu[2] <= hi[2]
    street = s.face_labels == L.STREET
    sy = s.vertices[s.triangles[street]].reshape(-1, 3)[:, 1]
    assert sy.max() < lo[1]
