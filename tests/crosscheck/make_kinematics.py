#!/usr/bin/env python3
"""Reference vectors for the simulator's dVRK kinematics (tests/crosscheck/kinematics.rs).

Computed with numpy straight from shared/spec/dvrk-kinematics.md and the dVRK's own files
(assets/kinematics/dvrk/), deliberately NOT by porting srt-sim's Rust code:

    T = RotX(alpha) · TransX(A) · RotZ(theta) · TransZ(D)      (modified DH, per link)
    revolute: theta = theta0 + offset + q;   prismatic: D = D0 + offset + q
    ±1.5708 in the files is exactly ±π/2
    camera_from_tool = [SUJ_ECM(q) · ECM(q) · scope]⁻¹ · SUJ_PSM(q) · PSM(q) · tooltip
    SUJ(q) = world_origin_to_SUJ · DH(q) · SUJ_tip_to_tool_origin

    python3 tests/crosscheck/make_kinematics.py           # (re)write kinematics.json
    python3 tests/crosscheck/make_kinematics.py --check   # exit 1 if kinematics.json is stale

Matrices are lists of four ROWS. "camera" here is the dVRK's endoscope frame (the spec's
formula), not the console's OpenCV optical frame.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "assets" / "kinematics" / "dvrk"
OUT = Path(__file__).with_name("kinematics.json")
SEED = 20241214
CASES = 40
CHECK_TOL = 1e-12


def load(name: str) -> dict:
    text = (DATA / name).read_text()
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    text = re.sub(r"//[^\n]*", "", text)
    return json.loads(text)


def exact(v: float) -> float:
    return float(np.sign(v) * np.pi / 2) if abs(abs(v) - 1.5708) < 1e-9 else float(v)


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def trans(x: float, y: float, z: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = [x, y, z]
    return t


def dh(links: list[dict], q: list[float]) -> np.ndarray:
    t = np.eye(4)
    for link, qi in zip(links, q):
        theta, d = exact(link["theta"]), link["D"]
        if link["type"] == "revolute":
            theta += exact(link["offset"]) + qi
        else:
            d += link["offset"] + qi
        t = t @ rot_x(exact(link["alpha"])) @ trans(link["A"], 0, 0) @ rot_z(theta) @ trans(0, 0, d)
    return t


def rigid(tr: dict) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = np.array(tr["Rotation"])
    t[:3, 3] = tr["Translation"]
    return t


def build() -> dict:
    psm = load("PSM.json")["DH"]["joints"] + load("LND.json")["DH"]["joints"]
    tooltip = np.array(load("LND.json")["tooltip_offset"], dtype=float)
    ecm = load("ECM.json")["DH"]["links"]
    arms = {a["name"]: a for a in load("suj-simulated.json")["arms"]}
    scope = np.eye(4)
    scope[:3, :3] = [[0, 1, 0], [-1, 0, 0], [0, 0, 1]]

    def suj(name: str, q: list[float]) -> np.ndarray:
        a = arms[name]
        return rigid(a["world_origin_to_SUJ"]) @ dh(a["DH"]["links"], q) @ rigid(a["SUJ_tip_to_tool_origin"])

    def within(links: list[dict], rng: np.random.Generator) -> list[float]:
        return [float(rng.uniform(l["qmin"], l["qmax"])) for l in links]

    rng = np.random.default_rng(SEED)
    cases = []
    for _ in range(CASES):
        q_suj = {
            name: [float(v + rng.normal(0, 0.1)) for v in arms[name]["simulated_position"]]
            for name in ("ECM", "PSM1", "PSM2")
        }
        q_ecm = within(ecm, rng)
        world_from_scope = suj("ECM", q_suj["ECM"]) @ dh(ecm, q_ecm) @ scope
        case = {"suj": q_suj, "ecm": q_ecm, "world_from_scope": world_from_scope.tolist()}
        for arm in ("PSM1", "PSM2"):
            q_psm = within(psm, rng)
            world_from_rcm = suj(arm, q_suj[arm])
            camera_from_tool = np.linalg.inv(world_from_scope) @ world_from_rcm @ dh(psm, q_psm) @ tooltip
            case[arm.lower()] = {
                "q": q_psm,
                "world_from_rcm": world_from_rcm.tolist(),
                "camera_from_tool": camera_from_tool.tolist(),
            }
        cases.append(case)
    return {"generator": "tests/crosscheck/make_kinematics.py", "cases": cases}


def flatten(value) -> list[float]:
    """Every number in a JSON value, in document order."""
    if isinstance(value, dict):
        return [x for k in sorted(value) for x in flatten(value[k])]
    if isinstance(value, list):
        return [x for v in value for x in flatten(v)]
    return [float(value)] if isinstance(value, (int, float)) else []


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args()
    fresh = build()
    if args.check:
        a, b = flatten(json.loads(OUT.read_text())), flatten(fresh)
        if len(a) != len(b) or max(abs(x - y) for x, y in zip(a, b)) > CHECK_TOL:
            print("kinematics.json is stale: run python3 tests/crosscheck/make_kinematics.py")
            return 1
        print(f"kinematics.json is current ({len(fresh['cases'])} cases)")
        return 0
    OUT.write_text(json.dumps(fresh, indent=1) + "\n")
    print(f"wrote {OUT} ({len(fresh['cases'])} cases)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
