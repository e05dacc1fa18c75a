#!/usr/bin/env bash
# The project-local Python environment (.venv/ at the project root) for the policy runtime.
#
#   policies/tools/setup.sh            ONNX Runtime only (about 20 MB): what the console and
#                                      the tests need; the console finds its library in .venv/
#   policies/tools/setup.sh --export   also PyTorch, onnx and OpenVINO (several GB: PyPI's
#                                      torch is the CUDA build and needs its nvidia packages
#                                      even on CPU), for policies/tools/export.py, the parity
#                                      check and the inference benchmark's peers
#
# Everything comes from PyPI. Safe to run again: it installs only what is missing.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
venv="$root/.venv"
ort_version="1.32.0"
want=("onnxruntime==$ort_version" "numpy")
if [ "${1:-}" = "--export" ]; then
  want+=("torch" "onnx" "openvino")
fi
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
missing=()
for spec in "${want[@]}"; do
  name="${spec%%==*}"
  if ! "$venv/bin/python" -m pip show --quiet "$name" >/dev/null 2>&1; then
    missing+=("$spec")
  fi
done
if [ ${#missing[@]} -gt 0 ]; then
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "${missing[@]}"
fi
lib=$(ls "$venv"/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.* 2>/dev/null | head -n 1)
if [ -z "$lib" ]; then
  echo "setup: onnxruntime installed, but no libonnxruntime.so.* under $venv" >&2
  exit 1
fi
echo "setup: ONNX Runtime at $lib"
