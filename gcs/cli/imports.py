"""`gcs import-proxy` and `gcs osm-overlay`: labelled proxy PLYs from lidar, point files, city
models, road polygons and OpenStreetMap (paper §3.2; docs/semantics.md).

Both commands read everything, build the proxy in memory and write the PLY atomically at the
end: a bad input stops them with one line naming the file and nothing is written. The import
itself is :func:`gcs.workflow.import_proxy` (``gcs plan`` runs the same for a mission's
``[scene.import]``).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from planning.errors import InputError, PlanningError

from .output import console, fail

# numpy, pyproj, shapely, laspy and osmium are imported where they are used, so that `gcs`
# starts (and rejects a bad command line) without them.
if TYPE_CHECKING:
    import numpy as np

    from planning.geodesy import LocalFrame
    from planning.proxy.model import ProxyModel


def _frame(mission_path: Path) -> LocalFrame:
    from planning.config import load_mission

    return load_mission(mission_path).frame


def _class_map(spec: str | None) -> dict[int, int]:
    """"1=tree,26=other,7=drop" -> {1: 4, 26: 0, 7: 255}."""
    from planning import labels as L

    out: dict[int, int] = {}
    for item in (spec or "").split(","):
        if not item.strip():
            continue
        k, sep, v = item.partition("=")
        if not sep or not k.strip().isdigit() or not 0 <= int(k) <= 255:
            raise InputError(f"{item!r} is not CLASS=LABEL (ASPRS class 0..255 = label name or "
                             "'drop')", source="--class-map")
        if v.strip().lower() == "drop":
            out[int(k)] = 255
            continue
        try:
            out[int(k)] = L.parse(v)
        except KeyError as e:
            raise InputError(str(e.args[0]), source="--class-map") from None
    return out


def _box(spec: str | None) -> tuple[float, float, float, float] | None:
    if spec is None:
        return None
    try:
        x0, y0, x1, y1 = (float(v) for v in spec.split(","))
    except ValueError:
        raise InputError(f"{spec!r} is not XMIN,YMIN,XMAX,YMAX (ENU metres)",
                         source="--box") from None
    if not (x0 < x1 and y0 < y1):
        raise InputError("XMIN must be below XMAX and YMIN below YMAX", source="--box")
    return (x0, y0, x1, y1)


def _extra_properties(path: Path, n: int) -> dict[str, np.ndarray]:
    """Per-vertex scalar properties of a proxy PLY beyond the contract (e.g. ``views`` of the
    SfM proxy), so that an overlay keeps them."""
    import numpy as np
    from plyfile import PlyData

    v = PlyData.read(str(path))["vertex"].data
    known = {"x", "y", "z", "label", "red", "green", "blue", "nx", "ny", "nz"}
    return {k: np.asarray(v[k]) for k in v.dtype.names
            if k not in known and v.dtype[k].shape == () and len(v) == n}


def _summary(proxy: ProxyModel) -> str:
    import numpy as np

    from planning import labels as L

    ids, counts = np.unique(proxy.labels, return_counts=True)
    return ", ".join(f"{L.name_of(i)} {c}" for i, c in zip(ids, counts))


def import_proxy_cmd(
    files: list[Path] = typer.Argument(..., help="LAS/LAZ, PLY or XYZ with labels, "
                                       "CityJSON (.city.json) or CityJSONSeq (.city.jsonl)"),
    epsg: str = typer.Option(..., "--epsg", help="CRS of FILES, e.g. 28992 (RD New)"),
    mission: Path = typer.Option(..., "--mission", help="mission TOML (origin = ENU frame)"),
    out: Path = typer.Option(..., "--out", help="proxy PLY to write"),
    radius: float = typer.Option(150.0, "--radius", help="keep points within R m of the "
                                 "origin"),
    box: str | None = typer.Option(None, "--box", help="XMIN,YMIN,XMAX,YMAX in ENU m "
                                      "(instead of --radius)"),
    voxel: float = typer.Option(0.5, "--voxel", help="thin to one point per voxel (m); 0 "
                                "keeps all"),
    spacing: float = typer.Option(0.5, "--spacing", help="CityJSON surface sample spacing "
                                  "(m)"),
    class_map: str | None = typer.Option(None, "--class-map", help="override ASPRS "
                                            "classes, e.g. '1=tree,26=other,7=drop'"),
    tall_tree: float | None = typer.Option(None, "--tall-unclassified-as-tree",
                                              help="unclassified (1) points more than M m "
                                              "above ground become tree (AHN3)"),
    roads_file: Path | None = typer.Option(None, "--roads", help="road polygons: .gpkg, "
                                              ".sqlite (SpatiaLite), .geojson"),
    roads_attr: str = typer.Option("function", "--roads-attr", help="attribute with the "
                                   "road type"),
    roads_epsg: int | None = typer.Option(None, "--roads-epsg", help="CRS of --roads "
                                             "when the file does not state it"),
    roads_map: Path | None = typer.Option(None, "--roads-map", help="TOML value = label "
                                             "(replaces the default mapping)"),
    osm_file: Path | None = typer.Option(None, "--osm", help=".osm / .osm.pbf overlay"),
    osm_map: Path | None = typer.Option(None, "--osm-map", help="TOML [highway] / "
                                           "[width_m] mapping"),
) -> None:
    """Import an existing point cloud / city model as a labelled proxy PLY."""
    import numpy as np

    from planning.proxy.imports import Crop

    from ..workflow import import_proxy

    try:
        for name, v, lo in (("--radius", radius, 0.0), ("--spacing", spacing, 0.0),
                            ("--voxel", voxel, None), ("--tall-unclassified-as-tree",
                                                       tall_tree, None)):
            if v is not None and not (np.isfinite(v) and (v > lo if lo is not None
                                                          else v >= 0)):
                raise InputError(f"{v} out of range; allowed a finite number "
                                 f"{'> 0' if lo is not None else '>= 0'} (metres)",
                                 source=name)
        from planning.io_util import check_output_file
        check_output_file(out, inputs=[*files, mission])
        frame = _frame(mission)
        crop = Crop(radius_m=radius, box_enu_m=_box(box))
        proxy = import_proxy(list(files), epsg, frame, crop, out, voxel_m=voxel,
                             class_map=_class_map(class_map),
                             tall_unclassified_as_tree_m=tall_tree, spacing_m=spacing,
                             roads_file=roads_file, roads_attr=roads_attr,
                             roads_epsg=roads_epsg, roads_map=roads_map, osm_file=osm_file,
                             osm_map=osm_map)
    except PlanningError as e:
        raise fail(e)
    console.print(f"wrote {out}: {len(proxy)} points ({_summary(proxy)})", highlight=False)


def osm_overlay_cmd(
    proxy_file: Path = typer.Argument(..., help="labelled proxy PLY"),
    osm_file: Path = typer.Option(..., "--osm", help=".osm / .osm.pbf"),
    mission: Path = typer.Option(..., "--mission", help="mission TOML (origin = ENU frame)"),
    out: Path = typer.Option(..., "--out", help="proxy PLY to write (may be PROXY itself)"),
    osm_map: Path | None = typer.Option(None, "--osm-map", help="TOML [highway] / "
                                           "[width_m] mapping"),
    buildings: bool = typer.Option(False, "--buildings/--no-buildings",
                                   help="also label 'other' points inside OSM building "
                                   "footprints as building"),
) -> None:
    """Give street-labelled proxy points OSM road subtypes (ids 16-19)."""
    import numpy as np

    from planning.proxy.model import ProxyModel
    from planning.semantics import osm

    try:
        from planning.io_util import check_output_file
        check_output_file(out, inputs=(osm_file, mission))   # out may be PROXY itself
        frame = _frame(mission)
        proxy = ProxyModel.from_ply(proxy_file)
        mapping = osm.load_mapping(osm_map) if osm_map else osm.OsmMapping()
        reach = float(np.hypot(proxy.points_enu[:, 0], proxy.points_enu[:, 1]).max()) + 50.0
        overlay = osm.to_enu(osm.read_osm(osm_file, mapping), frame, mapping, radius_m=reach)
        if len(overlay.roads) == 0 and not overlay.buildings:
            raise InputError(f"no OSM road or building lies within {reach:.0f} m of the "
                             "mission origin: the extract covers another area",
                             source=str(osm_file))
        result = osm.apply_overlay(proxy, overlay, label_buildings=buildings)
        result.to_ply(out, extra=_extra_properties(proxy_file, len(proxy)))
    except PlanningError as e:
        raise fail(e)
    console.print(f"wrote {out}: {len(result)} points ({_summary(result)})", highlight=False)


def register(app: typer.Typer) -> None:
    """Add `gcs import-proxy`, `gcs osm-overlay` to ``app``."""
    app.command("import-proxy")(import_proxy_cmd)
    app.command("osm-overlay")(osm_overlay_cmd)
