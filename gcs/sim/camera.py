"""The simulated vehicle's camera: render the scene from the current pose, save a geotagged JPEG.

Photos are rendered with ``planning.scene.render.render`` from the ground-truth scene (imported
lazily: the simulator also runs without a scene). Without a scene, or where the renderer is
missing, a clearly labelled PLACEHOLDER image with the pose written on it is saved instead.

EXIF (piexif), as a drone camera writes it, so ``gcs proxy`` can read the photos:
GPSLatitude/Longitude/Altitude (AMSL), GPSImgDirection (camera yaw, true north), FocalLength and
the 35 mm equivalent, DateTimeOriginal, and an ImageDescription holding the full pose as JSON
(``{"yaw_deg", "pitch_deg", "enu_m", "lat_deg", "lon_deg", "alt_m", "index", "placeholder"}``).
"""

from __future__ import annotations

import io
import json
import logging
import time
from dataclasses import dataclass, replace
from fractions import Fraction
from pathlib import Path

import numpy as np
import piexif
from PIL import Image, ImageDraw

from planning.camera import CameraIntrinsics
from planning.io_util import write_bytes

log = logging.getLogger(__name__)

JPEG_QUALITY = 90


@dataclass(frozen=True)
class PhotoPose:
    """Where a photo was taken: geodetic position, ENU in the scene frame, camera angles."""

    index: int
    lat_deg: float
    lon_deg: float
    alt_m: float                 # AMSL
    enu_m: tuple[float, float, float]
    yaw_deg: float               # camera heading, clockwise from north
    pitch_deg: float             # 0 horizontal, -90 nadir
    time_utc_s: float


def load_scene(spec: str | Path | None):
    """A SyntheticScene from a name ("house", "lshape") or a ground-truth PLY path; None → None."""
    if spec is None:
        return None
    try:
        from planning.scene import synthetic
    except ImportError as exc:          # the scene module is another engineer's, may be absent
        log.warning("no scene module (%s): photos will be placeholders", exc)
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


def render_rgb(scene, camera: CameraIntrinsics, pose: PhotoPose) -> tuple[np.ndarray, bool]:
    """(h, w, 3) uint8 image and whether it is a placeholder."""
    if scene is not None:
        try:
            from planning.scene.render import render
        except ImportError as exc:
            log.warning("no renderer (%s): placeholder photo", exc)
        else:
            return render(scene, camera, np.asarray(pose.enu_m, float), pose.yaw_deg,
                          pose.pitch_deg).rgb, False
    return _placeholder(camera, pose), True


def _placeholder(camera: CameraIntrinsics, pose: PhotoPose) -> np.ndarray:
    img = Image.new("RGB", (camera.image_width_px, camera.image_height_px), (90, 90, 90))
    d = ImageDraw.Draw(img)
    lines = ["PLACEHOLDER - no scene/renderer", f"photo {pose.index}",
             f"lat {pose.lat_deg:.6f} lon {pose.lon_deg:.6f}", f"alt {pose.alt_m:.1f} m AMSL",
             f"yaw {pose.yaw_deg:.0f} pitch {pose.pitch_deg:.0f}"]
    for k, line in enumerate(lines):
        d.text((4, 4 + 12 * k), line, fill=(255, 255, 0))
    return np.asarray(img)


def _rational(x: float, den: int = 10000) -> tuple[int, int]:
    f = Fraction(x).limit_denominator(den)
    return f.numerator, f.denominator


def _dms(deg: float) -> tuple[tuple[int, int], tuple[int, int], tuple[int, int]]:
    deg = abs(deg)
    d = int(deg)
    m = int((deg - d) * 60)
    s = (deg - d - m / 60) * 3600
    return (d, 1), (m, 1), (int(round(s * 10000)), 10000)


def exif_bytes(camera: CameraIntrinsics, pose: PhotoPose, placeholder: bool) -> bytes:
    stamp = time.strftime("%Y:%m:%d %H:%M:%S", time.gmtime(pose.time_utc_s))
    desc = json.dumps({"index": pose.index, "lat_deg": pose.lat_deg, "lon_deg": pose.lon_deg,
                       "alt_m": pose.alt_m, "enu_m": list(pose.enu_m), "yaw_deg": pose.yaw_deg,
                       "pitch_deg": pose.pitch_deg, "placeholder": placeholder})
    f35 = camera.focal_length_mm * 36.0 / camera.sensor_width_mm
    exif = {
        "0th": {piexif.ImageIFD.Make: b"gcs-sim", piexif.ImageIFD.Model: b"simulated camera",
                piexif.ImageIFD.ImageDescription: desc.encode(),
                piexif.ImageIFD.DateTime: stamp.encode()},
        "Exif": {piexif.ExifIFD.DateTimeOriginal: stamp.encode(),
                 piexif.ExifIFD.FocalLength: _rational(camera.focal_length_mm),
                 piexif.ExifIFD.FocalLengthIn35mmFilm: int(round(f35)),
                 piexif.ExifIFD.PixelXDimension: camera.image_width_px,
                 piexif.ExifIFD.PixelYDimension: camera.image_height_px},
        "GPS": {piexif.GPSIFD.GPSVersionID: (2, 3, 0, 0),
                piexif.GPSIFD.GPSLatitudeRef: b"N" if pose.lat_deg >= 0 else b"S",
                piexif.GPSIFD.GPSLatitude: _dms(pose.lat_deg),
                piexif.GPSIFD.GPSLongitudeRef: b"E" if pose.lon_deg >= 0 else b"W",
                piexif.GPSIFD.GPSLongitude: _dms(pose.lon_deg),
                piexif.GPSIFD.GPSAltitudeRef: 0 if pose.alt_m >= 0 else 1,
                piexif.GPSIFD.GPSAltitude: _rational(abs(pose.alt_m), 1000),
                piexif.GPSIFD.GPSImgDirectionRef: b"T",
                piexif.GPSIFD.GPSImgDirection: _rational(pose.yaw_deg % 360.0, 100)},
    }
    return piexif.dump(exif)


def photo_name(index: int) -> str:
    return f"IMG_{index:05d}.jpg"


def take_photo(scene, camera: CameraIntrinsics, pose: PhotoPose, folder: Path) -> Path:
    """Render and write ``folder/IMG_nnnnn.jpg`` atomically; returns its path."""
    rgb, placeholder = render_rgb(scene, camera, pose)
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, "JPEG", quality=JPEG_QUALITY,
                              exif=exif_bytes(camera, pose, placeholder))
    path = Path(folder) / photo_name(pose.index)
    write_bytes(path, buf.getvalue())
    return path


def read_pose(path: Path) -> dict:
    """The pose JSON and GPS position of a photo written by :func:`take_photo`."""
    ex = piexif.load(str(path))
    pose = json.loads(ex["0th"][piexif.ImageIFD.ImageDescription].decode())
    g = ex["GPS"]

    def deg(v, ref):
        d = sum(n / dd / 60 ** k for k, (n, dd) in enumerate(v))
        return -d if ref in (b"S", b"W") else d

    pose["exif_lat_deg"] = deg(g[piexif.GPSIFD.GPSLatitude], g[piexif.GPSIFD.GPSLatitudeRef])
    pose["exif_lon_deg"] = deg(g[piexif.GPSIFD.GPSLongitude], g[piexif.GPSIFD.GPSLongitudeRef])
    n, d = g[piexif.GPSIFD.GPSAltitude]
    pose["exif_alt_m"] = n / d * (-1 if g[piexif.GPSIFD.GPSAltitudeRef] == 1 else 1)
    return pose
