"""Procedural albedo detail for the synthetic scenes, so feature matchers find something to match.

The ground-truth meshes carry one flat colour per face; photographs of flat colours give SIFT
nothing to hold on to, so structure from motion on rendered images would fail. This module
modulates the base colour with value noise evaluated at the 3D surface point (not the pixel), so
the pattern is fixed to the surface and appears consistently in every image: a prerequisite for
matching across views. Everything is a pure, deterministic function of (position, label, base
colour): the same point always gets the same albedo.

Noise is band-limited by the pixel footprint: octaves finer than about two pixels at the viewing
distance fade out instead of aliasing into per-image noise (which would differ between views and
spoil matching). Per label the octave weights differ (fine leafy structure for trees, fine grain
for asphalt, coarse patches for lawn, tiles/courses for buildings) so the segmentation network has
texture cues, not only colour.
"""

from __future__ import annotations

import numpy as np

from planning import labels as L

# Lattice spacings of the noise octaves, metres. From 8 cm (visible below ~20 m altitude with the
# exploration camera) to 4 m (large patches visible from 70 m, GSD ~7 cm).
OCTAVES_M = (0.08, 0.25, 0.7, 2.0, 4.0)

# Amplitude of each octave per label (relative luminance modulation, summed then clipped).
_AMPLITUDE = {
    L.BUILDING: (0.12, 0.22, 0.20, 0.12, 0.06),
    L.STREET: (0.12, 0.26, 0.24, 0.16, 0.08),
    L.LOW_VEGETATION: (0.12, 0.16, 0.18, 0.16, 0.12),
    L.TREE: (0.22, 0.26, 0.18, 0.10, 0.05),
    L.CAR: (0.04, 0.05, 0.05, 0.04, 0.02),
    L.WATER: (0.02, 0.04, 0.06, 0.06, 0.04),
}
_DEFAULT_AMPLITUDE = (0.10, 0.14, 0.14, 0.12, 0.08)
_AMPLITUDE_LUT = np.tile(np.asarray(_DEFAULT_AMPLITUDE, np.float32), (256, 1))
for _label, _amp in _AMPLITUDE.items():
    _AMPLITUDE_LUT[_label] = _amp

# Regular structure on buildings (roof tiles / wall courses): stripes of this period, metres.
_COURSE_PERIOD_M = 0.5
_COURSE_DEPTH = 0.04
# Relative colour shift per unit of the slow hue noise (warm <-> cool).
_HUE_SHIFT = np.array([0.07, 0.01, -0.07], np.float32)


# Lattice values come from one fixed random table indexed by a linear hash of the lattice point
# (2^20 entries: the hash's period vectors are hundreds of cells long, far beyond any scene
# seen at one octave, so no visible repetition). Much cheaper than mixing bits per corner.
# int32 arithmetic wraps, which is what a hash wants.
_TABLE_BITS = 20
_TABLE = np.random.default_rng(20190311).random(1 << _TABLE_BITS, dtype=np.float32)
_PRIMES = (np.int32(73856093), np.int32(19349663), np.int32(83492791))
_SALT = np.int32(-1640531535)          # 2654435761 as int32


def value_noise(points: np.ndarray, salt: int = 0) -> np.ndarray:
    """(n, 3) points in lattice units -> (n,) float32 smooth noise in [-1, 1].

    Trilinear interpolation with smoothstep weights of per-lattice-point random values;
    ``salt`` selects an independent noise field.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    cell = np.floor(p)
    f = (p - cell).astype(np.float32)
    f = f * f * (np.float32(3.0) - np.float32(2.0) * f)
    c = cell.astype(np.int32)
    mask = np.int32((1 << _TABLE_BITS) - 1)
    with np.errstate(over="ignore"):
        hx0 = c[:, 0] * _PRIMES[0] + np.int32(salt) * _SALT
        hy0 = c[:, 1] * _PRIMES[1]
        hz0 = c[:, 2] * _PRIMES[2]
        hx, hy, hz = (hx0, hx0 + _PRIMES[0]), (hy0, hy0 + _PRIMES[1]), (hz0, hz0 + _PRIMES[2])
    one = np.float32(1.0)
    wx = (one - f[:, 0], f[:, 0])
    wy = (one - f[:, 1], f[:, 1])
    wz = (one - f[:, 2], f[:, 2])
    out = np.zeros(len(p), dtype=np.float32)
    with np.errstate(over="ignore"):
        for dx in (0, 1):
            for dy in (0, 1):
                hxy = hx[dx] + hy[dy]
                wxy = wx[dx] * wy[dy]
                for dz in (0, 1):
                    out += wxy * wz[dz] * _TABLE[(hxy + hz[dz]) & mask]
    return np.float32(2.0) * out - one


def albedo(points_enu: np.ndarray, labels: np.ndarray, base_rgb: np.ndarray,
           footprint_m: np.ndarray | float | None = None) -> np.ndarray:
    """Surface albedo (n, 3) float32 in [0, 1] at ``points_enu`` (n, 3) ENU metres.

    ``labels`` (n,) uint8 and ``base_rgb`` (n, 3) uint8 come from the hit faces; ``footprint_m``
    (n,) is the size of one pixel on the surface (metres), used to fade out octaves finer than
    about two pixels. ``None`` keeps every octave.
    """
    pts = np.asarray(points_enu, dtype=np.float64).reshape(-1, 3)
    lab = np.asarray(labels, dtype=np.uint8).reshape(-1)
    base = np.asarray(base_rgb, dtype=np.float32).reshape(-1, 3) * np.float32(1 / 255.0)
    n = len(pts)
    if n == 0:
        return np.zeros((0, 3), np.float32)
    lab_base = L.base_label(lab)
    amp = _AMPLITUDE_LUT[lab_base]                                     # (n, octaves)
    inv_fp = None if footprint_m is None else (np.float32(1.0) / np.maximum(
        np.broadcast_to(np.asarray(footprint_m, dtype=np.float32), (n,)), np.float32(1e-9)))
    lum = np.zeros(n, np.float32)
    for k, spacing in enumerate(OCTAVES_M):
        a = amp[:, k]
        if inv_fp is not None:
            # Full weight when the lattice spans >= 4 pixels, none below 2 pixels.
            a = a * np.clip(np.float32(spacing / 2.0) * inv_fp - np.float32(1.0), 0.0, 1.0)
        live = a > 0
        n_live = int(np.count_nonzero(live))
        if n_live == 0:
            continue
        if n_live == n:
            lum += a * value_noise(pts / spacing, salt=k + 1)
        else:
            lum[live] += a[live] * value_noise(pts[live] / spacing, salt=k + 1)
    # Building courses: horizontal stripes on walls and roofs (z-periodic), fading like noise.
    bld = lab_base == L.BUILDING
    if bld.any():
        stripe = np.cos(np.float32(2.0 * np.pi / _COURSE_PERIOD_M) * pts[bld, 2].astype(np.float32))
        w = 1.0 if inv_fp is None else np.clip(np.float32(_COURSE_PERIOD_M / 2.0) * inv_fp[bld]
                                               - np.float32(1.0), 0.0, 1.0)
        lum[bld] += np.float32(_COURSE_DEPTH) * w * stripe
    # A slow hue drift (warmer / cooler patches) so patches differ in colour, not only brightness.
    hue = value_noise(pts / 3.0, salt=100)[:, None] * _HUE_SHIFT
    rgb = base * ((np.float32(1.0) + lum)[:, None] + hue)
    return np.clip(rgb, 0.0, 1.0)
