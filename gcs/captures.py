"""Confirmed captures: a photo counts when a camera says it took it, not when the mission passes.

PX4 passes an IMAGE_START_CAPTURE item whether or not a camera is there: it sends the camera a
command (DO_DIGICAM_CONTROL, repeated while unanswered) and flies on. Only the camera knows
whether a photo exists, and a MAVLink camera says so with CAMERA_IMAGE_CAPTURED (index, time,
position, attitude, result, file). :class:`CaptureLedger` matches each of these to the capture
item it belongs to and calls a capture *missed* when its confirmation does not come.

Matching, as a photogrammetrist would check a photo against its planned station:

- only messages from a camera component count (MAV_COMP_ID_CAMERA .. CAMERA6, 100-105): PX4's
  own ``camera_feedback`` echoes its trigger from the autopilot (component 1) as the same
  message, and that proves nothing about a photo — unless the camera's hot-shoe is wired back
  to the autopilot (PX4's ``CAM_CAP_FBACK`` 1): then the autopilot's message is the camera's
  feedback and counts (``autopilot_feedback``);
- a confirmation is matched to an unconfirmed capture item that the vehicle has reached or is
  executing, the one nearest to where the photo was taken; it must be within
  :data:`MATCH_RADIUS_M` of that item's planned station (the waypoint before it). A camera that
  reports no position (lat = lon = 0) is matched to the oldest such item. A confirmation that
  comes before the GCS has heard its item reached (mission progress lags the camera, or the
  GCS's watch began after the first photos) waits and is matched when that item is reached. A
  photo matched to nothing by the sortie's end (taken elsewhere, a manual shot) is logged,
  never counted;
- ``capture_result`` 0 is the camera saying the capture failed: the item is missed at once;
- an item reached without a confirmation for :data:`CONFIRM_TIMEOUT_S` (wall clock: a photo's
  confirmation does not depend on the simulation speed) is *overdue*: shown and logged as
  missed; a confirmation that still arrives later takes it back (``late``). At the sortie's end
  every reached capture without a confirmation is missed for good;
- a confirmation lost on the way (a link gap while the camera worked) is asked for again, as the
  MAVLink camera protocol provides: MAV_CMD_REQUEST_MESSAGE (CAMERA_IMAGE_CAPTURED, image
  index) for the indices missing between those heard, and the next ones after the last, while
  a capture is overdue (:meth:`CaptureLedger.wanted_indices`).

Captures are numbered by the plan (``capture``: 0 .. images-1 in flight order, and
``waypoint``: the plan waypoint it belongs to), so a resumed sortie, a second sortie or a
re-flight of the missed ones (``gcs fly --refly-missed``) all count against the same list.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from planning.geodesy import LocalFrame

from . import mavlink_ids as mav
from . import mission_items as M

log = logging.getLogger(__name__)

CONFIRM_TIMEOUT_S = 8.0           # wall seconds from the item reached to its confirmation
MATCH_RADIUS_M = 6.0              # photo position to its planned station (GNSS + acceptance)


@dataclass
class Capture:
    """One capture item of the sortie on the vehicle and what became of it."""

    mission_seq: int                    # its seq in the mission on the vehicle
    seq: int                            # its seq in the planned sortie (the log's numbering)
    capture: int                        # the plan's capture number (0 .. images-1)
    waypoint: int                       # the plan waypoint it photographs from
    station: tuple[float, float, float]  # planned lat, lon (deg), alt (m AMSL)
    reached_t: float | None = None
    confirmed: dict | None = None       # the "photo" record that confirmed it
    missed: str | None = None           # why, while it is (provisionally) missed

    def record(self) -> dict:
        return {"seq": self.seq, "capture": self.capture, "waypoint": self.waypoint}


def sortie_captures(plan, sorties: list[list[M.RawItem]], k: int, items: list[M.RawItem],
                    origin: list[int | None]) -> list[Capture]:
    """The capture items of ``items`` (sortie ``k`` as uploaded; ``origin`` maps its seqs to the
    planned sortie ``sorties[k]``) with their plan capture numbers and stations."""
    wps = M.capture_waypoints(plan)
    offset = sum(len(M.capture_seqs(s)) for s in sorties[:k])
    number = {seq: offset + n for n, seq in enumerate(M.capture_seqs(sorties[k]))}
    out = []
    for it in items:
        if it.command != M.IMAGE_START_CAPTURE:
            continue
        seq = origin[it.seq] if it.seq < len(origin) else it.seq
        c = number.get(seq)
        if c is None:
            continue
        w = plan.waypoints[wps[c]]
        out.append(Capture(it.seq, seq, c, wps[c], (w.lat_deg, w.lon_deg, w.alt_m)))
    return out


def listed_captures(plan, items: list[M.RawItem], captures: list[int]) -> list[Capture]:
    """The capture items of a mission built for the plan captures ``captures`` in this order
    (:func:`gcs.mission_items.refly_sorties`): its n-th capture item is ``captures[n]``."""
    wps = M.capture_waypoints(plan)
    seqs = M.capture_seqs(items)
    if len(seqs) != len(captures):
        raise ValueError(f"{len(seqs)} capture items for {len(captures)} captures")
    out = []
    for seq, c in zip(seqs, captures):
        w = plan.waypoints[wps[c]]
        out.append(Capture(seq, seq, c, wps[c], (w.lat_deg, w.lon_deg, w.alt_m)))
    return out


def is_camera(component_id: int) -> bool:
    return mav.COMP_ID_CAMERA <= int(component_id) <= mav.COMP_ID_CAMERA6


@dataclass
class CaptureLedger:
    """The capture items of one sortie and their confirmations (see the module docstring).
    ``flog`` gets ``photo`` and ``capture_missed`` records; ``sortie`` is logged with them."""

    captures: list[Capture]
    flog: object = None
    sortie: int = 0
    timeout_s: float = CONFIRM_TIMEOUT_S
    radius_m: float = MATCH_RADIUS_M
    unmatched: list[dict] = field(default_factory=list)
    triggers: int = 0                   # the autopilot's own trigger feedback (not a photo)
    # confirmations not yet matched: (fields, component, heard at), retried as items are reached
    pending: list[tuple[dict, int, float]] = field(default_factory=list)
    indices: set[int] = field(default_factory=set)      # image indices heard (any camera)
    camera: int | None = None           # the component that confirms (re-requests go there)
    image_count: int | None = None      # the camera's CAMERA_CAPTURE_STATUS.image_count
    autopilot_feedback: bool = False    # PX4 CAM_CAP_FBACK 1: the autopilot's feedback counts

    def __post_init__(self) -> None:
        self._by_seq = {c.mission_seq: c for c in self.captures}

    # ------------------------------------------------------------------ what the vehicle says
    def reached(self, mission_seq: int, now: float | None = None) -> Capture | None:
        """The mission passed capture item ``mission_seq`` (its confirmation is now due)."""
        c = self._by_seq.get(mission_seq)
        if c is not None and c.reached_t is None:
            c.reached_t = time.time() if now is None else now
            waiting, self.pending = self.pending, []
            for f, comp, t in waiting:
                self.confirm(f, mission_seq, t, component_id=comp, final=False)
        return c

    def on_message(self, msg, current: int, now: float | None = None) -> Capture | None:
        """A CAMERA_IMAGE_CAPTURED (MAVSDK MavlinkDirect message) while the mission is at item
        ``current``; returns the capture it confirmed, if any."""
        comp = int(getattr(msg, "component_id", 0))
        if not is_camera(comp) and not (self.autopilot_feedback
                                        and comp == mav.COMP_ID_AUTOPILOT):
            self.triggers += 1
            return None
        try:
            f = json.loads(msg.fields_json)
        except (TypeError, ValueError):
            return None
        return self.confirm(f, current, now, component_id=int(msg.component_id))

    def confirm(self, f: dict, current: int, now: float | None = None, *,
                component_id: int = mav.COMP_ID_CAMERA, final: bool = False) -> Capture | None:
        """Match CAMERA_IMAGE_CAPTURED fields ``f`` (MAVLink units) to a capture item; one that
        matches nothing yet waits in ``pending`` (``final``: logged as unmatched instead)."""
        now = time.time() if now is None else now
        if f.get("image_index") is not None and f.get("image_index", -1) >= 0:
            if int(f["image_index"]) in self.indices and not final:
                return None                 # a repeat (answer to a re-request we had)
            self.indices.add(int(f["image_index"]))
        self.camera = component_id
        lat, lon = f.get("lat", 0) / 1e7, f.get("lon", 0) / 1e7
        alt = f.get("alt", 0) / 1000.0
        has_pos = bool(f.get("lat") or f.get("lon"))
        ok = int(f.get("capture_result", 1)) == 1
        open_ = [c for c in self.captures if c.confirmed is None
                 and (c.reached_t is not None or c.mission_seq <= current)]
        best, dist = None, math.nan
        if has_pos and open_:
            # metres in the photo's local tangent plane (planning.geodesy, pyproj)
            enu = LocalFrame.from_origin(lat, lon, alt).to_enu(
                *np.asarray([c.station for c in open_], float).T)
            d = np.linalg.norm(np.atleast_2d(enu), axis=1).tolist()
            i = min(range(len(d)), key=d.__getitem__)
            if d[i] <= self.radius_m:
                best, dist = open_[i], d[i]
        elif open_:
            best = min(open_, key=lambda c: c.mission_seq)
        rec = {"sortie": self.sortie, "image_index": f.get("image_index"),
               "file": f.get("file_url") or None, "component": component_id,
               "lat_deg": lat if has_pos else None, "lon_deg": lon if has_pos else None,
               "alt_m": alt if has_pos else None, "ok": ok}
        if best is None and not final:
            self.pending.append((f, component_id, now))
            if f.get("image_index") is not None:
                self.indices.discard(int(f["image_index"]))
            return None
        if best is None:
            rec["matched"] = False
            self.unmatched.append(rec)
            self._write("photo", **rec)
            log.warning("a photo (index %s) matches no capture item in reach", f.get("image_index"))
            return None
        rec.update(best.record(), distance_m=None if math.isnan(dist) else round(dist, 2),
                   after_s=None if best.reached_t is None else round(now - best.reached_t, 3))
        if not ok:
            best.missed = "the camera reported the capture as failed"
            self._write("capture_missed", sortie=self.sortie, **best.record(), why=best.missed)
            self._write("photo", matched=True, **rec)
            return None
        if best.missed is not None:
            rec["late"] = True
        best.missed = None
        best.confirmed = rec
        self._write("photo", matched=True, **rec)
        return best

    def tick(self, now: float | None = None) -> list[Capture]:
        """Captures that became overdue now (logged ``capture_missed``, provisionally)."""
        now = time.time() if now is None else now
        late = [c for c in self.captures if c.confirmed is None and c.missed is None
                and c.reached_t is not None and now - c.reached_t > self.timeout_s]
        for c in late:
            c.missed = f"no confirmation from the camera within {self.timeout_s:.0f} s"
            self._write("capture_missed", sortie=self.sortie, **c.record(), why=c.missed)
            log.warning("capture %d (item %d) not confirmed by the camera", c.capture, c.seq)
        return late

    def unconfirmed(self, *, ended: bool = False) -> int:
        """Captures overdue (``ended``: every reached one without a confirmation)."""
        return sum(c.confirmed is None and c.reached_t is not None
                   and (ended or c.missed is not None) for c in self.captures)

    def wanted_indices(self, limit: int = 8, *, ended: bool = False) -> list[int]:
        """Image indices worth asking the camera for again while a capture is overdue: those
        missing between the indices heard and the next ones after the last (as many as
        captures are overdue). When nothing was heard, the camera's own count
        (CAMERA_CAPTURE_STATUS ``image_count``, asked for first) gives the last indices it
        used; without it, none."""
        overdue = self.unconfirmed(ended=ended)
        if not overdue:
            return []
        if not self.indices:
            if not self.image_count:
                return []
            # the count may lag the camera's last photo by one (it is sent with each photo)
            n = self.image_count
            return list(range(max(0, n - overdue), n + 1))[-limit:]
        lo, hi = min(self.indices), max(self.indices)
        gaps = [i for i in range(lo, hi) if i not in self.indices]
        return (gaps + list(range(hi + 1, hi + 1 + overdue)))[:limit]

    def close(self) -> None:
        """The sortie is over: every reached capture still unconfirmed is missed; photos
        that never matched a capture are logged as unmatched."""
        waiting, self.pending = self.pending, []
        for f, comp, t in waiting:
            self.confirm(f, -1, t, component_id=comp, final=True)
        for c in self.captures:
            if c.reached_t is not None and c.confirmed is None and c.missed is None:
                c.missed = "no confirmation from the camera before the sortie ended"
                self._write("capture_missed", sortie=self.sortie, **c.record(), why=c.missed)

    # ------------------------------------------------------------------ what the operator sees
    @property
    def confirmed(self) -> int:
        return sum(c.confirmed is not None for c in self.captures)

    @property
    def missed(self) -> list[Capture]:
        return [c for c in self.captures if c.missed is not None and c.confirmed is None]

    def _write(self, kind: str, **fields) -> None:
        if self.flog is not None:
            self.flog.write(kind, **fields)


def missed_captures(records: list[dict]) -> list[int]:
    """The plan's capture numbers that a flight log shows reached but never confirmed: over
    every run since the plan was last flown from the start (re-flights included), a capture
    confirmed once is taken."""
    fresh = [i for i, r in enumerate(records) if r["kind"] == "session"
             and not r.get("resume") and not r.get("refly")]
    records = records[fresh[-1]:] if fresh else records
    missed = {r["capture"] for r in records if r["kind"] == "capture_missed"
              and r.get("capture") is not None}
    confirmed = {r["capture"] for r in records if r["kind"] == "photo" and r.get("matched")
                 and r.get("ok", True) and r.get("capture") is not None}
    return sorted(missed - confirmed)
