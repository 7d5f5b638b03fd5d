"""Segmentation network: shipped weights load safely and are small, the network keeps the image
size, the labels mean something on held-out renders (House) and on real orthophotos (Zurich),
and bad input is refused."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from planning import labels as L
from planning.camera import CameraIntrinsics
from planning.errors import InputError
from simworld.render import render
from simworld.synthetic import build_scene
from planning.semantics import segmentation as S

ROOT = Path(__file__).resolve().parents[3]
ZURICH = ROOT.parent / "shared" / "data" / "zurich_ortho"
CAM = CameraIntrinsics(22.2, 14.6, 15.0, 375, 250)


def test_shipped_weights_are_small_and_load_with_weights_only():
    assert S.WEIGHTS_PATH.is_file()
    assert S.WEIGHTS_PATH.stat().st_size < 5e6
    payload = torch.load(S.WEIGHTS_PATH, map_location="cpu", weights_only=True)
    assert payload["meta"]["classes"] == list(S.CLASS_LABELS)
    n = sum(v.numel() for k, v in payload["state_dict"].items() if v.is_floating_point())
    assert 50_000 < n < 1_250_000


@pytest.mark.parametrize("h,w", [(96, 128), (121, 175), (37, 50), (500, 750)])
def test_segment_keeps_size_for_any_image_and_returns_known_ids(h, w):
    rgb = np.random.default_rng(h).integers(0, 256, (h, w, 3), dtype=np.uint8)
    lab = S.segment(rgb)
    assert lab.shape == (h, w) and lab.dtype == np.uint8
    assert set(np.unique(lab)) <= set(S.CLASS_LABELS)


def test_auto_scale_halves_exploration_photos_only():
    assert S.auto_scale(500, 750) == 0.5          # the House camera: 5.9 cm -> 11.8 cm GSD
    assert S.auto_scale(250, 375) == 1.0
    assert S.auto_scale(120, 175) == 1.0
    assert S.auto_scale(3000, 4000) == 0.0625


def test_half_resolution_inference_keeps_labels_of_an_exploration_photo():
    """A House photo as the exploration flight takes it (paper camera, nadir from 60 m, 5.9 cm
    GSD): at half resolution (what segment does, 11.8 cm: inside the training range) labels are
    good, and at least as good as at full resolution (measured 0.96 vs 0.87)."""
    cam = CameraIntrinsics(22.2, 14.6, 30.0, 750, 500)
    r = render(build_scene("house"), cam, (4.0, -6.0, 60.0), 0.0, -90.0)
    hit = np.isfinite(r.depth)
    truth = L.base_label(r.labels)
    half = S.segment(r.rgb)
    full = S.segment(r.rgb, scale=1.0)
    acc_half = float((half[hit] == truth[hit]).mean())
    acc_full = float((full[hit] == truth[hit]).mean())
    assert acc_half > 0.9
    assert acc_half > acc_full


def test_segment_refuses_bad_images(tmp_path):
    with pytest.raises(InputError, match="expected an \\(h, w, 3\\) uint8 RGB image"):
        S.segment(np.zeros((10, 10), np.uint8))
    with pytest.raises(InputError, match="uint8"):
        S.segment(np.zeros((10, 10, 3), np.float32))
    with pytest.raises(InputError, match="too small"):
        S.segment(np.zeros((4, 40, 3), np.uint8))
    with pytest.raises(InputError, match="scale 0 outside"):
        S.segment(np.zeros((16, 16, 3), np.uint8), scale=0)
    bad = tmp_path / "w.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(InputError, match="w.pt: not a segmentation weights file"):
        S.segment(np.zeros((16, 16, 3), np.uint8), weights=bad)


def test_held_out_house_render_segmented_well():
    """The House is never rendered for training; an oblique view from the south-west."""
    house = build_scene("house")
    r = render(house, CAM, (-25.0, -30.0, 30.0), 40.0, -40.0)
    pred = S.segment(r.rgb)
    hit = np.isfinite(r.depth)
    truth = L.base_label(r.labels)
    acc = float((pred[hit] == truth[hit]).mean())
    assert acc > 0.7
    # Each of the large classes is found where it is (IoU well above chance).
    for c in (L.BUILDING, L.LOW_VEGETATION, L.TREE, L.STREET):
        inter = np.sum((pred == c) & (truth == c) & hit)
        union = np.sum(((pred == c) | (truth == c)) & hit)
        assert inter / union > 0.3, L.name_of(c)


@pytest.mark.data
@pytest.mark.skipif(not (ZURICH / "response_img").is_dir(),
                    reason="real data ../shared/data/zurich_ortho absent")
def test_zurich_orthophoto_trees_found_better_than_chance():
    """Real 0.5 m orthophotos, the four masked tiles (held out from training, adaptation and the
    choice of the tree-logit offset). Measured with the shipped weights (seg_v3): tree-vs-rest
    agreement 0.795 (all "not tree": 0.771; seg_v2 0.714), tree IoU 0.427, precision 0.544,
    recall 0.666 (seg_v2: 0.38, 0.43, 0.78)."""
    from PIL import Image

    agree = n = tp = fp = fn = 0
    for m in sorted((ZURICH / "response_img").glob("*.tif")):
        rgb = np.asarray(Image.open(ZURICH / "img" / m.name).convert("RGB"))
        truth = np.asarray(Image.open(m)) > 0
        pred = S.segment(rgb) == L.TREE
        agree += int((pred == truth).sum())
        n += truth.size
        tp += int((pred & truth).sum())
        fp += int((pred & ~truth).sum())
        fn += int((~pred & truth).sum())
    assert agree / n > 0.785                            # all "not tree": 0.771; seg_v2: 0.714
    assert tp / (tp + fp + fn) > 0.41                   # seg_v2: 0.38, seg_v1: 0.16
    # Precision well above the tree share of the tiles (0.23, chance level); seg_v2: 0.43.
    assert tp / max(tp + fp, 1) > 0.52
    assert tp / max(tp + fn, 1) > 0.62                  # seg_v2: 0.78, seg_v1: 0.25


@pytest.mark.data
@pytest.mark.skipif(not (ZURICH / "response_img").is_dir(),
                    reason="real data ../shared/data/zurich_ortho absent")
def test_domain_adaptation_pool_never_shows_the_masked_test_tiles():
    """The unlabelled real images used in training must not contain the four test tiles:
    found by content (big_img contains tile 00, re-encoded), not only by file name."""
    from numpy.lib.stride_tricks import sliding_window_view
    from PIL import Image

    sys.path.insert(0, str(ROOT / "tools"))
    import train_segmentation as T

    pool = T.real_pool(ZURICH)
    assert len(pool) == 22                               # 21 unmasked tiles + big_img

    def coarse(a):                                       # 5 x 5 px block means, float
        h, w = a.shape[0] // 5 * 5, a.shape[1] // 5 * 5
        return a[:h, :w].reshape(h // 5, 5, w // 5, 5, -1).mean(axis=(1, 3))

    found = 0
    for m in sorted((ZURICH / "response_img").glob("*.tif")):
        tile = coarse(np.asarray(Image.open(ZURICH / "img" / m.name).convert("RGB"), float))
        th, tw = tile.shape[:2]
        for rgb, usable in pool:
            img = coarse(rgb.astype(float))
            if img.shape[0] < th or img.shape[1] < tw:
                continue
            win = sliding_window_view(img, (th, tw, 3))[:, :, 0]
            diff = np.abs(win - tile).mean(axis=(2, 3, 4))
            for r, c in zip(*np.nonzero(diff < 4.0)):     # the same ground, re-encoded
                found += 1
                assert not usable[r * 5:(r + th) * 5, c * 5:(c + tw) * 5].any(), m.name
    assert found >= 1                                    # tile 00 inside big_img was seen


@pytest.mark.slow
def test_training_script_runs_end_to_end_and_writes_loadable_weights(tmp_path):
    sys.path.insert(0, str(ROOT / "tools"))
    import train_segmentation as T

    out, report = tmp_path / "w.pt", tmp_path / "r.json"
    assert T.main(["--scenes", "2", "--views", "2", "--minutes", "0.05", "--workers", "1",
                   "--out", str(out), "--report", str(report)]) == 0
    model = S.load_model(str(out))
    assert isinstance(model, S.UNet)
    import json
    r = json.loads(report.read_text())
    assert 0.0 <= r["house"]["pixel_accuracy"] <= 1.0 and r["train"]["iterations"] >= 1
