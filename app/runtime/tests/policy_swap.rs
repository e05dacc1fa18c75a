//! Policies swap without a gap: while a new policy loads (on `srt-policy-load`), the current
//! one keeps answering queries, and its chunks carry its id until the swap; a load that fails
//! leaves the old one serving, with the reason in the status.
//!
//! The policies are fakes behind the backend's `ExpertSource` (chosen by representation), so
//! the test needs neither a simulator nor ONNX Runtime.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::sync::Arc;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use srt_core::backend::{ArmState, BackendError, RobotBackend, RobotCommand, RobotState};
use srt_core::execution::{ExecutionMode, PolicyId, TimedChunk};
use srt_core::frames::{ArmTarget, Bimanual, Pose};
use srt_core::representation::ActionRepresentation;
use srt_core::safety::PolicyInfo;
use srt_core::time::{Clock, MonotonicClock, Timestamp};
use srt_policy::runtime::RuntimeOptions;
use srt_runtime::cameras::Feeds;
use srt_runtime::control::{ControlConfig, ControlHandles, ControlLoop};
use srt_runtime::factory::ExpertSource;
use srt_runtime::inference::{InferenceContext, InferenceThread};
use srt_runtime::messages::{InferenceStatus, PolicySource, QueryPurpose, QueryRequest};
use srt_runtime::policy::{Outcome, Policy, PolicyDescription, PolicyError, QueryInput};

/// How long the slow fakes take to load.
const LOAD_TIME: Duration = Duration::from_millis(300);

/// A robot that stands still (the control loop is built only for its handles).
struct Still;

impl RobotBackend for Still {
    fn name(&self) -> &str {
        "still"
    }
    fn latest_state(&mut self) -> Result<Option<RobotState>, BackendError> {
        Ok(Some(RobotState {
            arms: Bimanual::new(Pose::identity(), Pose::identity())
                .map(|_, p| ArmState::ready(p, 0.3, Timestamp::ZERO)),
            received_at: Timestamp::ZERO,
            operator_present: None,
        }))
    }
    fn send(&mut self, _command: RobotCommand) -> Result<(), BackendError> {
        Ok(())
    }
}

/// A policy that answers every query at once with a one-target chunk carrying its id.
struct Fake {
    description: PolicyDescription,
}

impl Fake {
    fn new(name: &str, id: PolicyId) -> Fake {
        Fake {
            description: PolicyDescription {
                info: PolicyInfo {
                    name: name.to_owned(),
                    id,
                    representation: ActionRepresentation::HybridRelative,
                    cameras: Vec::new(),
                },
                kind: "fake".to_owned(),
                task: "none".to_owned(),
                representation_fixed: true,
                chunk_len: 10,
                fps: 30.0,
                provenance: Vec::new(),
                execution: ExecutionMode::RecedingHorizon { execute_steps: 5 },
            },
        }
    }
}

impl Policy for Fake {
    fn description(&self) -> &PolicyDescription {
        &self.description
    }
    fn query(&mut self, input: &QueryInput<'_>) -> Outcome {
        let target = ArmTarget::new(Pose::identity(), 0.3);
        let now = input.clock.now();
        Outcome::Chunk(
            TimedChunk {
                targets: Arc::from(vec![Bimanual::new(target, target)]),
                observed_at: now,
                anchor_measured_at: Bimanual::new(now, now),
                frames_span_s: 0.0,
                policy: self.description.info.id,
                inferred_at: now,
                step_s: 1.0 / 30.0,
                sequence: input.sequence,
            },
            None,
        )
    }
}

const OLD: PolicyId = PolicyId(0x01d);
const NEW: PolicyId = PolicyId(0x0e3);

/// Camera-centric: `old`, at once. Tool-centric: `new`, after [`LOAD_TIME`]. Hybrid-relative:
/// fails after [`LOAD_TIME`].
struct Experts;

impl ExpertSource for Experts {
    fn label(&self) -> String {
        "fakes".to_owned()
    }
    fn load(&self, representation: ActionRepresentation) -> Result<Box<dyn Policy>, PolicyError> {
        match representation {
            ActionRepresentation::CameraCentric => Ok(Box::new(Fake::new("old", OLD))),
            ActionRepresentation::ToolCentric => {
                std::thread::sleep(LOAD_TIME);
                Ok(Box::new(Fake::new("new", NEW)))
            }
            ActionRepresentation::HybridRelative => {
                std::thread::sleep(LOAD_TIME);
                Err(PolicyError::Expert("the fake graph is corrupt".into()))
            }
        }
    }
}

struct Harness {
    inference: InferenceThread,
    handles: ControlHandles,
    clock: Arc<dyn Clock>,
}

fn harness() -> Harness {
    harness_with(Arc::new(Experts))
}

fn harness_with(expert: Arc<dyn ExpertSource>) -> Harness {
    let (events, _) = mpsc::sync_channel(16);
    let (_control, handles) = ControlLoop::new(
        Box::new(Still),
        ControlConfig {
            realtime: false,
            ..ControlConfig::default()
        },
        events,
    )
    .unwrap();
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let inference = InferenceThread::spawn(InferenceContext {
        control: handles.clone(),
        feeds: Arc::new(Feeds::default()),
        expert: Some(expert),
        seed: 1,
        runtime: RuntimeOptions::default(),
        ddim_steps: 0,
        clock: Arc::clone(&clock),
        max_frame_skew_s: 0.05,
        max_chunk_age_s: 1.0,
    })
    .unwrap();
    Harness {
        inference,
        handles,
        clock,
    }
}

fn source(representation: ActionRepresentation) -> PolicySource {
    PolicySource::Scripted { representation }
}

impl Harness {
    /// Asks one query and waits (up to 50 ms) for its chunk: the policy id it carries.
    fn query(&self) -> Option<PolicyId> {
        self.handles.queries.put(QueryRequest {
            requested_at: self.clock.now(),
            running_time_s: 0.0,
            purpose: QueryPurpose::Preview,
            restart: false,
        });
        let asked = Instant::now();
        while asked.elapsed() < Duration::from_millis(50) {
            if let Some(chunk) = self.handles.chunks.take() {
                return Some(chunk.policy);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        None
    }

    fn wait_for(&self, what: &str, done: impl Fn(&InferenceStatus) -> bool) -> InferenceStatus {
        let start = Instant::now();
        loop {
            let s = self.inference.status();
            if done(&s) {
                return s;
            }
            assert!(start.elapsed() < Duration::from_secs(5), "{what}: {s:?}");
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    fn load_old(&self) {
        self.inference
            .load(source(ActionRepresentation::CameraCentric));
        self.wait_for("the old policy loads", |s| {
            s.loaded.as_ref().map(|d| d.info.id) == Some(OLD)
        });
        assert_eq!(self.query(), Some(OLD));
    }
}

/// Queries every few ms from `start` until `until` holds (or 5 s): each answer's policy and
/// when it came, and the longest wait between answers.
fn query_through(h: &Harness, until: impl Fn(&InferenceStatus) -> bool) -> (Vec<PolicyId>, f64) {
    let start = Instant::now();
    let mut answers = Vec::new();
    let mut last_answer = Instant::now();
    let mut longest_gap_s: f64 = 0.0;
    // A few answers after the status says done, to see the swap in the chunks.
    let mut after = 0;
    while after < 5 && start.elapsed() < Duration::from_secs(5) {
        if let Some(id) = h.query() {
            longest_gap_s = longest_gap_s.max(last_answer.elapsed().as_secs_f64());
            last_answer = Instant::now();
            answers.push(id);
        }
        if until(&h.inference.status()) {
            after += 1;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    (answers, longest_gap_s)
}

#[test]
fn the_old_policy_answers_while_the_new_one_loads_then_the_new_one_does() {
    let h = harness();
    h.load_old();
    let asked = Instant::now();
    h.inference.load(source(ActionRepresentation::ToolCentric));
    assert!(h.inference.status().loading.is_some(), "says it is loading");
    let (answers, longest_gap_s) =
        query_through(&h, |s| s.loaded.as_ref().map(|d| d.info.id) == Some(NEW));
    let load_s = asked.elapsed().as_secs_f64();
    assert!(load_s >= LOAD_TIME.as_secs_f64(), "{load_s}");
    // Old ones, then new ones, nothing else, and the old one answered through the load.
    let first_new = answers.iter().position(|id| *id == NEW).expect("a swap");
    assert!(
        answers[..first_new].iter().all(|id| *id == OLD),
        "{answers:?}"
    );
    assert!(
        answers[first_new..].iter().all(|id| *id == NEW),
        "{answers:?}"
    );
    // ~300 ms of loading at one query every ~6 ms: dozens of old answers.
    assert!(
        first_new >= 20,
        "only {first_new} old answers during a {load_s:.2} s load"
    );
    assert!(
        longest_gap_s < 0.1,
        "no answer for {longest_gap_s:.3} s: a gap in serving"
    );
    let s = h.inference.status();
    assert_eq!(s.loading, None);
    assert_eq!(s.rejected, None);
    assert_eq!(
        s.loaded_source,
        Some(source(ActionRepresentation::ToolCentric))
    );
}

#[test]
fn a_failed_load_leaves_the_old_policy_serving_and_says_why() {
    let h = harness();
    h.load_old();
    h.inference
        .load(source(ActionRepresentation::HybridRelative));
    let (answers, longest_gap_s) = query_through(&h, |s| s.rejected.is_some());
    assert!(!answers.is_empty());
    assert!(answers.iter().all(|id| *id == OLD), "{answers:?}");
    assert!(longest_gap_s < 0.1, "no answer for {longest_gap_s:.3} s");
    let s = h.inference.status();
    let (rejected, reason) = s.rejected.clone().expect("the failure is reported");
    assert_eq!(rejected, source(ActionRepresentation::HybridRelative));
    assert!(reason.contains("the fake graph is corrupt"), "{reason}");
    assert_eq!(s.loading, None, "no longer loading");
    assert_eq!(s.loaded.as_ref().map(|d| d.info.id), Some(OLD));
    assert_eq!(
        s.loaded_source,
        Some(source(ActionRepresentation::CameraCentric))
    );
    // The old one still answers afterwards.
    assert_eq!(h.query(), Some(OLD));
}

#[test]
fn a_newer_load_asked_during_a_load_wins_and_the_status_follows_it() {
    let h = harness();
    h.load_old();
    h.inference
        .load(source(ActionRepresentation::HybridRelative));
    std::thread::sleep(Duration::from_millis(50));
    h.inference.load(source(ActionRepresentation::ToolCentric));
    let s = h.wait_for("the newest load lands", |s| {
        s.loaded.as_ref().map(|d| d.info.id) == Some(NEW)
    });
    assert_eq!(s.loading, None);
    assert_eq!(h.query(), Some(NEW));
}

#[test]
fn an_unload_during_a_load_drops_its_result() {
    let h = harness();
    h.load_old();
    h.inference.load(source(ActionRepresentation::ToolCentric));
    std::thread::sleep(Duration::from_millis(50));
    h.inference.unload();
    std::thread::sleep(LOAD_TIME * 2);
    let s = h.inference.status();
    assert_eq!(s.loaded, None, "{s:?}");
    assert_eq!(s.loading, None, "{s:?}");
    assert_eq!(h.query(), None);
}

#[test]
fn a_load_superseded_while_it_ran_is_never_swapped_in() {
    let h = harness();
    h.load_old();
    // `new` would load in 300 ms, but the operator picks another (which then fails) first.
    h.inference.load(source(ActionRepresentation::ToolCentric));
    std::thread::sleep(Duration::from_millis(50));
    h.inference
        .load(source(ActionRepresentation::HybridRelative));
    let (answers, _) = query_through(&h, |s| s.rejected.is_some());
    assert!(answers.iter().all(|id| *id == OLD), "{answers:?}");
    let s = h.inference.status();
    assert_eq!(s.loaded.as_ref().map(|d| d.info.id), Some(OLD), "{s:?}");
    assert_eq!(
        s.rejected.as_ref().map(|(source, _)| source.clone()),
        Some(source(ActionRepresentation::HybridRelative))
    );
    assert_eq!(s.loading, None);
}

#[test]
fn a_load_after_an_unload_does_not_bring_the_unloaded_one_back() {
    let h = harness();
    h.load_old();
    h.inference.load(source(ActionRepresentation::ToolCentric));
    std::thread::sleep(Duration::from_millis(50));
    h.inference.unload();
    std::thread::sleep(Duration::from_millis(20));
    h.inference
        .load(source(ActionRepresentation::HybridRelative));
    let s = h.wait_for("the last load fails", |s| s.rejected.is_some());
    assert_eq!(s.loaded, None, "the unloaded load came back: {s:?}");
    assert_eq!(s.loaded_source, None, "{s:?}");
    assert_eq!(h.query(), None);
}

/// An expert whose load panics.
struct Panicking;

impl ExpertSource for Panicking {
    fn label(&self) -> String {
        "panics".to_owned()
    }
    fn load(&self, _: ActionRepresentation) -> Result<Box<dyn Policy>, PolicyError> {
        panic!("Failed to initialize ORT API");
    }
}

#[test]
fn a_loader_that_panics_is_a_failed_load_not_a_load_forever() {
    let h = harness_with(Arc::new(Panicking));
    h.inference.load(source(ActionRepresentation::ToolCentric));
    let s = h.wait_for("the crash is reported", |s| s.rejected.is_some());
    let (_, reason) = s.rejected.clone().unwrap();
    assert!(
        reason.contains("the policy loader crashed: Failed to initialize ORT API"),
        "{reason}"
    );
    assert_eq!(s.loading, None);
    assert_eq!(s.loaded, None);
}
