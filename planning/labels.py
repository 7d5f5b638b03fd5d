"""Semantic label ids of the proxy model (a contract: see README "Proxy format").

Ids 0-6 are the classes of the segmentation network (paper §3.2, plus water); 16 and up are
subtypes of a base class, e.g. road classes from OpenStreetMap. Every subtype maps to its base
class for safety buffers unless the mission names the subtype explicitly.
"""

from __future__ import annotations

import numpy as np

OTHER = 0
BUILDING = 1
STREET = 2
LOW_VEGETATION = 3
TREE = 4
CAR = 5
WATER = 6

# Subtypes (16+). Road classes from OSM / road-polygon overlays.
STREET_MAJOR = 16     # motorway, trunk, primary, secondary (+ _link)
STREET_SIDE = 17      # tertiary, residential, service, living_street, unclassified, track
PARKING = 18          # amenity=parking, highway=services
FOOTWAY = 19          # footway, path, pedestrian, cycleway, steps

NAMES: dict[int, str] = {
    OTHER: "other",
    BUILDING: "building",
    STREET: "street",
    LOW_VEGETATION: "low_vegetation",
    TREE: "tree",
    CAR: "car",
    WATER: "water",
    STREET_MAJOR: "street_major",
    STREET_SIDE: "street_side",
    PARKING: "parking",
    FOOTWAY: "footway",
}
IDS: dict[str, int] = {name: i for i, name in NAMES.items()}
# Friendly aliases accepted in mission files.
ALIASES: dict[str, int] = {"lawn": LOW_VEGETATION, "high_vegetation": TREE, "vegetation": TREE,
                           "road": STREET, "major_road": STREET_MAJOR, "side_road": STREET_SIDE}

BASE: dict[int, int] = {STREET_MAJOR: STREET, STREET_SIDE: STREET, PARKING: STREET,
                        FOOTWAY: STREET}

# Display colours (RGB 0-255), after the paper's Fig. 3 palette.
COLORS: dict[int, tuple[int, int, int]] = {
    OTHER: (160, 160, 160),
    BUILDING: (200, 60, 50),
    STREET: (90, 90, 100),
    LOW_VEGETATION: (120, 200, 80),
    TREE: (20, 110, 30),
    CAR: (240, 200, 30),
    WATER: (40, 90, 200),
    STREET_MAJOR: (60, 60, 70),
    STREET_SIDE: (130, 130, 140),
    PARKING: (170, 150, 120),
    FOOTWAY: (210, 190, 160),
}


def base_label(labels: np.ndarray) -> np.ndarray:
    """Map subtypes (16+) to their base class; (n,) uint8 -> (n,) uint8."""
    labels = np.asarray(labels, dtype=np.uint8)
    out = labels.copy()
    for sub, base in BASE.items():
        out[labels == sub] = base
    return out


def parse(name: str) -> int:
    """Label name (or alias, or numeric string) -> id; raises KeyError with the allowed names."""
    key = name.strip().lower()
    if key in IDS:
        return IDS[key]
    if key in ALIASES:
        return ALIASES[key]
    if key.isdigit() and int(key) < 256:
        return int(key)
    raise KeyError(f"unknown label {name!r}; allowed: {', '.join(sorted(IDS) + sorted(ALIASES))}")


def name_of(label: int) -> str:
    """The name of a label id (``label_<id>`` for an id without one)."""
    return NAMES.get(int(label), f"label_{int(label)}")


def colors_for(labels: np.ndarray) -> np.ndarray:
    """(n,) label ids -> (n, 3) uint8 RGB display colours."""
    lut = np.tile(np.array(COLORS[OTHER], dtype=np.uint8), (256, 1))
    for i, c in COLORS.items():
        lut[i] = c
    return lut[np.asarray(labels, dtype=np.uint8)]
