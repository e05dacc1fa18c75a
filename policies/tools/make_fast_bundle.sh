#!/usr/bin/env bash
# The console's fastest ACT path, made from the paper-size reference bundle:
# target/policies/act_paper_int8 (convolutions and linear layers in static int8, calibrated on
# simulator frames; see quantize.py). Renders with `srt-console render`:
# - 12 calibration observations: 3 tasks × 4 moments of their scripted demonstrations
#   (seconds 0, 4, 8, 12; seed = the second) in target/policies/calibration/;
# - 12 held-out observations the bench measures the fastest path's error on: other moments
#   (seconds 1, 5, 9, 13) of other scenes (seed 100 + the second) in target/policies/heldout/.
# Then quantizes, unless the bundle exists and was calibrated on the same observations.
# Idempotent: renders only what is missing. Needs `policies/tools/setup.sh --export`.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$root"
export NODEVICE_SELECT=1 XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
reference=target/policies/act_paper
out=target/policies/act_paper_int8
if [ ! -f "$reference/manifest.toml" ]; then
  .venv/bin/python policies/tools/export.py act --size paper --name act_paper --out "$reference"
fi
render() { # task, second, seed, dir
  if [ ! -f "$4/${1}_wrist_psm2.png" ]; then
    cargo run --release --quiet -p srt-console -- render --task "$1" --at-s "$2" --seed "$3" --out "$4" >/dev/null
  fi
}
calibration=()
for task in tissue_lift needle_handover knot_tying; do
  for at in 0 4 8 12; do
    dir="target/policies/calibration/${task}_${at}"
    render "$task" "$at" "$at" "$dir"
    calibration+=("$dir")
  done
  for at in 1 5 9 13; do
    render "$task" "$at" "$((100 + at))" "target/policies/heldout/${task}_${at}"
  done
done
stamp="$out/.calibrated_on"
# A bundle from before quantize.py kept the reference's parity outputs is rebuilt: without
# them the console refuses it on load.
if [ -f "$out/manifest.toml" ] && [ -f "$out/parity/parity.json" ] \
  && [ "$(cat "$stamp" 2>/dev/null)" = "${calibration[*]}" ]; then
  exit 0
fi
.venv/bin/python policies/tools/quantize.py --bundle "$reference" --out "$out" --frames "${calibration[@]}"
echo "${calibration[*]}" > "$stamp"
