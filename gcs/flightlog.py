"""The flight log: one JSON object per line, written and flushed as it happens.

Every record has ``t`` (UNIX time, s) and ``kind``; the rest depends on the kind:

=================  ==========================================================================
kind               fields
=================  ==========================================================================
session            plan, url, sorties, images, resume (start of one `gcs fly` run), refly (the
                   plan capture numbers a `--refly-missed` run takes again, else null)
vehicle            what the vehicle reports (autopilot, components, …) and the ready gates
sortie_start       sortie, items, captures, estimated_s, start_seq
upload             sortie, mission_items, fence_items, upload_s, verify_s
params             name → value read back of each parameter pushed (None: the vehicle has none)
telemetry          lat_deg, lon_deg, alt_m (AMSL), rel_alt_m, ground_speed_m_s, battery_pct,
                   mode, armed, in_air, current (mission item), vehicle_clock_s (the vehicle's
                   SYSTEM_TIME: simulated time on PX4 SITL and our simulator)
item               sortie, seq, command (a mission item reached/completed); inferred=true when
                   it was completed while the link was down
capture            sortie, seq, n (capture items passed so far in this sortie), capture (the
                   plan's capture number): the mission passed a capture item — not a photo
photo              a camera's CAMERA_IMAGE_CAPTURED: sortie, image_index, file, component,
                   lat_deg, lon_deg, alt_m, ok, matched; when matched also seq, capture,
                   waypoint, distance_m (to the planned station), after_s (after the item was
                   passed), late (after it had been called missed)
capture_missed     sortie, seq, capture, waypoint, why: no photo confirmed for that capture
                   (in flight provisionally: a late confirmation takes it back)
status_text        severity, text (from the vehicle)
event              level, name, text: a PX4 event of level warning or worse (PX4 says some
                   things only as events)
failsafe           sortie, cause (gps_lost, battery_low / _critical / _emergency,
                   datalink_lost, geofence, mode_taken), what, said (PX4's words), mode (its
                   reaction), reaction, heard_t (when PX4's report arrived), said_after_s,
                   current, seq, captures: PX4's failsafe as the GCS named it
link_lost          last_heard_t
link_restored      gap_s
action             name (hold, resume, rtl, land, …), reason
sortie_end         sortie, reached, captures (photos confirmed), captures_reached, missed
                   (capture numbers), flight_s (wall), vehicle_flight_s (vehicle clock),
                   interrupted; when interrupted also cause, failsafe (the record above),
                   resume_item [sortie, seq], captures_confirmed, captures_planned
download           file, bytes, status (new | resumed | refetched | skipped)
summary            the dict `gcs fly` returns
warning            message (a pre-flight concern that does not stop the flight)
error              message
=================  ==========================================================================

A process killed mid-flight loses nothing already written: each record is flushed to the OS
when written (and ``fsync``-ed for every record except telemetry). :func:`read_log` ignores a
torn last line.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from pathlib import Path

log = logging.getLogger(__name__)

LOG_NAME = "flight_log.jsonl"


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    return v


class FlightLog:
    """Append-only JSON-lines writer; use as a context manager."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "a", encoding="utf-8")

    def write(self, kind: str, **fields) -> dict:
        rec = {"t": round(time.time(), 3), "kind": kind, **_clean(fields)}
        self._f.write(json.dumps(rec, separators=(",", ":")) + "\n")
        self._f.flush()
        if kind != "telemetry":
            os.fsync(self._f.fileno())
        return rec

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            os.fsync(self._f.fileno())
            self._f.close()

    def __enter__(self) -> "FlightLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_log(path: str | Path) -> list[dict]:
    """All complete records of a log (a torn last line, from a kill mid-write, is skipped)."""
    out = []
    p = Path(path)
    if not p.exists():
        return out
    for line in p.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            log.warning("%s: skipping a torn line", p)
    return out


def without_reflights(records: list[dict]) -> list[dict]:
    """The records of the plan's own runs: those of ``--refly-missed`` runs (their own sorties,
    their own numbering) left out."""
    out, keep = [], True
    for r in records:
        if r["kind"] == "session":
            keep = not r.get("refly")
        if keep:
            out.append(r)
    return out


def resume_point(records: list[dict]) -> tuple[int, int] | None:
    """(sortie, next item seq) to continue a plan's flight from its log, or None when the last
    run finished every sortie (or nothing was logged).

    The latest ``sortie_start`` decides: ended without interruption → the next sortie from its
    start; interrupted or never ended (GCS stopped) → that sortie, one past its last reached item
    (seqs of the planned sortie, also across earlier resumes).
    """
    records = without_reflights(records)
    if any(r["kind"] == "summary" and r.get("complete") for r in records[-1:]):
        return None
    # Only the runs since the plan was last flown from the start.
    fresh = [i for i, r in enumerate(records) if r["kind"] == "session" and not r.get("resume")]
    records = records[fresh[-1]:] if fresh else records
    starts = [i for i, r in enumerate(records) if r["kind"] == "sortie_start"]
    if not starts:
        return None
    i = starts[-1]
    k = records[i]["sortie"]
    ends = [r for r in records[i:] if r["kind"] == "sortie_end" and r["sortie"] == k]
    if ends and not ends[-1].get("interrupted"):
        return k + 1, 0
    # Items reached in this sortie since it was first started (resumes log planned seqs).
    first = next(j for j in starts if records[j]["sortie"] == k)
    reached = [r["seq"] for r in records[first:] if r["kind"] == "item"
               and r.get("sortie") == k and r.get("seq") is not None]
    return k, (max(reached) + 1 if reached else 0)
