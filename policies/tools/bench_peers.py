#!/usr/bin/env python3
"""The Python peers of the console's ACT inference, timed on one query at a time:

- PyTorch eager fp32 (the baseline the bench's ratios are against);
- PyTorch eager with bf16 autocast;
- OpenVINO's own runtime in bf16, from the bundle's ONNX file.

    bench_peers.py --bundle target/policies/act_paper --threads 2 --iters 15

Prints one JSON object: per engine the median and every time in ms, and the output's
largest difference from PyTorch fp32 relative to that output's RMS. The PyTorch model is
rebuilt from export.py's seed, so it has the bundle's weights (random; for timing).
The Rust bench (`cargo bench -p srt-policy --bench act`) runs this and prints the table.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import srt_models as m  # noqa: E402
from export import parity_input  # noqa: E402


def timed(fn, iters: int, warmup: int = 2) -> tuple[list[float], np.ndarray]:
    out = None
    for _ in range(warmup):
        out = fn()
    times = []
    for _ in range(iters):
        t = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t) * 1000.0)
    return times, np.asarray(out, dtype=np.float32)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--bundle", type=Path, required=True)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--iters", type=int, default=15)
    p.add_argument("--size", choices=["tiny", "paper"], default="paper")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.set_num_interop_threads(1)
    cfg = m.ActConfig.paper() if a.size == "paper" else m.ActConfig.tiny()
    torch.manual_seed(0)
    model = m.ActPolicy(cfg).eval()
    shape = [1, cfg.cameras, 3, cfg.image_size, cfg.image_size]
    x = torch.from_numpy(parity_input(shape))
    result = {"threads": a.threads, "iters": a.iters, "engines": {}}

    def torch_fp32():
        with torch.inference_mode():
            return model(x).numpy()

    def torch_bf16():
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
            return model(x).float().numpy()

    times, ref = timed(torch_fp32, a.iters)
    rms = float(np.sqrt(np.mean(ref.astype(np.float64) ** 2)))
    engines = result["engines"]
    engines["pytorch_fp32"] = {"median_ms": statistics.median(times), "times_ms": times, "rel_err": 0.0}
    times, out = timed(torch_bf16, a.iters)
    engines["pytorch_bf16"] = {"median_ms": statistics.median(times), "times_ms": times,
                               "rel_err": float(np.abs(out - ref).max() / rms)}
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

        times, out = timed(openvino_bf16, a.iters)
        engines["openvino_bf16"] = {"median_ms": statistics.median(times), "times_ms": times,
                                    "rel_err": float(np.abs(out - ref).max() / rms),
                                    "version": ov.__version__}
    except ImportError as e:
        engines["openvino_bf16"] = {"error": f"openvino is not installed ({e}); pip install openvino"}
    result["torch_version"] = torch.__version__
    print(json.dumps(result))


if __name__ == "__main__":
    main()
