"""A House plan from `gcs app` against the same plan from `gcs plan`: wall time of each.

Starts ``gcs app`` on a copy of missions/ (free port), asks it over HTTP to plan the mission as
loaded (POST /api/plan, the Plan button's request), waits for ``plan_done`` on its websocket,
then runs ``gcs plan`` on the mission the app wrote (plans/NAME/mission.toml) and prints both
walls, their ratio and the git commit. Runs alternate (app, CLI) ``--runs`` times.

    .venv/bin/python tools/bench_app.py --runs 2
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


async def app_plan(url: str) -> tuple[str, float]:
    import aiohttp
    async with aiohttp.ClientSession() as s:
        async with s.get(url + "api/state") as r:
            form = (await r.json())["form"]
        async with s.ws_connect(url + "ws") as ws:
            t0 = time.perf_counter()
            async with s.post(url + "api/plan", json={"form": form, "planner": "global"}) as r:
                name = (await r.json())["name"]
            async for msg in ws:
                m = json.loads(msg.data)
                if m.get("type") == "plan_done" and m["name"] == name:
                    return name, time.perf_counter() - t0
                if m.get("type") in ("plan_error", "plan_cancelled"):
                    raise SystemExit(m["message"])
    raise SystemExit("websocket closed")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=1)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    site = tmp / "missions"
    shutil.copytree(ROOT / "missions", site)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    app = subprocess.Popen([sys.executable, "-m", "gcs.cli", "app", str(site / "house.toml"),
                            "--port", "0"], stdout=subprocess.PIPE, text=True, env=env)
    try:
        url = None
        while url is None:
            line = app.stdout.readline()
            if not line:
                raise SystemExit("the app did not start")
            m = re.search(r"(http://127\.0\.0\.1:\d+/)", line)
            url = m and m.group(1)
        time.sleep(5)                                   # site load, warm worker
        rows = []
        for _ in range(a.runs):
            name, t_app = asyncio.run(app_plan(url))
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "gcs.cli", "plan",
                            str(site / "plans" / name / "mission.toml"), "--out",
                            str(tmp / f"cli_{name}")], check=True, env=env,
                           stdout=subprocess.DEVNULL)
            t_cli = time.perf_counter() - t0
            rows.append((t_app, t_cli))
            print(f"{name}: app {t_app:.1f} s, CLI {t_cli:.1f} s, ratio {t_app / t_cli:.2f}")
    finally:
        app.send_signal(signal.SIGINT)
        app.wait(30)
        shutil.rmtree(tmp, ignore_errors=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=ROOT).stdout.strip()
    ta, tc = sum(r[0] for r in rows), sum(r[1] for r in rows)
    print(f"commit {commit}: {len(rows)} run(s), app {ta / len(rows):.1f} s, CLI "
          f"{tc / len(rows):.1f} s, ratio {ta / tc:.2f}")


if __name__ == "__main__":
    main()
