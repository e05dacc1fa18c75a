#!/usr/bin/env bash
# The console's fastest ACT path, made from the paper-size reference bundle:
# target/policies/act_paper_int8 (convolutions and linear layers in static int8, calibrated on simulator
# frames; see quantize.py). Renders 12 calibration observations (3 tasks × 4 moments of their
# scripted demonstrations) with `srt-console render`, then quantizes.
# Needs `policies/tools/setup.sh --export`.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$root"
export NODEVICE_SELECT=1 XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
reference=target/policies/act_paper
out=target/policies/act_paper_int8
if [ ! -f "$reference/manifest.toml" ]; then
  .venv/bin/python policies/tools/export.py act --size paper --name act_paper --out "$reference"
fi
calib=target/policies/calibration
dirs=()
for task in tissue_lift needle_handover knot_tying; do
  for at in 0 4 8 12; do
    dir="$calib/${task}_${at}"
    if [ ! -f "$dir/${task}_wrist_psm2.png" ]; then
      cargo run --release --quiet -p srt-console -- render --task "$task" --at-s "$at" --seed "$at" --out "$dir" >/dev/null
    fi
    dirs+=("$dir")
  done
done
.venv/bin/python policies/tools/quantize.py --bundle "$reference" --out "$out" --frames "${dirs[@]}"
