"""The take-off spot: where a plan may start and end (paper §4: the tour is closed at home).

:func:`check_home` refuses a home the vehicle cannot climb from or descend to safely, with the
reason and a suggestion; :func:`suggest_home` finds the nearest open, mapped, flat ground whose
column keeps every buffer (the app and the benchmarks place homes with it on new sites).
"""

from __future__ import annotations

import numpy as np

from .. import labels as L
from ..config import Mission
from ..errors import InputError
from ..tolerances import TAKEOFF_GROUND_RISE_M
from .model import Airspace, needed_half_size


def suggest_home(airspace: Airspace, near_xy) -> np.ndarray | None:
    """The open-ground take-off spot nearest to ``near_xy``: mapped take-off ground (flat at
    the local ground, reconstructed, a ground label or paved `other`:
    :data:`planning.tolerances.TAKEOFF_GROUND_RISE_M`) no more than that above the box's
    ground level, no obstacle buffer over its column, and outside every restricted area where
    there is such ground (the climb and the descent over home count against L_sem). None if
    there is none."""
    f = airspace.field
    # -inf: no obstacle buffer over the column (+inf: within the largest buffer of unknown).
    ok = (f.mapped & np.isneginf(airspace.obstacle_clearance) & f.takeoff_ground
          & (f.top_z <= f.ground_z + TAKEOFF_GROUND_RISE_M))
    if not ok.any():
        return None
    unrestricted = ok.copy()
    for label in airspace.restricted_labels:
        unrestricted &= ~f.restricted_area(label)
    ok = unrestricted if unrestricted.any() else ok
    c = f.cell_centres()[ok]
    k = int(np.argmin(np.linalg.norm(c - np.asarray(near_xy, float)[:2], axis=1)))
    z = float(f.top_z[ok][k])
    return np.array([round(float(c[k, 0]), 1), round(float(c[k, 1]), 1), round(z, 1)])


def restricted_home_note(airspace: Airspace, spot: np.ndarray) -> str:
    """Where the suggested take-off spot lies over a restricted label (suggest_home takes one
    only when no other open ground is left), what that costs: the climb and the descent over
    home count against the label's limit (measured on the L-shape's photo proxy: a street
    spot's column took 14.6 of the street's 15 m, and the plan had 2 photos)."""
    f = airspace.field
    i, j, inside = f.cell_index(np.asarray(spot, float)[None, :2])
    if not inside[0]:
        return ""
    for label, limit in zip(airspace.restricted_labels, airspace.restricted_limits_m):
        if f.restricted_area(label)[i[0], j[0]]:
            return (f" (over {L.name_of(label)}, restricted to {limit:g} m: the climb and the "
                    "descent there count against it; no unrestricted open ground is left)")
    return ""


def gap_advice(mission: Mission, airspace: Airspace, home: np.ndarray) -> str:
    """For the refusal of a home within the largest buffer of unknown ground: where the gap
    nearest to ``home`` lies and what removes it -- photos of it from more positions (the
    survey over the planning box + the largest buffer, where it fell short) or a home farther
    away."""
    f = airspace.field
    gap = f.unknown & f.mapped if f.unknown is not None else np.zeros(f.shape, bool)
    if not gap.any():
        return "choose mapped open ground"
    c = f.cell_centres()[gap]
    d = np.linalg.norm(c - home[:2], axis=1)
    k = int(np.argmin(d))
    short = ("" if airspace.survey_short_m <= 0.5 else
             f" (the survey falls up to {airspace.survey_short_m:.1f} m short of the planning "
             "box + largest buffer, so ground near its border was photographed from few "
             "positions: fly the exploration over that area, `gcs explore-plan --half-size "
             f"{np.ceil(needed_half_size(mission)):.0f}`)")
    return (f"{gap.sum() * f.cell_m ** 2:.1f} m² of such gaps, the nearest at "
            f"({c[k, 0]:.1f}, {c[k, 1]:.1f}), {d[k]:.1f} m from home. Photograph them from more "
            f"positions and rebuild the proxy{short}, or choose mapped open ground farther "
            "from them")


def check_home(mission: Mission, airspace: Airspace) -> None:
    """Refuse a take-off spot (``[vehicle] home_enu_m``) the plan cannot leave safely: outside
    the mapped planning area, under or inside an obstacle, within the survey edge or the
    largest buffer of unknown ground, or inside an obstacle's safety buffer. The one-line
    error names the key, why, and a spot that would do (:func:`suggest_home`)."""
    home = np.asarray(mission.vehicle.home_enu_m, float)
    alt = suggest_home(airspace, home[:2])
    hint = (f", e.g. {alt.tolist()}{restricted_home_note(airspace, alt)}" if alt is not None
            else " (the planning area has none: no reconstructed flat cell at the ground -- "
            "lawn, street, water, parking, footway or paved `other` -- whose column keeps "
            "every buffer)")
    i, j, inside = airspace.field.cell_index(home[None, :2])
    if not inside[0]:
        raise InputError(f"{home.round(1).tolist()} is outside the mapped planning area "
                         f"(x {airspace.field.x0:.0f}..{airspace.field.hi_xy[0]:.0f}, "
                         f"y {airspace.field.y0:.0f}..{airspace.field.hi_xy[1]:.0f} m)",
                         key="vehicle.home_enu_m")
    if not airspace.field.mapped[i[0], j[0]]:
        raise InputError(f"{home.round(1).tolist()} lies outside the mapped area of the proxy"
                         f"{hint}", key="vehicle.home_enu_m")
    top = airspace.field.top_z[i[0], j[0]]
    if top > home[2] + 1.5:
        raise InputError(f"{home.round(1).tolist()} lies under or inside an obstacle "
                         f"({L.name_of(airspace.field.top_label[i[0], j[0]])} up to {top:.1f} m); "
                         f"choose open ground{hint}", key="vehicle.home_enu_m")
    column = airspace.obstacle_clearance[i[0], j[0]]
    f = airspace.field
    if np.isposinf(column) and f.near_survey_edge(airspace.survey_edge_m)[i[0], j[0]]:
        raise InputError(f"{home.round(1).tolist()}: the take-off column is within "
                         f"{airspace.survey_edge_m:g} m of the surveyed area's edge (proxy x "
                         f"{f.survey_lo[0]:.1f}..{f.survey_hi[0]:.1f}, y {f.survey_lo[1]:.1f}.."
                         f"{f.survey_hi[1]:.1f} m; nothing is known beyond it, [viewpoints] "
                         "survey_edge_buffer_m, default the largest buffer); choose mapped open "
                         f"ground farther inside{hint}", key="vehicle.home_enu_m")
    if np.isposinf(column):
        raise InputError(f"{home.round(1).tolist()}: the take-off column passes within the "
                         "largest buffer of ground the proxy does not show (a gap in the "
                         f"reconstruction: unknown, not free): {gap_advice(mission, airspace, home)}"
                         f"{hint}", key="vehicle.home_enu_m")
    if column > home[2]:
        raise InputError(f"{home.round(1).tolist()}: the take-off column passes within an "
                         f"obstacle's safety buffer up to {column:.1f} m (trees keep "
                         f"{mission.buffer_for(L.TREE):g} m, other obstacles "
                         f"{mission.viewpoints.safety_buffer_m:g} m); choose open ground{hint}",
                         key="vehicle.home_enu_m")
