"""Pixel-wise semantic segmentation of exploration images (paper §3.2: an FCN labels every
image; the labels are then voted onto the proxy's 3D points).

The paper fine-tuned FCN-8s on 3069 real UAV / aerial images. No pretrained weights can be
downloaded here, so this is a small U-Net (about 0.23 M parameters, under 1 MB of float32 weights)
trained from scratch on rendered, labelled nadir and oblique images of randomised synthetic
scenes, with unlabelled real orthophotos for domain adaptation (``tools/train_segmentation.py``;
the House scene and the masked Zurich tiles are held out). The classes are the paper's six:
other, building, street, low vegetation, tree, car; the network's class index *is* the label id
in :mod:`planning.labels` (0..5). Water is not a network class (it is learnt as other); road
subtypes come from map overlays (:mod:`planning.semantics.osm`), not from pixels.

``segment(rgb)`` runs the network at the ground sampling distance it was trained at: images
with a long side over 400 px are halved (see :func:`auto_scale`), the logits are up-sampled back
to full size; CPU, inference mode. Weights ship in ``planning/semantics/weights/seg_v3.pt`` and
are loaded with ``torch.load(..., weights_only=True)`` (a dict of tensors and plain metadata, no
pickled code). Measured accuracy and speed: docs/semantics.md.
"""

from __future__ import annotations

import functools
import logging
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .. import labels as L
from ..errors import InputError

log = logging.getLogger(__name__)

# Network class index -> label id (identity, kept explicit as the contract).
CLASS_LABELS: tuple[int, ...] = (L.OTHER, L.BUILDING, L.STREET, L.LOW_VEGETATION, L.TREE, L.CAR)
N_CLASSES = len(CLASS_LABELS)
WEIGHTS_PATH = Path(__file__).with_name("weights") / "seg_v3.pt"
DEFAULT_CHANNELS = (16, 32, 48, 64)
# Input normalisation (fixed, not per image: absolute colour is a cue for vegetation).
MEAN_RGB = (0.45, 0.47, 0.42)
STD_RGB = (0.22, 0.21, 0.22)
# segment() halves larger images to this long side (see auto_scale).
MAX_INPUT_SIDE_PX = 400


def _block(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True),
        nn.Conv2d(cout, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True))


class UNet(nn.Module):
    """Encoder of ``len(channels)`` levels (max-pool between), decoder with transposed-conv
    up-sampling and skip connections, 1x1 classifier. Input (b, 3, h, w) with h, w multiples of
    2^(levels-1); output logits (b, N_CLASSES, h, w)."""

    def __init__(self, channels: tuple[int, ...] = DEFAULT_CHANNELS, n_classes: int = N_CLASSES):
        super().__init__()
        self.channels = tuple(int(c) for c in channels)
        self.enc = nn.ModuleList()
        cin = 3
        for c in self.channels:
            self.enc.append(_block(cin, c))
            cin = c
        self.up = nn.ModuleList()
        self.dec = nn.ModuleList()
        for c_hi, c_lo in zip(self.channels[::-1][:-1], self.channels[::-1][1:]):
            self.up.append(nn.ConvTranspose2d(c_hi, c_lo, 2, stride=2))
            self.dec.append(_block(2 * c_lo, c_lo))
        self.head = nn.Conv2d(self.channels[0], n_classes, 1)

    @property
    def stride(self) -> int:
        """The encoder's downsampling factor: input sides must be multiples of it."""
        return 2 ** (len(self.channels) - 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(b, 3, h, w) normalised images (:func:`to_tensor`) -> (b, n_classes, h, w) logits."""
        skips = []
        for i, blk in enumerate(self.enc):
            if i:
                x = nn.functional.max_pool2d(x, 2)
            x = blk(x)
            skips.append(x)
        for up, dec, skip in zip(self.up, self.dec, skips[-2::-1]):
            x = dec(torch.cat([up(x), skip], dim=1))
        return self.head(x)


def to_tensor(rgb: np.ndarray) -> torch.Tensor:
    """(h, w, 3) or (b, h, w, 3) uint8 -> normalised float tensor (b, 3, h, w)."""
    a = torch.from_numpy(np.array(rgb, dtype=np.uint8, copy=True)).float().div_(255.0)
    if a.ndim == 3:
        a = a[None]
    a = a.permute(0, 3, 1, 2)
    mean = torch.tensor(MEAN_RGB).view(1, 3, 1, 1)
    std = torch.tensor(STD_RGB).view(1, 3, 1, 1)
    return (a - mean) / std


def save_weights(model: UNet, path: str | Path, meta: dict | None = None) -> None:
    """Weights as a plain dict (``state_dict`` + ``meta``), loadable with weights_only=True."""
    from ..io_util import atomic_path

    payload = {"state_dict": {k: v.detach().clone() for k, v in model.state_dict().items()},
               "meta": {"channels": list(model.channels), "classes": list(CLASS_LABELS),
                        "mean_rgb": list(MEAN_RGB), "std_rgb": list(STD_RGB),
                        "format": 1, **(meta or {})}}
    with atomic_path(path) as tmp:
        torch.save(payload, str(tmp))


@functools.lru_cache(maxsize=4)
def load_model(path: str | Path = WEIGHTS_PATH) -> UNet:
    """The network with shipped (or given) weights, in eval mode; cached per path."""
    src = str(path)
    try:
        payload = torch.load(src, map_location="cpu", weights_only=True)
        meta = payload["meta"]
        model = UNet(tuple(meta["channels"]), len(meta["classes"]))
        model.load_state_dict(payload["state_dict"])
    except FileNotFoundError:
        raise InputError("segmentation weights not found (train them with "
                         "tools/train_segmentation.py)", source=src) from None
    except Exception as e:  # unpickling / shape errors: a wrong or corrupt file
        raise InputError(f"not a segmentation weights file of this version ({e})",
                         source=src) from None
    if list(meta["classes"]) != list(CLASS_LABELS):
        raise InputError(f"weights are for classes {meta['classes']}, expected "
                         f"{list(CLASS_LABELS)}", source=src)
    model.eval()
    return model


def auto_scale(h: int, w: int) -> float:
    """Input scale at which ``segment`` runs the network on an (h, w) image: halved until the
    long side is at most ``MAX_INPUT_SIDE_PX``.

    Why: the network was trained on 128 x 96 px renders at 3-80 cm GSD. A 750 x 500 exploration
    photo at 60 m (5.9 cm GSD) halves to 375 x 250 px at 11.8 cm, the middle of that range, at a
    quarter of the cost; the logits are up-sampled back, so label edges stay within one input
    pixel (12 cm), well under the 0.5 m proxy grid the labels are voted onto."""
    s = 1.0
    while max(h, w) * s > MAX_INPUT_SIDE_PX:
        s *= 0.5
    return s


def predict_logits(model: UNet, rgb: np.ndarray, scale: float = 1.0) -> torch.Tensor:
    """(h, w, 3) uint8 -> logits (N_CLASSES, h, w). The image is resampled by ``scale`` (area
    average when shrinking, bilinear when enlarging), padded to the network stride (reflect),
    and the logits are resampled (bilinear) back to (h, w)."""
    h, w = rgb.shape[:2]
    x = to_tensor(rgb)
    if scale != 1.0:
        size = (max(8, round(h * scale)), max(8, round(w * scale)))
        x = nn.functional.interpolate(x, size=size, mode="area" if scale < 1 else "bilinear")
    hs, ws = x.shape[2:]
    s = model.stride
    ph, pw = (-hs) % s, (-ws) % s
    if ph or pw:
        x = nn.functional.pad(x, (0, pw, 0, ph), mode="reflect" if min(hs, ws) > max(ph, pw)
                              else "replicate")
    with torch.inference_mode():
        logits = model(x)[:, :, :hs, :ws]
        if (hs, ws) != (h, w):
            logits = nn.functional.interpolate(logits, size=(h, w), mode="bilinear",
                                               align_corners=False)
        return logits[0]


def segment(rgb: np.ndarray, weights: str | Path = WEIGHTS_PATH,
            scale: float | None = None) -> np.ndarray:
    """Label image of one RGB image: (h, w, 3) uint8 -> (h, w) uint8 label ids (0..5).
    ``scale``: input resampling factor (None: :func:`auto_scale`; 2.0 doubles the size, e.g. for
    coarse 0.5 m orthophotos)."""
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        raise InputError(f"expected an (h, w, 3) uint8 RGB image, got shape {a.shape} dtype "
                         f"{a.dtype}", source="segment")
    if min(a.shape[:2]) < 8:
        raise InputError(f"image {a.shape[1]}x{a.shape[0]} px is too small (min 8x8)",
                         source="segment")
    if scale is not None and not 0.05 <= scale <= 8.0:
        raise InputError(f"scale {scale} outside 0.05..8", source="segment")
    model = load_model(str(weights))
    s = auto_scale(*a.shape[:2]) if scale is None else float(scale)
    cls = predict_logits(model, a, s).argmax(dim=0).numpy().astype(np.uint8)
    return np.asarray(CLASS_LABELS, dtype=np.uint8)[cls]
