#!/usr/bin/env bash
# The one setup step for SRT Console: the README's two commands (run the console, run the
# tests) and `.ci/run` all call it first. Safe to run again: it does only what is missing,
# and nothing once everything is there.
#
# 1. System packages (Debian/Ubuntu), installed with apt-get as root (or with sudo where it
#    needs no password); otherwise it prints the one command to run and stops:
#      mesa-vulkan-drivers, libvulkan1  Mesa's software Vulkan (lavapipe): the simulator's
#                                       cameras render on machines without a GPU
#      libudev-dev, pkg-config          gilrs (the gamepad deadman) links libudev
#      python3-venv                     the project-local Python environments below
#      build-essential                  only if there is no C compiler (for -sys crates)
#      xvfb                             with --bench only: the console bench's real window
# 2. The project-local Python environments (at the project root) for the policy runtime:
#      policies/tools/setup.sh             .venv/ with ONNX Runtime (about 20 MB): what the
#                                          console and the tests need; the console finds
#                                          its library there
#      policies/tools/setup.sh --export    also PyTorch, onnx, OpenVINO and Pillow in .venv/
#                                          (several GB: PyPI's torch is the CUDA build and
#                                          needs its nvidia packages even on CPU), for
#                                          export.py, quantize.py, the parity check and the
#                                          benchmark's peers
#      policies/tools/setup.sh --openvino  also .venv-openvino/ with the onnxruntime-openvino
#                                          wheel (ONNX Runtime 1.24 built with the OpenVINO
#                                          execution provider; it cannot share .venv/ with
#                                          the plain wheel, both being the `onnxruntime`
#                                          module)
#    --no-system skips step 1 (a machine whose packages are managed otherwise).
#
# Everything comes from Debian's archive and PyPI.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
ort_version="1.32.0"
base=("onnxruntime==$ort_version" "numpy")
export_pkgs=()
openvino=0
system=1
bench=0
for arg in "$@"; do
  case "$arg" in
    --export) export_pkgs=("torch" "onnx" "openvino" "pillow") ;;
    --openvino) openvino=1 ;;
    --bench) bench=1 ;;
    --no-system) system=0 ;;
    *) echo "setup: unknown option $arg (expected --export, --openvino, --bench, --no-system)" >&2; exit 2 ;;
  esac
done

# 1. System packages.
if [ "$system" = 1 ]; then
  wanted=(mesa-vulkan-drivers libvulkan1 libudev-dev pkg-config python3-venv)
  [ "$bench" = 1 ] && wanted+=(xvfb)
  command -v cc >/dev/null 2>&1 || wanted+=(build-essential)
  missing=()
  if command -v dpkg >/dev/null 2>&1; then
    for pkg in "${wanted[@]}"; do
      dpkg -s "$pkg" >/dev/null 2>&1 || missing+=("$pkg")
    done
  else
    echo "setup: not a Debian system: install Mesa's Vulkan drivers (lavapipe), libudev's headers, pkg-config and Python's venv yourself, then run with --no-system" >&2
    exit 1
  fi
  if [ ${#missing[@]} -gt 0 ]; then
    command_line="apt-get update && apt-get install -y --no-install-recommends ${missing[*]}"
    if [ "$(id -u)" = 0 ]; then
      sudo=()
    elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
      sudo=(sudo)
    else
      echo "setup: missing system packages: ${missing[*]}" >&2
      echo "setup: run this once as root, then run setup again:" >&2
      echo "  sudo sh -c '$command_line'" >&2
      exit 1
    fi
    echo "setup: installing ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    "${sudo[@]}" apt-get update -qq
    "${sudo[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  fi
fi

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
