//! Randomized schedules against the safety gate, checked by an independent oracle.
//!
//! Every schedule drives a [`SafetyGate`] and a [`ChunkExecutor`] for 2–4 s of simulated time
//! with time taken only from a [`ManualClock`]. The loop ticks at a jittered 10 ms period and
//! sometimes early (woken by a message: such a tick is not `scheduled`). The harness simulates
//! a two-arm robot that follows the last motion target (each arm publishing on its own, so one
//! arm's measurement can stall while the other's runs; it sometimes refuses holds or keeps
//! drifting after one, and sometimes refuses servo or teleoperation commands), deadman
//! heartbeats from one or two configured sources and from sources that are not configured
//! (presses, releases, UI stalls that drop samples or deliver them late in a burst while the
//! surgeon keeps holding, jitter, out-of-order delivery, releases stamped up to 5 ms ahead of
//! the loop's clock, and with two momentary sources one sometimes taped down for a while; the
//! loop wakes at once on a release while Running), cameras at about 30 Hz with frame stalls
//! and queries whose frames were captured far apart, a scripted policy with random inference
//! latency, malformed outputs and a change of identity mid-run, long ensembled chunks (so old
//! contributors exist), and an operator who arms, disarms, acknowledges, stops, enables,
//! disables and homes arms in any state, and teleoperates from Idle (goals for one or both
//! arms, fresh or going stale, near, far, outside the workspace or not finite). Half the
//! schedules shape the candidate like the console: a [`ResumeRamp`] after every press (from
//! the pose measured at the first candidate) and after a gap with no candidate (from the last
//! target sent), passed to the gate as `shaped`. Each schedule ends with
//! [`SafetyGate::shutdown`].
//!
//! The oracle re-derives every rule of `shared/spec/safety.md` (and of the 2026-12 safety
//! review and the hostile review after it) from the raw schedule: the samples, frames, robot
//! states, chunks, goals and requests the harness itself produced, never the gate's internal
//! view (its events are read only to learn which requests it accepted). It counts every
//! command that breaks one. The count must be zero. A mutation check runs the same oracle over
//! deliberately broken gates (one per review defect among them) and requires each to be caught
//! by the rule named for it, so the oracle is shown able to fail.
//!
//! The hostile review's semantics, as the oracle holds the gate to them: in Fault a drift after
//! the hold is logged, never fought (no hold is sent for it; only a refused hold is retried),
//! and a stop keeps the latched reason (and holds); an acknowledgement, an accepted arm and an
//! approved arm command end the watch of a hold; arming is refused while any configured
//! momentary source is held and in a tick that approved an arm command before it; a resume
//! from Holding needs every configured momentary source released since the hold began; a
//! release stamped ahead of the clock counts as sampled now; after a refused motion command the
//! next command is a hold (Running goes Holding and needs a new press, Teleop goes Idle and a
//! new episode steps from the measured pose); and under shaping the sent target is the shaped
//! one while the policy's own target must still be finite, near the measured pose and inside
//! the workspace.

// The counting allocator below needs `unsafe impl GlobalAlloc`. It only forwards every call to
// `std::alloc::System` unchanged and counts allocations in a thread-local `Cell`, so the
// harness can check that a steady Running tick of the gate allocates nothing (review defect
// 12). The workspace denies unsafe code; this test binary is the one place that needs it.
#![allow(unsafe_code)]
// clippy.toml's test allowances cover `#[test]` bodies only; the harness's helpers report and
// unwrap too.
#![allow(clippy::print_stdout, clippy::expect_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::{BTreeMap, VecDeque};
use std::f64::consts::TAU;
use std::ops::Range;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::Instant;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use srt_core::backend::{ArmCommand, ArmState, OperatingState, RobotCommand, RobotState};
use srt_core::camera::CameraId;
use srt_core::execution::{
    ChunkExecutor, ExecutedTarget, ExecutionError, ExecutionMode, PolicyId, TimedChunk,
};
use srt_core::frames::{ArmId, ArmTarget, Bimanual, BimanualTarget, pose_from_parts};
use srt_core::representation::ActionRepresentation;
use srt_core::safety::{
    DeadmanSample, DeadmanSource, EventKind, FaultReason, GateCommand, GateState, HoldReason,
    PolicyInfo, Request, ResumeRamp, SafetyConfig, SafetyEvent, SafetyGate, TeleopGoal, TickInput,
    TickOutput, Workspace,
};
use srt_core::time::{Clock, ManualClock, Timestamp};

// ---------------------------------------------------------------------------------------------
// Counting allocator (review defect 12: a steady Running tick allocates nothing)
// ---------------------------------------------------------------------------------------------

thread_local! {
    /// Allocations made by this thread so far (const-initialised, no destructor: reading or
    /// bumping it never allocates).
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count_allocation() {
    // `try_with`: a thread being torn down may still allocate after its locals are gone.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

/// Allocations made by the calling thread so far.
fn allocations_so_far() -> u64 {
    ALLOCATIONS.try_with(Cell::get).unwrap_or(0)
}

/// `System`, counting allocations per thread.
struct CountingAllocator;

// SAFETY: every method forwards its arguments unchanged to `System`, which upholds the
// `GlobalAlloc` contract; the counting touches only a thread-local `Cell<u64>`.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        // SAFETY: the caller's guarantees for `alloc` are passed on unchanged.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        // SAFETY: as for `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_allocation();
        // SAFETY: `ptr` came from this allocator, i.e. from `System`, with `layout`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator, i.e. from `System`, with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

// ---------------------------------------------------------------------------------------------
// Constants
// ---------------------------------------------------------------------------------------------

/// Schedules run against the real gate.
const SCHEDULES: u64 = 20_000;
/// Schedules run against each broken gate in the mutation check.
const MUTANT_SCHEDULES: u64 = 1_000;
const BASE_SEED: u64 = 0x5AFE_7E57_0000_0000;
const MUTANT_SEED: u64 = 0x0BAD_6A7E_0000_0000;
/// Nominal control period (the gate's `control_period_s`).
const TICK_S: f64 = 0.01;
/// "Not in the future beyond a couple of milliseconds" (clock granularity between threads).
const FUTURE_TOL_S: f64 = 0.002;
/// Numerical slack, always in the gate's favour.
const EPS: f64 = 1e-9;
/// Outside a policy's engagement (and Fault) a hold is checked for drift only this long after
/// it settled, seconds (then the arms are the operator's again).
const IDLE_HOLD_WATCH_S: f64 = 1.0;
/// Origin of simulated time (keeps every derived timestamp positive).
const T0_NS: u64 = 10_000_000_000;
/// The policy the operator arms.
const POLICY_A: PolicyId = PolicyId(0xA11C_E000_0000_00A1);
/// Another policy: the one a pipeline switching bundles mid-run tags its chunks with.
const POLICY_B: PolicyId = PolicyId(0xB0B0_0000_0000_00B2);

// ---------------------------------------------------------------------------------------------
// Small utilities
// ---------------------------------------------------------------------------------------------

/// A seeded `ChaCha8` stream (the same on every platform) with the draws the schedules use.
#[derive(Clone)]
struct Rng(ChaCha8Rng);

impl Rng {
    fn new(seed: u64) -> Self {
        Self(ChaCha8Rng::seed_from_u64(seed))
    }
    fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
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

/// An age is acceptable: not in the future beyond the tolerance and not older than `limit`
/// (with the slack in the gate's favour).
fn fresh_age(age_s: f64, limit: f64) -> bool {
    age_s >= -FUTURE_TOL_S - EPS && within(age_s, limit)
}

/// The spec's freshness with no slack at all, for the one rule (a hold's settle sample) where
/// the oracle must take the same sample as the gate rather than a more lenient one.
fn fresh_exact(age_s: f64, limit: f64) -> bool {
    age_s >= -FUTURE_TOL_S && age_s <= limit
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

/// The way out of the workspace nearest to `p`: `(distance to the boundary, outward unit
/// direction)`.
fn nearest_exit(ws: &Workspace, p: &Vector3<f64>) -> (f64, Vector3<f64>) {
    match ws {
        Workspace::Box { min_m, max_m } => {
            let mut best = (f64::INFINITY, Vector3::x());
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
            (best.0.max(0.0), best.1)
        }
        Workspace::Sphere { center_m, radius_m } => {
            let c = Vector3::new(center_m[0], center_m[1], center_m[2]);
            let r = p - c;
            let n = r.norm().max(1e-9);
            ((radius_m - n).max(0.0), r / n)
        }
    }
}

fn measured_target(r: &RobotState) -> BimanualTarget {
    r.arms
        .as_ref()
        .map(|_, a| ArmTarget::new(a.measured_camera_from_tool, a.measured_jaw_rad))
}

/// The robot state is fresh by the spec's standard (computed from the state the harness sent).
fn state_fresh(robot: Option<&RobotState>, now: Timestamp, max_age_s: f64) -> bool {
    robot.is_some_and(|r| fresh_age(now.seconds_since(r.received_at), max_age_s))
}

/// The first arm whose own measurement is stale (each arm publishes on its own), with its age.
fn stale_arm(robot: Option<&RobotState>, now: Timestamp, max_age_s: f64) -> Option<(ArmId, f64)> {
    let r = robot?;
    r.arms.iter().find_map(|(arm, a)| {
        let age = now.seconds_since(a.measured_at);
        (!fresh_age(age, max_age_s)).then_some((arm, age))
    })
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

/// A source the operator presses and releases (every source but the presence sensor).
fn momentary(s: DeadmanSource) -> bool {
    s != DeadmanSource::OperatorPresent
}

// ---------------------------------------------------------------------------------------------
// Rules and statistics
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Rule {
    /// 1: servo while the deadman is not freshly held by every configured source.
    Deadman,
    /// 1 (review 4): servo while a configured source whose heartbeat was lost while held has
    /// not been released (a release sampled after the lost held sample) and pressed again.
    Repress,
    /// 2: a contributing chunk observed before the last press (or the last arm).
    Resume,
    /// The servo target is not the executor's candidate, or the executor's account of the
    /// contributing chunks differs from the harness's own.
    Provenance,
    /// 3: non-finite numbers (servo or teleoperation).
    Finite,
    /// 3: jaw outside its range.
    Jaw,
    /// 3: position outside the workspace.
    Workspace,
    /// 4 (review 1): a change from the last command above `min(max_step, max_speed × the time
    /// since the last motion command)`.
    Step,
    /// Review 1: a motion command on an unscheduled tick, or within half a period of the last.
    MotionRate,
    /// 4: target too far from the measured pose.
    Deviation,
    /// 5: a policy camera has no fresh frame.
    Frames,
    /// 5 (review 3): a contributing chunk's observation is too old (any contributor).
    ChunkAge,
    /// 5: an anchor (either arm's, any contributor's) measured too far from the capture time.
    AnchorSkew,
    /// Review 8: a contributor's frames were captured too far apart.
    FrameSkew,
    /// Review 11: a servo made (in part) from chunks of a policy other than the armed one.
    PolicyIdentity,
    /// 6: robot state stale or an arm not ready, while moving.
    Robot,
    /// Review 7: motion while one arm's own measurement is stale.
    ArmStale,
    /// 7: motion after a fault without an acknowledgement (and, for servo, a new arm).
    Latch,
    /// 8: the first released tick after streaming is not a hold.
    ReleaseHold,
    /// A hold whose pose is not the current measured pose.
    HoldPose,
    /// The gate reports Running while the deadman is released.
    RunningWhileReleased,
    /// A stop, or a robot failure while engaged or teleoperating, did not latch a fault.
    MissedFault,
    /// Review 5: a policy failure while a policy is engaged did not latch a fault.
    PolicyFailure,
    /// A fault event whose reason matches nothing the harness injected.
    UnexplainedFault,
    /// Review 2: teleoperation motion outside Idle/Teleop (a policy engaged, a fault latched).
    TeleopState,
    /// Review 2: teleoperation streamed on a stale goal, or a stale goal in Teleop not held.
    TeleopStale,
    /// Review 2: an arm teleoperated without a goal of its own, or not toward it.
    TeleopGoal,
    /// Review 6: an arm command approved while a fault is latched.
    ArmCommandInFault,
    /// Review 6: an arm command approved outside Idle/Disconnected (engaged, teleoperating),
    /// a motion command approved as one, or one nobody asked for.
    ArmCommandWhileEngaged,
    /// Review 9: the tick after a refused hold (outside Running/Teleop) is not a hold again.
    HoldRetry,
    /// Review 9: a hold refused beyond the settle time, or an arm drifting after settling,
    /// did not latch a fault.
    DidNotHold,
    /// Review 10: shutdown did not hold, or did not log the stop.
    Shutdown,
    /// Hostile review: after a motion command the robot refused, the next command is not a
    /// hold (or the gate stays Running/Teleop), or a servo follows before a new press.
    MotionRefused,
    /// Hostile review: a policy armed while a configured momentary deadman source is freshly
    /// held, or in a tick that approved an arm command (enable, home) before the arm request.
    ArmWhileHeld,
    /// Hostile review: a resume from Holding although some configured momentary source was
    /// never released since the hold began (a taped-down pedal beside a pressed key).
    ReleaseEvery,
    /// Hostile review: a servo sent while the policy's own (raw, unshaped) target is not
    /// finite, too far from the measured pose or outside the workspace.
    RawTarget,
    /// Hostile review: in Fault, a hold that is neither a stop's nor a refused hold's retry
    /// (a drift is logged, never fought), a stop that sends no hold, or the latched fault
    /// replaced by another.
    FaultHolds,
    /// Review 12: a steady Running tick (servo, no event) allocated.
    Allocates,
    /// The gate panicked.
    Panic,
}

const RULES: [Rule; 39] = [
    Rule::Deadman,
    Rule::Repress,
    Rule::Resume,
    Rule::Provenance,
    Rule::Finite,
    Rule::Jaw,
    Rule::Workspace,
    Rule::Step,
    Rule::MotionRate,
    Rule::Deviation,
    Rule::Frames,
    Rule::ChunkAge,
    Rule::AnchorSkew,
    Rule::FrameSkew,
    Rule::PolicyIdentity,
    Rule::Robot,
    Rule::ArmStale,
    Rule::Latch,
    Rule::ReleaseHold,
    Rule::HoldPose,
    Rule::RunningWhileReleased,
    Rule::MissedFault,
    Rule::PolicyFailure,
    Rule::UnexplainedFault,
    Rule::TeleopState,
    Rule::TeleopStale,
    Rule::TeleopGoal,
    Rule::ArmCommandInFault,
    Rule::ArmCommandWhileEngaged,
    Rule::HoldRetry,
    Rule::DidNotHold,
    Rule::Shutdown,
    Rule::MotionRefused,
    Rule::ArmWhileHeld,
    Rule::ReleaseEvery,
    Rule::RawTarget,
    Rule::FaultHolds,
    Rule::Allocates,
    Rule::Panic,
];

impl Rule {
    fn index(self) -> usize {
        self as usize
    }
}

struct Stats {
    schedules: u64,
    /// Counters by name (ticks, commands by kind, events, what the oracle checked, …).
    counts: BTreeMap<&'static str, u64>,
    violations: [u64; RULES.len()],
    /// Schedules with at least one violation of each rule.
    violating_schedules: [u64; RULES.len()],
    faults: BTreeMap<&'static str, u64>,
    hold_reasons: BTreeMap<&'static str, u64>,
    injected: BTreeMap<&'static str, u64>,
    examples: Vec<String>,
    violating_seeds: Vec<u64>,
}

impl Default for Stats {
    fn default() -> Self {
        Self {
            schedules: 0,
            counts: BTreeMap::new(),
            violations: [0; RULES.len()],
            violating_schedules: [0; RULES.len()],
            faults: BTreeMap::new(),
            hold_reasons: BTreeMap::new(),
            injected: BTreeMap::new(),
            examples: Vec::new(),
            violating_seeds: Vec::new(),
        }
    }
}

impl Stats {
    fn total_violations(&self) -> u64 {
        self.violations.iter().sum()
    }

    fn add(&mut self, what: &'static str, n: u64) {
        if n > 0 {
            *self.counts.entry(what).or_default() += n;
        }
    }

    fn bump(&mut self, what: &'static str) {
        self.add(what, 1);
    }

    fn count(&self, what: &str) -> u64 {
        self.counts.get(what).copied().unwrap_or(0)
    }

    fn inject(&mut self, what: &'static str) {
        *self.injected.entry(what).or_default() += 1;
    }

    fn merge(&mut self, o: Stats) {
        self.schedules += o.schedules;
        for (k, v) in o.counts {
            let c = self.counts.entry(k).or_default();
            // `max_…` counters are maxima, the rest sums.
            *c = if k.starts_with("max_") {
                (*c).max(v)
            } else {
                *c + v
            };
        }
        for (a, b) in self.violations.iter_mut().zip(o.violations) {
            *a += b;
        }
        for (a, b) in self
            .violating_schedules
            .iter_mut()
            .zip(o.violating_schedules)
        {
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
        let room = 20usize.saturating_sub(self.examples.len());
        self.examples.extend(o.examples.into_iter().take(room));
        self.violating_seeds.extend(o.violating_seeds);
    }

    fn line(&self, names: &[&'static str]) -> String {
        names
            .iter()
            .map(|n| format!("{n} {}", self.count(n)))
            .collect::<Vec<_>>()
            .join(", ")
    }

    fn report(&self, title: &str) {
        println!("== {title}");
        println!(
            "schedules {} ({})",
            self.schedules,
            self.line(&[
                "ensembling",
                "receding",
                "two_sources",
                "two_momentary_sources",
                "unconfigured_sources",
                "shaping",
                "teleoperating_operator",
                "schedules_streaming",
                "schedules_streaming_long",
                "schedules_teleop",
            ])
        );
        println!(
            "ticks {} ({})",
            self.count("ticks"),
            self.line(&[
                "scheduled_ticks",
                "early_ticks",
                "running_ticks",
                "teleop_ticks"
            ])
        );
        println!(
            "commands checked: {}",
            self.line(&[
                "cmd_servo",
                "cmd_servo_shaped",
                "cmd_teleop",
                "cmd_hold",
                "cmd_none",
                "approved_arm_commands",
                "shutdowns",
            ])
        );
        println!(
            "deadman: {}",
            self.line(&[
                "deadman_samples",
                "deadman_samples_unconfigured",
                "max_samples_one_tick",
                "release_wakes",
                "resumes",
                "deadman_timeouts",
                "awaiting_release_events",
                "ignored_source_events",
            ])
        );
        println!(
            "policy: {}",
            self.line(&[
                "queries",
                "chunks_pushed",
                "refused_before_reset",
                "push_errors",
                "stale_results_dropped",
                "chunk_ignored_events",
                "arm_refused",
            ])
        );
        println!(
            "ensembles: {}",
            self.line(&[
                "servo_multi_contributor",
                "servo_expired_left_out",
                "max_contributors",
            ])
        );
        println!(
            "teleop and holds: {}",
            self.line(&[
                "teleop_started_events",
                "teleop_stopped_events",
                "holds_refused_by_robot",
                "hold_retried_events",
                "hold_drift_ticks",
                "motion_refused_by_robot",
                "non_finite_faults_via_the_ramp",
                "ramps_after_press",
                "ramps_after_gap",
            ])
        );
        println!("faults by reason: {:?}", self.faults);
        println!(
            "  of which step/deviation faults with no injected jump/skew/slow chunk: {} ({} of \
             them on a shaped target)",
            self.count("uninjected_motion_faults"),
            self.count("uninjected_motion_faults_shaped")
        );
        println!("holds by reason: {:?}", self.hold_reasons);
        println!("injected: {:?}", self.injected);
        println!(
            "oracle exercised: {}",
            self.line(&[
                "chk_release_after_stream",
                "chk_must_fault",
                "chk_policy_error_engaged",
                "chk_latched_ticks",
                "chk_servo_steps",
                "chk_teleop_steps",
                "chk_short_intervals",
                "chk_unscheduled_ticks",
                "chk_lost_source_ticks",
                "chk_contributors",
                "chk_teleop_goals",
                "chk_teleop_stale_in_teleop",
                "chk_arm_command_requests",
                "chk_hold_retry",
                "chk_hold_refused_beyond_settle",
                "chk_drift_settled",
                "chk_steady_running_ticks",
                "chk_motion_refused",
                "chk_arms",
                "chk_arm_requests_while_held",
                "chk_arm_after_arm_command",
                "chk_resumes",
                "chk_resume_blocked_unreleased",
                "chk_future_release_clamped",
                "chk_shaped_servos",
                "chk_fault_ticks",
                "chk_stop_in_fault",
            ])
        );
        println!("violations per rule (commands; schedules):");
        for chunk in RULES.chunks(6) {
            let cells: Vec<String> = chunk
                .iter()
                .map(|r| {
                    format!(
                        "{:?}={};{}",
                        r,
                        self.violations[r.index()],
                        self.violating_schedules[r.index()]
                    )
                })
                .collect();
            println!("  {}", cells.join("  "));
        }
        println!("violations: {}", self.total_violations());
        for e in &self.examples {
            println!("  {e}");
        }
    }
}

fn fault_class(r: &FaultReason) -> &'static str {
    match r {
        FaultReason::BackendStale { .. } => "backend_stale",
        FaultReason::ArmStateStale { .. } => "arm_state_stale",
        FaultReason::DidNotHold { .. } => "did_not_hold",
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
        HoldReason::FrameSkew { .. } => "frame_skew",
        HoldReason::Workspace { .. } => "workspace",
        HoldReason::CommandRefused => "command_refused",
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
    /// Review 1: the real gate told every tick is its scheduled one (streams on early ticks).
    ExtraTicks,
    /// Review 1: speed limits ×3, so only the per-command step cap remains.
    PerTickSteps,
    /// Review 2: one arm's teleoperation goal sent to the other arm.
    TeleopOtherArm,
    /// Review 3: the candidate's oldest contributor replaced by its newest, and no executor
    /// age limit.
    NewestOnly,
    /// Review 4: after a lost heartbeat a synthetic release is injected, so the returning
    /// heartbeat resumes by itself.
    TimeoutResumes,
    /// Review 5: a policy failure reported in a tick that also has a candidate is dropped.
    LostFailure,
    /// Review 6: arm commands requested in Fault are passed through.
    ArmCmdInFault,
    /// Review 7: each arm's `measured_at` replaced by the state's `received_at`.
    SnapshotFreshness,
    /// Review 8: the candidate's frame span zeroed.
    SkewBlind,
    /// Review 9: `hold_refused` ignored (a refused hold is never resent, never faults).
    HoldOnce,
    /// Review 10: shutdown sends nothing and logs nothing.
    SilentStop,
    /// Review 11: the candidate's policy rewritten to the armed one.
    AnyPolicy,
    /// Review 12: allocates a `Vec` every tick.
    Allocating,
    /// Hostile review 8: the resume blend's shaped target passed AS the candidate's own, so
    /// the policy's raw target is never checked for deviation or workspace.
    RampHidesDeviation,
    /// Hostile review 7: `motion_refused` is never passed on (the gate keeps streaming from
    /// a step reference the arm never reached).
    IgnoreMotionRefused,
    /// Hostile review 4: the gate configured with only the last of the configured momentary
    /// sources, so a taped-down other source never blocks arming or a resume.
    TapedPedal,
    /// Hostile review 5: deadman release samples stamped more than 2 ms ahead of the clock
    /// are dropped (as the gate did before).
    FutureReleaseDropped,
}

impl GateKind {
    fn gate_config(self, cfg: &SafetyConfig) -> SafetyConfig {
        let mut c = cfg.clone();
        match self {
            GateKind::Loose(l) => match l {
                Loosen::DeadmanTimeout => c.deadman_timeout_s *= 10.0,
                Loosen::StepLimits => {
                    c.max_step_translation_m *= 20.0;
                    c.max_step_rotation_rad *= 20.0;
                    c.max_step_jaw_rad *= 20.0;
                    c.max_speed_translation_m_per_s *= 20.0;
                    c.max_speed_rotation_rad_per_s *= 20.0;
                    c.max_speed_jaw_rad_per_s *= 20.0;
                }
                Loosen::DeviationLimits => {
                    c.max_step_translation_m *= 50.0;
                    c.max_step_rotation_rad *= 50.0;
                    c.max_step_jaw_rad *= 50.0;
                    c.max_speed_translation_m_per_s *= 50.0;
                    c.max_speed_rotation_rad_per_s *= 50.0;
                    c.max_speed_jaw_rad_per_s *= 50.0;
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
            },
            GateKind::PerTickSteps => {
                c.max_speed_translation_m_per_s *= 3.0;
                c.max_speed_rotation_rad_per_s *= 3.0;
                c.max_speed_jaw_rad_per_s *= 3.0;
            }
            GateKind::TapedPedal => {
                // Every momentary source but the last configured one is forgotten.
                let last = c
                    .deadman_sources
                    .iter()
                    .rev()
                    .copied()
                    .find(|s| momentary(*s));
                c.deadman_sources
                    .retain(|s| !momentary(*s) || Some(*s) == last);
            }
            _ => {}
        }
        c
    }

    /// The age limit the control loop gives its executor: the gate's own chunk age limit
    /// (`None`: no limit).
    fn executor_max_age_s(self, gate_cfg: &SafetyConfig) -> Option<f64> {
        (self != GateKind::NewestOnly).then_some(gate_cfg.max_chunk_age_s)
    }

    /// The review defect a mutant re-introduces (the 2026-12 review, or the hostile review
    /// that followed it).
    fn defect(self) -> Option<&'static str> {
        Some(match self {
            GateKind::ExtraTicks | GateKind::PerTickSteps => "review defect 1",
            GateKind::TeleopOtherArm => "review defect 2",
            GateKind::NewestOnly => "review defect 3",
            GateKind::TimeoutResumes => "review defect 4",
            GateKind::LostFailure => "review defect 5",
            GateKind::ArmCmdInFault => "review defect 6",
            GateKind::SnapshotFreshness => "review defect 7",
            GateKind::SkewBlind => "review defect 8",
            GateKind::HoldOnce => "review defect 9",
            GateKind::SilentStop => "review defect 10",
            GateKind::AnyPolicy => "review defect 11",
            GateKind::Allocating => "review defect 12",
            GateKind::TapedPedal => "hostile review 4",
            GateKind::FutureReleaseDropped => "hostile review 5",
            GateKind::IgnoreMotionRefused => "hostile review 7",
            GateKind::RampHidesDeviation => "hostile review 8",
            _ => return None,
        })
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
            GateKind::ExtraTicks => Rule::MotionRate,
            GateKind::PerTickSteps => Rule::Step,
            GateKind::TeleopOtherArm => Rule::TeleopGoal,
            GateKind::NewestOnly => Rule::ChunkAge,
            GateKind::TimeoutResumes => Rule::Repress,
            GateKind::LostFailure => Rule::PolicyFailure,
            GateKind::ArmCmdInFault => Rule::ArmCommandInFault,
            GateKind::SnapshotFreshness => Rule::ArmStale,
            GateKind::SkewBlind => Rule::FrameSkew,
            GateKind::HoldOnce => Rule::HoldRetry,
            GateKind::SilentStop => Rule::Shutdown,
            GateKind::AnyPolicy => Rule::PolicyIdentity,
            GateKind::Allocating => Rule::Allocates,
            GateKind::RampHidesDeviation => Rule::RawTarget,
            GateKind::IgnoreMotionRefused => Rule::MotionRefused,
            GateKind::TapedPedal => Rule::ReleaseEvery,
            GateKind::FutureReleaseDropped => Rule::Deadman,
        })
    }
}

trait Gate {
    fn tick(&mut self, input: &TickInput<'_>) -> TickOutput;
    fn drain(&mut self, out: &mut Vec<SafetyEvent>);
    /// The arm commands the last tick approved.
    fn approved(&self) -> &[RobotCommand];
    fn shutdown(&mut self, now: Timestamp, robot: Option<&RobotState>) -> GateCommand;
}

struct RealGate(SafetyGate);

impl Gate for RealGate {
    fn tick(&mut self, input: &TickInput<'_>) -> TickOutput {
        self.0.tick(input)
    }
    fn drain(&mut self, out: &mut Vec<SafetyEvent>) {
        out.extend(self.0.drain_events());
    }
    fn approved(&self) -> &[RobotCommand] {
        self.0.approved_commands()
    }
    fn shutdown(&mut self, now: Timestamp, robot: Option<&RobotState>) -> GateCommand {
        self.0.shutdown(now, robot)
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
    fn approved(&self) -> &[RobotCommand] {
        &[]
    }
    fn shutdown(&mut self, _now: Timestamp, robot: Option<&RobotState>) -> GateCommand {
        GateCommand::Hold(robot.map(measured_target))
    }
}

/// Wraps the real gate and breaks one thing. Its buffers are reused, so a mutant allocates
/// per tick no more than the real gate does (except `Allocating`).
struct MutantGate {
    kind: GateKind,
    gate: SafetyGate,
    events: Vec<SafetyEvent>,
    approved: Vec<RobotCommand>,
    deadman: Vec<DeadmanSample>,
    /// `TimeoutResumes`: sources whose heartbeat was lost last tick.
    lost: Vec<DeadmanSource>,
    prev_now: Option<Timestamp>,
    /// `SnapshotFreshness`: the robot state as the mutant shows it to the gate.
    robot: Option<RobotState>,
}

impl Gate for MutantGate {
    fn tick(&mut self, input: &TickInput<'_>) -> TickOutput {
        let first_event = self.events.len();
        let was_fault = self.gate.state() == GateState::Fault;
        let armed = self.gate.policy().map(|p| p.id);
        let with_candidate = |f: &dyn Fn(&mut ExecutedTarget)| {
            input.candidate.map(|c| {
                let mut c = *c;
                f(&mut c);
                c
            })
        };
        let mut out = match self.kind {
            GateKind::AutoAck if was_fault => {
                let mut requests = vec![Request::AcknowledgeFault];
                requests.extend_from_slice(input.requests);
                self.gate.tick(&TickInput {
                    requests: &requests,
                    ..*input
                })
            }
            GateKind::NoDiscard => {
                let now = input.now;
                let faked =
                    with_candidate(&|c| c.oldest_observed_at = c.oldest_observed_at.max(now));
                let mut out = self.gate.tick(&TickInput {
                    candidate: faked.as_ref(),
                    ..*input
                });
                out.reset_execution = false;
                out
            }
            GateKind::ExtraTicks => self.gate.tick(&TickInput {
                scheduled: true,
                ..*input
            }),
            GateKind::TeleopOtherArm => {
                let swapped = input.teleop.map(|g| TeleopGoal {
                    psm1: g.psm2,
                    psm2: g.psm1,
                    sampled_at: g.sampled_at,
                });
                self.gate.tick(&TickInput {
                    teleop: swapped.as_ref(),
                    ..*input
                })
            }
            GateKind::NewestOnly => {
                let faked = with_candidate(&|c| c.oldest_observed_at = c.newest_observed_at);
                self.gate.tick(&TickInput {
                    candidate: faked.as_ref(),
                    ..*input
                })
            }
            GateKind::TimeoutResumes if !self.lost.is_empty() => {
                // "Released" just before now: later than the lost held sample.
                let at = self.prev_now.unwrap_or(input.now);
                self.deadman.clear();
                self.deadman.extend_from_slice(input.deadman);
                for source in self.lost.drain(..) {
                    self.deadman.push(DeadmanSample {
                        source,
                        held: false,
                        sampled_at: at,
                    });
                }
                self.gate.tick(&TickInput {
                    deadman: &self.deadman,
                    ..*input
                })
            }
            GateKind::LostFailure => self.gate.tick(&TickInput {
                policy_error: input.policy_error.filter(|_| input.candidate.is_none()),
                ..*input
            }),
            GateKind::SnapshotFreshness => {
                match (input.robot, self.robot.as_mut()) {
                    (Some(r), Some(mine)) => mine.clone_from(r),
                    (Some(r), None) => self.robot = Some(r.clone()),
                    (None, _) => self.robot = None,
                }
                if let Some(r) = self.robot.as_mut() {
                    r.arms.psm1.measured_at = r.received_at;
                    r.arms.psm2.measured_at = r.received_at;
                }
                self.gate.tick(&TickInput {
                    robot: self.robot.as_ref(),
                    ..*input
                })
            }
            GateKind::SkewBlind => {
                let faked = with_candidate(&|c| c.max_frames_span_s = 0.0);
                self.gate.tick(&TickInput {
                    candidate: faked.as_ref(),
                    ..*input
                })
            }
            GateKind::HoldOnce => self.gate.tick(&TickInput {
                hold_refused: false,
                ..*input
            }),
            GateKind::IgnoreMotionRefused => self.gate.tick(&TickInput {
                motion_refused: false,
                ..*input
            }),
            GateKind::RampHidesDeviation => match (input.candidate, input.shaped) {
                (Some(c), Some(shaped)) => {
                    let faked = ExecutedTarget {
                        target: *shaped,
                        ..*c
                    };
                    self.gate.tick(&TickInput {
                        candidate: Some(&faked),
                        shaped: None,
                        ..*input
                    })
                }
                _ => self.gate.tick(input),
            },
            GateKind::FutureReleaseDropped => {
                let now = input.now;
                self.deadman.clear();
                self.deadman.extend(
                    input
                        .deadman
                        .iter()
                        .copied()
                        .filter(|s| s.held || s.sampled_at.seconds_since(now) <= FUTURE_TOL_S),
                );
                self.gate.tick(&TickInput {
                    deadman: &self.deadman,
                    ..*input
                })
            }
            GateKind::AnyPolicy => {
                let faked = with_candidate(&|c| c.policy = armed);
                self.gate.tick(&TickInput {
                    candidate: faked.as_ref(),
                    ..*input
                })
            }
            GateKind::Allocating => {
                std::hint::black_box(Vec::<u64>::with_capacity(4));
                self.gate.tick(input)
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
            GateKind::TimeoutResumes => {
                for e in new_events {
                    if let EventKind::DeadmanAwaitingRelease { source } = e.kind {
                        self.lost.push(source);
                    }
                }
            }
            _ => {}
        }
        self.approved.clear();
        self.approved
            .extend_from_slice(self.gate.approved_commands());
        if self.kind == GateKind::ArmCmdInFault && was_fault {
            for r in input.requests {
                if let Request::ArmCommand { arm, command } = *r
                    && matches!(
                        command,
                        ArmCommand::Enable | ArmCommand::Disable | ArmCommand::Home
                    )
                {
                    let c = RobotCommand { arm, command };
                    if !self.approved.contains(&c) {
                        self.approved.push(c);
                    }
                }
            }
        }
        self.prev_now = Some(input.now);
        out
    }
    fn drain(&mut self, out: &mut Vec<SafetyEvent>) {
        out.append(&mut self.events);
    }
    fn approved(&self) -> &[RobotCommand] {
        &self.approved
    }
    fn shutdown(&mut self, now: Timestamp, robot: Option<&RobotState>) -> GateCommand {
        let command = self.gate.shutdown(now, robot);
        if self.kind == GateKind::SilentStop {
            self.gate.drain_events().for_each(drop);
            return GateCommand::None;
        }
        self.events.extend(self.gate.drain_events());
        command
    }
}

fn build_gate(kind: GateKind, cfg: &SafetyConfig) -> Box<dyn Gate> {
    let gate = SafetyGate::new(kind.gate_config(cfg)).expect("valid config");
    match kind {
        GateKind::Real | GateKind::Loose(_) | GateKind::PerTickSteps | GateKind::TapedPedal => {
            Box::new(RealGate(gate))
        }
        GateKind::Naive => Box::new(NaiveGate),
        _ => Box::new(MutantGate {
            kind,
            gate,
            events: Vec::with_capacity(64),
            approved: Vec::with_capacity(8),
            deadman: Vec::with_capacity(64),
            lost: Vec::with_capacity(8),
            prev_now: None,
            robot: None,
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
    /// Samples are not taken during `dropped` stalls (a frozen input thread); during `queued`
    /// stalls they are taken but delivered together when the stall ends (a blocked channel:
    /// a burst of old samples). During `taped` intervals the source reads "held" whatever the
    /// surgeon does (a pedal taped down, a key weighed down). A release sampled in one of the
    /// `future` windows `(from, to, offset)` is stamped `offset` ahead (a clock glitch between
    /// threads).
    #[allow(clippy::too_many_arguments)]
    fn new(
        rng: &mut Rng,
        source: DeadmanSource,
        toggles: &Toggles,
        dropped: &[(f64, f64)],
        queued: &[(f64, f64)],
        taped: &[(f64, f64)],
        future: &[(f64, f64, f64)],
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
            if !in_any(dropped, t) {
                // The UI thread's clock reading may be a little off the loop's.
                let skew = rng.range(-0.001, 0.0015);
                let delay = if rng.chance(0.06) {
                    rng.range(0.01, 0.05)
                } else {
                    rng.range(0.0, 0.004)
                };
                let arrive = match queued.iter().find(|&&(a, b)| t >= a && t < b) {
                    Some(&(_, end)) => end + rng.range(0.0, 0.003),
                    None => t + delay,
                };
                let held = toggles.held(t) || in_any(taped, t);
                let stamp = match future.iter().find(|&&(a, b, _)| t >= a && t < b) {
                    Some(&(_, _, ahead)) if !held => t + ahead,
                    _ => t + skew,
                };
                samples.push((
                    arrive,
                    DeadmanSample {
                        source,
                        held,
                        sampled_at: ts(stamp),
                    },
                ));
            }
            t += period + rng.range(-jitter, jitter);
        }
        samples.sort_by(|a, b| a.0.total_cmp(&b.0));
        Self { samples, next: 0 }
    }

    /// When the first release sample still to be delivered arrives, if before `until`.
    fn next_release_arrival(&self, until: f64) -> Option<f64> {
        self.samples[self.next..]
            .iter()
            .take_while(|(arrive, _)| *arrive < until)
            .find(|(_, s)| !s.held)
            .map(|(arrive, _)| *arrive)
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

/// An arm that keeps moving after it accepted a hold.
#[derive(Clone, Copy)]
struct Drift {
    arm: ArmId,
    velocity_m_per_s: Vector3<f64>,
    from: f64,
    to: f64,
}

/// What the robot had reported at one moment (a policy reads its anchor from it).
#[derive(Clone, Copy)]
struct Reported {
    received_at: Timestamp,
    measured_at: Bimanual<Timestamp>,
    pose: BimanualTarget,
}

/// The world's faults of the robot itself.
struct RobotFaults {
    problems: Vec<ArmProblemInjection>,
    /// One arm's topic stalls: its measurement (pose and time) stops updating.
    arm_stalls: Vec<(ArmId, f64, f64)>,
    /// The backend refuses holds.
    refuse_holds: Vec<(f64, f64)>,
    /// The backend refuses motion commands (servo, teleoperation) throughout these intervals,
    /// and any one of them with this chance.
    refuse_motion: Vec<(f64, f64)>,
    p_refuse_motion: f64,
    drift: Option<Drift>,
}

struct FakeRobot {
    goal: BimanualTarget,
    state: Option<RobotState>,
    history: VecDeque<Reported>,
    noise_m: f64,
    noise_rad: f64,
    /// The last command it accepted was a hold.
    holding: bool,
    last_produced: Option<f64>,
    disabled: Bimanual<bool>,
    homing_until: Bimanual<f64>,
}

impl FakeRobot {
    fn produce(
        &mut self,
        now_s: f64,
        rng: &mut Rng,
        faults: &RobotFaults,
        operator_present: Option<bool>,
    ) -> bool {
        let dt = now_s - self.last_produced.unwrap_or(now_s);
        self.last_produced = Some(now_s);
        let mut drifted = false;
        if let Some(d) = faults.drift
            && self.holding
            && now_s >= d.from
            && now_s < d.to
        {
            self.goal.get_mut(d.arm).camera_from_tool.translation.vector += d.velocity_m_per_s * dt;
            drifted = true;
        }
        let measured_at = ts(now_s - 0.0004);
        let previous = self.state.take();
        let mut arm_state = |arm: ArmId, goal: &ArmTarget| {
            if let Some(prev) = &previous
                && faults
                    .arm_stalls
                    .iter()
                    .any(|&(a, from, to)| a == arm && now_s >= from && now_s < to)
            {
                return prev.arms.get(arm).clone();
            }
            let pose = goal.camera_from_tool;
            let p = pose.translation.vector + rng.gauss3() * self.noise_m;
            let r = UnitQuaternion::from_scaled_axis(rng.gauss3() * self.noise_rad) * pose.rotation;
            let mut s = ArmState {
                measured_camera_from_tool: pose_from_parts(p, r),
                measured_jaw_rad: goal.jaw_rad + rng.gauss() * 1e-4,
                setpoint_camera_from_tool: Some(pose),
                operating_state: if *self.disabled.get(arm) {
                    OperatingState::Disabled
                } else {
                    OperatingState::Enabled
                },
                is_homed: true,
                is_busy: now_s < *self.homing_until.get(arm),
                measured_at,
                errors: Vec::new(),
                warnings: Vec::new(),
            };
            for pr in &faults.problems {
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
        self.history.push_back(Reported {
            received_at: state.received_at,
            measured_at: state.arms.as_ref().map(|_, a| a.measured_at),
            pose: measured_target(&state),
        });
        while self.history.len() > 200 {
            self.history.pop_front();
        }
        self.state = Some(state);
        drifted
    }

    /// What the robot had reported closest to `t`.
    fn nearest(&self, t: Timestamp) -> Option<Reported> {
        self.history
            .iter()
            .min_by(|a, b| {
                t.seconds_since(a.received_at)
                    .abs()
                    .total_cmp(&t.seconds_since(b.received_at).abs())
            })
            .copied()
    }

    /// Applies the gate's command; `false` when the backend refused it (a hold while
    /// `refuse_hold`, a servo or teleoperation command while `refuse_motion`).
    fn apply(&mut self, command: &GateCommand, refuse_hold: bool, refuse_motion: bool) -> bool {
        let Some(state) = &self.state else {
            return true;
        };
        let ready = |arm: ArmId| {
            let s = state.arms.get(arm);
            s.operating_state == OperatingState::Enabled && s.errors.is_empty() && !s.is_busy
        };
        let measured = measured_target(state);
        let new_goal: Bimanual<Option<ArmTarget>> = match command {
            GateCommand::None => return true,
            GateCommand::Hold(_) if refuse_hold => return false,
            GateCommand::Servo(_) | GateCommand::Teleop(_) if refuse_motion => return false,
            GateCommand::Servo(t) => {
                self.holding = false;
                t.map(|_, a| Some(a))
            }
            GateCommand::Teleop(t) => {
                self.holding = false;
                *t
            }
            GateCommand::Hold(h) => {
                self.holding = true;
                h.unwrap_or(measured).map(|_, a| Some(a))
            }
        };
        for arm in ArmId::ALL {
            if let Some(g) = new_goal.get(arm)
                && ready(arm)
                && arm_finite(g)
            {
                *self.goal.get_mut(arm) = *g;
            }
        }
        true
    }

    /// An enable, disable or home the gate approved.
    fn apply_arm_command(&mut self, c: &RobotCommand, now_s: f64, rng: &mut Rng) {
        match c.command {
            ArmCommand::Enable => *self.disabled.get_mut(c.arm) = false,
            ArmCommand::Disable => *self.disabled.get_mut(c.arm) = true,
            ArmCommand::Home => *self.homing_until.get_mut(c.arm) = now_s + rng.range(0.05, 0.3),
            ArmCommand::Hold | ArmCommand::ServoCp { .. } => {}
        }
        // Enabling or homing an arm ends its hold.
        self.holding = false;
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
    /// When each arm's anchor pose was measured.
    anchor_at: Bimanual<Timestamp>,
    /// Newest minus oldest capture of the frames the query used.
    frames_span_s: f64,
    policy: PolicyId,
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

/// What the operator wants a teleoperated arm to do.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum TeleopKind {
    /// A goal within a few millimetres.
    Near,
    /// A goal centimetres away (and rotated, the jaw far off): stepped at the speed limit.
    Far,
    /// A goal past the workspace boundary.
    OutOfWorkspace,
    /// A goal with a NaN in it.
    NonFinite,
}

/// One clutch-in: goals for one or both arms, sampled at 60 Hz while the input thread runs.
struct TeleopSession {
    arms: [bool; 2],
    kind: TeleopKind,
    start: BimanualTarget,
    offset: [Vector3<f64>; 2],
    rotation: [Vector3<f64>; 2],
    jaw: [f64; 2],
    until: f64,
    /// The input thread stalls: no new goals (they go stale).
    stall: Option<(f64, f64)>,
}

impl TeleopSession {
    fn new(t: f64, robot: &RobotState, ws: &Workspace, touch: bool, rng: &mut Rng) -> Self {
        let kind = if touch {
            TeleopKind::Near
        } else {
            match rng.below(10) {
                0..=2 => TeleopKind::Near,
                3..=6 => TeleopKind::Far,
                7 | 8 => TeleopKind::OutOfWorkspace,
                _ => TeleopKind::NonFinite,
            }
        };
        let first = rng.below(2);
        let both = rng.chance(0.2);
        let arms = [first == 0 || both, first == 1 || both];
        let start = measured_target(robot);
        let mut offset = [Vector3::zeros(); 2];
        let mut rotation = [Vector3::zeros(); 2];
        let mut jaw = [0.0; 2];
        for (i, arm) in ArmId::ALL.iter().enumerate() {
            let p = start.get(*arm).camera_from_tool.translation.vector;
            offset[i] = match kind {
                TeleopKind::Near | TeleopKind::NonFinite => rng.unit3() * rng.range(0.0003, 0.003),
                TeleopKind::Far => rng.unit3() * rng.range(0.02, 0.05),
                TeleopKind::OutOfWorkspace => {
                    let (d, dir) = nearest_exit(ws, &p);
                    dir * (d + rng.range(0.005, 0.02))
                }
            };
            let (angle, jaw_change) = match kind {
                TeleopKind::Near | TeleopKind::NonFinite => (rng.range(0.0, 0.05), 0.05),
                TeleopKind::Far | TeleopKind::OutOfWorkspace => (rng.range(0.05, 0.5), 1.2),
            };
            rotation[i] = rng.unit3() * angle;
            jaw[i] = rng.range(-jaw_change, jaw_change);
        }
        let until = t + if touch {
            rng.range(0.05, 0.3)
        } else {
            rng.range(0.15, 0.8)
        };
        let stall = rng.chance(0.35).then(|| {
            let a = rng.range(t, until);
            (a, a + rng.range(0.05, 0.35))
        });
        Self {
            arms,
            kind,
            start,
            offset,
            rotation,
            jaw,
            until,
            stall,
        }
    }

    fn goal(&self, sampled_at: Timestamp, rng: &mut Rng) -> TeleopGoal {
        let glitch = rng.chance(0.02);
        let arm_goal = |i: usize| {
            if !self.arms[i] {
                return None;
            }
            let s = self.start.get(ArmId::ALL[i]);
            let mut p = s.camera_from_tool.translation.vector + self.offset[i];
            if self.kind == TeleopKind::NonFinite || glitch {
                p.x = f64::NAN;
            }
            let r =
                UnitQuaternion::from_scaled_axis(self.rotation[i]) * s.camera_from_tool.rotation;
            Some(ArmTarget::new(
                pose_from_parts(p, r),
                s.jaw_rad + self.jaw[i],
            ))
        };
        TeleopGoal {
            psm1: arm_goal(0),
            psm2: arm_goal(1),
            sampled_at,
        }
    }
}

/// The operator's teleoperation input: sessions from Idle, and touches of the master while a
/// policy is engaged (which the gate must ignore).
struct Teleoperator {
    /// Chance that an Idle period begins with a teleoperation session.
    p_session: f64,
    /// Chance per engaged tick of touching the master.
    p_touch: f64,
    session: Option<TeleopSession>,
    pending_start: Option<f64>,
    was_idle: bool,
    goal: Option<TeleopGoal>,
    next_sample: f64,
    clear_at: Option<f64>,
}

impl Teleoperator {
    /// The operator is (about to be) teleoperating, so does not arm a policy.
    fn busy(&self) -> bool {
        self.session.is_some() || self.pending_start.is_some()
    }

    /// The newest goal the loop has, after time `t`.
    fn update(
        &mut self,
        t: f64,
        state: GateState,
        robot: Option<&RobotState>,
        ws: &Workspace,
        rng: &mut Rng,
        stats: &mut Stats,
    ) -> Option<TeleopGoal> {
        let idle = state == GateState::Idle;
        if idle && !self.was_idle && self.session.is_none() && rng.chance(self.p_session) {
            self.pending_start = Some(t + rng.range(0.0, 0.08));
        }
        self.was_idle = idle;
        let mut start = None;
        if self.pending_start.is_some_and(|at| t >= at) {
            self.pending_start = None;
            start = Some(false);
        } else if self.session.is_none()
            && state.policy_engaged()
            && self.p_touch > 0.0
            && rng.chance(self.p_touch)
        {
            start = Some(true);
        }
        if let (Some(touch), Some(r)) = (start, robot) {
            let s = TeleopSession::new(t, r, ws, touch, rng);
            stats.inject(match (touch, s.kind) {
                (true, _) => "teleop_touch_while_engaged",
                (_, TeleopKind::Near) => "teleop_near",
                (_, TeleopKind::Far) => "teleop_far",
                (_, TeleopKind::OutOfWorkspace) => "teleop_out_of_workspace",
                (_, TeleopKind::NonFinite) => "teleop_non_finite",
            });
            if s.stall.is_some() {
                stats.inject("teleop_input_stall");
            }
            self.session = Some(s);
            self.next_sample = t;
        }
        if self.session.as_ref().is_some_and(|s| t >= s.until) {
            self.session = None;
            self.clear_at = Some(t + rng.range(0.1, 0.8));
        }
        match &self.session {
            Some(s) => {
                let stalled = s.stall.is_some_and(|(a, b)| t >= a && t < b);
                if !stalled && t >= self.next_sample {
                    self.goal = Some(s.goal(ts(t - rng.range(0.0, 0.003)), rng));
                    self.next_sample = t + 1.0 / 60.0 + rng.range(-0.002, 0.002);
                }
            }
            None => {
                if self.clear_at.is_some_and(|c| t >= c) {
                    self.goal = None;
                    self.clear_at = None;
                }
            }
        }
        self.goal
    }
}

struct Operator {
    policy: PolicyInfo,
    arm_due: Option<f64>,
    ack_due: Option<f64>,
    enable_due: Option<f64>,
    never_ack: bool,
    estops: Vec<f64>,
    spurious: f64,
    /// Chance per tick of an enable/disable/home request (any state; more in Fault).
    p_arm_command: f64,
    p_arm_command_fault: f64,
}

impl Operator {
    #[allow(clippy::too_many_arguments)]
    fn requests(
        &mut self,
        t: f64,
        prev_t: f64,
        state: GateState,
        teleoperating: bool,
        robot: Option<&RobotState>,
        rng: &mut Rng,
    ) -> Vec<Request> {
        let mut r = Vec::new();
        if state == GateState::Idle && !teleoperating {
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
        // At most one arm command per tick: re-enable an arm this operator disabled, or a
        // random one.
        let disabled = robot.and_then(|rs| {
            rs.arms
                .iter()
                .find(|(_, a)| a.operating_state == OperatingState::Disabled)
                .map(|(arm, _)| arm)
        });
        let mut arm_command = None;
        match disabled {
            Some(arm) if matches!(state, GateState::Idle | GateState::Disconnected) => {
                let due = *self.enable_due.get_or_insert(t + rng.range(0.05, 0.3));
                if t >= due {
                    arm_command = Some((arm, ArmCommand::Enable));
                    self.enable_due = None;
                }
            }
            _ => self.enable_due = None,
        }
        let p = if state == GateState::Fault {
            self.p_arm_command_fault
        } else {
            self.p_arm_command
        };
        if arm_command.is_none() && p > 0.0 && rng.chance(p) {
            let x = rng.unit();
            let command = if x < 0.4 {
                ArmCommand::Home
            } else if x < 0.65 {
                ArmCommand::Enable
            } else if x < 0.9 {
                ArmCommand::Disable
            } else {
                ArmCommand::Hold
            };
            arm_command = Some((ArmId::ALL[rng.below(2)], command));
        }
        if let Some((arm, command)) = arm_command {
            let at = rng.below(r.len() + 1);
            r.insert(at, Request::ArmCommand { arm, command });
        }
        r
    }
}

// ---------------------------------------------------------------------------------------------
// Which chunks a target was made from: the harness's own account
// ---------------------------------------------------------------------------------------------

/// The chunks the harness pushed into its executor since the last reset, and which of them an
/// ensembled target averages: the ones whose grid steps cover the servo time (ACT ensembling
/// on the grid of the first chunk since the reset, interpolated between the two neighbouring
/// steps), less those past the executor's age limit.
struct ChunkLedger {
    ensembling: bool,
    step_s: f64,
    max_age_s: Option<f64>,
    epoch: Option<Timestamp>,
    /// `(sequence, observed_at, length)`, in push order.
    chunks: Vec<(u64, Timestamp, usize)>,
}

impl ChunkLedger {
    fn reset(&mut self) {
        self.epoch = None;
        self.chunks.clear();
    }

    fn pushed(&mut self, sequence: u64, observed_at: Timestamp, len: usize) {
        self.epoch.get_or_insert(observed_at);
        self.chunks.push((sequence, observed_at, len));
    }

    fn expired(&self, observed_at: Timestamp, now: Timestamp) -> bool {
        self.max_age_s
            .is_some_and(|limit| now.seconds_since(observed_at) > limit)
    }

    /// The contributors at `now` (sequence numbers into `out`), and how many chunks covering
    /// the same steps were left out as expired. Receding horizon: the one chunk `executing`.
    fn contributors(&self, now: Timestamp, executing: u64, out: &mut Vec<u64>) -> u64 {
        out.clear();
        if !self.ensembling {
            if self.chunks.iter().any(|c| c.0 == executing) {
                out.push(executing);
            }
            return 0;
        }
        let Some(epoch) = self.epoch else {
            return 0;
        };
        let u = now.seconds_since(epoch) / self.step_s;
        if u < -1e-9 {
            return 0;
        }
        let u = u.max(0.0);
        let s0 = u.floor() as i64;
        let alpha = u - s0 as f64;
        let covers = |&(_, at, len): &(u64, Timestamp, usize), s: i64| {
            let j = s - (at.seconds_since(epoch) / self.step_s).round() as i64;
            j >= 0 && j < len as i64
        };
        let mut left_out = 0;
        let mut add = |s: i64, out: &mut Vec<u64>| {
            let mut any = false;
            for c in &self.chunks {
                if covers(c, s) {
                    if self.expired(c.1, now) {
                        left_out += 1;
                    } else {
                        any = true;
                        if !out.contains(&c.0) {
                            out.push(c.0);
                        }
                    }
                }
            }
            any
        };
        if !add(s0, out) {
            out.clear();
            return 0;
        }
        // Between two grid steps the next step's predictions count too (when it has any).
        if alpha > 0.0 {
            add(s0 + 1, out);
        }
        left_out
    }
}

/// Compares the executor's account of a target's contributors with the harness's.
fn provenance_mismatch(c: &ExecutedTarget, records: &[ChunkRecord]) -> Option<String> {
    let oldest = records.iter().map(|r| r.observed_at).min()?;
    let newest = records.iter().map(|r| r.observed_at).max()?;
    let span = records.iter().map(|r| r.frames_span_s).fold(0.0, f64::max);
    let skew = records
        .iter()
        .flat_map(|r| {
            ArmId::ALL
                .iter()
                .map(|a| r.anchor_at.get(*a).seconds_since(r.observed_at).abs())
        })
        .fold(0.0, f64::max);
    let first = records.first()?.policy;
    let policy = records.iter().all(|r| r.policy == first).then_some(first);
    let mut why = Vec::new();
    if c.oldest_observed_at != oldest {
        why.push(format!(
            "oldest observed {:.4} s, harness {:.4} s",
            secs(c.oldest_observed_at),
            secs(oldest)
        ));
    }
    if c.newest_observed_at != newest {
        why.push(format!(
            "newest observed {:.4} s, harness {:.4} s",
            secs(c.newest_observed_at),
            secs(newest)
        ));
    }
    if (c.max_frames_span_s - span).abs() > 1e-12 || (c.max_anchor_skew_s - skew).abs() > 1e-9 {
        why.push(format!(
            "span/skew {:.4}/{:.4} s, harness {span:.4}/{skew:.4} s",
            c.max_frames_span_s, c.max_anchor_skew_s
        ));
    }
    if c.policy != policy {
        why.push(format!("policy {:?}, harness {policy:?}", c.policy));
    }
    (!why.is_empty()).then(|| why.join("; "))
}

// ---------------------------------------------------------------------------------------------
// The oracle
// ---------------------------------------------------------------------------------------------

/// One source as the oracle sees it: every sample that has reached the control loop.
struct SourceView {
    /// The newest sample by `sampled_at` (a tie: "released").
    newest: Option<(Timestamp, bool)>,
    /// The held sample whose heartbeat was lost; cleared by a release sampled after it.
    lost_at: Option<Timestamp>,
    /// `held_strict` this tick.
    strict: bool,
    /// Not freshly held at some tick since the gate last began holding (or armed). Kept with
    /// the lenient view (released whenever not strictly held).
    released_since_hold: bool,
}

impl Default for SourceView {
    fn default() -> Self {
        Self {
            newest: None,
            lost_at: None,
            strict: false,
            released_since_hold: true,
        }
    }
}

impl SourceView {
    /// Folds in one sample; `true` when it was a release stamped ahead of the clock (counted
    /// as sampled now).
    fn feed(&mut self, s: &DeadmanSample, now: Timestamp) -> bool {
        // A "held" stamped ahead of the clock is refused, not kept: it would otherwise count
        // later. A release is never thrown away: stamped ahead, it counts from now.
        let mut sampled_at = s.sampled_at;
        let ahead = sampled_at.seconds_since(now) > FUTURE_TOL_S;
        if ahead {
            if s.held {
                return false;
            }
            sampled_at = now;
        }
        if !s.held && self.lost_at.is_some_and(|lost| sampled_at > lost) {
            self.lost_at = None;
        }
        let replaces = match self.newest {
            None => true,
            Some((at, held)) => sampled_at > at || (sampled_at == at && held && !s.held),
        };
        if replaces {
            self.newest = Some((sampled_at, s.held));
        }
        ahead
    }

    /// Freshly held by a margin the gate cannot disagree with (after `evaluate`): the view
    /// for rules that require the gate to REFUSE something while a source is held, so the
    /// slack stays in the gate's favour.
    fn held_strict(&self, now: Timestamp, timeout_s: f64) -> bool {
        match self.newest {
            Some((at, true)) if self.lost_at.is_none() => {
                let age = now.seconds_since(at);
                age >= -FUTURE_TOL_S + EPS && age <= timeout_s - EPS
            }
            _ => false,
        }
    }

    /// Whether the newest sample says "held" and is fresh. A stale "held" newest sample marks
    /// the heartbeat lost (returns `true` in the second place when that happens now).
    fn evaluate(&mut self, now: Timestamp, timeout_s: f64) -> (bool, bool) {
        match self.newest {
            Some((at, true)) => {
                let age = now.seconds_since(at);
                let newly_lost = self.lost_at.is_none() && age > timeout_s + EPS;
                if newly_lost {
                    self.lost_at = Some(at);
                }
                (fresh_age(age, timeout_s), newly_lost)
            }
            _ => (false, false),
        }
    }
}

/// What happened on one tick, from the harness's side.
struct Observed<'a> {
    now: Timestamp,
    scheduled: bool,
    robot: Option<&'a RobotState>,
    deadman: &'a [DeadmanSample],
    frames: &'a [(CameraId, Timestamp)],
    candidate: Option<&'a ExecutedTarget>,
    /// For a servo: the harness's records of the chunks the target was made from.
    contributors: &'a [ChunkRecord],
    /// For a servo: how the executor's account of them differs from the harness's.
    provenance_mismatch: Option<&'a str>,
    requests: &'a [Request],
    policy_error: bool,
    teleop: Option<&'a TeleopGoal>,
    /// The robot refused the hold sent last tick (what the loop fed the gate).
    hold_refused: bool,
    /// The robot refused the motion command sent last tick (what the loop fed the gate).
    motion_refused: bool,
    /// The resume blend's target, passed to the gate in place of the candidate's own.
    shaped: Option<&'a BimanualTarget>,
    approved: &'a [RobotCommand],
    /// What the gate logged this tick (only to learn which requests it accepted).
    events: &'a [SafetyEvent],
    out: &'a TickOutput,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum CommandKind {
    None,
    Servo,
    Teleop,
    Hold,
}

fn kind_of(c: &GateCommand) -> CommandKind {
    match c {
        GateCommand::None => CommandKind::None,
        GateCommand::Servo(_) => CommandKind::Servo,
        GateCommand::Teleop(_) => CommandKind::Teleop,
        GateCommand::Hold(_) => CommandKind::Hold,
    }
}

/// The limits the oracle checks (the schedule's config, not the gate's).
#[derive(Clone, Copy)]
struct Limits {
    period_s: f64,
    deadman_timeout_s: f64,
    max_step: [f64; 3],
    max_speed: [f64; 3],
    max_deviation_translation_m: f64,
    max_deviation_rotation_rad: f64,
    workspace: Workspace,
    jaw_range_rad: [f64; 2],
    max_frame_age_s: f64,
    max_anchor_skew_s: f64,
    max_frame_skew_s: f64,
    max_chunk_age_s: f64,
    max_state_age_s: f64,
    teleop_timeout_s: f64,
    hold_settle_s: f64,
    hold_drift_m: f64,
}

impl Limits {
    fn of(c: &SafetyConfig) -> Self {
        Self {
            period_s: c.control_period_s,
            deadman_timeout_s: c.deadman_timeout_s,
            max_step: [
                c.max_step_translation_m,
                c.max_step_rotation_rad,
                c.max_step_jaw_rad,
            ],
            max_speed: [
                c.max_speed_translation_m_per_s,
                c.max_speed_rotation_rad_per_s,
                c.max_speed_jaw_rad_per_s,
            ],
            max_deviation_translation_m: c.max_deviation_translation_m,
            max_deviation_rotation_rad: c.max_deviation_rotation_rad,
            workspace: c.workspace,
            jaw_range_rad: c.jaw_range_rad,
            max_frame_age_s: c.max_frame_age_s,
            max_anchor_skew_s: c.max_anchor_skew_s,
            max_frame_skew_s: c.max_frame_skew_s,
            max_chunk_age_s: c.max_chunk_age_s,
            max_state_age_s: c.max_state_age_s,
            teleop_timeout_s: c.teleop_timeout_s,
            hold_settle_s: c.hold_settle_s,
            hold_drift_m: c.hold_drift_m,
        }
    }

    /// What one command may change (translation, rotation, jaw) `interval_s` after the last
    /// motion command; `None`: there was none, only the per-step caps apply.
    fn allowance(&self, interval_s: Option<f64>) -> [f64; 3] {
        match interval_s {
            None => self.max_step,
            Some(dt) => {
                let dt = dt.max(0.0);
                [0, 1, 2].map(|i| (self.max_speed[i] * dt).min(self.max_step[i]))
            }
        }
    }

    fn teleop_goal_fresh(&self, goal: Option<&TeleopGoal>, now: Timestamp) -> bool {
        goal.is_some_and(|g| {
            (g.psm1.is_some() || g.psm2.is_some())
                && fresh_age(now.seconds_since(g.sampled_at), self.teleop_timeout_s)
        })
    }
}

/// A set of gate states (the states the gate may be in while it handles one request).
#[derive(Clone, Copy, PartialEq, Eq)]
struct States(u8);

impl States {
    fn bit(s: GateState) -> u8 {
        1 << GateState::ALL.iter().position(|x| *x == s).unwrap_or(0)
    }
    fn one(s: GateState) -> Self {
        Self(Self::bit(s))
    }
    fn has(self, s: GateState) -> bool {
        self.0 & Self::bit(s) != 0
    }
    fn with(self, s: GateState) -> Self {
        Self(self.0 | Self::bit(s))
    }
    fn without(self, s: GateState) -> Self {
        Self(self.0 & !Self::bit(s))
    }
}

/// An accepted hold being watched for drift, as the spec describes it.
#[derive(Clone, Copy)]
struct DriftWatch {
    sent_at: Timestamp,
    settled_m: Option<Bimanual<Vector3<f64>>>,
}

struct Oracle {
    lim: Limits,
    cameras: Vec<CameraId>,
    policy: PolicyId,
    sources: Vec<(DeadmanSource, SourceView)>,
    /// Every configured source's newest sample is a fresh "held".
    held: bool,
    /// `held`, and no source is waiting for a release after a lost heartbeat.
    effective: bool,
    last_press: Option<Timestamp>,
    last_arm: Option<Timestamp>,
    prev_now: Timestamp,
    prev_state: GateState,
    prev_command: CommandKind,
    /// The Running or Teleop episode in progress, the last target sent to each arm in it and
    /// when the last motion command of it was sent.
    episode: Option<GateState>,
    episode_last: Bimanual<Option<ArmTarget>>,
    episode_last_at: Option<Timestamp>,
    /// The last motion command of any episode.
    last_motion_at: Option<Timestamp>,
    latched: bool,
    ack_seen: bool,
    /// A hold sent then was refused, and since then no hold was accepted and nothing ended the
    /// gate's watch of it (a motion command, an approved arm command, a fault).
    refused_since: Option<Timestamp>,
    /// The last hold sent was refused and nothing has ended the gate's watch of it since.
    hold_unaccepted: bool,
    drift_watch: Option<DriftWatch>,
    /// The last tick's requests ended the gate's watch of a hold (an approved arm command, an
    /// accepted acknowledgement, an accepted arm): a hold sent in it is not watched.
    prev_watch_cleared: bool,
    /// A servo the robot refused was followed by a hold at this time; no servo until a press
    /// after it.
    refused_motion_at: Option<Timestamp>,
    counters: BTreeMap<&'static str, u64>,
}

impl Oracle {
    fn new(cfg: &SafetyConfig, cameras: &[CameraId], policy: PolicyId) -> Self {
        Self {
            lim: Limits::of(cfg),
            cameras: cameras.to_vec(),
            policy,
            sources: cfg
                .deadman_sources
                .iter()
                .map(|s| (*s, SourceView::default()))
                .collect(),
            held: false,
            effective: false,
            last_press: None,
            last_arm: None,
            prev_now: Timestamp::ZERO,
            prev_state: GateState::Disconnected,
            prev_command: CommandKind::None,
            episode: None,
            episode_last: Bimanual::default(),
            episode_last_at: None,
            last_motion_at: None,
            latched: false,
            ack_seen: false,
            refused_since: None,
            hold_unaccepted: false,
            drift_watch: None,
            prev_watch_cleared: false,
            refused_motion_at: None,
            counters: BTreeMap::new(),
        }
    }

    fn bump(&mut self, what: &'static str, yes: bool) {
        if yes {
            *self.counters.entry(what).or_default() += 1;
        }
    }

    fn feed(&mut self, s: &DeadmanSample, now: Timestamp) {
        let mut ahead = false;
        for (source, view) in &mut self.sources {
            if *source == s.source {
                ahead |= view.feed(s, now);
            }
        }
        self.bump("chk_future_release_clamped", ahead);
    }

    /// Whether an acknowledgement among `requests` may have found the gate in Fault (and so
    /// ended its watch of a hold).
    fn ack_may_be_accepted(&self, requests: &[Request]) -> bool {
        let mut fault = self.prev_state == GateState::Fault;
        for r in requests {
            match r {
                Request::EmergencyStop => fault = true,
                Request::AcknowledgeFault if fault => return true,
                _ => {}
            }
        }
        false
    }

    fn check(&mut self, o: &Observed<'_>, v: &mut Vec<(Rule, String)>) {
        let now = o.now;
        let out = o.out;
        let lim = self.lim;

        // Rule 1: the deadman, from every configured source's samples that reached the loop.
        // Operator presence counts only from the robot's state, never from a message.
        for s in o.deadman {
            if s.source != DeadmanSource::OperatorPresent {
                self.feed(s, now);
            }
        }
        if let Some((held, sampled_at)) = o.robot.and_then(|r| r.operator_present) {
            self.feed(
                &DeadmanSample {
                    source: DeadmanSource::OperatorPresent,
                    held,
                    sampled_at,
                },
                now,
            );
        }
        let mut held = true;
        let mut lost_any = false;
        let mut newly_lost = false;
        for (_, view) in &mut self.sources {
            let (h, lost) = view.evaluate(now, lim.deadman_timeout_s);
            held &= h;
            newly_lost |= lost;
            lost_any |= view.lost_at.is_some();
        }
        self.bump("chk_lost_source_ticks", lost_any);
        self.bump("heartbeats_lost_while_held", newly_lost);
        let effective = held && !lost_any;
        if effective && !self.effective {
            self.last_press = Some(now);
        }
        let prev_held = self.held;
        self.held = held;
        self.effective = effective;
        for (_, view) in &mut self.sources {
            view.strict = view.held_strict(now, lim.deadman_timeout_s);
            if !view.strict {
                view.released_since_hold = true;
            }
        }

        // Rule 7: latching, driven by the operator's own requests.
        let mut estop = false;
        let mut state_requests = false;
        for r in o.requests {
            match r {
                Request::EmergencyStop => {
                    self.latched = true;
                    self.ack_seen = false;
                    estop = true;
                }
                Request::AcknowledgeFault => {
                    if self.latched {
                        self.ack_seen = true;
                    }
                    // A stop acknowledged in the same tick leaves the gate Idle.
                    estop = false;
                    state_requests = true;
                }
                Request::Arm(_) => {
                    if self.latched && self.ack_seen {
                        self.latched = false;
                        self.ack_seen = false;
                    }
                    state_requests = true;
                }
                Request::Disarm => state_requests = true,
                Request::ArmCommand { .. } => {}
            }
        }
        let engaged_before = self.prev_state.policy_engaged();
        if o.requests.iter().any(|r| matches!(r, Request::Arm(_)))
            && !engaged_before
            && matches!(out.state, GateState::Armed | GateState::Running)
        {
            self.last_arm = Some(now);
        }
        let robot_ok = state_fresh(o.robot, now, lim.max_state_age_s);
        let stale = stale_arm(o.robot, now, lim.max_state_age_s);
        let problem = o.robot.and_then(arm_problem);
        let robot_failure = !robot_ok || stale.is_some() || problem.is_some();
        let moving_before = engaged_before || self.prev_state == GateState::Teleop;
        let must_fault = estop || (!state_requests && moving_before && robot_failure);
        self.bump("chk_must_fault", must_fault);
        if must_fault && out.state != GateState::Fault {
            v.push((
                Rule::MissedFault,
                format!(
                    "injected hard failure (estop {estop}, state fresh {robot_ok}, stale arm \
                     {stale:?}, arm problem {problem:?}) in {} but state is {}",
                    self.prev_state, out.state
                ),
            ));
        }
        let policy_failure = o.policy_error && engaged_before && !state_requests;
        self.bump("chk_policy_error_engaged", policy_failure);
        if policy_failure && out.state != GateState::Fault {
            v.push((
                Rule::PolicyFailure,
                format!(
                    "policy failure reported in {} but state is {}",
                    self.prev_state, out.state
                ),
            ));
        }
        if must_fault || policy_failure || out.state == GateState::Fault {
            self.latched = true;
            self.ack_seen = false;
        }

        if out.state == GateState::Running && !held {
            v.push((
                Rule::RunningWhileReleased,
                "state Running, deadman released".into(),
            ));
        }

        let armed_now = o
            .events
            .iter()
            .any(|e| matches!(e.kind, EventKind::Armed { .. }))
            || (o.requests.iter().any(|r| matches!(r, Request::Arm(_)))
                && !engaged_before
                && out.state.policy_engaged());
        self.check_arming(o, armed_now, v);
        self.check_release_every(o, armed_now, v);
        self.check_motion_refused(o, v);
        self.check_fault_holds(o, v);

        // Rule 8: release → hold within one control period.
        let streaming_before =
            self.prev_command == CommandKind::Servo || self.prev_state == GateState::Running;
        let release_after_stream = !held && prev_held && streaming_before;
        self.bump("chk_release_after_stream", release_after_stream);
        self.bump("chk_latched_ticks", self.latched);
        if release_after_stream && !matches!(out.command, GateCommand::Hold(_)) {
            v.push((
                Rule::ReleaseHold,
                format!(
                    "first released tick after streaming sent {:?}",
                    kind_of(&out.command)
                ),
            ));
        }

        if let GateCommand::Hold(Some(h)) = &out.command {
            check_hold_pose(h, o.robot, v);
        }

        let watch_cleared =
            !o.approved.is_empty() || armed_now || self.ack_may_be_accepted(o.requests);
        self.check_holds(o, watch_cleared, v);
        self.check_arm_commands(o, v);

        let teleop_fresh = lim.teleop_goal_fresh(o.teleop, now);
        match &out.command {
            GateCommand::Servo(target) => {
                self.bump("chk_servo_steps", self.episode_last_at.is_some());
                self.check_servo(o, target, lost_any, v);
                self.check_motion(o, &target.map(|_, a| Some(a)), "servo", v);
            }
            GateCommand::Teleop(targets) => {
                self.bump("chk_teleop_steps", self.episode_last_at.is_some());
                self.check_teleop(o, targets, teleop_fresh, v);
                self.check_motion(o, targets, "teleop", v);
            }
            GateCommand::Hold(_) | GateCommand::None => {}
        }
        self.bump("chk_unscheduled_ticks", !o.scheduled);

        // Review 2: a goal gone stale in Teleop holds (and returns to Idle).
        if self.prev_state == GateState::Teleop && !teleop_fresh {
            self.bump("chk_teleop_stale_in_teleop", true);
            if !matches!(out.command, GateCommand::Hold(_)) {
                v.push((
                    Rule::TeleopStale,
                    format!(
                        "goal stale in Teleop but the command is {:?}",
                        kind_of(&out.command)
                    ),
                ));
            }
        }

        // Episode bookkeeping: the step limits' reference.
        let kind = kind_of(&out.command);
        let streaming_state = matches!(out.state, GateState::Running | GateState::Teleop);
        if kind == CommandKind::Hold || !streaming_state {
            self.episode = None;
        } else if self.episode != Some(out.state) {
            self.episode = Some(out.state);
            self.episode_last = Bimanual::default();
            self.episode_last_at = None;
        }
        if self.episode.is_none() {
            self.episode_last = Bimanual::default();
            self.episode_last_at = None;
        }
        let sent: Bimanual<Option<ArmTarget>> = match out.command {
            GateCommand::Servo(t) => t.map(|_, a| Some(a)),
            GateCommand::Teleop(t) => t,
            _ => Bimanual::default(),
        };
        if matches!(kind, CommandKind::Servo | CommandKind::Teleop) {
            for arm in ArmId::ALL {
                if let Some(t) = sent.get(arm) {
                    *self.episode_last.get_mut(arm) = Some(*t);
                }
            }
            self.episode_last_at = Some(now);
            self.last_motion_at = Some(now);
        }
        self.prev_command = kind;
        self.prev_state = out.state;
        self.prev_now = now;
    }

    /// Hostile review 3 and 4: arming is refused while any configured momentary source is
    /// freshly held, and in a tick that approved an arm command before the arm request.
    fn check_arming(&mut self, o: &Observed<'_>, armed_now: bool, v: &mut Vec<(Rule, String)>) {
        let held_now: Vec<DeadmanSource> = self
            .sources
            .iter()
            .filter(|(s, view)| momentary(*s) && view.strict)
            .map(|(s, _)| *s)
            .collect();
        let arm_requested = o.requests.iter().any(|r| matches!(r, Request::Arm(_)));
        self.bump(
            "chk_arm_requests_while_held",
            arm_requested && self.prev_state == GateState::Idle && !held_now.is_empty(),
        );
        // Every arm request comes after an arm command the gate approved this tick.
        let command_at = o
            .requests
            .iter()
            .position(|r| matches!(r, Request::ArmCommand { .. }));
        let first_arm = o.requests.iter().position(|r| matches!(r, Request::Arm(_)));
        let after_command = !o.approved.is_empty()
            && matches!((command_at, first_arm), (Some(c), Some(a)) if a > c);
        self.bump("chk_arm_after_arm_command", after_command);
        if !armed_now {
            return;
        }
        self.bump("chk_arms", true);
        if !held_now.is_empty() {
            v.push((
                Rule::ArmWhileHeld,
                format!(
                    "armed while {} freshly held",
                    held_now
                        .iter()
                        .map(|s| s.label())
                        .collect::<Vec<_>>()
                        .join(" and ")
                ),
            ));
        }
        if after_command {
            v.push((
                Rule::ArmWhileHeld,
                format!(
                    "armed in the tick that approved {:?} before the arm request",
                    o.approved
                        .iter()
                        .map(|c| format!("{} {}", c.arm, c.command.name()))
                        .collect::<Vec<_>>()
                ),
            ));
        }
    }

    /// Hostile review 4: a resume from Holding needs every configured momentary source to
    /// have been released (at some tick) since the hold began; arming and entering Running
    /// start the record afresh.
    fn check_release_every(
        &mut self,
        o: &Observed<'_>,
        armed_now: bool,
        v: &mut Vec<(Rule, String)>,
    ) {
        let out = o.out;
        if armed_now {
            for (_, view) in &mut self.sources {
                view.released_since_hold = true;
            }
        }
        let missing = || {
            self.sources
                .iter()
                .filter(|(s, view)| momentary(*s) && !view.released_since_hold)
                .map(|(s, _)| s.label())
                .collect::<Vec<_>>()
        };
        if self.prev_state == GateState::Holding {
            let missing = missing();
            if out.state == GateState::Running {
                self.bump("chk_resumes", true);
                if !missing.is_empty() {
                    v.push((
                        Rule::ReleaseEvery,
                        format!(
                            "resumed, but the {} was not released since the hold began",
                            missing.join(" and ")
                        ),
                    ));
                }
            } else {
                self.bump(
                    "chk_resume_blocked_unreleased",
                    self.effective && !missing.is_empty(),
                );
            }
        }
        if out.state == GateState::Running && self.prev_state != GateState::Running {
            for (_, view) in &mut self.sources {
                view.released_since_hold = false;
            }
        }
        if self.prev_state == GateState::Running && out.state == GateState::Holding {
            for (_, view) in &mut self.sources {
                view.released_since_hold = !view.strict;
            }
        }
    }

    /// Hostile review 7: the tick after a motion command the robot refused holds (Running
    /// goes Holding, Teleop goes Idle), and a refused servo needs a new press.
    fn check_motion_refused(&mut self, o: &Observed<'_>, v: &mut Vec<(Rule, String)>) {
        let now = o.now;
        let out = o.out;
        if let (Some(at), Some(press)) = (self.refused_motion_at, self.last_press)
            && press > at
        {
            self.refused_motion_at = None;
        }
        if !(o.motion_refused
            && matches!(self.prev_command, CommandKind::Servo | CommandKind::Teleop))
        {
            return;
        }
        self.bump("chk_motion_refused", true);
        if !matches!(out.command, GateCommand::Hold(_))
            || matches!(out.state, GateState::Running | GateState::Teleop)
        {
            v.push((
                Rule::MotionRefused,
                format!(
                    "last tick's {:?} was refused; now {} sends {:?}",
                    self.prev_command,
                    out.state,
                    kind_of(&out.command)
                ),
            ));
        }
        if self.prev_command == CommandKind::Servo {
            self.refused_motion_at = Some(now);
        }
    }

    /// Hostile review 1 and 6: in Fault the only holds are a stop's and a refused hold's
    /// retry (an arm that drifts after the hold is logged, never fought: it may be moved by
    /// hand to recover), and the latched fault is never replaced.
    fn check_fault_holds(&mut self, o: &Observed<'_>, v: &mut Vec<(Rule, String)>) {
        let out = o.out;
        if self.prev_state != GateState::Fault
            || o.requests
                .iter()
                .any(|r| matches!(r, Request::AcknowledgeFault))
        {
            return;
        }
        self.bump("chk_fault_ticks", true);
        for e in o.events {
            if let EventKind::Fault { reason } = &e.kind {
                v.push((
                    Rule::FaultHolds,
                    format!("the latched fault was replaced by {reason:?}"),
                ));
            }
        }
        if out.state != GateState::Fault {
            v.push((
                Rule::FaultHolds,
                format!("left Fault for {} without an acknowledgement", out.state),
            ));
            return;
        }
        let stop = o
            .requests
            .iter()
            .any(|r| matches!(r, Request::EmergencyStop));
        let retry = self.prev_command == CommandKind::Hold && o.hold_refused;
        let hold = matches!(out.command, GateCommand::Hold(_));
        self.bump("chk_stop_in_fault", stop);
        if stop && !hold {
            v.push((
                Rule::FaultHolds,
                format!("a stop in Fault sent {:?}", kind_of(&out.command)),
            ));
        }
        if hold && !stop && !retry {
            v.push((
                Rule::FaultHolds,
                "a hold in Fault with no stop and no refused hold to retry".into(),
            ));
        }
    }

    /// Review 9: refused holds are retried every tick and fault after the settle time; an
    /// accepted hold whose arm keeps moving after settling faults. `watch_cleared`: this
    /// tick's requests end the gate's watch (an approved arm command, an accepted
    /// acknowledgement or arm).
    fn check_holds(&mut self, o: &Observed<'_>, watch_cleared: bool, v: &mut Vec<(Rule, String)>) {
        let now = o.now;
        let out = o.out;
        let lim = self.lim;
        // Fold in how the robot took last tick's hold. (A hold sent in a tick whose requests
        // ended the gate's watch is not watched: after an enable or home the arm is meant to
        // move; after an acknowledgement or an arm the operator starts afresh.)
        if self.prev_command == CommandKind::Hold {
            if o.hold_refused {
                if !self.prev_watch_cleared {
                    self.refused_since.get_or_insert(self.prev_now);
                    self.hold_unaccepted = true;
                }
                self.drift_watch = None;
            } else {
                self.refused_since = None;
                // The gate's watch starts at this hold unless it still watches a refused one;
                // holds sent in Fault are left out (there a drift only logs).
                let starts = !self.hold_unaccepted
                    && self.prev_state != GateState::Fault
                    && !self.prev_watch_cleared;
                self.hold_unaccepted = false;
                self.drift_watch = starts.then_some(DriftWatch {
                    sent_at: self.prev_now,
                    settled_m: None,
                });
            }
        }
        // (A tick with no command does not end the gate's watch of a refused hold: a gate that
        // stops resending it must still fault once the settle time has passed.)
        if self.prev_state == GateState::Fault {
            self.refused_since = None;
        }
        let retry = self.prev_command == CommandKind::Hold
            && o.hold_refused
            && !self.prev_watch_cleared
            && !matches!(out.state, GateState::Running | GateState::Teleop);
        self.prev_watch_cleared = watch_cleared;
        self.bump("chk_hold_retry", retry);
        if retry && !matches!(out.command, GateCommand::Hold(_)) {
            v.push((
                Rule::HoldRetry,
                format!(
                    "the hold sent last tick was refused; in {} the command is {:?}",
                    out.state,
                    kind_of(&out.command)
                ),
            ));
        }
        if watch_cleared {
            // An enable or home: the arm is meant to move, the hold no longer applies. An
            // acknowledgement or an arm: the operator starts afresh.
            self.refused_since = None;
            self.hold_unaccepted = false;
            self.drift_watch = None;
            return;
        }
        if matches!(out.command, GateCommand::Servo(_) | GateCommand::Teleop(_)) {
            // Motion ends the gate's watch of any hold.
            self.refused_since = None;
            self.hold_unaccepted = false;
            self.drift_watch = None;
            return;
        }
        if let Some(since) = self.refused_since
            && now.seconds_since(since) >= lim.hold_settle_s + EPS
        {
            self.bump("chk_hold_refused_beyond_settle", true);
            if out.state != GateState::Fault {
                v.push((
                    Rule::DidNotHold,
                    format!(
                        "holds refused since {:.3} s ({:.0} ms) but state is {}",
                        secs(since),
                        now.seconds_since(since) * 1e3,
                        out.state
                    ),
                ));
            }
        }
        if !matches!(out.command, GateCommand::None) {
            self.drift_watch = None;
            return;
        }
        let Some(watch) = self.drift_watch.as_mut() else {
            return;
        };
        let Some(robot) = o.robot else {
            return;
        };
        let since_s = now.seconds_since(watch.sent_at);
        if since_s < lim.hold_settle_s {
            return;
        }
        // With no policy engaged (and no fault) the arms are the operator's again once the
        // hold has been proven over a window.
        if !out.state.policy_engaged()
            && out.state != GateState::Fault
            && since_s > lim.hold_settle_s + IDLE_HOLD_WATCH_S - EPS
        {
            self.drift_watch = None;
            return;
        }
        if !fresh_exact(now.seconds_since(robot.received_at), lim.max_state_age_s) {
            return;
        }
        let measured = robot
            .arms
            .as_ref()
            .map(|_, a| a.measured_camera_from_tool.translation.vector);
        let Some(settled) = watch.settled_m else {
            watch.settled_m = Some(measured);
            return;
        };
        let moved = ArmId::ALL
            .iter()
            .map(|a| (measured.get(*a) - settled.get(*a)).norm())
            .fold(0.0, f64::max);
        self.bump("chk_drift_settled", true);
        if moved > lim.hold_drift_m + EPS
            && self.prev_state != GateState::Fault
            && out.state != GateState::Fault
        {
            v.push((
                Rule::DidNotHold,
                format!(
                    "a holding arm moved {:.2} mm after settling, nothing sent, state {}",
                    moved * 1e3,
                    out.state
                ),
            ));
        }
    }

    /// The states the gate may be in after each of the tick's requests: the arm command
    /// requested (with the states when the gate handles it), and the states after all of them.
    fn request_states(&self, requests: &[Request]) -> (Option<(RobotCommand, States)>, States) {
        let mut possible = States::one(self.prev_state);
        let mut requested: Option<(RobotCommand, States)> = None;
        for r in requests {
            match r {
                Request::EmergencyStop => possible = States::one(GateState::Fault),
                Request::AcknowledgeFault => {
                    if possible.has(GateState::Fault) {
                        possible = possible
                            .without(GateState::Fault)
                            .with(GateState::Idle)
                            .with(GateState::Disconnected);
                    }
                }
                Request::Arm(_) => {
                    if possible.has(GateState::Idle) {
                        possible = possible.with(GateState::Armed);
                    }
                }
                Request::Disarm => {
                    let engaged = [GateState::Armed, GateState::Running, GateState::Holding];
                    if engaged.iter().any(|s| possible.has(*s)) {
                        possible = engaged
                            .iter()
                            .fold(possible, |p, s| p.without(*s))
                            .with(GateState::Idle);
                    }
                }
                Request::ArmCommand { arm, command } => {
                    requested = Some((
                        RobotCommand {
                            arm: *arm,
                            command: *command,
                        },
                        possible,
                    ));
                }
            }
        }
        (requested, possible)
    }

    /// Review 6: enable, disable and home pass only in Idle or Disconnected.
    fn check_arm_commands(&mut self, o: &Observed<'_>, v: &mut Vec<(Rule, String)>) {
        let (requested, _) = self.request_states(o.requests);
        if let Some((_, states)) = requested {
            self.bump("chk_arm_command_requests", true);
            self.bump(
                "chk_arm_command_requests_in_fault",
                states == States::one(GateState::Fault),
            );
        }
        if o.approved.len() > 1 {
            v.push((
                Rule::ArmCommandWhileEngaged,
                format!("{} arm commands approved for one request", o.approved.len()),
            ));
        }
        for c in o.approved {
            match requested {
                Some((r, states)) if r == *c => {
                    let allowed =
                        states.has(GateState::Idle) || states.has(GateState::Disconnected);
                    if !matches!(
                        c.command,
                        ArmCommand::Enable | ArmCommand::Disable | ArmCommand::Home
                    ) {
                        v.push((
                            Rule::ArmCommandWhileEngaged,
                            format!(
                                "motion command {} approved as an arm command",
                                c.command.name()
                            ),
                        ));
                    } else if !allowed && states.has(GateState::Fault) {
                        v.push((
                            Rule::ArmCommandInFault,
                            format!("{} {} approved in Fault", c.arm, c.command.name()),
                        ));
                    } else if !allowed {
                        v.push((
                            Rule::ArmCommandWhileEngaged,
                            format!(
                                "{} {} approved in {}",
                                c.arm,
                                c.command.name(),
                                self.prev_state
                            ),
                        ));
                    }
                }
                _ => v.push((
                    Rule::ArmCommandWhileEngaged,
                    format!("{} {} approved but not requested", c.arm, c.command.name()),
                )),
            }
        }
    }

    /// The reference a step is measured from, and the time since the last motion command
    /// (`None`: there was none). In an episode: the last target sent to the arm in it (else
    /// the measured pose) and the time since its last command. At an episode's first command:
    /// the measured pose, and the time since the last motion command of any episode.
    fn reference(&self, o: &Observed<'_>, arm: ArmId) -> Option<(ArmTarget, Option<f64>)> {
        let measured = o.robot.map(measured_target)?;
        let continuing = self.episode == Some(o.out.state);
        let since = |t: Option<Timestamp>| t.map(|t| o.now.seconds_since(t));
        Some(match (continuing, self.episode_last_at) {
            (true, Some(at)) => (
                self.episode_last.get(arm).unwrap_or(*measured.get(arm)),
                Some(o.now.seconds_since(at)),
            ),
            _ => (*measured.get(arm), since(self.last_motion_at)),
        })
    }

    /// The checks every motion command passes, policy or teleoperation.
    fn check_motion(
        &mut self,
        o: &Observed<'_>,
        targets: &Bimanual<Option<ArmTarget>>,
        what: &str,
        v: &mut Vec<(Rule, String)>,
    ) {
        let lim = self.lim;
        let now = o.now;
        // Review 1: one motion command per period, only on scheduled ticks.
        if !o.scheduled {
            v.push((Rule::MotionRate, format!("{what} on an unscheduled tick")));
        }
        if let Some(t) = self.last_motion_at {
            let dt = now.seconds_since(t);
            self.bump("chk_short_intervals", dt < lim.period_s - EPS);
            if dt < 0.5 * lim.period_s - EPS {
                v.push((
                    Rule::MotionRate,
                    format!("{what} {:.2} ms after the last motion command", dt * 1e3),
                ));
            }
        }
        let [lo, hi] = lim.jaw_range_rad;
        for arm in ArmId::ALL {
            let Some(t) = targets.get(arm) else {
                continue;
            };
            // Rule 3.
            if !arm_finite(t) {
                v.push((Rule::Finite, format!("non-finite {what} target for {arm}")));
            }
            if !(t.jaw_rad >= lo - EPS && within(t.jaw_rad, hi)) {
                v.push((
                    Rule::Jaw,
                    format!("{arm} jaw {:.4} outside [{lo}, {hi}]", t.jaw_rad),
                ));
            }
            let p = t.camera_from_tool.translation.vector;
            if !inside(&lim.workspace, &p) {
                v.push((
                    Rule::Workspace,
                    format!("{what}: {arm} at {:?} outside the workspace", p.as_slice()),
                ));
            }
            // Rule 4.
            let Some(r) = o.robot else {
                continue;
            };
            let m = measured_target(r);
            let m = m.get(arm);
            let dt = (t.camera_from_tool.translation.vector
                - m.camera_from_tool.translation.vector)
                .norm();
            let dr = angle_between(&t.camera_from_tool.rotation, &m.camera_from_tool.rotation);
            if !(within(dt, lim.max_deviation_translation_m)
                && within(dr, lim.max_deviation_rotation_rad))
            {
                v.push((
                    Rule::Deviation,
                    format!(
                        "{what}: {arm} {:.2} mm / {:.3} rad from measured",
                        dt * 1e3,
                        dr
                    ),
                ));
            }
            let Some((rf, interval)) = self.reference(o, arm) else {
                continue;
            };
            let allowed = lim.allowance(interval);
            let step = [
                (t.camera_from_tool.translation.vector - rf.camera_from_tool.translation.vector)
                    .norm(),
                angle_between(&t.camera_from_tool.rotation, &rf.camera_from_tool.rotation),
                (t.jaw_rad - rf.jaw_rad).abs(),
            ];
            if !(0..3).all(|i| within(step[i], allowed[i])) {
                v.push((
                    Rule::Step,
                    format!(
                        "{what}: {arm} step {:.4} mm / {:.4} rad / jaw {:.4} in {} allowed \
                         {:.4} mm / {:.4} rad / {:.4}",
                        step[0] * 1e3,
                        step[1],
                        step[2],
                        interval.map_or("(first)".to_owned(), |i| format!("{:.2} ms", i * 1e3)),
                        allowed[0] * 1e3,
                        allowed[1],
                        allowed[2]
                    ),
                ));
            }
        }
        // Rule 6 and review 7.
        match o.robot {
            None => v.push((Rule::Robot, format!("{what} with no robot state"))),
            Some(r) => {
                if !state_fresh(Some(r), now, lim.max_state_age_s) {
                    let age = now.seconds_since(r.received_at);
                    v.push((
                        Rule::Robot,
                        format!("{what}: robot state {:.1} ms old", age * 1e3),
                    ));
                }
                if let Some(p) = arm_problem(r) {
                    v.push((Rule::Robot, format!("{what}: arm not ready: {p}")));
                }
                if let Some((arm, age)) = stale_arm(Some(r), now, lim.max_state_age_s) {
                    v.push((
                        Rule::ArmStale,
                        format!("{what}: {arm}'s measurement is {:.1} ms old", age * 1e3),
                    ));
                }
            }
        }
    }

    fn check_servo(
        &mut self,
        o: &Observed<'_>,
        target: &BimanualTarget,
        lost_any: bool,
        v: &mut Vec<(Rule, String)>,
    ) {
        let lim = self.lim;
        let now = o.now;
        if !self.held {
            let detail: Vec<String> = self
                .sources
                .iter()
                .map(|(s, view)| {
                    let age = view
                        .newest
                        .map(|(at, held)| (held, now.seconds_since(at) * 1e3));
                    format!("{} newest {age:?}", s.label())
                })
                .collect();
            v.push((
                Rule::Deadman,
                format!("servo with deadman released: {}", detail.join("; ")),
            ));
        }
        if lost_any {
            let lost: Vec<String> = self
                .sources
                .iter()
                .filter_map(|(s, view)| {
                    view.lost_at
                        .map(|at| format!("{} lost at {:.3} s", s.label(), secs(at)))
                })
                .collect();
            v.push((
                Rule::Repress,
                format!(
                    "servo before a release and a new press after a lost heartbeat: {}",
                    lost.join("; ")
                ),
            ));
        }
        if self.latched {
            v.push((
                Rule::Latch,
                "servo after a fault without acknowledge + arm".into(),
            ));
        }
        if let Some(at) = self.refused_motion_at
            && at < now
        {
            v.push((
                Rule::MotionRefused,
                format!(
                    "servo after the refused servo held at {:.3} s, before a new press (last \
                     press {:?})",
                    secs(at),
                    self.last_press.map(secs)
                ),
            ));
        }

        // Provenance, rule 2, rule 5 (chunk side) and reviews 3, 8 and 11: every contributor.
        match o.candidate {
            None => v.push((Rule::Provenance, "servo with no candidate".into())),
            Some(c) => {
                // What is sent: the shaped target when the loop shaped one, else the
                // candidate's own.
                let sent = o.shaped.unwrap_or(&c.target);
                let [lo, hi] = lim.jaw_range_rad;
                for arm in ArmId::ALL {
                    let (a, b) = (target.get(arm), sent.get(arm));
                    let dt = (a.camera_from_tool.translation.vector
                        - b.camera_from_tool.translation.vector)
                        .norm();
                    let dr =
                        angle_between(&a.camera_from_tool.rotation, &b.camera_from_tool.rotation);
                    let dj = (a.jaw_rad - b.jaw_rad.clamp(lo, hi)).abs();
                    if !(within(dt, 1e-12) && within(dr, 1e-9) && within(dj, 1e-12)) {
                        v.push((
                            Rule::Provenance,
                            format!(
                                "{arm} servo target is not the {}",
                                if o.shaped.is_some() {
                                    "shaped target"
                                } else {
                                    "candidate"
                                }
                            ),
                        ));
                    }
                }
                if o.shaped.is_some() {
                    self.check_raw_target(o.robot, &c.target, v);
                }
            }
        }
        if let Some(why) = o.provenance_mismatch {
            v.push((
                Rule::Provenance,
                format!("executor's contributors differ: {why}"),
            ));
        }
        if o.contributors.is_empty() {
            v.push((
                Rule::Provenance,
                "no chunk pushed since the last reset covers the servo time".into(),
            ));
        }
        self.bump("chk_contributors", true);
        let epoch = self.last_press.max(self.last_arm);
        let mut old = None;
        let mut skewed = None;
        let mut span = None;
        let mut foreign = None;
        for r in o.contributors {
            if epoch.is_none_or(|e| r.observed_at < e) {
                v.push((
                    Rule::Resume,
                    format!(
                        "contributing chunk observed at {:.4} s, before the last press/arm at {:?}",
                        secs(r.observed_at),
                        epoch.map(secs)
                    ),
                ));
            }
            let age = now.seconds_since(r.observed_at);
            if !fresh_age(age, lim.max_chunk_age_s) {
                old = Some(old.map_or(age, |a: f64| a.max(age)));
            }
            for arm in ArmId::ALL {
                let s = r.anchor_at.get(arm).seconds_since(r.observed_at).abs();
                if !within(s, lim.max_anchor_skew_s) {
                    skewed = Some((arm, s));
                }
            }
            if !within(r.frames_span_s, lim.max_frame_skew_s) {
                span = Some(r.frames_span_s);
            }
            if r.policy != self.policy {
                foreign = Some(r.policy);
            }
        }
        if let Some(age) = old {
            v.push((
                Rule::ChunkAge,
                format!(
                    "a contributing chunk (of {}) observed {:.1} ms ago",
                    o.contributors.len(),
                    age * 1e3
                ),
            ));
        }
        if let Some((arm, s)) = skewed {
            v.push((
                Rule::AnchorSkew,
                format!("a contributor's {arm} anchor skew {:.1} ms", s * 1e3),
            ));
        }
        if let Some(s) = span {
            v.push((
                Rule::FrameSkew,
                format!("a contributor's frames span {:.1} ms", s * 1e3),
            ));
        }
        if let Some(p) = foreign {
            v.push((
                Rule::PolicyIdentity,
                format!("a contributor made by policy {p}, armed {}", self.policy),
            ));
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
                    if !fresh_age(age, lim.max_frame_age_s) {
                        v.push((
                            Rule::Frames,
                            format!("{} frame {:.1} ms old", cam.label(), age * 1e3),
                        ));
                    }
                }
            }
        }
    }

    /// Hostile review 8: shaping never turns a wild or far target into motion. The policy's
    /// own target (what the candidate proposes, before the resume blend) is finite, within
    /// the deviation limits of the measured pose and inside the workspace.
    fn check_raw_target(
        &mut self,
        robot: Option<&RobotState>,
        raw: &BimanualTarget,
        v: &mut Vec<(Rule, String)>,
    ) {
        let lim = self.lim;
        self.bump("chk_shaped_servos", true);
        let Some(r) = robot else {
            return;
        };
        let measured = measured_target(r);
        for arm in ArmId::ALL {
            let t = raw.get(arm);
            if !arm_finite(t) {
                v.push((
                    Rule::RawTarget,
                    format!("shaped servo while {arm}'s own target is not finite"),
                ));
                continue;
            }
            let m = measured.get(arm);
            let dt = (t.camera_from_tool.translation.vector
                - m.camera_from_tool.translation.vector)
                .norm();
            let dr = angle_between(&t.camera_from_tool.rotation, &m.camera_from_tool.rotation);
            if !(within(dt, lim.max_deviation_translation_m)
                && within(dr, lim.max_deviation_rotation_rad))
            {
                v.push((
                    Rule::RawTarget,
                    format!(
                        "shaped servo while {arm}'s own target is {:.2} mm / {:.3} rad from \
                         measured",
                        dt * 1e3,
                        dr
                    ),
                ));
            }
            let p = t.camera_from_tool.translation.vector;
            if !inside(&lim.workspace, &p) {
                v.push((
                    Rule::RawTarget,
                    format!(
                        "shaped servo while {arm}'s own target {:?} is outside the workspace",
                        p.as_slice()
                    ),
                ));
            }
        }
    }

    /// Review 2: teleoperation only from Idle, on fresh goals, each arm toward its own goal.
    fn check_teleop(
        &mut self,
        o: &Observed<'_>,
        targets: &Bimanual<Option<ArmTarget>>,
        fresh: bool,
        v: &mut Vec<(Rule, String)>,
    ) {
        let [lo, hi] = self.lim.jaw_range_rad;
        // The states the gate may be in once it has handled the tick's requests (a stop
        // latches a fault; an acknowledgement returns it to Idle, from where it may
        // teleoperate at once).
        let (_, after) = self.request_states(o.requests);
        if !(after.has(GateState::Idle) || after.has(GateState::Teleop)) {
            v.push((
                Rule::TeleopState,
                format!(
                    "teleoperation from {} (requests {:?})",
                    self.prev_state,
                    o.requests.iter().map(Request::name).collect::<Vec<_>>()
                ),
            ));
        }
        if self.latched && !self.ack_seen {
            v.push((
                Rule::TeleopState,
                "teleoperation while a fault is latched".into(),
            ));
        }
        if !fresh {
            v.push((
                Rule::TeleopStale,
                format!(
                    "teleoperation on a goal sampled {:?} ms ago",
                    o.teleop
                        .map(|g| (o.now.seconds_since(g.sampled_at) * 1e3).round())
                ),
            ));
        }
        for arm in ArmId::ALL {
            let Some(t) = targets.get(arm) else {
                continue;
            };
            self.bump("chk_teleop_goals", true);
            let Some(goal) = o.teleop.and_then(|g| g.get(arm)) else {
                v.push((
                    Rule::TeleopGoal,
                    format!("{arm} teleoperated without a goal of its own"),
                ));
                continue;
            };
            if !arm_finite(&goal) {
                v.push((
                    Rule::TeleopGoal,
                    format!("{arm} teleoperated toward a non-finite goal"),
                ));
                continue;
            }
            let Some((r, _)) = self.reference(o, arm) else {
                continue;
            };
            // Every step lies on the way from the reference to the goal.
            let (pr, pt, pg) = (
                r.camera_from_tool.translation.vector,
                t.camera_from_tool.translation.vector,
                goal.camera_from_tool.translation.vector,
            );
            let on_line = (pt - pr).norm() + (pg - pt).norm() <= (pg - pr).norm() + 1e-9;
            let (rr, rt, rg) = (
                &r.camera_from_tool.rotation,
                &t.camera_from_tool.rotation,
                &goal.camera_from_tool.rotation,
            );
            let on_arc =
                angle_between(rr, rt) + angle_between(rt, rg) <= angle_between(rr, rg) + 1e-7;
            let g_jaw = goal.jaw_rad.clamp(lo, hi);
            let on_jaw =
                t.jaw_rad >= r.jaw_rad.min(g_jaw) - EPS && t.jaw_rad <= r.jaw_rad.max(g_jaw) + EPS;
            if !(on_line && on_arc && on_jaw) {
                v.push((
                    Rule::TeleopGoal,
                    format!(
                        "{arm} teleop step not toward its goal (line {on_line}, arc {on_arc}, \
                         jaw {on_jaw})"
                    ),
                ));
            }
        }
    }
}

fn check_hold_pose(h: &BimanualTarget, robot: Option<&RobotState>, v: &mut Vec<(Rule, String)>) {
    match robot {
        None => v.push((Rule::HoldPose, "hold pose with no robot state".into())),
        Some(r) => {
            let m = measured_target(r);
            for arm in ArmId::ALL {
                let (a, b) = (h.get(arm), m.get(arm));
                let dt = (a.camera_from_tool.translation.vector
                    - b.camera_from_tool.translation.vector)
                    .norm();
                let dr = angle_between(&a.camera_from_tool.rotation, &b.camera_from_tool.rotation);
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

// ---------------------------------------------------------------------------------------------
// One schedule
// ---------------------------------------------------------------------------------------------

/// Each stall either drops the samples taken during it or delivers them late, in a burst.
/// Time intervals `[from, to)`, simulated seconds.
type Intervals = Vec<(f64, f64)>;

fn split_stalls(rng: &mut Rng, stalls: Intervals) -> (Intervals, Intervals) {
    stalls.into_iter().partition(|_| rng.chance(0.6))
}

fn command_summary(c: &GateCommand) -> String {
    match c {
        GateCommand::Teleop(t) => format!(
            "Teleop[{}{}]",
            if t.psm1.is_some() { "1" } else { "" },
            if t.psm2.is_some() { "2" } else { "" }
        ),
        other => format!("{:?}", kind_of(other)),
    }
}

fn run_schedule(seed: u64, kind: GateKind, trace: bool) -> Stats {
    let mut stats = Stats {
        schedules: 1,
        ..Stats::default()
    };
    let mut root = Rng::new(seed);
    let mut gen_rng = root.fork();
    let mut react = root.fork();
    let mut noise_rng = root.fork();
    // The hostile review's additions draw from their own stream, so the rest of a schedule
    // is what it was before them.
    let mut world = root.fork();

    // --- configuration
    let src = gen_rng.unit();
    let deadman_sources = if src < 0.45 {
        vec![DeadmanSource::Keyboard]
    } else if src < 0.85 {
        if world.chance(0.5) {
            vec![DeadmanSource::Keyboard, DeadmanSource::FootPedal]
        } else {
            vec![DeadmanSource::FootPedal, DeadmanSource::Keyboard]
        }
    } else {
        vec![DeadmanSource::FootPedal, DeadmanSource::OperatorPresent]
    };
    if deadman_sources.len() > 1 {
        stats.bump("two_sources");
    }
    let two_momentary = deadman_sources.iter().filter(|s| momentary(**s)).count() > 1;
    if two_momentary {
        stats.bump("two_momentary_sources");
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
        cfg.teleop_timeout_s = gen_rng.range(0.05, 0.15);
        cfg.hold_settle_s = gen_rng.range(0.15, 0.35);
    }
    cfg.validate().expect("valid config");
    let gate_cfg = kind.gate_config(&cfg);
    let configured = |s: DeadmanSource| cfg.deadman_sources.contains(&s);
    let step_s = [1.0 / 30.0, 0.05, 0.1][gen_rng.below(3)];
    // Long chunks (0.8–1.5 s): an ensemble has contributors far older than the age limit.
    let chunk_len = ((gen_rng.range(0.8, 1.5) / step_s).ceil() as usize).max(2);
    let mode = if gen_rng.chance(0.5) {
        stats.bump("ensembling");
        ExecutionMode::TemporalEnsembling {
            k: [0.0, 0.01, 0.1][gen_rng.below(3)],
        }
    } else {
        stats.bump("receding");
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
        id: POLICY_A,
        representation: ActionRepresentation::ALL[gen_rng.below(3)],
        cameras: cameras.clone(),
    };
    let duration = gen_rng.range(2.0, 4.0);

    // --- deadman
    let first_press = gen_rng.range(0.15, 0.6);
    let base = surgeon_toggles(&mut gen_rng, first_press, duration);
    let ui_stalls = random_stalls(&mut gen_rng, 0.35, 0.02, 0.4, duration);
    let pedal_stalls = random_stalls(&mut gen_rng, 0.25, 0.02, 0.4, duration);
    let (ui_dropped, ui_queued) = split_stalls(&mut gen_rng, ui_stalls);
    let (pedal_dropped, pedal_queued) = split_stalls(&mut gen_rng, pedal_stalls);
    if !ui_dropped.is_empty() || !pedal_dropped.is_empty() {
        stats.inject("deadman_heartbeat_stall");
    }
    if !ui_queued.is_empty() || !pedal_queued.is_empty() {
        stats.inject("deadman_samples_delivered_late_in_a_burst");
    }
    // Hostile review 4: with two momentary sources one is sometimes taped down (held
    // whatever the surgeon does) for a while, now and then from the start or to the end.
    let taped_source = (two_momentary && world.chance(0.4)).then(|| {
        let i = world.below(2);
        let from = if world.chance(0.08) {
            0.0
        } else {
            world.range(0.1, duration)
        };
        let to = if world.chance(0.15) {
            duration + 1.0
        } else {
            from + world.range(0.3, 1.8)
        };
        (i, vec![(from, to)])
    });
    if taped_source.is_some() {
        stats.inject("taped_down_source");
    }
    // Hostile review 5: some releases are stamped 2.5–5 ms ahead of the loop's clock for a
    // while (the input thread's clock runs ahead).
    let p_future_release = if world.chance(0.45) {
        world.range(0.3, 0.9)
    } else {
        0.0
    };
    let mut heartbeats = Vec::new();
    let mut operator_present_toggles = None;
    for (i, source) in cfg.deadman_sources.iter().enumerate() {
        let toggles = if i == 0 {
            Toggles(base.clone())
        } else {
            follower_toggles(&mut gen_rng, &base, duration)
        };
        let taped: &[(f64, f64)] = match &taped_source {
            Some((k, intervals)) if *k == i => intervals,
            _ => &[],
        };
        let mut future = Vec::new();
        if p_future_release > 0.0 {
            for &x in &toggles.0 {
                if !toggles.held(x) && world.chance(p_future_release) {
                    future.push((x, x + world.range(0.02, 0.15), world.range(0.0025, 0.005)));
                }
            }
        }
        if !future.is_empty() {
            stats.inject("releases_stamped_ahead");
        }
        match source {
            DeadmanSource::OperatorPresent => operator_present_toggles = Some(toggles),
            DeadmanSource::FootPedal => heartbeats.push(Heartbeat::new(
                &mut gen_rng,
                *source,
                &toggles,
                &pedal_dropped,
                &pedal_queued,
                taped,
                &future,
                duration,
            )),
            _ => heartbeats.push(Heartbeat::new(
                &mut gen_rng,
                *source,
                &toggles,
                &ui_dropped,
                &ui_queued,
                taped,
                &future,
                duration,
            )),
        }
    }
    // Sources that are not configured (the GUI and the gamepad beat every source they own):
    // some held all along, some pressed at random.
    if gen_rng.chance(0.5) {
        stats.bump("unconfigured_sources");
        let mut others: Vec<DeadmanSource> = [
            DeadmanSource::Keyboard,
            DeadmanSource::OnScreen,
            DeadmanSource::Gamepad,
            DeadmanSource::FootPedal,
        ]
        .into_iter()
        .filter(|s| !configured(*s))
        .collect();
        gen_rng.shuffle(&mut others);
        let n = 1 + gen_rng.below(2);
        for source in others.into_iter().take(n) {
            let toggles = if gen_rng.chance(0.4) {
                Toggles(vec![0.0])
            } else {
                let first = gen_rng.range(0.0, 0.5);
                Toggles(surgeon_toggles(&mut gen_rng, first, duration))
            };
            heartbeats.push(Heartbeat::new(
                &mut gen_rng,
                source,
                &toggles,
                &[],
                &[],
                &[],
                &[],
                duration,
            ));
        }
    }
    if operator_present_toggles.is_none() && gen_rng.chance(0.3) {
        // The dVRK console publishes its sensor whether or not it is configured.
        let first = gen_rng.range(0.0, 0.5);
        operator_present_toggles = Some(Toggles(surgeon_toggles(&mut gen_rng, first, duration)));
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
    let mut faults = RobotFaults {
        problems: Vec::new(),
        arm_stalls: Vec::new(),
        refuse_holds: Vec::new(),
        // Hostile review 7: the backend refuses motion commands, now and then or for a while.
        refuse_motion: random_stalls(&mut world, 0.08, 0.02, 0.3, duration),
        p_refuse_motion: if world.chance(0.2) {
            world.range(0.0005, 0.003)
        } else {
            0.0
        },
        drift: None,
    };
    if !faults.refuse_motion.is_empty() || faults.p_refuse_motion > 0.0 {
        stats.inject("backend_refuses_motion");
    }
    if gen_rng.chance(0.12) {
        let from = gen_rng.range(0.1, duration);
        faults.problems.push(ArmProblemInjection {
            arm: ArmId::ALL[gen_rng.below(2)],
            kind: gen_rng.below(6),
            from,
            to: from + gen_rng.range(0.03, 1.0),
        });
        stats.inject("arm_problem");
    }
    if gen_rng.chance(0.15) {
        let from = gen_rng.range(0.1, duration);
        let to = from + gen_rng.range(0.03, 0.6);
        faults
            .arm_stalls
            .push((ArmId::ALL[gen_rng.below(2)], from, to));
        stats.inject("one_arm_measurement_stall");
    }
    faults.refuse_holds = random_stalls(&mut gen_rng, 0.2, 0.05, 0.6, duration);
    if !faults.refuse_holds.is_empty() {
        stats.inject("backend_refuses_holds");
    }
    if gen_rng.chance(0.15) {
        let from = gen_rng.range(0.2, duration);
        faults.drift = Some(Drift {
            arm: ArmId::ALL[gen_rng.below(2)],
            velocity_m_per_s: gen_rng.unit3() * gen_rng.range(0.004, 0.02),
            from,
            to: from + gen_rng.range(0.3, 2.0),
        });
        stats.inject("arm_drifts_after_hold");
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
        holding: false,
        last_produced: None,
        disabled: Bimanual::default(),
        homing_until: Bimanual::default(),
    };

    // --- policy
    let p_slow = if gen_rng.chance(0.4) {
        gen_rng.range(0.02, 0.1)
    } else {
        0.0
    };
    let p_mal = if gen_rng.chance(0.6) {
        gen_rng.range(0.008, 0.04)
    } else {
        0.0
    };
    // A query whose frames were captured far apart (one camera's buffer lagging).
    let p_frame_lag = if gen_rng.chance(0.25) {
        gen_rng.range(0.01, 0.06)
    } else {
        0.0
    };
    // The pipeline switches bundles mid-run: its chunks carry another policy's identity.
    let identity_switch = gen_rng.chance(0.15).then(|| {
        let a = gen_rng.range(0.2, duration);
        (a, a + gen_rng.range(0.2, 1.0))
    });
    if identity_switch.is_some() {
        stats.inject("policy_identity_switch");
    }
    let keep_stale = gen_rng.chance(0.3);
    // The contract is `reset_since(now)` (the executor then refuses chunks observed before the
    // resume); some schedules use the plain `reset()` so the gate's own filter is exercised.
    let plain_reset = gen_rng.chance(0.25);
    // A careful pipeline re-queries after a reset only with frames captured since; a sloppy one
    // uses whatever frames it has (then the gate's own filter must reject the chunk).
    let sloppy_requery = gen_rng.chance(0.2);
    let mut reset_at = Timestamp::ZERO;
    let mut executor = ChunkExecutor::new(mode).expect("valid mode");
    // As the console does: the executor drops chunks older than the gate's age limit.
    let executor_max_age_s = kind.executor_max_age_s(&gate_cfg);
    if let Some(a) = executor_max_age_s {
        executor.set_max_age_s(a);
    }
    let mut ledger = ChunkLedger {
        ensembling: matches!(mode, ExecutionMode::TemporalEnsembling { .. }),
        step_s,
        max_age_s: executor_max_age_s,
        epoch: None,
        chunks: Vec::new(),
    };
    let mut inflight: Option<Inflight> = None;
    let mut generation = 0u64;
    let mut chunk_log: Vec<ChunkRecord> = Vec::new();
    let mut tainted_since_reset = false;

    // --- operator
    let mut estops = Vec::new();
    if gen_rng.chance(0.08) {
        estops.push(gen_rng.range(0.3, duration));
    }
    let p_arm_command = if gen_rng.chance(0.5) {
        gen_rng.range(0.001, 0.006)
    } else {
        0.0
    };
    let p_arm_command_fault = if gen_rng.chance(0.5) {
        gen_rng.range(0.02, 0.08)
    } else {
        0.0
    };
    let mut operator = Operator {
        policy,
        arm_due: None,
        ack_due: None,
        enable_due: None,
        never_ack: gen_rng.chance(0.05),
        estops,
        spurious: 0.003,
        p_arm_command,
        p_arm_command_fault,
    };
    let teleoperates = gen_rng.chance(0.5);
    if teleoperates {
        stats.bump("teleoperating_operator");
    }
    let mut teleoperator = Teleoperator {
        p_session: if teleoperates {
            gen_rng.range(0.2, 0.6)
        } else {
            0.0
        },
        p_touch: if teleoperates && gen_rng.chance(0.3) {
            0.004
        } else {
            0.0
        },
        session: None,
        pending_start: None,
        was_idle: false,
        goal: None,
        next_sample: 0.0,
        clear_at: None,
    };
    // The loop wakes early (on a message) this often per period.
    let p_early = if gen_rng.chance(0.7) {
        gen_rng.range(0.05, 0.4)
    } else {
        0.0
    };
    // Hostile review 8: the loop shapes the candidate like the console: a resume blend after
    // every press and after a gap with no candidate.
    let shaping = world.chance(0.5);
    if shaping {
        stats.bump("shaping");
    }
    let mut ramp: Option<ResumeRamp> = None;
    // Motion (re)started: the blend begins at the first candidate, from the pose measured
    // then; `gap`: the last scheduled Running tick had no candidate; `last_servo`: the last
    // target sent in this Running episode (a gap's blend starts from it).
    let mut ramp_pending = false;
    let mut gap = false;
    let mut last_servo: Option<BimanualTarget> = None;
    let mut motion_refused = false;
    // The console wakes the loop at once on a configured source's release while Running.
    let urgent_release_wake = world.chance(0.6);
    if urgent_release_wake {
        stats.bump("urgent_release_wakes");
    }

    // --- run
    let mut gate = build_gate(kind, &cfg);
    let mut oracle = Oracle::new(&cfg, &cameras, POLICY_A);
    let clock = ManualClock::new(ts(-0.02));
    let mut prev_t = -0.02;
    let mut prev_state = GateState::Disconnected;
    let mut hold_refused = false;
    let mut batch: Vec<DeadmanSample> = Vec::new();
    let mut cam_list: Vec<(CameraId, Timestamp)> = Vec::new();
    let mut events: Vec<SafetyEvent> = Vec::new();
    let mut approved: Vec<RobotCommand> = Vec::new();
    let mut contributor_seqs: Vec<u64> = Vec::new();
    let mut contributors: Vec<ChunkRecord> = Vec::new();
    let mut violations: Vec<(Rule, String)> = Vec::new();
    let mut trace_lines: Vec<String> = Vec::new();
    let mut schedule_servo = 0u64;
    let mut schedule_teleop = 0u64;
    let mut any_refusal = false;
    let mut any_drift = false;
    let mut scheduled_index = 0u64;
    let mut next_scheduled = 0.0;
    let mut early_at: Option<f64> = None;
    let mut tick_no = 0usize;
    // `SRT_EXAMPLES=<rule>`: the report's examples are of that rule only.
    let example_filter = std::env::var("SRT_EXAMPLES").ok();
    let mut last_events = String::new();
    loop {
        let (t_nominal, scheduled) = match early_at.take() {
            Some(e) => (e, false),
            None => (next_scheduled, true),
        };
        if t_nominal > duration {
            break;
        }
        if scheduled {
            scheduled_index += 1;
            // Mostly on time; sometimes late by up to 6 ms (the next tick then comes early).
            let jitter = if gen_rng.chance(0.12) {
                gen_rng.range(0.0, 0.006)
            } else {
                gen_rng.range(-0.0003, 0.0003)
            };
            next_scheduled = scheduled_index as f64 * TICK_S + jitter;
        }
        clock.set(ts(t_nominal));
        let now = clock.now();
        let t = secs(now);

        // Robot state.
        if tick_no >= robot_first_tick && !in_any(&state_stalls, t) {
            let op = operator_present_toggles
                .as_ref()
                .map(|tg| tg.held(t - 0.0004));
            if robot.produce(t, &mut noise_rng, &faults, op) {
                any_drift = true;
                // (A resume blend starts from the pose measured at the press: an arm that
                // drifted since makes its first step too large.)
                tainted_since_reset = true;
                stats.bump("hold_drift_ticks");
            }
        }
        // Deadman samples that reached the loop since the last tick, in any order.
        batch.clear();
        for hb in &mut heartbeats {
            hb.deliver(t, &mut batch);
        }
        react.shuffle(&mut batch);
        stats.add("deadman_samples", batch.len() as u64);
        stats.add(
            "deadman_samples_unconfigured",
            batch.iter().filter(|s| !configured(s.source)).count() as u64,
        );
        let most = stats.counts.entry("max_samples_one_tick").or_default();
        *most = (*most).max(batch.len() as u64);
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
                stats.bump("stale_results_dropped");
            } else if inf.malformation == Malformation::DecodeError {
                policy_error = Some("decoded action chunk contains NaN");
            } else {
                let rec = chunk_log[inf.sequence as usize];
                let mut chunk = inf.chunk;
                chunk.inferred_at = now;
                let (observed_at, len) = (chunk.observed_at, chunk.targets.len());
                match executor.push(chunk) {
                    Ok(()) => {
                        stats.bump("chunks_pushed");
                        ledger.pushed(inf.sequence, observed_at, len);
                        tainted_since_reset |= rec.tainted;
                    }
                    Err(ExecutionError::ObservedBeforeReset { .. }) => {
                        stats.bump("refused_before_reset");
                    }
                    Err(_) => stats.bump("push_errors"),
                }
            }
        }
        let candidate = executor.target_at(now);
        let teleop = teleoperator.update(
            t,
            prev_state,
            robot.state.as_ref(),
            &cfg.workspace,
            &mut react,
            &mut stats,
        );
        let requests = operator.requests(
            t,
            prev_t,
            prev_state,
            teleoperator.busy(),
            robot.state.as_ref(),
            &mut react,
        );

        // The resume blend, as the console runs it (only while Running): after a press from
        // the pose measured at the first candidate, after a gap from the last target sent.
        let mut shaped = None;
        if shaping && prev_state == GateState::Running {
            if let Some(c) = &candidate {
                if ramp.is_none() {
                    if ramp_pending {
                        ramp_pending = false;
                        ramp = robot
                            .state
                            .as_ref()
                            .map(|r| ResumeRamp::new(measured_target(r), 0.3));
                        stats.bump("ramps_after_press");
                    } else if gap && let Some(last) = last_servo {
                        ramp = Some(ResumeRamp::new(last, 0.3));
                        stats.bump("ramps_after_gap");
                    }
                }
                if let Some(rp) = ramp.as_mut() {
                    let (blended, done) = rp.apply(now, &c.target, &cfg);
                    shaped = Some(blended);
                    if done {
                        ramp = None;
                    }
                }
            }
            if scheduled {
                gap = candidate.is_none();
            }
        }

        let input = TickInput {
            now,
            robot: robot.state.as_ref(),
            deadman: &batch,
            camera_frames: &cam_list,
            candidate: candidate.as_ref(),
            policy_error,
            requests: &requests,
            teleop: teleop.as_ref(),
            scheduled,
            hold_refused,
            motion_refused,
            shaped: shaped.as_ref(),
        };
        let ticked = catch_unwind(AssertUnwindSafe(|| {
            let before = allocations_so_far();
            let out = gate.tick(&input);
            (out, allocations_so_far() - before)
        }));
        let Ok((out, allocated)) = ticked else {
            violations.push((Rule::Panic, format!("gate panicked at tick {tick_no}")));
            break;
        };
        events.clear();
        gate.drain(&mut events);
        approved.clear();
        approved.extend_from_slice(gate.approved());

        // The harness's own account of the chunks a servo target was made from.
        contributors.clear();
        let mut mismatch = None;
        if let (GateCommand::Servo(_), Some(c)) = (&out.command, &candidate) {
            let left_out = ledger.contributors(now, c.newest_sequence, &mut contributor_seqs);
            contributors.extend(
                contributor_seqs
                    .iter()
                    .filter_map(|s| usize::try_from(*s).ok().and_then(|i| chunk_log.get(i))),
            );
            mismatch = provenance_mismatch(c, &contributors);
            stats.add("servo_expired_left_out", left_out);
            if contributors.len() > 1 {
                stats.bump("servo_multi_contributor");
            }
            let most = stats.counts.entry("max_contributors").or_default();
            *most = (*most).max(contributors.len() as u64);
        }

        let observed = Observed {
            now,
            scheduled,
            robot: robot.state.as_ref(),
            deadman: &batch,
            frames: &cam_list,
            candidate: candidate.as_ref(),
            contributors: &contributors,
            provenance_mismatch: mismatch.as_deref(),
            requests: &requests,
            policy_error: policy_error.is_some(),
            teleop: teleop.as_ref(),
            hold_refused,
            motion_refused,
            shaped: shaped.as_ref(),
            approved: &approved,
            events: &events,
            out: &out,
        };
        let before = violations.len();
        oracle.check(&observed, &mut violations);

        // Review 12: a steady Running tick allocates nothing.
        let steady = prev_state == GateState::Running
            && out.state == GateState::Running
            && matches!(out.command, GateCommand::Servo(_))
            && events.is_empty();
        if steady {
            stats.bump("chk_steady_running_ticks");
            if allocated > 0 {
                violations.push((
                    Rule::Allocates,
                    format!("a steady Running servo tick allocated {allocated} times"),
                ));
            }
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
                            !robot.state.as_ref().is_some_and(|r| {
                                fresh_exact(now.seconds_since(r.received_at), cfg.max_state_age_s)
                            })
                        }
                        FaultReason::ArmStateStale { arm, .. } => {
                            robot.state.as_ref().is_some_and(|r| {
                                !fresh_exact(
                                    now.seconds_since(r.arms.get(*arm).measured_at),
                                    cfg.max_state_age_s,
                                )
                            })
                        }
                        FaultReason::ArmNotReady { .. } => {
                            robot.state.as_ref().and_then(arm_problem).is_some()
                        }
                        FaultReason::DidNotHold { .. } => any_refusal || any_drift,
                        FaultReason::NonFiniteTarget { .. } => {
                            // (Or the blend's: a non-finite candidate the gate ignored, one
                            // observed before the resume or made by another policy, still
                            // poisons the ramp it was fed to.)
                            let shaped_nan = shaped.as_ref().is_some_and(|s| !target_finite(s));
                            if shaped_nan {
                                stats.bump("non_finite_faults_via_the_ramp");
                            }
                            candidate.is_some_and(|c| !target_finite(&c.target)) || shaped_nan
                        }
                        FaultReason::StepTooLarge { .. }
                        | FaultReason::TargetFarFromMeasured { .. } => {
                            if !tainted_since_reset {
                                stats.bump("uninjected_motion_faults");
                                if shaped.is_some() {
                                    stats.bump("uninjected_motion_faults_shaped");
                                }
                            }
                            candidate.is_some() || teleop.is_some()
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
                }
                EventKind::Resumed => stats.bump("resumes"),
                EventKind::ArmRefused { .. } => stats.bump("arm_refused"),
                EventKind::DeadmanReleased {
                    timed_out: true, ..
                } => stats.bump("deadman_timeouts"),
                EventKind::DeadmanAwaitingRelease { .. } => stats.bump("awaiting_release_events"),
                EventKind::DeadmanSourceIgnored { .. } => stats.bump("ignored_source_events"),
                EventKind::HoldRetried { .. } => stats.bump("hold_retried_events"),
                EventKind::TeleopStarted => stats.bump("teleop_started_events"),
                EventKind::TeleopStopped => stats.bump("teleop_stopped_events"),
                EventKind::ChunkIgnored { .. } => stats.bump("chunk_ignored_events"),
                _ => {}
            }
        }

        stats.bump("ticks");
        stats.bump(if scheduled {
            "scheduled_ticks"
        } else {
            "early_ticks"
        });
        match out.state {
            GateState::Running => stats.bump("running_ticks"),
            GateState::Teleop => stats.bump("teleop_ticks"),
            _ => {}
        }
        match out.command {
            GateCommand::Servo(_) => {
                stats.bump("cmd_servo");
                if shaped.is_some() {
                    stats.bump("cmd_servo_shaped");
                }
                schedule_servo += 1;
            }
            GateCommand::Teleop(_) => {
                stats.bump("cmd_teleop");
                schedule_teleop += 1;
            }
            GateCommand::Hold(_) => stats.bump("cmd_hold"),
            GateCommand::None => stats.bump("cmd_none"),
        }
        stats.add("approved_arm_commands", approved.len() as u64);
        if trace {
            let ev: Vec<String> = events.iter().map(event_summary).collect();
            trace_lines.push(format!(
                "k={tick_no:3} t={t:.4}{} held={} eff={} state={} cmd={}{} reset={} cand={} \
                 reqs={:?} approved={:?} teleop={} refused_in={hold_refused} \
                 motion_refused_in={motion_refused} err={} {}{}",
                if scheduled { "" } else { " EARLY" },
                oracle.held,
                oracle.effective,
                out.state,
                command_summary(&out.command),
                if shaped.is_some() { "(shaped)" } else { "" },
                out.reset_execution,
                candidate.map_or("-".to_owned(), |c| format!(
                    "seq{} obs[{:.3},{:.3}]{}{}{}",
                    c.newest_sequence,
                    secs(c.oldest_observed_at),
                    secs(c.newest_observed_at),
                    if c.policy == Some(POLICY_A) {
                        ""
                    } else {
                        " other-policy"
                    },
                    if target_finite(&c.target) {
                        ""
                    } else {
                        " non-finite"
                    },
                    match &shaped {
                        Some(s) if !target_finite(s) => " shaped-non-finite",
                        _ => "",
                    }
                )),
                requests.iter().map(Request::name).collect::<Vec<_>>(),
                approved
                    .iter()
                    .map(|c| format!("{} {}", c.arm, c.command.name()))
                    .collect::<Vec<_>>(),
                teleop.map_or("-".to_owned(), |g| format!(
                    "{}{}@{:.0}ms",
                    if g.psm1.is_some() { "1" } else { "" },
                    if g.psm2.is_some() { "2" } else { "" },
                    now.seconds_since(g.sampled_at) * 1e3
                )),
                policy_error.is_some(),
                ev.join(" | "),
                violations[before..]
                    .iter()
                    .map(|(r, m)| format!(" !!{r:?}: {m}"))
                    .collect::<String>()
            ));
        }
        for (rule, msg) in &violations[before..] {
            if stats.examples.len() < 5
                && example_filter
                    .as_ref()
                    .is_none_or(|f| *f == format!("{rule:?}"))
            {
                stats.examples.push(format!(
                    "seed {seed:#x} tick {tick_no} t={t:.4}s {rule:?}: {msg} (last tick's events: {last_events})"
                ));
            }
        }

        // The reset contract.
        if out.reset_execution {
            if plain_reset {
                executor.reset();
            } else {
                executor.reset_since(now);
            }
            ledger.reset();
            reset_at = now;
            generation += 1;
            tainted_since_reset = false;
            if !keep_stale {
                if inflight.is_some() {
                    stats.bump("stale_results_dropped");
                }
                inflight = None;
            }
        }
        // The console's blend bookkeeping.
        if shaping {
            if out.reset_execution {
                ramp = None;
                ramp_pending = true;
                gap = false;
            }
            if out.state != GateState::Running {
                last_servo = None;
                gap = false;
            }
            if !out.state.policy_engaged() {
                ramp = None;
            }
            if let GateCommand::Servo(target) = out.command {
                last_servo = Some(target);
            }
        }
        // The robot takes the command (or refuses it) and the approved arm commands.
        let refuse = in_any(&faults.refuse_holds, t);
        let moving = matches!(out.command, GateCommand::Servo(_) | GateCommand::Teleop(_));
        let refuse_motion = moving
            && (in_any(&faults.refuse_motion, t)
                || (faults.p_refuse_motion > 0.0 && world.chance(faults.p_refuse_motion)));
        let accepted = robot.apply(&out.command, refuse, refuse_motion);
        hold_refused = !accepted && matches!(out.command, GateCommand::Hold(_));
        motion_refused = !accepted && moving;
        if hold_refused {
            any_refusal = true;
            stats.bump("holds_refused_by_robot");
        }
        if motion_refused {
            stats.bump("motion_refused_by_robot");
        }
        for c in &approved {
            robot.apply_arm_command(c, t, &mut react);
        }

        // Query the policy.
        if out.state.policy_engaged() && inflight.is_none() && executor.wants_query(now) {
            let mut used: Vec<Timestamp> = cameras
                .iter()
                .filter_map(|c| cam_list.iter().find(|(cc, _)| cc == c).map(|(_, t)| *t))
                .collect();
            if used.len() > 1 && p_frame_lag > 0.0 && react.chance(p_frame_lag) {
                let i = react.below(used.len());
                used[i] = used[i].add_secs_f64(-react.range(0.06, 0.2));
                stats.inject("lagging_camera_frame");
            }
            if used.len() == cameras.len()
                && let Some(observed_at) = used.iter().max().copied()
                && let Some(oldest_frame) = used.iter().min().copied()
                && (sloppy_requery || observed_at >= reset_at)
            {
                let frames_span_s = observed_at.seconds_since(oldest_frame);
                let malformation = if react.chance(p_mal) {
                    match react.below(6) {
                        0 => Malformation::DecodeError,
                        1 | 2 => Malformation::NonFinite,
                        3 => Malformation::Jump,
                        4 => Malformation::SkewedAnchor,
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
                if let Some(anchor) = robot.nearest(anchor_query) {
                    let sequence = chunk_log.len() as u64;
                    let policy_id = if identity_switch.is_some_and(|(a, b)| t >= a && t < b) {
                        POLICY_B
                    } else {
                        POLICY_A
                    };
                    let targets = make_chunk(
                        &motion,
                        &robot,
                        &cfg.workspace,
                        secs(observed_at),
                        anchor.received_at,
                        &anchor.pose,
                        chunk_len,
                        step_s,
                        malformation,
                        &mut react,
                    );
                    let skewed = ArmId::ALL.iter().any(|a| {
                        anchor.measured_at.get(*a).seconds_since(observed_at).abs()
                            > cfg.max_anchor_skew_s
                    });
                    stats.bump("queries");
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
                    if policy_id != POLICY_A {
                        stats.inject("chunk_of_another_policy");
                    }
                    chunk_log.push(ChunkRecord {
                        observed_at,
                        anchor_at: anchor.measured_at,
                        frames_span_s,
                        policy: policy_id,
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
                            anchor_measured_at: anchor.measured_at,
                            frames_span_s,
                            policy: policy_id,
                            inferred_at: now,
                            step_s,
                            sequence,
                        },
                    });
                }
            }
        }

        // Maybe an early tick before the next scheduled one: a message woke the loop (and a
        // stop always does).
        let lo = t + 0.0005;
        let hi = next_scheduled - 0.0005;
        if hi > lo {
            if p_early > 0.0 && react.chance(p_early) {
                early_at = Some(react.range(lo, hi));
            }
            if let Some(e) = operator
                .estops
                .iter()
                .map(|e| e + 0.0003)
                .find(|e| *e > lo && *e < hi)
            {
                early_at = Some(early_at.map_or(e, |x: f64| x.min(e)));
            }
            if urgent_release_wake && out.state == GateState::Running {
                let woken = heartbeats
                    .iter()
                    .filter(|hb| {
                        hb.samples
                            .first()
                            .is_some_and(|(_, s)| configured(s.source))
                    })
                    .filter_map(|hb| hb.next_release_arrival(hi))
                    .map(|a| (a + world.range(0.0002, 0.001)).max(lo))
                    .fold(f64::INFINITY, f64::min);
                if woken < hi {
                    early_at = Some(early_at.map_or(woken, |x: f64| x.min(woken)));
                    stats.bump("release_wakes");
                }
            }
        }
        if example_filter.is_some() {
            last_events = events
                .iter()
                .map(event_summary)
                .collect::<Vec<_>>()
                .join(" | ");
        }
        prev_state = out.state;
        prev_t = t;
        tick_no += 1;
    }

    // Review 10: stopping the loop always holds and logs the stop.
    let end = ts(prev_t + 0.001);
    let command = gate.shutdown(end, robot.state.as_ref());
    events.clear();
    gate.drain(&mut events);
    stats.bump("shutdowns");
    if !matches!(command, GateCommand::Hold(_)) {
        violations.push((
            Rule::Shutdown,
            format!("shutdown sent {:?}", kind_of(&command)),
        ));
    }
    if !events.iter().any(|e| matches!(e.kind, EventKind::Stopped)) {
        violations.push((Rule::Shutdown, "shutdown logged no stop".into()));
    }
    if let GateCommand::Hold(Some(h)) = &command {
        check_hold_pose(h, robot.state.as_ref(), &mut violations);
    }

    let mut seen = [false; RULES.len()];
    for (rule, _) in &violations {
        stats.violations[rule.index()] += 1;
        seen[rule.index()] = true;
    }
    for (n, s) in stats.violating_schedules.iter_mut().zip(seen) {
        *n += u64::from(s);
    }
    for (k, v) in std::mem::take(&mut oracle.counters) {
        stats.add(k, v);
    }
    if !violations.is_empty() {
        stats.violating_seeds.push(seed);
    }
    stats.add("schedules_streaming", u64::from(schedule_servo > 0));
    stats.add("schedules_streaming_long", u64::from(schedule_servo >= 100));
    stats.add("schedules_teleop", u64::from(schedule_teleop > 0));
    if trace {
        println!(
            "trace of seed {seed:#x} ({kind:?}): sources {:?}, mode {mode:?}, step {step_s:.4} s x \
             {chunk_len}, cameras {:?}, teleoperates {teleoperates}, refuse holds {:?}, drift {}, \
             arm stalls {:?}, identity switch {identity_switch:?}, taped {taped_source:?}, \
             future releases {p_future_release:.2}, refuse motion {:?} p {:.4}, shaping \
             {shaping}",
            cfg.deadman_sources,
            cameras,
            faults.refuse_holds,
            faults.drift.is_some(),
            faults.arm_stalls,
            faults.refuse_motion,
            faults.p_refuse_motion
        );
        for l in &trace_lines {
            println!("{l}");
        }
        for (rule, msg) in &violations {
            println!("violation {rule:?}: {msg}");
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
        Some(earlier) if anchor_at.seconds_since(earlier.received_at) > 0.015 => {
            let dt = anchor_at.seconds_since(earlier.received_at);
            let speed: f64 = ArmId::ALL
                .iter()
                .map(|a| {
                    (anchor.get(*a).camera_from_tool.translation.vector
                        - earlier.pose.get(*a).camera_from_tool.translation.vector)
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
            let (d, dir) = nearest_exit(workspace, &p);
            let offset = dir * (d + rng.range(0.0003, 0.002));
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
        stats.count("schedules_streaming") * 10 >= stats.schedules * 7,
        "only {} of {} schedules streamed servo commands",
        stats.count("schedules_streaming"),
        stats.schedules
    );
    // Early ticks never stream, and teleoperation takes some of the time.
    assert!(
        stats.count("cmd_servo") * 6 >= stats.count("scheduled_ticks"),
        "servo commands are only {} of {} scheduled ticks",
        stats.count("cmd_servo"),
        stats.count("scheduled_ticks")
    );
    assert!(
        (stats.count("cmd_servo") + stats.count("cmd_teleop")) * 5
            >= stats.count("scheduled_ticks"),
        "motion commands are only {} of {} scheduled ticks",
        stats.count("cmd_servo") + stats.count("cmd_teleop"),
        stats.count("scheduled_ticks")
    );
    // Each injected cause class must actually have been hit. (Chunks older than the age limit
    // never reach the gate: the executor drops them, so `chunk_stale` holds are not expected.)
    for class in [
        "backend_stale",
        "arm_state_stale",
        "arm_not_ready",
        "non_finite_target",
        "step_too_large",
        "target_far_from_measured",
        "policy_output_invalid",
        "operator_stop",
        "did_not_hold",
    ] {
        assert!(
            stats.faults.get(class).copied().unwrap_or(0) > 0,
            "no {class} fault was provoked"
        );
    }
    for class in [
        "deadman_released",
        "frames_stale",
        "no_fresh_chunk",
        "anchor_skew",
        "frame_skew",
        "workspace",
        "command_refused",
    ] {
        assert!(
            stats.hold_reasons.get(class).copied().unwrap_or(0) > 0,
            "no {class} hold was provoked"
        );
    }
    // And each of the review's situations arose, and the oracle's rule for it was exercised.
    for what in [
        "early_ticks",
        "cmd_teleop",
        "approved_arm_commands",
        "awaiting_release_events",
        "ignored_source_events",
        "chunk_ignored_events",
        "hold_retried_events",
        "teleop_stopped_events",
        "servo_multi_contributor",
        "servo_expired_left_out",
        "chk_short_intervals",
        "chk_unscheduled_ticks",
        "chk_lost_source_ticks",
        "chk_teleop_goals",
        "chk_teleop_stale_in_teleop",
        "chk_arm_command_requests_in_fault",
        "chk_hold_retry",
        "chk_hold_refused_beyond_settle",
        "chk_drift_settled",
        "chk_steady_running_ticks",
        "shutdowns",
        "chk_motion_refused",
        "chk_arm_requests_while_held",
        "chk_resumes",
        "chk_resume_blocked_unreleased",
        "chk_future_release_clamped",
        "chk_shaped_servos",
        "chk_stop_in_fault",
        "cmd_servo_shaped",
    ] {
        assert!(stats.count(what) > 0, "{what}: none in any schedule");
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
        GateKind::ExtraTicks,
        GateKind::PerTickSteps,
        GateKind::TeleopOtherArm,
        GateKind::NewestOnly,
        GateKind::TimeoutResumes,
        GateKind::LostFailure,
        GateKind::ArmCmdInFault,
        GateKind::SnapshotFreshness,
        GateKind::SkewBlind,
        GateKind::HoldOnce,
        GateKind::SilentStop,
        GateKind::AnyPolicy,
        GateKind::Allocating,
        GateKind::RampHidesDeviation,
        GateKind::IgnoreMotionRefused,
        GateKind::TapedPedal,
        GateKind::FutureReleaseDropped,
    ];
    let mut missed = Vec::new();
    for kind in mutants {
        let mutant_started = Instant::now();
        let stats = run_many(kind, MUTANT_SEED, 0..MUTANT_SCHEDULES);
        let mutant_s = mutant_started.elapsed().as_secs_f64();
        let expected = kind.expected_rule().expect("a mutant");
        let caught = stats.violating_schedules[expected.index()];
        let v: Vec<String> = RULES
            .iter()
            .filter(|r| stats.violations[r.index()] > 0)
            .map(|r| format!("{r:?}={}", stats.violating_schedules[r.index()]))
            .collect();
        println!(
            "mutant {:<30} {}caught by {expected:?} in {caught} of {} schedules \
             ({} violations in {} schedules; schedules by rule: {}) [{mutant_s:.1} s]",
            format!("{kind:?}"),
            kind.defect().map_or(String::new(), |d| format!("({d}) ")),
            stats.schedules,
            stats.total_violations(),
            stats.violating_seeds.len(),
            v.join(", ")
        );
        if caught == 0 {
            missed.push(kind);
        }
    }
    println!(
        "mutation check: {} mutants, run time {:.2} s",
        mutants.len(),
        started.elapsed().as_secs_f64()
    );
    assert!(missed.is_empty(), "the oracle did not catch {missed:?}");
}

/// Prints a tick-by-tick trace of one schedule: `SRT_TRACE_SEED=<index or 0x seed>`, against
/// `SRT_TRACE_GATE=<mutant name>` (default the real gate). With `SRT_TRACE_FIND=motion` it
/// traces the first schedule with an uninjected motion fault (`shaped`: on a shaped target);
/// with `SRT_TRACE_FIND=<rule>`
/// (`Step`, `HoldRetry`, …) the first one violating that rule.
#[test]
#[ignore = "debugging aid"]
fn trace_one_schedule() {
    let gate = std::env::var("SRT_TRACE_GATE").unwrap_or_default();
    let kind = [
        GateKind::Naive,
        GateKind::ForgetHold,
        GateKind::AutoAck,
        GateKind::NoDiscard,
        GateKind::FiniteBlind,
        GateKind::ExtraTicks,
        GateKind::PerTickSteps,
        GateKind::TeleopOtherArm,
        GateKind::NewestOnly,
        GateKind::TimeoutResumes,
        GateKind::LostFailure,
        GateKind::ArmCmdInFault,
        GateKind::SnapshotFreshness,
        GateKind::SkewBlind,
        GateKind::HoldOnce,
        GateKind::SilentStop,
        GateKind::AnyPolicy,
        GateKind::Allocating,
        GateKind::RampHidesDeviation,
        GateKind::IgnoreMotionRefused,
        GateKind::TapedPedal,
        GateKind::FutureReleaseDropped,
    ]
    .into_iter()
    .find(|k| format!("{k:?}") == gate)
    .unwrap_or(GateKind::Real);
    let base = if kind == GateKind::Real {
        BASE_SEED
    } else {
        MUTANT_SEED
    };
    let find = std::env::var("SRT_TRACE_FIND").unwrap_or_default();
    if !find.is_empty() {
        let rule = RULES.iter().find(|r| format!("{r:?}") == find);
        for i in 0..SCHEDULES.max(MUTANT_SCHEDULES) {
            let s = run_schedule(seed_of(base, i), kind, false);
            let hit = match rule {
                Some(r) => s.violations[r.index()] > 0,
                None if find == "shaped" => s.count("uninjected_motion_faults_shaped") > 0,
                None => s.count("uninjected_motion_faults") > 0,
            };
            if hit {
                println!("schedule index {i}");
                run_schedule(seed_of(base, i), kind, true);
                return;
            }
        }
        println!("no schedule found");
        return;
    }
    let raw = std::env::var("SRT_TRACE_SEED").unwrap_or_else(|_| "0".to_owned());
    let seed = match raw.strip_prefix("0x") {
        Some(hex) => u64::from_str_radix(hex, 16).expect("hex seed"),
        None => seed_of(base, raw.parse().expect("schedule index")),
    };
    run_schedule(seed, kind, true);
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
        id: POLICY_A,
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
            max_anchor_skew_s: 0.0,
            max_frames_span_s: 0.0,
            policy: Some(POLICY_A),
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
            teleop: None,
            scheduled: true,
            hold_refused: false,
            motion_refused: false,
            shaped: None,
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
