#!/usr/bin/env bash
# The project-local Python environments (at the project root) for the policy runtime.
#
#   policies/tools/setup.sh             .venv/ with ONNX Runtime (about 20 MB): what the
#                                       console and the tests need; the console finds its
#                                       library there
#   policies/tools/setup.sh --export    also PyTorch, onnx, OpenVINO and Pillow in .venv/
#                                       (several GB: PyPI's torch is the CUDA build and needs
#                                       its nvidia packages even on CPU), for export.py,
#                                       quantize.py, the parity check and the benchmark's peers
#   policies/tools/setup.sh --openvino  also .venv-openvino/ with the onnxruntime-openvino
#                                       wheel (ONNX Runtime 1.24 built with the OpenVINO
#                                       execution provider; it cannot share .venv/ with the
#                                       plain wheel, both being the `onnxruntime` module)
#
# Everything comes from PyPI. Safe to run again: it installs only what is missing.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
ort_version="1.32.0"
base=("onnxruntime==$ort_version" "numpy")
export_pkgs=()
openvino=0
for arg in "$@"; do
  case "$arg" in
    --export) export_pkgs=("torch" "onnx" "openvino" "pillow") ;;
    --openvino) openvino=1 ;;
    *) echo "setup: unknown option $arg (expected --export, --openvino)" >&2; exit 2 ;;
  esac
done

# install VENV PACKAGE...: creates VENV if needed and installs the packages it lacks.
install() {
  local venv="$1"; shift
  if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
  fi
  local missing=()
  for spec in "$@"; do
    if ! "$venv/bin/python" -m pip show --quiet "${spec%%==*}" >/dev/null 2>&1; then
      missing+=("$spec")
    fi
  done
  if [ ${#missing[@]} -gt 0 ]; then
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "${missing[@]}"
  fi
  local lib
  lib=$(ls "$venv"/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.* 2>/dev/null | head -n 1)
  if [ -z "$lib" ]; then
    echo "setup: no libonnxruntime.so.* under $venv after installing" >&2
    exit 1
  fi
  echo "setup: ONNX Runtime at $lib"
}

install "$root/.venv" "${base[@]}" "${export_pkgs[@]}"
if [ "$openvino" = 1 ]; then
  install "$root/.venv-openvino" "onnxruntime-openvino" "numpy"
fi
