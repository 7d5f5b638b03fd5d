"""The labelled proxy PLY that planning reads, from its two sources (paper §3.2):

* the exploration flight's photos (``gcs proxy``, the app's Build proxy):
  :func:`proxy_from_photos` around :func:`planning.semantics.from_photos.build_proxy`;
* an existing point cloud or city model (``gcs import-proxy``, and ``gcs plan`` on a first run
  of a mission with ``[scene.import]``): :func:`import_proxy` around
  :func:`planning.proxy.imports.import_proxy`, with the road polygon and OSM overlays
  (:func:`apply_road_overlays`; docs/semantics.md).

Everything is read and built in memory; the PLY is written atomically at the end, so a bad
input stops with PlanningError naming the file and nothing is written.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:
    import numpy as np

    from planning.config import Mission
    from planning.geodesy import LocalFrame
    from planning.proxy.imports import Crop, ImportedProxy
    from planning.proxy.model import ProxyModel
    from planning.semantics.from_photos import ProxyResult

log = logging.getLogger(__name__)

Progress = Callable[[str], None]


@dataclass(frozen=True)
class ProxyOutput:
    """A proxy written by :func:`proxy_from_photos`."""
    out: Path               # the proxy PLY
    views: Path             # its sidecar <stem>.views.npz (which photos see which point)
    mission: Mission        # the mission it was built for (frame, camera, ground truth)
    result: ProxyResult     # the proxy, its per-point views and support, and the figures

    @property
    def figures(self) -> dict:
        """Counts, registration RMS, labels and timings (:class:`ProxyResult`'s ``figures``)."""
        return self.result.figures


def proxy_from_photos(images: Path, mission_path: Path, out: Path, *,
                      labels_from_render: bool = False, cell_m: float = 0.5,
                      progress: Progress | None = None) -> ProxyOutput:
    """The exploration photos in ``images`` (JPEG with GPS EXIF) → the labelled proxy PLY
    ``out`` and ``<out stem>.views.npz``, in the frame of the mission at ``mission_path``:
    SfM, a ``cell_m`` height field, labels voted from the segmentation network (or, with
    ``labels_from_render``, from the simulator's rendered label images in IMAGES/labels/).
    Raises PlanningError before any work when the mission or an output is unusable.

    ``progress(stage)``: one line before the work, the builder's stages, "writing the proxy"."""
    from planning.config import load_mission
    from planning.io_util import check_output_file
    from planning.semantics.from_photos import build_proxy, write_proxy

    say = progress or (lambda stage: None)
    mission = load_mission(mission_path)
    check_output_file(out, inputs=(mission_path,))
    check_output_file(Path(out).with_suffix(".views.npz"))
    say("photos, structure from motion, height field, label voting")
    result = build_proxy(images, mission, labels_from_render, cell_m, progress=progress)
    say("writing the proxy")
    views = write_proxy(result, out)
    return ProxyOutput(Path(out), views, mission, result)


def proxy_from_import(mission: Mission) -> ProxyModel:
    """Build the proxy a mission's ``[scene.import]`` describes and write ``[scene] proxy``:
    the same steps as ``gcs import-proxy`` (crop, thin, classes, road overlays)."""
    from planning.errors import InputError
    from planning.proxy.imports import Crop

    spec = mission.scene.proxy_import
    if spec is None:
        raise InputError("the proxy file is missing and the mission has no [scene.import] "
                         "describing how to build it", source=str(mission.scene.proxy))
    log.warning("%s does not exist yet: building it from %s (once)", mission.scene.proxy,
                ", ".join(str(f) for f in spec.files))
    return import_proxy(list(spec.files), spec.epsg, mission.frame, Crop(radius_m=spec.radius_m),
                        mission.scene.proxy, voxel_m=spec.voxel_m, class_map={},
                        tall_unclassified_as_tree_m=spec.tall_unclassified_as_tree_m,
                        spacing_m=spec.spacing_m, roads_file=spec.roads,
                        roads_attr=spec.roads_attr, roads_epsg=spec.roads_epsg,
                        osm_file=spec.osm)


def import_proxy(files: list[Path], epsg: int | str, frame: LocalFrame, crop: Crop, out: Path, *,
                 voxel_m: float, class_map: dict[int, int],
                 tall_unclassified_as_tree_m: float | None, spacing_m: float,
                 roads_file: Path | None = None, roads_attr: str = "function",
                 roads_epsg: int | None = None, roads_map: Path | None = None,
                 osm_file: Path | None = None, osm_map: Path | None = None) -> ProxyModel:
    """LAS/LAZ, labelled PLY/XYZ or CityJSON ``files`` (CRS ``epsg``) → the labelled proxy in
    ``frame``, cropped (``crop``), thinned to ``voxel_m``, ASPRS classes remapped by
    ``class_map`` (class → label id, 255 drops), then the road overlays within the crop's
    reach; written to ``out`` (PLY, atomically) and returned."""
    import numpy as np

    from planning.proxy.imports import import_proxy as read_sources

    imp = read_sources(list(files), epsg, frame, crop, voxel_m=voxel_m, class_map=class_map,
                       tall_unclassified_as_tree_m=tall_unclassified_as_tree_m,
                       spacing_m=spacing_m)
    reach = (crop.radius_m if crop.box_enu_m is None
             else float(np.abs(crop.box_enu_m).max()) * 1.5)
    proxy = apply_road_overlays(imp, frame, roads_file=roads_file, roads_attr=roads_attr,
                                roads_epsg=roads_epsg, roads_map=roads_map, osm_file=osm_file,
                                osm_map=osm_map, radius_m=reach)
    proxy.to_ply(out)
    return proxy


def apply_road_overlays(imp: ImportedProxy, frame: LocalFrame, *, roads_file: Path | None,
                        roads_attr: str, roads_epsg: int | None, roads_map: Path | None,
                        osm_file: Path | None, osm_map: Path | None, radius_m: float,
                        eligible: np.ndarray | None = None) -> ProxyModel:
    """The imported proxy with road subtypes from road polygons (``roads_file``, its
    ``roads_attr`` mapped by ``roads_map`` or the default mapping), then from OpenStreetMap
    (``osm_file`` within ``radius_m`` + 50 m of the origin; OSM wins where both say
    something), on the ``eligible`` points (default: ground and street-like labels)."""
    from planning.proxy.model import ProxyModel
    from planning.semantics import osm, roads

    proxy = imp.proxy
    elig = (imp.ground | roads.default_eligible(proxy.labels)) if eligible is None else eligible
    if roads_file is not None:
        mapping = roads.load_mapping(roads_map) if roads_map else None
        src = roads.read_polygons(roads_file, roads_attr)
        polys = roads.polygons_to_enu(src, frame, mapping, roads_epsg, source=str(roads_file))
        proxy = ProxyModel(proxy.points_enu,
                           roads.label_points(proxy.points_enu, proxy.labels, elig, polys),
                           proxy.colors, proxy.normals)
    if osm_file is not None:
        mapping = osm.load_mapping(osm_map) if osm_map else osm.OsmMapping()
        overlay = osm.to_enu(osm.read_osm(osm_file, mapping), frame, mapping,
                             radius_m=radius_m + 50.0)
        proxy = osm.apply_overlay(proxy, overlay, eligible=elig)
    return proxy
