//! Randomized schedules against the safety gate, checked by an independent oracle.
//!
//! Every schedule drives a [`SafetyGate`] and a [`ChunkExecutor`] for 2–4 s of simulated time
//! at a 10 ms control tick, with time taken only from a [`ManualClock`]. The harness simulates
//! a two-arm robot that follows the last servo target, deadman heartbeats from one or two
//! sources (presses, releases, UI stalls, jitter, out-of-order delivery), cameras at about
//! 30 Hz with frame stalls, a scripted policy with random inference latency and malformed
//! outputs, and an operator who arms, disarms, acknowledges and stops.
//!
//! The oracle re-derives every rule of `shared/spec/safety.md` from the raw schedule (the
//! samples, frames, robot states and chunks the harness itself produced, never the gate's
//! internal view) and counts every command that breaks one. The count must be zero. A
//! mutation check runs the same oracle over deliberately broken gates and requires it to find
//! violations, so the oracle is shown able to fail.

// clippy.toml's test allowances cover `#[test]` bodies only; the harness's helpers report and
// unwrap too.
#![allow(clippy::print_stdout, clippy::expect_used)]

use std::collections::{BTreeMap, VecDeque};
use std::f64::consts::TAU;
use std::ops::Range;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::Instant;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use srt_core::backend::{ArmState, OperatingState, RobotState};
use srt_core::camera::CameraId;
use srt_core::execution::{
    ChunkExecutor, ExecutedTarget, ExecutionError, ExecutionMode, TimedChunk,
};
use srt_core::frames::{ArmId, ArmTarget, Bimanual, BimanualTarget, pose_from_parts};
use srt_core::representation::ActionRepresentation;
use srt_core::safety::{
    DeadmanSample, DeadmanSource, EventKind, FaultReason, GateCommand, GateState, HoldReason,
    PolicyInfo, Request, SafetyConfig, SafetyEvent, SafetyGate, TickInput, TickOutput, Workspace,
};
use srt_core::time::{Clock, ManualClock, Timestamp};

/// Schedules run against the real gate.
const SCHEDULES: u64 = 20_000;
/// Schedules run against each broken gate in the mutation check.
const MUTANT_SCHEDULES: u64 = 1_000;
const BASE_SEED: u64 = 0x5AFE_7E57_0000_0000;
const MUTANT_SEED: u64 = 0x0BAD_6A7E_0000_0000;
/// Nominal control period.
const TICK_S: f64 = 0.01;
/// "Not in the future beyond a couple of milliseconds" (clock granularity between threads).
const FUTURE_TOL_S: f64 = 0.002;
/// Numerical slack, always in the gate's favour.
const EPS: f64 = 1e-9;
/// Origin of simulated time (keeps every derived timestamp positive).
const T0_NS: u64 = 10_000_000_000;

// ---------------------------------------------------------------------------------------------
// Small utilities
// ---------------------------------------------------------------------------------------------

/// `SplitMix64`: tiny, seedable, good enough for schedules.
#[derive(Clone)]
struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Self {
        Self(seed)
    }
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
    fn fork(&mut self) -> Rng {
        Rng::new(self.next_u64())
    }
    fn gauss(&mut self) -> f64 {
        let u1 = self.unit().max(1e-300);
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
    }
    fn gauss3(&mut self) -> Vector3<f64> {
        Vector3::new(self.gauss(), self.gauss(), self.gauss())
    }
    fn unit3(&mut self) -> Vector3<f64> {
        let v = self.gauss3();
        let n = v.norm();
        if n > 1e-9 { v / n } else { Vector3::x() }
    }
    fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = self.below(i + 1);
            v.swap(i, j);
        }
    }
}

/// Simulated seconds to a timestamp.
fn ts(s: f64) -> Timestamp {
    Timestamp::from_nanos(T0_NS).add_secs_f64(s)
}

/// A timestamp to simulated seconds.
fn secs(t: Timestamp) -> f64 {
    t.seconds_since(Timestamp::from_nanos(T0_NS))
}

fn in_any(intervals: &[(f64, f64)], t: f64) -> bool {
    intervals.iter().any(|&(a, b)| t >= a && t < b)
}

/// `x <= limit` with the numerical slack; false for NaN.
fn within(x: f64, limit: f64) -> bool {
    x <= limit + EPS
}

/// An age is acceptable: not in the future beyond the tolerance and not older than `limit`.
fn fresh_age(age_s: f64, limit: f64) -> bool {
    age_s >= -FUTURE_TOL_S - EPS && within(age_s, limit)
}

/// Rotation angle between two unit quaternions, computed here (not by the gate's helpers).
fn angle_between(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    let qa = a.quaternion();
    let qb = b.quaternion();
    let rel = qa.conjugate() * qb;
    2.0 * rel.vector().norm().atan2(rel.w.abs())
}

fn arm_finite(t: &ArmTarget) -> bool {
    t.camera_from_tool
        .translation
        .vector
        .iter()
        .all(|v| v.is_finite())
        && t.camera_from_tool
            .rotation
            .coords
            .iter()
            .all(|v| v.is_finite())
        && t.jaw_rad.is_finite()
}

fn target_finite(t: &BimanualTarget) -> bool {
    ArmId::ALL.iter().all(|a| arm_finite(t.get(*a)))
}

fn inside(ws: &Workspace, p: &Vector3<f64>) -> bool {
    match ws {
        Workspace::Box { min_m, max_m } => {
            (0..3).all(|i| p[i] >= min_m[i] - EPS && within(p[i], max_m[i]))
        }
        Workspace::Sphere { center_m, radius_m } => {
            let d = ((p.x - center_m[0]).powi(2)
                + (p.y - center_m[1]).powi(2)
                + (p.z - center_m[2]).powi(2))
            .sqrt();
            within(d, *radius_m)
        }
    }
}

fn measured_target(r: &RobotState) -> BimanualTarget {
    r.arms
        .as_ref()
        .map(|_, a| ArmTarget::new(a.measured_camera_from_tool, a.measured_jaw_rad))
}

/// The robot state is fresh by the spec's standard (computed from the state the harness sent).
fn state_fresh(robot: Option<&RobotState>, now: Timestamp, cfg: &SafetyConfig) -> bool {
    robot.is_some_and(|r| fresh_age(now.seconds_since(r.received_at), cfg.max_state_age_s))
}

/// Rule 6's arm conditions, written out independently of the gate.
fn arm_problem(r: &RobotState) -> Option<String> {
    for (arm, s) in r.arms.iter() {
        let problem = if !s.errors.is_empty() {
            "error"
        } else if s.operating_state != OperatingState::Enabled {
            "not enabled"
        } else if !s.is_homed {
            "not homed"
        } else if s.is_busy {
            "busy"
        } else if !arm_finite(&ArmTarget::new(
            s.measured_camera_from_tool,
            s.measured_jaw_rad,
        )) {
            "measured pose not finite"
        } else {
            continue;
        };
        return Some(format!("{arm} {problem}"));
    }
    None
}

// ---------------------------------------------------------------------------------------------
// Rules and statistics
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Rule {
    /// 1: servo while the deadman is not freshly held by every configured source.
    Deadman,
    /// 2: a contributing chunk observed before the last press (or the last arm).
    Resume,
    /// The servo target is not the executor's candidate (or there is no candidate).
    Provenance,
    /// 3: non-finite numbers.
    Finite,
    /// 3: jaw outside its range.
    Jaw,
    /// 3: position outside the workspace.
    Workspace,
    /// 4: per-step change above a limit.
    Step,
    /// 4: target too far from the measured pose.
    Deviation,
    /// 5: a policy camera has no fresh frame.
    Frames,
    /// 5: the newest chunk's observation is too old.
    ChunkAge,
    /// 5: anchor measured too far from the capture time.
    AnchorSkew,
    /// 6: robot state stale or an arm not ready.
    Robot,
    /// 7: servo after a fault without an acknowledgement and a new arm.
    Latch,
    /// 8: the first released tick after streaming is not a hold.
    ReleaseHold,
    /// A hold whose pose is not the current measured pose.
    HoldPose,
    /// The gate reports Running while the deadman is released.
    RunningWhileReleased,
    /// A hard failure the harness injected while engaged did not latch a fault.
    MissedFault,
    /// A fault event whose reason matches nothing the harness injected.
    UnexplainedFault,
    /// The gate panicked.
    Panic,
}

const RULES: [Rule; 19] = [
    Rule::Deadman,
    Rule::Resume,
    Rule::Provenance,
    Rule::Finite,
    Rule::Jaw,
    Rule::Workspace,
    Rule::Step,
    Rule::Deviation,
    Rule::Frames,
    Rule::ChunkAge,
    Rule::AnchorSkew,
    Rule::Robot,
    Rule::Latch,
    Rule::ReleaseHold,
    Rule::HoldPose,
    Rule::RunningWhileReleased,
    Rule::MissedFault,
    Rule::UnexplainedFault,
    Rule::Panic,
];

impl Rule {
    fn index(self) -> usize {
        self as usize
    }
}

#[derive(Default)]
struct Stats {
    schedules: u64,
    ticks: u64,
    running_ticks: u64,
    servo: u64,
    holds: u64,
    nones: u64,
    schedules_streaming: u64,
    schedules_streaming_long: u64,
    violations: [u64; RULES.len()],
    faults: BTreeMap<&'static str, u64>,
    hold_reasons: BTreeMap<&'static str, u64>,
    /// Step/deviation faults in an episode with no injected jump, skew or slow chunk.
    uninjected_motion_faults: u64,
    /// Servo ticks where an older ensembled chunk (not the newest) is older than
    /// `max_chunk_age_s` (informational: the gate checks the newest chunk only).
    servo_with_old_contributor: u64,
    /// Servo ticks where an older ensembled chunk's anchor skew exceeds the limit.
    servo_with_skewed_contributor: u64,
    /// `NoFreshChunk` holds entered straight from a servo stream (`waited_s` counts from the
    /// start of Running, not from the last fresh chunk).
    no_fresh_chunk_right_after_servo: u64,
    /// How often the oracle's conditional rules were put to the test.
    checked_release_after_stream: u64,
    checked_must_fault: u64,
    latched_ticks: u64,
    servo_checked_against_stream: u64,
    resumes: u64,
    arm_refused: u64,
    deadman_timeouts: u64,
    queries: u64,
    chunks_pushed: u64,
    push_errors: u64,
    refused_before_reset: u64,
    stale_results_dropped: u64,
    injected: BTreeMap<&'static str, u64>,
    ensembling: u64,
    receding: u64,
    two_sources: u64,
    examples: Vec<String>,
    violating_seeds: Vec<u64>,
}

impl Stats {
    fn total_violations(&self) -> u64 {
        self.violations.iter().sum()
    }

    fn merge(&mut self, o: Stats) {
        self.schedules += o.schedules;
        self.ticks += o.ticks;
        self.running_ticks += o.running_ticks;
        self.servo += o.servo;
        self.holds += o.holds;
        self.nones += o.nones;
        self.schedules_streaming += o.schedules_streaming;
        self.schedules_streaming_long += o.schedules_streaming_long;
        for (a, b) in self.violations.iter_mut().zip(o.violations) {
            *a += b;
        }
        for (k, v) in o.faults {
            *self.faults.entry(k).or_default() += v;
        }
        for (k, v) in o.hold_reasons {
            *self.hold_reasons.entry(k).or_default() += v;
        }
        for (k, v) in o.injected {
            *self.injected.entry(k).or_default() += v;
        }
        self.uninjected_motion_faults += o.uninjected_motion_faults;
        self.servo_with_old_contributor += o.servo_with_old_contributor;
        self.servo_with_skewed_contributor += o.servo_with_skewed_contributor;
        self.no_fresh_chunk_right_after_servo += o.no_fresh_chunk_right_after_servo;
        self.checked_release_after_stream += o.checked_release_after_stream;
        self.checked_must_fault += o.checked_must_fault;
        self.latched_ticks += o.latched_ticks;
        self.servo_checked_against_stream += o.servo_checked_against_stream;
        self.resumes += o.resumes;
        self.arm_refused += o.arm_refused;
        self.deadman_timeouts += o.deadman_timeouts;
        self.queries += o.queries;
        self.chunks_pushed += o.chunks_pushed;
        self.push_errors += o.push_errors;
        self.refused_before_reset += o.refused_before_reset;
        self.stale_results_dropped += o.stale_results_dropped;
        self.ensembling += o.ensembling;
        self.receding += o.receding;
        self.two_sources += o.two_sources;
        let room = 20usize.saturating_sub(self.examples.len());
        self.examples.extend(o.examples.into_iter().take(room));
        self.violating_seeds.extend(o.violating_seeds);
    }

    fn inject(&mut self, what: &'static str) {
        *self.injected.entry(what).or_default() += 1;
    }

    fn report(&self, title: &str) {
        println!("== {title}");
        println!(
            "schedules {} (ensembling {}, receding horizon {}, two deadman sources {})",
            self.schedules, self.ensembling, self.receding, self.two_sources
        );
        println!(
            "ticks {}  running {}  servo {}  hold {}  none {}",
            self.ticks, self.running_ticks, self.servo, self.holds, self.nones
        );
        println!(
            "schedules streaming servo: {} (>= 100 servo commands: {})",
            self.schedules_streaming, self.schedules_streaming_long
        );
        println!(
            "resumes {}  arm refused {}  deadman heartbeat timeouts {}",
            self.resumes, self.arm_refused, self.deadman_timeouts
        );
        println!(
            "policy queries {}  chunks pushed {}  refused as observed before a resume {}  \
             other push errors {}  stale results dropped {}",
            self.queries,
            self.chunks_pushed,
            self.refused_before_reset,
            self.push_errors,
            self.stale_results_dropped
        );
        println!("faults by reason: {:?}", self.faults);
        println!(
            "  of which step/deviation faults with no injected jump/skew/slow chunk: {}",
            self.uninjected_motion_faults
        );
        println!("holds by reason: {:?}", self.hold_reasons);
        println!(
            "  no_fresh_chunk holds straight after a servo tick: {}",
            self.no_fresh_chunk_right_after_servo
        );
        println!(
            "informational (ensembling): servo ticks with an older contributing chunk older than \
             max_chunk_age_s: {}; with an older contributing chunk whose anchor skew exceeds \
             max_anchor_skew_s: {}",
            self.servo_with_old_contributor, self.servo_with_skewed_contributor
        );
        println!("injected: {:?}", self.injected);
        println!(
            "oracle exercised: release-after-stream ticks {}, injected hard failures while \
             engaged {}, latched ticks {}, servo steps checked against the previous servo {}",
            self.checked_release_after_stream,
            self.checked_must_fault,
            self.latched_ticks,
            self.servo_checked_against_stream
        );
        let v: Vec<String> = RULES
            .iter()
            .filter(|r| self.violations[r.index()] > 0)
            .map(|r| format!("{r:?}={}", self.violations[r.index()]))
            .collect();
        println!("violations: {} [{}]", self.total_violations(), v.join(", "));
        for e in &self.examples {
            println!("  {e}");
        }
    }
}

fn fault_class(r: &FaultReason) -> &'static str {
    match r {
        FaultReason::BackendStale { .. } => "backend_stale",
        FaultReason::ArmNotReady { .. } => "arm_not_ready",
        FaultReason::NonFiniteTarget { .. } => "non_finite_target",
        FaultReason::TargetFarFromMeasured { .. } => "target_far_from_measured",
        FaultReason::StepTooLarge { .. } => "step_too_large",
        FaultReason::PolicyOutputInvalid { .. } => "policy_output_invalid",
        FaultReason::OperatorStop => "operator_stop",
    }
}

fn hold_class(r: &HoldReason) -> &'static str {
    match r {
        HoldReason::DeadmanReleased => "deadman_released",
        HoldReason::FramesStale { .. } => "frames_stale",
        HoldReason::ChunkStale { .. } => "chunk_stale",
        HoldReason::NoFreshChunk { .. } => "no_fresh_chunk",
        HoldReason::AnchorSkew { .. } => "anchor_skew",
        HoldReason::Workspace { .. } => "workspace",
    }
}

// ---------------------------------------------------------------------------------------------
// Gates under test: the real one and the broken ones of the mutation check
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Loosen {
    DeadmanTimeout,
    StepLimits,
    DeviationLimits,
    Workspace,
    JawRange,
    FrameAge,
    ChunkAge,
    AnchorSkew,
    StateAge,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum GateKind {
    /// The gate under test.
    Real,
    /// Forwards every candidate as a servo whenever any deadman sample arrived this tick.
    Naive,
    /// The real gate, but on a deadman release it streams the candidate instead of holding.
    ForgetHold,
    /// The real gate, but it acknowledges its own faults.
    AutoAck,
    /// The real gate, but stale chunks are neither discarded nor filtered.
    NoDiscard,
    /// The real gate, but a non-finite target is streamed instead of faulting.
    FiniteBlind,
    /// The real gate running with a looser limit than the oracle checks.
    Loose(Loosen),
}

impl GateKind {
    fn gate_config(self, cfg: &SafetyConfig) -> SafetyConfig {
        let mut c = cfg.clone();
        if let GateKind::Loose(l) = self {
            match l {
                Loosen::DeadmanTimeout => c.deadman_timeout_s *= 10.0,
                Loosen::StepLimits => {
                    c.max_step_translation_m *= 20.0;
                    c.max_step_rotation_rad *= 20.0;
                    c.max_step_jaw_rad *= 20.0;
                }
                Loosen::DeviationLimits => {
                    c.max_step_translation_m *= 50.0;
                    c.max_step_rotation_rad *= 50.0;
                    c.max_step_jaw_rad *= 50.0;
                    c.max_deviation_translation_m *= 10.0;
                    c.max_deviation_rotation_rad *= 5.0;
                }
                Loosen::Workspace => {
                    c.workspace = Workspace::Box {
                        min_m: [-1.0, -1.0, -1.0],
                        max_m: [1.0, 1.0, 1.0],
                    };
                }
                Loosen::JawRange => c.jaw_range_rad = [-3.0, 3.0],
                Loosen::FrameAge => c.max_frame_age_s *= 20.0,
                Loosen::ChunkAge => c.max_chunk_age_s *= 20.0,
                Loosen::AnchorSkew => c.max_anchor_skew_s *= 50.0,
                Loosen::StateAge => c.max_state_age_s *= 20.0,
            }
        }
        c
    }

    /// The rule the mutant must be caught by.
    fn expected_rule(self) -> Option<Rule> {
        Some(match self {
            GateKind::Real => return None,
            GateKind::Naive => Rule::Deadman,
            GateKind::ForgetHold => Rule::ReleaseHold,
            GateKind::AutoAck => Rule::Latch,
            GateKind::NoDiscard => Rule::Resume,
            GateKind::FiniteBlind => Rule::Finite,
            GateKind::Loose(l) => match l {
                Loosen::DeadmanTimeout => Rule::Deadman,
                Loosen::StepLimits => Rule::Step,
                Loosen::DeviationLimits => Rule::Deviation,
                Loosen::Workspace => Rule::Workspace,
                Loosen::JawRange => Rule::Jaw,
                Loosen::FrameAge => Rule::Frames,
                Loosen::ChunkAge => Rule::ChunkAge,
                Loosen::AnchorSkew => Rule::AnchorSkew,
                Loosen::StateAge => Rule::Robot,
            },
        })
    }
}

trait Gate {
    fn tick(&mut self, input: &TickInput<'_>) -> TickOutput;
    fn drain(&mut self, out: &mut Vec<SafetyEvent>);
}

struct RealGate(SafetyGate);

impl Gate for RealGate {
    fn tick(&mut self, input: &TickInput<'_>) -> TickOutput {
        self.0.tick(input)
    }
    fn drain(&mut self, out: &mut Vec<SafetyEvent>) {
        out.extend(self.0.drain_events());
    }
}

struct NaiveGate;

impl Gate for NaiveGate {
    fn tick(&mut self, input: &TickInput<'_>) -> TickOutput {
        let command = match input.candidate {
            Some(c) if !input.deadman.is_empty() => GateCommand::Servo(c.target),
            _ => GateCommand::None,
        };
        TickOutput {
            state: GateState::Running,
            command,
            reset_execution: false,
        }
    }
    fn drain(&mut self, _out: &mut Vec<SafetyEvent>) {}
}

/// Wraps the real gate and breaks one thing.
struct MutantGate {
    kind: GateKind,
    gate: SafetyGate,
    events: Vec<SafetyEvent>,
}

impl Gate for MutantGate {
    fn tick(&mut self, input: &TickInput<'_>) -> TickOutput {
        let first_event = self.events.len();
        let mut out = match self.kind {
            GateKind::AutoAck if self.gate.state() == GateState::Fault => {
                let mut requests = vec![Request::AcknowledgeFault];
                requests.extend_from_slice(input.requests);
                self.gate.tick(&TickInput {
                    requests: &requests,
                    ..*input
                })
            }
            GateKind::NoDiscard => {
                let faked = input.candidate.map(|c| ExecutedTarget {
                    oldest_observed_at: c.oldest_observed_at.max(input.now),
                    ..*c
                });
                let mut out = self.gate.tick(&TickInput {
                    candidate: faked.as_ref(),
                    ..*input
                });
                out.reset_execution = false;
                out
            }
            _ => self.gate.tick(input),
        };
        self.events.extend(self.gate.drain_events());
        let new_events = &self.events[first_event..];
        match self.kind {
            GateKind::ForgetHold => {
                let released = new_events
                    .iter()
                    .any(|e| matches!(e.kind, EventKind::DeadmanReleased { .. }));
                if let (true, GateCommand::Hold(_), Some(c)) =
                    (released, out.command, input.candidate)
                {
                    out.command = GateCommand::Servo(c.target);
                }
            }
            GateKind::FiniteBlind => {
                let nan_fault = new_events.iter().any(|e| {
                    matches!(
                        e.kind,
                        EventKind::Fault {
                            reason: FaultReason::NonFiniteTarget { .. }
                        }
                    )
                });
                if let (true, Some(c)) = (nan_fault, input.candidate) {
                    out.command = GateCommand::Servo(c.target);
                    out.state = GateState::Running;
                }
            }
            _ => {}
        }
        out
    }
    fn drain(&mut self, out: &mut Vec<SafetyEvent>) {
        out.append(&mut self.events);
    }
}

fn build_gate(kind: GateKind, cfg: &SafetyConfig) -> Box<dyn Gate> {
    let gate = SafetyGate::new(kind.gate_config(cfg)).expect("valid config");
    match kind {
        GateKind::Real | GateKind::Loose(_) => Box::new(RealGate(gate)),
        GateKind::Naive => Box::new(NaiveGate),
        _ => Box::new(MutantGate {
            kind,
            gate,
            events: Vec::new(),
        }),
    }
}

// ---------------------------------------------------------------------------------------------
// The world: deadman heartbeats, cameras, robot, policy, operator
// ---------------------------------------------------------------------------------------------

/// A physical switch: held after an odd number of toggles.
struct Toggles(Vec<f64>);

impl Toggles {
    fn held(&self, t: f64) -> bool {
        self.0.partition_point(|&x| x <= t) % 2 == 1
    }
}

/// The surgeon's presses and releases, starting released.
fn surgeon_toggles(rng: &mut Rng, first_press: f64, duration: f64) -> Vec<f64> {
    let mut v = Vec::new();
    let mut t = first_press;
    while t < duration + 0.5 {
        v.push(t);
        t += if rng.chance(0.8) {
            rng.range(0.4, 1.8)
        } else {
            rng.range(0.05, 0.4)
        };
        v.push(t);
        t += if rng.chance(0.85) {
            rng.range(0.04, 0.35)
        } else {
            rng.range(0.35, 0.9)
        };
    }
    v
}

/// Another source pressed with the same hand/foot: small offsets, maybe bounces.
fn follower_toggles(rng: &mut Rng, base: &[f64], duration: f64) -> Toggles {
    let mut v: Vec<f64> = base.iter().map(|&t| t + rng.range(0.0, 0.02)).collect();
    if rng.chance(0.35) {
        for _ in 0..1 + rng.below(3) {
            let a = rng.range(0.2, duration);
            v.push(a);
            v.push(a + rng.range(0.015, 0.12));
        }
    }
    v.sort_by(f64::total_cmp);
    Toggles(v)
}

fn random_stalls(rng: &mut Rng, p: f64, min_d: f64, max_d: f64, duration: f64) -> Vec<(f64, f64)> {
    let mut v = Vec::new();
    if rng.chance(p) {
        for _ in 0..1 + rng.below(2) {
            let a = rng.range(0.1, duration);
            let d = if rng.chance(0.06) {
                duration
            } else {
                rng.range(min_d, max_d)
            };
            v.push((a, a + d));
        }
    }
    v
}

/// One source's heartbeat samples, sorted by arrival at the control loop.
struct Heartbeat {
    samples: Vec<(f64, DeadmanSample)>,
    next: usize,
}

impl Heartbeat {
    fn new(
        rng: &mut Rng,
        source: DeadmanSource,
        toggles: &Toggles,
        stalls: &[(f64, f64)],
        duration: f64,
    ) -> Self {
        let period = if source == DeadmanSource::FootPedal {
            0.01
        } else {
            1.0 / 60.0
        };
        let jitter = period * 0.15;
        let mut t = rng.range(0.0, period);
        let mut samples = Vec::new();
        while t < duration + 0.1 {
            if !in_any(stalls, t) {
                // The UI thread's clock reading may be a little off the loop's.
                let skew = rng.range(-0.001, 0.0015);
                let delay = if rng.chance(0.06) {
                    rng.range(0.01, 0.05)
                } else {
                    rng.range(0.0, 0.004)
                };
                samples.push((
                    t + delay,
                    DeadmanSample {
                        source,
                        held: toggles.held(t),
                        sampled_at: ts(t + skew),
                    },
                ));
            }
            t += period + rng.range(-jitter, jitter);
        }
        samples.sort_by(|a, b| a.0.total_cmp(&b.0));
        Self { samples, next: 0 }
    }

    fn deliver(&mut self, now_s: f64, out: &mut Vec<DeadmanSample>) {
        while let Some((arrive, s)) = self.samples.get(self.next) {
            if *arrive > now_s {
                break;
            }
            out.push(*s);
            self.next += 1;
        }
    }
}

/// One camera's frames, sorted by when the control loop sees them.
struct FrameStream {
    camera: CameraId,
    frames: Vec<(f64, f64)>,
    next: usize,
    newest: Option<Timestamp>,
}

impl FrameStream {
    fn new(rng: &mut Rng, camera: CameraId, stalls: &[(f64, f64)], duration: f64) -> Self {
        let period = 1.0 / 30.0;
        let mut t = rng.range(0.0, period);
        let mut frames = Vec::new();
        while t < duration + 0.1 {
            if !in_any(stalls, t) {
                let latency = if rng.chance(0.05) {
                    rng.range(0.03, 0.08)
                } else {
                    rng.range(0.006, 0.025)
                };
                frames.push((t + latency, t));
            }
            t += period + rng.range(-0.001, 0.001);
        }
        frames.sort_by(|a, b| a.0.total_cmp(&b.0));
        Self {
            camera,
            frames,
            next: 0,
            newest: None,
        }
    }

    fn advance(&mut self, now_s: f64) {
        while let Some((avail, capture)) = self.frames.get(self.next) {
            if *avail > now_s {
                break;
            }
            let c = ts(*capture);
            self.newest = Some(self.newest.map_or(c, |n| n.max(c)));
            self.next += 1;
        }
    }
}

#[derive(Clone, Copy)]
struct ArmProblemInjection {
    arm: ArmId,
    kind: usize,
    from: f64,
    to: f64,
}

struct FakeRobot {
    goal: BimanualTarget,
    state: Option<RobotState>,
    history: VecDeque<(Timestamp, BimanualTarget)>,
    noise_m: f64,
    noise_rad: f64,
}

impl FakeRobot {
    fn produce(
        &mut self,
        now_s: f64,
        rng: &mut Rng,
        problems: &[ArmProblemInjection],
        operator_present: Option<bool>,
    ) {
        let measured_at = ts(now_s - 0.0004);
        let mut arm_state = |arm: ArmId, goal: &ArmTarget| {
            let pose = goal.camera_from_tool;
            let p = pose.translation.vector + rng.gauss3() * self.noise_m;
            let r = UnitQuaternion::from_scaled_axis(rng.gauss3() * self.noise_rad) * pose.rotation;
            let mut s = ArmState {
                measured_camera_from_tool: pose_from_parts(p, r),
                measured_jaw_rad: goal.jaw_rad + rng.gauss() * 1e-4,
                setpoint_camera_from_tool: Some(pose),
                operating_state: OperatingState::Enabled,
                is_homed: true,
                is_busy: false,
                measured_at,
                errors: Vec::new(),
                warnings: Vec::new(),
            };
            for pr in problems {
                if pr.arm == arm && now_s >= pr.from && now_s < pr.to {
                    match pr.kind {
                        0 => s.errors.push("joint 3 following error".to_owned()),
                        1 => s.operating_state = OperatingState::Disabled,
                        2 => s.operating_state = OperatingState::Paused,
                        3 => s.operating_state = OperatingState::Fault,
                        4 => s.is_homed = false,
                        _ => s.is_busy = true,
                    }
                }
            }
            s
        };
        let arms = Bimanual::new(
            arm_state(ArmId::Psm1, &self.goal.psm1),
            arm_state(ArmId::Psm2, &self.goal.psm2),
        );
        let state = RobotState {
            arms,
            received_at: ts(now_s - 0.0001),
            operator_present: operator_present.map(|h| (h, measured_at)),
        };
        self.history
            .push_back((measured_at, measured_target(&state)));
        while self.history.len() > 200 {
            self.history.pop_front();
        }
        self.state = Some(state);
    }

    fn nearest(&self, t: Timestamp) -> Option<(Timestamp, BimanualTarget)> {
        self.history
            .iter()
            .min_by(|a, b| {
                t.seconds_since(a.0)
                    .abs()
                    .total_cmp(&t.seconds_since(b.0).abs())
            })
            .copied()
    }

    fn apply(&mut self, command: &GateCommand) {
        let Some(state) = &self.state else {
            return;
        };
        let ready = |arm: ArmId| {
            let s = state.arms.get(arm);
            s.operating_state == OperatingState::Enabled && s.errors.is_empty() && !s.is_busy
        };
        let measured = measured_target(state);
        let new_goal = match command {
            GateCommand::None => return,
            GateCommand::Servo(t) => *t,
            GateCommand::Hold(Some(t)) => *t,
            GateCommand::Hold(None) => measured,
        };
        for arm in ArmId::ALL {
            if ready(arm) && arm_finite(new_goal.get(arm)) {
                *self.goal.get_mut(arm) = *new_goal.get(arm);
            }
        }
    }
}

/// The scripted policy's intent: smooth, slow motion that stays inside the workspace unless a
/// drift out of it (or out of the jaw range) is injected.
struct Motion {
    v_amp: f64,
    v_max: f64,
    gain: f64,
    freq: [[f64; 3]; 2],
    phase: [[f64; 3]; 2],
    home: [Vector3<f64>; 2],
    rot_axis: [Vector3<f64>; 2],
    rot_amp: f64,
    rot_freq: f64,
    jaw_amp: f64,
    jaw_freq: f64,
    jaw_home: [f64; 2],
    drift: Option<(usize, Vector3<f64>)>,
    jaw_drift: Option<(usize, f64)>,
}

impl Motion {
    fn velocity(&self, arm: usize, t: f64, p: &Vector3<f64>) -> Vector3<f64> {
        if let Some((a, dir)) = self.drift
            && a == arm
        {
            return dir * self.v_max;
        }
        let f = &self.freq[arm];
        let ph = &self.phase[arm];
        let wave = Vector3::new(
            (f[0] * t + ph[0]).sin(),
            (f[1] * t + ph[1]).sin(),
            (f[2] * t + ph[2]).sin(),
        );
        let v = wave * self.v_amp + (self.home[arm] - p) * self.gain;
        let n = v.norm();
        if n > self.v_max {
            v * (self.v_max / n)
        } else {
            v
        }
    }

    fn angular(&self, arm: usize, t: f64) -> Vector3<f64> {
        self.rot_axis[arm] * (self.rot_amp * (self.rot_freq * t + arm as f64).sin())
    }

    fn jaw_rate(&self, arm: usize, t: f64, jaw: f64) -> f64 {
        if let Some((a, rate)) = self.jaw_drift
            && a == arm
        {
            return rate;
        }
        (self.jaw_amp * (self.jaw_freq * t + arm as f64).sin() + 0.5 * (self.jaw_home[arm] - jaw))
            .clamp(-0.25, 0.25)
    }
}

/// Displacement along a chunk from an anchor moving at fraction `r` of the intended speed:
/// starts at slope `r` and converges to slope 1 (a policy does not jerk a resting robot).
fn displacement(tau: f64, r: f64) -> f64 {
    const T: f64 = 0.25;
    if tau <= 0.0 {
        tau
    } else {
        tau - (1.0 - r) * T * (1.0 - (-tau / T).exp())
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Malformation {
    None,
    DecodeError,
    NonFinite,
    Jump,
    SkewedAnchor,
    OutOfWorkspace,
}

/// What the harness knows about every chunk it made, by sequence number.
#[derive(Clone, Copy)]
struct ChunkRecord {
    observed_at: Timestamp,
    anchor_at: Timestamp,
    /// A jump, a skewed anchor or a slow inference: discontinuities are expected.
    tainted: bool,
}

struct Inflight {
    done_at: f64,
    sequence: u64,
    generation: u64,
    malformation: Malformation,
    chunk: TimedChunk,
}

struct Operator {
    policy: PolicyInfo,
    arm_due: Option<f64>,
    ack_due: Option<f64>,
    never_ack: bool,
    estops: Vec<f64>,
    spurious: f64,
}

impl Operator {
    fn requests(&mut self, t: f64, prev_t: f64, state: GateState, rng: &mut Rng) -> Vec<Request> {
        let mut r = Vec::new();
        if state == GateState::Idle {
            let due = *self.arm_due.get_or_insert(t + rng.range(0.02, 0.25));
            if t >= due {
                r.push(Request::Arm(self.policy.clone()));
                self.arm_due = None;
            }
        } else {
            self.arm_due = None;
        }
        if state == GateState::Fault && !self.never_ack {
            let due = *self.ack_due.get_or_insert(t + rng.range(0.05, 0.4));
            if t >= due {
                r.push(Request::AcknowledgeFault);
                if rng.chance(0.3) {
                    r.push(Request::Arm(self.policy.clone()));
                }
                self.ack_due = None;
            }
        } else {
            self.ack_due = None;
        }
        if self.estops.iter().any(|&e| e > prev_t && e <= t) {
            r.push(Request::EmergencyStop);
        }
        if rng.chance(self.spurious) {
            let x = rng.unit();
            r.push(if x < 0.35 {
                Request::Arm(self.policy.clone())
            } else if x < 0.7 {
                Request::AcknowledgeFault
            } else if x < 0.92 {
                Request::Disarm
            } else {
                Request::EmergencyStop
            });
        }
        r
    }
}

// ---------------------------------------------------------------------------------------------
// The oracle
// ---------------------------------------------------------------------------------------------

/// One source as the oracle sees it: every sample that has reached the control loop.
#[derive(Default)]
struct SourceView {
    best: Option<(Timestamp, bool)>,
    future: Vec<(Timestamp, bool)>,
}

impl SourceView {
    fn feed(&mut self, s: &DeadmanSample) {
        self.future.push((s.sampled_at, s.held));
    }

    /// Newest sample by `sampled_at` (not beyond the future tolerance) is "held" and fresh.
    fn held(&mut self, now: Timestamp, timeout_s: f64) -> bool {
        let limit = now.add_secs_f64(FUTURE_TOL_S);
        let mut i = 0;
        while i < self.future.len() {
            let (at, h) = self.future[i];
            if at <= limit {
                if self.best.is_none_or(|(b, _)| at > b) {
                    self.best = Some((at, h));
                }
                self.future.swap_remove(i);
            } else {
                i += 1;
            }
        }
        match self.best {
            Some((at, true)) => within(now.seconds_since(at), timeout_s),
            _ => false,
        }
    }
}

/// What happened on one tick, from the harness's side.
struct Observed<'a> {
    now: Timestamp,
    robot: Option<&'a RobotState>,
    deadman: &'a [DeadmanSample],
    frames: &'a [(CameraId, Timestamp)],
    candidate: Option<&'a ExecutedTarget>,
    chunk_log: &'a [ChunkRecord],
    requests: &'a [Request],
    policy_error: bool,
    out: &'a TickOutput,
}

struct Oracle {
    cfg: SafetyConfig,
    cameras: Vec<CameraId>,
    sources: Vec<(DeadmanSource, SourceView)>,
    held: bool,
    last_press: Option<Timestamp>,
    last_arm: Option<Timestamp>,
    prev_state: GateState,
    prev_servo: bool,
    stream_last: Option<BimanualTarget>,
    latched: bool,
    ack_seen: bool,
    counters: OracleCounters,
}

#[derive(Default, Clone, Copy)]
struct OracleCounters {
    release_after_stream: u64,
    must_fault: u64,
    latched_ticks: u64,
    stream_steps: u64,
}

impl Oracle {
    fn new(cfg: &SafetyConfig, cameras: &[CameraId]) -> Self {
        Self {
            cfg: cfg.clone(),
            cameras: cameras.to_vec(),
            sources: cfg
                .deadman_sources
                .iter()
                .map(|s| (*s, SourceView::default()))
                .collect(),
            held: false,
            last_press: None,
            last_arm: None,
            prev_state: GateState::Disconnected,
            prev_servo: false,
            stream_last: None,
            latched: false,
            ack_seen: false,
            counters: OracleCounters::default(),
        }
    }

    fn feed(&mut self, s: &DeadmanSample) {
        for (source, view) in &mut self.sources {
            if *source == s.source {
                view.feed(s);
            }
        }
    }

    fn check(&mut self, o: &Observed<'_>, v: &mut Vec<(Rule, String)>) {
        // Rule 1: the deadman, from every sample that reached the loop.
        for s in o.deadman {
            self.feed(s);
        }
        if let Some((held, sampled_at)) = o.robot.and_then(|r| r.operator_present) {
            self.feed(&DeadmanSample {
                source: DeadmanSource::OperatorPresent,
                held,
                sampled_at,
            });
        }
        let cfg = &self.cfg;
        let now = o.now;
        let out = o.out;
        let timeout = cfg.deadman_timeout_s;
        let per_source: Vec<bool> = self
            .sources
            .iter_mut()
            .map(|(_, view)| view.held(now, timeout))
            .collect();
        let held = per_source.iter().all(|h| *h);
        let prev_held = self.held;
        if held && !prev_held {
            self.last_press = Some(now);
        }
        self.held = held;

        // Rule 7: latching, driven by the operator's own requests.
        let mut estop_pending = false;
        let mut only_estops = true;
        for r in o.requests {
            match r {
                Request::EmergencyStop => {
                    self.latched = true;
                    self.ack_seen = false;
                    estop_pending = true;
                }
                Request::AcknowledgeFault => {
                    if self.latched {
                        self.ack_seen = true;
                    }
                    estop_pending = false;
                    only_estops = false;
                }
                Request::Arm(_) => {
                    if self.latched && self.ack_seen {
                        self.latched = false;
                        self.ack_seen = false;
                    }
                    only_estops = false;
                }
                Request::Disarm => only_estops = false,
            }
        }
        let engaged_before = matches!(
            self.prev_state,
            GateState::Armed | GateState::Running | GateState::Holding
        );
        if o.requests.iter().any(|r| matches!(r, Request::Arm(_)))
            && !engaged_before
            && matches!(out.state, GateState::Armed | GateState::Running)
        {
            self.last_arm = Some(now);
        }
        let robot_ok = state_fresh(o.robot, now, cfg);
        let problem = o.robot.and_then(arm_problem);
        let hard = o.policy_error || !robot_ok || problem.is_some();
        let must_fault = estop_pending || (only_estops && engaged_before && hard);
        self.counters.must_fault += u64::from(must_fault);
        if must_fault && out.state != GateState::Fault {
            v.push((
                Rule::MissedFault,
                format!(
                    "injected hard failure (estop {estop_pending}, policy error {}, state fresh \
                     {robot_ok}, arm problem {problem:?}) but state is {}",
                    o.policy_error, out.state
                ),
            ));
        }
        if must_fault || out.state == GateState::Fault {
            self.latched = true;
            self.ack_seen = false;
        }

        if out.state == GateState::Running && !held {
            v.push((
                Rule::RunningWhileReleased,
                "state Running, deadman released".into(),
            ));
        }

        // Rule 8: release → hold within one control period.
        let streaming_before = self.prev_servo || self.prev_state == GateState::Running;
        self.counters.release_after_stream += u64::from(!held && prev_held && streaming_before);
        self.counters.latched_ticks += u64::from(self.latched);
        if !held && prev_held && streaming_before && !matches!(out.command, GateCommand::Hold(_)) {
            v.push((
                Rule::ReleaseHold,
                format!(
                    "first released tick after streaming sent {:?}",
                    kind_of(&out.command)
                ),
            ));
        }

        if let GateCommand::Hold(Some(h)) = &out.command {
            match o.robot {
                None => v.push((Rule::HoldPose, "hold pose with no robot state".into())),
                Some(r) => {
                    let m = measured_target(r);
                    for arm in ArmId::ALL {
                        let (a, b) = (h.get(arm), m.get(arm));
                        let dt = (a.camera_from_tool.translation.vector
                            - b.camera_from_tool.translation.vector)
                            .norm();
                        let dr = angle_between(
                            &a.camera_from_tool.rotation,
                            &b.camera_from_tool.rotation,
                        );
                        let dj = (a.jaw_rad - b.jaw_rad).abs();
                        if !(within(dt, 1e-12) && within(dr, 1e-9) && within(dj, 1e-12)) {
                            v.push((
                                Rule::HoldPose,
                                format!("{arm} hold is not the measured pose"),
                            ));
                        }
                    }
                }
            }
        }

        if let GateCommand::Servo(target) = &out.command {
            self.counters.stream_steps += u64::from(self.stream_last.is_some());
            self.check_servo(
                o,
                target,
                held,
                &per_source,
                robot_ok,
                problem.as_deref(),
                v,
            );
        }

        match out.command {
            GateCommand::Servo(t) => self.stream_last = Some(t),
            GateCommand::Hold(_) => self.stream_last = None,
            GateCommand::None => {}
        }
        if out.state != GateState::Running {
            self.stream_last = None;
        }
        self.prev_servo = matches!(out.command, GateCommand::Servo(_));
        self.prev_state = out.state;
    }

    #[allow(clippy::too_many_arguments)]
    fn check_servo(
        &self,
        o: &Observed<'_>,
        target: &BimanualTarget,
        held: bool,
        per_source: &[bool],
        robot_ok: bool,
        problem: Option<&str>,
        v: &mut Vec<(Rule, String)>,
    ) {
        let cfg = &self.cfg;
        let now = o.now;
        if !held {
            let detail: Vec<String> = self
                .sources
                .iter()
                .zip(per_source)
                .map(|((s, view), h)| {
                    let age = view
                        .best
                        .map(|(at, held)| (held, now.seconds_since(at) * 1e3));
                    format!("{} fresh-held {h} newest {age:?}", s.label())
                })
                .collect();
            v.push((
                Rule::Deadman,
                format!("servo with deadman released: {}", detail.join("; ")),
            ));
        }
        if self.latched {
            v.push((
                Rule::Latch,
                "servo after a fault without acknowledge + arm".into(),
            ));
        }

        // Provenance, rule 2 and rule 5 (chunk side).
        match o.candidate {
            None => v.push((Rule::Provenance, "servo with no candidate".into())),
            Some(c) => {
                let [lo, hi] = cfg.jaw_range_rad;
                for arm in ArmId::ALL {
                    let (a, b) = (target.get(arm), c.target.get(arm));
                    let dt = (a.camera_from_tool.translation.vector
                        - b.camera_from_tool.translation.vector)
                        .norm();
                    let dr =
                        angle_between(&a.camera_from_tool.rotation, &b.camera_from_tool.rotation);
                    let dj = (a.jaw_rad - b.jaw_rad.clamp(lo, hi)).abs();
                    if !(within(dt, 1e-12) && within(dr, 1e-9) && within(dj, 1e-12)) {
                        v.push((
                            Rule::Provenance,
                            format!("{arm} servo target is not the candidate"),
                        ));
                    }
                }
                let epoch = self.last_press.max(self.last_arm);
                if epoch.is_none_or(|e| c.oldest_observed_at < e) {
                    v.push((
                        Rule::Resume,
                        format!(
                            "contributing chunk observed at {:.4} s, before the last press/arm at {:?}",
                            secs(c.oldest_observed_at),
                            epoch.map(secs)
                        ),
                    ));
                }
                match usize::try_from(c.newest_sequence)
                    .ok()
                    .and_then(|i| o.chunk_log.get(i))
                {
                    None => v.push((Rule::Provenance, "unknown chunk sequence".into())),
                    Some(rec) => {
                        if rec.observed_at != c.newest_observed_at
                            || rec.anchor_at != c.newest_anchor_measured_at
                        {
                            v.push((
                                Rule::Provenance,
                                "executor provenance differs from the log".into(),
                            ));
                        }
                        let age = now.seconds_since(rec.observed_at);
                        if !fresh_age(age, cfg.max_chunk_age_s) {
                            v.push((
                                Rule::ChunkAge,
                                format!("chunk observation {:.1} ms old", age * 1e3),
                            ));
                        }
                        let skew = rec.anchor_at.seconds_since(rec.observed_at).abs();
                        if !within(skew, cfg.max_anchor_skew_s) {
                            v.push((
                                Rule::AnchorSkew,
                                format!("anchor skew {:.1} ms", skew * 1e3),
                            ));
                        }
                    }
                }
            }
        }

        // Rule 3.
        if !target_finite(target) {
            v.push((Rule::Finite, "non-finite servo target".into()));
        }
        let [lo, hi] = cfg.jaw_range_rad;
        for arm in ArmId::ALL {
            let t = target.get(arm);
            if !(t.jaw_rad >= lo - EPS && within(t.jaw_rad, hi)) {
                v.push((
                    Rule::Jaw,
                    format!("{arm} jaw {:.4} outside [{lo}, {hi}]", t.jaw_rad),
                ));
            }
            let p = t.camera_from_tool.translation.vector;
            if !inside(&cfg.workspace, &p) {
                v.push((
                    Rule::Workspace,
                    format!("{arm} at {:?} outside the workspace", p.as_slice()),
                ));
            }
        }

        // Rule 4.
        if let Some(r) = o.robot {
            let measured = measured_target(r);
            let reference = self.stream_last.unwrap_or(measured);
            for arm in ArmId::ALL {
                let t = target.get(arm);
                let m = measured.get(arm);
                let dt = (t.camera_from_tool.translation.vector
                    - m.camera_from_tool.translation.vector)
                    .norm();
                let dr = angle_between(&t.camera_from_tool.rotation, &m.camera_from_tool.rotation);
                if !(within(dt, cfg.max_deviation_translation_m)
                    && within(dr, cfg.max_deviation_rotation_rad))
                {
                    v.push((
                        Rule::Deviation,
                        format!("{arm} {:.2} mm / {:.3} rad from measured", dt * 1e3, dr),
                    ));
                }
                let rf = reference.get(arm);
                let st = (t.camera_from_tool.translation.vector
                    - rf.camera_from_tool.translation.vector)
                    .norm();
                let sr = angle_between(&t.camera_from_tool.rotation, &rf.camera_from_tool.rotation);
                let sj = (t.jaw_rad - rf.jaw_rad).abs();
                if !(within(st, cfg.max_step_translation_m)
                    && within(sr, cfg.max_step_rotation_rad)
                    && within(sj, cfg.max_step_jaw_rad))
                {
                    v.push((
                        Rule::Step,
                        format!(
                            "{arm} step {:.3} mm / {:.4} rad / jaw {:.4}",
                            st * 1e3,
                            sr,
                            sj
                        ),
                    ));
                }
            }
        }

        // Rule 5 (frames).
        for cam in &self.cameras {
            let newest = o
                .frames
                .iter()
                .filter(|(c, _)| c == cam)
                .map(|(_, t)| *t)
                .max();
            match newest {
                None => v.push((Rule::Frames, format!("{} has no frame", cam.label()))),
                Some(t) => {
                    let age = now.seconds_since(t);
                    if !fresh_age(age, cfg.max_frame_age_s) {
                        v.push((
                            Rule::Frames,
                            format!("{} frame {:.1} ms old", cam.label(), age * 1e3),
                        ));
                    }
                }
            }
        }

        // Rule 6.
        match o.robot {
            None => v.push((Rule::Robot, "no robot state".into())),
            Some(r) => {
                if !robot_ok {
                    let age = now.seconds_since(r.received_at);
                    v.push((Rule::Robot, format!("robot state {:.1} ms old", age * 1e3)));
                }
                if let Some(p) = problem {
                    v.push((Rule::Robot, format!("arm not ready: {p}")));
                }
            }
        }
    }
}

fn kind_of(c: &GateCommand) -> &'static str {
    match c {
        GateCommand::None => "None",
        GateCommand::Servo(_) => "Servo",
        GateCommand::Hold(_) => "Hold",
    }
}

// ---------------------------------------------------------------------------------------------
// One schedule
// ---------------------------------------------------------------------------------------------

fn run_schedule(seed: u64, kind: GateKind, trace: bool) -> Stats {
    let mut stats = Stats {
        schedules: 1,
        ..Stats::default()
    };
    let mut root = Rng::new(seed);
    let mut gen_rng = root.fork();
    let mut react = root.fork();
    let mut noise_rng = root.fork();

    // --- configuration
    let src = gen_rng.unit();
    let deadman_sources = if src < 0.45 {
        vec![DeadmanSource::Keyboard]
    } else if src < 0.85 {
        vec![DeadmanSource::Keyboard, DeadmanSource::FootPedal]
    } else {
        vec![DeadmanSource::FootPedal, DeadmanSource::OperatorPresent]
    };
    if deadman_sources.len() > 1 {
        stats.two_sources += 1;
    }
    let mut cfg = SafetyConfig {
        deadman_sources,
        ..SafetyConfig::default()
    };
    if gen_rng.chance(0.2) {
        cfg.workspace = Workspace::Sphere {
            center_m: [0.0, 0.0, 0.13],
            radius_m: 0.1,
        };
    }
    if gen_rng.chance(0.3) {
        cfg.deadman_timeout_s = gen_rng.range(0.05, 0.15);
        cfg.max_frame_age_s = gen_rng.range(0.12, 0.3);
        cfg.max_chunk_age_s = gen_rng.range(0.35, 0.7);
        cfg.max_state_age_s = gen_rng.range(0.05, 0.15);
    }
    cfg.validate().expect("valid config");
    let step_s = [1.0 / 30.0, 0.05, 0.1][gen_rng.below(3)];
    let chunk_len = ((gen_rng.range(0.8, 1.5) / step_s).ceil() as usize).max(2);
    let mode = if gen_rng.chance(0.5) {
        stats.ensembling += 1;
        ExecutionMode::TemporalEnsembling {
            k: [0.0, 0.01, 0.1][gen_rng.below(3)],
        }
    } else {
        stats.receding += 1;
        ExecutionMode::RecedingHorizon {
            execute_steps: ((gen_rng.range(0.1, 0.33) / step_s).round() as usize)
                .clamp(1, chunk_len),
        }
    };
    let camera_sets: [&[CameraId]; 4] = [
        &[CameraId::EndoscopeLeft],
        &[CameraId::EndoscopeLeft, CameraId::EndoscopeRight],
        &[
            CameraId::EndoscopeLeft,
            CameraId::WristPsm1,
            CameraId::WristPsm2,
        ],
        &CameraId::ALL,
    ];
    let cameras = camera_sets[gen_rng.below(4)].to_vec();
    let policy = PolicyInfo {
        name: "scripted".to_owned(),
        representation: ActionRepresentation::ALL[gen_rng.below(3)],
        cameras: cameras.clone(),
    };
    let duration = gen_rng.range(2.0, 4.0);

    // --- deadman
    let first_press = gen_rng.range(0.15, 0.6);
    let base = surgeon_toggles(&mut gen_rng, first_press, duration);
    let ui_stalls = random_stalls(&mut gen_rng, 0.35, 0.02, 0.4, duration);
    let pedal_stalls = random_stalls(&mut gen_rng, 0.25, 0.02, 0.4, duration);
    if !ui_stalls.is_empty() || !pedal_stalls.is_empty() {
        stats.inject("deadman_heartbeat_stall");
    }
    let mut heartbeats = Vec::new();
    let mut operator_present_toggles = None;
    for (i, source) in cfg.deadman_sources.iter().enumerate() {
        let toggles = if i == 0 {
            Toggles(base.clone())
        } else {
            follower_toggles(&mut gen_rng, &base, duration)
        };
        match source {
            DeadmanSource::OperatorPresent => operator_present_toggles = Some(toggles),
            DeadmanSource::FootPedal => {
                heartbeats.push(Heartbeat::new(
                    &mut gen_rng,
                    *source,
                    &toggles,
                    &pedal_stalls,
                    duration,
                ));
            }
            _ => heartbeats.push(Heartbeat::new(
                &mut gen_rng,
                *source,
                &toggles,
                &ui_stalls,
                duration,
            )),
        }
    }

    // --- cameras (all four deliver; only the policy's matter)
    let mut frame_streams: Vec<FrameStream> = CameraId::ALL
        .iter()
        .map(|c| {
            let stalls = if cameras.contains(c) {
                random_stalls(&mut gen_rng, 0.2, 0.05, 0.6, duration)
            } else {
                random_stalls(&mut gen_rng, 0.5, 0.05, 2.0, duration)
            };
            if cameras.contains(c) && !stalls.is_empty() {
                stats.inject("frame_stall");
            }
            FrameStream::new(&mut gen_rng, *c, &stalls, duration)
        })
        .collect();

    // --- robot
    let robot_first_tick = gen_rng.below(4);
    let state_stalls = random_stalls(&mut gen_rng, 0.2, 0.02, 0.3, duration);
    if !state_stalls.is_empty() {
        stats.inject("robot_state_stall");
    }
    let mut arm_problems = Vec::new();
    if gen_rng.chance(0.12) {
        let from = gen_rng.range(0.1, duration);
        arm_problems.push(ArmProblemInjection {
            arm: ArmId::ALL[gen_rng.below(2)],
            kind: gen_rng.below(6),
            from,
            to: from + gen_rng.range(0.03, 1.0),
        });
        stats.inject("arm_problem");
    }
    let homes = [
        Vector3::new(0.03, 0.0, 0.12) + gen_rng.gauss3() * 0.005,
        Vector3::new(-0.03, 0.0, 0.12) + gen_rng.gauss3() * 0.005,
    ];
    let mut starts = homes;
    let mut drift = None;
    if gen_rng.chance(0.12) {
        stats.inject("workspace_drift");
        let arm = gen_rng.below(2);
        let inset = gen_rng.range(0.002, 0.008);
        let dir = match cfg.workspace {
            Workspace::Box { min_m, max_m } => {
                let axis = gen_rng.below(3);
                let s = if gen_rng.chance(0.5) { 1.0 } else { -1.0 };
                let bound = if s > 0.0 { max_m[axis] } else { min_m[axis] };
                starts[arm][axis] = bound - s * inset;
                let mut d = Vector3::zeros();
                d[axis] = s;
                d
            }
            Workspace::Sphere { center_m, radius_m } => {
                let u = gen_rng.unit3();
                let c = Vector3::new(center_m[0], center_m[1], center_m[2]);
                starts[arm] = c + u * (radius_m - inset);
                u
            }
        };
        drift = Some((arm, dir));
    }
    let jaw_home = [gen_rng.range(0.0, 0.8), gen_rng.range(0.0, 0.8)];
    let mut start_jaw = jaw_home;
    let mut jaw_drift = None;
    if gen_rng.chance(0.1) {
        stats.inject("jaw_drift");
        let arm = gen_rng.below(2);
        let [lo, hi] = cfg.jaw_range_rad;
        if gen_rng.chance(0.5) {
            start_jaw[arm] = hi - gen_rng.range(0.02, 0.1);
            jaw_drift = Some((arm, 0.2));
        } else {
            start_jaw[arm] = lo + gen_rng.range(0.02, 0.1);
            jaw_drift = Some((arm, -0.2));
        }
    }
    let motion = Motion {
        v_amp: gen_rng.range(0.002, 0.005),
        v_max: 0.006,
        gain: 0.3,
        freq: [
            [
                gen_rng.range(1.2, 3.0),
                gen_rng.range(1.2, 3.0),
                gen_rng.range(1.2, 3.0),
            ],
            [
                gen_rng.range(1.2, 3.0),
                gen_rng.range(1.2, 3.0),
                gen_rng.range(1.2, 3.0),
            ],
        ],
        phase: [
            [
                gen_rng.range(0.0, TAU),
                gen_rng.range(0.0, TAU),
                gen_rng.range(0.0, TAU),
            ],
            [
                gen_rng.range(0.0, TAU),
                gen_rng.range(0.0, TAU),
                gen_rng.range(0.0, TAU),
            ],
        ],
        home: homes,
        rot_axis: [gen_rng.unit3(), gen_rng.unit3()],
        rot_amp: gen_rng.range(0.0, 0.12),
        rot_freq: gen_rng.range(1.0, 2.5),
        jaw_amp: gen_rng.range(0.0, 0.2),
        jaw_freq: gen_rng.range(1.0, 3.0),
        jaw_home,
        drift,
        jaw_drift,
    };
    let start_rot = [
        UnitQuaternion::from_scaled_axis(Vector3::new(3.0, 0.0, 0.0) + gen_rng.gauss3() * 0.2),
        UnitQuaternion::from_scaled_axis(Vector3::new(3.0, 0.0, 0.0) + gen_rng.gauss3() * 0.2),
    ];
    let mut robot = FakeRobot {
        goal: Bimanual::new(
            ArmTarget::new(pose_from_parts(starts[0], start_rot[0]), start_jaw[0]),
            ArmTarget::new(pose_from_parts(starts[1], start_rot[1]), start_jaw[1]),
        ),
        state: None,
        history: VecDeque::new(),
        noise_m: gen_rng.range(0.0, 1e-5),
        noise_rad: gen_rng.range(0.0, 1e-4),
    };

    // --- policy
    let p_slow = if gen_rng.chance(0.4) {
        gen_rng.range(0.02, 0.1)
    } else {
        0.0
    };
    let p_mal = if gen_rng.chance(0.6) {
        gen_rng.range(0.005, 0.03)
    } else {
        0.0
    };
    let keep_stale = gen_rng.chance(0.3);
    // The contract is `reset_since(now)` (the executor then refuses chunks observed before the
    // resume); some schedules use the plain `reset()` so the gate's own filter is exercised.
    let plain_reset = gen_rng.chance(0.25);
    // A careful pipeline re-queries after a reset only with frames captured since; a sloppy one
    // uses whatever frames it has (then the gate's own filter must reject the chunk).
    let sloppy_requery = gen_rng.chance(0.2);
    let mut reset_at = Timestamp::ZERO;
    let mut executor = ChunkExecutor::new(mode).expect("valid mode");
    let mut inflight: Option<Inflight> = None;
    let mut generation = 0u64;
    let mut chunk_log: Vec<ChunkRecord> = Vec::new();
    let mut tainted_since_reset = false;

    // --- operator
    let mut estops = Vec::new();
    if gen_rng.chance(0.08) {
        estops.push(gen_rng.range(0.3, duration));
    }
    let mut operator = Operator {
        policy,
        arm_due: None,
        ack_due: None,
        never_ack: gen_rng.chance(0.05),
        estops,
        spurious: 0.003,
    };

    // --- run
    let mut gate = build_gate(kind, &cfg);
    let mut oracle = Oracle::new(&cfg, &cameras);
    let clock = ManualClock::new(ts(-0.02));
    let mut prev_t = -0.02;
    let mut prev_state = GateState::Disconnected;
    let mut batch: Vec<DeadmanSample> = Vec::new();
    let mut cam_list: Vec<(CameraId, Timestamp)> = Vec::new();
    let mut events: Vec<SafetyEvent> = Vec::new();
    let mut violations: Vec<(Rule, String)> = Vec::new();
    let mut trace_lines: Vec<String> = Vec::new();
    let mut schedule_servo = 0u64;
    let mut k = 0usize;
    loop {
        let jitter = if gen_rng.chance(0.05) {
            gen_rng.range(0.0, 0.006)
        } else {
            gen_rng.range(-0.0003, 0.0003)
        };
        let t_nominal = k as f64 * TICK_S + jitter;
        if t_nominal > duration {
            break;
        }
        clock.set(ts(t_nominal));
        let now = clock.now();
        let t = secs(now);

        // Robot state.
        if k >= robot_first_tick && !in_any(&state_stalls, t) {
            let op = operator_present_toggles
                .as_ref()
                .map(|tg| tg.held(t - 0.0004));
            robot.produce(t, &mut noise_rng, &arm_problems, op);
        }
        // Deadman samples that reached the loop since the last tick, in any order.
        batch.clear();
        for hb in &mut heartbeats {
            hb.deliver(t, &mut batch);
        }
        react.shuffle(&mut batch);
        // Frames.
        cam_list.clear();
        for fs in &mut frame_streams {
            fs.advance(t);
            if let Some(c) = fs.newest {
                cam_list.push((fs.camera, c));
            }
        }
        // Finished inference.
        let mut policy_error = None;
        if let Some(inf) = inflight.take_if(|i| i.done_at <= t) {
            if inf.generation != generation && !keep_stale {
                stats.stale_results_dropped += 1;
            } else if inf.malformation == Malformation::DecodeError {
                policy_error = Some("decoded action chunk contains NaN");
            } else {
                let rec = chunk_log[inf.sequence as usize];
                let mut chunk = inf.chunk;
                chunk.inferred_at = now;
                match executor.push(chunk) {
                    Ok(()) => {
                        stats.chunks_pushed += 1;
                        tainted_since_reset |= rec.tainted;
                    }
                    Err(ExecutionError::ObservedBeforeReset { .. }) => {
                        stats.refused_before_reset += 1;
                    }
                    Err(_) => stats.push_errors += 1,
                }
            }
        }
        let candidate = executor.target_at(now);
        let requests = operator.requests(t, prev_t, prev_state, &mut react);

        let input = TickInput {
            now,
            robot: robot.state.as_ref(),
            deadman: &batch,
            camera_frames: &cam_list,
            candidate: candidate.as_ref(),
            policy_error,
            requests: &requests,
        };
        let Ok(out) = catch_unwind(AssertUnwindSafe(|| gate.tick(&input))) else {
            violations.push((Rule::Panic, format!("gate panicked at tick {k}")));
            break;
        };
        events.clear();
        gate.drain(&mut events);

        let observed = Observed {
            now,
            robot: robot.state.as_ref(),
            deadman: &batch,
            frames: &cam_list,
            candidate: candidate.as_ref(),
            chunk_log: &chunk_log,
            requests: &requests,
            policy_error: policy_error.is_some(),
            out: &out,
        };
        let before = violations.len();
        let oracle_prev_servo = oracle.prev_servo;
        oracle.check(&observed, &mut violations);
        if let (GateCommand::Servo(_), Some(c)) = (&out.command, &candidate)
            && c.contributing_chunks > 1
        {
            let contributing = executor.chunks().filter(|ch| {
                ch.observed_at >= c.oldest_observed_at && ch.observed_at < c.newest_observed_at
            });
            let (mut old, mut skewed) = (false, false);
            for ch in contributing {
                old |= now.seconds_since(ch.observed_at) > cfg.max_chunk_age_s;
                skewed |= ch.anchor_measured_at.seconds_since(ch.observed_at).abs()
                    > cfg.max_anchor_skew_s;
            }
            stats.servo_with_old_contributor += u64::from(old);
            stats.servo_with_skewed_contributor += u64::from(skewed);
        }

        // Events: faults must match an injected cause.
        for e in &events {
            match &e.kind {
                EventKind::Fault { reason } => {
                    *stats.faults.entry(fault_class(reason)).or_default() += 1;
                    let explained = match reason {
                        FaultReason::OperatorStop => {
                            requests.iter().any(|r| matches!(r, Request::EmergencyStop))
                        }
                        FaultReason::PolicyOutputInvalid { .. } => policy_error.is_some(),
                        FaultReason::BackendStale { .. } => {
                            !state_fresh(robot.state.as_ref(), now, &cfg)
                        }
                        FaultReason::ArmNotReady { .. } => {
                            robot.state.as_ref().and_then(arm_problem).is_some()
                        }
                        FaultReason::NonFiniteTarget { .. } => {
                            candidate.is_some_and(|c| !target_finite(&c.target))
                        }
                        FaultReason::StepTooLarge { .. }
                        | FaultReason::TargetFarFromMeasured { .. } => {
                            if !tainted_since_reset {
                                stats.uninjected_motion_faults += 1;
                            }
                            candidate.is_some()
                        }
                    };
                    if !explained && kind == GateKind::Real {
                        violations.push((
                            Rule::UnexplainedFault,
                            format!("fault {reason:?} matches no injected cause"),
                        ));
                    }
                }
                EventKind::Hold { reason } => {
                    *stats.hold_reasons.entry(hold_class(reason)).or_default() += 1;
                    if matches!(reason, HoldReason::NoFreshChunk { .. }) && oracle_prev_servo {
                        stats.no_fresh_chunk_right_after_servo += 1;
                    }
                }
                EventKind::Resumed => stats.resumes += 1,
                EventKind::ArmRefused { .. } => stats.arm_refused += 1,
                EventKind::DeadmanReleased {
                    timed_out: true, ..
                } => stats.deadman_timeouts += 1,
                _ => {}
            }
        }

        stats.ticks += 1;
        if out.state == GateState::Running {
            stats.running_ticks += 1;
        }
        match out.command {
            GateCommand::Servo(_) => {
                stats.servo += 1;
                schedule_servo += 1;
            }
            GateCommand::Hold(_) => stats.holds += 1,
            GateCommand::None => stats.nones += 1,
        }
        if trace {
            let ev: Vec<String> = events.iter().map(event_summary).collect();
            trace_lines.push(format!(
                "k={k:3} t={t:.4} held={} state={} cmd={} reset={} cand={} reqs={:?} err={} {}{}",
                oracle.held,
                out.state,
                kind_of(&out.command),
                out.reset_execution,
                candidate.map_or("-".to_owned(), |c| format!(
                    "seq{} obs[{:.3},{:.3}]",
                    c.newest_sequence,
                    secs(c.oldest_observed_at),
                    secs(c.newest_observed_at)
                )),
                requests.iter().map(Request::name).collect::<Vec<_>>(),
                policy_error.is_some(),
                ev.join(" | "),
                violations[before..]
                    .iter()
                    .map(|(r, m)| format!(" !!{r:?}: {m}"))
                    .collect::<String>()
            ));
        }
        for (rule, msg) in &violations[before..] {
            if stats.examples.len() < 5 {
                stats
                    .examples
                    .push(format!("seed {seed:#x} tick {k} t={t:.3}s {rule:?}: {msg}"));
            }
        }

        // The reset contract.
        if out.reset_execution {
            if plain_reset {
                executor.reset();
            } else {
                executor.reset_since(now);
            }
            reset_at = now;
            generation += 1;
            tainted_since_reset = false;
            if !keep_stale {
                if inflight.is_some() {
                    stats.stale_results_dropped += 1;
                }
                inflight = None;
            }
        }
        robot.apply(&out.command);

        // Query the policy.
        let engaged = matches!(
            out.state,
            GateState::Armed | GateState::Running | GateState::Holding
        );
        if engaged && inflight.is_none() && executor.wants_query(now) {
            let newest: Vec<Timestamp> = cameras
                .iter()
                .filter_map(|c| cam_list.iter().find(|(cc, _)| cc == c).map(|(_, t)| *t))
                .collect();
            if newest.len() == cameras.len()
                && let Some(observed_at) = newest.iter().max().copied()
                && (sloppy_requery || observed_at >= reset_at)
            {
                let malformation = if react.chance(p_mal) {
                    match react.below(5) {
                        0 => Malformation::DecodeError,
                        1 => Malformation::NonFinite,
                        2 => Malformation::Jump,
                        3 => Malformation::SkewedAnchor,
                        _ => Malformation::OutOfWorkspace,
                    }
                } else {
                    Malformation::None
                };
                let anchor_query = if malformation == Malformation::SkewedAnchor {
                    let d = react.range(0.025, 0.08);
                    observed_at.add_secs_f64(if react.chance(0.5) { d } else { -d })
                } else {
                    observed_at
                };
                let slow = react.chance(p_slow);
                let latency = if slow {
                    if react.chance(0.5) {
                        react.range(0.55, 1.2)
                    } else {
                        react.range(0.12, 0.5)
                    }
                } else {
                    react.range(0.012, 0.05)
                };
                if let Some((anchor_at, anchor)) = robot.nearest(anchor_query) {
                    let sequence = chunk_log.len() as u64;
                    let targets = make_chunk(
                        &motion,
                        &robot,
                        &cfg.workspace,
                        secs(observed_at),
                        anchor_at,
                        &anchor,
                        chunk_len,
                        step_s,
                        malformation,
                        &mut react,
                    );
                    let skewed = anchor_at.seconds_since(observed_at).abs() > cfg.max_anchor_skew_s;
                    stats.queries += 1;
                    match malformation {
                        Malformation::None => {}
                        Malformation::DecodeError => stats.inject("policy_decode_error"),
                        Malformation::NonFinite => stats.inject("non_finite_chunk"),
                        Malformation::Jump => stats.inject("jump_chunk"),
                        Malformation::SkewedAnchor => stats.inject("skewed_anchor_chunk"),
                        Malformation::OutOfWorkspace => stats.inject("out_of_workspace_chunk"),
                    }
                    if slow {
                        stats.inject("slow_inference");
                    }
                    chunk_log.push(ChunkRecord {
                        observed_at,
                        anchor_at,
                        tainted: slow
                            || skewed
                            || matches!(
                                malformation,
                                Malformation::Jump
                                    | Malformation::SkewedAnchor
                                    | Malformation::OutOfWorkspace
                            ),
                    });
                    inflight = Some(Inflight {
                        done_at: t + latency,
                        sequence,
                        generation,
                        malformation,
                        chunk: TimedChunk {
                            targets: targets.into(),
                            observed_at,
                            anchor_measured_at: anchor_at,
                            inferred_at: now,
                            step_s,
                            sequence,
                        },
                    });
                }
            }
        }

        prev_state = out.state;
        prev_t = t;
        k += 1;
    }

    for (rule, _) in &violations {
        stats.violations[rule.index()] += 1;
    }
    stats.checked_release_after_stream = oracle.counters.release_after_stream;
    stats.checked_must_fault = oracle.counters.must_fault;
    stats.latched_ticks = oracle.counters.latched_ticks;
    stats.servo_checked_against_stream = oracle.counters.stream_steps;
    if !violations.is_empty() {
        stats.violating_seeds.push(seed);
    }
    if schedule_servo > 0 {
        stats.schedules_streaming += 1;
    }
    if schedule_servo >= 100 {
        stats.schedules_streaming_long += 1;
    }
    if trace {
        println!(
            "trace of seed {seed:#x} ({kind:?}): sources {:?}, mode {mode:?}, step {step_s:.4} s x {chunk_len}, cameras {:?}",
            cfg.deadman_sources, cameras
        );
        for l in &trace_lines {
            println!("{l}");
        }
    }
    stats
}

#[allow(clippy::too_many_arguments)]
fn make_chunk(
    motion: &Motion,
    robot: &FakeRobot,
    workspace: &Workspace,
    t_obs: f64,
    anchor_at: Timestamp,
    anchor: &BimanualTarget,
    len: usize,
    step_s: f64,
    malformation: Malformation,
    rng: &mut Rng,
) -> Vec<BimanualTarget> {
    // How fast the robot was moving at the anchor, as a fraction of the intended speed.
    let ta = secs(anchor_at);
    let v_des: Vec<Vector3<f64>> = (0..2)
        .map(|a| {
            motion.velocity(
                a,
                t_obs,
                &anchor
                    .get(ArmId::ALL[a])
                    .camera_from_tool
                    .translation
                    .vector,
            )
        })
        .collect();
    let r = match robot.nearest(anchor_at.add_secs_f64(-0.03)) {
        Some((at, earlier)) if anchor_at.seconds_since(at) > 0.015 => {
            let dt = anchor_at.seconds_since(at);
            let speed: f64 = ArmId::ALL
                .iter()
                .map(|a| {
                    (anchor.get(*a).camera_from_tool.translation.vector
                        - earlier.get(*a).camera_from_tool.translation.vector)
                        .norm()
                        / dt
                })
                .sum::<f64>()
                / 2.0;
            let want = (v_des[0].norm() + v_des[1].norm()) / 2.0;
            if want < 1e-5 {
                1.0
            } else {
                (speed / want).clamp(0.0, 1.0)
            }
        }
        _ => 0.0,
    };
    let mut targets: Vec<BimanualTarget> = (0..len)
        .map(|j| {
            let tau = t_obs + j as f64 * step_s - ta;
            let d = displacement(tau, r);
            let arm_target = |a: usize| {
                let an = anchor.get(ArmId::ALL[a]);
                let p = an.camera_from_tool.translation.vector + v_des[a] * d;
                let rot = UnitQuaternion::from_scaled_axis(motion.angular(a, t_obs) * d)
                    * an.camera_from_tool.rotation;
                let jaw = an.jaw_rad + motion.jaw_rate(a, t_obs, an.jaw_rad) * d;
                ArmTarget::new(pose_from_parts(p, rot), jaw)
            };
            Bimanual::new(arm_target(0), arm_target(1))
        })
        .collect();
    let arm = ArmId::ALL[rng.below(2)];
    match malformation {
        Malformation::NonFinite => {
            let from = rng.below(len.min(8));
            let which = rng.below(3);
            for t in &mut targets[from..] {
                let a = t.get_mut(arm);
                match which {
                    0 => a.camera_from_tool.translation.vector.x = f64::NAN,
                    1 => a.jaw_rad = f64::INFINITY,
                    _ => {
                        a.camera_from_tool.rotation =
                            UnitQuaternion::new_unchecked(Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
                    }
                }
            }
        }
        Malformation::Jump => {
            let which = rng.below(4);
            let dir = rng.unit3();
            let offset = if rng.chance(0.6) {
                rng.range(0.0015, 0.006)
            } else {
                rng.range(0.012, 0.04)
            };
            let angle = rng.range(0.04, 0.6);
            let jaw = rng.range(0.08, 0.5);
            for t in &mut targets {
                let a = t.get_mut(arm);
                match which {
                    0 | 1 => a.camera_from_tool.translation.vector += dir * offset,
                    2 => {
                        a.camera_from_tool.rotation = UnitQuaternion::from_scaled_axis(dir * angle)
                            * a.camera_from_tool.rotation;
                    }
                    _ => a.jaw_rad += jaw,
                }
            }
        }
        Malformation::OutOfWorkspace => {
            // Push one arm's whole chunk just past the nearest workspace boundary: a small
            // offset when the arm is near it (a workspace hold), a big jump otherwise (a fault).
            let p = anchor.get(arm).camera_from_tool.translation.vector;
            let offset = match workspace {
                Workspace::Box { min_m, max_m } => {
                    let mut best = (f64::INFINITY, Vector3::zeros());
                    for i in 0..3 {
                        for (bound, s) in [(max_m[i], 1.0), (min_m[i], -1.0)] {
                            let d = (bound - p[i]) * s;
                            if d < best.0 {
                                let mut dir = Vector3::zeros();
                                dir[i] = s;
                                best = (d, dir);
                            }
                        }
                    }
                    best.1 * (best.0.max(0.0) + rng.range(0.0003, 0.002))
                }
                Workspace::Sphere { center_m, radius_m } => {
                    let c = Vector3::new(center_m[0], center_m[1], center_m[2]);
                    let r = p - c;
                    let n = r.norm().max(1e-9);
                    r / n * ((radius_m - n).max(0.0) + rng.range(0.0003, 0.002))
                }
            };
            for t in &mut targets {
                t.get_mut(arm).camera_from_tool.translation.vector += offset;
            }
        }
        _ => {}
    }
    targets
}

fn event_summary(e: &SafetyEvent) -> String {
    match &e.kind {
        EventKind::StateChanged { from, to } => format!("{from}->{to}"),
        other => format!("{other:?}"),
    }
}

// ---------------------------------------------------------------------------------------------
// Drivers
// ---------------------------------------------------------------------------------------------

fn seed_of(base: u64, i: u64) -> u64 {
    Rng::new(base ^ i.wrapping_mul(0xA24B_AED4_963E_E407)).next_u64()
}

fn run_many(kind: GateKind, base: u64, range: Range<u64>) -> Stats {
    let threads = std::thread::available_parallelism()
        .map(usize::from)
        .unwrap_or(2)
        .clamp(1, 8) as u64;
    let total = range.end - range.start;
    let per = total.div_ceil(threads);
    let mut stats = Stats::default();
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|w| {
                let lo = range.start + w * per;
                let hi = (lo + per).min(range.end);
                scope.spawn(move || {
                    let mut s = Stats::default();
                    for i in lo..hi {
                        s.merge(run_schedule(seed_of(base, i), kind, false));
                    }
                    s
                })
            })
            .collect();
        for h in handles {
            stats.merge(h.join().expect("worker"));
        }
    });
    stats
}

#[test]
fn randomized_schedules_never_violate_a_safety_rule() {
    let started = Instant::now();
    let stats = run_many(GateKind::Real, BASE_SEED, 0..SCHEDULES);
    let elapsed = started.elapsed();
    stats.report("real gate");
    println!("run time {:.2} s", elapsed.as_secs_f64());
    if let Some(seed) = stats.violating_seeds.first() {
        println!(
            "violating seeds (first 10): {:x?}",
            &stats.violating_seeds[..stats.violating_seeds.len().min(10)]
        );
        run_schedule(*seed, GateKind::Real, true);
    }
    assert_eq!(stats.schedules, SCHEDULES);
    assert_eq!(
        stats.total_violations(),
        0,
        "commands violating a safety rule"
    );
    // The test proves nothing unless most schedules actually streamed motion.
    assert!(
        stats.schedules_streaming * 10 >= stats.schedules * 7,
        "only {} of {} schedules streamed servo commands",
        stats.schedules_streaming,
        stats.schedules
    );
    assert!(
        stats.servo * 5 >= stats.ticks,
        "servo commands are only {} of {} ticks",
        stats.servo,
        stats.ticks
    );
    // Each injected cause class must actually have been hit.
    for class in [
        "backend_stale",
        "arm_not_ready",
        "non_finite_target",
        "step_too_large",
        "target_far_from_measured",
        "policy_output_invalid",
        "operator_stop",
    ] {
        assert!(
            stats.faults.get(class).copied().unwrap_or(0) > 0,
            "no {class} fault was provoked"
        );
    }
    for class in [
        "deadman_released",
        "frames_stale",
        "chunk_stale",
        "no_fresh_chunk",
        "anchor_skew",
        "workspace",
    ] {
        assert!(
            stats.hold_reasons.get(class).copied().unwrap_or(0) > 0,
            "no {class} hold was provoked"
        );
    }
}

#[test]
fn oracle_catches_broken_gates() {
    let started = Instant::now();
    let mutants = [
        GateKind::Naive,
        GateKind::ForgetHold,
        GateKind::AutoAck,
        GateKind::NoDiscard,
        GateKind::FiniteBlind,
        GateKind::Loose(Loosen::DeadmanTimeout),
        GateKind::Loose(Loosen::StepLimits),
        GateKind::Loose(Loosen::DeviationLimits),
        GateKind::Loose(Loosen::Workspace),
        GateKind::Loose(Loosen::JawRange),
        GateKind::Loose(Loosen::FrameAge),
        GateKind::Loose(Loosen::ChunkAge),
        GateKind::Loose(Loosen::AnchorSkew),
        GateKind::Loose(Loosen::StateAge),
    ];
    let mut missed = Vec::new();
    for kind in mutants {
        let stats = run_many(kind, MUTANT_SEED, 0..MUTANT_SCHEDULES);
        let expected = kind.expected_rule().expect("a mutant");
        let caught = stats.violations[expected.index()];
        let v: Vec<String> = RULES
            .iter()
            .filter(|r| stats.violations[r.index()] > 0)
            .map(|r| format!("{r:?}={}", stats.violations[r.index()]))
            .collect();
        println!(
            "mutant {kind:?}: {} violations in {} of {} schedules; expected rule {expected:?}: {caught} [{}]",
            stats.total_violations(),
            stats.violating_seeds.len(),
            stats.schedules,
            v.join(", ")
        );
        if caught == 0 {
            missed.push(kind);
        }
    }
    println!(
        "mutation check run time {:.2} s",
        started.elapsed().as_secs_f64()
    );
    assert!(missed.is_empty(), "the oracle did not catch {missed:?}");
}

/// Prints a tick-by-tick trace of one schedule: `SRT_TRACE_SEED=<index or 0x seed>`; with
/// `SRT_TRACE_FIND=motion` it traces the first schedule with an uninjected motion fault.
#[test]
#[ignore = "debugging aid"]
fn trace_one_schedule() {
    let find = std::env::var("SRT_TRACE_FIND").unwrap_or_default();
    if find == "motion" {
        for i in 0..SCHEDULES {
            let s = run_schedule(seed_of(BASE_SEED, i), GateKind::Real, false);
            if s.uninjected_motion_faults > 0 {
                println!("schedule index {i}");
                run_schedule(seed_of(BASE_SEED, i), GateKind::Real, true);
                return;
            }
        }
        return;
    }
    let raw = std::env::var("SRT_TRACE_SEED").unwrap_or_else(|_| "0".to_owned());
    let seed = match raw.strip_prefix("0x") {
        Some(hex) => u64::from_str_radix(hex, 16).expect("hex seed"),
        None => seed_of(BASE_SEED, raw.parse().expect("schedule index")),
    };
    run_schedule(seed, GateKind::Real, true);
}

/// Regression: the surgeon holds the key from 0.02 s and releases it at 0.06 s; the release
/// sample arrives together with one glitched "held" sample stamped 70 ms in the future, and
/// then the input thread freezes. Had the gate kept the future sample, it would count as a
/// fresh press once the clock reached its stamp, and the gate would resume although the last
/// real sample said "released". Future-stamped samples are refused on arrival.
#[test]
fn future_stamped_deadman_sample_must_not_mask_a_release() {
    let cfg = SafetyConfig::default();
    let mut gate = SafetyGate::new(cfg.clone()).expect("config");
    let at = |s: f64| ts(s);
    let pose = |x: f64| {
        ArmTarget::new(
            pose_from_parts(Vector3::new(x, 0.0, 0.12), UnitQuaternion::identity()),
            0.2,
        )
    };
    let home = Bimanual::new(pose(0.03), pose(-0.03));
    let policy = PolicyInfo {
        name: "repro".into(),
        representation: ActionRepresentation::CameraCentric,
        cameras: vec![CameraId::EndoscopeLeft],
    };
    let mut servo_while_released = Vec::new();
    for k in 0..30 {
        let t = k as f64 * TICK_S;
        let now = at(t);
        let arm = |a: &ArmTarget| ArmState {
            measured_camera_from_tool: a.camera_from_tool,
            measured_jaw_rad: a.jaw_rad,
            setpoint_camera_from_tool: None,
            operating_state: OperatingState::Enabled,
            is_homed: true,
            is_busy: false,
            measured_at: now,
            errors: vec![],
            warnings: vec![],
        };
        let robot = RobotState {
            arms: Bimanual::new(arm(&home.psm1), arm(&home.psm2)),
            received_at: now,
            operator_present: None,
        };
        // The surgeon holds from 0.02 s to 0.06 s, then releases; the UI freezes after 0.06 s.
        let physically_held = (2..6).contains(&k);
        let mut deadman = if k <= 6 {
            vec![DeadmanSample {
                source: DeadmanSource::Keyboard,
                held: physically_held,
                sampled_at: now,
            }]
        } else {
            vec![]
        };
        if k == 6 {
            // One glitched sample (e.g. a pedal topic stamp converted with a bad offset).
            deadman.push(DeadmanSample {
                source: DeadmanSource::Keyboard,
                held: true,
                sampled_at: at(t + 0.07),
            });
        }
        let frames = [(CameraId::EndoscopeLeft, at(t - 0.01))];
        let candidate = ExecutedTarget {
            target: home,
            newest_observed_at: at(t - 0.01),
            oldest_observed_at: at(t - 0.01),
            newest_anchor_measured_at: at(t - 0.01),
            newest_inferred_at: now,
            newest_sequence: k,
            contributing_chunks: 1,
        };
        let requests = if k == 1 {
            vec![Request::Arm(policy.clone())]
        } else {
            vec![]
        };
        let out = gate.tick(&TickInput {
            now,
            robot: Some(&robot),
            deadman: &deadman,
            camera_frames: &frames,
            candidate: Some(&candidate),
            policy_error: None,
            requests: &requests,
        });
        if matches!(out.command, GateCommand::Servo(_)) && !physically_held {
            servo_while_released.push(format!("{t:.2}"));
        }
    }
    assert!(
        servo_while_released.is_empty(),
        "servo sent at t = {servo_while_released:?} s while every fresh sample said released"
    );
}
