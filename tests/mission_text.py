"""Standalone mission TOML texts for tests that need a mission file without an embedded scene.

One site (the House's origin on a lawn in Munich, its roof seed, the paper's camera); a test
overrides only the keys it is about, so the text of the mission is written in one place.
Missions on the embedded scenes extend missions/*.toml instead (conftest.write_mission).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from numbers import Integral, Real

ORIGIN = (48.14894, 11.56793, 519.0)              # lat_deg, lon_deg, alt_m (missions/house.toml)
SEED_ENU_M = (0.0, 0.0, 11.9)                     # the House's roof ridge
PAPER_CAMERA = {"sensor_width_mm": 22.2, "sensor_height_mm": 14.6, "focal_length_mm": 30.0,
                "image_width_px": 750, "image_height_px": 500}


def _value(v) -> str:
    """One TOML value: number, string, array or inline table (numpy scalars as numbers)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, Integral):
        return str(int(v))
    if isinstance(v, Real):
        return repr(float(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    return "[" + ", ".join(_value(x) for x in v) + "]"


def mission_toml(*, proxy: str = "proxy.ply", origin: tuple[float, float, float] = ORIGIN,
                 seed_enu_m: tuple[float, float, float] = SEED_ENU_M,
                 **sections: Mapping) -> str:
    """Mission text: [scene] (``proxy`` at ``origin`` = lat, lon, alt), [target] at
    ``seed_enu_m``, the paper's [camera]; ``section={key: value}`` adds or overrides keys of
    that section (``camera={"image_width_px": 150}``, ``vehicle={"max_altitude_m": 60.0}``)."""
    lat, lon, alt = origin
    tables: dict[str, dict] = {
        "scene": {"proxy": proxy, "origin_lat_deg": lat, "origin_lon_deg": lon,
                  "origin_alt_m": alt},
        "target": {"seed_enu_m": seed_enu_m},
        "camera": dict(PAPER_CAMERA),
    }
    for name, keys in sections.items():
        tables.setdefault(name, {}).update(keys)
    return "\n".join(f"[{name}]\n" + "".join(f"{k} = {_value(v)}\n" for k, v in keys.items())
                     for name, keys in tables.items())
