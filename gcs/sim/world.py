"""The simulated world's extent, read from its ground-truth mesh's header.

A synthetic world ends at its scene's extent (photos beyond it would show only sky), so the
exploration survey over it is clipped there (:func:`planning.plan.exploration.default_area`):
``gcs explore-plan``, ``gcs app``'s exploration panel and its map before any proxy exists all
ask :func:`scene_extent`. :meth:`simworld.synthetic.SyntheticScene.to_ply` writes the extent
into the PLY header's comments (``extent_min x y z``, ``extent_max x y z``), so only the header
is read, not the mesh (the Delft-sized ground truth is tens of MB). A mesh whose header lacks
them, or that the header check below does not accept, is loaded whole as before
(:meth:`~simworld.synthetic.SyntheticScene.from_ply`: the extent of its vertices, or its
message naming what is wrong with the file).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from planning.config import Mission

# The header of a scene PLY is a few hundred bytes; a file with no end_header this early is not
# one of ours (it is loaded whole, and from_ply names what is wrong with it).
HEADER_MAX_BYTES = 1 << 16

Extent = tuple[np.ndarray, np.ndarray]


def scene_extent(mission: Mission, *, missing_ok: bool = False) -> Extent | None:
    """(extent_min, extent_max), each (3,) float ENU metres, of the mission's ``[scene]
    ground_truth`` mesh; None when the mission names none (a real site: the world does not
    end). A named file that does not exist raises InputError ("ground-truth mesh not found"),
    unless ``missing_ok`` (then None: the app's map of a site before anything is mapped)."""
    path = mission.scene.ground_truth
    if path is None or (missing_ok and not Path(path).exists()):
        return None
    extent = _header_extent(Path(path))
    if extent is not None:
        return extent
    from simworld.synthetic import SyntheticScene

    scene = SyntheticScene.from_ply(path)
    return scene.extent_min, scene.extent_max


def _header_extent(path: Path) -> Extent | None:
    """The extent in the header of a scene mesh PLY, or None where the header does not give it
    or is not a mesh's that :meth:`SyntheticScene.from_ply` would read (vertex x, y, z; face
    vertex_indices and label)."""
    try:
        with open(path, "rb") as f:
            head = f.read(HEADER_MAX_BYTES)
    except OSError:
        return None
    end = head.find(b"\nend_header")
    if not head.startswith(b"ply") or end < 0:
        return None
    comments: dict[str, str] = {}
    props: dict[str, set[str]] = {}
    element = None
    for raw in head[:end].decode("ascii", errors="replace").splitlines()[1:]:
        keyword, _, rest = raw.strip().partition(" ")
        if keyword == "comment" and element is None:   # file comments (plyfile's rule)
            key, _, value = rest.partition(" ")
            comments[key] = value
        elif keyword == "element":
            element = rest.split()[0] if rest.split() else ""
            props.setdefault(element, set())
        elif keyword == "property" and element is not None and rest.split():
            props[element].add(rest.split()[-1])
    if not ({"x", "y", "z"} <= props.get("vertex", set())
            and {"vertex_indices", "label"} <= props.get("face", set())):
        return None
    try:
        lo, hi = (np.array([float(v) for v in comments[k].split()])
                  for k in ("extent_min", "extent_max"))
    except (KeyError, ValueError):
        return None
    return (lo, hi) if lo.shape == hi.shape == (3,) else None
