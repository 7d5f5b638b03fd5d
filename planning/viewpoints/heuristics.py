"""Photogrammetric heuristics of a single view of a surface point (paper §3.4, Eq. 4–6).

- Eq. 5, distance reward I_d(d): 1 below d_max (the distance giving the requested GSD), a
  cosine fall-off to 0 at 2·d_max. The paper writes the fall-off as ½(1 − cos(dπ/d_max)),
  which equals 1 at d = d_max and 0 at 2·d_max: smooth and symmetric, as its Fig. 4a shows.
- Eq. 6, angle reward I_a(α): 1 below α_min, ½(1 + cos(π(α − α_min)/(α_max − α_min))) up to
  α_max, 0 beyond. α is the angle between the camera ray (surface point → camera) and the
  surface normal — the incidence angle, which is what degrades matching (§3.4.2 speaks of
  "observation angles of the camera rays toward the surface normals").
- Observation segments (§3.4.2, Fig. 5): the hemisphere over each surface point is split into
  a frontal cap (α < α_min, segment 0), four equal-area sectors of the ring α_min ≤ α ≤ α_max
  split by azimuth around the normal (segments 1–4: left / up / right / down of the surface),
  and the discarded band α > α_max (segment 5, no reward).
"""

from __future__ import annotations

import numpy as np

SEG_FRONTAL = 0
SEG_DISCARDED = 5
N_SEGMENTS = 5  # segments that earn reward: 0..4


def distance_reward(d_m: np.ndarray, d_max_m: float) -> np.ndarray:
    """Eq. 5: I_d of each distance ``d_m`` (m): 1 below ``d_max_m``, the cosine fall-off to 0
    at 2 · d_max, 0 beyond."""
    d = np.asarray(d_m, dtype=np.float64)
    mid = 0.5 * (1.0 - np.cos(d * np.pi / d_max_m))
    return np.where(d < d_max_m, 1.0, np.where(d > 2.0 * d_max_m, 0.0, mid))


def angle_reward(alpha_deg: np.ndarray, alpha_min_deg: float, alpha_max_deg: float
                 ) -> np.ndarray:
    """Eq. 6: I_a of each incidence angle ``alpha_deg``: 1 below ``alpha_min_deg``, the cosine
    fall-off to 0 at ``alpha_max_deg``, 0 beyond."""
    a = np.asarray(alpha_deg, dtype=np.float64)
    mid = 0.5 * (1.0 + np.cos(np.pi * (a - alpha_min_deg) / (alpha_max_deg - alpha_min_deg)))
    return np.where(a < alpha_min_deg, 1.0, np.where(a > alpha_max_deg, 0.0, mid))


def tangent_frames(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents per normal (J, 3) each: t1 horizontal where possible, t2 = n × t1.

    For walls t1 runs along the façade and t2 points up the wall; for roofs t1 is east-ish."""
    n = np.asarray(normals, dtype=np.float64)
    up = np.array([0.0, 0.0, 1.0])
    t1 = np.cross(up, n)
    weak = np.linalg.norm(t1, axis=1) < 0.3           # near-horizontal surfaces
    t1[weak] = np.cross(n[weak], [0.0, 1.0, 0.0])      # (for n = up this gives east)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    return t1, t2


def observation_segments(to_camera: np.ndarray, normals: np.ndarray, alpha_deg: np.ndarray,
                         alpha_min_deg: float, alpha_max_deg: float,
                         t1: np.ndarray | None = None, t2: np.ndarray | None = None
                         ) -> np.ndarray:
    """Segment id (0–5) of each ray (P, 3) unit point→camera against its point's normal."""
    if t1 is None or t2 is None:
        t1, t2 = tangent_frames(normals)
    az = np.arctan2(np.einsum("ij,ij->i", to_camera, t2), np.einsum("ij,ij->i", to_camera, t1))
    quadrant = (np.floor((az + np.pi / 4) / (np.pi / 2)).astype(np.int64) % 4) + 1
    seg = np.where(alpha_deg < alpha_min_deg, SEG_FRONTAL, quadrant)
    return np.where(alpha_deg > alpha_max_deg, SEG_DISCARDED, seg).astype(np.int8)
