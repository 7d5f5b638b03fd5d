"""``python -m gcs.sim``: the simulated vehicle as its own process (argparse, no typer)."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import math
import signal
import sys
from dataclasses import replace
from pathlib import Path

from planning.errors import PlanningError
from planning.plan_file import read_plan

from . import vehicle as V
from .server import SimConfig, run_simulator


def config_from_plan(plan_dir: Path, cfg: SimConfig) -> SimConfig:
    """Home, scene frame, camera and ground-truth scene of a plan directory."""
    plan = read_plan(plan_dir)
    fr = plan.frame
    cfg = replace(cfg, home=plan.home_geodetic,
                  scene_origin=(fr.origin_lat_deg, fr.origin_lon_deg, fr.origin_alt_m))
    if plan.camera is not None:
        cfg = replace(cfg, camera=plan.camera)
    if cfg.scene is None and plan.mission_file:
        with contextlib.suppress(PlanningError):      # no mission there: a scene-less vehicle
            from planning.config import load_mission
            gt = load_mission(plan.mission_file).scene.ground_truth
            if gt is not None and Path(gt).exists():
                cfg = replace(cfg, scene=str(gt))
    return cfg


def _home(spec: str) -> tuple[float, float, float]:
    from planning.errors import InputError
    try:
        lat, lon, alt = (float(v) for v in spec.split(","))
    except ValueError:
        raise InputError(f"{spec!r} is not LAT,LON,ALT_AMSL (three numbers, degrees and metres)",
                         source="--home") from None
    if not (math.isfinite(alt) and -90 <= lat <= 90 and -180 <= lon <= 180):
        raise InputError(f"{spec!r} out of range; allowed latitude -90..90, longitude "
                         "-180..180, a finite altitude", source="--home")
    return lat, lon, alt


def _check_args(a) -> None:
    """Refuse bad options before the simulator starts (one line naming the option)."""
    from planning.errors import InputError

    from ..link import check_url
    check_url(a.connect)
    for name, v, lo, hi in (("--speed-factor", a.speed_factor, 0.0, 1000.0),
                            ("--photo-scale", a.photo_scale, 0.0, 8.0),
                            ("--telemetry-hz", a.telemetry_hz, 0.0, 1000.0),
                            ("--battery-endurance", a.battery_endurance, 0.0, 1e6)):
        if not (math.isfinite(v) and lo < v <= hi):
            raise InputError(f"{v} out of range; allowed > {lo:g} and <= {hi:g}", source=name)
    for name, v in (("--gps-lost-after", a.gps_lost_after), ("--gps-lost-for", a.gps_lost_for),
                    ("--mode-change-after", a.mode_change_after)):
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise InputError(f"{v} out of range; allowed >= 0 s", source=name)
    if not (math.isfinite(a.battery_min_pct) and 0 <= a.battery_min_pct < 100):
        raise InputError(f"{a.battery_min_pct} out of range; allowed 0 <= % < 100",
                         source="--battery-min-pct")
    if a.camera_drop_every < 0:
        raise InputError(f"{a.camera_drop_every} out of range; allowed >= 0 (0: no fault)",
                         source="--camera-drop-every")
    if a.max_items < 1:
        raise InputError(f"{a.max_items} out of range; allowed >= 1", source="--max-items")
    if a.scene is not None and a.scene not in ("house", "lshape", "random"):
        p = Path(a.scene)
        if p.suffix.lower() != ".ply":
            raise InputError(f"unknown scene {a.scene!r}; allowed: house, lshape, random or a "
                             "ground-truth mesh .ply", source="--scene")
        if not p.is_file():
            raise InputError("ground-truth mesh not found", source=str(p))
        from simworld.synthetic import SyntheticScene
        SyntheticScene.from_ply(p)      # a corrupt mesh: one line now, not after the banner


def parse_args(argv=None) -> tuple[SimConfig, int]:
    p = argparse.ArgumentParser(prog="gcs sim", description=__doc__)
    p.add_argument("--connect", default="udpout://127.0.0.1:14540")
    p.add_argument("--plan", type=Path, help="plan directory: home, scene frame, camera, scene")
    p.add_argument("--home", help="lat,lon,alt_amsl (default PX4's)")
    p.add_argument("--scene", help="house | lshape | ground-truth PLY (photos)")
    p.add_argument("--speed-factor", type=float, default=1.0)
    p.add_argument("--max-items", type=int, default=500)
    p.add_argument("--photos", type=Path, default=Path("sim_photos"))
    p.add_argument("--photo-scale", type=float, default=1.0)
    p.add_argument("--telemetry-hz", type=float, default=20.0)
    p.add_argument("--battery-endurance", type=float, default=1500.0,
                   help="simulated seconds in the air on one battery")
    p.add_argument("--silent-after", type=float, help="fault: drop the link N s after start")
    p.add_argument("--silent-for", type=float, default=10.0)
    p.add_argument("--reject-uploads", action="store_true", help="fault: deny every upload")
    p.add_argument("--gps-lost-after", type=float,
                   help="fault: the GPS loses every satellite N s after the mission start")
    p.add_argument("--gps-lost-for", type=float, help="... for N s (default: for good)")
    p.add_argument("--mode-change-after", type=float,
                   help="fault: someone else switches the flight mode N s after the start")
    p.add_argument("--mode-change-to", default="HOLD", choices=("HOLD", "LAND", "RTL"))
    p.add_argument("--battery-min-pct", type=float, default=0.0,
                   help="the battery drains no lower (PX4 SITL's SIM_BAT_MIN_PCT)")
    p.add_argument("--camera-drop-every", type=int, default=0,
                   help="fault: the camera silently loses every N-th shot (0: none)")
    p.add_argument("-v", "--verbose", action="store_true")
    a = p.parse_args(argv)
    _check_args(a)
    cfg = SimConfig(connect_url=a.connect, speed_factor=a.speed_factor,
                    max_mission_items=a.max_items, photo_dir=a.photos, scene=a.scene,
                    photo_scale=a.photo_scale, telemetry_hz=a.telemetry_hz,
                    silent_after_s=a.silent_after, silent_for_s=a.silent_for,
                    reject_uploads=a.reject_uploads, gps_lost_after_s=a.gps_lost_after,
                    gps_lost_for_s=a.gps_lost_for, mode_change_after_s=a.mode_change_after,
                    mode_change_to=a.mode_change_to, battery_min=a.battery_min_pct / 100.0,
                    camera_drop_every=a.camera_drop_every,
                    limits=V.Limits(battery_endurance_s=a.battery_endurance))
    if a.plan:
        cfg = config_from_plan(a.plan, cfg)
    if a.home:
        cfg = replace(cfg, home=_home(a.home))
    return cfg, (logging.DEBUG if a.verbose else logging.INFO)


def run_until_signal(run, cfg, level: int) -> int:
    """``run(cfg)`` (a simulator's coroutine) with logging to stderr at ``level`` until
    SIGINT or SIGTERM cancels it (``python -m gcs.sim``, ``python -m gcs.sim.payload``)."""
    logging.basicConfig(level=level, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("mavsdk").setLevel(logging.WARNING)
    loop = asyncio.new_event_loop()
    task = loop.create_task(run(cfg))
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, task.cancel)
    with contextlib.suppress(asyncio.CancelledError):
        loop.run_until_complete(task)
    return 0


def main(argv=None) -> int:
    return run_until_signal(run_simulator, *parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
