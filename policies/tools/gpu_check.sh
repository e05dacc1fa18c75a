#!/usr/bin/env bash
# The policy runtime's GPU check: paper-size ACT, one query, on ONNX Runtime's CUDA (or
# TensorRT) provider, from Rust, through the same bench as the CPU figures. Goal: at most
# 5 ms per query on an H100. Kept to this one script so that it runs whenever a GPU is at hand.
#
#   policies/tools/gpu_check.sh prepare   # here, on the build machine: builds the bench
#                                         # binary into target/gpu-check/
#   policies/tools/gpu_check.sh run [cuda|tensor_rt|cpu]   # on the GPU machine
#
# `run` needs, on that machine:
# - a Python with PyTorch (SRT_BENCH_PYTHON, default python3) to export the paper-size
#   bundle into target/policies/act_paper (skipped when it is already there);
# - ONNX Runtime's GPU build: SRT_ORT_DYLIB naming its libonnxruntime.so, or the
#   onnxruntime-gpu wheel unpacked under SRT_GPU_SITE (its onnxruntime/capi/ is searched),
#   with the CUDA and cuDNN libraries it links on the loader's path.
# `run cpu` exercises the same steps on the CPU provider (any machine), as CI's machine can.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$root"
mode="${1:-run}"
case "$mode" in
  prepare)
    exe=$(cargo bench -p srt-policy --bench act --no-run --message-format=json 2>/dev/null |
      python3 -c 'import json,sys
for l in sys.stdin:
    m=json.loads(l)
    if m.get("reason")=="compiler-artifact" and m.get("target",{}).get("name")=="act" and m.get("executable"): print(m["executable"])' | tail -1)
    mkdir -p target/gpu-check
    cp "$exe" target/gpu-check/act
    echo "target/gpu-check/act: carry target/gpu-check (and target/policies/act_paper if exported here)"
    ;;
  run)
    provider="${2:-cuda}"
    export SRT_PROJECT_DIR="$root"
    export SRT_BENCH_PYTHON="${SRT_BENCH_PYTHON:-$(command -v python3)}"
    if [ -z "${SRT_ORT_DYLIB:-}" ] && [ -n "${SRT_GPU_SITE:-}" ]; then
      SRT_ORT_DYLIB=$(ls "$SRT_GPU_SITE"/onnxruntime/capi/libonnxruntime.so* 2>/dev/null | head -1)
      export SRT_ORT_DYLIB
      # The CUDA and cuDNN libraries of the nvidia-* wheels beside it, if any.
      for d in "$SRT_GPU_SITE"/nvidia/*/lib; do
        [ -d "$d" ] && export LD_LIBRARY_PATH="$d:${LD_LIBRARY_PATH:-}"
      done
    fi
    if [ "$provider" != cpu ] && [ -z "${SRT_ORT_DYLIB:-}" ]; then
      echo "gpu_check: no ONNX Runtime GPU build: set SRT_ORT_DYLIB or SRT_GPU_SITE" >&2
      exit 2
    fi
    command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,driver_version --format=csv,noheader || true
    bench=target/gpu-check/act
    [ -x "$bench" ] || { echo "gpu_check: $bench missing: run '$0 prepare' on the build machine" >&2; exit 2; }
    # Only ort from Rust on the chosen provider; PyTorch's CPU baseline runs where it can.
    SRT_BENCH_PROVIDER="$provider" SRT_BENCH_ENGINES=ort_local SRT_BENCH_ITERS="${SRT_BENCH_ITERS:-50}" \
      "$bench"
    ;;
  *)
    echo "usage: $0 prepare | run [cuda|tensor_rt|cpu]" >&2
    exit 2
    ;;
esac
