"""Points as a reader returns them, before reprojection into the mission frame.

Shared by every reader of existing geodata (:mod:`.imports` for lidar and point files,
:mod:`.cityjson` for city models), so neither imports the other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DROP = 255  # internal marker: class dropped on import (noise)


@dataclass(frozen=True, eq=False)
class SourceCloud:
    """Points as read, in the source CRS: points (n, 3) float64 (x/easting or lon, y, z m);
    labels (n,) uint8 proxy ids; ground (n,) bool — part of the ground surface;
    colors (n, 3) uint8 | None; normals (n, 3) float64 | None (source axes, metres)."""

    points: np.ndarray
    labels: np.ndarray
    ground: np.ndarray
    colors: np.ndarray | None = None
    normals: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, mask: np.ndarray) -> SourceCloud:
        """The points where ``mask`` ((n,) bool or indices), every per-point array with them."""
        pick = lambda a: None if a is None else a[mask]
        return SourceCloud(self.points[mask], self.labels[mask], self.ground[mask],
                           pick(self.colors), pick(self.normals))
