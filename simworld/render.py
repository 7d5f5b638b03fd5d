"""Synthetic camera: render RGB, label and depth images of a ground-truth scene (paper §4.1).

The paper rendered its House scene in Blender; we ray-cast the labelled ground-truth mesh with
open3d's ``RaycastingScene`` (one ray per pixel centre, see :func:`planning.camera.ray_directions`
for the pose convention). Per pixel:

- ``labels``: label of the first face hit, 0 (other) where the ray hits nothing;
- ``depth``: distance **along the optical axis** (camera z, the ``depth`` that
  :func:`planning.camera.project` returns), float32 metres, ``inf`` where nothing is hit (the
  reference that dense stereo, :mod:`planning.photogrammetry.dense`, is validated against);
- ``face``: index of the triangle hit, int32, -1 where nothing is hit (surface type and
  instance of every pixel for per-surface statistics);
- ``rgb``: procedural albedo (:mod:`simworld.texture`) × (ambient + sun · max(0, n·s) ·
  unshadowed), gamma-encoded; sky colour where nothing is hit. Shadows come from a second ray
  cast toward the sun, so they are the same in every image, as a real scene's shadows are over
  the minutes of a flight.

Renderer(scene) builds the RaycastingScene once and caches it; :func:`render` keeps the
Renderers of the last few scene objects. Pure: the result depends only on scene, camera and pose.
"""

from __future__ import annotations

import logging
import os
from collections import OrderedDict, deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from planning.camera import CameraIntrinsics, ray_directions, rotation_world_from_camera
from .synthetic import SyntheticScene
from .texture import albedo

log = logging.getLogger(__name__)

# Sun from the south-east, 50° above the horizon (ENU unit vector toward the sun).
SUN_AZIMUTH_DEG = 135.0
SUN_ELEVATION_DEG = 50.0
SUN_INTENSITY = 0.70
AMBIENT = 0.45
SKY_RGB = (170, 200, 235)
# Display encoding: linear radiance -> 8 bit with gamma 1 / 1.15, as a lookup table.
_GAMMA_STEPS = 4096
_GAMMA_LUT = np.clip(255.0 * np.linspace(0.0, 1.0, _GAMMA_STEPS) ** (1 / 1.15) + 0.5,
                     0, 255).astype(np.uint8)
# Shadow rays start this far off the surface so they do not hit their own face.
_SHADOW_BIAS_M = 0.02
# Frames rendered at once by render_poses: open3d's ray casts and numpy's array work release the
# GIL, so threads share one cached Renderer (its ray-casting scene is read-only once built).
# On 2 cores the House plan's 78 photos (750 x 500 px, PNG) render in 26 s instead of 35 s one
# by one (`pytest -s tests/planning/photogrammetry/test_registration.py -k house-0` prints the render stage).
RENDER_THREADS = max(1, min(4, os.cpu_count() or 1))


@dataclass(frozen=True, eq=False)
class RenderResult:
    """rgb (h, w, 3) uint8; labels (h, w) uint8; depth (h, w) float32 metres along the optical
    axis, inf where no surface is hit; face (h, w) int32 triangle hit, -1 where none."""

    rgb: np.ndarray
    labels: np.ndarray
    depth: np.ndarray
    face: np.ndarray | None = None


def sun_direction_enu() -> np.ndarray:
    az, el = np.radians(SUN_AZIMUTH_DEG), np.radians(SUN_ELEVATION_DEG)
    return np.array([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)])


class Renderer:
    """Caches the ray-casting structure and per-face data of one scene."""

    def __init__(self, scene: SyntheticScene):
        self.scene = scene
        self._rs = scene.raycasting_scene()
        self._face_normals = scene.face_normals()

    def cast(self, origins_enu: np.ndarray, directions_enu: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
        """First hits of rays (n, 3) from ``origins_enu`` along unit ``directions_enu``.

        Returns ``t`` (n,) metres along the ray (inf = miss) and ``face`` (n,) int64 index of the
        hit triangle (-1 = miss).
        """
        o = np.asarray(origins_enu, dtype=np.float32).reshape(-1, 3)
        d = np.asarray(directions_enu, dtype=np.float32).reshape(-1, 3)
        o, d = np.broadcast_arrays(o, d)
        hit = self._rs.cast_rays(o3d.core.Tensor(np.ascontiguousarray(np.hstack([o, d]))))
        t = hit["t_hit"].numpy().astype(np.float64)
        face = hit["primitive_ids"].numpy().astype(np.int64)
        miss = ~np.isfinite(t)
        face[miss] = -1
        t[miss] = np.inf
        return t, face

    def closest(self, points_enu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (n,) metres from each point to the ground-truth surface and the index (n,)
        of the nearest face (for proxy accuracy and label agreement)."""
        q = np.asarray(points_enu, dtype=np.float32).reshape(-1, 3)
        ans = self._rs.compute_closest_points(o3d.core.Tensor(np.ascontiguousarray(q)))
        nearest = ans["points"].numpy().astype(np.float64)
        dist = np.linalg.norm(nearest - np.asarray(points_enu, np.float64).reshape(-1, 3), axis=1)
        return dist, ans["primitive_ids"].numpy().astype(np.int64)

    def render(self, camera: CameraIntrinsics, position_enu, yaw_deg: float, pitch_deg: float,
               shadows: bool = True) -> RenderResult:
        """Render one frame at ``position_enu`` (3,) ENU metres, ``yaw_deg``, ``pitch_deg``."""
        pos = np.asarray(position_enu, dtype=np.float64).reshape(3)
        h, w = camera.image_height_px, camera.image_width_px
        dirs = ray_directions(camera, yaw_deg, pitch_deg).reshape(-1, 3)
        t, face = self.cast(pos[None, :], dirs)
        hit = face >= 0
        fwd = rotation_world_from_camera(yaw_deg, pitch_deg)[:, 2]
        cos_axis = dirs @ fwd                      # ray direction vs optical axis
        depth = np.full(len(dirs), np.inf, dtype=np.float32)
        depth[hit] = (t[hit] * cos_axis[hit]).astype(np.float32)

        labels = np.zeros(len(dirs), dtype=np.uint8)
        rgb = np.empty((len(dirs), 3), dtype=np.uint8)
        rgb[:] = SKY_RGB
        if hit.any():
            f = face[hit]
            d = dirs[hit]
            p = pos + d * t[hit, None]
            labels[hit] = self.scene.face_labels[f]
            n = self._face_normals[f]
            # Two-sided: the visible side faces the camera.
            nd = np.einsum("ij,ij->i", n, d)
            n = np.where((nd > 0)[:, None], -n, n)
            sun = sun_direction_enu()
            lambert = np.clip(n @ sun, 0.0, None)
            if shadows:
                lit = lambert > 0
                ts, _ = self.cast(p[lit] + n[lit] * _SHADOW_BIAS_M, sun[None, :])
                shadowed = np.zeros(len(p), bool)
                shadowed[lit] = np.isfinite(ts)
                lambert[shadowed] = 0.0
            # Pixel footprint on the surface: range · pixel angle / cos(incidence).
            cos_inc = np.clip(np.abs(nd), 0.2, 1.0)
            footprint = t[hit] / camera.focal_px / cos_inc
            a = albedo(p, self.scene.face_labels[f], self.scene.face_colors[f], footprint)
            lin = a * (AMBIENT + SUN_INTENSITY * lambert).astype(np.float32)[:, None]
            code = (np.clip(lin, 0.0, 1.0) * np.float32(_GAMMA_STEPS - 1) + 0.5).astype(np.int32)
            rgb[hit] = _GAMMA_LUT[code]
        return RenderResult(rgb=rgb.reshape(h, w, 3), labels=labels.reshape(h, w),
                            depth=depth.reshape(h, w), face=face.astype(np.int32).reshape(h, w))


# The last few scenes' renderers. (A WeakKeyDictionary would never drop an entry: each
# Renderer holds its scene. Training loops render hundreds of random scenes, one after another.)
_CACHE_SIZE = 4
_RENDERERS: OrderedDict[int, Renderer] = OrderedDict()


def renderer_for(scene: SyntheticScene) -> Renderer:
    """The cached :class:`Renderer` of ``scene`` (built on first use, last 4 scenes kept)."""
    r = _RENDERERS.get(id(scene))
    if r is not None and r.scene is scene:
        _RENDERERS.move_to_end(id(scene))
        return r
    log.debug("building ray-casting scene for %s (%d faces)", scene.name, len(scene.triangles))
    r = Renderer(scene)
    _RENDERERS[id(scene)] = r
    while len(_RENDERERS) > _CACHE_SIZE:
        _RENDERERS.popitem(last=False)
    return r


def render(scene: SyntheticScene, camera: CameraIntrinsics, position_enu, yaw_deg: float,
           pitch_deg: float) -> RenderResult:
    """Render ``scene`` from one pose (see module docstring for the images' meaning)."""
    return renderer_for(scene).render(camera, position_enu, yaw_deg, pitch_deg)


def render_poses(scene: SyntheticScene, camera: CameraIntrinsics,
                 poses: Iterable[tuple], then: Callable | None = None,
                 threads: int = RENDER_THREADS) -> Iterator:
    """Render ``(position_enu, yaw_deg, pitch_deg)`` poses, yielding in pose order.

    Up to ``threads`` frames are in flight at once (so at most that many results are held).
    With ``then``, each worker also runs ``then(i, result)`` (e.g. encoding and writing the
    image, which PIL does without the GIL) and its return value is yielded instead. Frames are
    the same as :func:`render`'s one by one: each is a pure function of its pose. Work that is
    not thread-safe (pyproj transformers) belongs in the consumer, not in ``then``.
    """
    r = renderer_for(scene)

    def job(i: int, pose: tuple):
        res = r.render(camera, pose[0], float(pose[1]), float(pose[2]))
        return res if then is None else then(i, res)

    threads = max(1, threads)
    it = enumerate(poses)
    with ThreadPoolExecutor(threads, thread_name_prefix="render") as pool:
        pending = deque()
        for i, pose in it:
            pending.append(pool.submit(job, i, pose))
            if len(pending) == threads:
                break
        while pending:
            done = pending.popleft().result()
            nxt = next(it, None)
            if nxt is not None:
                pending.append(pool.submit(job, *nxt))
            yield done
