"""The airspace model: where the vehicle may be, built from the proxy's height field.

:func:`build_airspace` turns the proxy and the target into what every later stage asks: the
planning box (target ± d_max + margin, inside the mapped area), the lowest safe altitude per
cell (each label's buffer around the 2.5D occupancy of :class:`.heightfield.HeightField`, the
ground clearance; unknown cells keep the largest buffer), the prohibited cells (grown by the GNSS
margin) and the restricted labels with their limits. Viewpoint sampling
(:mod:`planning.viewpoints.sampling`), the camera graph, the trajectory and the plan's safety
check (:mod:`planning.plan.safety`) all read the same :class:`Airspace`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage

from .. import labels as L
from ..config import Mission
from ..errors import InfeasiblePlan, InputError
from ..proxy.heightfield import HeightField, grow_cells
from ..proxy.model import ProxyModel
from ..semantics.target import Target
from ..tolerances import PROHIBITED_MARGIN_M

log = logging.getLogger(__name__)

# Half extent (m) from its seed assumed for a target not yet mapped (the survey comes first):
# the House's 16 m gable plus its garage reach 13 m from the ridge seed.
DEFAULT_TARGET_HALF_SIZE_M = 13.0

@dataclass(frozen=True, eq=False)
class Airspace:
    """Everything the planner knows about where the vehicle may be.

    field: height rasters over the planning box (+ margin); clearance: (nx, ny) lowest safe
    altitude per cell; box_lo / box_hi: (3,) planning box; prohibited_cells: (nx, ny) bool
    (prohibited labels, dilated by the GNSS margin, target excluded); restricted_labels: the
    soft-restricted label ids in a fixed order with their limits (m)."""

    field: HeightField
    clearance: np.ndarray
    box_lo: np.ndarray
    box_hi: np.ndarray
    prohibited_cells: np.ndarray
    restricted_labels: tuple[int, ...]
    restricted_limits_m: tuple[float, ...]
    obstacle_clearance: np.ndarray   # like clearance, without ground labels (take-off column)
    # Set when the planning box + the largest buffer leaves the surveyed area: `gcs plan` warns
    # with it (views lost there, or the smaller margin the mission accepts) once a plan is made (not before an input error, whose one line it would muddle).
    survey_note: str | None = None
    # What viewpoints, legs and home keep from the survey's edge (m; survey_edge_buffer).
    survey_edge_m: float = 0.0
    # How far (m) the planning box + the largest buffer reaches beyond the surveyed area (0 if
    # it does not): a refused home names it (objects near a survey's border are seen from few
    # photos and one side; the gaps they leave keep the largest buffer).
    survey_short_m: float = 0.0

    def is_prohibited(self, xy: np.ndarray) -> np.ndarray:
        """(n,) bool: the xy points ((n, 2) ENU m) lie over a prohibited cell; False outside the
        raster."""
        i, j, inside = self.field.cell_index(xy)
        return self.prohibited_cells[i, j] & inside

    def is_clear(self, points: np.ndarray) -> np.ndarray:
        """(n,) bool: the points ((n, 3) ENU m) lie above the clearance surface, so keep every
        buffer; False outside the raster (unknown airspace is not free)."""
        points = np.atleast_2d(points)
        return points[:, 2] > self.field.clearance_at(self.clearance, points[:, :2])


class _Buffers:
    """Callable label -> buffer (m) with the set of labels the mission names explicitly."""

    def __init__(self, mission: Mission):
        self.mission = mission
        self.explicit = set(mission.viewpoints.buffers)
        # What an unknown cell or a surface of doubtful class keeps (heightfield.ANY_CLASS).
        self.largest = largest_buffer(mission)
        # What cells near the surveyed area's edge keep (HeightField.near_survey_edge).
        self.survey_edge = survey_edge_buffer(mission)

    def __call__(self, label: int) -> float:
        return self.mission.buffer_for(label)


def largest_buffer(mission: Mission) -> float:
    """The largest buffer (m) of any class of the mission, the ground clearance included: what
    the planner keeps from what it does not know (unknown cells, doubtful labels)."""
    v = mission.viewpoints
    return float(max([v.safety_buffer_m, v.min_ground_clearance_m, *v.buffers.values()]))


def needed_half_size(mission: Mission, target_half_size_m: float = DEFAULT_TARGET_HALF_SIZE_M
                     ) -> float:
    """Half side (m) of the square around the target seed that the planner will fly near: the
    planning box (target ± d_max + box margin, :mod:`planning.airspace.model`) plus the
    mission's largest buffer, for a target reaching ``target_half_size_m`` from its seed.

    What the survey does not cover is unknown, and the planner keeps the largest buffer from
    unknown ground; objects at the border of a survey are seen from few photos (the House's
    south-east tree, issue 16). Covering box + buffer puts everything the plan flies near well
    inside the block."""
    return (target_half_size_m + mission.d_max_m + mission.viewpoints.box_margin_m
            + largest_buffer(mission))


def survey_edge_buffer(mission: Mission) -> float:
    """What the plan keeps from the edge of the surveyed area (m): the mission's
    ``[viewpoints] survey_edge_buffer_m``, by default the largest buffer."""
    v = mission.viewpoints.survey_edge_buffer_m
    return largest_buffer(mission) if v is None else float(v)


def build_airspace(mission: Mission, proxy: ProxyModel, target: Target) -> Airspace:
    """The mission's :class:`Airspace` around ``target``: the planning box (the target's box
    grown by d_max + ``viewpoints.box_margin_m``, within the altitude limits, kept inside the
    survey by the larger of the survey-edge and general buffers), the clearance surfaces of
    ``proxy``'s height field, the prohibited cells and the restricted labels with their
    limits. InputError when the target touches the proxy's border, InfeasiblePlan when the
    altitude limits leave no airspace."""
    d_max = mission.d_max_m
    t_lo, t_hi = target.bbox
    margin_xy = d_max + mission.viewpoints.box_margin_m
    box_lo = np.array([t_lo[0] - margin_xy, t_lo[1] - margin_xy,
                       max(mission.vehicle.min_altitude_m, target.ground_z)])
    box_hi = np.array([t_hi[0] + margin_xy, t_hi[1] + margin_xy,
                       min(mission.vehicle.max_altitude_m, target.top_z + d_max)])
    # Beyond the surveyed area (the proxy's extent) nothing is known, so viewpoints, legs and
    # the take-off column keep the largest buffer from its edge, as from unknown cells inside
    # it (issue 16): any class could stand just beyond. The mission may accept less, naming
    # it ([viewpoints] survey_edge_buffer_m; the embedded synthetic worlds end at their
    # survey's edge). The box stays that far inside, and the occupancy makes those cells +inf
    # (HeightField.near_survey_edge), so legs and home are held to it too.
    p_lo, p_hi = proxy.points_enu.min(axis=0), proxy.points_enu.max(axis=0)
    edge = survey_edge_buffer(mission)
    largest = largest_buffer(mission)
    want_lo, want_hi = box_lo[:2].copy(), box_hi[:2].copy()
    # Viewpoints (hovers with photos) never closer than the general buffer, whatever is accepted.
    inset = max(edge, mission.viewpoints.safety_buffer_m)
    box_lo[:2] = np.maximum(box_lo[:2], p_lo[:2] + inset)
    box_hi[:2] = np.minimum(box_hi[:2], p_hi[:2] - inset)
    short = float(max(np.max(want_lo - largest - p_lo[:2]) * -1,
                      np.max(want_hi + largest - p_hi[:2])))
    note = None
    if short > 0.5:
        where = ("the planning box (x %.1f..%.1f, y %.1f..%.1f m: target +- d_max + margin) plus "
                 "the largest buffer (%.0f m) reaches up to %.1f m beyond the surveyed area "
                 "(proxy x %.1f..%.1f, y %.1f..%.1f m)"
                 % (want_lo[0], want_hi[0], want_lo[1], want_hi[1], largest, short, p_lo[0],
                    p_hi[0], p_lo[1], p_hi[1]))
        if edge >= largest:
            note = (f"{where}: viewpoints, legs and the take-off keep {edge:g} m from its edge "
                    "(nothing is known beyond it), so views from there are lost. Survey the box "
                    "+ buffer (`gcs explore-plan` does by default), or accept a smaller margin "
                    "with [viewpoints] survey_edge_buffer_m")
        else:
            note = (f"{where}: the mission accepts [viewpoints] survey_edge_buffer_m = {edge:g} m "
                    f"from its edge, less than the largest buffer {largest:g} m: whatever stands "
                    f"just beyond the survey keeps only {edge:g} m")
        log.info("%s", note)
    # Room for at least one ring of viewpoints outside the buffer. (Not also the survey-edge
    # buffer: a target near the edge is still seen from above and from its other sides; the
    # note above says what is lost.)
    need = mission.viewpoints.safety_buffer_m + mission.viewpoints.grid_spacing_m
    if (t_lo[0] - p_lo[0] < need or t_lo[1] - p_lo[1] < need or p_hi[0] - t_hi[0] < need
            or p_hi[1] - t_hi[1] < need):
        raise InputError(
            f"the target (x {t_lo[0]:.1f}..{t_hi[0]:.1f}, y {t_lo[1]:.1f}..{t_hi[1]:.1f} m) "
            f"touches the border of the proxy (x {p_lo[0]:.1f}..{p_hi[0]:.1f}, "
            f"y {p_lo[1]:.1f}..{p_hi[1]:.1f} m); map at least {need:.0f} m around it",
            key="scene.proxy")
    if box_hi[2] <= box_lo[2]:
        raise InfeasiblePlan(f"vehicle.max_altitude_m {mission.vehicle.max_altitude_m} leaves "
                             f"no airspace above min altitude {box_lo[2]:.1f} m")
    pad = largest + 1.0
    field = HeightField.from_proxy(proxy, box_lo[:2] - pad, box_hi[:2] + pad)
    clearance = field.clearance(_Buffers(mission), mission.viewpoints.min_ground_clearance_m)
    obstacles = field.clearance(_Buffers(mission), mission.viewpoints.min_ground_clearance_m,
                                ground=False)

    # Prohibited cells: top label prohibited, the target's own roof excluded.
    prohibited = np.zeros(field.shape, bool)
    air = mission.airspace
    if air.prohibited:
        pro = np.zeros(field.shape, bool)
        for l in air.prohibited:
            pro |= field.over(l)
        if L.BUILDING in air.prohibited:
            # "Prohibit buildings" means the others: the target's footprint (and its own
            # points, for sparse proxies whose cells the footprint may miss) stays allowed.
            tgt = np.zeros(field.shape, bool)
            i, j, inside = field.cell_index(proxy.points_enu[target.point_index, :2])
            tgt[i[inside], j[inside]] = True
            centres = field.cell_centres()
            tgt |= shapely.contains_xy(target.footprint.buffer(field.cell_m),
                                       centres[..., 0], centres[..., 1])
            pro &= ~ndimage.binary_dilation(tgt, iterations=1)
        # Margin measured between cells (any point of one to any point of the other).
        prohibited = grow_cells(pro, PROHIBITED_MARGIN_M, field.cell_m)
    restricted = tuple(sorted(air.restricted))
    return Airspace(field, clearance, box_lo, box_hi, prohibited, restricted,
                    tuple(air.restricted[l] for l in restricted), obstacles, note, edge,
                    max(short, 0.0))
