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
from planning.scene.render import render
from planning.scene.synthetic import build_scene
from planning.semantics import segmentation as S

ROOT = Path(__file__).resolve().parents[1]
ZURICH = ROOT.parent / "shared" / "data" / "zurich_ortho"
CAM = CameraIntrinsics(22.2, 14.6, 15.0, 375, 250)


def test_shipped_weights_are_small_and_load_with_weights_only():
    assert S.WEIGHTS_PATH.is_file()
    assert S.WEIGHTS_PATH.stat().st_size < 5e6
    payload = torch.load(S.WEIGHTS_PATH, map_location="cpu", weights_only=True)
    assert payload["meta"]["classes"] == list(S.CLASS_LABELS)
    n = sum(v.numel() for k, v in payload["state_dict"].items() if v.is_floating_point())
    assert 50_000 < n < 1_250_000


@pytest.mark.parametrize("h,w", [(96, 128), (121, 175), (37, 50)])
def test_segment_keeps_size_for_any_image_and_returns_known_ids(h, w):
    rgb = np.random.default_rng(h).integers(0, 256, (h, w, 3), dtype=np.uint8)
    lab = S.segment(rgb)
    assert lab.shape == (h, w) and lab.dtype == np.uint8
    assert set(np.unique(lab)) <= set(S.CLASS_LABELS)


def test_segment_refuses_bad_images(tmp_path):
    with pytest.raises(InputError, match="expected an \\(h, w, 3\\) uint8 RGB image"):
        S.segment(np.zeros((10, 10), np.uint8))
    with pytest.raises(InputError, match="uint8"):
        S.segment(np.zeros((10, 10, 3), np.float32))
    with pytest.raises(InputError, match="too small"):
        S.segment(np.zeros((4, 40, 3), np.uint8))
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
    from PIL import Image

    tp = fp = fn = 0
    for m in sorted((ZURICH / "response_img").glob("*.tif")):
        rgb = np.asarray(Image.open(ZURICH / "img" / m.name).convert("RGB"))
        truth = np.asarray(Image.open(m)) > 0
        pred = S.segment(rgb) == L.TREE
        tp += int((pred & truth).sum())
        fp += int((pred & ~truth).sum())
        fn += int((~pred & truth).sum())
    # Precision of the tree class must beat the tree share of the tiles (chance level).
    assert tp / max(tp + fp, 1) > 0.23
    assert tp / max(tp + fn, 1) > 0.1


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
