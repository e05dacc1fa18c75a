//! Cross-check of `srt-core` against an independent implementation of the spec.
//!
//! `tests/crosscheck/make_vectors.py` computes, with numpy and straight from
//! `shared/spec/action-representations.md`, the three action representations, Gram–Schmidt 6D
//! decoding, normalisation statistics and ACT temporal ensembling for seeded random cases, plus
//! whole chunk-execution scenarios over time (ensembling and receding horizon, replayed tick by
//! tick), and writes them to `tests/crosscheck/vectors.json`. Each test here runs `srt-core` on
//! the same inputs and requires agreement to 1e-9.
//!
//! Set `SRT_CROSSCHECK_VECTORS` to read another vectors file (e.g. a deliberately perturbed
//! copy, to see the tests fail).

// The workspace's clippy.toml allows these in `#[test]` functions only; every helper in this
// crate is test code too.
#![allow(
    clippy::panic,
    clippy::unwrap_used,
    clippy::print_stdout,
    reason = "integration test helpers: failing loudly is the point"
)]

use std::collections::BTreeMap;
use std::sync::Arc;

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use serde::Deserialize;
use srt_core::execution::ensemble::{DEFAULT_ENSEMBLE_K, ensemble_arm};
use srt_core::execution::{ChunkExecutor, ExecutionMode, PolicyId, TimedChunk};
use srt_core::frames::{ArmId, ArmTarget, Bimanual, BimanualTarget, Pose, pose_from_parts};
use srt_core::normalization::{ActionStats, DEFAULT_STD_FLOOR};
use srt_core::representation::{
    ACTION_DIM, ActionRepresentation, ActionVector, decode_chunk, encode_chunk,
};
use srt_core::rotation6d::{self, Rotation6dError};
use srt_core::time::Timestamp;

/// Agreement required between Rust and Python.
const TOL: f64 = 1e-9;
/// How far the JSON's own redundant forms (quaternion and matrix) may disagree.
const DATA_TOL: f64 = 1e-12;

// --- the JSON ------------------------------------------------------------------------------

#[derive(Deserialize)]
struct Vectors {
    representation: Vec<RepresentationCase>,
    rotation6d: Vec<Rotation6dCase>,
    normalization: Vec<NormalizationCase>,
    ensemble: Vec<EnsembleCase>,
    execution: Vec<ExecutionCase>,
}

/// A pose as Python wrote it: the rotation both as a matrix (rows) and as a quaternion.
#[derive(Deserialize)]
struct PoseJson {
    position: [f64; 3],
    rotation: [[f64; 3]; 3],
    quaternion_wxyz: [f64; 4],
}

#[derive(Deserialize)]
struct TargetJson {
    #[serde(flatten)]
    pose: PoseJson,
    jaw: f64,
}

#[derive(Deserialize)]
struct RepresentationCase {
    anchor: Bimanual<PoseJson>,
    targets: Vec<Bimanual<TargetJson>>,
    /// Representation id → one 20-number vector per chunk step.
    encoded: BTreeMap<String, Vec<ActionVector>>,
}

/// A JSON number, or one of the strings `nan`, `inf`, `-inf` (JSON has no non-finite numbers).
#[derive(Deserialize)]
#[serde(untagged)]
enum Num {
    Finite(f64),
    Special(String),
}

impl Num {
    fn value(&self) -> f64 {
        match self {
            Num::Finite(v) => *v,
            Num::Special(s) => match s.as_str() {
                "nan" => f64::NAN,
                "inf" => f64::INFINITY,
                "-inf" => f64::NEG_INFINITY,
                other => panic!("unknown non-finite marker {other:?} in vectors.json"),
            },
        }
    }
}

#[derive(Deserialize)]
struct Rotation6dCase {
    six: [Num; 6],
    /// `None` for a valid input; else `non_finite`, `degenerate_first_column` or
    /// `degenerate_second_column`.
    error: Option<String>,
    matrix: Option<[[f64; 3]; 3]>,
}

#[derive(Deserialize)]
struct NormalizationCase {
    std_floor: f64,
    actions: Vec<ActionVector>,
    mean: ActionVector,
    std: ActionVector,
    normalized: [bool; ACTION_DIM],
    probe: ActionVector,
    probe_normalized: ActionVector,
}

#[derive(Deserialize)]
struct PredictionJson {
    position: [f64; 3],
    quaternion_wxyz: [f64; 4],
    jaw: f64,
}

#[derive(Deserialize)]
struct ExpectedJson {
    position: [f64; 3],
    rotation: [[f64; 3]; 3],
    jaw: f64,
}

#[derive(Deserialize)]
struct EnsembleCase {
    k: f64,
    predictions: Vec<PredictionJson>,
    sign_flips: usize,
    expected: ExpectedJson,
}

/// One chunk of an execution scenario: when it was observed and pushed, and its targets.
#[derive(Deserialize)]
struct ExecutionChunkJson {
    observed_at_ns: u64,
    pushed_at_ns: u64,
    /// Pushed just before this servo tick (the first tick at or after `pushed_at_ns`).
    push_before_tick: usize,
    targets: Vec<Bimanual<PredictionJson>>,
}

/// A run of servo ticks with chunks pushed in between, and Python's target for every tick.
#[derive(Deserialize)]
struct ExecutionCase {
    name: String,
    mode: ExecutionMode,
    step_s: f64,
    servo_period_ns: u64,
    first_tick_ns: u64,
    ticks: usize,
    /// In push order.
    chunks: Vec<ExecutionChunkJson>,
    /// One per tick; `None` where no chunk gives a target.
    expected: Vec<Option<Bimanual<ExpectedJson>>>,
}

fn load() -> Vectors {
    let path = std::env::var_os("SRT_CROSSCHECK_VECTORS")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| srt_tests::workspace_path("tests/crosscheck/vectors.json"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "cannot read {}: {e}; generate it with python3 tests/crosscheck/make_vectors.py",
            path.display()
        )
    });
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("cannot parse {}: {e}", path.display()))
}

// --- comparing -----------------------------------------------------------------------------

/// Collects every mismatch of one family, so a failure lists them all with their location.
struct Report {
    family: &'static str,
    compared: usize,
    mismatches: Vec<String>,
}

impl Report {
    fn new(family: &'static str) -> Self {
        Self {
            family,
            compared: 0,
            mismatches: Vec::new(),
        }
    }

    fn fail(&mut self, message: String) {
        self.mismatches.push(message);
    }

    /// `got` (Rust) against `want` (Python) to `tol`; NaN never matches.
    fn close_to(&mut self, tol: f64, what: &dyn Fn() -> String, got: f64, want: f64) {
        self.compared += 1;
        let diff = (got - want).abs();
        if diff <= tol {
            return;
        }
        self.fail(format!(
            "{}: rust {got:e} vs python {want:e} (|diff| {diff:e})",
            what()
        ));
    }

    fn close(&mut self, what: &dyn Fn() -> String, got: f64, want: f64) {
        self.close_to(TOL, what, got, want);
    }

    fn slice(&mut self, what: &dyn Fn() -> String, got: &[f64], want: &[f64]) {
        if got.len() != want.len() {
            self.fail(format!(
                "{}: rust has {} entries, python {}",
                what(),
                got.len(),
                want.len()
            ));
            return;
        }
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            self.close(&|| format!("{} entry {i}", what()), *g, *w);
        }
    }

    fn matrix(&mut self, what: &dyn Fn() -> String, got: &Matrix3<f64>, want: &[[f64; 3]; 3]) {
        for (r, row) in want.iter().enumerate() {
            for (c, w) in row.iter().enumerate() {
                self.close(&|| format!("{} R[{r}][{c}]", what()), got[(r, c)], *w);
            }
        }
    }

    /// Panics with every mismatch unless there were none; also requires that enough cases
    /// were read and some numbers compared, so an empty or truncated file cannot pass.
    fn finish(self, cases: usize, min_cases: usize) {
        assert!(
            cases >= min_cases,
            "{}: only {cases} cases in vectors.json, expected at least {min_cases}",
            self.family
        );
        assert!(self.compared > 0, "{}: nothing was compared", self.family);
        let shown: Vec<&str> = self
            .mismatches
            .iter()
            .take(25)
            .map(String::as_str)
            .collect();
        assert!(
            self.mismatches.is_empty(),
            "{}: {} of {} comparisons differ from Python (showing {}):\n  {}",
            self.family,
            self.mismatches.len(),
            self.compared,
            shown.len(),
            shown.join("\n  ")
        );
        println!(
            "{}: {cases} cases, {} numbers compared, all within {TOL:e}",
            self.family, self.compared
        );
    }
}

/// The quaternion exactly as Python gave it (its sign included).
fn quaternion(wxyz: &[f64; 4]) -> UnitQuaternion<f64> {
    let [w, x, y, z] = *wxyz;
    let q = Quaternion::new(w, x, y, z);
    assert!(
        (q.norm() - 1.0).abs() < DATA_TOL,
        "vectors.json: quaternion {wxyz:?} is not unit"
    );
    UnitQuaternion::new_unchecked(q)
}

/// A pose from the JSON, after checking that its quaternion and matrix agree.
fn pose(p: &PoseJson, report: &mut Report, what: &dyn Fn() -> String) -> Pose {
    let rotation = quaternion(&p.quaternion_wxyz);
    let m = *rotation.to_rotation_matrix().matrix();
    for (r, row) in p.rotation.iter().enumerate() {
        for (c, w) in row.iter().enumerate() {
            report.close_to(
                DATA_TOL,
                &|| format!("{} (quaternion vs matrix in the JSON) R[{r}][{c}]", what()),
                m[(r, c)],
                *w,
            );
        }
    }
    pose_from_parts(Vector3::from(p.position), rotation)
}

fn anchor_and_chunk(
    case: &RepresentationCase,
    index: usize,
    report: &mut Report,
) -> (Bimanual<Pose>, Vec<BimanualTarget>) {
    let anchor = case
        .anchor
        .as_ref()
        .map(|arm, p| pose(p, report, &|| format!("case {index} anchor {}", arm.key())));
    let chunk = case
        .targets
        .iter()
        .enumerate()
        .map(|(step, t)| {
            t.as_ref().map(|arm, t| {
                let what = || format!("case {index} step {step} target {}", arm.key());
                ArmTarget::new(pose(&t.pose, report, &what), t.jaw)
            })
        })
        .collect();
    (anchor, chunk)
}

fn representations(
    case: &RepresentationCase,
    index: usize,
) -> Vec<(ActionRepresentation, &[ActionVector])> {
    let ids: Vec<&str> = case.encoded.keys().map(String::as_str).collect();
    assert_eq!(
        ids,
        ["camera_centric", "hybrid_relative", "tool_centric"],
        "case {index}: representations in vectors.json"
    );
    case.encoded
        .iter()
        .map(|(id, rows)| {
            let rep: ActionRepresentation = id.parse().unwrap();
            assert_eq!(rep.id(), id);
            assert_eq!(
                rows.len(),
                case.targets.len(),
                "case {index} {id}: one vector per step"
            );
            (rep, rows.as_slice())
        })
        .collect()
}

// --- the families --------------------------------------------------------------------------

#[test]
fn encode_chunk_matches_python_for_all_three_representations() {
    let vectors = load();
    let mut report = Report::new("representation encode");
    for (index, case) in vectors.representation.iter().enumerate() {
        let (anchor, chunk) = anchor_and_chunk(case, index, &mut report);
        for (rep, want) in representations(case, index) {
            let got = encode_chunk(rep, &anchor, &chunk);
            assert_eq!(got.len(), want.len(), "case {index} {}", rep.id());
            for (step, (g, w)) in got.iter().zip(want).enumerate() {
                report.slice(&|| format!("case {index} {} step {step}", rep.id()), g, w);
            }
        }
    }
    report.finish(vectors.representation.len(), 40);
}

#[test]
fn decode_chunk_of_python_encodings_gives_back_the_targets() {
    let vectors = load();
    let mut report = Report::new("representation decode");
    for (index, case) in vectors.representation.iter().enumerate() {
        let (anchor, _) = anchor_and_chunk(case, index, &mut report);
        for (rep, encoded) in representations(case, index) {
            let decoded = match decode_chunk(rep, &anchor, encoded) {
                Ok(d) => d,
                Err(e) => {
                    report.fail(format!("case {index} {}: decode failed: {e}", rep.id()));
                    continue;
                }
            };
            assert_eq!(decoded.len(), case.targets.len());
            for (step, (got, want)) in decoded.iter().zip(&case.targets).enumerate() {
                for arm in ArmId::ALL {
                    let (g, w) = (got.get(arm), want.get(arm));
                    let what = || format!("case {index} {} step {step} {}", rep.id(), arm.key());
                    let p = g.camera_from_tool.translation.vector;
                    report.slice(
                        &|| format!("{} position", what()),
                        p.as_slice(),
                        &w.pose.position,
                    );
                    let m = *g.camera_from_tool.rotation.to_rotation_matrix().matrix();
                    report.matrix(&what, &m, &w.pose.rotation);
                    report.close(&|| format!("{} jaw", what()), g.jaw_rad, w.jaw);
                }
            }
        }
    }
    report.finish(vectors.representation.len(), 40);
}

#[test]
fn gram_schmidt_decoding_matches_python_and_degenerate_inputs_are_errors() {
    let vectors = load();
    let mut report = Report::new("rotation6d");
    let (mut valid, mut invalid) = (0, 0);
    for (index, case) in vectors.rotation6d.iter().enumerate() {
        let six = case.six.each_ref().map(Num::value);
        let what = || format!("case {index} {six:?}");
        let result = rotation6d::decode_matrix(&six);
        match (&case.error, &case.matrix) {
            (None, Some(want)) => {
                valid += 1;
                match result {
                    Ok(m) => report.matrix(&what, &m, want),
                    Err(e) => {
                        report.fail(format!("{}: expected a rotation, got error {e}", what()));
                    }
                }
                // The quaternion form must stand for the same rotation.
                match rotation6d::decode(&six) {
                    Ok(q) => report.matrix(
                        &|| format!("{} via decode()", what()),
                        q.to_rotation_matrix().matrix(),
                        want,
                    ),
                    Err(e) => report.fail(format!("{}: decode() failed: {e}", what())),
                }
            }
            (Some(kind), None) => {
                invalid += 1;
                report.compared += 1;
                let ok = match (&result, kind.as_str()) {
                    (Err(Rotation6dError::NonFinite { .. }), "non_finite")
                    | (
                        Err(Rotation6dError::DegenerateFirstColumn { .. }),
                        "degenerate_first_column",
                    )
                    | (
                        Err(Rotation6dError::DegenerateSecondColumn { .. }),
                        "degenerate_second_column",
                    ) => true,
                    (
                        Ok(_) | Err(_),
                        "non_finite" | "degenerate_first_column" | "degenerate_second_column",
                    ) => false,
                    (_, other) => panic!("case {index}: unknown expected error {other:?}"),
                };
                if !ok {
                    report.fail(format!("{}: expected error {kind}, got {result:?}", what()));
                }
                if rotation6d::decode(&six).is_ok() {
                    report.fail(format!("{}: decode() accepted a degenerate input", what()));
                }
            }
            _ => panic!("case {index}: exactly one of error and matrix must be given"),
        }
    }
    assert!(valid >= 40, "only {valid} valid 6D cases");
    assert!(invalid >= 5, "only {invalid} degenerate 6D cases");
    report.finish(vectors.rotation6d.len(), 45);
}

#[test]
fn normalisation_statistics_match_python() {
    let vectors = load();
    let mut report = Report::new("normalization");
    for (index, case) in vectors.normalization.iter().enumerate() {
        assert!(
            (case.std_floor - DEFAULT_STD_FLOOR).abs() < 1e-15,
            "the spec's floor is 0.01"
        );
        let stats = ActionStats::compute(case.actions.iter(), case.std_floor).unwrap();
        let what = |field: &'static str| {
            move || format!("case {index} ({} actions) {field}", case.actions.len())
        };
        report.slice(&what("mean"), &stats.mean, &case.mean);
        report.slice(&what("std"), &stats.std, &case.std);
        report.compared += 1;
        if stats.normalized != case.normalized {
            report.fail(format!(
                "case {index}: normalized mask rust {:?} vs python {:?}",
                stats.normalized, case.normalized
            ));
        }
        report.slice(
            &what("normalize(probe)"),
            &stats.normalize(&case.probe),
            &case.probe_normalized,
        );
    }
    report.finish(vectors.normalization.len(), 3);
}

#[test]
fn temporal_ensembling_matches_python() {
    assert!(
        (DEFAULT_ENSEMBLE_K - 0.01).abs() < 1e-15,
        "the spec's k is 0.01"
    );
    let vectors = load();
    let mut report = Report::new("ensemble");
    let mut flips_total = 0;
    for (index, case) in vectors.ensemble.iter().enumerate() {
        let predictions: Vec<ArmTarget> = case
            .predictions
            .iter()
            .map(|p| {
                ArmTarget::new(
                    pose_from_parts(Vector3::from(p.position), quaternion(&p.quaternion_wxyz)),
                    p.jaw,
                )
            })
            .collect();
        // Count here, from what Rust was given, the quaternions on the far side of the oldest.
        let reference = predictions[0].camera_from_tool.rotation.coords;
        let flips = predictions
            .iter()
            .filter(|p| p.camera_from_tool.rotation.coords.dot(&reference) < 0.0)
            .count();
        assert_eq!(flips, case.sign_flips, "case {index}: sign flips");
        flips_total += flips;
        let what = || {
            format!(
                "case {index} (k {}, {} predictions)",
                case.k,
                predictions.len()
            )
        };
        let Some(got) = ensemble_arm(&predictions, case.k) else {
            report.fail(format!("{}: no average", what()));
            continue;
        };
        let p = got.camera_from_tool.translation.vector;
        report.slice(
            &|| format!("{} position", what()),
            p.as_slice(),
            &case.expected.position,
        );
        let m = *got.camera_from_tool.rotation.to_rotation_matrix().matrix();
        report.matrix(&what, &m, &case.expected.rotation);
        report.close(
            &|| format!("{} jaw", what()),
            got.jaw_rad,
            case.expected.jaw,
        );
    }
    assert!(
        flips_total > 0,
        "no case exercises quaternion sign alignment"
    );
    let ks: Vec<f64> = vectors.ensemble.iter().map(|c| c.k).collect();
    assert!(
        ks.iter().any(|k| (k - 0.01).abs() < 1e-15),
        "no case with k = 0.01"
    );
    assert!(ks.iter().any(|k| *k >= 0.5), "no case with a large k");
    report.finish(vectors.ensemble.len(), 3);
}

/// The chunk as the executor gets it; `sequence` is its index in push order.
fn timed_chunk(chunk: &ExecutionChunkJson, sequence: usize, step_s: f64) -> TimedChunk {
    let targets: Arc<[BimanualTarget]> = chunk
        .targets
        .iter()
        .map(|element| {
            element.as_ref().map(|_, p| {
                ArmTarget::new(
                    pose_from_parts(Vector3::from(p.position), quaternion(&p.quaternion_wxyz)),
                    p.jaw,
                )
            })
        })
        .collect();
    let observed_at = Timestamp::from_nanos(chunk.observed_at_ns);
    TimedChunk {
        targets,
        observed_at,
        anchor_measured_at: Bimanual::new(observed_at, observed_at),
        frames_span_s: 0.0,
        policy: PolicyId(1),
        inferred_at: Timestamp::from_nanos(chunk.pushed_at_ns),
        step_s,
        sequence: sequence as u64,
    }
}

#[test]
fn chunk_execution_over_time_matches_python() {
    let vectors = load();
    let mut report = Report::new("execution");
    let (mut with_target, mut without_target) = (0usize, 0usize);
    for case in &vectors.execution {
        let name = case.name.as_str();
        assert_eq!(
            case.expected.len(),
            case.ticks,
            "{name}: one expected value per tick"
        );
        assert!(case.servo_period_ns > 0, "{name}: servo period");
        let mut executor = ChunkExecutor::new(case.mode)
            .unwrap_or_else(|e| panic!("{name}: mode {:?} refused: {e}", case.mode));
        let mut pending = case.chunks.iter().enumerate().peekable();
        let (mut case_with, mut case_without) = (0usize, 0usize);
        for (tick, want) in case.expected.iter().enumerate() {
            let now_ns = case.first_tick_ns + tick as u64 * case.servo_period_ns;
            while let Some((sequence, chunk)) = pending.next_if(|(_, c)| c.push_before_tick <= tick)
            {
                // The schedule must be what it says: pushed before the first tick at or after
                // its push time, and never pushed before it was observed.
                assert_eq!(
                    chunk.push_before_tick, tick,
                    "{name}: chunk {sequence} push order"
                );
                assert!(
                    chunk.observed_at_ns <= chunk.pushed_at_ns && chunk.pushed_at_ns <= now_ns,
                    "{name}: chunk {sequence} pushed too early"
                );
                assert!(
                    tick == 0 || chunk.pushed_at_ns > now_ns - case.servo_period_ns,
                    "{name}: chunk {sequence} pushed too late"
                );
                if let Err(e) = executor.push(timed_chunk(chunk, sequence, case.step_s)) {
                    report.fail(format!(
                        "{name}: chunk {sequence} refused before tick {tick}: {e}"
                    ));
                }
            }
            let got = executor.target_at(Timestamp::from_nanos(now_ns));
            let what = || format!("{name} tick {tick} (t = {now_ns} ns)");
            match (got, want) {
                (None, None) => {
                    report.compared += 1;
                    case_without += 1;
                }
                (Some(got), Some(want)) => {
                    case_with += 1;
                    for arm in ArmId::ALL {
                        let (g, w) = (got.target.get(arm), want.get(arm));
                        let what = || format!("{} {}", what(), arm.key());
                        let p = g.camera_from_tool.translation.vector;
                        report.slice(
                            &|| format!("{} position", what()),
                            p.as_slice(),
                            &w.position,
                        );
                        let m = *g.camera_from_tool.rotation.to_rotation_matrix().matrix();
                        report.matrix(&what, &m, &w.rotation);
                        report.close(&|| format!("{} jaw", what()), g.jaw_rad, w.jaw);
                    }
                }
                (Some(_), None) => {
                    report.compared += 1;
                    report.fail(format!("{}: rust gives a target, python none", what()));
                }
                (None, Some(_)) => {
                    report.compared += 1;
                    report.fail(format!("{}: python gives a target, rust none", what()));
                }
            }
        }
        assert!(
            pending.next().is_none(),
            "{name}: chunks scheduled after the last tick"
        );
        println!(
            "execution {name}: {} chunks, {} ticks ({case_with} with a target, {case_without} without)",
            case.chunks.len(),
            case.ticks
        );
        with_target += case_with;
        without_target += case_without;
    }
    // Enough of each kind that the test cannot pass on an empty or truncated file.
    assert!(
        with_target >= 1000,
        "only {with_target} ticks with a target compared"
    );
    assert!(
        without_target >= 100,
        "only {without_target} ticks without a target compared"
    );
    let modes: Vec<ExecutionMode> = vectors.execution.iter().map(|c| c.mode).collect();
    for k in [0.01, 0.5] {
        assert!(
            modes.contains(&ExecutionMode::TemporalEnsembling { k }),
            "no ensembling scenario with k = {k}"
        );
    }
    for execute_steps in [2, 5] {
        assert!(
            modes.contains(&ExecutionMode::RecedingHorizon { execute_steps }),
            "no receding-horizon scenario with n = {execute_steps}"
        );
    }
    report.finish(vectors.execution.len(), 6);
}
