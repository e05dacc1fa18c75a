#!/usr/bin/env python3
"""Derives a faster bundle from a reference (fp32) ACT bundle: its convolutions in static
int8 (QDQ, per-channel weights), calibrated on simulator frames; everything else stays as
it is. The result is its own bundle directory, so the console lists it beside the reference
and fp32 stays the reference.

    quantize.py --bundle target/policies/act_paper --out target/policies/act_paper_int8conv \\
        --frames DIR [DIR ...]

Each frames DIR holds one observation as `srt-console render` writes it:
`<task>_<camera>.png` for the four cameras (endoscope_left, endoscope_right, wrist_psm1,
wrist_psm2). The frames are preprocessed as the console does (torch's antialiased bilinear
resize, the manifest's normalisation).

Only the convolutions are quantized: with the transformer's matrix products in int8 too,
the chunk moved by about 45 % of its RMS on this network (random weights); with the
convolutions alone, by 0.3-0.5 %.
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch
from PIL import Image
from torch.nn import functional as F

CAMERA_FILES = {
    "observation.images.endoscope.left": "endoscope_left",
    "observation.images.endoscope.right": "endoscope_right",
    "observation.images.wrist.psm1": "wrist_psm1",
    "observation.images.wrist.psm2": "wrist_psm2",
}


def manifest_cameras(text: str):
    """(feature, width, height, mean, std) of each [[cameras]] table, in order."""
    out = []
    for block in text.split("[[cameras]]")[1:]:
        block = block.split("\n[")[0]
        get = lambda key: re.search(rf"^{key} = (.*)$", block, re.M).group(1)  # noqa: E731
        out.append((get("feature").strip('"'), int(get("width")), int(get("height")),
                    np.array(eval(get("mean")), dtype=np.float32), np.array(eval(get("std")), dtype=np.float32)))
    return out


def preprocess(path: Path, w: int, h: int, mean, std) -> np.ndarray:
    img = np.asarray(Image.open(path).convert("RGB")).astype(np.float32)
    t = torch.from_numpy(img).permute(2, 0, 1)[None]
    r = F.interpolate(t, size=(h, w), mode="bilinear", antialias=True, align_corners=False)[0] / 255.0
    return ((r - torch.from_numpy(mean)[:, None, None]) / torch.from_numpy(std)[:, None, None]).numpy()


def observation(dir: Path, cameras) -> np.ndarray:
    images = []
    for feature, w, h, mean, std in cameras:
        name = CAMERA_FILES[feature]
        found = sorted(dir.glob(f"*_{name}.png"))
        if not found:
            sys.exit(f"{dir}: no *_{name}.png for {feature}")
        images.append(preprocess(found[0], w, h, mean, std))
    return np.stack(images)[None].astype(np.float32)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bundle", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--frames", type=Path, nargs="+", required=True)
    a = p.parse_args()
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    text = (a.bundle / "manifest.toml").read_text()
    if 'kind = "act"' not in text:
        sys.exit(f"{a.bundle}: only ACT bundles are quantized")
    cameras = manifest_cameras(text)
    samples = [observation(d, cameras) for d in a.frames]

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.it = iter([{"images": s} for s in samples])

        def get_next(self):
            return next(self.it, None)

    a.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        pre = Path(tmp) / "pre.onnx"
        quant_pre_process(str(a.bundle / "act.onnx"), str(pre))
        quantize_static(str(pre), str(a.out / "act.onnx"), Reader(), quant_format=QuantFormat.QDQ,
                        per_channel=True, activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        op_types_to_quantize=["Conv"])
    name = re.search(r'^name = "(.*)"$', text, re.M).group(1)
    text = re.sub(r'^name = ".*"$', f'name = "{name}_int8conv"', text, count=1, flags=re.M)
    text = re.sub(r'^notes = "(.*)"$',
                  lambda m: f'notes = "{m.group(1)}; convolutions static int8 (QDQ), calibrated on '
                            f'{len(samples)} simulator observations by quantize.py from {name}"',
                  text, count=1, flags=re.M)
    (a.out / "manifest.toml").write_text(text)
    shutil.rmtree(a.out / "parity", ignore_errors=True)
    print(f"{a.out}: {name} with int8 convolutions, calibrated on {len(samples)} observations")


if __name__ == "__main__":
    main()
