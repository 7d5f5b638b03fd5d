"""The proxy model: a labelled point cloud of the site in local ENU (a contract).

PLY, vertex properties ``x y z`` (float, metres, ENU relative to the mission origin),
``label`` (uint8, ids in :mod:`planning.labels`), optional ``red green blue`` (uint8) and
``nx ny nz`` (float), optional ``runner_up`` (uint8, the label with the second most votes,
255 = none) with ``runner_up_support`` (float, its share of the votes): written by `gcs proxy`
so the planner keeps the larger buffer where the segmentation was in doubt (issue 16). Other
extra vertex properties are kept when read and ignored (e.g. ``views`` from the SfM proxy). Files are written binary little-endian, to a temp file then renamed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from plyfile import PlyData, PlyElement

from .. import labels as L
from ..errors import InputError
from ..io_util import atomic_path


ALLOWED_LABELS = ("0-6 (other, building, street, low_vegetation, tree, car, water) and 16-19 "
                  "(street_major, street_side, parking, footway)")


def check_labels(labels: np.ndarray, src: str, key: str = "label") -> np.ndarray:
    """``labels`` as uint8 ids, or InputError naming the file, the value and the allowed ids.

    An id outside :data:`planning.labels.NAMES` is refused rather than guessed: its points
    would get the default safety buffer and no airspace rule could name them, silently (a
    label column from another tool's class scheme, e.g. ASPRS codes, is the usual cause)."""
    lab = np.asarray(labels)
    if lab.size and lab.dtype.kind == "f":
        bad = ~np.isfinite(lab) | (lab != np.round(lab))
        if bad.any():
            i = int(np.argmax(bad))
            raise InputError(f"vertex {i} has label {lab[i]!r}; labels are integer ids "
                             f"{ALLOWED_LABELS}", source=src, key=key)
    if lab.size and lab.dtype.kind not in "biuf":
        raise InputError(f"label column of type {lab.dtype} is not integer ids", source=src,
                         key=key)
    known = np.isin(lab, np.fromiter(L.NAMES, dtype=np.int64))
    if not known.all():
        values, counts = np.unique(lab[~known], return_counts=True)
        shown = ", ".join(f"{v:g} ({c} points)" for v, c in zip(values[:5], counts[:5]))
        raise InputError(f"label value(s) {shown} not a documented id; allowed: "
                         f"{ALLOWED_LABELS} (README 'Proxy model')", source=src, key=key)
    return lab.astype(np.uint8)


# A proxy lives in the mission's local ENU frame: a site of a few hundred metres. A point farther
# than this from the origin is a unit or CRS slip (e.g. RD / UTM coordinates written as ENU).
MAX_EXTENT_M = 100_000.0


@dataclass(frozen=True, eq=False)
class ProxyModel:
    """points_enu (n, 3) float64 m; labels (n,) uint8; colors (n, 3) uint8 | None;
    normals (n, 3) float | None; runner_up (n,) uint8 | None (255 = none) and
    runner_up_support (n,) float | None: the label doubt of the vote (both or neither)."""

    points_enu: np.ndarray
    labels: np.ndarray
    colors: np.ndarray | None = None
    normals: np.ndarray | None = None
    runner_up: np.ndarray | None = None
    runner_up_support: np.ndarray | None = None

    def __post_init__(self):
        p = np.asarray(self.points_enu, dtype=np.float64).reshape(-1, 3)
        object.__setattr__(self, "points_enu", p)
        object.__setattr__(self, "labels", np.asarray(self.labels, dtype=np.uint8).reshape(-1))
        if len(self.labels) != len(p):
            raise ValueError("labels and points differ in length")
        for name in ("colors", "normals"):
            v = getattr(self, name)
            if v is not None:
                v = np.asarray(v, dtype=np.uint8 if name == "colors" else np.float64).reshape(-1, 3)
                if len(v) != len(p):
                    raise ValueError(f"{name} and points differ in length")
                object.__setattr__(self, name, v)
        if (self.runner_up is None) != (self.runner_up_support is None):
            raise ValueError("runner_up and runner_up_support go together")
        if self.runner_up is not None:
            ru = np.asarray(self.runner_up, dtype=np.uint8).reshape(-1)
            rs = np.asarray(self.runner_up_support, dtype=np.float64).reshape(-1)
            if len(ru) != len(p) or len(rs) != len(p):
                raise ValueError("runner_up and points differ in length")
            object.__setattr__(self, "runner_up", ru)
            object.__setattr__(self, "runner_up_support", rs)

    def __len__(self) -> int:
        return len(self.points_enu)

    def subset(self, mask: np.ndarray) -> "ProxyModel":
        """The proxy's points where ``mask`` ((n,) bool or indices), every per-point array with
        them."""
        pick = lambda v: None if v is None else v[mask]
        return ProxyModel(self.points_enu[mask], self.labels[mask], pick(self.colors),
                          pick(self.normals), pick(self.runner_up),
                          pick(self.runner_up_support))

    # ------------------------------------------------------------------ I/O
    @classmethod
    def from_ply(cls, path: str | Path) -> "ProxyModel":
        """Read and validate a proxy PLY; a malformed file raises InputError naming it."""
        src = str(path)
        try:
            if Path(path).is_file() and Path(path).stat().st_size == 0:
                raise InputError("empty file (0 bytes); expected a proxy PLY", source=src)
            ply = PlyData.read(str(path))
        except FileNotFoundError:
            raise InputError("proxy file not found", source=src) from None
        except InputError:
            raise
        except Exception as e:  # plyfile raises several types for a corrupt file
            raise InputError(f"not a readable PLY file ({e})", source=src) from None
        if "vertex" not in [el.name for el in ply.elements]:
            raise InputError("no 'vertex' element", source=src)
        v = ply["vertex"].data
        names = v.dtype.names or ()
        missing = [k for k in ("x", "y", "z", "label") if k not in names]
        if missing:
            raise InputError(f"vertex properties missing: {', '.join(missing)} "
                             "(required: x y z label)", source=src)
        if len(v) == 0:
            raise InputError("the proxy has no points", source=src)
        pts = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)
        if not np.isfinite(pts).all():
            bad = int(np.argwhere(~np.isfinite(pts).all(axis=1))[0, 0])
            raise InputError(f"vertex {bad} has a non-finite coordinate (NaN/inf)", source=src)
        far = np.abs(pts).max(axis=1) > MAX_EXTENT_M
        if far.any():
            bad = int(np.argmax(far))
            raise InputError(f"vertex {bad} lies {np.abs(pts[bad]).max():.3g} m from the mission "
                             f"origin; allowed within {MAX_EXTENT_M:g} m (ENU metres around "
                             "the origin; a georeferenced file needs `gcs import-proxy`)",
                             source=src)
        lab = check_labels(np.asarray(v["label"]), src)
        colors = (np.stack([v["red"], v["green"], v["blue"]], axis=1).astype(np.uint8)
                  if all(k in names for k in ("red", "green", "blue")) else None)
        normals = (np.stack([v["nx"], v["ny"], v["nz"]], axis=1).astype(np.float64)
                   if all(k in names for k in ("nx", "ny", "nz")) else None)
        runner_up = runner_share = None
        if "runner_up" in names and "runner_up_support" in names:
            runner_up = np.asarray(v["runner_up"]).astype(np.uint8)
            runner_share = np.nan_to_num(np.asarray(v["runner_up_support"], np.float64))
            if runner_share.min() < 0 or runner_share.max() > 1:
                raise InputError("runner_up_support values must be 0..1", source=src)
        return cls(pts, lab.astype(np.uint8), colors, normals, runner_up, runner_share)

    def to_ply(self, path: str | Path, extra: dict[str, np.ndarray] | None = None) -> None:
        """Write binary PLY atomically. ``extra``: more per-vertex scalar properties."""
        fields = [("x", "f8"), ("y", "f8"), ("z", "f8"), ("label", "u1")]
        if self.colors is not None:
            fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        if self.normals is not None:
            fields += [("nx", "f4"), ("ny", "f4"), ("nz", "f4")]
        extra = dict(extra or {})
        if self.runner_up is not None:
            extra.setdefault("runner_up", self.runner_up.astype(np.uint8))
            extra.setdefault("runner_up_support", self.runner_up_support.astype(np.float32))
        for k, arr in extra.items():
            fields.append((k, np.asarray(arr).dtype.str.lstrip("<>|=")))
        data = np.empty(len(self), dtype=fields)
        data["x"], data["y"], data["z"] = self.points_enu.T
        data["label"] = self.labels
        if self.colors is not None:
            data["red"], data["green"], data["blue"] = self.colors.T
        if self.normals is not None:
            data["nx"], data["ny"], data["nz"] = self.normals.T
        for k, arr in extra.items():
            data[k] = arr
        with atomic_path(path) as tmp:
            PlyData([PlyElement.describe(data, "vertex")], byte_order="<").write(str(tmp))
