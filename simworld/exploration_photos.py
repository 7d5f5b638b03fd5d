"""Photos of an exploration flight rendered from a synthetic scene's ground truth.

``gcs render-exploration`` (and the tests, the operator app's simulated site) use it so the
photos → proxy path can run without a vehicle: every capture waypoint of a plan is rendered
(:mod:`simworld.render`), written as a JPEG with GPS EXIF and a pose sidecar
(:func:`planning.proxy.photos.write_image`, the same format the vehicle's photos have), plus the
rendered label image under ``labels/`` for ``gcs proxy --labels-from-render``.
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from pathlib import Path

import numpy as np

from planning.config import Mission
from planning.errors import InputError


def scene_for(mission: Mission, scene_name: str | None):
    """The ground truth to render: a built-in scene by name, else the mission's
    ``[scene] ground_truth`` file."""
    from .synthetic import SyntheticScene, build_scene

    if scene_name:
        return build_scene(scene_name)
    if mission.scene.ground_truth is None:
        raise InputError("no ground truth to render: give --scene NAME or set [scene] "
                         "ground_truth in the mission", source=str(mission.path),
                         key="scene.ground_truth")
    return SyntheticScene.from_ply(mission.scene.ground_truth)


@contextlib.contextmanager
def folder_swap(out: Path):
    """Yield a temp folder next to ``out``; on success it replaces ``out`` whole."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        yield tmp
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
            out.rename(old / out.name)
            tmp.rename(out)
            shutil.rmtree(old)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def render_exploration(mission: Mission, plan, out: str | Path, scene_name: str | None,
                       gps_noise_m: float = 0.0, seed: int = 0) -> int:
    """Render the capture waypoints of ``plan`` (a Plan or plan.json mapping) into ``out``
    (JPEG + sidecar + labels/)."""
    from planning.plan_file import as_plan
    from planning.proxy.photos import write_image
    from .render import render_poses
    from planning.semantics.voting import NO_LABEL

    scene = scene_for(mission, scene_name)
    frame = mission.frame
    pos, yaw, pitch = as_plan(plan).captures()
    if len(pos) == 0:
        raise InputError("the plan has no capture waypoints", key="waypoints")
    if not 0.0 <= gps_noise_m <= 100.0:
        raise InputError(f"{gps_noise_m} out of range; allowed 0 .. 100 m", key="--gps-noise")
    rng = np.random.default_rng(seed)
    with folder_swap(Path(out)) as tmp:
        # Frames render on threads, in order; the files are written here (pyproj's transformer
        # in write_image is not thread-safe), and the GNSS noise is drawn in photo order.
        frames = render_poses(scene, mission.camera, zip(pos, yaw, pitch))
        for i, (res, c, y, p) in enumerate(zip(frames, pos, yaw, pitch)):
            # Pixels that hit nothing carry no label (not "other"): they cast no vote.
            labels = np.where(np.isfinite(res.depth), res.labels, NO_LABEL).astype(np.uint8)
            # Consumer GNSS error on the recorded position (the photo is taken at the truth).
            gps = c + (rng.normal(0.0, gps_noise_m, 3) if gps_noise_m > 0 else 0.0)
            write_image(tmp, f"img_{i:04d}.jpg", res.rgb, gps, y, p, mission.camera, frame,
                        labels=labels)
    return len(pos)
