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
  "inf" or "-inf".

Each family draws from its own seeded generator, so adding cases to one family leaves the
others unchanged.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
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
