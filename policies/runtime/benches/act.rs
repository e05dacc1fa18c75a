//! Full-size policy inference on this machine, one query at a time, all engines in one run
//! with the same thread count:
//!
//! - ACT (paper size: ResNet-18, hidden 512, 4+7 layers, FFN 3200, 8 heads, chunk 100): the
//!   Python peers from `policies/tools/bench_peers.py` (PyTorch eager fp32, the baseline;
//!   PyTorch bf16 autocast; OpenVINO bf16), then ONNX Runtime from Rust (fp32), each as a
//!   median and a ratio against PyTorch fp32;
//! - preprocessing of the four native frames (2 × 1280×1024, 2 × 640×480) into the input
//!   tensor, and decoding a chunk;
//! - the console's fastest path: the same network with its convolutions and linear layers
//!   in static int8 (calibrated on simulator frames, `policies/tools/make_fast_bundle.sh`)
//!   and the rest in bf16, on `OpenVINO` through ort (the `onnxruntime-openvino` build,
//!   `setup.sh --openvino`), with its decoded difference from PyTorch fp32 in mm and degrees;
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
use srt_policy::parity::{parity_input, read_f32_file};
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

fn read_f32(path: &Path) -> Option<Vec<f32>> {
    read_f32_file(path).ok()
}

/// Largest difference relative to the reference's RMS.
fn relative_error(out: &[f32], reference: &[f32]) -> f64 {
    let rms = (reference.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>()
        / reference.len().max(1) as f64)
        .sqrt();
    let d = out
        .iter()
        .zip(reference)
        .map(|(a, b)| f64::from((a - b).abs()))
        .fold(0.0, f64::max);
    d / rms
}

/// Largest position (mm) and rotation (degrees) difference between two normalised chunks
/// once de-normalised with the bundle's statistics and decoded against the same anchor.
fn decoded_error(b: &PolicyBundle, out: &[f32], reference: &[f32]) -> Option<(f64, f64)> {
    let anchor = Bimanual::new(Pose::identity(), Pose::identity());
    let (mut x, mut y) = (Vec::new(), Vec::new());
    b.decode(out, &anchor, &mut x).ok()?;
    b.decode(reference, &anchor, &mut y).ok()?;
    let mut worst: (f64, f64) = (0.0, 0.0);
    for (p, q) in x.iter().zip(&y) {
        for arm in srt_core::frames::ArmId::ALL {
            let (a, c) = (p.get(arm).camera_from_tool, q.get(arm).camera_from_tool);
            let mm = (a.translation.vector - c.translation.vector).norm() * 1000.0;
            let deg = a.rotation.angle_to(&c.rotation).to_degrees();
            worst = (worst.0.max(mm), worst.1.max(deg));
        }
    }
    Some(worst)
}

/// Loads `dir` with `threads` intra-op threads on the bench's provider; the load time, s.
fn load(dir: &Path, threads: usize) -> Result<(PolicyBundle, f64), srt_policy::BundleError> {
    let options = RuntimeOptions {
        intra_threads: threads,
        provider: provider(),
        ..RuntimeOptions::default()
    };
    let t = Instant::now();
    let b = PolicyBundle::load(dir, &options)?;
    Ok((b, t.elapsed().as_secs_f64()))
}

/// The fastest path, timed in a child process: ONNX Runtime is loaded once per process, and
/// this path needs the OpenVINO build of it (`setup.sh --openvino`).
fn child_fast_path(threads: usize, iters: usize) {
    // SRT_BENCH_FAST_BUNDLE times another bundle this way (e.g. the fp32 one, for bf16 alone).
    let dir = std::env::var_os("SRT_BENCH_FAST_BUNDLE").map_or_else(
        || root().join("target/policies/act_paper_int8"),
        PathBuf::from,
    );
    let (mut b, load_s) = match load(&dir, threads) {
        Ok(loaded) => loaded,
        Err(e) => {
            println!("{}", serde_json::json!({ "error": e.to_string() }));
            return;
        }
    };
    let images = parity_input(b.image_len());
    let mut out = Vec::new();
    let ms = time_ms(iters, 2, || out = b.infer_normalized(&images, &[]).unwrap());
    let reference = read_f32(&root().join("target/policies/act_paper/parity/actions.f32"));
    let (rel, decoded) = match &reference {
        Some(r) => (Some(relative_error(&out, r)), decoded_error(&b, &out, r)),
        None => (None, None),
    };
    println!(
        "{}",
        serde_json::json!({
            "median_ms": ms,
            "rel_err": rel,
            "mm": decoded.map(|d| d.0),
            "deg": decoded.map(|d| d.1),
            "load_s": load_s,
        })
    );
}

fn fast_path(threads: usize, iters: usize) -> Option<serde_json::Value> {
    let bundle = root().join("target/policies/act_paper_int8");
    if !bundle.join("manifest.toml").is_file() {
        let ok = Command::new("bash")
            .arg(root().join("policies/tools/make_fast_bundle.sh"))
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            println!(
                "  fastest path: could not make its bundle (policies/tools/make_fast_bundle.sh)"
            );
            return None;
        }
    }
    let Some(library) = srt_policy::runtime::find_openvino_build() else {
        println!(
            "  fastest path: no OpenVINO build of ONNX Runtime (policies/tools/setup.sh --openvino)"
        );
        return None;
    };
    let out = Command::new(std::env::current_exe().ok()?)
        .env("SRT_BENCH_CHILD", "fast")
        .env("SRT_ORT_DYLIB", &library)
        .env("SRT_BENCH_PROVIDER", Provider::OpenVinoBf16.id())
        .env("SRT_BENCH_THREADS", threads.to_string())
        .env("SRT_BENCH_ITERS", iters.to_string())
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let value: serde_json::Value = serde_json::from_str(text.lines().last()?).ok()?;
    if let Some(e) = value["error"].as_str() {
        println!("  fastest path: {e}");
        return None;
    }
    Some(value)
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
    let (mut b, load_s) = match load(&dir, threads) {
        Ok(loaded) => loaded,
        Err(e) => {
            println!("  ort: {e}");
            return;
        }
    };
    let images = parity_input(b.image_len());
    let reference = read_f32(&dir.join("parity/actions.f32"));
    let mut out = Vec::new();
    let ms = time_ms(iters, 2, || out = b.infer_normalized(&images, &[]).unwrap());
    let err = reference.as_ref().map(|r| relative_error(&out, r));
    row(&format!("ort from Rust ({})", provider().id()), ms, err);
    println!("  (session load {load_s:.1} s)");
    if let Some(v) = fast_path(threads, iters)
        && let Some(ms) = v["median_ms"].as_f64()
    {
        row("fastest: int8 + bf16 (OpenVINO)", ms, v["rel_err"].as_f64());
        let peers_best = peers.as_ref().map(|p| {
            ["pytorch_fp32", "pytorch_bf16", "openvino_bf16"]
                .iter()
                .filter_map(|k| p["engines"][*k]["median_ms"].as_f64())
                .fold(f64::INFINITY, f64::min)
        });
        println!(
            "  {:<28} decoded within {:.3} mm and {:.3}° of PyTorch fp32; {} every peer (session load {:.1} s)",
            "",
            v["mm"].as_f64().unwrap_or(f64::NAN),
            v["deg"].as_f64().unwrap_or(f64::NAN),
            match peers_best {
                Some(best) if ms < best => "faster than",
                Some(_) => "NOT faster than",
                None => "not compared with",
            },
            v["load_s"].as_f64().unwrap_or(f64::NAN)
        );
    }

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
    let (mut b, _) = match load(&dir, threads) {
        Ok(loaded) => loaded,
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
    if std::env::var("SRT_BENCH_CHILD").as_deref() == Ok("fast") {
        child_fast_path(threads, iters);
        return;
    }
    act(threads, iters);
    diffusion(threads, iters);
}
