//! A bundle proves itself on load: its parity input runs on the engine it will use and is
//! compared with its stored outputs; beyond its `[parity]` tolerance it is refused with the
//! measured and allowed numbers and the fp32 bundle to use instead.
//!
//! Needs ONNX Runtime: `policies/tools/setup.sh` installs it (CI runs it).
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::print_stdout,
    missing_docs
)]

mod common;

use std::path::{Path, PathBuf};
use std::time::Instant;

use common::shipped;
use srt_policy::runtime::RuntimeOptions;
use srt_policy::{BundleError, PolicyBundle};

/// A copy of the shipped bundle `name` in `root/<name>_copy`, its manifest passed through
/// `edit`.
fn copy(root: &Path, name: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let source = shipped(name);
    let dir = root.join(format!("{name}_copy"));
    std::fs::create_dir_all(dir.join("parity")).unwrap();
    for entry in std::fs::read_dir(&source).unwrap() {
        let path = entry.unwrap().path();
        if path.is_file() {
            std::fs::copy(&path, dir.join(path.file_name().unwrap())).unwrap();
        }
    }
    for entry in std::fs::read_dir(source.join("parity")).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, dir.join("parity").join(path.file_name().unwrap())).unwrap();
    }
    let manifest = std::fs::read_to_string(dir.join("manifest.toml")).unwrap();
    std::fs::write(dir.join("manifest.toml"), edit(manifest)).unwrap();
    dir
}

/// Little-endian f32 file `path` with `f` applied to every number.
fn perturb(path: &Path, f: impl Fn(usize, f32) -> f32) {
    let bytes = std::fs::read(path).unwrap();
    let out: Vec<u8> = bytes
        .chunks_exact(4)
        .enumerate()
        .flat_map(|(i, b)| f(i, f32::from_le_bytes([b[0], b[1], b[2], b[3]])).to_le_bytes())
        .collect();
    std::fs::write(path, out).unwrap();
}

fn refusal(dir: &Path) -> String {
    match PolicyBundle::load(dir, &RuntimeOptions::default()) {
        Ok(_) => panic!("{} loaded", dir.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn the_unmodified_bundles_load_and_their_check_is_measured() {
    for name in ["act_tiny", "dp_tiny"] {
        let started = Instant::now();
        let b = PolicyBundle::load(&shipped(name), &RuntimeOptions::default()).unwrap();
        let load_s = started.elapsed().as_secs_f64();
        let p = *b.parity().expect("checked");
        println!(
            "{name}: load {:.0} ms, of which the parity check {:.0} ms: {}",
            load_s * 1e3,
            p.duration_s * 1e3,
            p.describe()
        );
        assert!(p.position_mm < 0.01 && p.rotation_deg < 0.01, "{p:?}");
        assert!(p.duration_s > 0.0 && p.duration_s < load_s, "{p:?}");
        let unchecked = PolicyBundle::load(
            &shipped(name),
            &RuntimeOptions {
                check_parity: false,
                ..RuntimeOptions::default()
            },
        )
        .unwrap();
        assert!(unchecked.parity().is_none());
    }
}

#[test]
fn stored_outputs_the_engine_does_not_reproduce_refuse_the_bundle_with_the_numbers() {
    let tmp = tempfile::tempdir().unwrap();
    // A derived bundle, as quantize.py writes it, whose stored chunk is 1 mm off in x for
    // PSM1 at every step (x's std is 12 mm: 1/12 of a std in normalised units).
    let dir = copy(tmp.path(), "act_tiny", |m| {
        m.replacen(
            "[provenance]\n",
            "[provenance]\nderived_from = \"act_tiny\"\n",
            1,
        )
    });
    perturb(&dir.join("parity/actions.f32"), |i, v| {
        if i % 20 == 0 { v + 1.0 / 12.0 } else { v }
    });
    let e = refusal(&dir);
    println!("{e}");
    for part in [
        dir.display().to_string().as_str(),
        "refused: on CPU (ONNX Runtime's CPU provider, fp32) (",
        "its parity input decodes 1.000 mm and ",
        "from its stored fp32 outputs (13.3 % of their RMS)",
        "beyond the bundle's tolerance of 0.5 mm and 0.5° (jaw 0.5°) (manifest.toml [parity])",
        "use the fp32 bundle it was derived from, `act_tiny`",
    ] {
        assert!(e.contains(part), "{part:?} not in: {e}");
    }
}

#[test]
fn a_tolerance_tighter_than_the_engine_refuses_it_and_a_looser_one_loads_it() {
    let tmp = tempfile::tempdir().unwrap();
    let measured = {
        let b = PolicyBundle::load(&shipped("dp_tiny"), &RuntimeOptions::default()).unwrap();
        *b.parity().unwrap()
    };
    // dp_tiny's own deviation is a few 1e-5 degrees: allow a tenth of it.
    let tight = measured.rotation_deg / 10.0;
    let dir = copy(tmp.path(), "dp_tiny", |m| {
        format!("{m}\n[parity]\nmax_rotation_deg = {tight:e}\n")
    });
    let e = refusal(&dir);
    println!("{e}");
    assert!(
        e.contains(&format!("and {:.2e}° (jaw ", measured.rotation_deg)),
        "{e}"
    );
    assert!(
        e.contains(&format!(
            "beyond the bundle's tolerance of 0.5 mm and {tight}° (jaw 0.5°)"
        )),
        "{e}"
    );
    assert!(
        e.contains("it is itself an fp32 bundle on the fp32 CPU engine"),
        "{e}"
    );
    assert!(matches!(
        PolicyBundle::load(&dir, &RuntimeOptions::default()),
        Err(BundleError::Deviates(d))
            if d.rotation_deg > d.max_rotation_deg
                && (d.rotation_deg - measured.rotation_deg).abs() < 1e-9
    ));
    let loose = copy(tmp.path(), "act_tiny", |m| {
        format!("{m}\n[parity]\nmax_position_mm = 1e-3\nmax_rotation_deg = 1e-3\n")
    });
    assert!(PolicyBundle::load(&loose, &RuntimeOptions::default()).is_ok());
}

#[test]
fn a_bundle_whose_network_outputs_nan_is_refused_on_load() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = copy(tmp.path(), "act_tiny", |m| m);
    // The action head's bias (0 except 1 at indices 3, 7, 13, 17) set to NaN.
    let mut bias = [0.0_f32; 20];
    for i in [3, 7, 13, 17] {
        bias[i] = 1.0;
    }
    let pattern: Vec<u8> = bias.iter().flat_map(|v| v.to_le_bytes()).collect();
    let mut onnx = std::fs::read(dir.join("act.onnx")).unwrap();
    let at = onnx
        .windows(pattern.len())
        .position(|w| w == pattern.as_slice())
        .expect("the head's bias is in act_tiny/act.onnx");
    let nan: Vec<u8> = (0..20).flat_map(|_| f32::NAN.to_le_bytes()).collect();
    onnx[at..at + pattern.len()].copy_from_slice(&nan);
    std::fs::write(dir.join("act.onnx"), onnx).unwrap();
    let e = refusal(&dir);
    assert!(
        e.contains("refused: on CPU (ONNX Runtime's CPU provider, fp32) its parity input gave no usable chunk: the policy's output at step 0, entry 0 is NaN"),
        "{e}"
    );
    // Without its parity outputs the same bundle loads unchecked (and faults at the gate).
    std::fs::remove_dir_all(dir.join("parity")).unwrap();
    let b = PolicyBundle::load(&dir, &RuntimeOptions::default()).unwrap();
    assert!(b.parity().is_none());
}

#[test]
fn broken_parity_data_names_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = copy(tmp.path(), "act_tiny", |m| m);
    let stored = dir.join("parity/actions.f32");
    let bytes = std::fs::read(&stored).unwrap();
    std::fs::write(&stored, &bytes[..bytes.len() - 80]).unwrap();
    let e = refusal(&dir);
    assert!(
        e.contains(&format!(
            "{}: field `numbers`: expected 2000 (the chunk the graph gives), found 1980",
            stored.display()
        )),
        "{e}"
    );
    std::fs::write(dir.join("parity/parity.json"), "{\"tensors\": {}}").unwrap();
    let e = refusal(&dir);
    assert!(e.contains("field `tensors.actions.file`"), "{e}");
}

/// `act_tiny` with its action head's bias changed by `delta` at output entry `entry` (the
/// stored parity outputs left as they are): the engine now computes another policy.
fn with_head_bias(root: &Path, entry: usize, delta: f32) -> PathBuf {
    let dir = copy(root, "act_tiny", |m| m);
    let mut bias = [0.0_f32; 20];
    for i in [3, 7, 13, 17] {
        bias[i] = 1.0;
    }
    let pattern: Vec<u8> = bias.iter().flat_map(|v| v.to_le_bytes()).collect();
    let mut onnx = std::fs::read(dir.join("act.onnx")).unwrap();
    let at = onnx
        .windows(pattern.len())
        .position(|w| w == pattern.as_slice())
        .expect("the head's bias is in act_tiny/act.onnx");
    bias[entry] += delta;
    let changed: Vec<u8> = bias.iter().flat_map(|v| v.to_le_bytes()).collect();
    onnx[at..at + pattern.len()].copy_from_slice(&changed);
    std::fs::write(dir.join("act.onnx"), onnx).unwrap();
    dir
}

#[test]
fn a_network_that_computes_another_policy_is_refused_jaw_and_second_arm_included() {
    let tmp = tempfile::tempdir().unwrap();
    // PSM2's jaw (entry 19) only: positions and rotations are untouched.
    let jaw = with_head_bias(&tmp.path().join("jaw"), 19, 0.5);
    match PolicyBundle::load(&jaw, &RuntimeOptions::default()) {
        Err(BundleError::Deviates(d)) => {
            println!("{d}");
            assert!(d.jaw_deg > d.max_jaw_deg, "{d:?}");
            assert!(d.position_mm < 0.01 && d.rotation_deg < 0.01, "{d:?}");
            assert!(d.to_string().contains("(jaw "), "{d}");
        }
        other => panic!("not refused for its jaw: {:?}", other.err()),
    }
    // PSM2's x (entry 10), a twelfth of a std: about 1 mm at every step.
    let x = with_head_bias(&tmp.path().join("x"), 10, 1.0 / 12.0);
    match PolicyBundle::load(&x, &RuntimeOptions::default()) {
        Err(BundleError::Deviates(d)) => {
            assert!(d.position_mm > d.max_position_mm, "{d:?}");
            assert!(d.jaw_deg < 0.01, "{d:?}");
        }
        other => panic!("not refused for PSM2's position: {:?}", other.err()),
    }
    // The same change within tolerance loads, and the report says how far it was.
    let small = with_head_bias(&tmp.path().join("small"), 10, 0.1 / 12.0);
    let b = PolicyBundle::load(&small, &RuntimeOptions::default()).unwrap();
    let p = b.parity().unwrap();
    assert!(p.position_mm > 0.05 && p.position_mm < 0.5, "{p:?}");
}

#[test]
fn a_derived_bundle_without_parity_data_is_refused_an_fp32_one_on_cpu_loads_unchecked() {
    let tmp = tempfile::tempdir().unwrap();
    let derived = copy(&tmp.path().join("derived"), "act_tiny", |m| {
        m.replacen(
            "[provenance]\n",
            "[provenance]\nderived_from = \"act_tiny\"\n",
            1,
        )
    });
    std::fs::remove_dir_all(derived.join("parity")).unwrap();
    let e = refusal(&derived);
    assert!(
        e.contains("refused: it stores no parity outputs")
            && e.contains("it is derived from `act_tiny`"),
        "{e}"
    );
    let made_for = copy(&tmp.path().join("made_for"), "act_tiny", |m| {
        format!("{m}\n[runtime]\nprovider = \"openvino_bf16\"\n")
    });
    std::fs::remove_dir_all(made_for.join("parity")).unwrap();
    let e = refusal(&made_for);
    assert!(e.contains("it was made for"), "{e}");
    let plain = copy(&tmp.path().join("plain"), "act_tiny", |m| m);
    std::fs::remove_dir_all(plain.join("parity")).unwrap();
    let b = PolicyBundle::load(&plain, &RuntimeOptions::default()).unwrap();
    assert!(
        b.parity().is_none(),
        "an fp32 bundle on the CPU loads unchecked"
    );
}
