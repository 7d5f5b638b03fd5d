"""What a flown path was really above: the independent accounting of "metres above a label".

The planner measures metres above a restricted label on its proxy (3D length over the label's
area grown by ``RESTRICTED_MARGIN_M``, :meth:`planning.proxy.heightfield.HeightField.label_lengths`).
This module measures the same path against the TRUE scene, sharing none of that code, so the
two can be compared (tests/planning/plan/test_restricted_length.py, ``tools/bench_plan.py --restricted-audit``).

The path is sampled every ``step_m`` (0.1 m); from each sample a ray goes straight down onto
the ground-truth mesh and takes the true label below: the first surface hit and, where that is
a car or a tree crown, also the terrain under it (the street under a parked car is street; a
building standing over a road is a roof, as the planner sees it). The 3D lengths of the sample
pieces whose label is one of ``labels`` (a label covers its subtypes) are summed.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from planning import labels as L
from simworld.synthetic import SyntheticScene

STEP_M = 0.1


def true_label_metres(path_enu: np.ndarray, gt: SyntheticScene, labels,
                      step_m: float = STEP_M) -> np.ndarray:
    """(len(labels),) 3D metres of ``path_enu`` ((n, 3) float, ENU metres, in flight order)
    whose true label below is each of ``labels``."""
    p = np.asarray(path_enu, float)
    mids, lens = [], []
    for a, b in zip(p[:-1], p[1:]):
        seg = float(np.linalg.norm(b - a))
        if seg > 0:
            n = int(np.ceil(seg / step_m))
            mids.append(a + ((np.arange(n) + 0.5) / n)[:, None] * (b - a))
            lens.append(np.full(n, seg / n))
    if not mids:
        return np.zeros(len(labels))
    mids, lens = np.concatenate(mids), np.concatenate(lens)
    rays = o3d.core.Tensor(np.hstack([mids + [0, 0, 0.01], np.tile([0, 0, -1.0], (len(mids), 1))])
                           .astype(np.float32))
    terrain = gt.face_instance == 0
    below = []
    for faces in (np.ones(len(gt.triangles), bool), terrain):
        rs = o3d.t.geometry.RaycastingScene()
        rs.add_triangles(o3d.core.Tensor(gt.vertices.astype(np.float32)),
                         o3d.core.Tensor(gt.triangles[faces].astype(np.uint32)))
        hit = rs.cast_rays(rays)["primitive_ids"].numpy()
        lab = np.full(len(mids), 255, np.uint8)
        ok = hit != rs.INVALID_ID
        lab[ok] = gt.face_labels[faces][hit[ok]]
        below.append(lab)
    first, ground = below
    ground = np.where(np.isin(first, [L.CAR, L.TREE]), ground, 255)
    return np.array([lens[(L.base_label(first) == l) | (first == l) | (L.base_label(ground) == l)
                          | (ground == l)].sum() for l in labels])
