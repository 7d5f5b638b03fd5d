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
import math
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


def attitude_quaternion(yaw_deg: float, pitch_deg: float, roll_deg: float = 0.0
                        ) -> tuple[float, float, float, float]:
    """(w, x, y, z) of the camera's attitude in NED (MAVLink's CAMERA_IMAGE_CAPTURED ``q``):
    yaw clockwise from north, then pitch (negative: down), then roll (Z-Y-X Tait-Bryan)."""
    y, p, r = (math.radians(a) / 2 for a in (yaw_deg, pitch_deg, roll_deg))
    cy, sy, cp, sp, cr, sr = (math.cos(y), math.sin(y), math.cos(p), math.sin(p), math.cos(r),
                              math.sin(r))
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


async def announce_photo(cam_server, fields: dict) -> None:
    """CAMERA_IMAGE_CAPTURED ``fields`` (MAVLink units) announced by MAVSDK's CameraServer, which
    then also counts the photo in its CAMERA_CAPTURE_STATUS ``image_count`` (a GCS that heard no
    confirmation asks for that count first)."""
    from mavsdk.asyncio.plugins.camera_server import (CameraFeedback, CaptureInfo, Position,
                                                      Quaternion)
    await cam_server.respond_take_photo(CameraFeedback.OK, CaptureInfo(
        position=Position(fields["lat"] / 1e7, fields["lon"] / 1e7, fields["alt"] / 1000.0,
                          fields["relative_alt"] / 1000.0),
        attitude_quaternion=Quaternion(*fields["q"]), time_utc_us=int(fields["time_utc"]),
        is_success=bool(fields.get("capture_result", 1)), index=int(fields["image_index"]),
        file_url=fields["file_url"]))


async def serve_capture_requests(direct, captured: dict[int, dict], system_id: int,
                                 component_id: int) -> None:
    """Answer a GCS that lost a confirmation and asks for it again (MAV_CMD_REQUEST_MESSAGE,
    CAMERA_IMAGE_CAPTURED, image index), as the MAVLink camera protocol allows, from
    ``captured`` (image index → fields). MAVSDK's CameraServer acks such a request itself (it
    knows no such message); this sends the message."""
    import json

    from mavsdk.asyncio.plugins.mavlink_direct_server import MavlinkMessage

    from .. import mavlink_ids as mav
    async for msg in direct.subscribe_command(mav.REQUEST_MESSAGE):
        f = json.loads(msg.fields_json)
        if int(f.get("param1", 0)) != mav.MSG_ID_CAMERA_IMAGE_CAPTURED:
            continue
        fields = captured.get(int(f.get("param2", -1)))
        if fields is None:
            continue
        try:
            await direct.send_message(MavlinkMessage(
                message_name="CAMERA_IMAGE_CAPTURED", system_id=system_id,
                component_id=component_id, target_system_id=0, target_component_id=0,
                fields_json=json.dumps(fields)))
        except Exception:                   # noqa: BLE001 - a lost answer is asked for again
            log.warning("could not send CAMERA_IMAGE_CAPTURED %s again", f.get("param2"))


def photo_name(index: int) -> str:
    return f"IMG_{index:05d}.jpg"


def take_photo(scene, camera: CameraIntrinsics, pose: PhotoPose, frame: LocalFrame,
               folder: Path) -> Path:
    """Render and write ``folder/IMG_nnnnn.jpg`` (+ sidecar, labels); returns the JPEG path."""
    rgb, labels = render_photo(scene, camera, pose)
    return write_image(folder, photo_name(pose.index), rgb, pose.enu_m, pose.yaw_deg,
                       pose.pitch_deg, camera, frame, labels=labels)
