#!/usr/bin/env python3
"""The Python peers of the console's ACT inference, served one query at a time:

- PyTorch eager fp32 (the baseline the bench's ratios are against);
- PyTorch eager with bf16 autocast;
- OpenVINO's own runtime in bf16, from the bundle's ONNX file.

    bench_peers.py --bundle target/policies/act_paper --threads 2

The Rust bench (`cargo bench -p srt-policy --bench act`) starts this as a server and runs its
engines interleaved with its own, query by query, so that a slow spell of this noisy machine
falls on every engine of a round alike and each round's ratios are against the baseline of
the same round. Protocol, one JSON object per line on stdout:

- at start: `{"ready": true, "engines": {name: {"rel_err": ..} or {"error": ..}}, ..}`, where
  `rel_err` is the output's largest difference from PyTorch fp32 relative to that output's
  RMS;
- then for each `run <name>` line on stdin: `{"ms": <time of that one query>}` (or
  `{"error": ..}`); `quit` or end of input stops it.

The PyTorch model is rebuilt from export.py's seed, so it has the bundle's weights (random;
for timing).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import srt_models as m  # noqa: E402
from export import parity_input  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--bundle", type=Path, required=True)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--size", choices=["tiny", "paper"], default="paper")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.set_num_interop_threads(1)
    cfg = m.ActConfig.paper() if a.size == "paper" else m.ActConfig.tiny()
    torch.manual_seed(0)
    model = m.ActPolicy(cfg).eval()
    shape = [1, cfg.cameras, 3, cfg.image_size, cfg.image_size]
    x = torch.from_numpy(parity_input(shape))

    def torch_fp32():
        with torch.inference_mode():
            return model(x).numpy()

    def torch_bf16():
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
            return model(x).float().numpy()

    engines = {"pytorch_fp32": torch_fp32, "pytorch_bf16": torch_bf16}
    report = {"ready": True, "threads": a.threads, "torch_version": torch.__version__, "engines": {}}
    try:
        import openvino as ov

        core = ov.Core()
        compiled = core.compile_model(str(a.bundle / "act.onnx"), "CPU", {
            "INFERENCE_PRECISION_HINT": "bf16",
            "INFERENCE_NUM_THREADS": a.threads,
            "PERFORMANCE_HINT": "LATENCY",
        })
        request = compiled.create_infer_request()
        xn = x.numpy()

        def openvino_bf16():
            request.infer({"images": xn})
            return request.get_output_tensor(0).data.copy()

        engines["openvino_bf16"] = openvino_bf16
        report["openvino_version"] = ov.__version__
    except ImportError as e:
        report["engines"]["openvino_bf16"] = {"error": f"openvino is not installed ({e}); pip install openvino"}

    ref = None
    for name, fn in engines.items():
        out = None
        for _ in range(2):  # warm-up
            out = np.asarray(fn(), dtype=np.float32)
        if ref is None:
            ref = out
        rms = float(np.sqrt(np.mean(ref.astype(np.float64) ** 2)))
        report["engines"][name] = {"rel_err": float(np.abs(out - ref).max() / rms),
                                   "max_abs": float(np.abs(out - ref).max())}
    print(json.dumps(report), flush=True)
    for line in sys.stdin:
        words = line.split()
        if not words or words[0] == "quit":
            break
        if words[0] == "run" and len(words) == 2 and words[1] in engines:
            t = time.perf_counter()
            engines[words[1]]()
            print(json.dumps({"ms": (time.perf_counter() - t) * 1000.0}), flush=True)
        else:
            print(json.dumps({"error": f"unknown command {line.strip()!r}"}), flush=True)


if __name__ == "__main__":
    main()
