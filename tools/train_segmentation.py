"""Train the segmentation U-Net on rendered synthetic images and evaluate it (paper §3.2).

    .venv/bin/python tools/train_segmentation.py            # ~15 min on 2 cores
    .venv/bin/python tools/train_segmentation.py --eval-only  # evaluate the shipped weights

Training data: labelled renders (simworld.render) of ``--scenes`` randomised layouts
(build_scene("random", seed): roof shapes and colours, roads, trees, cars, lawn / paved ground)
from nadir (50 %) and oblique poses at random altitudes, headings and focal lengths (GSD ~3-80
cm, which covers exploration photos after segment()'s down-sampling and 0.5 m orthophotos;
128 x 96 px: small images keep rendering and training within the CPU budget).
The House scene is never rendered for training: it is the held-out test, as is "lshape".
A layout gets a clump of tree crowns (woods, hedgerows) with probability 0.75, another with 0.3.
Augmentation, so the network does not fit the renderer's palette and smooth crowns: flips,
per-class colour gains, roofs recoloured to real roof colours (red / brown tiles, greys, dark
slate), lawns to real lawn greens, crowns darkened and shaded with multi-scale clumpy noise,
partial colour-statistics transfer toward real aerial crops, colour jitter (brightness,
contrast, saturation, hue), sensor noise, blur and down-sampling; cast shadows beside
buildings and crowns (``--shadows``; the renderer casts none).

Unsupervised domain adaptation (``--real-batch``, default 8): every batch also carries crops
of the UNLABELLED Zurich orthophotos (--zurich; the 21 tiles without masks and big_img with the
footprint of every masked tile cut out; big_img contains tile 00). They get no loss; they share
the batch-norm statistics, in training and in the running statistics used at inference, and
their colour statistics are the colour-transfer targets. The four masked tiles are the test
set and never enter training or adaptation. ``--tree-prior`` then lowers the tree logit
until that share of the unlabelled real pixels is tree (match_tree_prior; masks not read).

Evaluation (written to ``--report``, JSON, and printed):
- House / L-shape held-out renders: pixel accuracy and mean IoU over the six classes (pixels
  that hit a surface; sky excluded) — compare the paper's 0.81 / 0.52 on real images;
- Zurich orthophotos (../shared/data/zurich_ortho, 0.5 m real imagery): tree-vs-rest pixel
  agreement and tree IoU against the four hand-made tree masks, with the all-"not tree"
  baseline for context.
"""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing as mp
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planning import labels as L
from planning.camera import CameraIntrinsics
from planning.semantics.segmentation import (
    CLASS_LABELS,
    MEAN_RGB,
    N_CLASSES,
    STD_RGB,
    WEIGHTS_PATH,
    UNet,
    auto_scale,
    load_model,
    predict_logits,
    save_weights,
)

log = logging.getLogger("train_segmentation")
IGNORE = 255
IMG_W, IMG_H = 128, 96
SENSOR_W_MM = 22.2


def target_labels(labels: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Render labels -> network targets: subtypes to base, water to other, sky ignored."""
    t = L.base_label(labels)
    t[~np.isin(t, CLASS_LABELS)] = L.OTHER
    t[~np.isfinite(depth)] = IGNORE
    return t


def sample_pose(rng: np.random.Generator, extent: float = 30.0):
    """(camera, position, yaw, pitch): nadir (50 %) or oblique, GSD about 3-80 cm (exploration
    photos are 3-10 cm, network input after auto_scale 6-20 cm, orthophotos such as Zurich's
    50 cm)."""
    f_mm = float(rng.uniform(6.0, 30.0))
    cam = CameraIntrinsics(SENSOR_W_MM, SENSOR_W_MM * IMG_H / IMG_W, f_mm, IMG_W, IMG_H)
    yaw = float(rng.uniform(0, 360))
    target = np.append(rng.uniform(-extent * 0.6, extent * 0.6, 2), 0.0)
    gsd = float(np.exp(rng.uniform(np.log(0.03), np.log(0.8))))
    dist = gsd * cam.focal_px
    if rng.random() < 0.5:
        pitch = -90.0
        pos = target + (0.0, 0.0, max(dist, 15.0))
    else:
        pitch = float(rng.uniform(-75.0, -30.0))
        dist = max(dist, 18.0)
        fwd = np.array([np.sin(np.radians(yaw)) * np.cos(np.radians(pitch)),
                        np.cos(np.radians(yaw)) * np.cos(np.radians(pitch)),
                        np.sin(np.radians(pitch))])
        pos = target - fwd * dist
    return cam, pos, yaw, pitch


def with_woodland(scene, rng: np.random.Generator):
    """The scene plus a clump of 5-30 overlapping tree crowns (random layouts have only a few
    free-standing trees; real sites have woods and hedgerows). Public SyntheticScene fields only."""
    import open3d as o3d

    from simworld.synthetic import SyntheticScene

    centre = rng.uniform(-22, 22, 2)
    spread = rng.uniform(4, 14)
    verts, tris, cols = [scene.vertices], [scene.triangles], [scene.face_colors]
    n = len(scene.vertices)
    k = int(rng.integers(5, 31))
    for _ in range(k):
        r = float(rng.uniform(1.5, 4.0))
        x, y = centre + rng.normal(0, spread, 2)
        m = o3d.geometry.TriangleMesh.create_sphere(r, resolution=8)
        v = np.asarray(m.vertices) * (1 + 0.15 * rng.standard_normal((len(m.vertices), 1)))
        v[:, 2] *= rng.uniform(0.7, 1.0)
        v += (x, y, rng.uniform(2.0, 7.0) + r * 0.8)
        t = np.asarray(m.triangles) + n
        n += len(v)
        verts.append(v)
        tris.append(t)
        # Real crowns are dark and vary from blue-green to olive / brown (conifers, autumn).
        c = (rng.integers(10, 80), rng.integers(30, 120), rng.integers(10, 60))
        cols.append(np.tile(np.array(c, np.uint8), (len(t), 1)))
    extra = sum(len(t) for t in tris[1:])
    return SyntheticScene(
        name=scene.name, seed=scene.seed, vertices=np.concatenate(verts),
        triangles=np.concatenate(tris).astype(np.int32),
        face_labels=np.concatenate([scene.face_labels, np.full(extra, L.TREE, np.uint8)]),
        face_instance=np.concatenate([scene.face_instance,
                                      np.full(extra, scene.face_instance.max() + 1, np.int32)]),
        face_colors=np.concatenate(cols), target_instance=scene.target_instance,
        target_seed_enu=scene.target_seed_enu, extent_min=scene.extent_min,
        extent_max=scene.extent_max)


def render_scene(args) -> list[tuple[np.ndarray, np.ndarray]]:
    """Renders of one scene: [(rgb (h, w, 3) uint8, target (h, w) uint8)]."""
    name, seed, n_views = args
    from simworld.render import render
    from simworld.synthetic import build_scene

    torch.set_num_threads(1)
    scene = build_scene(name, seed)
    rng = np.random.default_rng(10_000 + seed)
    for _ in range(int(rng.random() < 0.75) + int(rng.random() < 0.3)):
        scene = with_woodland(scene, rng)
    out = []
    for _ in range(n_views):
        cam, pos, yaw, pitch = sample_pose(rng)
        r = render(scene, cam, pos, yaw, pitch)
        t = target_labels(r.labels, r.depth)
        if (t != IGNORE).mean() < 0.3:
            continue
        out.append((r.rgb, t))
    return out


def eval_poses(scene_name: str):
    """Fixed held-out poses around a test scene: 2 nadir, 8 oblique at -45 deg, 4 at -30 deg."""
    cam_n = CameraIntrinsics(22.2, 14.6, 30.0, 375, 250)     # the paper's camera, half size
    cam_o = CameraIntrinsics(22.2, 14.6, 15.0, 375, 250)
    poses = [(cam_n, (0.0, 0.0, 70.0), 0.0, -90.0), (cam_o, (0.0, 0.0, 45.0), 90.0, -90.0)]
    for k, (pitch, dist) in enumerate([(-45.0, 45.0)] * 8 + [(-30.0, 40.0)] * 4):
        yaw = (k * 45.0 + 10.0) % 360
        f = np.array([np.sin(np.radians(yaw)) * np.cos(np.radians(pitch)),
                      np.cos(np.radians(yaw)) * np.cos(np.radians(pitch)),
                      np.sin(np.radians(pitch))])
        poses.append((cam_o, tuple(-f * dist + (0, 0, 2.0)), yaw, pitch))
    return poses


def confusion(pred: np.ndarray, target: np.ndarray) -> np.ndarray:
    m = target != IGNORE
    idx = target[m].astype(np.int64) * N_CLASSES + pred[m].astype(np.int64)
    return np.bincount(idx, minlength=N_CLASSES ** 2).reshape(N_CLASSES, N_CLASSES)


def scores(conf: np.ndarray) -> dict:
    """Pixel accuracy, mean IoU over classes present in the target, per-class IoU."""
    tp = np.diag(conf).astype(float)
    union = conf.sum(0) + conf.sum(1) - tp
    present = conf.sum(1) > 0
    iou = np.where(union > 0, tp / np.maximum(union, 1), np.nan)
    return {"pixel_accuracy": float(tp.sum() / max(conf.sum(), 1)),
            "mean_iou": float(np.nanmean(iou[present])),
            "iou": {L.name_of(CLASS_LABELS[i]): (None if np.isnan(v) else round(float(v), 3))
                    for i, v in enumerate(iou)},
            "pixels": int(conf.sum())}


def evaluate_scene(model: UNet, scene_name: str) -> dict:
    from simworld.render import render
    from simworld.synthetic import build_scene

    scene = build_scene(scene_name, 0)
    conf = np.zeros((N_CLASSES, N_CLASSES), np.int64)
    for cam, pos, yaw, pitch in eval_poses(scene_name):
        r = render(scene, cam, pos, yaw, pitch)
        pred = predict_logits(model, r.rgb, auto_scale(*r.rgb.shape[:2])).argmax(0).numpy()
        conf += confusion(pred, target_labels(r.labels, r.depth))
    out = scores(conf)
    out["images"] = len(eval_poses(scene_name))
    return out


def evaluate_zurich(model: UNet, data: Path, scale: float = 1.0) -> dict | None:
    """Tree vs rest on the four masked tiles (the held-out real test set); ``scale``: input
    resampling as in segment(rgb, scale=...)."""
    from PIL import Image

    masks = sorted((data / "response_img").glob("*.tif"))
    if not masks:
        return None
    agree = tp = fp = fn = n = base = 0
    for mpath in masks:
        rgb = np.asarray(Image.open(data / "img" / mpath.name).convert("RGB"))
        truth = np.asarray(Image.open(mpath)) > 0
        pred = predict_logits(model, rgb, scale).argmax(0).numpy() == L.TREE
        agree += int((pred == truth).sum())
        base += int((~truth).sum())
        tp += int((pred & truth).sum())
        fp += int((pred & ~truth).sum())
        fn += int((~pred & truth).sum())
        n += truth.size
    return {"tiles": len(masks), "tree_vs_rest_agreement": agree / n,
            "tree_iou": tp / max(tp + fp + fn, 1), "tree_fraction_truth": (tp + fn) / n,
            "tree_fraction_pred": (tp + fp) / n, "tree_precision": tp / max(tp + fp, 1),
            "tree_recall": tp / max(tp + fn, 1), "baseline_all_not_tree_agreement": base / n,
            "scale": scale}


def _footprint(path: Path) -> tuple[float, float, float, int, int]:
    """GeoTIFF (x_left, y_top, pixel size, width, height) in its CRS (tie point + pixel scale)."""
    from PIL import Image

    with Image.open(path) as im:
        tie, scale = im.tag_v2[33922], im.tag_v2[33550]
        return float(tie[3]), float(tie[4]), float(scale[0]), im.size[0], im.size[1]


def real_pool(data: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """Unlabelled real orthophotos for domain adaptation: [(rgb (h, w, 3) uint8, usable (h, w)
    bool)] of every image in ``img/`` and ``big_img/`` except the masked test tiles; pixels
    inside a masked tile's footprint are not usable (big_img contains tile 00). The four masked
    tiles are the test set and never enter training or adaptation."""
    from PIL import Image

    masked = {p.name for p in (data / "response_img").glob("*.tif")}
    test = [_footprint(data / "img" / n) for n in sorted(masked)]
    out = []
    for path in sorted((data / "img").glob("*.tif")) + sorted((data / "big_img").glob("*.tif")):
        if path.parent.name == "img" and path.name in masked:
            continue
        x0, y0, px, w, h = _footprint(path)
        usable = np.ones((h, w), bool)
        for tx, ty, tpx, tw, th in test:     # the test tile's rectangle in this image's pixels
            c0, c1 = int(np.floor((tx - x0) / px)), int(np.ceil((tx + tw * tpx - x0) / px))
            r0, r1 = int(np.floor((y0 - ty) / px)), int(np.ceil((y0 - ty + th * tpx) / px))
            usable[max(r0, 0):max(r1, 0), max(c0, 0):max(c1, 0)] = False
        if usable.any():
            out.append((np.asarray(Image.open(path).convert("RGB")), usable))
    return out


def real_crops(pool, n: int, crop: int, rng: np.random.Generator) -> np.ndarray:
    """(n, crop, crop, 3) uint8 random crops of usable pixels only, randomly flipped/rotated."""
    weights = np.array([u.sum() for _, u in pool], float)
    out = []
    while len(out) < n:
        rgb, usable = pool[rng.choice(len(pool), p=weights / weights.sum())]
        h, w = usable.shape
        if h < crop or w < crop:
            continue
        r, c = rng.integers(0, h - crop + 1), rng.integers(0, w - crop + 1)
        if not usable[r:r + crop, c:c + crop].all():
            continue
        x = np.rot90(rgb[r:r + crop, c:c + crop], int(rng.integers(4)))
        out.append(x[:, ::-1] if rng.random() < 0.5 else x)
    return np.ascontiguousarray(np.stack(out))


def real_colour_stats(pool, rng: np.random.Generator, n: int = 400,
                      crop: int = 64) -> np.ndarray:
    """(n, 2, 3) per-channel mean and std (0..1) of random real crops: targets of the colour
    transfer in :func:`augment`."""
    x = real_crops(pool, n, crop, rng).reshape(n, -1, 3) / 255.0
    return np.stack([x.mean(1), x.std(1)], axis=1).astype(np.float32)


# Roof colours of real towns (0..1 RGB): red / brown tiles, greys, dark slate and bitumen.
ROOF_PALETTE = np.array([(0.58, 0.33, 0.27), (0.50, 0.30, 0.24), (0.42, 0.33, 0.28),
                         (0.32, 0.24, 0.21), (0.52, 0.51, 0.50), (0.68, 0.67, 0.64),
                         (0.26, 0.27, 0.29), (0.40, 0.44, 0.48)], np.float32)
# Lawn and meadow colours of real aerial images: lush, dark, dry.
LAWN_PALETTE = np.array([(0.36, 0.48, 0.26), (0.28, 0.38, 0.21), (0.46, 0.50, 0.32),
                         (0.40, 0.52, 0.30)], np.float32)


def _noise(b: int, h: int, w: int, cell: int) -> torch.Tensor:
    """(b, 1, h, w) smooth unit noise with features of about ``cell`` px."""
    z = torch.randn(b, 1, h // cell + 2, w // cell + 2)
    return nn.functional.interpolate(z, size=(h, w), mode="bilinear", align_corners=False)


def _recolour(x: torch.Tensor, mask: torch.Tensor, palette: np.ndarray, p: float,
              rng: np.random.Generator) -> torch.Tensor:
    """Give the masked pixels of each image (with probability p) a palette colour, keeping their
    relative brightness (texture, shading)."""
    b = x.shape[0]
    lum = x.mean(dim=1, keepdim=True)
    area = mask.sum(dim=(1, 2, 3), keepdim=True).clamp(min=1)
    rel = lum / ((lum * mask).sum(dim=(1, 2, 3), keepdim=True) / area).clamp(min=1e-3)
    col = palette[rng.integers(0, len(palette), b)] * rng.uniform(0.8, 1.2, (b, 1))
    col = torch.tensor(col, dtype=torch.float32).view(b, 3, 1, 1)
    on = torch.tensor(rng.random(b) < p, dtype=torch.float32).view(b, 1, 1, 1) * mask
    return x * (1 - on) + rel * col * on


def cast_shadows(x: torch.Tensor, target: torch.Tensor, rng: np.random.Generator,
                 p: float) -> torch.Tensor:
    """Darken the ground beside buildings and crowns as a low sun would (with probability p per
    image). The renderer casts no shadows, so every dark patch of a render is a crown or a
    dark roof; on real orthophotos the network took building shadows on lawn and street for
    trees. The shadow is the building / tree mask swept 2-24 px along one random direction,
    darkened to 8-45 %, partly desaturated and bluish (skylight), on everything but the caster."""
    b, _, h, w = x.shape
    out = x.clone()
    for i in np.flatnonzero(rng.random(b) < p):
        t = target[i]
        caster = ((t == L.BUILDING) | (t == L.TREE)).float()
        if caster.sum() < 20:
            continue
        ang = rng.uniform(0, 2 * np.pi)
        length = float(rng.uniform(2, 24))
        m = torch.zeros(h, w)
        for f in (0.35, 0.7, 1.0):                 # a swept mask, not a detached copy
            dy, dx = int(round(np.sin(ang) * length * f)), int(round(np.cos(ang) * length * f))
            ys, yd = (slice(0, h - dy), slice(dy, h)) if dy >= 0 else (slice(-dy, h), slice(0, h + dy))
            xs, xd = (slice(0, w - dx), slice(dx, w)) if dx >= 0 else (slice(-dx, w), slice(0, w + dx))
            m[yd, xd] = torch.maximum(m[yd, xd], caster[ys, xs])
        m = m * (1 - caster) * (t != IGNORE).float()
        dark = float(rng.uniform(0.08, 0.45))
        tint = torch.tensor([0.9, 0.95, 1.1]).view(3, 1, 1)
        grey = x[i].mean(dim=0, keepdim=True)           # shadows are desaturated as well
        sh = (grey + (x[i] - grey) * float(rng.uniform(0.4, 1.0))) * dark * tint
        out[i] = x[i] * (1 - m) + sh * m
    return out


def augment(rgb: torch.Tensor, target: torch.Tensor, rng: np.random.Generator,
            real_stats: np.ndarray | None = None, shadows: float = 0.0) -> torch.Tensor:
    """(b, 3, h, w) float in 0..1 and (b, h, w) targets -> jittered copy (per image).
    ``real_stats``: (n, 2, 3) colour statistics of real images (see real_colour_stats);
    ``shadows``: probability of cast shadows per image (see cast_shadows)."""
    b, _, h, w = rgb.shape
    g = lambda lo, hi: torch.tensor(rng.uniform(lo, hi, b), dtype=torch.float32).view(b, 1, 1, 1)
    # Per-class colour randomisation: each class gets its own per-channel gain, so the network
    # learns texture and context, not only the renderer's exact palette.
    gains = torch.tensor(rng.uniform(0.75, 1.25, (b, N_CLASSES + 1, 3)), dtype=torch.float32)
    cls = target.clamp(max=N_CLASSES)                              # ignore -> its own slot
    per_px = gains[torch.arange(b)[:, None, None], cls]            # (b, h, w, 3)
    x = rgb * per_px.permute(0, 3, 1, 2)
    # Real roofs and lawns: the renderer's palette is narrower (dark roofs were taken for trees).
    x = _recolour(x, (target == L.BUILDING).unsqueeze(1).float(), ROOF_PALETTE, 0.5, rng)
    x = _recolour(x, (target == L.LOW_VEGETATION).unsqueeze(1).float(), LAWN_PALETTE, 0.4, rng)
    # Crowns: real ones are dark, clumpy and self-shadowed at several scales (leaves, branches,
    # the crown's shadow side); rendered ones are smooth low-poly spheres.
    tree = (target == L.TREE).unsqueeze(1).float()
    clumps = (_noise(b, h, w, 1) * 0.5 + _noise(b, h, w, 3) + _noise(b, h, w, 8) * 0.7) / 1.3
    shade = (1.0 + clumps * g(0.1, 0.6)).clamp(0.15, 1.8) * (1.0 - g(0.0, 0.5))
    x = x * (1.0 - tree) + x * shade * tree
    if shadows:
        x = cast_shadows(x, target, rng, shadows)
    if real_stats is not None:                    # colour statistics of a random real crop
        ref = torch.tensor(real_stats[rng.integers(0, len(real_stats), b)])  # (b, 2, 3)
        hit = (target != IGNORE).unsqueeze(1).float()                # sky does not count
        n = hit.sum(dim=(2, 3), keepdim=True).clamp(min=1)
        mu = (x * hit).sum(dim=(2, 3), keepdim=True) / n
        sd = (((x - mu) ** 2 * hit).sum(dim=(2, 3), keepdim=True) / n).sqrt().clamp(min=1e-3)
        moved = (x - mu) / sd * ref[:, 1].view(b, 3, 1, 1) + ref[:, 0].view(b, 3, 1, 1)
        # Partial transfer: a full per-channel match casts colour on one-class crops.
        k = g(0.3, 0.8) * torch.tensor(rng.random(b) < 0.5, dtype=torch.float32).view(b, 1, 1, 1)
        x = x * (1 - k) + moved * k
    x = x * g(0.65, 1.35)                                          # brightness
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = (x - mean) * g(0.6, 1.4) + mean                            # contrast
    grey = x.mean(dim=1, keepdim=True)
    x = (x - grey) * g(0.5, 1.5) + grey                            # saturation
    # Hue / white balance: small random channel gains.
    x = x * torch.tensor(rng.uniform(0.85, 1.15, (b, 3)), dtype=torch.float32).view(b, 3, 1, 1)
    if rng.random() < 0.4:                                         # blur
        k = torch.tensor([1.0, 2.0, 1.0])
        k = (k[:, None] * k[None, :]) / 16.0
        x = nn.functional.conv2d(x, k.expand(3, 1, 3, 3).contiguous(), padding=1, groups=3)
    if rng.random() < 0.3:                                         # lower resolution
        s = float(rng.uniform(0.35, 0.7))
        x = nn.functional.interpolate(x, scale_factor=s, mode="bilinear", align_corners=False)
        x = nn.functional.interpolate(x, size=(h, w), mode="bilinear", align_corners=False)
    x = x + torch.randn_like(x) * float(rng.uniform(0.0, 0.04))   # sensor noise
    return x.clamp(0.0, 1.0)


def estimate_tree_prior(model: UNet, pool) -> float:
    """Tree share of the unlabelled real images, from the network alone: the mean tree
    posterior over their usable pixels (the first step of the EM label-shift estimate of
    Saerens et al. 2002). The masked test tiles are not in ``pool``; their masks are not read."""
    s = n = 0.0
    for rgb, usable in pool:
        p = predict_logits(model, rgb, 1.0).softmax(0)[L.TREE].numpy()
        s += float(p[usable].sum())
        n += float(usable.sum())
    return s / max(n, 1.0)


def match_tree_prior(model: UNet, pool, prior: float) -> float:
    """Lower the tree logit (the classifier's bias, so ``segment`` is unchanged) until a share
    ``prior`` of the usable unlabelled real pixels is tree; returns the offset subtracted. The
    network over-marks trees on real tiles; the prior comes from ``estimate_tree_prior``, the
    masked test tiles are never seen."""
    margins = []
    for rgb, usable in pool:
        lg = predict_logits(model, rgb, 1.0)
        rest = lg.clone()
        rest[L.TREE] = -torch.inf
        margins.append((lg[L.TREE] - rest.max(dim=0).values).numpy()[usable])
    offset = float(np.quantile(np.concatenate(margins), 1.0 - prior))
    with torch.no_grad():
        model.head.bias[L.TREE] -= offset
    return offset


def recompute_batchnorm(model: UNet, rgbs: np.ndarray, tgts: np.ndarray, pool, crop: int,
                        rng: np.random.Generator, n_batches: int = 40, half: int = 16) -> None:
    """Replace the running batch-norm statistics (an exponential average over the last, most
    augmented batches) by exact averages over ``n_batches`` batches of ``half`` plain synthetic
    and ``half`` real crops (AdaBN over both domains; the real ones from ``pool``)."""
    bns = [m for m in model.modules() if isinstance(m, nn.BatchNorm2d)]
    for m in bns:
        m.reset_running_stats()
        m.momentum = None                                   # cumulative average
    mean = torch.tensor(MEAN_RGB).view(1, 3, 1, 1)
    std = torch.tensor(STD_RGB).view(1, 3, 1, 1)
    syn = batches(rgbs, tgts, half, crop, rng)
    model.train()
    with torch.no_grad():
        for _ in range(n_batches):
            x = np.concatenate([next(syn)[0], real_crops(pool, half, crop, rng)])
            xt = torch.from_numpy(np.ascontiguousarray(x)).float().div_(255).permute(0, 3, 1, 2)
            model((xt - mean) / std)
    for m in bns:
        m.momentum = 0.1
    model.eval()


def g_bright(b: int, rng: np.random.Generator) -> torch.Tensor:
    """(b, 1, 1, 1) mild brightness gains for the real crops."""
    return torch.tensor(rng.uniform(0.85, 1.15, b), dtype=torch.float32).view(b, 1, 1, 1)


def batches(rgbs: np.ndarray, tgts: np.ndarray, batch: int, crop: int,
            rng: np.random.Generator):
    n, h, w = tgts.shape
    while True:
        idx = rng.integers(0, n, batch)
        y0 = rng.integers(0, h - crop + 1, batch)
        x0 = rng.integers(0, w - crop + 1, batch)
        x = np.stack([rgbs[i, a:a + crop, c:c + crop] for i, a, c in zip(idx, y0, x0)])
        t = np.stack([tgts[i, a:a + crop, c:c + crop] for i, a, c in zip(idx, y0, x0)])
        if rng.random() < 0.5:
            x, t = x[:, :, ::-1], t[:, :, ::-1]
        yield x, t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", type=int, default=300, help="random training layouts")
    ap.add_argument("--views", type=int, default=6, help="renders per layout")
    ap.add_argument("--minutes", type=float, default=11.0,
                    help="training time budget (0 with --init: only re-estimate batch norm)")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--crop", type=int, default=80)
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (1 was fastest on the shared 2-core machine)")
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--real-batch", type=int, default=8,
                    help="unlabelled real crops (--zurich, masked test tiles excluded) per batch; "
                         "0: synthetic only")
    ap.add_argument("--shadows", type=float, default=0.0,
                    help="probability of cast shadows per synthetic image (see cast_shadows)")
    ap.add_argument("--tree-prior", type=float, default=None,
                    help="after training, offset the tree logit so this share of the unlabelled "
                         "real pixels is tree (see match_tree_prior; 0.275 = seg_v2's "
                         "estimate_tree_prior); default: no offset")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=WEIGHTS_PATH)
    ap.add_argument("--report", type=Path, default=ROOT / "build" / "segmentation_eval.json")
    ap.add_argument("--zurich", type=Path, default=ROOT.parent / "shared" / "data" / "zurich_ortho")
    ap.add_argument("--eval-only", action="store_true", help="evaluate --out, do not train")
    ap.add_argument("--init", type=Path, default=None,
                    help="start from these weights (continue an earlier run)")
    ap.add_argument("--cache", type=Path, default=None,
                    help="rendered training set (.npz): reused when present, else written")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    torch.manual_seed(a.seed)
    torch.set_num_threads(a.threads)
    rng = np.random.default_rng(a.seed)
    t_start = time.time()

    if a.eval_only:
        model = load_model(str(a.out))
        train_info = {}
    else:
        if a.cache is not None and a.cache.is_file():
            with np.load(a.cache) as z:
                rgbs, tgts = z["rgb"], z["target"]
        else:
            jobs = [("random", s, a.views) for s in range(a.scenes)]
            with mp.get_context("spawn").Pool(a.workers) as workers:
                data = [im for part in workers.imap(render_scene, jobs, chunksize=4)
                        for im in part]
            rgbs = np.stack([d[0] for d in data])
            tgts = np.stack([d[1] for d in data])
            if a.cache is not None:
                a.cache.parent.mkdir(parents=True, exist_ok=True)
                np.savez_compressed(a.cache, rgb=rgbs, target=tgts)
        t_render = time.time() - t_start
        freq = np.bincount(tgts[tgts != IGNORE].ravel(), minlength=N_CLASSES)[:N_CLASSES]
        freq = freq / freq.sum()
        log.info("rendered %d images of %d layouts in %.0f s; class shares %s", len(rgbs),
                 a.scenes, t_render, np.round(freq, 3).tolist())
        # Class weights ~ 1/sqrt(frequency), so cars and trees count.
        cw = torch.tensor(1.0 / np.sqrt(np.maximum(freq, 1e-4)), dtype=torch.float32)
        cw = cw / cw.mean()
        pool = real_pool(a.zurich) if a.real_batch and (a.zurich / "img").is_dir() else []
        real_stats = real_colour_stats(pool, rng) if pool else None
        log.info("domain adaptation: %d unlabelled real images (%s)", len(pool),
                 "colour transfer + shared batch norm" if pool else "none")
        model = UNet()
        if a.init is not None:
            model.load_state_dict(load_model(str(a.init)).state_dict())
            model.train()
        opt = torch.optim.AdamW(model.parameters(), lr=a.lr, weight_decay=1e-4)
        lossf = nn.CrossEntropyLoss(weight=cw, ignore_index=IGNORE)
        budget = a.minutes * 60.0
        t0 = time.time()
        it, run = 0, 0.0
        mean = torch.tensor(MEAN_RGB).view(1, 3, 1, 1)
        std = torch.tensor(STD_RGB).view(1, 3, 1, 1)
        model.train()
        for x, t in batches(rgbs, tgts, a.batch, a.crop, rng):
            frac = (time.time() - t0) / budget if budget > 0 else 1.0
            if frac >= 1.0:
                break
            for gparam in opt.param_groups:  # warm-up then cosine decay, by elapsed time
                gparam["lr"] = a.lr * min(1.0, frac / 0.03) * 0.5 * (1 + np.cos(np.pi * frac))
            xt = torch.from_numpy(np.ascontiguousarray(x)).float().div_(255).permute(0, 3, 1, 2)
            tt = torch.from_numpy(np.ascontiguousarray(t)).long()
            xt = (augment(xt, tt, rng, real_stats, a.shadows) - mean) / std
            if pool:
                # Unlabelled real crops share the batch: batch-norm statistics (in training and
                # the running ones used at inference) cover both domains; no loss on them.
                xr = torch.from_numpy(real_crops(pool, a.real_batch, a.crop, rng)).float()
                xr = xr.div_(255).permute(0, 3, 1, 2)
                xr = (xr * g_bright(len(xr), rng) - mean) / std
                xt = torch.cat([xt, xr])
            loss = lossf(model(xt)[:len(tt)], tt)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            run = 0.98 * run + 0.02 * loss.item() if it else loss.item()
            it += 1
            if it % 200 == 0:
                log.info("iter %d  %.0f s  loss %.3f  lr %.2e", it, time.time() - t0, run,
                         opt.param_groups[0]["lr"])
        model.eval()
        if pool:
            recompute_batchnorm(model, rgbs, tgts, pool, a.crop, rng)
        tree_offset = None
        if pool and a.tree_prior is not None:
            tree_offset = match_tree_prior(model, pool, a.tree_prior)
            log.info("tree logit offset %.3f: %.3f of the unlabelled pixels are tree",
                     tree_offset, a.tree_prior)
        train_info = {"init": None if a.init is None else a.init.name, "iterations": it,
                      "train_seconds": round(time.time() - t0, 1),
                      "render_seconds": round(t_render, 1), "train_images": len(rgbs),
                      "layouts": a.scenes, "batch": a.batch, "crop_px": a.crop,
                      "real_images": len(pool), "real_batch": a.real_batch if pool else 0,
                      "shadows": a.shadows, "tree_prior": a.tree_prior,
                      "tree_logit_offset": None if tree_offset is None else round(tree_offset, 4)}
        save_weights(model, a.out, meta={k: v for k, v in train_info.items()})
        log.info("saved %s (%.2f MB)", a.out, a.out.stat().st_size / 1e6)

    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip()
    report = {"commit": commit,
              "weights": str(a.out.relative_to(ROOT) if a.out.is_relative_to(ROOT) else a.out),
              "train": train_info,
              "house": evaluate_scene(model, "house"),
              "lshape": evaluate_scene(model, "lshape"),
              "zurich": evaluate_zurich(model, a.zurich),
              "zurich_x2": evaluate_zurich(model, a.zurich, 2.0),
              "machine": f"{mp.cpu_count()}-core {sys.platform}",
              "total_seconds": round(time.time() - t_start, 1)}
    a.report.parent.mkdir(parents=True, exist_ok=True)
    from planning.io_util import write_json
    write_json(a.report, report)
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
