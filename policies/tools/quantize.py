#!/usr/bin/env python3
"""Derives a faster bundle from a reference (fp32) ACT bundle: its convolutions and linear
layers in static int8 (QDQ, per-channel weights), calibrated on simulator frames; the
attention products and the action head stay float. The result is its own bundle
directory, so the console lists it beside the reference and fp32 stays the reference.

    quantize.py --bundle target/policies/act_paper --out target/policies/act_paper_int8conv \\
        --frames DIR [DIR ...]

Each frames DIR holds one observation as `srt-console render` writes it:
`<task>_<camera>.png` for the four cameras (endoscope_left, endoscope_right, wrist_psm1,
wrist_psm2). The frames are preprocessed as the console does (torch's antialiased bilinear
resize, the manifest's normalisation).

What is quantized was measured on the paper-size network (random weights, its head started
at the mean action), decoded against the same anchor, run on OpenVINO in bf16, 2 threads:

| int8 | time | decoded difference from fp32 |
|---|---|---|
| nothing (bf16 alone) | 87 ms | 0.21 mm |
| convolutions | 69 ms | 0.29 mm, 0.12° |
| convolutions, linear layers, attention products, head | 55 ms | 0.65 mm, 0.59° |
| convolutions, linear layers (the default) | 48 ms | 0.48 mm, 0.27° |

The node names are those after ONNX Runtime's pre-processing (`MatMulAddFusion` makes the
linear layers `Gemm`s; the attention products stay `MatMul`s).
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
    p.add_argument("--ops", default="Conv,Gemm", help="the operator types to quantize, comma-separated")
    p.add_argument("--exclude", default="/head/MatMul/MatMulAddFusion",
                   help="node names left in float, comma-separated (default: the action head)")
    p.add_argument("--method", default="minmax", choices=["minmax", "percentile", "entropy"])
    a = p.parse_args()
    from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType,
                                          quantize_static)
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
                        op_types_to_quantize=a.ops.split(","),
                        nodes_to_exclude=[n for n in a.exclude.split(",") if n],
                        calibrate_method={"minmax": CalibrationMethod.MinMax,
                                          "percentile": CalibrationMethod.Percentile,
                                          "entropy": CalibrationMethod.Entropy}[a.method])
    name = re.search(r'^name = "(.*)"$', text, re.M).group(1)
    text = re.sub(r'^name = ".*"$', f'name = "{a.out.name}"', text, count=1, flags=re.M)
    text = re.sub(r'^notes = "(.*)"$',
                  lambda m: f'notes = "{m.group(1)}; {a.ops} in static int8 (QDQ, {a.method}), calibrated on '
                            f'{len(samples)} simulator observations by quantize.py from {name}"',
                  text, count=1, flags=re.M)
    # The reference it was derived from, which a refusal on load names as the one to use.
    text = text.replace("[provenance]\n", f'[provenance]\nderived_from = "{name}"\n', 1)
    text = text.rstrip("\n") + "\n\n[runtime]\nprovider = \"openvino_bf16\"\n"
    (a.out / "manifest.toml").write_text(text)
    # The reference's parity outputs (PyTorch fp32): on load the console runs the parity input
    # on the engine the bundle gets and refuses it beyond its [parity] tolerance (default
    # 0.5 mm and 0.5 degrees), so the int8 bundle proves itself on each machine.
    shutil.rmtree(a.out / "parity", ignore_errors=True)
    shutil.copytree(a.bundle / "parity", a.out / "parity")
    print(f"{a.out}: {name} with {a.ops} in int8, calibrated on {len(samples)} observations")


if __name__ == "__main__":
    main()
