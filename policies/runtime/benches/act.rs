//! Full-size policy inference on this machine, one query at a time, all engines in one run
//! with the same thread count:
//!
//! - ACT (paper size: ResNet-18, hidden 512, 4+7 layers, FFN 3200, 8 heads, chunk 100): the
//!   Python peers from `policies/tools/bench_peers.py` (PyTorch eager fp32, the baseline;
//!   PyTorch bf16 autocast; OpenVINO bf16), then ONNX Runtime from Rust (fp32), each as a
//!   median and a ratio against PyTorch fp32;
//! - preprocessing of the four native frames (2 × 1280×1024, 2 × 640×480) into the input
//!   tensor, and decoding a chunk;
//! - Diffusion Policy (paper size) at 10 and 100 DDIM steps.
//!
//! `cargo bench -p srt-policy --bench act` (`SRT_BENCH_THREADS`, default 2;
//! `SRT_BENCH_ITERS`, default 10; `SRT_BENCH_PROVIDER` = `cuda` or `tensor_rt` runs ort on
//! a GPU, with the `onnxruntime-gpu` wheel; `openvino_fp32` or `openvino_bf16`, with the
//! `onnxruntime-openvino` wheel's library in `SRT_ORT_DYLIB`). The paper-size bundles are exported into
//! `target/policies/` on first use; that and the peers need `policies/tools/setup.sh
//! --export` (PyTorch) and `openvino` in `.venv/`. Arguments criterion passes are ignored.

#![allow(
    missing_docs,
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::print_stdout,
    clippy::print_stderr
)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::time::Instant;

use srt_core::camera::{CameraFrame, CameraId, PixelFormat};
use srt_core::frames::{Bimanual, Pose};
use srt_core::time::Timestamp;
use srt_policy::PolicyBundle;
use srt_policy::preprocess::Preprocessor;
use srt_policy::runtime::{Provider, RuntimeOptions};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn python() -> PathBuf {
    root().join(".venv/bin/python")
}

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn provider() -> Provider {
    std::env::var("SRT_BENCH_PROVIDER")
        .ok()
        .and_then(|p| Provider::from_id(&p))
        .unwrap_or(Provider::Cpu)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time_ms(iters: usize, warmup: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..warmup {
        f();
    }
    median(
        (0..iters)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1000.0
            })
            .collect(),
    )
}

/// The paper-size bundle `name` of `kind`, exported on first use.
fn bundle(kind: &str, name: &str) -> Option<PathBuf> {
    let dir = root().join("target/policies").join(name);
    if dir.join("manifest.toml").is_file() {
        return Some(dir);
    }
    let status = Command::new(python())
        .arg(root().join("policies/tools/export.py"))
        .args([kind, "--size", "paper", "--name", name, "--out"])
        .arg(&dir)
        .status();
    match status {
        Ok(s) if s.success() => Some(dir),
        _ => {
            println!(
                "{name}: could not export the paper-size bundle (needs policies/tools/setup.sh --export)"
            );
            None
        }
    }
}

fn frame(camera: CameraId, w: u32, h: u32) -> CameraFrame {
    let pixels: Vec<u8> = (0..(w * h * 4) as usize)
        .map(|i| (i * 31 % 251) as u8)
        .collect();
    CameraFrame {
        camera,
        captured_at: Timestamp::from_nanos(0),
        sequence: 0,
        width_px: w,
        height_px: h,
        format: PixelFormat::Rgba8,
        pixels: Arc::from(pixels),
        intrinsics: None,
        endoscope_from_camera: None,
    }
}

fn act(threads: usize, iters: usize) {
    let Some(dir) = bundle("act", "act_paper") else {
        return;
    };
    println!("ACT, paper size, one query, {threads} threads, median of {iters}");
    let peers = Command::new(python())
        .arg(root().join("policies/tools/bench_peers.py"))
        .arg("--bundle")
        .arg(&dir)
        .args([
            "--threads",
            &threads.to_string(),
            "--iters",
            &iters.to_string(),
        ])
        .output();
    let peers: Option<serde_json::Value> = peers.ok().and_then(|o| {
        let text = String::from_utf8_lossy(&o.stdout).into_owned();
        text.lines()
            .last()
            .and_then(|l| serde_json::from_str(l).ok())
    });
    let baseline_ms = peers
        .as_ref()
        .and_then(|p| p["engines"]["pytorch_fp32"]["median_ms"].as_f64());
    let row = |name: &str, ms: f64, err: Option<f64>| {
        let ratio = baseline_ms.map_or("-".to_owned(), |b| format!("{:.2}×", ms / b));
        let err = err.map_or("-".to_owned(), |e| format!("{:.2} %", e * 100.0));
        println!("  {name:<28} {ms:>9.1} ms  {ratio:>7}  max err {err:>8} of output RMS");
    };
    match &peers {
        Some(p) => {
            for (key, name) in [
                ("pytorch_fp32", "PyTorch eager fp32 (baseline)"),
                ("pytorch_bf16", "PyTorch bf16 autocast"),
                ("openvino_bf16", "OpenVINO bf16 (Python)"),
            ] {
                let e = &p["engines"][key];
                match e["median_ms"].as_f64() {
                    Some(ms) => row(name, ms, e["rel_err"].as_f64()),
                    None => println!("  {name:<28} {}", e["error"].as_str().unwrap_or("failed")),
                }
            }
        }
        None => println!("  the Python peers did not run (needs policies/tools/setup.sh --export)"),
    }
    let options = RuntimeOptions {
        intra_threads: threads,
        provider: provider(),
        ..RuntimeOptions::default()
    };
    let t = Instant::now();
    let mut b = match PolicyBundle::load(&dir, &options) {
        Ok(b) => b,
        Err(e) => {
            println!("  ort: {e}");
            return;
        }
    };
    let load_s = t.elapsed().as_secs_f64();
    let images: Vec<f32> = (0..b.image_len() as u64)
        .map(|i| {
            ((i.wrapping_mul(2_654_435_761) % (1 << 32)) as f64 / 4_294_967_296.0 * 4.0 - 2.0)
                as f32
        })
        .collect();
    let reference: Option<Vec<f32>> =
        std::fs::read(dir.join("parity/actions.f32"))
            .ok()
            .map(|bytes| {
                bytes
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect()
            });
    let mut out = Vec::new();
    let ms = time_ms(iters, 2, || out = b.infer_normalized(&images, &[]).unwrap());
    let err = reference.map(|r| {
        let rms = (r.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>() / r.len() as f64).sqrt();
        let d = out
            .iter()
            .zip(&r)
            .map(|(a, b)| f64::from((a - b).abs()))
            .fold(0.0, f64::max);
        d / rms
    });
    row(&format!("ort from Rust ({})", provider().id()), ms, err);
    println!("  (session load {load_s:.1} s)");

    // Preprocessing: the four native frames into the 4 × 3 × 224 × 224 tensor.
    let mut pre = Preprocessor::new(&b.manifest().cameras);
    let frames = [
        frame(CameraId::EndoscopeLeft, 1280, 1024),
        frame(CameraId::EndoscopeRight, 1280, 1024),
        frame(CameraId::WristPsm1, 640, 480),
        frame(CameraId::WristPsm2, 640, 480),
    ];
    let refs: Vec<Option<&CameraFrame>> = frames.iter().map(Some).collect();
    let mut tensor = vec![0.0; pre.len()];
    let ms = time_ms(iters.max(20), 2, || pre.fill(&refs, &mut tensor).unwrap());
    row("preprocessing, 4 frames", ms, None);
    let anchor = Bimanual::new(Pose::identity(), Pose::identity());
    let mut targets = Vec::new();
    let ms = time_ms(200, 5, || b.decode(&out, &anchor, &mut targets).unwrap());
    println!("  {:<28} {:>9.3} ms", "decode a 100-step chunk", ms);
}

fn diffusion(threads: usize, iters: usize) {
    let Some(dir) = bundle("diffusion", "dp_paper") else {
        return;
    };
    let options = RuntimeOptions {
        intra_threads: threads,
        provider: provider(),
        ..RuntimeOptions::default()
    };
    let mut b = match PolicyBundle::load(&dir, &options) {
        Ok(b) => b,
        Err(e) => {
            println!("Diffusion Policy: {e}");
            return;
        }
    };
    println!("Diffusion Policy, paper size, one query, {threads} threads");
    let images = vec![0.1f32; b.image_len()];
    let chunk = b.manifest().action.chunk_size * 20;
    let noise: Vec<f32> = (0..chunk)
        .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
        .collect();
    for steps in [10, 100] {
        b.set_ddim_steps(steps);
        let n = if steps >= 100 {
            (iters / 3).max(3)
        } else {
            iters
        };
        let ms = time_ms(n, 1, || {
            b.infer_normalized(&images, &noise).unwrap();
        });
        println!(
            "  {:<28} {ms:>9.1} ms  (median of {n})",
            format!("{steps} DDIM steps")
        );
    }
}

fn main() {
    let threads = env_usize("SRT_BENCH_THREADS", 2);
    let iters = env_usize("SRT_BENCH_ITERS", 10);
    act(threads, iters);
    diffusion(threads, iters);
}
