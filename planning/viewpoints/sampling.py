"""Viewpoint hypotheses: a regular 3D grid in the free airspace around the target (paper §3.3).

The planning box is the target's bounding box grown horizontally by d_max (views farther than
2·d_max earn nothing, and beyond d_max the reward falls quickly) and vertically from the lowest
allowed altitude to d_max above the roof, capped by the vehicle's altitude limits. Grid nodes
are kept only where the airspace model (:mod:`planning.airspace.model`) says they are clear:
farther than their label's buffer from the 2.5D occupancy of the whole proxy, above the ground
clearance, outside prohibited cells and inside the mapped area. Each node records the label of the ground (top surface) beneath it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..airspace.model import Airspace
from ..config import Mission
from ..errors import InfeasiblePlan

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class Viewpoints:
    """positions_enu (I, 3); ground_label (I,) label beneath; grid_index (I, 3) int."""

    positions_enu: np.ndarray
    ground_label: np.ndarray
    grid_index: np.ndarray
    spacing_m: float


def sample_viewpoints(mission: Mission, airspace: Airspace) -> Viewpoints:
    """Grid nodes in free, allowed airspace (hard restrictions remove nodes, paper §4.1.2)."""
    s = mission.viewpoints.grid_spacing_m
    lo, hi = airspace.box_lo, airspace.box_hi
    # Grid anchored on multiples of the spacing so it does not jitter with the target's bbox.
    axes = [np.arange(np.ceil(lo[k] / s) * s, hi[k] + 1e-9, s) for k in range(3)]
    if any(len(a) == 0 for a in axes):
        raise InfeasiblePlan("the planning box is smaller than one grid spacing")
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
    idx = np.stack(np.meshgrid(*[np.arange(len(a)) for a in axes], indexing="ij"),
                   axis=-1).reshape(-1, 3)
    free = airspace.is_clear(pts)
    allowed = ~airspace.is_prohibited(pts[:, :2])
    keep = free & allowed
    log.info("viewpoints: %d grid nodes, %d free, %d allowed", len(pts), free.sum(), keep.sum())
    pts, idx = pts[keep], idx[keep]
    f = airspace.field
    i, j, _ = f.cell_index(pts[:, :2])
    return Viewpoints(pts, f.top_label[i, j], idx, s)
