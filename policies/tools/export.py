#!/usr/bin/env python3
"""Exports SRT-configured ACT and Diffusion Policy networks as policy bundles.

    export.py act  --size tiny  --out policies/bundles/act_tiny
    export.py diffusion --size paper --out target/policies/dp_paper

A bundle is `manifest.toml` (format 1, see `policies/runtime/src/manifest.rs`) plus ONNX
graphs, plus `parity/`: PyTorch's own outputs (eager, fp32) for a fixed input, which the Rust
parity test compares with ONNX Runtime's. Weights are random (seeded) unless `--weights`
gives a state dict from training. The tiny variants are committed for tests; the paper-size
ones (ACT: 267 MB) are generated on demand, never committed.
"""

from __future__ import annotations

import argparse
import datetime
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import srt_models as m  # noqa: E402

CAMERAS = [
    "observation.images.endoscope.left",
    "observation.images.endoscope.right",
    "observation.images.wrist.psm1",
    "observation.images.wrist.psm2",
]
IMAGENET_MEAN = [0.485, 0.456, 0.406]
IMAGENET_STD = [0.229, 0.224, 0.225]
OPSET = 17
PARITY_DDIM_STEPS = 10


def parity_input(shape) -> np.ndarray:
    """The parity test's input, reproducible bit for bit in Rust:
    x[i] = ((i * 2654435761) mod 2^32) / 2^32 * 4 - 2, as float32."""
    n = int(np.prod(shape))
    i = np.arange(n, dtype=np.uint64)
    u = (i * np.uint64(2654435761)) % np.uint64(2**32)
    return (u.astype(np.float64) / 2**32 * 4.0 - 2.0).astype(np.float32).reshape(shape)


def realistic_stats() -> dict:
    """Statistics of hybrid-relative chunks as the simulator's experts make them: offsets
    from the current tool position of about a centimetre over a chunk, jaw angles around
    0.4 rad. Rotation entries are not normalised."""
    mean, std, normalized = [], [], []
    for _arm in range(2):
        mean += [0.0, 0.0, 0.0] + [1.0, 0.0, 0.0, 0.0, 1.0, 0.0] + [0.4]
        std += [0.012, 0.012, 0.008] + [1.0] * 6 + [0.35]
        normalized += [True] * 3 + [False] * 6 + [True]
    return {"mean": mean, "std": std, "normalized": normalized}


def toml_list(values) -> str:
    def one(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return repr(float(v))
        return str(v)

    return "[" + ", ".join(one(v) for v in values) + "]"


def tensor_toml(name, shape, dtype) -> str:
    return f'{{ name = "{name}", shape = {toml_list(shape)}, dtype = "{dtype}" }}'


def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def write_f32(path: Path, t: torch.Tensor | np.ndarray) -> None:
    a = t.detach().cpu().numpy() if isinstance(t, torch.Tensor) else t
    path.write_bytes(np.ascontiguousarray(a, dtype="<f4").tobytes())


def write_parity(out: Path, comment: str, input_shape, tensors: dict, **extra) -> None:
    """PyTorch's outputs for the parity input: `parity/<name>.f32` each, and `parity.json`
    listing them (the Rust parity test and `--check` read these)."""
    parity = out / "parity"
    parity.mkdir(exist_ok=True)
    for name, t in tensors.items():
        write_f32(parity / f"{name}.f32", t)
    (parity / "parity.json").write_text(json.dumps({
        "comment": comment,
        "input_shape": input_shape,
        **extra,
        "tensors": {name: {"file": f"{name}.f32", "shape": list(t.shape)} for name, t in tensors.items()},
    }, indent=1) + "\n")


def export(model, args, path: Path, inputs, outputs) -> None:
    torch.onnx.export(model, args, str(path), input_names=inputs, output_names=outputs,
                      opset_version=OPSET, dynamo=False, do_constant_folding=True)


def header(kind, name, task, representation, chunk, cameras, size, notes) -> str:
    lines = [
        "# Written by policies/tools/export.py; see policies/runtime/src/manifest.rs.",
        "format_version = 1",
        f'name = "{name}"',
        f'kind = "{kind}"',
        f'task = "{task}"',
        "",
        "[provenance]",
        'dataset = "none (random weights)"',
        f'commit = "{git_commit()}"',
        f'date = "{datetime.date.today().isoformat()}"',
        "training_steps = 0",
        f'notes = "{notes}"',
        "",
        "[action]",
        f'representation = "{representation}"',
        'arms = ["psm1", "psm2"]',
        'layout = "xyz_rot6d_jaw"',
        f"chunk_size = {chunk}",
        "fps = 30.0",
        "",
    ]
    for feature in CAMERAS[:cameras]:
        lines += [
            "[[cameras]]",
            f'feature = "{feature}"',
            f"width = {size}",
            f"height = {size}",
            'resize = "stretch"',
            f"mean = {toml_list(IMAGENET_MEAN)}",
            f"std = {toml_list(IMAGENET_STD)}",
            "",
        ]
    s = realistic_stats()
    lines += [
        "[stats]",
        f"mean = {toml_list(s['mean'])}",
        f"std = {toml_list(s['std'])}",
        f"normalized = {toml_list(s['normalized'])}",
        "",
    ]
    return "\n".join(lines)


def export_act(cfg: m.ActConfig, out: Path, name: str, task: str, representation: str, weights) -> None:
    torch.manual_seed(0)
    model = m.ActPolicy(cfg)
    if weights:
        model.load_state_dict(torch.load(weights, map_location="cpu"))
    model.eval()
    shape = [1, cfg.cameras, 3, cfg.image_size, cfg.image_size]
    x = torch.from_numpy(parity_input(shape))
    with torch.no_grad():
        y = model(x)
        export(model, (x,), out / "act.onnx", ["images"], ["actions"])
    params = sum(p.numel() for p in model.parameters())
    text = header("act", name, task, representation, cfg.chunk, cfg.cameras, cfg.image_size,
                  f"ACT hidden {cfg.hidden}, {cfg.encoder_layers}+{cfg.decoder_layers} layers, "
                  f"FFN {cfg.feedforward}, {cfg.heads} heads, {params} parameters")
    text += "\n".join([
        "[graphs.act]",
        'file = "act.onnx"',
        f"inputs = [{tensor_toml('images', shape, 'float32')}]",
        f"outputs = [{tensor_toml('actions', [1, cfg.chunk, m.ACTION_DIM], 'float32')}]",
        "",
        "[execution]",
        "temporal_ensemble_k = 0.01",
        "",
    ])
    (out / "manifest.toml").write_text(text)
    write_parity(out, "PyTorch eager fp32 outputs for the input of export.py's parity_input", shape,
                 {"actions": y})
    print(f"{out}: ACT, {params} parameters")


def export_diffusion(cfg: m.DiffusionConfig, out: Path, name: str, task: str, representation: str,
                     weights) -> None:
    torch.manual_seed(0)
    encoder = m.DiffusionEncoder(cfg)
    unet = m.ConditionalUnet1D(cfg)
    if weights:
        state = torch.load(weights, map_location="cpu")
        encoder.load_state_dict(state["encoder"])
        unet.load_state_dict(state["noise_predictor"])
    encoder.eval()
    unet.eval()
    shape = [1, cfg.cameras, 3, cfg.image_size, cfg.image_size]
    x = torch.from_numpy(parity_input(shape))
    g = torch.Generator().manual_seed(1)
    noise = torch.randn(1, cfg.chunk, m.ACTION_DIM, generator=g)
    sched = m.Ddim(train_steps=cfg.train_steps, clip_range=4.0)
    with torch.no_grad():
        cond = encoder(x)
        t_last = torch.tensor([cfg.train_steps - 1], dtype=torch.int64)
        eps = unet(noise, t_last, cond)
        chunk = m.ddim(unet, sched, cond, noise, PARITY_DDIM_STEPS)
        export(encoder, (x,), out / "encoder.onnx", ["images"], ["global_cond"])
        export(unet, (noise, t_last, cond), out / "noise_predictor.onnx",
               ["sample", "timestep", "global_cond"], ["noise"])
    params = sum(p.numel() for p in encoder.parameters()) + sum(p.numel() for p in unet.parameters())
    text = header("diffusion", name, task, representation, cfg.chunk, cfg.cameras, cfg.image_size,
                  f"Diffusion Policy, UNet {list(cfg.down_dims)}, {cfg.keypoints} keypoints per camera, "
                  f"{params} parameters")
    d = cfg.cond_dim
    text += "\n".join([
        "[graphs.encoder]",
        'file = "encoder.onnx"',
        f"inputs = [{tensor_toml('images', shape, 'float32')}]",
        f"outputs = [{tensor_toml('global_cond', [1, d], 'float32')}]",
        "",
        "[graphs.noise_predictor]",
        'file = "noise_predictor.onnx"',
        "inputs = [",
        f"  {tensor_toml('sample', [1, cfg.chunk, m.ACTION_DIM], 'float32')},",
        f"  {tensor_toml('timestep', [1], 'int64')},",
        f"  {tensor_toml('global_cond', [1, d], 'float32')},",
        "]",
        f"outputs = [{tensor_toml('noise', [1, cfg.chunk, m.ACTION_DIM], 'float32')}]",
        "",
        "[scheduler]",
        f"train_steps = {cfg.train_steps}",
        f"inference_steps = {cfg.train_steps}",
        'beta_schedule = "squaredcos_cap_v2"',
        'prediction = "epsilon"',
        "clip_sample = true",
        f"clip_range = {sched.clip_range}",
        "",
        "[execution]",
        "receding_horizon = 8",
        "",
    ])
    (out / "manifest.toml").write_text(text)
    write_parity(out, "PyTorch eager fp32 outputs for the input of export.py's parity_input; "
                      f"noise_pred is the noise predictor at timestep {cfg.train_steps - 1} on noise_in; "
                      f"chunk is DDIM from noise_in in {PARITY_DDIM_STEPS} steps", shape,
                 {"global_cond": cond, "noise_in": noise, "noise_pred": eps, "chunk": chunk},
                 ddim_steps=PARITY_DDIM_STEPS)
    print(f"{out}: Diffusion Policy, {params} parameters")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("kind", choices=["act", "diffusion"])
    p.add_argument("--size", choices=["tiny", "paper"], default="tiny")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--task", default="knot_tying", choices=["tissue_lift", "needle_handover", "knot_tying"])
    p.add_argument("--representation", default="hybrid_relative",
                   choices=["camera_centric", "tool_centric", "hybrid_relative"])
    p.add_argument("--name")
    p.add_argument("--weights", type=Path, help="a trained state dict (random weights otherwise)")
    p.add_argument("--check", action="store_true",
                   help="export into a temporary directory and check that PyTorch's parity outputs "
                        "there match the ones in --out within 1e-5 (CI runs this on the committed "
                        "tiny bundles)")
    a = p.parse_args()
    if a.check:
        import tempfile

        committed = a.out
        with tempfile.TemporaryDirectory() as tmp:
            a.out = Path(tmp)
            run(a)
            meta = json.loads((committed / "parity" / "parity.json").read_text())
            worst = 0.0
            for name, t in meta["tensors"].items():
                want = np.fromfile(committed / "parity" / t["file"], dtype="<f4")
                got = np.fromfile(a.out / "parity" / t["file"], dtype="<f4")
                if want.shape != got.shape:
                    sys.exit(f"{committed}: parity tensor {name} has {want.size} numbers, PyTorch gives {got.size}")
                worst = max(worst, float(np.abs(want - got).max()))
            if worst > 1e-5:
                sys.exit(f"{committed}: the committed PyTorch outputs differ from PyTorch's by {worst:.2e}; re-export")
            print(f"{committed}: PyTorch's outputs match the committed parity vectors (max diff {worst:.1e})")
        return
    run(a)


def run(a) -> None:
    a.out.mkdir(parents=True, exist_ok=True)
    name = a.name or f"{a.kind}_{a.size}"
    if a.kind == "act":
        cfg = m.ActConfig.tiny() if a.size == "tiny" else m.ActConfig.paper()
        export_act(cfg, a.out, name, a.task, a.representation, a.weights)
    else:
        cfg = m.DiffusionConfig.tiny() if a.size == "tiny" else m.DiffusionConfig.paper()
        export_diffusion(cfg, a.out, name, a.task, a.representation, a.weights)


if __name__ == "__main__":
    main()
