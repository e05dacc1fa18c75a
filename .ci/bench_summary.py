#!/usr/bin/env python3
"""Prints the median of every criterion benchmark in target/criterion, its share of the
10 ms control period (the per-tick budget is 50 us, 0.5 %), and its rate per second (the
simulator's frame benches: goal 60 Hz at 224x224, 30 Hz at default resolutions)."""
import json
import pathlib
import sys

CONTROL_PERIOD_NS = 10e6
root = pathlib.Path(__file__).resolve().parent.parent / "target" / "criterion"
rows = []
for est in sorted(root.glob("**/new/estimates.json")):
    bench = json.loads((est.parent / "benchmark.json").read_text())
    median_ns = json.loads(est.read_text())["median"]["point_estimate"]
    rows.append((bench["full_id"], median_ns))
if not rows:
    sys.exit("no criterion results under target/criterion")
width = max(len(name) for name, _ in rows)
print(f"{'benchmark':<{width}}  {'median':>12}  {'of 10 ms':>9}  {'per s':>10}")
for name, ns in rows:
    shown = f"{ns / 1e6:.2f} ms" if ns >= 1e6 else (f"{ns / 1e3:.3f} us" if ns >= 1e3 else f"{ns:.1f} ns")
    print(f"{name:<{width}}  {shown:>12}  {100 * ns / CONTROL_PERIOD_NS:>8.3f}%  {1e9 / ns:>10.1f}")
