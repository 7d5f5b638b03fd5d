"""After the flight: the holes its photos leave, and a follow-up plan that flies them
(``gcs followup``; issue 28).

:func:`plan_followup` reads the flown plan (DIR/plan.json: its mission, the restricted metres
it used) and the photos downloaded after it (DIR/photos/ by default: position from EXIF GPS,
attitude from the sidecar or the drone's XMP gimbal angles), scores every target surface point
from the photos *as taken* (:mod:`planning.plan.holes`), and plans a follow-up sortie over the
holes (:func:`planning.pipeline.plan_followup`, the photos already taken counting towards them):
OUT/plan.json like any plan (checked; upload
and fly it as usual), OUT/holes.json (the counts by reason and part), OUT/holes.npz (per
point). What no safe viewpoint can close is reported, never planned for.

The holes are predicted from the poses, not measured by stereo: they are what the photos
cannot give (missing, mis-aimed or never taken photos, a sortie cut short). Stereo's own
failures among the covered points (texture, light) need the dense check of the photos, which
this step does not run yet.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

Progress = Callable[[str], None]

HOLES_JSON = "holes.json"
HOLES_NPZ = "holes.npz"


@dataclass(frozen=True)
class FollowupOutput:
    """What :func:`plan_followup` wrote: ``holes`` (holes.json's content), ``plan`` the
    follow-up's plan.json (None when there is nothing to fly: no holes, or none a safe
    viewpoint can close) and the folder ``out``."""

    out: Path
    holes: dict
    plan: dict | None


def photo_poses(photo_dir: Path, mission) -> tuple[list[str], np.ndarray, np.ndarray,
                                                   np.ndarray]:
    """(names, positions ENU (k, 3), yaw (k,), pitch (k,)) of the photos in ``photo_dir`` in
    the mission's frame; InputError naming a photo whose camera attitude is unknown (no
    sidecar and no drone XMP): without it the photo cannot be scored."""
    from planning.errors import InputError
    from planning.proxy import photos as I

    names, pos, yaw, pitch = [], [], [], []
    for p in I.list_images(photo_dir):
        pose = I.read_pose(p, mission.frame)
        if pose.yaw_deg is None or pose.pitch_deg is None:
            raise InputError("no camera attitude: neither a pose sidecar (NAME.json) nor the "
                             "drone's XMP gimbal angles (DJI / Parrot); the follow-up needs "
                             "where each photo looked", source=str(p))
        names.append(p.name)
        pos.append(pose.position_enu)
        yaw.append(pose.yaw_deg)
        pitch.append(pose.pitch_deg)
    return names, np.array(pos), np.array(yaw), np.array(pitch)


def plan_followup(plan_dir: Path, out: Path, *, photo_dir: Path | None = None,
                  min_directions: int | None = None, budget_m: float | None = None,
                  progress: Progress | None = None) -> FollowupOutput:
    """Score the photos of the flight of ``plan_dir`` (``photo_dir``, default DIR/photos/) and
    plan the follow-up into ``out`` (module docstring). ``min_directions``: usable directions
    that cover a point (default :data:`planning.plan.holes.MIN_DIRECTIONS`); ``budget_m``: the
    follow-up's length budget (default the mission's L_eucl). Raises PlanningError (the input's
    file, key and what is allowed) before writing anything."""
    from planning import labels as L
    from planning.config import load_mission
    from planning.errors import InputError
    from planning.io_util import atomic_path, check_output_dir, write_json
    from planning.plan import holes as H
    from planning.plan_file import read_plan_dir

    say = progress or (lambda stage: None)
    plan_dir = Path(plan_dir)
    flown = read_plan_dir(plan_dir)
    doc = flown.doc
    mission_path = Path(doc.get("mission_file") or "")
    if not mission_path.is_file():
        raise InputError(f"the plan's mission file {str(mission_path)!r} is not there; the "
                         "follow-up plans on the flown plan's mission",
                         source=str(plan_dir / "plan.json"), key="mission_file")
    mission = load_mission(mission_path)
    photo_dir = Path(photo_dir) if photo_dir is not None else plan_dir / "photos"
    check_output_dir(out, inputs=(mission_path, plan_dir / "plan.json"))
    names, pos, yaw, pitch = photo_poses(photo_dir, mission)
    if min_directions is not None and not 1 <= min_directions <= 5:
        raise InputError(f"{min_directions} out of range; allowed 1..5 (observation "
                         "segments)", key="--min-directions")

    from planning import pipeline as P
    from planning.viewpoints.visibility import views_for_poses

    say("the site")
    site = P.prepare(mission)
    say(f"scoring {len(names)} photos")
    req = mission.requirements
    views = views_for_poses(pos, yaw, pitch, site.target.points, site.target.normals,
                            site.occluder, mission.camera, mission.d_max_m, req.alpha_min_deg,
                            req.alpha_max_deg)
    holes = H.find_holes(views, np.arange(len(names)), req.views_per_point,
                         site.target.normals, min_directions or H.MIN_DIRECTIONS)
    used = {L.parse(k): float(v)
            for k, v in doc["metrics"].get("restricted_length_m", {}).items()}
    summary = {"plan": str(plan_dir / "plan.json"), "photos": str(photo_dir),
               "photos_scored": len(names), **holes.summary()}
    result = None
    unreachable = np.zeros(len(holes.mask), bool)
    if holes.mask.any():
        say("planning the follow-up")
        fu = P.plan_followup(mission, holes.mask, used, budget_m=budget_m, progress=say,
                             taken=(pos, yaw, pitch))
        result, unreachable = fu.result, fu.unreachable
        summary["unreachable"] = int(unreachable.sum())
        summary["unreachable_by_part"] = {
            H.PARTS[p]: int((unreachable & (holes.part == p)).sum())
            for p in H.PARTS if (unreachable & (holes.part == p)).any()}
        if result is not None:
            summary["followup"] = str(Path(out) / "plan.json")
    # Written once everything is known, the plan (what others read) last.
    with atomic_path(Path(out) / HOLES_NPZ) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, surface_points=site.target.points,
                            surface_normals=site.target.normals, reason=holes.reason,
                            part=holes.part, certainty=holes.certainty,
                            directions=holes.segments, unreachable=unreachable)
    write_json(Path(out) / HOLES_JSON, summary)
    if result is not None:
        P.write_plan_dir(out, result)
    return FollowupOutput(Path(out), summary, None if result is None else result.plan)
