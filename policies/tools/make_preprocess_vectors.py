#!/usr/bin/env python3
"""Reference vectors for the console's preprocessing (policies/runtime/src/preprocess.rs):
torch's antialiased bilinear resize (what torchvision's Resize does) of synthetic frames,
scaled to [0, 1] and normalised with ImageNet's mean and std, written as little-endian f32
under policies/runtime/tests/fixtures/preprocess/. Needs torch (setup.sh --export).

A frame's pixel (x, y, c) is (x * 7 + y * 13 + c * 50 + (x * y) % 31) % 256.
"""

from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
OUT = Path(__file__).resolve().parents[1] / "runtime" / "tests" / "fixtures" / "preprocess"

# name, native (w, h), input (w, h), rule
CASES = [
    ("down_stretch", (100, 75), (32, 24), "stretch"),
    ("down_crop", (64, 48), (20, 20), "center_crop"),
    ("up_stretch", (16, 12), (24, 24), "stretch"),
    ("endoscope", (1280, 1024), (224, 224), "stretch"),
]


def frame(w: int, h: int) -> np.ndarray:
    y, x, c = np.meshgrid(np.arange(h), np.arange(w), np.arange(3), indexing="ij")
    return ((x * 7 + y * 13 + c * 50 + (x * y) % 31) % 256).astype(np.uint8)


def preprocess(img: np.ndarray, out_w: int, out_h: int, rule: str) -> np.ndarray:
    h, w = img.shape[:2]
    if rule == "center_crop":
        target = out_w / out_h
        if w / h > target:
            cw = min(max(round(h * target), 1), w)
            x0 = (w - cw) // 2
            img = img[:, x0:x0 + cw]
        else:
            ch = min(max(round(w / target), 1), h)
            y0 = (h - ch) // 2
            img = img[y0:y0 + ch]
    t = torch.from_numpy(img.astype(np.float32)).permute(2, 0, 1)[None]
    r = F.interpolate(t, size=(out_h, out_w), mode="bilinear", antialias=True, align_corners=False)[0]
    r = r / 255.0
    r = (r - torch.from_numpy(MEAN)[:, None, None]) / torch.from_numpy(STD)[:, None, None]
    return r.numpy().astype("<f4")


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for name, (w, h), (ow, oh), rule in CASES:
        (OUT / f"{name}.f32").write_bytes(preprocess(frame(w, h), ow, oh, rule).tobytes())
        print(name, (w, h), "->", (ow, oh), rule)


if __name__ == "__main__":
    main()
