"""The simulated vehicle's camera: render the scene from the current pose, save a geotagged JPEG.

Photos are rendered with ``simworld.render.render`` from the ground-truth scene and
written by ``planning.proxy.photos.write_image`` — the same format as every other photo in the
project: JPEG with GPS EXIF (what ``gcs proxy`` reads), a JSON pose sidecar, and the rendered
label image in ``labels/`` (ground truth only a simulator has; ``gcs proxy --labels-from-render``
uses it). A simulator started without a scene (no ``--scene``, a plan without ground truth)
has nothing to photograph: its photos are grey frames labelled "NO SCENE" with the pose
written on them, so a flight still shows where each was taken.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from planning.camera import CameraIntrinsics
from planning.geodesy import LocalFrame
from simworld import synthetic
from planning.proxy.photos import write_image
from simworld.render import render

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PhotoPose:
    """Where a photo is taken: ENU in the scene frame and the camera angles."""

    index: int
    enu_m: tuple[float, float, float]
    yaw_deg: float               # camera heading, clockwise from north
    pitch_deg: float             # 0 horizontal, -90 nadir


def load_scene(spec: str | Path | None):
    """A SyntheticScene from a name ("house", "lshape") or a ground-truth PLY path; None → None."""
    if spec is None:
        return None
    p = Path(str(spec))
    if p.suffix.lower() == ".ply":
        return synthetic.SyntheticScene.from_ply(p)
    return synthetic.build_scene(str(spec))


def scaled(camera: CameraIntrinsics, scale: float) -> CameraIntrinsics:
    """The same camera with ``scale`` times the pixels (same field of view)."""
    if scale == 1.0:
        return camera
    return replace(camera, image_width_px=max(16, round(camera.image_width_px * scale)),
                   image_height_px=max(16, round(camera.image_height_px * scale)))


def render_photo(scene, camera: CameraIntrinsics, pose: PhotoPose
                 ) -> tuple[np.ndarray, np.ndarray | None]:
    """(h, w, 3) uint8 image and (h, w) labels; without a scene a "NO SCENE" frame and None."""
    if scene is None:
        return no_scene_frame(camera, pose), None
    r = render(scene, camera, np.asarray(pose.enu_m, float), pose.yaw_deg, pose.pitch_deg)
    return r.rgb, r.labels


def no_scene_frame(camera: CameraIntrinsics, pose: PhotoPose) -> np.ndarray:
    img = Image.new("RGB", (camera.image_width_px, camera.image_height_px), (90, 90, 90))
    d = ImageDraw.Draw(img)
    e = pose.enu_m
    lines = ["NO SCENE (simulator started without one)", f"photo {pose.index}",
             f"ENU {e[0]:.1f} {e[1]:.1f} {e[2]:.1f} m",
             f"yaw {pose.yaw_deg:.0f} pitch {pose.pitch_deg:.0f}"]
    for k, line in enumerate(lines):
        d.text((4, 4 + 12 * k), line, fill=(255, 255, 0))
    return np.asarray(img)


def photo_name(index: int) -> str:
    return f"IMG_{index:05d}.jpg"


def take_photo(scene, camera: CameraIntrinsics, pose: PhotoPose, frame: LocalFrame,
               folder: Path) -> Path:
    """Render and write ``folder/IMG_nnnnn.jpg`` (+ sidecar, labels); returns the JPEG path."""
    rgb, labels = render_photo(scene, camera, pose)
    return write_image(folder, photo_name(pose.index), rgb, pose.enu_m, pose.yaw_deg,
                       pose.pitch_deg, camera, frame, labels=labels)
