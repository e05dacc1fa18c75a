//! Parity with PyTorch: the committed tiny bundles hold PyTorch's own outputs (eager, fp32)
//! for a fixed input (`policies/tools/export.py`); ONNX Runtime from Rust must agree within
//! 1e-4 on the chunk. For Diffusion Policy that covers the encoder, one noise prediction and
//! the whole DDIM loop, which runs in Rust here and in Python there.
//!
//! Needs ONNX Runtime: `policies/tools/setup.sh` installs it (CI runs it).
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::print_stdout,
    missing_docs
)]

use std::path::{Path, PathBuf};

use srt_core::frames::{ArmId, Bimanual, Pose};
use srt_policy::PolicyBundle;
use srt_policy::parity::{parity_input, read_f32_file};
use srt_policy::runtime::RuntimeOptions;

const TOLERANCE: f32 = 1e-4;

fn bundle_dir(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("bundles")
        .join(name)
}

fn read_f32(dir: &Path, file: &str) -> Vec<f32> {
    read_f32_file(&dir.join("parity").join(file)).unwrap()
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn load(name: &str) -> PolicyBundle {
    PolicyBundle::load(&bundle_dir(name), &RuntimeOptions::default())
        .unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn act_matches_pytorch() {
    let mut b = load("act_tiny");
    let images = parity_input(b.image_len());
    let got = b.infer_normalized(&images, &[]).unwrap();
    let want = read_f32(&bundle_dir("act_tiny"), "actions.f32");
    let d = max_abs_diff(&got, &want);
    println!(
        "ACT tiny: max |ort - torch| = {d:e} over {} numbers",
        got.len()
    );
    assert!(d <= TOLERANCE, "ACT differs from PyTorch by {d}");
    // The chunk decodes into finite poses round the anchor.
    let anchor = Bimanual::new(Pose::identity(), Pose::identity());
    let mut targets = Vec::new();
    b.decode(&got, &anchor, &mut targets).unwrap();
    assert_eq!(targets.len(), b.manifest().action.chunk_size);
    for t in &targets {
        for arm in ArmId::ALL {
            let p = t.get(arm).camera_from_tool.translation.vector;
            assert!(p.iter().all(|v| v.is_finite() && v.abs() < 0.2), "{p:?}");
        }
    }
}

#[test]
fn diffusion_policy_matches_pytorch() {
    let dir = bundle_dir("dp_tiny");
    let mut b = load("dp_tiny");
    let images = parity_input(b.image_len());
    let cond = b.encode(&images).unwrap().unwrap();
    let d = max_abs_diff(&cond, &read_f32(&dir, "global_cond.f32"));
    println!("DP tiny encoder: max diff {d:e}");
    assert!(d <= TOLERANCE, "encoder differs by {d}");

    let noise = read_f32(&dir, "noise_in.f32");
    let eps = b.predict_noise(&noise, 99, &cond).unwrap().unwrap();
    let d = max_abs_diff(&eps, &read_f32(&dir, "noise_pred.f32"));
    println!("DP tiny noise predictor: max diff {d:e}");
    assert!(d <= TOLERANCE, "noise predictor differs by {d}");

    b.set_ddim_steps(10);
    let chunk = b.infer_normalized(&images, &noise).unwrap();
    let d = max_abs_diff(&chunk, &read_f32(&dir, "chunk.f32"));
    println!("DP tiny, DDIM 10 steps in Rust: max diff {d:e}");
    assert!(d <= TOLERANCE, "the denoised chunk differs by {d}");

    // The console's path reuses one output buffer (and the bundle its encoder output)
    // from query to query: a query on other images in between changes nothing.
    let mut reused = vec![f32::NAN; 7];
    let other: Vec<f32> = images.iter().map(|v| -v).collect();
    b.infer_normalized_into(&other, &noise, &mut reused)
        .unwrap();
    assert!(
        max_abs_diff(&reused, &chunk) > 0.0,
        "other images, same chunk"
    );
    b.infer_normalized_into(&images, &noise, &mut reused)
        .unwrap();
    assert_eq!(reused, chunk);
}
