//! Bundles that do not match their manifest, or graphs ONNX Runtime cannot load, are refused
//! at load time with an error naming the file, the field and what was expected; a NaN the
//! network puts out is refused at run time, naming where it is.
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

use srt_policy::runtime::RuntimeOptions;
use srt_policy::{InferenceError, PolicyBundle};

fn bundles() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("bundles")
}

/// A fresh copy of the bundle `name` in a temporary directory, removed when dropped.
fn copy_of(name: &str, case: &str) -> tempfile::TempDir {
    let dir = tempfile::Builder::new()
        .prefix(&format!("srt-bad-bundle-{case}-"))
        .tempdir()
        .unwrap();
    for entry in std::fs::read_dir(bundles().join(name)).unwrap() {
        let entry = entry.unwrap();
        if entry.path().is_file() {
            std::fs::copy(entry.path(), dir.path().join(entry.file_name())).unwrap();
        }
    }
    // The parity data too: a bundle made for an engine must prove itself on load.
    let parity = bundles().join(name).join("parity");
    if parity.is_dir() {
        std::fs::create_dir_all(dir.path().join("parity")).unwrap();
        for entry in std::fs::read_dir(parity).unwrap() {
            let entry = entry.unwrap();
            std::fs::copy(
                entry.path(),
                dir.path().join("parity").join(entry.file_name()),
            )
            .unwrap();
        }
    }
    dir
}

fn refused(dir: &Path) -> String {
    match PolicyBundle::load(dir, &RuntimeOptions::default()) {
        Ok(_) => panic!("{} was accepted", dir.display()),
        Err(e) => e.to_string(),
    }
}

fn edit_manifest(dir: &Path, from: &str, to: &str) {
    let path = dir.join("manifest.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains(from), "{from:?} not in the manifest");
    std::fs::write(path, text.replacen(from, to, 1)).unwrap();
}

#[test]
fn the_committed_bundles_load() {
    for name in ["act_tiny", "dp_tiny"] {
        let b = PolicyBundle::load(&bundles().join(name), &RuntimeOptions::default())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(b.manifest().name, name);
    }
}

#[test]
fn a_missing_graph_is_named() {
    let tmp = copy_of("act_tiny", "missing");
    let dir = tmp.path();
    std::fs::remove_file(dir.join("act.onnx")).unwrap();
    let e = refused(dir);
    assert!(e.contains("act.onnx: cannot read"), "{e}");
}

#[test]
fn a_corrupt_graph_is_named() {
    let tmp = copy_of("act_tiny", "corrupt");
    let dir = tmp.path();
    let bytes = std::fs::read(dir.join("act.onnx")).unwrap();
    std::fs::write(dir.join("act.onnx"), &bytes[..bytes.len() / 3]).unwrap();
    let e = refused(dir);
    assert!(e.contains("act.onnx: ONNX Runtime:"), "{e}");
}

#[test]
fn an_unsupported_opset_is_named() {
    let tmp = copy_of("act_tiny", "opset");
    let dir = tmp.path();
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/opset99.onnx"),
        dir.join("act.onnx"),
    )
    .unwrap();
    let e = refused(dir);
    assert!(
        e.contains("act.onnx: ONNX Runtime:") && e.contains("opset"),
        "{e}"
    );
}

#[test]
fn a_graph_that_does_not_match_the_manifest_is_named() {
    // The manifest says three cameras; the graph takes four.
    let tmp = copy_of("act_tiny", "cameras");
    let dir = tmp.path();
    let text = std::fs::read_to_string(dir.join("manifest.toml")).unwrap();
    let last = text.rfind("[[cameras]]").unwrap();
    let end = last + text[last..].find("\n\n").unwrap() + 2;
    let text = format!("{}{}", &text[..last], &text[end..]);
    std::fs::write(dir.join("manifest.toml"), text).unwrap();
    edit_manifest(
        dir,
        "shape = [1, 4, 3, 224, 224]",
        "shape = [1, 3, 3, 224, 224]",
    );
    let e = refused(dir);
    assert!(
        e.contains("act.onnx: field `graph inputs `images` shape`: expected [1, 3, 3, 224, 224] (as the manifest says), found [1, 4, 3, 224, 224]"),
        "{e}"
    );

    // Another network's graph in its place: inputs and outputs are not what ACT's are.
    let tmp = copy_of("act_tiny", "swapped");
    let dir = tmp.path();
    std::fs::copy(bundles().join("dp_tiny/encoder.onnx"), dir.join("act.onnx")).unwrap();
    let e = refused(dir);
    assert!(e.contains("act.onnx: field `graph"), "{e}");
}

#[test]
fn nan_statistics_are_named() {
    let tmp = copy_of("act_tiny", "nan-stats");
    let dir = tmp.path();
    edit_manifest(dir, "std = [0.012", "std = [nan");
    let e = refused(dir);
    assert!(
        e.contains("manifest.toml: field `stats.std[0]`: expected a finite number, found NaN"),
        "{e}"
    );
}

#[test]
fn a_nan_output_is_refused_with_its_place() {
    let mut b =
        PolicyBundle::load(&bundles().join("act_tiny"), &RuntimeOptions::default()).unwrap();
    let images = vec![f32::NAN; b.image_len()];
    match b.infer_normalized(&images, &[]) {
        Err(e @ InferenceError::NonFinite { .. }) => {
            let text = e.to_string();
            assert!(text.contains("step 0, entry 0 is NaN"), "{text}");
        }
        other => panic!("expected a non-finite output error, got {other:?}"),
    }
    let e = b
        .infer_normalized(&images[1..], &[])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("takes 602112 input numbers (4 cameras × 3 × 224 × 224), got 602111"),
        "{e}"
    );
}

#[test]
fn an_absent_execution_provider_is_named() {
    // The PyPI `onnxruntime` wheel is CPU-only: asked for CUDA, the bundle runs on the CPU
    // provider, and its engine says so (not ignored, not refused).
    let options = RuntimeOptions {
        provider: srt_policy::runtime::Provider::Cuda,
        ..RuntimeOptions::default()
    };
    let b = PolicyBundle::load(&bundles().join("act_tiny"), &options).unwrap();
    let engine = b.engine().describe();
    println!("{engine}");
    if b.provider() != srt_policy::runtime::Provider::Cuda {
        assert_eq!(b.provider(), srt_policy::runtime::Provider::Cpu);
        assert!(
            engine.contains("the console asks for cuda, but this process's ONNX Runtime (")
                && engine.contains("has no CUDA provider"),
            "{engine}"
        );
    }
}

#[test]
fn a_bundle_names_the_engine_it_was_made_for() {
    let tmp = copy_of("act_tiny", "runtime");
    let dir = tmp.path();
    let path = dir.join("manifest.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, format!("{text}\n[runtime]\nprovider = \"cuda\"\n")).unwrap();
    // The bundle's provider is preferred: CUDA, which the CPU wheel lacks, so it runs on
    // the console's provider and says why.
    let b = PolicyBundle::load(dir, &RuntimeOptions::default()).unwrap();
    let reason = &b.engine().reason;
    if b.provider() != srt_policy::runtime::Provider::Cuda {
        assert_eq!(b.provider(), srt_policy::runtime::Provider::Cpu);
        assert!(
            reason.starts_with("the console's provider cpu: the bundle prefers cuda, but")
                && reason.ends_with("has no CUDA provider"),
            "{reason}"
        );
    }
    // With bundle preferences off, the console's provider, and the reason says so.
    let options = RuntimeOptions {
        bundle_provider: false,
        ..RuntimeOptions::default()
    };
    let b = PolicyBundle::load(dir, &options).unwrap();
    assert_eq!(b.provider(), srt_policy::runtime::Provider::Cpu);
    assert!(
        b.engine().reason.contains("bundle preferences are off"),
        "{}",
        b.engine().reason
    );
}
