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

Payload: ``Sitl.start(..., payload=PayloadOptions(...))`` starts PX4 with its gimbal manager on
(:func:`payload_params`, from boot) and, once PX4 is ready, the simulated camera and gimbal
(:mod:`gcs.sim.payload`, ``python -m gcs.sim.payload`` in its own process: :class:`Payload`)
on PX4's payload and gimbal links; :meth:`Sitl.stop` stops both.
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
from typing import Mapping

from planning.errors import InputError

from .errors import LinkError

log = logging.getLogger(__name__)

ENV_VAR = "GCS_PX4_SITL"
KIT_RELATIVE = Path("..") / "shared" / "px4-sitl" / "run"
API_PORT = 14540            # PX4 sends its API (offboard) link to 127.0.0.1:14540 + instance
# Ports PX4 binds for instance 0 (mavlink GCS, onboard, onboard low, gimbal, custom); each
# shifted by the instance, plus the API port the GCS listens on.
PX4_LOCAL_PORTS = (18570, 14580, 14280, 13030, 19450)
# Where PX4 sends its payload links (+ instance), where the simulated camera and gimbal listen,
# and the simulated camera's own link for photo downloads (+ instance; no PX4 port near it).
PAYLOAD_PORT = 14030
GIMBAL_PORT = 13280
CAMERA_FTP_PORT = 14330
PAYLOAD_PORTS = (PAYLOAD_PORT, GIMBAL_PORT, CAMERA_FTP_PORT)
PAYLOAD_READY_TIMEOUT_S = 30.0
READY_LINE = "Ready for takeoff"
READY_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 15.0
PAYLOAD_READY_LINE = "payload ready"   # gcs.sim.payload logs it once both components are up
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
    """The lowest instance ≥ ``first`` whose PX4 ports, API port and payload ports are all
    free."""
    for i in range(first, MAX_INSTANCE):
        if all(_port_free(p + i) for p in (*PX4_LOCAL_PORTS, API_PORT, *PAYLOAD_PORTS)):
            return i
    raise LinkError(f"no free PX4 instance between {first} and {MAX_INSTANCE - 1} (ports "
                    "14540+I, 18570+I, … all in use): stop other PX4 SITL processes")


def _tail(path: Path, n: int) -> str:
    with contextlib.suppress(OSError):
        lines = path.read_text(errors="replace").splitlines()
        return " | ".join(line.strip() for line in lines[-n:])
    return ""


def _wait_for_line(proc: subprocess.Popen, path: Path, line: str, timeout_s: float,
                   what: str) -> None:
    """Block until ``line`` appears in the console ``path`` of ``proc``; LinkError with the
    console's tail when the process exits first or the time runs out."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise LinkError(f"{what} exited with code {proc.returncode} while starting: "
                            f"{_tail(path, 8)}")
        with contextlib.suppress(OSError):
            if line in path.read_text(errors="replace"):
                return
        time.sleep(0.2)
    raise LinkError(f"{what} not ready after {timeout_s:.0f} s: {_tail(path, 8)}")


def payload_params() -> dict[str, float]:
    """The boot parameters a payload needs: PX4 starts its gimbal manager only when
    MNT_MODE_IN is set at boot (the parameters ``gcs upload`` checks on a vehicle,
    :data:`gcs.upload.PAYLOAD_PARAMS`)."""
    from .upload import PAYLOAD_PARAMS
    return {p.name: p.value for p in PAYLOAD_PARAMS}


@dataclass(frozen=True)
class PayloadOptions:
    """What the simulated camera and gimbal beside PX4 are given (:mod:`gcs.sim.payload`)."""

    photo_dir: Path
    plan_dir: Path | None = None        # camera, ground-truth scene and its frame
    scene: str | None = None            # instead of the plan's: house | lshape | a PLY
    photo_scale: float = 1.0
    drop_every: int = 0                 # fault: every N-th shot acknowledged but lost
    own_link: bool = True               # the camera's own FTP link on CAMERA_FTP_PORT + I


@dataclass
class Payload:
    """``python -m gcs.sim.payload`` beside PX4 instance ``instance``, its log in
    ``log_path``, one ``shot`` record per commanded shot in ``shot_log``."""

    proc: subprocess.Popen
    instance: int
    photo_dir: Path
    shot_log: Path
    log_path: Path
    ftp_port: int | None

    @property
    def ftp_url(self) -> str | None:
        """Where a GCS reaches the camera's own link (MAVSDK URL), None without one."""
        return None if self.ftp_port is None else f"udpout://127.0.0.1:{self.ftp_port}"

    @classmethod
    def start(cls, instance: int, opts: PayloadOptions, *, wait: bool = True,
              ready_timeout_s: float = PAYLOAD_READY_TIMEOUT_S) -> "Payload":
        import sys
        photo_dir = Path(opts.photo_dir).resolve()
        photo_dir.mkdir(parents=True, exist_ok=True)
        log_path = photo_dir.parent / f"{photo_dir.name}_payload.log"
        shot_log = photo_dir.parent / f"{photo_dir.name}_shots.jsonl"
        ftp_port = CAMERA_FTP_PORT + instance if opts.own_link else None
        cmd = [sys.executable, "-m", "gcs.sim.payload", "--instance", str(instance),
               "--photos", str(photo_dir), "--shot-log", str(shot_log),
               "--photo-scale", f"{opts.photo_scale:g}", "--drop-every", str(opts.drop_every)]
        if opts.plan_dir is not None:
            cmd += ["--plan", str(Path(opts.plan_dir).resolve())]
        if opts.scene is not None:
            cmd += ["--scene", opts.scene]
        if ftp_port is not None:
            cmd += ["--ftp-port", str(ftp_port)]
        with open(log_path, "ab") as out:
            proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, cwd=_repo_root())
        log.info("payload for PX4 instance %d (pid %d, photos %s, log %s)", instance, proc.pid,
                 photo_dir, log_path)
        payload = cls(proc, instance, photo_dir, shot_log, log_path, ftp_port)
        if wait:
            try:
                _wait_for_line(proc, log_path, PAYLOAD_READY_LINE, ready_timeout_s, "the payload")
            except BaseException:
                payload.stop()
                raise
        return payload

    def records(self) -> list[dict]:
        """Everything the camera logged so far: ``shot`` and ``repeat`` records."""
        from .flightlog import read_log
        return read_log(self.shot_log)

    def shots(self) -> list[dict]:
        """The ``shot`` records so far (dropped ones with ``dropped`` true)."""
        return [r for r in self.records() if r.get("kind") == "shot"]

    def photos(self) -> list[Path]:
        return sorted(self.photo_dir.glob("*.jpg"))

    def stop(self) -> int | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                log.warning("payload (pid %d) did not stop on SIGTERM; killing it", self.proc.pid)
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


@dataclass
class Sitl:
    """One PX4 SITL process (the kit's ``run`` script in its own process group), and the
    simulated payload beside it when asked for (``payload``).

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
    payload: Payload | None = None

    @property
    def url(self) -> str:
        return api_url(self.instance)

    @classmethod
    def start(cls, home: tuple[float, float, float], *, speed: float = 10.0,
              instance: int | None = None, kit: str | os.PathLike | None = None,
              log_path: os.PathLike | None = None, wait: bool = True,
              ready_timeout_s: float = READY_TIMEOUT_S,
              params: Mapping[str, float] | None = None,
              payload: PayloadOptions | None = None) -> "Sitl":
        """Start PX4 at ``home`` running ×``speed``; with ``wait``, return once PX4 reports it
        is ready for take-off (LinkError with the console's tail otherwise). ``params`` are
        in force from boot (the kit's ``--param``). ``payload``: PX4 also gets
        :func:`payload_params` and, once ready, the simulated camera and gimbal beside it
        (``wait`` is then implied)."""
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
        boot = {**(payload_params() if payload is not None else {}), **(params or {})}
        for name, value in boot.items():
            cmd += ["--param", f"{name}={value:g}"]
        with open(path, "ab") as out:
            proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True)
        log.info("PX4 SITL instance %d at %.7f, %.7f, %.1f m ×%g (pid %d, console %s)", inst,
                 lat, lon, alt, speed, proc.pid, path)
        sitl = cls(proc, inst, (lat, lon, alt), float(speed), path, run, own)
        try:
            if wait or payload is not None:
                sitl.wait_ready(ready_timeout_s)
            if payload is not None:
                sitl.start_payload(payload)
        except BaseException:
            sitl.stop()
            raise
        return sitl

    def start_payload(self, opts: PayloadOptions) -> Payload:
        """(Re)start the simulated camera and gimbal beside this PX4 (the one running before
        is stopped first: a test changes the camera's fault this way). PX4 must have been
        started with :func:`payload_params` for its gimbal manager to run."""
        if self.payload is not None:
            self.payload.stop()
            self.payload = None
        self.payload = Payload.start(self.instance, opts)
        return self.payload

    def console_tail(self, n: int = 8) -> str:
        return _tail(self.log_path, n)

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> None:
        """Block until PX4's console says it is ready for take-off."""
        _wait_for_line(self.proc, self.log_path, READY_LINE, timeout_s, "PX4 SITL")

    def stop(self) -> int | None:
        """The payload first, then SIGTERM to the kit's script (it stops PX4 and removes the
        work folder); the whole process group is killed if that does not end it in time.
        Returns PX4's exit code."""
        if self.payload is not None:
            self.payload.stop()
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
