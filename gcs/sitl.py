"""PX4 SITL as the vehicle: start the real autopilot (SIH quadcopter) at a plan's home.

Operators do their dry runs on PX4 SITL, and a vehicle behaves like its autopilot, not like our
simulator (:mod:`gcs.sim`). The kit (``../shared/px4-sitl/run``, see its README) starts one PX4
in the foreground with a fresh temporary work folder; this module finds it, starts it with its
home at the plan's home (PX4's default home is 240 km from the House), waits until PX4 says it
is ready for take-off and stops it again (SIGTERM to the kit's script, which stops PX4 and
removes the work folder).

Where the kit is, in this order: ``--px4 PATH`` (the ``run`` script or its folder), the
environment variable :data:`ENV_VAR`, then ``../shared/px4-sitl/run`` beside the repository and
beside the working directory. None found is one clear :class:`LinkError`.

Instances: ``--instance I`` shifts every PX4 port by I (system id I+1); the API link goes to
127.0.0.1:14540+I, so the GCS listens on ``udpin://0.0.0.0:(14540+I)``. :func:`free_instance`
picks one whose ports nobody uses, so tests and a dry run beside other engineers' PX4s do not
collide.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from planning.errors import InputError

from .errors import LinkError

log = logging.getLogger(__name__)

ENV_VAR = "GCS_PX4_SITL"
KIT_RELATIVE = Path("..") / "shared" / "px4-sitl" / "run"
API_PORT = 14540            # PX4 sends its API (offboard) link to 127.0.0.1:14540 + instance
# Ports PX4 binds for instance 0 (mavlink GCS, onboard, onboard low, gimbal, custom); each
# shifted by the instance, plus the API port the GCS listens on.
PX4_LOCAL_PORTS = (18570, 14580, 14280, 13030, 19450)
READY_LINE = "Ready for takeoff"
READY_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 15.0
MAX_INSTANCE = 40


def _repo_root() -> Path:
    return Path(__file__).resolve().parents[1]


def find_kit(explicit: str | os.PathLike | None = None) -> Path:
    """The kit's ``run`` script: ``explicit``, ``$GCS_PX4_SITL``, or ``../shared/px4-sitl/run``
    beside the repository or the working directory. Raises LinkError naming what was tried."""
    tried: list[str] = []
    candidates: list[tuple[str, Path]] = []
    if explicit:
        candidates.append(("--px4", Path(explicit)))
    elif os.environ.get(ENV_VAR):
        candidates.append((f"${ENV_VAR}", Path(os.environ[ENV_VAR])))
    else:
        candidates += [("beside the repository", _repo_root() / KIT_RELATIVE),
                       ("beside the working directory", Path.cwd() / KIT_RELATIVE)]
    for how, p in candidates:
        run = p / "run" if p.is_dir() else p
        if run.is_file() and os.access(run, os.X_OK):
            return run.resolve()
        tried.append(f"{how}: {run}")
    raise LinkError("no PX4 SITL kit found (" + "; ".join(tried) + "); pass --px4 PATH to "
                    f"its `run` script or set {ENV_VAR}")


def kit_available() -> Path | None:
    """The kit's ``run`` script if one is found, else None (tests skip on None)."""
    try:
        return find_kit()
    except LinkError:
        return None


def parse_home(text: str) -> tuple[float, float, float]:
    """"LAT,LON,ALT" (degrees, degrees, metres AMSL) → floats; InputError otherwise."""
    parts = text.split(",")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise InputError(f"--home {text!r}: expected LAT,LON,ALT_AMSL, e.g. "
                         "48.148850,11.568145,519.0", key="home") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and -500 < alt < 9000):
        raise InputError(f"--home {text!r}: latitude in [-90, 90], longitude in [-180, 180], "
                         "altitude in metres AMSL", key="home")
    return lat, lon, alt


def plan_home(plan_dir: os.PathLike) -> tuple[float, float, float]:
    """The home (lat, lon, alt AMSL) of a plan directory, where its mission items start."""
    from .session import load_plan
    return tuple(float(v) for v in load_plan(Path(plan_dir)).home_geodetic)


def api_url(instance: int = 0) -> str:
    """The MAVSDK URL to connect to PX4 instance ``instance``."""
    return f"udpin://0.0.0.0:{API_PORT + instance}"


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
            return True
        except OSError:
            return False


def free_instance(first: int = 0) -> int:
    """The lowest instance ≥ ``first`` whose PX4 ports and API port are all free."""
    for i in range(first, MAX_INSTANCE):
        if all(_port_free(p + i) for p in (*PX4_LOCAL_PORTS, API_PORT)):
            return i
    raise LinkError(f"no free PX4 instance between {first} and {MAX_INSTANCE - 1} (ports "
                    "14540+I, 18570+I, … all in use): stop other PX4 SITL processes")


@dataclass
class Sitl:
    """One PX4 SITL process (the kit's ``run`` script in its own process group).

    ``with Sitl.start(home, speed=10) as px4: ... px4.url`` — stopped on exit, whatever
    happened. Its console goes to ``log_path``.
    """

    proc: subprocess.Popen
    instance: int
    home: tuple[float, float, float]
    speed: float
    log_path: Path
    kit: Path
    _own_log: bool = field(default=False, repr=False)

    @property
    def url(self) -> str:
        return api_url(self.instance)

    @classmethod
    def start(cls, home: tuple[float, float, float], *, speed: float = 10.0,
              instance: int | None = None, kit: str | os.PathLike | None = None,
              log_path: os.PathLike | None = None, wait: bool = True,
              ready_timeout_s: float = READY_TIMEOUT_S) -> "Sitl":
        """Start PX4 at ``home`` running ×``speed``; with ``wait``, return once PX4 reports it
        is ready for take-off (LinkError with the console's tail otherwise)."""
        run = find_kit(kit)
        if not 0 < speed <= 50:
            raise InputError(f"--speed {speed}: PX4 SITL runs ×1 … ×20 on 2 cores (×50 does "
                             "not keep up)", key="speed")
        inst = free_instance() if instance is None else int(instance)
        own = log_path is None
        path = Path(log_path) if log_path else Path(tempfile.mkstemp(prefix="px4-sitl-",
                                                                     suffix=".log")[1])
        path.parent.mkdir(parents=True, exist_ok=True)
        lat, lon, alt = home
        cmd = [str(run), "--home", f"{lat:.8f},{lon:.8f},{alt:.2f}", "--speed", f"{speed:g}",
               "--instance", str(inst)]
        with open(path, "ab") as out:
            proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True)
        log.info("PX4 SITL instance %d at %.7f, %.7f, %.1f m ×%g (pid %d, console %s)", inst,
                 lat, lon, alt, speed, proc.pid, path)
        sitl = cls(proc, inst, (lat, lon, alt), float(speed), path, run, own)
        if wait:
            try:
                sitl.wait_ready(ready_timeout_s)
            except BaseException:
                sitl.stop()
                raise
        return sitl

    def console_tail(self, n: int = 8) -> str:
        with contextlib.suppress(OSError):
            lines = self.log_path.read_text(errors="replace").splitlines()
            return " | ".join(line.strip() for line in lines[-n:])
        return ""

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> None:
        """Block until PX4's console says it is ready for take-off."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise LinkError(f"PX4 SITL exited with code {self.proc.returncode} while "
                                f"starting: {self.console_tail()}")
            with contextlib.suppress(OSError):
                if READY_LINE in self.log_path.read_text(errors="replace"):
                    return
            time.sleep(0.2)
        raise LinkError(f"PX4 SITL not ready for take-off after {timeout_s:.0f} s: "
                        f"{self.console_tail()}")

    def stop(self) -> int | None:
        """SIGTERM to the kit's script (it stops PX4 and removes the work folder); the whole
        process group is killed if that does not end it in time. Returns the exit code."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                log.warning("PX4 SITL (pid %d) did not stop on SIGTERM; killing its group",
                            self.proc.pid)
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        # PX4 itself is in the script's process group; nothing of it may outlive the script.
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        if self._own_log:
            with contextlib.suppress(OSError):
                self.log_path.unlink()
        return self.proc.returncode

    def __enter__(self) -> "Sitl":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
