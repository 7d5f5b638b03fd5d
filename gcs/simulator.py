"""Our simulated vehicle as a subprocess: start it on a free UDP port, stop it, and fly a plan
on it end to end (:func:`demo_flight`, what ``gcs demo`` runs). The simulator itself is
:mod:`gcs.sim`."""

from __future__ import annotations

import asyncio
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from .errors import LinkError
from .session import FlyOptions, fly, load_plan, require_safe

def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_simulator(port: int, log_path: Path, *args: str) -> subprocess.Popen:
    """``python -m gcs.sim`` sending to 127.0.0.1:port; its output goes to ``log_path``."""
    cmd = [sys.executable, "-m", "gcs.sim", "--connect", f"udpout://127.0.0.1:{port}", *args]
    log_path.parent.mkdir(parents=True, exist_ok=True)
    out = open(log_path, "ab")
    try:
        return subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                cwd=Path(__file__).resolve().parents[1])
    finally:
        out.close()


def stop_simulator(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def demo_flight(plan_dir: Path, speed_factor: float = 10.0, timeout_s: float = 600, *,
                photo_scale: float = 1.0, labels: bool = True) -> dict:
    """Fly plan_dir/plan.json on the simulator (subprocess, free UDP port) at ``speed_factor``,
    download the photos to plan_dir/photos; returns the :func:`fly` summary plus wall time."""
    plan_dir = Path(plan_dir)
    require_safe(load_plan(plan_dir))
    port = free_udp_port()
    vehicle_dir = plan_dir / "sim_vehicle"
    shutil.rmtree(vehicle_dir, ignore_errors=True)
    proc = start_simulator(port, plan_dir / "sim.log", "--plan", str(plan_dir.resolve()),
                           "--speed-factor", str(speed_factor), "--photos",
                           str(vehicle_dir.resolve()), "--photo-scale", str(photo_scale))
    t0 = time.time()
    try:
        opts = FlyOptions(download=True, speed_factor=speed_factor, download_labels=labels)

        async def run() -> dict:
            async with asyncio.timeout(timeout_s):
                return await fly(plan_dir, f"udpin://127.0.0.1:{port}", opts)
        try:
            summary = asyncio.run(run())
        except TimeoutError:
            raise LinkError(f"demo flight not done within {timeout_s:.0f} s") from None
    finally:
        stop_simulator(proc)
    summary["wall_s"] = round(time.time() - t0, 2)
    summary["speed_factor"] = speed_factor
    return summary
