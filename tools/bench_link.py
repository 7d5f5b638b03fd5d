#!/usr/bin/env python3
"""Our simulated vehicle (gcs.sim) beside PX4 SITL on the same plan, flown by the same GCS code.

Both vehicles get the plan's home, the same parameters (gcs.upload.plan_params), the same
upload and `gcs.session.fly` at the same speed factor; the figures come from each flight log:

- items reached / total, captures;
- flight time on the vehicle's own clock (SYSTEM_TIME: simulated seconds), wall time, and the
  plan's estimate at 1×;
- track deviation: distance of each in-air telemetry sample (10 Hz wall) from the planned
  polyline (home → waypoints → home), median / 95th percentile / max;
- acceptance at each waypoint: where the vehicle was (nearest telemetry sample) when the GCS
  saw a capture waypoint done (its hold over), against the planned viewpoint (median / max;
  PX4 reports progress less promptly, so its maximum includes some departure), and the
  vehicle-clock time per waypoint item (median);
- RTL path: highest point after the RTL item started, horizontal distance flown in it, and
  where it landed against home.

    .venv/bin/python tools/bench_link.py [--plan DIR] [--speed 10] [--only sim|px4]

Without --plan the House is planned first (missions/house.toml, tour-search cap 60 s so work
limits end it: the deterministic plan). Prints the git commit.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs import mission_items as M  # noqa: E402
from gcs.flightlog import read_log  # noqa: E402
from gcs.session import FlyOptions, fly  # noqa: E402
from gcs.simulator import free_udp_port, start_simulator, stop_simulator  # noqa: E402
from planning.geodesy import LocalFrame  # noqa: E402
from planning.plan_file import as_plan  # noqa: E402


def commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                              capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points p (n, 3) to segment a-b."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def analyse(plan: dict, log_path: Path) -> dict:
    recs = read_log(log_path)
    lat0, lon0, alt0 = as_plan(plan).home_geodetic
    lf = LocalFrame.from_origin(lat0, lon0, alt0)
    wps = plan["waypoints"]
    path = lf.to_enu([w["lat_deg"] for w in wps], [w["lon_deg"] for w in wps],
                     [w["alt_m"] for w in wps])
    summ = recs[-1]
    tel = [r for r in recs if r["kind"] == "telemetry"]
    air = [r for r in tel if r["in_air"]]
    items = M.build_sorties(plan)[0]
    rtl_seq = len(items) - 1
    # the RTL part of the track: telemetry with the RTL item current (or later)
    rtl = [r for r in air if r["current"] >= rtl_seq]
    mission_pts = lf.to_enu([r["lat_deg"] for r in air if r["current"] < rtl_seq],
                            [r["lon_deg"] for r in air if r["current"] < rtl_seq],
                            [r["alt_m"] for r in air if r["current"] < rtl_seq])
    dev = np.min(np.stack([_seg_dist(mission_pts, path[i], path[i + 1])
                           for i in range(len(path) - 1)]), axis=0) if len(mission_pts) else \
        np.zeros(1)
    # acceptance: the position at the moment each capture waypoint was reported reached
    tw = np.array([r["t"] for r in tel])
    enu_t = lf.to_enu([r["lat_deg"] for r in tel], [r["lon_deg"] for r in tel],
                      [r["alt_m"] for r in tel])
    timed = [r for r in tel if r.get("vehicle_clock_s") is not None]
    tw_c = np.array([r["t"] for r in timed])
    clock = np.array([r["vehicle_clock_s"] for r in timed])
    item_recs = [r for r in recs if r["kind"] == "item"]
    cap_wp = {s - 1 for s in M.capture_seqs(items)}
    nav_seqs = [it.seq for it in items if it.command == M.NAV_WAYPOINT]
    body = wps[1:-1]
    want = dict(zip(nav_seqs, lf.to_enu([w["lat_deg"] for w in body],
                                       [w["lon_deg"] for w in body],
                                       [w["alt_m"] for w in body])))
    acc, per_wp = [], []
    t_prev = None
    for r in item_recs:
        c = float(np.interp(r["t"], tw_c, clock)) if len(tw_c) else math.nan
        if r["mission_seq"] in want:
            if t_prev is not None:
                per_wp.append(c - t_prev)
            t_prev = c
        if r["mission_seq"] in cap_wp and r["mission_seq"] in want:
            k = int(np.argmin(np.abs(tw - r["t"])))
            acc.append(float(np.linalg.norm(enu_t[k] - want[r["mission_seq"]])))
    rtl_pts = lf.to_enu([r["lat_deg"] for r in rtl], [r["lon_deg"] for r in rtl],
                        [r["alt_m"] for r in rtl]) if rtl else np.zeros((0, 3))
    last = lf.to_enu(tel[-1]["lat_deg"], tel[-1]["lon_deg"], alt0)[0] if tel else np.zeros(3)
    return {
        "items": f"{summ['items_reached']}/{summ['items_total']}",
        "captures": f"{summ['captures_taken']}/{summ['captures_planned']}",
        "complete": summ["complete"],
        "vehicle_s": summ.get("vehicle_flight_time_s"),
        "wall_s": summ.get("flight_time_s"),
        "estimate_s": summ.get("estimated_flight_time_s"),
        "dev_median_m": float(np.median(dev)), "dev_p95_m": float(np.percentile(dev, 95)),
        "dev_max_m": float(np.max(dev)),
        "accept_median_m": float(np.median(acc)) if acc else math.nan,
        "accept_max_m": float(np.max(acc)) if acc else math.nan,
        "per_waypoint_s": float(np.median(per_wp)) if per_wp else math.nan,
        "rtl_top_m": float(rtl_pts[:, 2].max()) if len(rtl_pts) else math.nan,
        "rtl_horizontal_m": float(np.linalg.norm(np.diff(rtl_pts[:, :2], axis=0),
                                                 axis=1).sum()) if len(rtl_pts) > 1 else 0.0,
        "landed_from_home_m": float(math.hypot(last[0], last[1])),
    }


def fly_sim(plan_dir: Path, speed: float) -> Path:
    port = free_udp_port()
    plan = json.loads((plan_dir / "plan.json").read_text())
    lat, lon, alt = as_plan(plan).home_geodetic
    photos = Path(tempfile.mkdtemp(prefix="bench-sim-"))
    proc = start_simulator(port, plan_dir / "sim.log", "--home", f"{lat},{lon},{alt}",
                           "--speed-factor", str(speed), "--photos", str(photos))
    try:
        asyncio.run(fly(plan_dir, f"udpin://127.0.0.1:{port}", FlyOptions(speed_factor=speed)))
    finally:
        stop_simulator(proc)
        shutil.rmtree(photos, ignore_errors=True)
    return plan_dir / "flight_log.jsonl"


def fly_px4(plan_dir: Path, speed: float) -> Path:
    from gcs.sitl import Sitl
    plan = json.loads((plan_dir / "plan.json").read_text())
    with Sitl.start(as_plan(plan).home_geodetic, speed=speed, log_path=plan_dir / "px4.log") as px4:
        asyncio.run(fly(plan_dir, px4.url, FlyOptions(speed_factor=speed,
                                                      discover_timeout_s=60,
                                                      ready_timeout_s=60)))
    return plan_dir / "flight_log.jsonl"


ROWS = [("items reached", "items", "{}"), ("captures", "captures", "{}"),
        ("flight time, vehicle clock (s)", "vehicle_s", "{:.0f}"),
        ("flight time, wall (s)", "wall_s", "{:.1f}"),
        ("plan's estimate at 1× (s)", "estimate_s", "{:.0f}"),
        ("track deviation median / p95 / max (m)", ("dev_median_m", "dev_p95_m", "dev_max_m"),
         "{:.2f} / {:.2f} / {:.2f}"),
        ("when the GCS saw a capture waypoint done: from its viewpoint, median / max (m)",
         ("accept_median_m", "accept_max_m"), "{:.2f} / {:.2f}"),
        ("vehicle time per waypoint, median (s)", "per_waypoint_s", "{:.2f}"),
        ("RTL: highest point (m above home)", "rtl_top_m", "{:.1f}"),
        ("RTL: horizontal distance flown (m)", "rtl_horizontal_m", "{:.1f}"),
        ("landed from home (m)", "landed_from_home_m", "{:.2f}")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plan", type=Path, help="plan directory (default: plan the House)")
    ap.add_argument("--speed", type=float, default=10.0)
    ap.add_argument("--only", choices=("sim", "px4"))
    a = ap.parse_args()
    import logging
    logging.basicConfig(level=logging.WARNING)
    work = Path(tempfile.mkdtemp(prefix="bench-link-"))
    if a.plan is None:
        from planning.config import load_mission
        from planning.pipeline import make_plan, write_plan_dir
        src = work / "house"
        # The tour search's cap raised so that work limits end it on a loaded machine: the
        # House plan of the README (deterministic), not one cut by the clock.
        mission = load_mission(ROOT / "missions/house.toml").with_overrides(time_limit_s=60.0)
        write_plan_dir(src, make_plan(mission, baselines=False))
    else:
        src = a.plan
    plan = json.loads((src / "plan.json").read_text())
    results = {}
    for name, run in (("sim", fly_sim), ("px4", fly_px4)):
        if a.only and a.only != name:
            continue
        d = work / name
        d.mkdir()
        shutil.copy(src / "plan.json", d / "plan.json")
        t0 = time.time()
        results[name] = analyse(plan, run(d, a.speed))
        results[name]["run_s"] = round(time.time() - t0, 1)
    n = len(M.build_sorties(plan)[0])
    print(f"commit {commit()}  plan {src} ({n} items, {plan['metrics']['images']} captures), "
          f"×{a.speed:g}")
    names = list(results)
    print("| figure | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for label, key, fmt in ROWS:
        keys = key if isinstance(key, tuple) else (key,)
        cells = [fmt.format(*(results[n][k] for k in keys)) for n in names]
        print(f"| {label} | " + " | ".join(cells) + " |")
    print(f"(flight logs under {work})")


if __name__ == "__main__":
    main()
