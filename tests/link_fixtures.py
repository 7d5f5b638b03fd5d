"""Small valid plan.json dicts for the link tests, built like the planner's output.

An orbit of capture viewpoints around a 10 m house at the origin, with a transit waypoint out of
and back to home; every plan is validated against the shared schema before it is returned.
There is no proxy behind these plans: their safety record says so (``checked_against`` names
this fixture), and ``safe=False`` gives the unsafe variant the refusal tests need.
"""

from __future__ import annotations

import json
import math
import socket
from pathlib import Path

import jsonschema
import numpy as np

from planning.geodesy import LocalFrame
from planning import plan_file

SCHEMA = Path(__file__).resolve().parents[2] / "shared" / "contracts" / "plan.schema.json"

ORIGIN = (47.3977, 8.5456, 488.0)                  # near PX4's default home, Zurich
VEHICLE = {"home_enu_m": [-25.0, -25.0, 0.0], "speed_m_s": 4.0, "min_altitude_m": 2.0,
           "max_altitude_m": 60.0, "usable_flight_time_s": 1200.0, "acceptance_radius_m": 1.0,
           "hold_s": 1.0, "max_mission_items": 500}
CAMERA = {"sensor_width_mm": 22.2, "sensor_height_mm": 14.8, "focal_length_mm": 20.0,
          "image_width_px": 240, "image_height_px": 160}


def make_plan(n_views: int = 8, radius_m: float = 15.0, height_m: float = 8.0,
              vehicle: dict | None = None, with_geofence: bool = True,
              with_vehicle: bool = True, safe: bool = True) -> dict:
    """A plan orbiting the origin: home → transit → n_views captures → transit → home."""
    lf = LocalFrame.from_origin(*ORIGIN)
    veh = dict(VEHICLE, **(vehicle or {}))
    home = np.asarray(veh["home_enu_m"], float)
    # (enu, yaw, gimbal pitch, capture, kind) in flight order
    rows = [(home, 0.0, 0.0, False, "home"), (home + [0, 0, height_m], 0.0, 0.0, False, "transit")]
    for k in range(n_views):
        a = 2 * math.pi * k / n_views
        p = np.array([radius_m * math.sin(a), radius_m * math.cos(a), height_m + (k % 3)])
        look_at_house = math.degrees(math.atan2(-p[0], -p[1]))
        rows.append((p, look_at_house, -20.0 - 5 * (k % 3), True, "view"))
    rows += [(home + [0, 0, height_m], 0.0, 0.0, False, "transit"), (home, 0.0, 0.0, False, "home")]
    enu, yaw, pitch, capture, kind = (list(c) for c in zip(*rows))
    enu = np.asarray(enu)
    lat, lon, alt = lf.to_geodetic(enu)
    wps = [{"enu_m": [float(v) for v in e], "lat_deg": float(la), "lon_deg": float(lo),
            "alt_m": float(al), "yaw_deg": float(y), "gimbal_pitch_deg": float(p),
            "capture": bool(c), "kind": k, "viewpoint": (i if k == "view" else None)}
           for i, (e, la, lo, al, y, p, c, k) in
           enumerate(zip(enu, lat, lon, alt, yaw, pitch, capture, kind))]
    length = float(np.linalg.norm(np.diff(enu, axis=0), axis=1).sum())
    plan = {
        "frame": {"origin_lat_deg": ORIGIN[0], "origin_lon_deg": ORIGIN[1],
                  "origin_alt_m": ORIGIN[2]},
        "waypoints": wps,
        "planner": "circle",
        "camera": dict(CAMERA),
        "metrics": {"path_length_m": length, "images": int(sum(capture)),
                    "restricted_length_m": {}, "prohibited_viewpoints": 0,
                    "predicted": {}, "timings_s": {}},
        "safety": {"safe": safe, "reasons": [] if safe else ["fixture marked unsafe"],
                   "checked_against": "tests/link_fixtures.py: an orbit in empty airspace"},
    }
    if with_vehicle:
        plan["vehicle"] = veh
    if with_geofence:
        box = [(-40, -40), (40, -40), (40, 40), (-40, 40)]
        excl = [[(25, 25), (35, 25), (35, 35), (25, 35)]]

        def ll(ring):
            la, lo, _ = lf.to_geodetic(np.array([[x, y, 0.0] for x, y in ring]))
            return [[float(a), float(b)] for a, b in zip(la, lo)]

        plan["geofence"] = {"inclusion": ll(box), "exclusions": [ll(r) for r in excl],
                            "inclusion_enu": [list(p) for p in box],
                            "exclusions_enu": [[list(p) for p in r] for r in excl],
                            "max_altitude_m": ORIGIN[2] + veh["max_altitude_m"]}
    if SCHEMA.exists():                 # ../shared beside the checkout (always in CI)
        jsonschema.validate(plan, json.loads(SCHEMA.read_text()))
    return plan


def write_plan_dir(tmp: Path, plan: dict) -> Path:
    """A plan directory (plan.json + plan_data.npz) written as every command writes one."""
    plan_file.write_plan_dir(tmp, plan)
    return tmp


def free_udp_port() -> int:
    """A UDP port nobody on this machine listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Simulator:
    """``python -m gcs.sim`` in its own process on a free UDP port; a context manager.

    ``url`` is what the GCS side connects to. Extra arguments go to the simulator's CLI.
    """

    def __init__(self, workdir: Path, *args: str, plan_dir: Path | None = None,
                 speed_factor: float = 20.0):
        from gcs.simulator import free_udp_port
        self.port = free_udp_port()
        self.url = f"udpin://127.0.0.1:{self.port}"
        self.photos = Path(workdir) / "vehicle_sd"
        self.log = Path(workdir) / "sim.log"
        self.args = ["--speed-factor", str(speed_factor), "--photos", str(self.photos), *args]
        if plan_dir is not None:
            self.args += ["--plan", str(plan_dir)]

    def __enter__(self) -> "Simulator":
        from gcs.simulator import start_simulator
        self.proc = start_simulator(self.port, self.log, *self.args)
        return self

    def __exit__(self, *exc) -> None:
        from gcs.simulator import stop_simulator
        stop_simulator(self.proc)


def run(coro):
    import asyncio
    return asyncio.run(coro)


# ------------------------------------------------------------------------- PX4 SITL
def px4_kit():
    """The PX4 SITL kit's `run` script (gcs.sitl.find_kit), or None when there is none."""
    from gcs.sitl import kit_available
    return kit_available()


def skip_without_px4():
    import pytest
    kit = px4_kit()
    return pytest.mark.skipif(kit is None, reason="no PX4 SITL kit (../shared/px4-sitl/run or "
                                                  "$GCS_PX4_SITL): the px4 tests need one")


def start_px4(plan: dict, workdir: Path, speed: float = 10.0, payload=False):
    """PX4 SITL at the plan's home on a free instance, its console in workdir/px4.log; the
    caller stops it (``with start_px4(...) as px4:`` or ``px4.stop()`` in a finally).

    ``payload=True``: PX4 with its gimbal manager, and the simulated camera and gimbal beside it
    (photos of the plan's camera into workdir/payload_photos, in the plan's frame; ``px4.payload``
    has the folder, the shots so far and the camera's own FTP link); a
    :class:`gcs.sitl.PayloadOptions` instead of True sets them (``px4.start_payload(opts)``
    changes them later); stopped in ``px4.stop()``."""
    from gcs.sitl import Sitl
    from planning.plan_file import as_plan
    if payload is True:
        payload = payload_options(plan, workdir)
    return Sitl.start(as_plan(plan).home_geodetic, speed=speed,
                      log_path=Path(workdir) / "px4.log", payload=payload or None)


def payload_options(plan: dict, workdir: Path, name: str = "payload_photos", **kw):
    """PayloadOptions for the plan: its camera and frame (a plan directory in workdir), photos
    into workdir/``name``; ``kw`` as PayloadOptions takes them (scene, drop_every, ...)."""
    from gcs.sitl import PayloadOptions
    plan_dir = write_plan_dir(Path(workdir) / f"{name}_plan", plan)
    return PayloadOptions(Path(workdir) / name, plan_dir=plan_dir, **kw)


def relay_main(listen_port: int, gcs_port: int) -> None:
    """The relay loop (its own process, see :class:`UdpRelay`): SIGUSR1 silences the link,
    SIGUSR2 brings it back; prints the number of dropped datagrams on SIGTERM."""
    import select
    import signal
    import sys
    state = {"silent": False, "dropped": 0, "run": True}
    signal.signal(signal.SIGUSR1, lambda *_: state.update(silent=True))
    signal.signal(signal.SIGUSR2, lambda *_: state.update(silent=False))
    signal.signal(signal.SIGTERM, lambda *_: state.update(run=False))
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)        # faces PX4
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)        # faces the GCS
    for s in (a, b):        # PX4 at ×10 sends thousands of datagrams a second: absorb bursts
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    a.bind(("127.0.0.1", listen_port))
    b.bind(("127.0.0.1", 0))
    print("ready", flush=True)
    a.setblocking(False)
    b.setblocking(False)
    px4_addr = None
    while state["run"]:
        try:
            ready, _, _ = select.select([a, b], [], [], 0.1)
        except InterruptedError:
            continue
        for s in ready:
            for _ in range(2000):           # drain what is queued: one select per burst
                try:
                    data, addr = s.recvfrom(65536)
                except (BlockingIOError, InterruptedError):
                    break
                if state["silent"]:
                    state["dropped"] += 1
                    continue
                try:
                    if s is a:
                        px4_addr = addr
                        b.sendto(data, ("127.0.0.1", gcs_port))
                    elif px4_addr is not None:
                        a.sendto(data, px4_addr)
                except (BlockingIOError, ConnectionRefusedError):
                    pass                    # a full or closed peer loses the datagram, as UDP does
    print("dropped", state["dropped"], flush=True)
    sys.exit(0)


class UdpRelay:
    """A radio link that can go silent: PX4 → relay (PX4's API port) → GCS, and back.

    PX4 sends to 127.0.0.1:``listen_port``; the relay forwards each datagram to the GCS at
    127.0.0.1:``gcs_port`` (``url``) and the GCS's answers back to where PX4 sent from. While
    silent, every datagram in both directions is dropped, as when a radio is out of range. The
    relay is its own process (PX4 at ×10 is too chatty to share the GCS's interpreter); a
    context manager."""

    def __init__(self, listen_port: int):
        self.listen_port = listen_port
        self.gcs_port = free_udp_port()
        self.url = f"udpin://127.0.0.1:{self.gcs_port}"
        self.dropped = 0

    def __enter__(self) -> "UdpRelay":
        import subprocess
        import sys
        code = ("import sys; sys.path.insert(0, sys.argv[1]); import link_fixtures as f; "
                "f.relay_main(int(sys.argv[2]), int(sys.argv[3]))")
        self.proc = subprocess.Popen([sys.executable, "-c", code, str(Path(__file__).parent),
                                      str(self.listen_port), str(self.gcs_port)],
                                     stdout=subprocess.PIPE, text=True)
        assert self.proc.stdout.readline().strip() == "ready"
        return self

    def silence(self, on: bool) -> None:
        import signal
        self.proc.send_signal(signal.SIGUSR1 if on else signal.SIGUSR2)

    def __exit__(self, *exc) -> None:
        import subprocess
        self.proc.terminate()
        try:
            out, _ = self.proc.communicate(timeout=5)
            self.dropped = int(out.split()[-1]) if out.strip() else 0
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
