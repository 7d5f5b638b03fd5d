"""Photos off the vehicle over MAVLink FTP (MAVSDK's ftp plugin).

Files already here with the vehicle's CRC are skipped, a file whose CRC differs (corrupt, torn)
is fetched again, and each download lands in ``.partial/`` first and is renamed only once its
CRC matches, so an interrupted download resumes with the files still missing.

Where the photos are: on a MAVLink camera they are the camera's (component 100, its own FTP
server, reached through the autopilot's routing or on the camera's own link); our simulated
vehicle serves them from the autopilot component. :func:`download_photos` asks the camera that
confirmed the photos first (``component``) and falls back to the autopilot. Pose sidecars
(``.json``) come with their photos; the simulator's rendered label images (``labels/``) too.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import shutil
from pathlib import Path

from .errors import LinkError
from .flightlog import FlightLog

log = logging.getLogger(__name__)

PHOTO_DIR = "photos"                            # DIR/photos/ of a plan directory
PHOTO_SUFFIXES = (".jpg", ".jpeg", ".json")     # photos and their pose sidecars
LABEL_DIR = "labels"                            # simulator only: rendered label images


async def _listing(link, remote_dir: str, attempts: int = 5
                   ) -> tuple[list[tuple[str, int]], list[str]]:
    from mavsdk.asyncio.plugins.ftp import FilesystemEntry, FtpError
    for attempt in range(attempts):  # right after discovery the vehicle's FTP may not answer yet
        try:
            listing = await link.ftp.list_directory(remote_dir)
            break
        except FtpError as exc:
            if attempt == attempts - 1:
                raise LinkError(f"cannot list {remote_dir} on the vehicle over MAVLink FTP "
                                f"({exc.result.name}); does it serve its photos over FTP?"
                                ) from None
            await asyncio.sleep(0.5)
    files = [(e.name, e.size_bytes) for e in listing.entries
             if e.entry_type == FilesystemEntry.EntryType.FILE]
    dirs = [e.name for e in listing.entries
            if e.entry_type == FilesystemEntry.EntryType.DIRECTORY]
    return files, dirs


async def _fetch(link, remote: str, local: Path, size: int) -> str | None:
    """Fetch one file unless an intact copy is here; returns new | refetched | None (skipped)."""
    from mavsdk.asyncio.plugins.ftp import FtpError
    status = "new"
    if local.exists():
        if local.stat().st_size == size and await link.ftp.are_files_identical(
                str(local), remote):
            return None
        status = "refetched"
    part = local.parent / ".partial"
    part.mkdir(parents=True, exist_ok=True)
    tmp = part / local.name
    for attempt in range(3):
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        try:
            # Burst mode measured 6x slower than plain reads against the MAVSDK FTP server.
            async for _ in link.ftp.download(remote, str(part), False):
                pass
            if await link.ftp.are_files_identical(str(tmp), remote):
                os.replace(tmp, local)
                return status
            log.warning("%s: CRC differs after download, fetching again", remote)
        except FtpError as exc:
            log.warning("%s: download failed (%s), attempt %d", remote, exc, attempt + 1)
    raise LinkError(f"could not download {remote} intact after 3 attempts; check the link")


async def download_photos(link, dest: Path, flog: FlightLog | None = None,
                          remote_dir: str = "/", labels: bool = True,
                          component: int | None = None) -> dict:
    """Fetch the vehicle's photos (+ sidecars, + ``labels/`` where the simulator has them) over
    MAVLink FTP into ``dest``. ``component``: the camera that took them, asked first (the
    autopilot if it serves no FTP). Returns counts: listed, new, refetched, skipped, present
    (JPEGs now in ``dest``), and ``component`` (whose storage they came from)."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    source = None
    if component is not None:
        await link.ftp.set_target_compid(component)
        try:
            files, dirs = await _listing(link, remote_dir, attempts=2)
            source = component
        except LinkError:
            log.info("the camera (component %d) serves no FTP; the autopilot's storage then",
                     component)
    if source is None:
        if component is not None:
            await link.ftp.set_target_compid(1)
        files, dirs = await _listing(link, remote_dir)
        source = 1 if component is not None else None
    jobs = [(remote_dir.rstrip("/") + "/" + n, dest / n, sz) for n, sz in sorted(files)
            if n.lower().endswith(PHOTO_SUFFIXES)]
    if labels and LABEL_DIR in dirs:
        lfiles, _ = await _listing(link, remote_dir.rstrip("/") + "/" + LABEL_DIR)
        (dest / LABEL_DIR).mkdir(exist_ok=True)
        jobs += [(f"{remote_dir.rstrip('/')}/{LABEL_DIR}/{n}", dest / LABEL_DIR / n, sz)
                 for n, sz in sorted(lfiles) if n.endswith(".png")]
    counts = {"listed": sum(n.lower().endswith((".jpg", ".jpeg")) for n, _ in files),
              "new": 0, "skipped": 0, "refetched": 0, "present": 0, "component": source}
    for remote, local, size in jobs:
        status = await _fetch(link, remote, local, size)
        is_photo = local.suffix.lower() in (".jpg", ".jpeg")
        if is_photo:
            counts["skipped" if status is None else status] += 1
            counts["present"] += 1
        if status is not None and flog is not None:
            flog.write("download", file=str(local.relative_to(dest)), bytes=size, status=status)
    for d in (dest / ".partial", dest / LABEL_DIR / ".partial"):
        shutil.rmtree(d, ignore_errors=True)
    return counts
