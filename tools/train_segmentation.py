"""Train the segmentation U-Net on rendered synthetic images and evaluate it (paper §3.2).

    .venv/bin/python tools/train_segmentation.py            # ~15 min on 2 cores
    .venv/bin/python tools/train_segmentation.py --eval-only  # evaluate the shipped weights

Training data: labelled renders (planning.scene.render) of ``--scenes`` randomised layouts
(build_scene("random", seed): roof shapes and colours, roads, trees, cars, lawn / paved ground)
from nadir and oblique poses at random altitudes, headings and focal lengths (GSD ~3-50 cm,
128 x 96 px: small images keep rendering and training within the CPU budget).
The House scene is never rendered for training: it is the held-out test, as is "lshape".
60 % of the layouts get an extra clump of tree crowns (woods, hedgerows). Augmentation: flips,
per-class colour gains, colour jitter (brightness, contrast, saturation, hue), sensor noise,
blur and down-sampling, speckled leaf texture on tree pixels, so the network does not fit
the renderer's exact palette and smooth crowns.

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
    N_CLASSES,
    WEIGHTS_PATH,
    UNet,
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
    """(camera, position, yaw, pitch): nadir (40 %) or oblique, GSD about 3-50 cm."""
    f_mm = float(rng.uniform(6.0, 30.0))
    cam = CameraIntrinsics(SENSOR_W_MM, SENSOR_W_MM * IMG_H / IMG_W, f_mm, IMG_W, IMG_H)
    yaw = float(rng.uniform(0, 360))
    target = np.append(rng.uniform(-extent * 0.6, extent * 0.6, 2), 0.0)
    gsd = float(np.exp(rng.uniform(np.log(0.03), np.log(0.5))))
    dist = gsd * cam.focal_px
    if rng.random() < 0.4:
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

    from planning.scene.synthetic import SyntheticScene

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
        c = (rng.integers(15, 75), rng.integers(50, 135), rng.integers(15, 65))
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
    from planning.scene.render import render
    from planning.scene.synthetic import build_scene

    torch.set_num_threads(1)
    scene = build_scene(name, seed)
    rng = np.random.default_rng(10_000 + seed)
    if rng.random() < 0.6:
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
    from planning.scene.render import render
    from planning.scene.synthetic import build_scene

    scene = build_scene(scene_name, 0)
    conf = np.zeros((N_CLASSES, N_CLASSES), np.int64)
    for cam, pos, yaw, pitch in eval_poses(scene_name):
        r = render(scene, cam, pos, yaw, pitch)
        pred = predict_logits(model, r.rgb).argmax(0).numpy()
        conf += confusion(pred, target_labels(r.labels, r.depth))
    out = scores(conf)
    out["images"] = len(eval_poses(scene_name))
    return out


def evaluate_zurich(model: UNet, data: Path) -> dict | None:
    from PIL import Image

    masks = sorted((data / "response_img").glob("*.tif"))
    if not masks:
        return None
    agree = tp = fp = fn = n = base = 0
    for mpath in masks:
        rgb = np.asarray(Image.open(data / "img" / mpath.name).convert("RGB"))
        truth = np.asarray(Image.open(mpath)) > 0
        pred = predict_logits(model, rgb).argmax(0).numpy() == L.TREE
        agree += int((pred == truth).sum())
        base += int((~truth).sum())
        tp += int((pred & truth).sum())
        fp += int((pred & ~truth).sum())
        fn += int((~pred & truth).sum())
        n += truth.size
    return {"tiles": len(masks), "tree_vs_rest_agreement": agree / n,
            "tree_iou": tp / max(tp + fp + fn, 1), "tree_fraction_truth": (tp + fn) / n,
            "tree_fraction_pred": (tp + fp) / n, "baseline_all_not_tree_agreement": base / n}


def augment(rgb: torch.Tensor, target: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
    """(b, 3, h, w) float in 0..1 and (b, h, w) targets -> jittered copy (per image)."""
    b = rgb.shape[0]
    g = lambda lo, hi: torch.tensor(rng.uniform(lo, hi, b), dtype=torch.float32).view(b, 1, 1, 1)
    # Per-class colour randomisation: each class gets its own per-channel gain, so the network
    # learns texture and context, not only the renderer's exact palette.
    gains = torch.tensor(rng.uniform(0.75, 1.25, (b, N_CLASSES + 1, 3)), dtype=torch.float32)
    cls = target.clamp(max=N_CLASSES)                              # ignore -> its own slot
    per_px = gains[torch.arange(b)[:, None, None], cls]            # (b, h, w, 3)
    x = rgb * per_px.permute(0, 3, 1, 2)
    # Leaf texture: real crowns are speckled with shadow at every scale, rendered ones smooth.
    tree = (target == L.TREE).unsqueeze(1).float()
    speck = nn.functional.avg_pool2d(torch.randn(b, 1, *target.shape[1:]), 3, 1, 1) * 2.0
    x = x * (1.0 + tree * speck * g(0.0, 0.45)) * (1.0 - tree * g(0.0, 0.4))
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
        h, w = x.shape[2:]
        s = float(rng.uniform(0.35, 0.7))
        x = nn.functional.interpolate(x, scale_factor=s, mode="bilinear", align_corners=False)
        x = nn.functional.interpolate(x, size=(h, w), mode="bilinear", align_corners=False)
    x = x + torch.randn_like(x) * float(rng.uniform(0.0, 0.04))   # sensor noise
    return x.clamp(0.0, 1.0)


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
    ap.add_argument("--minutes", type=float, default=11.0, help="training time budget")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--crop", type=int, default=80)
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (1 was fastest on the shared 2-core machine)")
    ap.add_argument("--lr", type=float, default=3e-3)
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
            with mp.get_context("spawn").Pool(a.workers) as pool:
                data = [im for part in pool.imap(render_scene, jobs, chunksize=4)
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
        model = UNet()
        if a.init is not None:
            model.load_state_dict(load_model(str(a.init)).state_dict())
            model.train()
        opt = torch.optim.AdamW(model.parameters(), lr=a.lr, weight_decay=1e-4)
        lossf = nn.CrossEntropyLoss(weight=cw, ignore_index=IGNORE)
        budget = a.minutes * 60.0
        t0 = time.time()
        it, run = 0, 0.0
        mean = torch.tensor((0.45, 0.47, 0.42)).view(1, 3, 1, 1)
        std = torch.tensor((0.22, 0.21, 0.22)).view(1, 3, 1, 1)
        model.train()
        for x, t in batches(rgbs, tgts, a.batch, a.crop, rng):
            frac = (time.time() - t0) / budget
            if frac >= 1.0:
                break
            for gparam in opt.param_groups:  # warm-up then cosine decay, by elapsed time
                gparam["lr"] = a.lr * min(1.0, frac / 0.03) * 0.5 * (1 + np.cos(np.pi * frac))
            xt = torch.from_numpy(np.ascontiguousarray(x)).float().div_(255).permute(0, 3, 1, 2)
            tt = torch.from_numpy(np.ascontiguousarray(t)).long()
            xt = (augment(xt, tt, rng) - mean) / std
            loss = lossf(model(xt), tt)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            run = 0.98 * run + 0.02 * loss.item() if it else loss.item()
            it += 1
            if it % 200 == 0:
                log.info("iter %d  %.0f s  loss %.3f  lr %.2e", it, time.time() - t0, run,
                         opt.param_groups[0]["lr"])
        model.eval()
        train_info = {"init": None if a.init is None else a.init.name, "iterations": it,
                      "train_seconds": round(time.time() - t0, 1),
                      "render_seconds": round(t_render, 1), "train_images": len(rgbs),
                      "layouts": a.scenes, "batch": a.batch, "crop_px": a.crop}
        save_weights(model, a.out, meta={k: v for k, v in train_info.items()})
        log.info("saved %s (%.2f MB)", a.out, a.out.stat().st_size / 1e6)

    report = {"weights": str(a.out.relative_to(ROOT) if a.out.is_relative_to(ROOT) else a.out),
              "train": train_info,
              "house": evaluate_scene(model, "house"),
              "lshape": evaluate_scene(model, "lshape"),
              "zurich": evaluate_zurich(model, a.zurich),
              "machine": f"{mp.cpu_count()}-core {sys.platform}",
              "total_seconds": round(time.time() - t_start, 1)}
    a.report.parent.mkdir(parents=True, exist_ok=True)
    from planning.io_util import write_json
    write_json(a.report, report)
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
