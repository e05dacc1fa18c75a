#!/usr/bin/env python3
"""Where ONNX Runtime's CPU provider spends an ACT query, and how close it runs to the cores.

    .venv/bin/python policies/tools/profile_ort.py target/policies/act_paper/act.onnx

Runs the graph on the CPU provider (all graph optimisations, N threads) with ONNX Runtime's
profiler, then prints time per operator type and the throughput (GFLOP/s) of the largest
convolutions and matrix products, next to PyTorch's fp32 matrix product on the same threads
as the machine's practical ceiling. It answers one question: is fp32 left any room?
"""

import argparse
import collections
import json
import math
import os
import tempfile
import time

import numpy as np
import onnxruntime as ort


def node_flops(op: str, inputs: list, output: list) -> float | None:
    """Multiply-adds x 2 of a Conv or a (fused) matrix product, from its profiled shapes."""
    shape = lambda t: next(iter(t.values()))  # noqa: E731
    try:
        if op == "Conv":
            w = shape(inputs[1])  # [out, in/groups, kh, kw]
            return 2.0 * math.prod(shape(output[0])) * math.prod(w[1:])
        if op in ("Gemm", "MatMul", "FusedMatMul"):
            a, out = shape(inputs[0]), shape(output[0])
            return 2.0 * math.prod(out) * a[-1]
    except (IndexError, StopIteration, TypeError):
        return None
    return None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model", help="an ONNX graph, e.g. target/policies/act_paper/act.onnx")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--queries", type=int, default=10)
    p.add_argument("--top", type=int, default=12, help="how many of the largest nodes to list")
    args = p.parse_args()

    so = ort.SessionOptions()
    so.intra_op_num_threads = args.threads
    so.inter_op_num_threads = 1
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.enable_profiling = True
    so.profile_file_prefix = os.path.join(tempfile.mkdtemp(), "ort_profile")
    session = ort.InferenceSession(args.model, so, providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    feeds = {
        i.name: rng.random([d if isinstance(d, int) else 1 for d in i.shape], dtype=np.float32)
        for i in session.get_inputs()
    }
    ceiling = matmul_ceiling(args.threads)
    for _ in range(3):
        session.run(None, feeds)
    # Each round: one query, then the ceiling's product, so both see the same machine; 50 ms
    # apart, as in the inference bench, so that neither runtime's threads are still spinning
    # (libgomp and ONNX Runtime both spin-wait a while after their work) when the other runs.
    times_ms, ceiling_gflops = [], []
    for _ in range(args.queries):
        time.sleep(0.05)
        t = time.perf_counter()
        session.run(None, feeds)
        times_ms.append((time.perf_counter() - t) * 1e3)
        if ceiling:
            time.sleep(0.05)
            ceiling_gflops.append(ceiling())
    with open(session.end_profiling()) as f:
        events = json.load(f)

    # Per node, the median of its durations over the timed queries (the warm-up queries'
    # are dropped): this machine's speed swings within seconds.
    durations: dict[str, list] = collections.defaultdict(list)
    meta: dict[str, tuple] = {}
    for e in events:
        if e.get("cat") != "Node" or not e["name"].endswith("_kernel_time"):
            continue
        durations[e["name"]].append(e["dur"])
        meta[e["name"]] = (e["args"]["op_name"], e["args"].get("input_type_shape", []),
                           e["args"].get("output_type_shape", []))
    by_type = collections.Counter()
    by_node = {}
    for name, ds in durations.items():
        us = float(np.median(ds[-args.queries:]))
        op, inputs, output = meta[name]
        by_type[op] += us
        by_node[name] = (op, us, inputs, output)
    total_us = sum(by_type.values())

    print(f"{args.model}: median {np.median(times_ms):.1f} ms per query, {args.threads} threads "
          f"(kernels, each at its median: {total_us / 1e3:.1f} ms)")
    for op, us in by_type.most_common(10):
        print(f"  {op:24s} {us / 1e3:7.2f} ms  {100 * us / total_us:5.1f} %")

    rated = []
    for name, (op, us, inputs, output) in by_node.items():
        flops = node_flops(op, inputs, output)
        if flops:
            rated.append((us, flops, op, name))
    rated.sort(reverse=True)
    print(f"\nlargest {args.top} convolutions and matrix products:")
    for us, flops, op, name in rated[: args.top]:
        print(f"  {op:12s} {us / 1e3:6.2f} ms  {flops / us / 1e3:6.0f} GFLOP/s  {name.removesuffix('_kernel_time')[:60]}")
    sum_us = sum(r[0] for r in rated)
    sum_flops = sum(r[1] for r in rated)
    if rated:
        print(f"  all of them: {sum_flops / 1e9:.1f} GFLOP in {sum_us / 1e3:.1f} ms, "
              f"{sum_flops / sum_us / 1e3:.0f} GFLOP/s")

    if not ceiling_gflops:
        print("\n(no PyTorch in this environment: no ceiling to compare with)")
        return
    # The whole query's convolution and matrix-product work at the query's own time, over the
    # ceiling measured right after it.
    ratios = [sum_flops / (q * 1e-3) / 1e9 / c for q, c in zip(times_ms, ceiling_gflops)] if rated else []
    print(f"\nceiling: PyTorch fp32 matrix product 2048^3 on {args.threads} threads, interleaved: "
          f"median {np.median(ceiling_gflops):.0f} GFLOP/s ({min(ceiling_gflops):.0f}-{max(ceiling_gflops):.0f})")
    if ratios:
        print(f"whole query (those {sum_flops / 1e9:.1f} GFLOP over the query's time) / ceiling, per round: "
              f"median {np.median(ratios):.2f} ({min(ratios):.2f}-{max(ratios):.2f})")


def matmul_ceiling(threads: int):
    """A function timing 2048^3 fp32 products in PyTorch (GFLOP/s), or None without torch."""
    try:
        import torch
    except ImportError:
        return None
    torch.set_num_threads(threads)
    a, b = torch.randn(2048, 2048), torch.randn(2048, 2048)
    for _ in range(2):
        a @ b

    def best_of_three() -> float:
        # The best of three back to back: the first after a pause pays for caches and clocks.
        best_s = math.inf
        for _ in range(3):
            t = time.perf_counter()
            a @ b
            best_s = min(best_s, time.perf_counter() - t)
        return 2 * 2048**3 / best_s / 1e9

    return best_of_three

if __name__ == "__main__":
    main()
