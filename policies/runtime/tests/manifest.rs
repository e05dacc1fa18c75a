//! Manifest parsing and validation: a valid ACT and a valid Diffusion Policy manifest load;
//! each kind of mistake is refused with an error naming the file, the field and what was
//! expected; no input makes the parser panic.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::float_cmp,
    missing_docs
)]

use std::path::Path;

use proptest::prelude::*;
use srt_core::representation::ActionRepresentation;
use srt_policy::manifest::{Manifest, PolicyKind};

const PATH: &str = "bundles/x/manifest.toml";

fn stats() -> String {
    let mean = vec!["0.0"; 20].join(", ");
    let std = vec!["0.5"; 20].join(", ");
    let mut normalized = Vec::new();
    for _ in 0..2 {
        normalized.extend(["true"; 3]);
        normalized.extend(["false"; 6]);
        normalized.push("true");
    }
    format!(
        "[stats]\nmean = [{mean}]\nstd = [{std}]\nnormalized = [{}]\n",
        normalized.join(", ")
    )
}

fn cameras(n: usize) -> String {
    [
        "observation.images.endoscope.left",
        "observation.images.endoscope.right",
        "observation.images.wrist.psm1",
        "observation.images.wrist.psm2",
    ]
    .iter()
    .take(n)
    .map(|f| {
        format!(
            "[[cameras]]\nfeature = \"{f}\"\nwidth = 224\nheight = 224\nresize = \"stretch\"\nmean = [0.485, 0.456, 0.406]\nstd = [0.229, 0.224, 0.225]\n"
        )
    })
    .collect()
}

fn act() -> String {
    format!(
        r#"format_version = 1
name = "act_tiny"
kind = "act"
task = "knot_tying"

[provenance]
dataset = "local/knot"
commit = "abc"
date = "2026-12-15"
training_steps = 0
notes = "random weights"

[action]
representation = "hybrid_relative"
arms = ["psm1", "psm2"]
layout = "xyz_rot6d_jaw"
chunk_size = 100
fps = 30.0

{}
{}
[graphs.act]
file = "act.onnx"
inputs = [{{ name = "images", shape = [1, 4, 3, 224, 224], dtype = "float32" }}]
outputs = [{{ name = "actions", shape = [1, 100, 20], dtype = "float32" }}]

[execution]
temporal_ensemble_k = 0.01
"#,
        cameras(4),
        stats()
    )
}

fn diffusion() -> String {
    format!(
        r#"format_version = 1
name = "dp_tiny"
kind = "diffusion"
task = "tissue_lift"

[action]
representation = "tool_centric"
arms = ["psm1", "psm2"]
layout = "xyz_rot6d_jaw"
chunk_size = 32
fps = 30.0

{}
{}
[graphs.encoder]
file = "encoder.onnx"
inputs = [{{ name = "images", shape = [1, 2, 3, 224, 224], dtype = "float32" }}]
outputs = [{{ name = "global_cond", shape = [1, 64], dtype = "float32" }}]

[graphs.noise_predictor]
file = "noise.onnx"
inputs = [
  {{ name = "sample", shape = [1, 32, 20], dtype = "float32" }},
  {{ name = "timestep", shape = [1], dtype = "int64" }},
  {{ name = "global_cond", shape = [1, 64], dtype = "float32" }},
]
outputs = [{{ name = "noise", shape = [1, 32, 20], dtype = "float32" }}]

[scheduler]
train_steps = 100
inference_steps = 10
beta_schedule = "squaredcos_cap_v2"
prediction = "epsilon"

[execution]
receding_horizon = 8
"#,
        cameras(2),
        stats()
    )
}

/// `base` with the first `from` replaced by `to`; `from` must be there, so that no case
/// tests the unchanged manifest by mistake.
fn edit(base: &str, from: &str, to: &str) -> String {
    assert!(base.contains(from), "{from:?} is not in the manifest");
    base.replacen(from, to, 1)
}

fn parse(text: &str) -> Result<Manifest, String> {
    Manifest::parse(text, Path::new(PATH)).map_err(|e| e.to_string())
}

/// The error for `text`, which must be refused.
fn refused(text: &str) -> String {
    match parse(text) {
        Ok(m) => panic!("accepted: {m:?}"),
        Err(e) => {
            assert!(e.starts_with(PATH), "the error does not name the file: {e}");
            e
        }
    }
}

#[test]
fn valid_manifests_load() {
    let m = parse(&act()).unwrap();
    assert_eq!(m.kind, PolicyKind::Act);
    assert_eq!(
        m.action.representation,
        ActionRepresentation::HybridRelative
    );
    assert_eq!(m.cameras.len(), 4);
    assert_eq!(m.provenance.notes, "random weights");
    let stats = m.action_stats().unwrap();
    assert!(stats.normalized[0] && !stats.normalized[3] && stats.normalized[9]);

    let d = parse(&diffusion()).unwrap();
    assert_eq!(d.kind, PolicyKind::Diffusion);
    let s = d.scheduler.unwrap();
    assert_eq!((s.train_steps, s.inference_steps), (100, 10));
    // Defaults the manifest may leave out.
    assert!(s.clip_sample && s.set_alpha_to_one);
    assert_eq!(d.execution.receding_horizon, Some(8));
    assert_eq!(d.runtime.provider, None);
    let r = parse(&format!(
        "{}\n[runtime]\nprovider = \"openvino_bf16\"\n",
        act()
    ))
    .unwrap();
    assert_eq!(
        r.runtime.provider,
        Some(srt_policy::runtime::Provider::OpenVinoBf16)
    );
    // The parity check's tolerance: documented defaults, or the bundle's own.
    assert_eq!(m.parity.max_position_mm, 0.5);
    assert_eq!(m.parity.max_rotation_deg, 0.5);
    assert_eq!(m.provenance.derived_from, "");
    let p = parse(&format!(
        "{}\n[parity]\nmax_position_mm = 0.05\n",
        edit(
            &act(),
            "[provenance]\n",
            "[provenance]\nderived_from = \"act_paper\"\n"
        )
    ))
    .unwrap();
    assert_eq!(p.parity.max_position_mm, 0.05);
    assert_eq!(p.parity.max_rotation_deg, 0.5, "the other one defaults");
    assert_eq!(p.provenance.derived_from, "act_paper");
}

#[test]
fn each_mistake_is_named() {
    let cases: Vec<(String, &str)> = vec![
        (
            edit(&act(), "format_version = 1", "format_version = 2"),
            "field `format_version`: expected 1",
        ),
        (
            edit(&act(), "kind = \"act\"", "kind = \"bc\""),
            "unknown variant `bc`",
        ),
        (
            edit(&act(), "hybrid_relative", "joint_space"),
            "unknown variant `joint_space`",
        ),
        (
            edit(&act(), "name = \"act_tiny\"\n", ""),
            "missing field `name`",
        ),
        (
            edit(&act(), "fps = 30.0", "fps = 30.0\nspeed = 2"),
            "unknown field `speed`",
        ),
        (
            edit(&act(), "[\"psm1\", \"psm2\"]", "[\"psm2\", \"psm1\"]"),
            "field `action.arms`",
        ),
        (
            edit(&act(), "xyz_rot6d_jaw", "xyz_quat_jaw"),
            "field `action.layout`",
        ),
        (
            edit(&act(), "chunk_size = 100", "chunk_size = 0"),
            "field `action.chunk_size`",
        ),
        (
            edit(&act(), "fps = 30.0", "fps = nan"),
            "field `action.fps`",
        ),
        (
            edit(
                &act(),
                "observation.images.wrist.psm2",
                "observation.images.wrist.left",
            ),
            "field `cameras[3].feature`: expected one of",
        ),
        (
            edit(
                &act(),
                "observation.images.wrist.psm2",
                "observation.images.wrist.psm1",
            ),
            "field `cameras[3].feature`: expected each camera once",
        ),
        (
            edit(&act(), "width = 224", "width = 2"),
            "field `cameras[0].width`",
        ),
        (
            edit(
                &act(),
                "std = [0.229, 0.224, 0.225]",
                "std = [0.229, 0.0, 0.225]",
            ),
            "field `cameras[0].std`",
        ),
        (
            edit(
                &act(),
                "task = \"knot_tying\"",
                "task = \"knot_tying\"\nproprioception = true",
            ),
            "field `proprioception`",
        ),
        (
            edit(&act(), "mean = [0.0, ", "mean = ["),
            "field `stats.mean`: expected 20 entries (10 per arm), found 19 entries",
        ),
        (
            edit(&act(), "mean = [0.0, ", "mean = [nan, "),
            "field `stats.mean[0]`: expected a finite number, found NaN",
        ),
        (
            edit(&act(), "std = [0.5, ", "std = [0.0, "),
            "field `stats.std[0]`: expected a positive number",
        ),
        (
            edit(&act(), "[1, 4, 3, 224, 224]", "[1, 3, 3, 224, 224]"),
            "field `graphs.act.inputs.images.shape`: expected [1, 4, 3, 224, 224], found [1, 3, 3, 224, 224]",
        ),
        (
            edit(&act(), "[1, 100, 20]", "[1, 100, 16]"),
            "field `graphs.act.outputs.actions.shape`",
        ),
        (
            edit(&act(), "name = \"images\"", "name = \"obs\""),
            "field `graphs.act.inputs`: expected exactly images, found obs",
        ),
        (
            edit(
                &act(),
                "dtype = \"float32\" }]\noutputs",
                "dtype = \"int64\" }]\noutputs",
            ),
            "field `graphs.act.inputs.images.dtype`: expected float32, found int64",
        ),
        (
            edit(
                &act(),
                "file = \"act.onnx\"",
                "file = \"../elsewhere.onnx\"",
            ),
            "field `graphs.act.file`",
        ),
        (
            edit(&act(), "[graphs.act]", "[graphs.encoder]"),
            "field `graphs.act`",
        ),
        (
            edit(
                &act(),
                "temporal_ensemble_k = 0.01",
                "temporal_ensemble_k = 0.01\nreceding_horizon = 3",
            ),
            "field `execution`: expected one of",
        ),
        (
            edit(
                &act(),
                "temporal_ensemble_k = 0.01",
                "receding_horizon = 101",
            ),
            "field `execution.receding_horizon`: expected 1 to chunk_size (100)",
        ),
        (
            edit(
                &diffusion(),
                "inference_steps = 10",
                "inference_steps = 200",
            ),
            "field `scheduler.inference_steps`",
        ),
        (
            edit(
                &diffusion(),
                "beta_schedule = \"squaredcos_cap_v2\"",
                "beta_schedule = \"squaredcos_cap_v2\"\nbeta_start = 0.5\nbeta_end = 0.1",
            ),
            "field `scheduler.beta_start`",
        ),
        (
            edit(&diffusion(), "[scheduler]", "[unused]"),
            "unknown field `unused`",
        ),
        (
            edit(
                &diffusion(),
                "shape = [1], dtype = \"int64\"",
                "shape = [1], dtype = \"float32\"",
            ),
            "field `graphs.noise_predictor.inputs.timestep.dtype`",
        ),
        (
            edit(
                &diffusion(),
                "outputs = [{ name = \"global_cond\", shape = [1, 64]",
                "outputs = [{ name = \"global_cond\", shape = [64]",
            ),
            "field `graphs.encoder.outputs`: expected an output `global_cond` of shape [1, D], found [64]",
        ),
        (
            edit(
                &diffusion(),
                "shape = [1, 64], dtype = \"float32\" },\n]",
                "shape = [1, 32], dtype = \"float32\" },\n]",
            ),
            "field `graphs.noise_predictor.inputs.global_cond.shape`: expected [1, 64]",
        ),
        (
            edit(
                &diffusion(),
                "observation.images.endoscope.right\"\nwidth = 224",
                "observation.images.endoscope.right\"\nwidth = 256",
            ),
            "field `cameras`: expected one input size",
        ),
        (
            format!("{}\n[runtime]\nprovider = \"gpu\"\n", act()),
            "unknown variant `gpu`",
        ),
        (
            format!("{}\n[parity]\nmax_position_mm = 0.0\n", act()),
            "field `parity.max_position_mm`: expected a finite number > 0, found 0",
        ),
        (
            format!("{}\n[parity]\nmax_rotation_deg = nan\n", act()),
            "field `parity.max_rotation_deg`: expected a finite number > 0, found NaN",
        ),
        (
            format!("{}\n[parity]\nmax_mm = 1.0\n", act()),
            "unknown field `max_mm`",
        ),
        ("not toml at all [".to_owned(), "TOML parse error"),
    ];
    for (text, wanted) in cases {
        let e = refused(&text);
        assert!(e.contains(wanted), "wanted {wanted:?} in: {e}");
    }
}

#[test]
fn a_missing_manifest_names_the_path() {
    let dir = std::env::temp_dir().join("srt-policy-no-such-bundle");
    let e = Manifest::load(&dir).unwrap_err().to_string();
    assert!(
        e.contains("srt-policy-no-such-bundle/manifest.toml: cannot read"),
        "{e}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Arbitrary text: an error or a manifest, never a panic.
    #[test]
    fn arbitrary_text_never_panics(text in ".{0,400}") {
        let _ = parse(&text);
    }

    /// A valid manifest with a byte changed, cut short or a span repeated: an error naming the
    /// file, or a manifest that passed validation; never a panic.
    #[test]
    fn corrupted_manifests_never_panic(
        which in 0usize..2,
        at in 0usize..4000,
        byte in any::<u8>(),
        cut in any::<bool>(),
        span in 0usize..40,
    ) {
        let base = if which == 0 { act() } else { diffusion() };
        let mut bytes = base.into_bytes();
        let at = at % bytes.len();
        if cut {
            bytes.truncate(at);
        } else {
            bytes[at] = byte;
            let end = (at + span).min(bytes.len());
            let copy = bytes[at..end].to_vec();
            bytes.splice(at..at, copy);
        }
        let text = String::from_utf8_lossy(&bytes);
        if let Err(e) = parse(&text) {
            prop_assert!(e.starts_with(PATH), "{}", e);
        }
    }
}
