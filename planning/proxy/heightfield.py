"""2.5D occupancy of the site from the proxy: height rasters, clearance surfaces, a ray mesh.

A nadir exploration flight sees surfaces from above. What lies below an observed point — the
façade under the eaves, a trunk under its crown, the space under a balcony — is unknown, so the
planner treats every raster column as solid from the ground up to its highest observed point
(:data:`planning.tolerances.COLUMN_OCCUPANCY`). Safety buffers are then exact distances to that
solid: the lowest safe altitude over a cell is the grey-scale dilation of the height raster
with the half-ball ``sqrt(b² - d²)`` of the buffer ``b`` (computed per label, since trees get
larger buffers than walls). A viewpoint ``c`` is safe iff ``c.z > clearance(c.xy)``.

The same columns, as a closed "skyline" mesh, are the occluders for visibility (open3d
RaycastingScene): the whole scene occludes, not only the target.

Metres above a restricted label (the paper's w_sem, its L_sem limits) are one accounting,
:meth:`HeightField.label_lengths`: the 3D length of path over the label's area grown by
:data:`planning.tolerances.RESTRICTED_MARGIN_M` (:meth:`HeightField.restricted_area`), since a
climb above a street is flown above it and the proxy's label borders are uncertain.

**What the proxy does not show is not free** (issue 16: a proxy from photos missed a 6 m tree
and the plan flew 3.3 m from it). Three rules, constants in :mod:`planning.tolerances`:

- *Holes.* A cell without a proxy point is unknown. Within :data:`HOLE_FILL_RADIUS_M` of
  observed cells it is filled, per class, with the highest support of that class around it
  (grown inward from the hole's border, one ring of cells at a time) (a gap in a roof is roof; a gap at a crown's rim is crown, with the tree buffer).
  Farther, it stays unknown: a column of unlimited height that every viewpoint and leg keeps
  the mission's largest buffer from. Never the nearest column's height, which at a crown
  whose points were lost is the lawn around it.
- *Ground labels out of place.* A point labelled as ground (lawn, street, water, ...) standing
  more than :data:`GROUND_LABEL_MAX_RISE_M` above the local ground (:func:`local_ground_z`) is
  something the segmentation mistook (:data:`RAISED_GROUND_MAY_BE`): raised lawn keeps the tree
  buffer, raised street the building's / car's, never the ground clearance. The same holds for
  a raised point whose *runner-up* is a ground label with a doubt share: the label vote of a
  photo proxy overrules a raised "street" by height (:mod:`planning.semantics.voting`) and keeps
  the photos' ground label as the runner-up.
- *Split votes.* A point standing above the local ground whose runner-up label (proxy PLY
  ``runner_up``) got at least :data:`VOTE_DOUBT_SHARE` of its votes counts for both labels:
  the larger buffer holds. (On the ground the class does not move the surface.)

*Take-off ground* (:attr:`HeightField.takeoff_ground`, :data:`TAKEOFF_GROUND_RISE_M`): a
reconstructed cell whose points all lie level with the local ground, labelled a ground label or
`other` (paved: a drone takes off from a yard as from a lawn) without obstacle doubt. Its
`other` points are ground for the take-off column (``clearance(ground=False)``), not obstacles;
airborne clearance keeps the general buffer from them as before.

Beyond the proxy's extent nothing is known: clearance +inf there, and within the survey-edge
buffer of it (:meth:`HeightField.near_survey_edge`; the largest buffer unless the mission
accepts less, :func:`planning.airspace.model.survey_edge_buffer`), so viewpoints, legs and the
take-off column keep it from whatever may stand just beyond the survey.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .. import labels as L
from ..tolerances import (
    GROUND_BENEATH_FILL_M,
    GROUND_LABEL_MAX_RISE_M,
    GROUND_WINDOW_M,
    HOLE_FILL_RADIUS_M,
    LEG_STEP_M,
    RASTER_CELL_M,
    RESTRICTED_MARGIN_M,
    TAKEOFF_GROUND_MEDIAN_M,
    TAKEOFF_GROUND_RISE_M,
    VOTE_DOUBT_SHARE,
)
from .model import ProxyModel

GROUND_LABELS = frozenset({L.STREET, L.LOW_VEGETATION, L.WATER, L.STREET_MAJOR, L.STREET_SIDE,
                           L.PARKING, L.FOOTWAY})
# What a ground-labelled surface standing well above the ground may really be
# (GROUND_LABEL_MAX_RISE_M): raised "lawn" is vegetation standing up, a crown or a hedge (or a
# green roof); raised street, water, parking, footway (None: every other ground label) is a
# flat roof, a car or a wall top the segmentation took for asphalt, never a crown. Such points
# count for these classes too, so the larger buffer holds (the tree's for raised lawn).
RAISED_GROUND_MAY_BE = {L.LOW_VEGETATION: (L.TREE, L.BUILDING), None: (L.BUILDING, L.CAR)}


@dataclass(frozen=True, eq=False)
class HeightField:
    """Rasters over a box aligned with ENU; cell (i, j) covers x0 + i·cell .. x0 + (i+1)·cell."""

    x0: float
    y0: float
    cell_m: float
    top_z: np.ndarray        # (nx, ny) highest observed z per cell; holes: highest support
                             # within HOLE_FILL_RADIUS_M, else the nearest (occluder only)
    top_label: np.ndarray    # (nx, ny) uint8 label of that highest point
    observed: np.ndarray     # (nx, ny) bool, cell held at least one proxy point
    label_z: dict            # label -> (nx, ny) highest z, -inf where none
    ground_z: float          # robust ground level of the box (m)
    mapped: np.ndarray       # (nx, ny) bool, inside the proxy's extent (outside is unknown)
    under_label: np.ndarray  # (nx, ny) uint8 ground label beneath (street under a car), 0 if none
    unknown: np.ndarray | None = None  # (nx, ny) bool, no support within HOLE_FILL_RADIUS_M
    survey_lo: np.ndarray | None = None  # (2,) xy the surveyed area (the proxy's extent) spans
    survey_hi: np.ndarray | None = None
    # (nx, ny) bool: take-off ground (tolerances.TAKEOFF_GROUND_RISE_M): proxy points there, all
    # flat at the local ground, labelled ground or `other` without obstacle doubt.
    takeoff_ground: np.ndarray | None = None
    # (nx, ny) highest `other` point that is NOT take-off ground (-inf where none): what the
    # take-off column keeps the general buffer from (clearance(ground=False)).
    other_standing_z: np.ndarray | None = None

    @classmethod
    def from_proxy(cls, proxy: ProxyModel, lo_xy, hi_xy, cell_m: float = RASTER_CELL_M,
                   ) -> "HeightField":
        """The height field of ``proxy`` over the box ``lo_xy`` .. ``hi_xy`` ((2,) ENU metres,
        rounded up to whole cells of ``cell_m`` m). One function per phase:

        1. :func:`_box_points`: the proxy points in the box, their cell, and what is judged of
           each against all the proxy's points (raised above the local ground, level with it,
           a runner-up label with a doubt share);
        2. :func:`_rasterise`: per cell the highest z, that point's label, observed or not;
        3. :func:`_class_layers` and :func:`_takeoff_points`: the (cell, z, class) layers
           (every point under its label, the doubtful ones again under what they may be; see
           the module docstring) and which points are paved take-off ground;
        4. :func:`_label_rasters`, :func:`_ground_beneath`, :func:`_ground_level`: per class
           the highest z, the ground label beneath each cell, the box's ground level;
        5. :func:`_fill_holes`: cells near support take each class's highest support around
           them, farther ones stay unknown.

        The proxy's extent (``mapped``, ``survey_lo`` / ``survey_hi``) and the take-off ground
        cells follow from these."""
        lo_xy, hi_xy = np.asarray(lo_xy, float), np.asarray(hi_xy, float)
        nx = max(1, int(np.ceil((hi_xy[0] - lo_xy[0]) / cell_m)))
        ny = max(1, int(np.ceil((hi_xy[1] - lo_xy[1]) / cell_m)))
        pts = _box_points(proxy, lo_xy, nx, ny, cell_m)
        top, top_lab, observed = _rasterise(pts, nx, ny)
        paved, not_takeoff = _takeoff_points(pts, nx, ny)
        label_z, other_standing = _label_rasters(_class_layers(pts, nx, ny, cell_m), paved,
                                                 nx, ny)
        under = _ground_beneath(pts.p, pts.lab, pts.flat, top_lab, nx, ny, cell_m)
        ground = _ground_level(top, top_lab, observed)
        top, top_lab, unknown = _fill_holes(top, top_lab, observed,
                                            [*label_z.values(), other_standing], ground, cell_m)
        xs = lo_xy[0] + (np.arange(nx) + 0.5) * cell_m
        ys = lo_xy[1] + (np.arange(ny) + 0.5) * cell_m
        p_lo, p_hi = proxy.points_enu.min(axis=0), proxy.points_enu.max(axis=0)
        mapped = (((xs >= p_lo[0]) & (xs <= p_hi[0]))[:, None]
                  & ((ys >= p_lo[1]) & (ys <= p_hi[1]))[None, :])
        takeoff = observed & ~not_takeoff
        return cls(float(lo_xy[0]), float(lo_xy[1]), cell_m, top, top_lab, observed, label_z,
                   ground, mapped, under, unknown, p_lo[:2].copy(), p_hi[:2].copy(), takeoff,
                   other_standing)

    # ------------------------------------------------------------------ geometry
    @property
    def shape(self) -> tuple[int, int]:
        """(nx, ny) cells."""
        return self.top_z.shape

    @property
    def hi_xy(self) -> np.ndarray:
        """(2,) upper xy corner of the raster, ENU metres."""
        return np.array([self.x0 + self.shape[0] * self.cell_m, self.y0 + self.shape[1] * self.cell_m])

    def cell_index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(n, 2) -> i, j (clipped) and ``inside`` mask."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        i = np.floor((xy[:, 0] - self.x0) / self.cell_m).astype(np.int64)
        j = np.floor((xy[:, 1] - self.y0) / self.cell_m).astype(np.int64)
        inside = (i >= 0) & (i < self.shape[0]) & (j >= 0) & (j < self.shape[1])
        return np.clip(i, 0, self.shape[0] - 1), np.clip(j, 0, self.shape[1] - 1), inside

    def cell_centres(self) -> np.ndarray:
        """(nx, ny, 2) xy of cell centres."""
        xs = self.x0 + (np.arange(self.shape[0]) + 0.5) * self.cell_m
        ys = self.y0 + (np.arange(self.shape[1]) + 0.5) * self.cell_m
        return np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1)

    # ------------------------------------------------------------------ clearance
    def clearance(self, buffer_of, ground_clearance_m: float, ground: bool = True
                  ) -> np.ndarray:
        """Lowest safe altitude per cell (nx, ny): max over labels of dilated heights + buffer.

        ``buffer_of(label) -> m`` gives each label's buffer; ground labels use
        ``ground_clearance_m`` (unless the mission lists them explicitly, which ``buffer_of``
        reports as a non-None override via ``buffer_of.explicit``). ``ground=False`` leaves
        the ground labels out: obstacles only (the take-off column over home is checked so),
        and the paved `other` of :attr:`takeoff_ground` with them.
        Unknown cells are columns of unlimited height that keep the largest buffer
        (``buffer_of.largest`` if given, else the largest over the labels present and the
        ground clearance): any class could stand there.
        Cells outside the proxy's extent get +inf: unknown is not free; so do the cells within
        ``buffer_of.survey_edge`` (m, if given) of its edge (:meth:`near_survey_edge`).
        """
        out = np.full(self.shape, -np.inf)
        by_buffer: dict[float, np.ndarray] = {}
        explicit = getattr(buffer_of, "explicit", set())
        largest = getattr(buffer_of, "largest", None)
        if largest is None:
            largest = max([ground_clearance_m, *(float(buffer_of(l)) for l in self.label_z)])
        for l, z in self.label_z.items():
            if not ground and l in GROUND_LABELS:
                continue
            if not ground and l == L.OTHER and self.other_standing_z is not None:
                z = self.other_standing_z          # paved `other` is take-off ground
            b = (ground_clearance_m if (l in GROUND_LABELS and l not in explicit)
                 else float(buffer_of(l)))
            cur = by_buffer.get(b)
            by_buffer[b] = z if cur is None else np.maximum(cur, z)
        for b, z in by_buffer.items():
            out = np.maximum(out, dilate_half_ball(z, b, self.cell_m))
        if self.unknown is not None:
            hole = self.unknown & self.mapped
            if hole.any():
                out[ndimage.binary_dilation(hole, structure=_gap_disc(largest, self.cell_m))] = np.inf
        out[~self.mapped] = np.inf          # beyond the map nothing is known to be free
        edge = getattr(buffer_of, "survey_edge", None)
        if edge is not None:
            out[self.near_survey_edge(edge)] = np.inf
        return out

    def near_survey_edge(self, edge_m: float) -> np.ndarray:
        """(nx, ny) bool: cells whose square comes closer than ``edge_m`` to the outside of the
        surveyed area (the proxy's extent; cells reaching beyond it included). Beyond the
        survey nothing is known: a point anywhere in such a cell may be within ``edge_m`` of
        whatever stands there."""
        if self.survey_lo is None:
            return ~self.mapped
        c = self.cell_m
        x0 = self.x0 + np.arange(self.shape[0]) * c
        y0 = self.y0 + np.arange(self.shape[1]) * c
        dx = np.minimum(x0 - self.survey_lo[0], self.survey_hi[0] - (x0 + c))
        dy = np.minimum(y0 - self.survey_lo[1], self.survey_hi[1] - (y0 + c))
        return np.minimum(dx[:, None], dy[None, :]) < edge_m - 1e-9

    def clearance_at(self, clearance: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """Clearance altitude under each xy; +inf outside the raster (unknown airspace)."""
        i, j, inside = self.cell_index(xy)
        return np.where(inside, clearance[i, j], np.inf)

    # ------------------------------------------------------------------ legs
    def sample_segments(self, a: np.ndarray, b: np.ndarray, step_m: float = LEG_STEP_M
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Points every ``step_m`` along segments a[k] -> b[k] (both ends included).

        Returns points (m, 3) and segment index (m,)."""
        a, b = np.atleast_2d(a).astype(float), np.atleast_2d(b).astype(float)
        length = np.linalg.norm(b - a, axis=1)
        n = np.maximum(2, np.ceil(length / step_m).astype(np.int64) + 1)
        seg = np.repeat(np.arange(len(a)), n)
        start = np.repeat(np.cumsum(n) - n, n)
        t = (np.arange(n.sum()) - start) / np.repeat(n - 1, n)
        pts = a[seg] + (b - a)[seg] * t[:, None]
        return pts, seg

    def segments_clear(self, clearance: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(k,) bool: every sample of segment k is above the clearance surface."""
        pts, seg = self.sample_segments(a, b)
        ok = pts[:, 2] > self.clearance_at(clearance, pts[:, :2])
        bad = np.zeros(len(np.atleast_2d(a)), bool)
        np.logical_or.at(bad, seg, ~ok)
        return ~bad

    def over(self, label: int) -> np.ndarray:
        """(nx, ny) bool: cells a vehicle flying there is above ``label`` — the top label or,
        for ground labels, what lies beneath a car or a crown; a label covers its subtypes."""
        out = np.zeros(self.shape, bool)
        for lab in (self.top_label, self.under_label):
            base = L.base_label(lab.ravel()).reshape(self.shape)
            out |= (lab == label) | (base == label)
        return out

    def restricted_area(self, label: int, margin_m: float = RESTRICTED_MARGIN_M) -> np.ndarray:
        """(nx, ny) bool: the cells counted as above a restricted ``label`` — :meth:`over`
        grown by ``margin_m`` (:data:`planning.tolerances.RESTRICTED_MARGIN_M`: GNSS error
        plus the proxy's label-border uncertainty), measured between cells like the
        prohibited margin, so every point within ``margin_m`` of the label counts."""
        return grow_cells(self.over(label), margin_m, self.cell_m)

    def label_lengths(self, a: np.ndarray, b: np.ndarray, labels_of_interest,
                      margin_m: float = RESTRICTED_MARGIN_M) -> np.ndarray:
        """(k, len(labels)) metres of each segment a[k] -> b[k] flown above each label.

        The one accounting of "metres above a label" (w_sem of the camera graph, the
        restricted limits in the orienteering and in ``check_safety``, plan metrics, zones,
        report, imported plans): the **3D** length of the segment's pieces over
        :meth:`restricted_area`. The paper's w_sem is the length of an edge above the class;
        a vertical climb over a street lies wholly above it, so it counts in full (the
        horizontal ground track alone under-counted climbs and slanted legs)."""
        masks = [self.restricted_area(l, margin_m) for l in labels_of_interest]
        return self.mask_lengths(a, b, masks)

    def mask_lengths(self, a: np.ndarray, b: np.ndarray, masks) -> np.ndarray:
        """(k, len(masks)) 3D metres of each segment over each (nx, ny) bool cell mask.

        Segments are sampled every :data:`LEG_STEP_M`; a piece between two consecutive
        samples counts in full when either end lies in a masked cell (so a leg that only
        touches the area counts at least one piece: the conservative side). Samples outside
        the raster count for no mask. Each segment is sampled from its lexicographically
        smaller end, so a graph edge and the leg that flies it backwards get the same figure
        to the last bit (the orienteering's sums then equal ``check_safety``'s)."""
        a, b = np.atleast_2d(a).astype(float), np.atleast_2d(b).astype(float)
        out = np.zeros((len(a), len(masks)))
        if len(a) == 0 or len(masks) == 0:
            return out
        swap = ((a[:, 0] > b[:, 0])
                | ((a[:, 0] == b[:, 0]) & ((a[:, 1] > b[:, 1])
                                           | ((a[:, 1] == b[:, 1]) & (a[:, 2] > b[:, 2])))))
        a, b = np.where(swap[:, None], b, a), np.where(swap[:, None], a, b)
        pts, seg = self.sample_segments(a, b)
        i, j, inside = self.cell_index(pts[:, :2])
        n = np.bincount(seg, minlength=len(a))                 # samples per segment, >= 2
        piece = np.linalg.norm(b - a, axis=1) / (n - 1)
        same = seg[:-1] == seg[1:]
        w = np.where(same, piece[seg[:-1]], 0.0)
        for c, mask in enumerate(masks):
            s = np.asarray(mask, bool)[i, j] & inside
            out[:, c] = np.bincount(seg[:-1], weights=w * (s[:-1] | s[1:]), minlength=len(a))
        return out

    # ------------------------------------------------------------------ mesh
    def skyline_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Closed-column mesh of the height raster: top quads plus vertical walls.

        Returns vertices (n, 3) float32 and triangles (m, 3) uint32 for open3d ray casting."""
        nx, ny = self.shape
        c, z = self.cell_m, self.top_z
        floor = min(self.ground_z, float(np.min(z))) - 1.0
        xs = self.x0 + np.arange(nx + 1) * c
        ys = self.y0 + np.arange(ny + 1) * c
        verts, tris = [], []
        count = 0

        def quads(p0, p1, p2, p3):
            nonlocal count
            k = len(p0)
            v = np.stack([p0, p1, p2, p3], axis=1).reshape(-1, 3)
            base = count + 4 * np.arange(k)[:, None]
            t = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]])
            verts.append(v)
            tris.append(t)
            count += 4 * k

        ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
        ii, jj, zz = ii.ravel(), jj.ravel(), z.ravel()
        quads(np.stack([xs[ii], ys[jj], zz], 1), np.stack([xs[ii + 1], ys[jj], zz], 1),
              np.stack([xs[ii + 1], ys[jj + 1], zz], 1), np.stack([xs[ii], ys[jj + 1], zz], 1))
        # Walls between x-neighbours (shared edge at x = xs[i+1]), including the outer border.
        zpad = np.pad(z, 1, constant_values=floor)
        for axis in (0, 1):
            a = zpad[:-1, 1:-1] if axis == 0 else zpad[1:-1, :-1]
            b = zpad[1:, 1:-1] if axis == 0 else zpad[1:-1, 1:]
            lo, hi = np.minimum(a, b), np.maximum(a, b)
            m = hi > lo + 1e-6
            ei, ej = np.nonzero(m)
            lo, hi = lo[m], hi[m]
            if axis == 0:   # edge at x = xs[ei], spanning y = ys[ej] .. ys[ej+1]
                x, y0, y1 = xs[ei], ys[ej], ys[ej + 1]
                quads(np.stack([x, y0, lo], 1), np.stack([x, y1, lo], 1),
                      np.stack([x, y1, hi], 1), np.stack([x, y0, hi], 1))
            else:
                y, x0, x1 = ys[ej], xs[ei], xs[ei + 1]
                quads(np.stack([x0, y, lo], 1), np.stack([x1, y, lo], 1),
                      np.stack([x1, y, hi], 1), np.stack([x0, y, hi], 1))
        return (np.concatenate(verts).astype(np.float32),
                np.concatenate(tris).astype(np.uint32))


def local_ground_z(points_enu: np.ndarray, cell_m: float = RASTER_CELL_M,
                   median_m: float = 0.0) -> np.ndarray:
    """(n,) the local ground under each point: the lowest point within
    :data:`GROUND_WINDOW_M` (a square window on a ``cell_m`` raster of the points' lowest z).
    ``median_m`` > 0: the lowest of the medians of that raster over squares of that side (a
    cell without points counts as high, so a median of mostly empty cells is none), so
    isolated low outliers do not set the ground (the take-off test,
    :data:`TAKEOFF_GROUND_MEDIAN_M`).

    Wider than a tree crown or a house, so the ground around them is in the window. Limit: the
    middle of a roof wider than 2 · GROUND_WINDOW_M is its own ground."""
    p = np.asarray(points_enu, float).reshape(-1, 3)
    if len(p) == 0:
        return np.zeros(0)
    lo = p[:, :2].min(axis=0)
    ij = np.floor((p[:, :2] - lo) / cell_m).astype(np.int64)
    nx, ny = ij.max(axis=0) + 1
    flat = ij[:, 0] * ny + ij[:, 1]
    low = np.full(nx * ny, np.inf)
    np.minimum.at(low, flat, p[:, 2])
    if median_m > 0:
        k = max(1, int(round(median_m / cell_m)))
        low = ndimage.median_filter(low.reshape(nx, ny), size=k, mode="nearest").ravel()
    w = max(1, int(round(GROUND_WINDOW_M / cell_m)))
    # Empty cells (+inf) never win a minimum; the window always holds the point's own cell.
    return ndimage.minimum_filter(low.reshape(nx, ny), size=(2 * w + 1, 2 * w + 1),
                                  mode="nearest").ravel()[flat]


def raised_above_ground(points_enu: np.ndarray, cell_m: float = RASTER_CELL_M) -> np.ndarray:
    """(n,) bool: the point stands more than :data:`GROUND_LABEL_MAX_RISE_M` above its
    :func:`local_ground_z` -- no lawn, street or water does, whatever the photos called it."""
    p = np.asarray(points_enu, float).reshape(-1, 3)
    return p[:, 2] > local_ground_z(p, cell_m) + GROUND_LABEL_MAX_RISE_M


def dilate_half_ball(z: np.ndarray, radius_m: float, cell_m: float) -> np.ndarray:
    """max over the disc |d| <= r of z(x + d) + sqrt(r² - |d|²): lowest altitude r away.

    Cells are columns as high as their highest point; the offset between two cells is the
    smallest distance between their squares, so the buffer holds for points anywhere in them.
    """
    # Distances between cells, not centres: the smallest distance between any point of the
    # obstacle's cell and any point of the query cell. Both may lie anywhere in their cells,
    # so this is the only bound that guarantees the buffer.
    k = int(np.ceil(radius_m / cell_m)) + 1
    d = np.arange(-k, k + 1) * cell_m
    dx, dy = np.meshgrid(d, d, indexing="ij")
    dist = np.hypot(np.maximum(np.abs(dx) - cell_m, 0.0), np.maximum(np.abs(dy) - cell_m, 0.0))
    inside = dist <= radius_m
    structure = np.where(inside, np.sqrt(np.clip(radius_m**2 - dist**2, 0, None)), -np.inf)
    finite = np.isfinite(z)
    if not finite.any():
        return np.full(z.shape, -np.inf)
    zz = np.where(finite, z, -1e9)
    out = ndimage.grey_dilation(zz, footprint=inside, structure=np.where(inside, structure, 0.0),
                                mode="constant", cval=-1e9)
    out[out < -1e8] = -np.inf
    return out


def grow_cells(mask: np.ndarray, margin_m: float, cell_m: float) -> np.ndarray:
    """(nx, ny) bool: cells whose square comes within ``margin_m`` of a ``mask`` cell's square.

    Distances between squares, not centres (as for the buffers): a point anywhere in a
    returned cell may lie within the margin of the mask, and every point within the margin of
    it lies in a returned cell. ``margin_m <= 0`` returns the mask itself."""
    mask = np.asarray(mask, bool)
    if margin_m <= 0 or not mask.any():
        return mask.copy()
    return ndimage.binary_dilation(mask, structure=_gap_disc(margin_m, cell_m))


def _disc(radius_m: float, cell_m: float) -> np.ndarray:
    """Footprint of the cells whose centres lie within ``radius_m`` of the middle one."""
    k = int(np.floor(radius_m / cell_m + 1e-9))
    d = np.arange(-k, k + 1) * cell_m
    return np.hypot(*np.meshgrid(d, d, indexing="ij")) <= radius_m + 1e-9


def _gap_disc(radius_m: float, cell_m: float) -> np.ndarray:
    """Footprint of the cells whose squares come within ``radius_m`` of the middle one's
    (the cell-gap distance of :func:`dilate_half_ball`)."""
    k = int(np.ceil(radius_m / cell_m)) + 1
    d = np.arange(-k, k + 1) * cell_m
    dx, dy = np.meshgrid(d, d, indexing="ij")
    return np.hypot(np.maximum(np.abs(dx) - cell_m, 0.0),
                    np.maximum(np.abs(dy) - cell_m, 0.0)) <= radius_m


def _grey_max(z: np.ndarray, footprint: np.ndarray) -> np.ndarray:
    """Maximum of ``z`` over ``footprint`` around each cell; -inf stays -inf where nothing."""
    zz = np.where(np.isfinite(z), z, -1e9)
    out = ndimage.maximum_filter(zz, footprint=footprint, mode="constant", cval=-1e9)
    return np.where(out < -1e8, -np.inf, out)


# ---------------------------------------------------------------------- HeightField.from_proxy
@dataclass(frozen=True, eq=False)
class _BoxPoints:
    """The proxy points inside a height field's box (k of them), each with its cell and what
    :meth:`HeightField.from_proxy` judges of it against all the proxy's points."""

    p: np.ndarray                    # (k, 3) ENU metres
    lab: np.ndarray                  # (k,) uint8 label
    flat: np.ndarray                 # (k,) int64 cell, i * ny + j
    runner_up: np.ndarray | None     # (k,) uint8 runner-up label (255: none); None: no votes
    doubt: np.ndarray                # (k,) bool, a runner-up with VOTE_DOUBT_SHARE or more
    up: np.ndarray                   # (k,) bool, raised_above_ground
    level: np.ndarray                # (k,) bool, within TAKEOFF_GROUND_RISE_M of the ground


def _box_points(proxy: ProxyModel, lo_xy: np.ndarray, nx: int, ny: int, cell_m: float
                ) -> _BoxPoints:
    """Phase 1 of :meth:`HeightField.from_proxy`: the points in the (nx, ny) box at ``lo_xy``.

    Height above the ground is judged over ALL proxy points (not only the box's): the same
    height as the label vote used (planning.semantics.voting), one function."""
    p, lab = proxy.points_enu, proxy.labels
    ij = np.floor((p[:, :2] - lo_xy) / cell_m).astype(np.int64)
    inside = (ij[:, 0] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] >= 0) & (ij[:, 1] < ny)
    p, lab, ij = p[inside], lab[inside], ij[inside]
    up = raised_above_ground(proxy.points_enu)[inside]
    ru = proxy.runner_up[inside] if proxy.runner_up is not None else None
    doubt = (np.zeros(len(p), bool) if ru is None else
             (proxy.runner_up_support[inside] >= VOTE_DOUBT_SHARE) & (ru != 255))
    level = p[:, 2] <= (local_ground_z(proxy.points_enu, cell_m, TAKEOFF_GROUND_MEDIAN_M)
                        [inside] + TAKEOFF_GROUND_RISE_M)
    return _BoxPoints(p, lab, ij[:, 0] * ny + ij[:, 1], ru, doubt, up, level)


def _rasterise(pts: _BoxPoints, nx: int, ny: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phase 2: (nx, ny) highest z per cell (-inf where none), the label of that highest
    point (0 where none), and observed (bool)."""
    top = np.full(nx * ny, -np.inf)
    np.maximum.at(top, pts.flat, pts.p[:, 2])
    # Label of the highest point per cell: sort by z, last write wins.
    order = np.argsort(pts.p[:, 2], kind="stable")
    top_lab = np.zeros(nx * ny, np.uint8)
    top_lab[pts.flat[order]] = pts.lab[order]
    return top.reshape(nx, ny), top_lab.reshape(nx, ny), np.isfinite(top).reshape(nx, ny)


def _takeoff_points(pts: _BoxPoints, nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """Phase 3 (take-off, tolerances.TAKEOFF_GROUND_RISE_M): (k,) bool paved points — `other`
    level with the local ground, no runner-up obstacle class doubting it — and (nx, ny) bool
    cells holding a point that is not take-off ground (neither a level ground label nor
    paved)."""
    obstacle_doubt = (pts.doubt & ~np.isin(pts.runner_up, [*GROUND_LABELS, L.OTHER])
                      if pts.runner_up is not None else np.zeros(len(pts.p), bool))
    paved = (pts.lab == L.OTHER) & pts.level & ~obstacle_doubt
    not_takeoff = np.zeros(nx * ny, bool)
    np.logical_or.at(not_takeoff, pts.flat,
                     ~(pts.level & (np.isin(pts.lab, list(GROUND_LABELS)) | paved)))
    return paved, not_takeoff.reshape(nx, ny)


def _class_layers(pts: _BoxPoints, nx: int, ny: int, cell_m: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phase 3: the (cell, z, class) layers as three (m,) arrays — every point under its
    label (the first k rows, in the points' order), then the doubtful ones again under the
    class they might be (module docstring: ground labels out of place, split votes)."""
    p, lab, flat, ru = pts.p, pts.lab, pts.flat, pts.runner_up
    layer_flat, layer_z, layer_lab = [flat], [p[:, 2]], [lab.astype(np.int64)]
    # Ground doubt: a raised point the photos called ground -- by its label, or by a
    # runner-up ground label with a doubt share (the vote overruled by height keeps the
    # ground label the photos gave as runner-up). It counts as what it may be.
    ground_label = np.where(np.isin(lab, list(GROUND_LABELS)), lab, 255).astype(np.int64)
    if ru is not None:
        from_ru = (ground_label == 255) & pts.doubt & np.isin(ru, list(GROUND_LABELS))
        ground_label[from_ru] = ru[from_ru]
    raised = (ground_label != 255) & pts.up
    # ... unless it is the fringe of a roof: a height-field node just beyond a wall takes
    # the roof's height and the lawn's label (the photo shows the lawn there). Within
    # HOLE_FILL_RADIUS_M of building points at least as high (less 0.5 m) it is building.
    bld = np.full(nx * ny, -np.inf)
    b = lab == L.BUILDING
    np.maximum.at(bld, flat[b], p[b, 2])
    bld = _grey_max(bld.reshape(nx, ny), _disc(HOLE_FILL_RADIUS_M, cell_m)).ravel()
    fringe = raised & (bld[flat] >= p[:, 2] - 0.5)
    layer_flat.append(flat[fringe])
    layer_z.append(p[fringe, 2])
    layer_lab.append(np.full(int(fringe.sum()), L.BUILDING, np.int64))
    raised &= ~fringe
    for was, may_be in RAISED_GROUND_MAY_BE.items():
        m = raised & ((ground_label == was) if was is not None else
                      ~np.isin(ground_label, [k for k in RAISED_GROUND_MAY_BE
                                              if k is not None]))
        for l in may_be:
            layer_flat.append(flat[m])
            layer_z.append(p[m, 2])
            layer_lab.append(np.full(int(m.sum()), l, np.int64))
    if ru is not None:
        # Only where the surface stands up: a point on the ground is ground whatever the
        # photos called it (lawn with a crown's shadow), so its class does not move it.
        # A ground runner-up was handled above (ground doubt).
        split = pts.doubt & pts.up & ~np.isin(ru, list(GROUND_LABELS))
        layer_flat.append(flat[split])
        layer_z.append(p[split, 2])
        layer_lab.append(ru[split].astype(np.int64))
    return tuple(np.concatenate(a) for a in (layer_flat, layer_z, layer_lab))


def _label_rasters(layers: tuple[np.ndarray, np.ndarray, np.ndarray], paved: np.ndarray,
                   nx: int, ny: int) -> tuple[dict, np.ndarray]:
    """Phase 4: label -> (nx, ny) highest z of its layers (-inf where none), keys ascending;
    and the (nx, ny) highest `other` that is not ``paved`` (the take-off column's obstacle)."""
    lf, lz, ll = layers
    label_z = {}
    for l in np.unique(ll):
        m = ll == l
        z = np.full(nx * ny, -np.inf)
        np.maximum.at(z, lf[m], lz[m])
        label_z[int(l)] = z.reshape(nx, ny)
    # `other` as an obstacle of the take-off column: all but the paved points (the first
    # layer is every point under its own label; the doubt layers stand above the ground).
    standing = ll == L.OTHER
    standing[:len(paved)] &= ~paved
    other_standing = np.full(nx * ny, -np.inf)
    np.maximum.at(other_standing, lf[standing], lz[standing])
    return label_z, other_standing.reshape(nx, ny)


def _ground_level(top: np.ndarray, top_lab: np.ndarray, observed: np.ndarray) -> float:
    """Phase 4: the box's ground level (m): the median top of the observed ground-labelled
    cells, else the lowest observed top, 0 when nothing is observed."""
    if not observed.any():
        return 0.0
    gmask = np.isin(top_lab, list(GROUND_LABELS)) & observed
    return float(np.median(top[gmask])) if gmask.any() else float(np.min(top[observed]))


def _fill_holes(top: np.ndarray, top_lab: np.ndarray, observed: np.ndarray, layers: list,
                ground: float, cell_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phase 5: (top_z, top_label, unknown), each (nx, ny), with the holes (cells without a
    point) settled; ``layers`` (the (nx, ny) label rasters) and ``top`` are grown in place.

    Within HOLE_FILL_RADIUS_M of support, each class's highest support there (unknown is not
    free); farther, unknown. The nearest column's height and label are kept only for the
    occluder mesh and the label rasters. Nothing observed: all unknown, at ``ground``."""
    unknown = ~observed
    if not observed.any():
        return np.full(top.shape, ground), top_lab, unknown
    if observed.all():
        return top, top_lab, unknown
    dist, (ii, jj) = ndimage.distance_transform_edt(~observed, return_indices=True)
    fill = (~observed) & (dist * cell_m <= HOLE_FILL_RADIUS_M + 1e-9)
    unknown = (~observed) & ~fill
    # The fill grows inward from the hole's own border, one ring of cells at a time
    # (3 x 3 maximum over the cells known so far): a hole takes what surrounds IT,
    # not an object 1 m away behind observed ground (LiDAR's random one-cell gaps).
    nearest_top = top[ii, jj]
    top_lab = top_lab[ii, jj]
    known = observed.copy()
    ring = np.ones((3, 3), bool)
    while (fill & ~known).any():
        grow = fill & ~known & ndimage.binary_dilation(known, structure=ring)
        if not grow.any():
            break
        for z in (*layers, top):
            z[grow] = _grey_max(np.where(known, z, -np.inf), ring)[grow]
        known |= grow
    return np.where(fill, top, nearest_top), top_lab, unknown


def _ground_beneath(p: np.ndarray, lab: np.ndarray, flat: np.ndarray, top_lab: np.ndarray,
                    nx: int, ny: int, cell_m: float) -> np.ndarray:
    """Ground label per cell: the lowest ground-labelled point there, or, under a car or a
    tree crown that hid the ground from the nadir flight, the nearest observed ground label
    within :data:`GROUND_BENEATH_FILL_M` (a parked car stands on the street around it; a crown
    over a road overhangs it). Buildings keep 0: their footprint is not street."""
    under = np.zeros(nx * ny, np.uint8)
    g = np.isin(lab, list(GROUND_LABELS))
    order = np.argsort(-p[g, 2], kind="stable")          # lowest point written last
    under[flat[g][order]] = lab[g][order]
    under = under.reshape(nx, ny)
    has = under > 0
    hidden = ~has & np.isin(L.base_label(top_lab.ravel()).reshape(nx, ny), [L.CAR, L.TREE])
    if hidden.any() and has.any():
        dist, (ii, jj) = ndimage.distance_transform_edt(~has, return_indices=True)
        fill = hidden & (dist * cell_m <= GROUND_BENEATH_FILL_M)
        under[fill] = under[ii[fill], jj[fill]]
    return under
