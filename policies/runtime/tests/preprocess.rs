//! Preprocessing matches torch's antialiased bilinear resize plus `ImageNet` normalisation
//! (`policies/tools/make_preprocess_vectors.py` wrote the references), for downscaling,
//! centre cropping, upscaling and a full endoscope frame, from RGB and RGBA frames; bad
//! frames are refused, naming the camera.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::print_stdout,
    missing_docs
)]

use std::path::Path;
use std::sync::Arc;

use srt_core::camera::{CameraFrame, CameraId, PixelFormat};
use srt_core::time::Timestamp;
use srt_policy::manifest::{CameraInput, ResizeRule};
use srt_policy::preprocess::Preprocessor;

const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const STD: [f32; 3] = [0.229, 0.224, 0.225];

fn frame(w: u32, h: u32, format: PixelFormat) -> CameraFrame {
    let bpp = format.bytes_per_pixel();
    let mut pixels = vec![255u8; (w * h) as usize * bpp];
    for y in 0..h as usize {
        for x in 0..w as usize {
            for c in 0..3 {
                pixels[(y * w as usize + x) * bpp + c] =
                    ((x * 7 + y * 13 + c * 50 + (x * y) % 31) % 256) as u8;
            }
        }
    }
    CameraFrame {
        camera: CameraId::EndoscopeLeft,
        captured_at: Timestamp::from_nanos(0),
        sequence: 0,
        width_px: w,
        height_px: h,
        format,
        pixels: Arc::from(pixels),
        intrinsics: None,
        endoscope_from_camera: None,
    }
}

fn input(w: u32, h: u32, resize: ResizeRule) -> CameraInput {
    CameraInput {
        feature: CameraId::EndoscopeLeft.feature_name().into(),
        width: w,
        height: h,
        resize,
        mean: MEAN,
        std: STD,
    }
}

fn reference(name: &str) -> Vec<f32> {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("tests/fixtures/preprocess/{name}.f32"));
    std::fs::read(path)
        .unwrap()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

#[test]
fn matches_torch_antialiased_bilinear() {
    let cases = [
        ("down_stretch", (100, 75), (32, 24), ResizeRule::Stretch),
        ("down_crop", (64, 48), (20, 20), ResizeRule::CenterCrop),
        ("up_stretch", (16, 12), (24, 24), ResizeRule::Stretch),
        ("endoscope", (1280, 1024), (224, 224), ResizeRule::Stretch),
    ];
    for (name, (w, h), (ow, oh), rule) in cases {
        let want = reference(name);
        for format in [PixelFormat::Rgb8, PixelFormat::Rgba8] {
            let mut p = Preprocessor::new(&[input(ow, oh, rule)]);
            let mut out = vec![0.0; p.len()];
            let f = frame(w, h, format);
            p.fill(&[Some(&f)], &mut out).unwrap();
            let d = out
                .iter()
                .zip(&want)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            println!("{name} {format:?}: max |rust - torch| = {d:e}");
            assert!(d <= 1e-4, "{name} {format:?}: differs from torch by {d}");
            // Reused taps give the same result.
            let mut again = vec![0.0; p.len()];
            p.fill(&[Some(&f)], &mut again).unwrap();
            assert_eq!(out, again);
        }
    }
}

#[test]
fn cameras_are_batched_in_order() {
    let inputs = [
        input(8, 8, ResizeRule::Stretch),
        input(8, 8, ResizeRule::Stretch),
    ];
    let mut p = Preprocessor::new(&inputs);
    let (a, mut b) = (
        frame(16, 16, PixelFormat::Rgb8),
        frame(16, 16, PixelFormat::Rgb8),
    );
    b.pixels = Arc::from(vec![0u8; 16 * 16 * 3]);
    let mut out = vec![0.0; p.len()];
    p.fill(&[Some(&a), Some(&b)], &mut out).unwrap();
    let (first, second) = out.split_at(3 * 64);
    assert!(first.iter().any(|v| (v + MEAN[0] / STD[0]).abs() > 0.1));
    // The black frame is -mean/std everywhere, channel by channel.
    for (ch, plane) in second.chunks(64).enumerate() {
        assert!(plane.iter().all(|v| (v + MEAN[ch] / STD[ch]).abs() < 1e-6));
    }
}

#[test]
fn bad_frames_are_refused_with_the_camera() {
    let mut p = Preprocessor::new(&[input(8, 8, ResizeRule::Stretch)]);
    let mut out = vec![0.0; p.len()];
    let e = p.fill(&[None], &mut out).unwrap_err().to_string();
    assert!(
        e.contains("no frame from observation.images.endoscope.left"),
        "{e}"
    );
    let mut f = frame(16, 16, PixelFormat::Rgb8);
    f.pixels = Arc::from(vec![0u8; 10]);
    let e = p.fill(&[Some(&f)], &mut out).unwrap_err().to_string();
    assert!(e.contains("is 16×16 but holds 10 bytes"), "{e}");
    let e = p
        .fill(&[Some(&frame(16, 16, PixelFormat::Rgb8))], &mut out[1..])
        .unwrap_err()
        .to_string();
    assert!(e.contains("needs 192 numbers, the buffer has 191"), "{e}");
}

#[test]
fn threaded_fill_is_identical_to_one_thread() {
    // The console's four cameras at their native sizes, each frame different, in the order
    // the manifest lists them; the workers take them largest first, so the blocks are
    // written out of order and must still land in place.
    let inputs: Vec<CameraInput> = (0..4)
        .map(|_| input(32, 32, ResizeRule::CenterCrop))
        .collect();
    let frames = [
        frame(320, 256, PixelFormat::Rgba8),
        frame(160, 120, PixelFormat::Rgb8),
        frame(320, 256, PixelFormat::Rgb8),
        frame(100, 90, PixelFormat::Rgba8),
    ];
    let refs: Vec<Option<&CameraFrame>> = frames.iter().map(Some).collect();
    let mut single = Preprocessor::new(&inputs);
    let mut expected = vec![0.0; single.len()];
    single.fill(&refs, &mut expected).unwrap();
    for threads in [2, 3, 4, 9] {
        let mut p = Preprocessor::with_threads(&inputs, threads);
        assert_eq!(p.threads(), threads.min(4));
        let mut out = vec![f32::NAN; p.len()];
        for _ in 0..3 {
            p.fill(&refs, &mut out).unwrap();
            assert!(
                out.iter()
                    .zip(&expected)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{threads} threads differ from one"
            );
        }
    }
    // A missing frame is still named, whatever the thread count.
    let mut p = Preprocessor::with_threads(&inputs, 2);
    let mut out = vec![0.0; p.len()];
    let e = p
        .fill(&[refs[0], refs[1], None, refs[3]], &mut out)
        .unwrap_err()
        .to_string();
    assert!(e.contains("which the policy takes as input 2"), "{e}");
}
