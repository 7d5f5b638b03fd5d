"""Pinhole camera model and the pose conventions shared by planner, renderer and link.

Conventions (everywhere in this project):
- world frame: local ENU, metres (x east, y north, z up);
- ``yaw_deg``: heading of the optical axis, clockwise from north (0 = north, 90 = east);
- ``pitch_deg``: elevation of the optical axis, 0 = horizontal, -90 = nadir (gimbal pitch);
- roll is always 0 (paper §3.3: axis-aligned camera views);
- camera frame: OpenCV, x right, y down, z forward; pixel (u, v) with u to the right and v down,
  origin at the top-left corner of the top-left pixel.

The paper writes the look-at → Euler conversion for its own axis order (θ = asin(-n_y),
ψ = atan(n_x / n_z)); in ENU with the conventions above the same idea reads
``yaw = atan2(n_east, n_north)``, ``pitch = asin(n_up)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .errors import InputError

# Allowed values of each camera field (inclusive), wherever a camera comes from (mission file,
# plan.json, an imported plan's CameraCalc, code): from a phone sensor to medium format, and
# images no smaller than the 16 px the renderer still resolves.
CAMERA_LIMITS: dict[str, tuple[float, float]] = {
    "sensor_width_mm": (1.0, 100.0), "sensor_height_mm": (1.0, 100.0),
    "focal_length_mm": (1.0, 1000.0),
    "image_width_px": (16, 100_000), "image_height_px": (16, 100_000)}


@dataclass(frozen=True)
class CameraIntrinsics:
    """A frame camera, validated on construction (:data:`CAMERA_LIMITS`; InputError naming
    ``camera.<field>``, which the readers complete with their file).

    Pixels are taken as square with the pitch of the sensor width (22.2 mm / 750 px); the
    vertical field of view follows from the image height in those pixels.
    """

    sensor_width_mm: float
    sensor_height_mm: float
    focal_length_mm: float
    image_width_px: int
    image_height_px: int

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            lo, hi = CAMERA_LIMITS[f.name]
            key = f"camera.{f.name}"
            if f.name.endswith("_px"):
                if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                    raise InputError(f"{v!r} is not an integer", key=key)
            elif isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                    or not math.isfinite(v):
                raise InputError(f"{v!r} is not a finite number", key=key)
            if not lo <= v <= hi:
                raise InputError(f"{v} out of range; allowed {lo:g} to {hi:g}", key=key)

    @property
    def pixel_size_mm(self) -> float:
        """Side of one pixel on the sensor (mm); pixels are square."""
        return self.sensor_width_mm / self.image_width_px

    @property
    def focal_px(self) -> float:
        """Focal length in pixels."""
        return self.focal_length_mm / self.pixel_size_mm

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsic matrix, principal point at the image centre."""
        f = self.focal_px
        return np.array([[f, 0.0, self.image_width_px / 2.0],
                         [0.0, f, self.image_height_px / 2.0],
                         [0.0, 0.0, 1.0]])

    @property
    def half_fov_rad(self) -> tuple[float, float]:
        """(horizontal, vertical) half field of view in radians."""
        return (float(np.arctan(self.image_width_px / 2.0 / self.focal_px)),
                float(np.arctan(self.image_height_px / 2.0 / self.focal_px)))

    def distance_for_gsd(self, gsd_m: float) -> float:
        """d_max = GSD · f / pixel size (paper §3.4.1), metres."""
        return gsd_m * self.focal_length_mm / self.pixel_size_mm

    def gsd_at(self, distance_m: np.ndarray) -> np.ndarray:
        """Ground sampling distance (m/px) of a fronto-parallel surface at ``distance_m``."""
        return np.asarray(distance_m, dtype=np.float64) * self.pixel_size_mm / self.focal_length_mm


def forward_from_yaw_pitch(yaw_deg, pitch_deg) -> np.ndarray:
    """Unit optical axis in ENU, (..., 3)."""
    yaw = np.radians(np.asarray(yaw_deg, dtype=np.float64))
    pitch = np.radians(np.asarray(pitch_deg, dtype=np.float64))
    return np.stack([np.sin(yaw) * np.cos(pitch), np.cos(yaw) * np.cos(pitch), np.sin(pitch)],
                    axis=-1)


def yaw_pitch_from_forward(forward: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`forward_from_yaw_pitch`; yaw in [0, 360), pitch in [-90, 90]."""
    f = np.asarray(forward, dtype=np.float64)
    f = f / np.linalg.norm(f, axis=-1, keepdims=True)
    yaw = np.degrees(np.arctan2(f[..., 0], f[..., 1])) % 360.0
    pitch = np.degrees(np.arcsin(np.clip(f[..., 2], -1.0, 1.0)))
    return yaw, pitch


def rotation_world_from_camera(yaw_deg, pitch_deg) -> np.ndarray:
    """(..., 3, 3) rotation whose columns are the camera x (right), y (down), z (forward) in ENU.

    Straight down (pitch -90) the image top points along the yaw heading.
    """
    yaw = np.radians(np.asarray(yaw_deg, dtype=np.float64))
    fwd = forward_from_yaw_pitch(yaw_deg, pitch_deg)
    right = np.stack([np.cos(yaw), -np.sin(yaw), np.zeros_like(yaw)], axis=-1)
    down = np.cross(fwd, right)
    return np.stack([right, down, fwd], axis=-1)


def project_with_rotation(points_enu: np.ndarray, centre_enu: np.ndarray,
                          R_world_from_camera: np.ndarray, camera: CameraIntrinsics
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Project world points into one pinhole camera of any orientation (SfM poses carry small
    roll; planned ones are :func:`rotation_world_from_camera` of a yaw and pitch).

    Returns ``uv`` (n, 2) pixel coordinates and ``depth`` (n,) metres along the optical axis
    (negative or zero = behind the camera).
    """
    pts = np.asarray(points_enu, dtype=np.float64).reshape(-1, 3)
    cam = (pts - np.asarray(centre_enu, dtype=np.float64)) @ np.asarray(R_world_from_camera)
    depth = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = camera.focal_px * cam[:, 0] / depth + camera.image_width_px / 2.0
        v = camera.focal_px * cam[:, 1] / depth + camera.image_height_px / 2.0
    return np.stack([u, v], axis=1), depth


def project(points_enu: np.ndarray, position_enu: np.ndarray, yaw_deg: float, pitch_deg: float,
            camera: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """:func:`project_with_rotation` for a camera given by yaw and pitch (no roll)."""
    return project_with_rotation(points_enu, position_enu,
                                 rotation_world_from_camera(yaw_deg, pitch_deg), camera)


def in_frustum(points_enu: np.ndarray, position_enu: np.ndarray, yaw_deg: float,
               pitch_deg: float, camera: CameraIntrinsics, margin_px: float = 0.0) -> np.ndarray:
    """(n,) bool: the point projects inside the image (shrunk by ``margin_px``), in front."""
    uv, depth = project(points_enu, position_enu, yaw_deg, pitch_deg, camera)
    return ((depth > 0) & (uv[:, 0] >= margin_px) & (uv[:, 0] <= camera.image_width_px - margin_px)
            & (uv[:, 1] >= margin_px) & (uv[:, 1] <= camera.image_height_px - margin_px))


def ray_directions(camera: CameraIntrinsics, yaw_deg: float, pitch_deg: float,
                   stride_px: int = 1) -> np.ndarray:
    """(h, w, 3) unit ray directions in ENU through pixel centres (every ``stride_px`` pixel)."""
    u = np.arange(stride_px / 2.0, camera.image_width_px, stride_px)
    v = np.arange(stride_px / 2.0, camera.image_height_px, stride_px)
    uu, vv = np.meshgrid(u, v)
    cam = np.stack([(uu - camera.image_width_px / 2.0) / camera.focal_px,
                    (vv - camera.image_height_px / 2.0) / camera.focal_px,
                    np.ones_like(uu)], axis=-1)
    R = rotation_world_from_camera(yaw_deg, pitch_deg)
    d = cam @ R.T
    return d / np.linalg.norm(d, axis=-1, keepdims=True)
