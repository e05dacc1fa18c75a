#!/usr/bin/env python3
"""Reference vectors for the Rust cross-check test (tests/crosscheck/crosscheck.rs).

Everything here is computed straight from shared/spec/action-representations.md, with
numpy, deliberately NOT by porting srt-core's Rust code: two implementations agreeing is
the point.

    python3 tests/crosscheck/make_vectors.py           # (re)write vectors.json
    python3 tests/crosscheck/make_vectors.py --check   # exit 1 if vectors.json is stale

Conventions in the JSON:
- a rotation matrix is a list of three ROWS;
- a quaternion is [w, x, y, z] (Hamilton), a unit quaternion;
- a 20-number action is per arm [x, y, z, r11, r21, r31, r12, r22, r32, jaw], psm1 then
  psm2 (the first two COLUMNS of the rotation matrix);
- JSON has no NaN or infinity: in the 6D cases a non-finite number is the string "nan",
  "inf" or "-inf";
- in "execution" (chunk execution over time) every time is an integer number of
  nanoseconds (`*_ns`), the policy step `step_s` is in seconds, "mode" is written as in a
  config file ({"mode": "temporal_ensembling", "k": ...} or {"mode": "receding_horizon",
  "execute_steps": ...}), a chunk target is per arm {position, quaternion_wxyz, jaw}, and
  "expected" holds one entry per servo tick: null (no target) or per arm {position,
  rotation, jaw}. A chunk is pushed just before tick `push_before_tick`, the first servo
  tick at or after its `pushed_at_ns`.

Each family draws from its own seeded generator, so adding cases to one family leaves the
others unchanged.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np

SEED = 20240613
OUT = Path(__file__).with_name("vectors.json")
SCRIPT = "tests/crosscheck/make_vectors.py"
ARMS = ("psm1", "psm2")
REPRESENTATIONS = ("camera_centric", "tool_centric", "hybrid_relative")
JAW_MIN, JAW_MAX = -0.698, 1.396
STD_FLOOR = 0.01
CHECK_TOL = 1e-12


def family_rng(family: int) -> np.random.Generator:
    return np.random.default_rng([SEED, family])


# --- rotations -------------------------------------------------------------------------


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A random proper rotation: QR of a Gaussian matrix, signs fixed so QR is unique."""
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    assert np.allclose(q.T @ q, np.eye(3), atol=1e-14) and np.linalg.det(q) > 0
    return q


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: the rotation by `angle` about `axis`."""
    k = axis / np.linalg.norm(axis)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * kx + (1.0 - math.cos(angle)) * kx @ kx


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Shepperd's method, [w, x, y, z]; the sign is whatever the branch gives."""
    tr = np.trace(m)
    if tr > max(m[0, 0], m[1, 1], m[2, 2]):
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [s / 4, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] >= m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4]
    q = np.array(q)
    q /= np.linalg.norm(q)
    assert np.allclose(quat_to_matrix(q), m, atol=1e-13)
    return q


def six_d(m: np.ndarray) -> list[float]:
    """First two columns, column 1 then column 2."""
    return [*m[:, 0], *m[:, 1]]


def pose_json(p: np.ndarray, m: np.ndarray) -> dict:
    return {"position": list(p), "rotation": m.tolist(), "quaternion_wxyz": list(matrix_to_quat(m))}


# --- family 1: the three representations -----------------------------------------------


def encode(rep: str, anchor_p, anchor_r, p, r) -> tuple[np.ndarray, np.ndarray]:
    """The spec's table: (position part, rotation part) of one chunk element."""
    if rep == "camera_centric":
        return p, r
    if rep == "tool_centric":
        return anchor_r.T @ (p - anchor_p), anchor_r.T @ r
    if rep == "hybrid_relative":
        return p - anchor_p, anchor_r.T @ r
    raise ValueError(rep)


def representation_cases(n_cases: int = 42) -> list[dict]:
    rng = family_rng(1)
    cases = []
    for _ in range(n_cases):
        anchor = {a: (rng.uniform(-0.2, 0.2, 3), random_rotation(rng)) for a in ARMS}
        steps = int(rng.integers(5, 9))
        targets = [
            {a: (rng.uniform(-0.2, 0.2, 3), random_rotation(rng), rng.uniform(JAW_MIN, JAW_MAX)) for a in ARMS}
            for _ in range(steps)
        ]
        encoded = {}
        for rep in REPRESENTATIONS:
            rows = []
            for t in targets:
                row = []
                for a in ARMS:
                    p, r = encode(rep, *anchor[a], *t[a][:2])
                    row += [*p, *six_d(r), t[a][2]]
                rows.append(row)
            encoded[rep] = rows
        cases.append(
            {
                "anchor": {a: pose_json(*anchor[a]) for a in ARMS},
                "targets": [{a: {**pose_json(*t[a][:2]), "jaw": t[a][2]} for a in ARMS} for t in targets],
                "encoded": encoded,
            }
        )
    return cases


# --- family 2: Gram-Schmidt 6D decoding --------------------------------------------------


def gram_schmidt(six: np.ndarray) -> np.ndarray:
    c1, c2 = six[:3], six[3:]
    b1 = c1 / np.linalg.norm(c1)
    u2 = c2 - (b1 @ c2) * b1
    b2 = u2 / np.linalg.norm(u2)
    return np.column_stack([b1, b2, np.cross(b1, b2)])


def six_json(six) -> list:
    return [float(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")) for v in six]


def rotation6d_cases(n_random: int = 44) -> list[dict]:
    rng = family_rng(2)
    valid = [np.array(v, dtype=float) for v in ([1, 0, 0, 0, 1, 0], [2, 0, 0, 1, 3, 0], [0, 0, -1, 0, 5, 0])]
    valid.append(np.array(six_d(random_rotation(rng))))
    for _ in range(n_random):
        c1 = rng.standard_normal(3) * 10.0 ** rng.uniform(-3, 3)
        c2 = rng.standard_normal(3) * 10.0 ** rng.uniform(-3, 3)
        valid.append(np.concatenate([c1, c2]))
    cases = []
    for six in valid:
        c1, c2 = six[:3], six[3:]
        u2 = c2 - (c1 @ c2) / (c1 @ c1) * c1
        # Stay far from whatever "near zero" threshold an implementation picks.
        assert np.linalg.norm(c1) > 1e-4 and np.linalg.norm(u2) > 1e-3 * np.linalg.norm(c2)
        m = gram_schmidt(six)
        assert np.allclose(m.T @ m, np.eye(3), atol=1e-12) and abs(np.linalg.det(m) - 1) < 1e-12
        cases.append({"six": six_json(six), "error": None, "matrix": m.tolist()})

    c = rng.standard_normal(3)
    degenerate = [
        ("degenerate_first_column", [0, 0, 0, *rng.standard_normal(3)]),
        ("degenerate_first_column", [0, 0, 0, 0, 0, 0]),
        ("degenerate_first_column", [1e-9, -2e-9, 0, 0, 1, 0]),
        ("degenerate_second_column", [*c, 0, 0, 0]),
        ("degenerate_second_column", [*c, *(2.5 * c)]),
        ("degenerate_second_column", [*c, *(-c)]),
        ("degenerate_second_column", [*c, *(3 * c + 1e-10 * rng.standard_normal(3))]),
        ("non_finite", [1, 0, math.nan, 0, 1, 0]),
        ("non_finite", [1, 0, 0, 0, math.inf, 0]),
        ("non_finite", [-math.inf, 0, 0, 0, 1, 0]),
        ("non_finite", [1, 0, 0, 0, 1, math.nan]),
    ]
    for kind, six in degenerate:
        cases.append({"six": six_json(six), "error": kind, "matrix": None})
    return cases


# --- family 3: normalisation statistics --------------------------------------------------

POSITION_AND_JAW = [0, 1, 2, 9, 10, 11, 12, 19]


def stats_case(actions: np.ndarray, probe: np.ndarray) -> dict:
    mask = np.zeros(20, dtype=bool)
    mask[POSITION_AND_JAW] = True
    mean = actions.mean(axis=0)
    std = actions.std(axis=0)  # population std (ddof = 0)
    std = np.where(mask, np.maximum(std, STD_FLOOR), std)
    probe_n = np.where(mask, (probe - mean) / np.where(mask, std, 1.0), probe)
    return {
        "std_floor": STD_FLOOR,
        "actions": actions.tolist(),
        "mean": list(mean),
        "std": list(std),
        "normalized": [bool(b) for b in mask],
        "probe": list(probe),
        "probe_normalized": list(probe_n),
    }


def normalization_cases(representation: list[dict]) -> list[dict]:
    rng = family_rng(3)
    cases = []
    # Realistic: every encoded step of the first ten representation cases.
    for rep in REPRESENTATIONS:
        actions = np.array([row for case in representation[:10] for row in case["encoded"][rep]])
        cases.append(stats_case(actions, actions[0] + rng.normal(0, 0.01, 20)))
    # Nearly constant entries: position std below the floor, a constant jaw, a constant
    # rotation entry (raw std 0, not floored) and a tiny rotation spread (not floored).
    a = rng.uniform(-1, 1, (30, 20))
    a[:, 1] = 0.05 + rng.normal(0, 1e-4, 30)
    a[:, 9] = 0.3
    a[:, 4] = 0.7
    a[:, 15] = -0.2 + rng.normal(0, 1e-4, 30)
    cases.append(stats_case(a, rng.uniform(-1, 1, 20)))
    # One action: every std is 0, so every normalised entry sits on the floor.
    cases.append(stats_case(rng.uniform(-1, 1, (1, 20)), rng.uniform(-1, 1, 20)))
    # Two actions, and a larger set with offsets and mixed scales.
    cases.append(stats_case(rng.uniform(-1, 1, (2, 20)), rng.uniform(-1, 1, 20)))
    scale = 10.0 ** rng.uniform(-3, 0, 20)
    big = rng.uniform(-0.2, 0.2, 20) + scale * rng.standard_normal((100, 20))
    cases.append(stats_case(big, rng.uniform(-0.3, 0.3, 20)))
    return cases


# --- family 4: temporal ensembling --------------------------------------------------------


def ensemble(preds: list[dict], k: float, align: bool = True, oldest_first: bool = True) -> dict:
    """Weights exp(-k i), i = 0 the OLDEST; quaternions sign-aligned to the oldest one."""
    n = len(preds)
    w = np.exp(-k * np.arange(n)) if oldest_first else np.exp(-k * np.arange(n))[::-1]
    pos = sum(wi * np.array(p["position"]) for wi, p in zip(w, preds)) / w.sum()
    jaw = sum(wi * p["jaw"] for wi, p in zip(w, preds)) / w.sum()
    ref = np.array(preds[0]["quaternion_wxyz"])
    qsum = np.zeros(4)
    for wi, p in zip(w, preds):
        q = np.array(p["quaternion_wxyz"])
        qsum += wi * (-q if align and q @ ref < 0 else q)
    qsum /= np.linalg.norm(qsum)
    return {"position": list(pos), "rotation": quat_to_matrix(qsum).tolist(), "jaw": float(jaw)}


def ensemble_cases() -> list[dict]:
    rng = family_rng(4)
    # (k, number of predictions, max perturbation angle in rad, how to pick negated quaternions)
    table = [
        (0.01, 10, 0.3, "random"),
        (0.01, 100, 0.2, "random"),
        (0.5, 5, 0.5, "oldest"),
        (0.5, 8, 0.4, "alternate"),
        (0.5, 1, 0.0, "oldest"),
        (0.0, 4, 0.3, "random"),
        (2.0, 6, 1.0, "random"),
        (0.5, 6, 0.05, "alternate"),
        (0.01, 3, 0.6, "none"),
    ]
    cases = []
    for k, n, spread, negate in table:
        base_p, base_r = rng.uniform(-0.15, 0.15, 3), random_rotation(rng)
        base_jaw = rng.uniform(-0.4, 1.1)
        preds = []
        for i in range(n):
            r = base_r @ axis_angle(rng.standard_normal(3), rng.uniform(0, spread))
            q = matrix_to_quat(r)
            flip = {"random": rng.random() < 0.5, "oldest": i == 0, "alternate": i % 2 == 1, "none": False}[negate]
            preds.append(
                {
                    "position": list(base_p + rng.normal(0, 0.01, 3)),
                    "quaternion_wxyz": list(-q if flip else q),
                    "jaw": float(np.clip(base_jaw + rng.normal(0, 0.05), JAW_MIN, JAW_MAX)),
                }
            )
        ref = np.array(preds[0]["quaternion_wxyz"])
        flips = sum(1 for p in preds if np.array(p["quaternion_wxyz"]) @ ref < 0)
        # No quaternion may sit near the hemisphere boundary of the reference.
        assert all(abs(np.array(p["quaternion_wxyz"]) @ ref) > 0.3 for p in preds)
        expected = ensemble(preds, k)
        # The vectors must tell a wrong implementation apart.
        if flips:
            wrong = ensemble(preds, k, align=False)
            assert np.abs(np.array(wrong["rotation"]) - expected["rotation"]).max() > 1e-3
        if k > 0 and n > 1:
            wrong = ensemble(preds, k, oldest_first=False)
            assert abs(wrong["jaw"] - expected["jaw"]) > 1e-6
        cases.append({"k": k, "predictions": preds, "sign_flips": flips, "expected": expected})
    return cases


# --- family 5: chunk execution over time ---------------------------------------------------
#
# Written from this definition (the spec's "Executing a chunk", made precise), not from
# srt-core's code. Policy step D; chunk q observed at t_q; t_0 = the first pushed chunk's t_q.
# - Ensembling with k: chunk q's element j predicts grid step g_q + j, g_q = round((t_q-t_0)/D).
#   E(s) = average of every pushed chunk's prediction for s, oldest chunk first, weights
#   exp(-k i) with i = 0 the oldest contributing chunk; positions and jaws by weighted mean,
#   rotations by the weighted sum of quaternions sign-aligned to the oldest one, normalised.
#   At servo time tau: u = (tau-t_0)/D, s0 = floor(u), alpha = u-s0; the target interpolates
#   E(s0) and E(s0+1) (lerp, slerp along the shorter arc); E(s0) alone if alpha = 0 or no chunk
#   predicts s0+1; nothing if no chunk predicts s0.
# - Receding horizon with n: the executing chunk is the oldest not yet handed over; only the
#   newest later push is kept as pending; it takes over at the first tick where
#   (tau-t_exec)/D >= n. Target: the executing chunk at v = (tau-t_exec)/D, interpolated
#   between elements floor(v) and floor(v)+1; its last element on the last step; nothing after.
# Times are integer nanoseconds and every timing decision (grid step, floor, alpha, handover)
# is an exact rational, so "at exactly n steps" means exactly that. Where an exact tie would
# make the answer hinge on float rounding (a tick exactly at the end of coverage, where a
# float u a hair below the integer would still give the previous step), the generator
# refuses the scenario; handovers exactly at n steps, on the other hand, are kept on purpose.

SERVO_PERIOD_NS = 10_000_000
NS_PER_S = 10**9
# Distance that a non-integer fractional step must keep from the nearest integer, so that a
# correct float implementation cannot round it onto the other side.
MIN_OFF_INTEGER = 5e-9


def frac_s(ns: int) -> Fraction:
    return Fraction(ns, NS_PER_S)


def unit(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q)


def slerp(q0: np.ndarray, q1: np.ndarray, alpha: float, shortest: bool = True) -> np.ndarray:
    """Spherical interpolation of unit quaternions, along the shorter arc if `shortest`."""
    d = float(q0 @ q1)
    if shortest and d < 0:
        q1, d = -q1, -d
    d = min(1.0, max(-1.0, d))
    theta = math.acos(d)
    if theta < 1e-9:
        return unit(q0 + alpha * (q1 - q0))
    return unit((math.sin((1 - alpha) * theta) * q0 + math.sin(alpha * theta) * q1) / math.sin(theta))


def blend(a: dict, b: dict, alpha: float, v: "Variant") -> dict:
    """Per arm: linear position and jaw, slerp rotation; alpha 0 gives a, 1 gives b."""
    if v is DEFINITION:
        # Far from antipodal, where the shorter arc is ambiguous. (A deliberately wrong
        # variant may produce anything, so only the definition is held to this.)
        assert all(abs(a[arm]["q"] @ b[arm]["q"]) > 0.3 for arm in ARMS), "nearly antipodal targets"
    return {
        arm: {
            "p": a[arm]["p"] + alpha * (b[arm]["p"] - a[arm]["p"]),
            "q": slerp(a[arm]["q"], b[arm]["q"], alpha, shortest=not v.long_arc),
            "jaw": a[arm]["jaw"] + alpha * (b[arm]["jaw"] - a[arm]["jaw"]),
        }
        for arm in ARMS
    }


class Variant:
    """The definition, or one deliberate mistake (to prove that the vectors catch it)."""

    def __init__(self, **wrong):
        self.newest_first = wrong.pop("newest_first", False)  # weights i = 0 the NEWEST
        self.no_align = wrong.pop("no_align", False)  # sum quaternions without sign alignment
        self.no_interp = wrong.pop("no_interp", False)  # hold E(s0) between steps
        self.long_arc = wrong.pop("long_arc", False)  # slerp without the shortest-arc flip
        self.fifo_pending = wrong.pop("fifo_pending", False)  # keep the OLDEST pending chunk
        self.strict_handover = wrong.pop("strict_handover", False)  # hand over at > n, not >= n
        self.own_clock = wrong.pop("own_clock", False)  # each chunk on its own (unrounded) time
        assert not wrong, wrong


DEFINITION = Variant()


def ensembled_step(pushed: list[dict], s: int, k: float, v: Variant) -> dict | None:
    """E(s): every pushed chunk's prediction for grid step s, oldest chunk first."""
    preds = [c["targets"][s - c["grid"]] for c in pushed if 0 <= s - c["grid"] < len(c["targets"])]
    if not preds:
        return None
    w = np.exp(-k * np.arange(len(preds)))
    if v.newest_first:
        w = w[::-1]
    out = {}
    for arm in ARMS:
        ref = preds[0][arm]["q"]
        qsum = np.zeros(4)
        for wi, p in zip(w, preds):
            q = p[arm]["q"]
            if v is DEFINITION:
                assert abs(q @ ref) > 0.3, "a prediction near the hemisphere boundary of the oldest one"
            qsum += wi * (-q if (q @ ref < 0 and not v.no_align) else q)
        out[arm] = {
            "p": sum(wi * p[arm]["p"] for wi, p in zip(w, preds)) / w.sum(),
            "q": unit(qsum),
            "jaw": float(sum(wi * p[arm]["jaw"] for wi, p in zip(w, preds)) / w.sum()),
        }
    return out


def split(x: Fraction) -> tuple[int, Fraction]:
    whole = math.floor(x)
    return whole, x - whole


def check_off_integer(x: Fraction, what: str) -> None:
    _, f = split(x)
    if f != 0:
        assert min(f, 1 - f) > MIN_OFF_INTEGER, f"{what}: {float(x)!r} is too close to an integer"


def run_ensembling(sc: dict, k: float, v: Variant, stats: dict | None = None) -> list:
    step, chunks = sc["step"], sc["chunks"]
    pushed: list[dict] = []
    out = []
    cursor = 0
    for tick in range(sc["ticks"]):
        while cursor < len(chunks) and chunks[cursor]["push_before_tick"] == tick:
            pushed.append(chunks[cursor])
            cursor += 1
        tau = frac_s(sc["first_tick_ns"] + tick * SERVO_PERIOD_NS)
        if not pushed:
            out.append(None)
            continue
        t0 = frac_s(pushed[0]["observed_at_ns"])
        u = (tau - t0) / step
        assert u >= 0, "a chunk is never pushed before it was observed"
        if v.own_clock:
            # Wrong on purpose: sample each chunk at its own fractional time, then average.
            samples = []
            for c in pushed:
                j = (tau - frac_s(c["observed_at_ns"])) / step
                j0, a = split(j)
                if 0 <= j0 < len(c["targets"]):
                    e = c["targets"][j0]
                    if a and j0 + 1 < len(c["targets"]):
                        e = blend(e, c["targets"][j0 + 1], float(a), v)
                    samples.append(e)
            fake = [{"grid": 0, "targets": [s]} for s in samples]
            out.append(ensembled_step(fake, 0, k, v))
            continue
        s0, alpha = split(u)
        check_off_integer(u, f"{sc['name']} tick {tick}")
        e0 = ensembled_step(pushed, s0, k, v)
        e1 = ensembled_step(pushed, s0 + 1, k, v)
        if alpha == 0 and s0 >= 1:
            # A float u may land just below s0: only safe where that gives the same answer.
            before = ensembled_step(pushed, s0 - 1, k, v)
            assert (before is None) == (e0 is None), f"{sc['name']} tick {tick}: coverage edge on a tick"
        if e0 is None:
            out.append(None)
        elif alpha == 0 or e1 is None or v.no_interp:
            out.append(e0)
        else:
            out.append(blend(e0, e1, float(alpha), v))
        if stats is not None and e0 is not None:
            n = sum(1 for c in pushed if 0 <= s0 - c["grid"] < len(c["targets"]))
            stats["max_contributing"] = max(stats.get("max_contributing", 0), n)
            stats["interpolated_ticks"] = stats.get("interpolated_ticks", 0) + (alpha != 0 and e1 is not None)
    assert cursor == len(chunks)
    return out


def run_receding(sc: dict, n: int, v: Variant, stats: dict | None = None) -> list:
    step, chunks = sc["step"], sc["chunks"]
    executing = pending = None
    out = []
    cursor = 0
    for tick in range(sc["ticks"]):
        while cursor < len(chunks) and chunks[cursor]["push_before_tick"] == tick:
            c = chunks[cursor]
            cursor += 1
            if executing is None:
                executing = c
            elif pending is None or not v.fifo_pending:
                pending = c
        tau = frac_s(sc["first_tick_ns"] + tick * SERVO_PERIOD_NS)
        if executing is not None and pending is not None:
            ran = (tau - frac_s(executing["observed_at_ns"])) / step
            check_off_integer(ran, f"{sc['name']} tick {tick} handover")
            if ran > n if v.strict_handover else ran >= n:
                if stats is not None:
                    stats["handovers"] = stats.get("handovers", 0) + 1
                    stats["handovers_exactly_at_n"] = stats.get("handovers_exactly_at_n", 0) + (ran == n)
                executing, pending = pending, None
        if executing is None:
            out.append(None)
            continue
        targets = executing["targets"]
        vv = (tau - frac_s(executing["observed_at_ns"])) / step
        check_off_integer(vv, f"{sc['name']} tick {tick}")
        j0, alpha = split(vv)
        assert j0 >= 0
        last = len(targets) - 1
        # Exactly at the end of a chunk a float v may land just below it (the last element).
        assert not (alpha == 0 and j0 == last + 1), f"{sc['name']} tick {tick}: chunk end on a tick"
        if j0 > last:
            out.append(None)
        elif j0 == last or alpha == 0 or v.no_interp:
            out.append(targets[j0])
        else:
            out.append(blend(targets[j0], targets[j0 + 1], float(alpha), v))
    assert cursor == len(chunks)
    return out


def run_execution(sc: dict, v: Variant = DEFINITION, stats: dict | None = None) -> list:
    mode = sc["mode"]
    if mode["mode"] == "temporal_ensembling":
        return run_ensembling(sc, mode["k"], v, stats)
    return run_receding(sc, mode["execute_steps"], v, stats)


def max_difference(a: list, b: list) -> float:
    """Largest difference between two target streams (inf where only one has a target)."""
    worst = 0.0
    for x, y in zip(a, b, strict=True):
        if (x is None) != (y is None):
            return math.inf
        if x is None:
            continue
        for arm in ARMS:
            worst = max(
                worst,
                float(np.abs(x[arm]["p"] - y[arm]["p"]).max()),
                float(np.abs(quat_to_matrix(x[arm]["q"]) - quat_to_matrix(y[arm]["q"])).max()),
                abs(x[arm]["jaw"] - y[arm]["jaw"]),
            )
    return worst


def smooth_trajectory(rng: np.random.Generator):
    """Per arm, a smooth pose and jaw as functions of time (sums of slow sinusoids)."""
    arms = {}
    for arm in ARMS:
        centre, r0 = rng.uniform(-0.1, 0.1, 3), random_rotation(rng)
        # Three sinusoids each: amplitudes (one row per sinusoid), frequencies (Hz), phases.
        pos = (rng.uniform(-0.03, 0.03, (3, 3)), rng.uniform(0.2, 1.0, 3), rng.uniform(0, 2 * math.pi, 3))
        rot = (rng.uniform(-0.5, 0.5, (3, 3)), rng.uniform(0.2, 0.8, 3), rng.uniform(0, 2 * math.pi, 3))
        jaw = (rng.uniform(0.1, 0.6), rng.uniform(0.2, 0.6), rng.uniform(0.3, 1.0), rng.uniform(0, 6))

        def at(t, centre=centre, r0=r0, pos=pos, rot=rot, jaw=jaw):
            p = centre + pos[0].T @ np.sin(2 * math.pi * pos[1] * t + pos[2])
            w = rot[0].T @ np.sin(2 * math.pi * rot[1] * t + rot[2])
            r = r0 @ axis_angle(w, np.linalg.norm(w)) if np.linalg.norm(w) > 1e-12 else r0
            g = float(np.clip(jaw[0] + jaw[1] * math.sin(2 * math.pi * jaw[2] * t + jaw[3]), JAW_MIN, JAW_MAX))
            return p, r, g

        arms[arm] = at
    return arms


def make_scenario(rng: np.random.Generator, cfg: dict) -> dict:
    """Chunks observed once per policy step (some skipped), with jitter and inference latency."""
    step = cfg["step"]
    step_ns = step * NS_PER_S
    trajectory = smooth_trajectory(rng)
    skip, skip_p = cfg.get("skip", ()), cfg.get("skip_p", 0.0)
    slots = [q for q in range(cfg["slots"]) if q not in skip and rng.random() >= skip_p]
    chunks = []
    last_push = 0
    t0 = None
    for q in slots:
        jitter = int(rng.integers(-cfg["jitter_ns"], cfg["jitter_ns"] + 1)) if cfg["jitter_ns"] else 0
        observed = cfg["origin_ns"] + round(q * step_ns) + jitter
        if t0 is None:
            t0 = observed
        lo, hi = cfg["latency_ns"]
        quantum = cfg.get("latency_quantum", 1)
        latency = int(rng.integers(lo // quantum, hi // quantum + 1)) * quantum
        pushed = max(observed + latency, last_push)
        last_push = pushed
        grid_exact = (frac_s(observed) - frac_s(t0)) / step
        grid = round(grid_exact)
        assert abs(grid_exact - grid) < Fraction(2, 5), "jitter must not make the grid step ambiguous"
        # Per chunk and arm: position offset, position drift over the chunk, rotation offset,
        # jaw offset; so that overlapping chunks disagree and the weights matter.
        bias = {
            a: (rng.normal(0, 0.002, 3), rng.normal(0, 0.004, 3), rng.normal(0, 0.06, 3), rng.normal(0, 0.03))
            for a in ARMS
        }
        targets = []
        negated = 0
        for j in range(cfg["C"]):
            t_abs = float(frac_s(t0) + (grid + j) * step)
            element = {}
            for arm in ARMS:
                p, r, jaw = trajectory[arm](t_abs)
                b_p, drift_p, b_r, b_jaw = bias[arm]
                grow = j / cfg["C"]
                p = p + b_p + grow * drift_p + rng.normal(0, 0.0005, 3)
                r = r @ axis_angle(b_r + rng.normal(0, 0.02, 3), np.linalg.norm(b_r) + 0.03 * grow)
                quat = matrix_to_quat(r)
                if rng.random() < cfg["negate_p"]:
                    quat = -quat
                    negated += 1
                jaw = float(np.clip(jaw + b_jaw + rng.normal(0, 0.01), JAW_MIN, JAW_MAX))
                element[arm] = {"p": p, "q": quat, "jaw": jaw}
            targets.append(element)
        chunks.append(
            {"observed_at_ns": observed, "pushed_at_ns": pushed, "grid": grid, "targets": targets, "negated": negated}
        )
    for c in chunks:
        # Pushed just before the first servo tick at or after its push time.
        c["push_before_tick"] = max(0, -(-(c["pushed_at_ns"] - cfg["first_tick_ns"]) // SERVO_PERIOD_NS))
        assert c["push_before_tick"] < cfg["ticks"], "every chunk is pushed within the run"
    return {**cfg, "chunks": chunks}


EXECUTION_TABLE = [
    # Temporal ensembling.
    dict(name="ensemble_k0.01_10Hz_C20_on_ticks", mode={"mode": "temporal_ensembling", "k": 0.01},
         step=Fraction(1, 10), C=20, slots=14, origin_ns=50_000_000, jitter_ns=0, latency_ns=(0, 0),
         first_tick_ns=0, ticks=190, negate_p=0.3,
         about="chunks observed exactly on servo ticks and pushed at once: grid points fall on ticks"),
    dict(name="ensemble_k0.01_30Hz_C100_jitter_skips", mode={"mode": "temporal_ensembling", "k": 0.01},
         step=Fraction(1, 30), C=100, slots=7, origin_ns=23_712_345, jitter_ns=3_000_000,
         latency_ns=(5_000_000, 25_000_000), skip_p=0.15, first_tick_ns=0, ticks=40, negate_p=0.3,
         about="ACT's 100-step chunks at 30 Hz, observation jitter, inference latency, skipped queries"),
    dict(name="ensemble_k0.5_10Hz_C5_gap_and_end", mode={"mode": "temporal_ensembling", "k": 0.5},
         step=Fraction(1, 10), C=5, slots=17, skip=range(7, 13), origin_ns=41_300_777, jitter_ns=4_000_000,
         latency_ns=(10_000_000, 60_000_000), first_tick_ns=0, ticks=240, negate_p=0.4,
         about="short chunks; six skipped queries leave a gap with no target; pushes stop and coverage ends"),
    dict(name="ensemble_k0.5_30Hz_C15_on_ticks", mode={"mode": "temporal_ensembling", "k": 0.5},
         step=Fraction(1, 30), C=15, slots=18, origin_ns=100_000_000, jitter_ns=0, latency_ns=(0, 0),
         first_tick_ns=0, ticks=80, negate_p=0.3,
         about="30 Hz from a tick-aligned origin: every third grid point falls on a tick"),
    dict(name="ensemble_k0.5_10Hz_C12_slow_inference", mode={"mode": "temporal_ensembling", "k": 0.5},
         step=Fraction(1, 10), C=12, slots=14, origin_ns=7_654_321, jitter_ns=2_500_000,
         latency_ns=(20_000_000, 150_000_000), skip_p=0.1, first_tick_ns=0, ticks=165, negate_p=0.5,
         about="inference latency up to 1.5 steps: chunks arrive after their first steps have passed"),
    dict(name="ensemble_k0.01_30Hz_C8_skips_and_end", mode={"mode": "temporal_ensembling", "k": 0.01},
         step=Fraction(1, 30), C=8, slots=36, origin_ns=12_345_678, jitter_ns=3_000_000,
         latency_ns=(3_000_000, 30_000_000), skip_p=0.25, first_tick_ns=0, ticks=150, negate_p=0.3,
         about="one query in four skipped; pushes stop and coverage ends"),
    # Receding horizon.
    dict(name="receding_n2_10Hz_C10_on_ticks", mode={"mode": "receding_horizon", "execute_steps": 2},
         step=Fraction(1, 10), C=10, slots=14, origin_ns=30_000_000, jitter_ns=0,
         latency_ns=(0, 30_000_000), latency_quantum=10_000_000, first_tick_ns=0, ticks=165, negate_p=0.3,
         also_exposes=("strict_handover",),
         about="observations on ticks, latency a whole number of ticks: handovers exactly at n steps"),
    dict(name="receding_n5_30Hz_C8_gap_and_end", mode={"mode": "receding_horizon", "execute_steps": 5},
         step=Fraction(1, 30), C=8, slots=36, skip=range(12, 24), origin_ns=15_432_109, jitter_ns=3_000_000,
         latency_ns=(10_000_000, 40_000_000), first_tick_ns=0, ticks=150, negate_p=0.3,
         about="pending chunks replaced every step; a query gap lets the chunk run out; pushes stop"),
    dict(name="receding_n5_10Hz_C5_sparse", mode={"mode": "receding_horizon", "execute_steps": 5},
         step=Fraction(1, 10), C=5, slots=24, skip_p=0.45, origin_ns=61_111_111, jitter_ns=4_000_000,
         latency_ns=(10_000_000, 80_000_000), first_tick_ns=0, ticks=245, negate_p=0.3,
         about="n = C and sparse queries: the next chunk often arrives after the current one ended"),
]

# Which deliberate mistakes every scenario of a mode must expose (a target more than 1e-6
# away somewhere); a scenario's `also_exposes` adds to these.
MUST_EXPOSE = {
    "temporal_ensembling": ("newest_first", "no_align", "no_interp", "long_arc", "own_clock"),
    "receding_horizon": ("no_interp", "long_arc", "fifo_pending"),
}


def target_json(t: dict | None):
    if t is None:
        return None
    return {
        arm: {"position": list(t[arm]["p"]), "rotation": quat_to_matrix(t[arm]["q"]).tolist(), "jaw": t[arm]["jaw"]}
        for arm in ARMS
    }


def execution_cases() -> list[dict]:
    rng = family_rng(5)
    cases = []
    for cfg in EXECUTION_TABLE:
        sc = make_scenario(rng, cfg)
        stats: dict = {}
        expected = run_execution(sc, DEFINITION, stats)
        for mistake in MUST_EXPOSE[sc["mode"]["mode"]] + cfg.get("also_exposes", ()):
            diff = max_difference(expected, run_execution(sc, Variant(**{mistake: True})))
            assert diff > 1e-6, f"{sc['name']}: the vectors do not tell {mistake} apart ({diff:e})"
        summary = {
            "chunks": len(sc["chunks"]),
            "negated_quaternions": sum(c["negated"] for c in sc["chunks"]),
            "ticks_with_target": sum(t is not None for t in expected),
            "ticks_without_target": sum(t is None for t in expected),
            **{k: int(v) for k, v in sorted(stats.items())},
        }
        cases.append(
            {
                "name": sc["name"],
                "about": sc["about"],
                "mode": sc["mode"],
                "step_s": float(sc["step"]),
                "servo_period_ns": SERVO_PERIOD_NS,
                "first_tick_ns": sc["first_tick_ns"],
                "ticks": sc["ticks"],
                "chunks": [
                    {
                        "observed_at_ns": c["observed_at_ns"],
                        "pushed_at_ns": c["pushed_at_ns"],
                        "push_before_tick": c["push_before_tick"],
                        "grid_step": c["grid"],
                        "targets": [
                            {
                                a: {"position": list(e[a]["p"]), "quaternion_wxyz": list(e[a]["q"]), "jaw": e[a]["jaw"]}
                                for a in ARMS
                            }
                            for e in c["targets"]
                        ],
                    }
                    for c in sc["chunks"]
                ],
                "summary": summary,
                "expected": [target_json(t) for t in expected],
            }
        )
    return cases


# --- output --------------------------------------------------------------------------------


def build() -> dict:
    representation = representation_cases()
    return {
        "meta": {
            "generator": "tests/crosscheck/make_vectors.py",
            "spec": "shared/spec/action-representations.md",
            "seed": SEED,
            "conventions": "rotation: list of rows; quaternion_wxyz: [w, x, y, z]; "
            "action: per arm [x, y, z, r11, r21, r31, r12, r22, r32, jaw], psm1 then psm2; "
            "non-finite 6D entries as strings nan/inf/-inf",
        },
        "representation": representation,
        "rotation6d": rotation6d_cases(),
        "normalization": normalization_cases(representation),
        "ensemble": ensemble_cases(),
        "execution": execution_cases(),
    }


def to_plain(obj):
    """numpy scalars and arrays to plain Python values."""
    if isinstance(obj, dict):
        return {k: to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        assert math.isfinite(obj), "non-finite numbers must be encoded as strings"
        return float(obj)
    return obj


def dumps(obj, depth: int = 0) -> str:
    """Pretty JSON, sorted keys, lists of scalars on one line, floats via repr."""
    pad = "  " * depth
    if isinstance(obj, dict):
        items = [f'{pad}  {json.dumps(k)}: {dumps(obj[k], depth + 1)}' for k in sorted(obj)]
        return "{\n" + ",\n".join(items) + f"\n{pad}}}"
    if isinstance(obj, list):
        if all(not isinstance(v, (dict, list)) for v in obj):
            return "[" + ", ".join(dumps(v) for v in obj) + "]"
        return "[\n" + ",\n".join(f"{pad}  {dumps(v, depth + 1)}" for v in obj) + f"\n{pad}]"
    if isinstance(obj, float):
        return repr(obj)
    return json.dumps(obj)


def differences(a, b, path: str = "$") -> list[str]:
    """Where two JSON values differ: numbers to CHECK_TOL (relative above 1), the rest exactly."""
    if isinstance(a, dict) and isinstance(b, dict):
        if sorted(a) != sorted(b):
            return [f"{path}: keys {sorted(a)} != {sorted(b)}"]
        return [d for k in sorted(a) for d in differences(a[k], b[k], f"{path}.{k}")]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in differences(x, y, f"{path}[{i}]")]
    numeric = (int, float)
    if isinstance(a, numeric) and isinstance(b, numeric) and not isinstance(a, bool) and not isinstance(b, bool):
        if abs(a - b) <= CHECK_TOL * max(1.0, abs(a), abs(b)):
            return []
        return [f"{path}: {a!r} != {b!r}"]
    return [] if a == b and type(a) is type(b) else [f"{path}: {a!r} != {b!r}"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="compare with the committed vectors.json instead of writing it")
    args = parser.parse_args()
    fresh = to_plain(build())
    text = dumps(fresh) + "\n"
    assert differences(json.loads(text), fresh) == [], "serialiser does not round-trip"
    if not args.check:
        OUT.write_text(text)
        counts = ", ".join(f"{k}: {len(v)}" for k, v in fresh.items() if isinstance(v, list))
        print(f"wrote {OUT} ({counts})")
        return 0
    if not OUT.exists():
        print(f"{OUT} does not exist; run python3 {SCRIPT} without --check", file=sys.stderr)
        return 1
    diffs = differences(json.loads(OUT.read_text()), fresh)
    if diffs:
        print(f"{OUT} is stale: {len(diffs)} difference(s) from a fresh generation, e.g.:", file=sys.stderr)
        for d in diffs[:10]:
            print(f"  {d}", file=sys.stderr)
        print(f"regenerate with: python3 {SCRIPT}", file=sys.stderr)
        return 1
    print(f"{OUT} is up to date")
    return 0


if __name__ == "__main__":
    sys.exit(main())
