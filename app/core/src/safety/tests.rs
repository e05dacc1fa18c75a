//! One test per rule of `SAFETY.md`, each driven by an injected clock.

use nalgebra::{UnitQuaternion, Vector3};

use super::*;
use crate::backend::{ArmCommand, ArmState, OperatingState, RobotCommand, RobotState};
use crate::camera::CameraId;
use crate::execution::{ExecutedTarget, PolicyId};
use crate::frames::{ArmId, ArmTarget, Bimanual, BimanualTarget, Pose, pose_from_parts};
use crate::representation::ActionRepresentation;
use crate::time::{Clock, ManualClock, Timestamp};

const TICK_S: f64 = 0.01;
const POLICY: PolicyId = PolicyId(0xA11CE);

fn home_pose(arm: ArmId) -> Pose {
    let x = if arm == ArmId::Psm1 { 0.03 } else { -0.03 };
    pose_from_parts(Vector3::new(x, 0.0, 0.12), UnitQuaternion::identity())
}

fn arm_state(arm: ArmId, at: Timestamp) -> ArmState {
    ArmState::ready(home_pose(arm), 0.2, at)
}

fn policy() -> PolicyInfo {
    PolicyInfo {
        name: "scripted-tissue-lift".into(),
        id: POLICY,
        representation: ActionRepresentation::HybridRelative,
        cameras: vec![CameraId::EndoscopeLeft, CameraId::WristPsm1],
    }
}

/// A control loop in miniature: a clock, a robot that reports fresh state and tracks the
/// last servo target, fresh cameras, and a deadman the test presses and releases.
struct Fixture {
    clock: ManualClock,
    gate: SafetyGate,
    robot: RobotState,
    /// Keep the robot's state arriving.
    robot_alive: bool,
    /// Keep the cameras delivering.
    cameras_alive: bool,
    frames: Vec<(CameraId, Timestamp)>,
    /// The deadman as the input thread sees it; `None` = the thread is frozen.
    deadman: Option<bool>,
    source: DeadmanSource,
    requests: Vec<Request>,
    candidate: Option<ExecutedTarget>,
    policy_error: Option<String>,
    teleop: Option<TeleopGoal>,
    /// The next tick is an early one (woken by an urgent message), not the scheduled one.
    early: bool,
    /// The backend refuses holds.
    refuse_holds: bool,
    /// Last tick's command was a hold the backend refused.
    hold_refused: bool,
    /// The next tick reports that last tick's motion command was refused.
    motion_refused: bool,
    /// What the control loop would send instead of the candidate's target (a resume blend).
    shaped: Option<BimanualTarget>,
    /// The robot follows servo targets (false: it keeps moving on its own, see `drift_m`).
    follow: bool,
    /// Added to PSM1's measured x every tick (an arm that does not stop).
    drift_m: f64,
    /// PSM2's own measurement keeps arriving (false: its topic stalled).
    psm2_alive: bool,
    /// Samples of other sources sent with every tick.
    extra_sources: Vec<(DeadmanSource, bool)>,
    events: Vec<SafetyEvent>,
}

impl Fixture {
    fn new(config: SafetyConfig) -> Self {
        let clock = ManualClock::new(Timestamp::from_secs_f64(10.0));
        let now = clock.now();
        let source = config.deadman_sources[0];
        Self {
            gate: SafetyGate::new(config).unwrap(),
            robot: RobotState {
                arms: Bimanual::new(arm_state(ArmId::Psm1, now), arm_state(ArmId::Psm2, now)),
                received_at: now,
                operator_present: None,
            },
            clock,
            robot_alive: true,
            cameras_alive: true,
            frames: CameraId::ALL.iter().map(|c| (*c, now)).collect(),
            deadman: Some(false),
            source,
            requests: vec![],
            candidate: None,
            policy_error: None,
            teleop: None,
            early: false,
            refuse_holds: false,
            hold_refused: false,
            motion_refused: false,
            shaped: None,
            follow: true,
            drift_m: 0.0,
            psm2_alive: true,
            extra_sources: vec![],
            events: vec![],
        }
    }

    fn now(&self) -> Timestamp {
        self.clock.now()
    }

    /// Advances one control period and runs one tick.
    fn tick(&mut self) -> TickOutput {
        self.tick_after(TICK_S)
    }

    /// Advances `dt_s` and runs one tick.
    fn tick_after(&mut self, dt_s: f64) -> TickOutput {
        self.clock.advance_s(dt_s);
        let now = self.now();
        self.robot
            .arms
            .psm1
            .measured_camera_from_tool
            .translation
            .vector
            .x += self.drift_m;
        if self.robot_alive {
            self.robot.received_at = now;
            self.robot.arms.psm1.measured_at = now;
            if self.psm2_alive {
                self.robot.arms.psm2.measured_at = now;
            }
        }
        if self.cameras_alive {
            for f in &mut self.frames {
                f.1 = now;
            }
        }
        let samples: Vec<DeadmanSample> = self
            .deadman
            .map(|held| DeadmanSample {
                source: self.source,
                held,
                sampled_at: now,
            })
            .into_iter()
            .chain(
                self.extra_sources
                    .iter()
                    .map(|&(source, held)| DeadmanSample {
                        source,
                        held,
                        sampled_at: now,
                    }),
            )
            .collect();
        let requests = std::mem::take(&mut self.requests);
        let policy_error = self.policy_error.take();
        let out = self.gate.tick(&TickInput {
            now,
            robot: Some(&self.robot),
            deadman: &samples,
            camera_frames: &self.frames,
            candidate: self.candidate.as_ref(),
            policy_error: policy_error.as_deref(),
            requests: &requests,
            teleop: self.teleop.as_ref(),
            scheduled: !std::mem::take(&mut self.early),
            hold_refused: self.hold_refused,
            motion_refused: std::mem::take(&mut self.motion_refused),
            shaped: self.shaped.as_ref(),
        });
        self.hold_refused = self.refuse_holds && matches!(out.command, GateCommand::Hold(_));
        let targets = match out.command {
            GateCommand::Servo(t) => t.map(|_, a| Some(a)),
            GateCommand::Teleop(t) => t,
            _ => Bimanual::default(),
        };
        if self.follow {
            // The robot tracks its goal exactly.
            for arm in ArmId::ALL {
                if let Some(t) = targets.get(arm) {
                    let a = self.robot.arms.get_mut(arm);
                    a.measured_camera_from_tool = t.camera_from_tool;
                    a.measured_jaw_rad = t.jaw_rad;
                }
            }
        }
        self.events.extend(self.gate.drain_events());
        out
    }

    /// Moves the clock to `now`, with the robot and cameras fresh then, and ticks with
    /// exactly these deadman samples (any stamps) and no candidate.
    fn tick_samples(&mut self, now: Timestamp, deadman: &[DeadmanSample]) -> TickOutput {
        self.clock.set(now);
        self.robot.received_at = now;
        self.robot.arms.psm1.measured_at = now;
        self.robot.arms.psm2.measured_at = now;
        for fr in &mut self.frames {
            fr.1 = now;
        }
        let out = self.gate.tick(&TickInput {
            now,
            robot: Some(&self.robot),
            deadman,
            camera_frames: &self.frames,
            candidate: None,
            policy_error: None,
            requests: &[],
            teleop: None,
            scheduled: true,
            hold_refused: false,
            motion_refused: false,
            shaped: None,
        });
        self.events.extend(self.gate.drain_events());
        out
    }

    fn ticks(&mut self, n: usize) -> Vec<TickOutput> {
        (0..n).map(|_| self.tick()).collect()
    }

    /// A candidate near the measured pose, observed and anchored `age_s` ago.
    fn fresh_candidate(&mut self, offset_m: f64) {
        let now = self.now();
        let target = self.robot.arms.as_ref().map(|_, a| {
            let mut p = a.measured_camera_from_tool;
            p.translation.vector.x += offset_m;
            ArmTarget::new(p, a.measured_jaw_rad)
        });
        self.candidate = Some(candidate(target, now));
    }

    /// Arms from Idle, presses the deadman, and feeds a fresh candidate: Running and
    /// streaming.
    fn running(config: SafetyConfig) -> Self {
        let mut f = Self::new(config);
        f.tick();
        assert_eq!(f.gate.state(), GateState::Idle);
        f.requests.push(Request::Arm(policy()));
        f.tick();
        assert_eq!(f.gate.state(), GateState::Armed);
        f.deadman = Some(true);
        let out = f.tick();
        assert_eq!(out.state, GateState::Running);
        assert!(out.reset_execution);
        f.fresh_candidate(0.0005);
        let out = f.tick();
        assert!(matches!(out.command, GateCommand::Servo(_)), "{out:?}");
        f
    }

    fn has_event(&self, pred: impl Fn(&EventKind) -> bool) -> bool {
        self.events.iter().any(|e| pred(&e.kind))
    }

    fn fault(&self) -> Option<FaultReason> {
        self.gate.snapshot(self.now()).fault
    }

    fn hold_reason(&self) -> Option<HoldReason> {
        self.gate.snapshot(self.now()).hold_reason
    }
}

fn candidate(target: BimanualTarget, observed_at: Timestamp) -> ExecutedTarget {
    ExecutedTarget {
        target,
        newest_observed_at: observed_at,
        oldest_observed_at: observed_at,
        max_anchor_skew_s: 0.0,
        max_frames_span_s: 0.0,
        policy: Some(POLICY),
        newest_inferred_at: observed_at,
        newest_sequence: 1,
        contributing_chunks: 1,
    }
}

fn is_hold(out: &TickOutput) -> bool {
    matches!(out.command, GateCommand::Hold(_))
}

#[test]
fn connects_and_disconnects_with_robot_state() {
    let mut f = Fixture::new(SafetyConfig::default());
    assert_eq!(f.gate.state(), GateState::Disconnected);
    f.tick();
    assert_eq!(f.gate.state(), GateState::Idle);
    f.robot_alive = false;
    // 100 ms limit: still Idle at 100 ms, Disconnected after.
    f.ticks(10);
    assert_eq!(f.gate.state(), GateState::Idle);
    f.tick();
    assert_eq!(f.gate.state(), GateState::Disconnected);
    f.robot_alive = true;
    f.tick();
    assert_eq!(f.gate.state(), GateState::Idle);
}

#[test]
fn arming_is_refused_unless_every_check_passes() {
    let mut f = Fixture::new(SafetyConfig::default());
    f.tick();
    // Deadman held at arm time: refused (a taped-down pedal must not start the robot).
    f.deadman = Some(true);
    f.requests.push(Request::Arm(policy()));
    f.tick();
    assert_eq!(f.gate.state(), GateState::Idle);
    assert!(f.has_event(
        |e| matches!(e, EventKind::ArmRefused { reason } if reason.contains("deadman"))
    ));
    f.deadman = Some(false);
    // An arm reporting an error.
    f.robot.arms.psm2.errors.push("PSM2: tracking error".into());
    f.requests.push(Request::Arm(policy()));
    f.tick();
    assert_eq!(f.gate.state(), GateState::Idle);
    assert!(
        f.has_event(|e| matches!(e, EventKind::ArmRefused { reason } if reason.contains("PSM2")))
    );
    f.robot.arms.psm2.errors.clear();
    // Not homed.
    f.robot.arms.psm1.is_homed = false;
    f.requests.push(Request::Arm(policy()));
    f.tick();
    assert!(f.has_event(
        |e| matches!(e, EventKind::ArmRefused { reason } if reason.contains("not homed"))
    ));
    f.robot.arms.psm1.is_homed = true;
    // A policy with no cameras.
    f.requests.push(Request::Arm(PolicyInfo {
        cameras: vec![],
        ..policy()
    }));
    f.tick();
    assert_eq!(f.gate.state(), GateState::Idle);
    // All good.
    f.requests.push(Request::Arm(policy()));
    f.tick();
    assert_eq!(f.gate.state(), GateState::Armed);
    assert!(f.has_event(|e| matches!(e, EventKind::Armed { policy, representation: ActionRepresentation::HybridRelative, .. } if policy == "scripted-tissue-lift")));
    // Arming again is not a valid request in Armed.
    f.requests.push(Request::Arm(policy()));
    f.tick();
    assert!(f.has_event(|e| matches!(e, EventKind::RequestIgnored { .. })));
}

#[test]
fn nothing_moves_before_the_deadman_is_held() {
    let mut f = Fixture::new(SafetyConfig::default());
    f.tick();
    f.requests.push(Request::Arm(policy()));
    f.fresh_candidate(0.0005);
    for out in f.ticks(50) {
        assert_eq!(out.state, GateState::Armed);
        assert_eq!(out.command, GateCommand::None);
    }
}

#[test]
fn press_starts_running_from_a_fresh_query() {
    let mut f = Fixture::new(SafetyConfig::default());
    f.tick();
    f.requests.push(Request::Arm(policy()));
    f.tick();
    // A candidate computed before the press: must never be executed.
    f.fresh_candidate(0.0005);
    f.deadman = Some(true);
    let out = f.tick();
    assert_eq!(out.state, GateState::Running);
    assert!(
        out.reset_execution,
        "the executor must discard stale chunks"
    );
    assert_eq!(out.command, GateCommand::None);
    let out = f.tick();
    assert_eq!(
        out.command,
        GateCommand::None,
        "a chunk observed before the press is stale"
    );
    f.fresh_candidate(0.0005);
    let out = f.tick();
    assert!(matches!(out.command, GateCommand::Servo(_)));
    assert!(f.has_event(|e| matches!(e, EventKind::Resumed)));
}

#[test]
fn release_holds_on_the_very_next_tick() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.fresh_candidate(0.0005);
    f.deadman = Some(false);
    let release_at = f.now();
    let out = f.tick();
    assert!(is_hold(&out), "{out:?}");
    assert_eq!(out.state, GateState::Holding);
    assert!(f.now().seconds_since(release_at) <= TICK_S + 1e-9);
    assert_eq!(f.hold_reason(), Some(HoldReason::DeadmanReleased));
    // Hold of the current measured pose.
    let GateCommand::Hold(Some(held)) = out.command else {
        panic!("hold carries the measured pose")
    };
    assert_eq!(
        held.psm1.camera_from_tool,
        f.robot.arms.psm1.measured_camera_from_tool
    );
    // And no further motion while released, however fresh the candidates.
    for _ in 0..30 {
        f.fresh_candidate(0.0005);
        assert_eq!(f.tick().command, GateCommand::None);
    }
    assert!(f.has_event(|e| matches!(
        e,
        EventKind::DeadmanReleased {
            timed_out: false,
            ..
        }
    )));
}

#[test]
fn deadman_is_a_heartbeat_so_a_frozen_input_thread_stops_motion() {
    let mut f = Fixture::running(SafetyConfig::default());
    // The input thread freezes with the button "held": no more samples.
    f.deadman = None;
    let frozen_at = f.now();
    let mut held_until = None;
    for _ in 0..20 {
        f.fresh_candidate(0.0005);
        let out = f.tick();
        if is_hold(&out) {
            held_until = Some(f.now());
            break;
        }
        assert!(matches!(out.command, GateCommand::Servo(_)));
    }
    let held_at = held_until.expect("the stale heartbeat must stop motion");
    let waited = held_at.seconds_since(frozen_at);
    // The last sample was taken at `frozen_at`; it is stale once older than 100 ms.
    assert!(
        waited > 0.1 - 1e-9 && waited <= 0.1 + TICK_S + 1e-9,
        "{waited}"
    );
    assert!(f.has_event(|e| matches!(
        e,
        EventKind::DeadmanReleased {
            timed_out: true,
            ..
        }
    )));
}

#[test]
fn pressing_again_resumes_from_the_current_pose() {
    let mut f = Fixture::running(SafetyConfig::default());
    let GateCommand::Servo(before_hold) = f.tick().command else {
        panic!("streaming")
    };
    f.deadman = Some(false);
    assert!(is_hold(&f.tick()));
    // While holding, the tool settles 1.5 mm away from the last target (tissue pushed it;
    // backlash): "where it would have been" and "where it is" now differ.
    f.robot
        .arms
        .psm1
        .measured_camera_from_tool
        .translation
        .vector
        .x -= 0.0015;
    f.robot
        .arms
        .psm2
        .measured_camera_from_tool
        .translation
        .vector
        .x -= 0.0015;
    // A chunk made before the resume, continuing the old motion, must never run.
    let stale = f.candidate.expect("a candidate");
    f.ticks(5);
    f.deadman = Some(true);
    let out = f.tick();
    assert_eq!(out.state, GateState::Running);
    assert!(out.reset_execution);
    f.candidate = Some(stale);
    assert_eq!(f.tick().command, GateCommand::None, "stale chunk discarded");
    // A fresh chunk 0.5 mm from the CURRENT pose runs, although it is 1.5 mm from the last
    // target sent before the hold (more than one step from there).
    f.fresh_candidate(0.0005);
    let fresh = f.candidate.expect("a candidate").target;
    let GateCommand::Servo(t) = f.tick().command else {
        panic!("fresh chunk runs: {:?}", f.fault())
    };
    assert_eq!(t, fresh);
    for arm in ArmId::ALL {
        let from_old = crate::frames::translation_distance_m(
            &t.get(arm).camera_from_tool,
            &before_hold.get(arm).camera_from_tool,
        );
        assert!(from_old > 0.0009, "{arm}: {from_old}");
    }
}

#[test]
fn any_configured_source_released_means_released() {
    let config = SafetyConfig {
        deadman_sources: vec![DeadmanSource::FootPedal, DeadmanSource::OperatorPresent],
        ..SafetyConfig::default()
    };
    let mut f = Fixture::new(config);
    f.source = DeadmanSource::FootPedal;
    f.tick();
    f.requests.push(Request::Arm(policy()));
    f.tick();
    // Pedal held, operator not present (from the robot): not held.
    f.deadman = Some(true);
    f.robot.operator_present = Some((false, f.now()));
    f.ticks(3);
    assert_eq!(f.gate.state(), GateState::Armed);
    // Both held: running.
    for _ in 0..2 {
        f.robot.operator_present = Some((true, f.now().add_secs_f64(TICK_S)));
        f.tick();
    }
    assert_eq!(f.gate.state(), GateState::Running);
    let snap = f.gate.snapshot(f.now());
    assert_eq!(snap.deadman_sources.len(), 2);
    assert!(snap.deadman_sources.iter().all(|(_, held)| *held));
    // The robot's operator-present sensor says released while the pedal is still held.
    f.robot.operator_present = Some((false, f.now().add_secs_f64(TICK_S)));
    let out = f.tick();
    assert!(is_hold(&out));
    assert!(f.has_event(|e| matches!(e, EventKind::DeadmanReleased { sources, .. } if sources == &vec![DeadmanSource::OperatorPresent])));
}

#[test]
fn operator_presence_counts_only_from_the_robot_never_from_a_message() {
    let config = SafetyConfig {
        deadman_sources: vec![DeadmanSource::OperatorPresent],
        ..SafetyConfig::default()
    };
    let mut f = Fixture::new(config);
    f.source = DeadmanSource::OperatorPresent;
    f.robot.operator_present = None;
    f.tick();
    f.requests.push(Request::Arm(policy()));
    f.tick();
    // A message claiming the operator is present, every tick: ignored.
    f.deadman = Some(true);
    f.ticks(5);
    assert_eq!(f.gate.state(), GateState::Armed);
    // The robot's own sensor: running.
    f.deadman = None;
    for _ in 0..2 {
        f.robot.operator_present = Some((true, f.now().add_secs_f64(TICK_S)));
        f.tick();
    }
    assert_eq!(f.gate.state(), GateState::Running);
}

#[test]
fn future_dated_and_out_of_order_samples_do_not_count() {
    let mut f = Fixture::new(SafetyConfig::default());
    f.tick();
    f.requests.push(Request::Arm(policy()));
    f.tick();
    f.deadman = None;
    // A sample stamped 1 s in the future would otherwise keep the deadman "fresh" for 1.1 s.
    let now = f.now().add_secs_f64(TICK_S);
    let future = DeadmanSample {
        source: DeadmanSource::Keyboard,
        held: true,
        sampled_at: now.add_secs_f64(1.0),
    };
    let out = f.gate.tick(&TickInput {
        now,
        robot: Some(&f.robot),
        deadman: &[future],
        camera_frames: &f.frames,
        candidate: None,
        policy_error: None,
        requests: &[],
        teleop: None,
        scheduled: true,
        hold_refused: false,
        motion_refused: false,
        shaped: None,
    });
    assert_eq!(out.state, GateState::Armed);
    // A release sample that arrives late but is newer than an earlier "held" wins.
    let mut g = SafetyGate::new(SafetyConfig::default()).unwrap();
    let t = Timestamp::from_secs_f64(5.0);
    let robot = RobotState {
        received_at: t,
        ..f.robot.clone()
    };
    let samples = [
        DeadmanSample {
            source: DeadmanSource::Keyboard,
            held: false,
            sampled_at: t,
        },
        DeadmanSample {
            source: DeadmanSource::Keyboard,
            held: true,
            sampled_at: t.add_secs_f64(-0.005),
        },
    ];
    g.tick(&TickInput {
        now: t,
        robot: Some(&robot),
        deadman: &samples,
        camera_frames: &[],
        candidate: None,
        policy_error: None,
        requests: &[],
        teleop: None,
        scheduled: true,
        hold_refused: false,
        motion_refused: false,
        shaped: None,
    });
    assert!(!g.snapshot(t).deadman_held);
}

#[test]
fn non_finite_target_faults_and_latches_until_acknowledged() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.fresh_candidate(0.0005);
    if let Some(c) = f.candidate.as_mut() {
        c.target.psm2.camera_from_tool.translation.vector.y = f64::NAN;
    }
    let out = f.tick();
    assert_eq!(out.state, GateState::Fault);
    assert!(is_hold(&out));
    assert_eq!(
        f.fault(),
        Some(FaultReason::NonFiniteTarget { arm: ArmId::Psm2 })
    );
    // Latched: fresh good targets, deadman held, re-press, disarm — nothing leaves Fault.
    f.fresh_candidate(0.0005);
    f.deadman = Some(false);
    f.tick();
    f.deadman = Some(true);
    f.requests.push(Request::Disarm);
    for out in f.ticks(20) {
        assert_eq!(out.state, GateState::Fault);
        assert_eq!(out.command, GateCommand::None);
    }
    f.requests.push(Request::AcknowledgeFault);
    f.tick();
    assert_eq!(f.gate.state(), GateState::Idle);
    assert!(f.has_event(|e| matches!(e, EventKind::FaultAcknowledged)));
    assert!(
        f.gate.snapshot(f.now()).policy.is_none(),
        "acknowledging disarms"
    );
}

#[test]
fn policy_output_errors_fault_with_the_reason() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.policy_error =
        Some("cannot decode chunk step 3, arm PSM1: entry 4 is not finite (NaN)".into());
    let out = f.tick();
    assert_eq!(out.state, GateState::Fault);
    let reason = f.fault().unwrap();
    assert!(reason.to_string().contains("step 3, arm PSM1"), "{reason}");
    // Also while merely Armed.
    let mut f = Fixture::new(SafetyConfig::default());
    f.tick();
    f.requests.push(Request::Arm(policy()));
    f.tick();
    f.policy_error = Some("NaN".into());
    f.tick();
    assert_eq!(f.gate.state(), GateState::Fault);
}

#[test]
fn per_step_translation_rotation_and_jaw_limits_fault() {
    let config = SafetyConfig::default();
    // Translation: 1.5 mm in one tick against a 1 mm limit.
    let mut f = Fixture::running(config.clone());
    f.fresh_candidate(0.0015);
    let out = f.tick();
    assert_eq!(out.state, GateState::Fault);
    assert!(matches!(
        f.fault(),
        Some(FaultReason::StepTooLarge {
            quantity: StepQuantity::Translation,
            arm: ArmId::Psm1,
            ..
        })
    ));
    // Rotation: 0.05 rad against 0.035.
    let mut f = Fixture::running(config.clone());
    f.fresh_candidate(0.0);
    if let Some(c) = f.candidate.as_mut() {
        c.target.psm2.camera_from_tool.rotation *=
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.05);
    }
    f.tick();
    assert!(matches!(
        f.fault(),
        Some(FaultReason::StepTooLarge {
            quantity: StepQuantity::Rotation,
            arm: ArmId::Psm2,
            ..
        })
    ));
    // Jaw: 0.08 rad against 0.05.
    let mut f = Fixture::running(config.clone());
    f.fresh_candidate(0.0);
    if let Some(c) = f.candidate.as_mut() {
        c.target.psm1.jaw_rad += 0.08;
    }
    f.tick();
    assert!(matches!(
        f.fault(),
        Some(FaultReason::StepTooLarge {
            quantity: StepQuantity::Jaw,
            ..
        })
    ));
    let text = f.fault().unwrap().to_string();
    assert!(
        text.contains("jaw moved") && text.contains("0.050"),
        "{text}"
    );
    // Just inside every limit streams.
    let mut f = Fixture::running(config);
    for _ in 0..10 {
        f.fresh_candidate(0.00099);
        assert!(matches!(f.tick().command, GateCommand::Servo(_)));
    }
}

#[test]
fn steps_are_measured_against_the_last_command_not_the_lagging_measurement() {
    let mut f = Fixture::running(SafetyConfig::default());
    // The robot stops tracking (measured stays put) while targets creep 0.9 mm per tick:
    // each step is fine, but the target walks away from the measured pose until the
    // deviation limit (10 mm) faults it.
    let start = f.robot.arms.psm1.measured_camera_from_tool;
    let mut offset = 0.0;
    let mut faulted = false;
    for _ in 0..30 {
        offset += 0.0009;
        let mut target = f
            .robot
            .arms
            .as_ref()
            .map(|_, a| ArmTarget::new(a.measured_camera_from_tool, a.measured_jaw_rad));
        target.psm1.camera_from_tool = start;
        target.psm1.camera_from_tool.translation.vector.x += offset;
        target.psm2 = ArmTarget::new(
            f.robot.arms.psm2.measured_camera_from_tool,
            f.robot.arms.psm2.measured_jaw_rad,
        );
        f.candidate = Some(candidate(target, f.now()));
        let out = f.tick();
        f.robot.arms.psm1.measured_camera_from_tool = start;
        if out.state == GateState::Fault {
            faulted = true;
            break;
        }
    }
    assert!(faulted);
    assert!(
        matches!(f.fault(), Some(FaultReason::TargetFarFromMeasured { arm: ArmId::Psm1, translation_m, .. }) if translation_m > 0.01)
    );
}

#[test]
fn target_far_from_measured_is_a_fault_not_a_clamp() {
    let config = SafetyConfig {
        max_step_translation_m: 0.05,
        ..SafetyConfig::default()
    };
    let mut f = Fixture::running(config);
    f.fresh_candidate(0.02);
    let out = f.tick();
    assert_eq!(out.state, GateState::Fault);
    assert!(is_hold(&out));
    let reason = f.fault().unwrap();
    assert!(matches!(reason, FaultReason::TargetFarFromMeasured { .. }));
    assert!(reason.to_string().contains("20.0 mm"), "{reason}");
}

#[test]
fn workspace_exit_holds_and_needs_a_new_press() {
    let config = SafetyConfig {
        workspace: Workspace::Box {
            min_m: [-0.1, -0.1, 0.02],
            max_m: [0.0305, 0.1, 0.25],
        },
        ..SafetyConfig::default()
    };
    let mut f = Fixture::running(config);
    // psm1 sits at x = 30.5 mm after the first step; 0.5 mm more leaves the box.
    f.fresh_candidate(0.0005);
    let out = f.tick();
    assert_eq!(out.state, GateState::Holding, "{out:?}");
    assert!(is_hold(&out));
    assert!(matches!(
        f.hold_reason(),
        Some(HoldReason::Workspace {
            arm: ArmId::Psm1,
            ..
        })
    ));
    // A target back inside does not resume by itself while the deadman stays held.
    f.fresh_candidate(-0.0005);
    for out in f.ticks(10) {
        assert_eq!(out.state, GateState::Holding);
        assert_eq!(out.command, GateCommand::None);
    }
    // Release and press: resumes.
    f.deadman = Some(false);
    f.tick();
    f.deadman = Some(true);
    let out = f.tick();
    assert_eq!(out.state, GateState::Running);
    assert!(out.reset_execution);
}

#[test]
fn jaw_outside_range_is_clipped_and_logged_once() {
    let mut f = Fixture::running(SafetyConfig {
        max_step_jaw_rad: 10.0,
        max_speed_jaw_rad_per_s: 1000.0,
        ..SafetyConfig::default()
    });
    for _ in 0..5 {
        f.fresh_candidate(0.0);
        if let Some(c) = f.candidate.as_mut() {
            c.target.psm2.jaw_rad = 2.0;
        }
        let GateCommand::Servo(t) = f.tick().command else {
            panic!("clipping is not a fault")
        };
        assert!((t.psm2.jaw_rad - 1.396).abs() < 1e-12);
    }
    let hits = f
        .events
        .iter()
        .filter(|e| {
            matches!(
                e.kind,
                EventKind::LimitHit {
                    arm: ArmId::Psm2,
                    ..
                }
            )
        })
        .count();
    assert_eq!(hits, 1, "logged when clipping starts, not every tick");
}

#[test]
fn stale_camera_frames_hold() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.cameras_alive = false;
    // 200 ms limit.
    let mut held = None;
    for i in 0..30 {
        f.fresh_candidate(0.0);
        let out = f.tick();
        if is_hold(&out) {
            held = Some(i);
            break;
        }
    }
    assert_eq!(
        held,
        Some(20),
        "held on the first tick a frame is older than 200 ms"
    );
    assert!(matches!(
        f.hold_reason(),
        Some(HoldReason::FramesStale {
            camera: CameraId::EndoscopeLeft,
            ..
        })
    ));
    // Cameras the policy does not use do not matter.
    let mut f = Fixture::running(SafetyConfig::default());
    for frame in &mut f.frames {
        if frame.0 == CameraId::WristPsm2 {
            frame.1 = Timestamp::ZERO;
        }
    }
    f.fresh_candidate(0.0);
    assert!(matches!(f.tick().command, GateCommand::Servo(_)));
}

#[test]
fn frames_recovering_does_not_resume_without_a_new_press() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.cameras_alive = false;
    f.ticks(25);
    assert_eq!(f.gate.state(), GateState::Holding);
    f.cameras_alive = true;
    f.fresh_candidate(0.0);
    for out in f.ticks(10) {
        assert_eq!(out.state, GateState::Holding);
    }
}

#[test]
fn old_chunks_are_not_executed() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.fresh_candidate(0.0);
    // The same candidate, never refreshed: it ages past 500 ms.
    let mut outs = vec![];
    for _ in 0..60 {
        let out = f.tick();
        outs.push(out);
        if out.state != GateState::Running {
            break;
        }
    }
    assert_eq!(f.gate.state(), GateState::Holding);
    assert!(matches!(f.hold_reason(), Some(HoldReason::ChunkStale { age_s }) if age_s > 0.5));
    let servos = outs
        .iter()
        .filter(|o| matches!(o.command, GateCommand::Servo(_)))
        .count();
    assert_eq!(servos, 50, "executed only while younger than 500 ms");
}

#[test]
fn no_fresh_chunk_after_resume_holds() {
    let mut f = Fixture::new(SafetyConfig::default());
    f.tick();
    f.requests.push(Request::Arm(policy()));
    f.tick();
    f.deadman = Some(true);
    f.tick();
    // Inference never answers.
    let outs = f.ticks(60);
    assert!(
        outs.iter()
            .all(|o| !matches!(o.command, GateCommand::Servo(_)))
    );
    assert!(matches!(
        f.hold_reason(),
        Some(HoldReason::NoFreshChunk { .. })
    ));
}

#[test]
fn anchor_measured_away_from_the_frames_holds() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.fresh_candidate(0.0);
    if let Some(c) = f.candidate.as_mut() {
        c.max_anchor_skew_s = 0.05;
    }
    let out = f.tick();
    assert_eq!(out.state, GateState::Holding);
    assert!(
        matches!(f.hold_reason(), Some(HoldReason::AnchorSkew { skew_s }) if (skew_s - 0.05).abs() < 1e-6)
    );
}

#[test]
fn backend_health_faults_while_engaged() {
    // An error reported by an arm.
    let mut f = Fixture::running(SafetyConfig::default());
    f.robot.arms.psm1.errors.push("PSM1: joint 3 limit".into());
    let out = f.tick();
    assert_eq!(out.state, GateState::Fault);
    assert!(is_hold(&out));
    assert!(f.fault().unwrap().to_string().contains("joint 3 limit"));
    // An arm disabled under us.
    let mut f = Fixture::running(SafetyConfig::default());
    f.robot.arms.psm2.operating_state = OperatingState::Disabled;
    f.tick();
    assert!(matches!(
        f.fault(),
        Some(FaultReason::ArmNotReady {
            arm: ArmId::Psm2,
            ..
        })
    ));
    // State updates stop arriving (robot disconnected).
    let mut f = Fixture::running(SafetyConfig::default());
    f.robot_alive = false;
    let mut faulted_after = None;
    for i in 1..=20 {
        f.fresh_candidate(0.0);
        let out = f.tick();
        if out.state == GateState::Fault {
            faulted_after = Some(i);
            break;
        }
    }
    assert_eq!(
        faulted_after,
        Some(11),
        "faults on the first tick the state is older than 100 ms"
    );
    assert!(matches!(f.fault(), Some(FaultReason::BackendStale { .. })));
    // Acknowledging while still disconnected lands in Disconnected, not Idle.
    f.requests.push(Request::AcknowledgeFault);
    f.tick();
    assert_eq!(f.gate.state(), GateState::Disconnected);
}

#[test]
fn disarm_while_running_holds_and_goes_idle() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.requests.push(Request::Disarm);
    let out = f.tick();
    assert_eq!(out.state, GateState::Idle);
    assert!(is_hold(&out));
    f.fresh_candidate(0.0);
    for out in f.ticks(10) {
        assert_eq!(out.command, GateCommand::None);
    }
}

#[test]
fn emergency_stop_latches_from_any_state() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.requests.push(Request::EmergencyStop);
    let out = f.tick();
    assert_eq!(out.state, GateState::Fault);
    assert!(is_hold(&out));
    assert_eq!(f.fault(), Some(FaultReason::OperatorStop));
    let mut f = Fixture::new(SafetyConfig::default());
    f.tick();
    f.requests.push(Request::EmergencyStop);
    f.tick();
    assert_eq!(f.gate.state(), GateState::Fault);
}

#[test]
fn event_log_records_the_session_readably() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.deadman = Some(false);
    f.tick();
    f.requests.push(Request::Disarm);
    f.tick();
    let lines: Vec<String> = f.events.iter().map(ToString::to_string).collect();
    let joined = lines.join("\n");
    for needle in [
        "state Disconnected → Idle",
        "armed policy `scripted-tissue-lift` (hybrid-relative), id 000a11ce",
        "deadman pressed",
        "resumed from the current pose",
        "deadman released (keyboard)",
        "holding: deadman released",
        "disarmed",
        "state Holding → Idle",
    ] {
        assert!(joined.contains(needle), "missing {needle:?} in\n{joined}");
    }
    // Timestamps are non-decreasing and come from the injected clock.
    assert!(f.events.windows(2).all(|w| w[0].at <= w[1].at));
    assert!(f.events[0].at >= Timestamp::from_secs_f64(10.0));
    // Events serialise for the on-disk session log.
    let json = serde_json::to_string(&f.events).unwrap();
    assert!(json.contains("\"event\":\"armed\""));
}

#[test]
fn invalid_config_is_refused() {
    let err = SafetyGate::new(SafetyConfig {
        deadman_timeout_s: 0.0,
        ..SafetyConfig::default()
    })
    .unwrap_err();
    assert_eq!(err.field, "deadman_timeout_s");
}

#[test]
fn a_tie_between_held_and_released_samples_is_a_release() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.deadman = None;
    let now = f.now().add_secs_f64(TICK_S);
    let samples = [
        DeadmanSample {
            source: DeadmanSource::Keyboard,
            held: false,
            sampled_at: now,
        },
        DeadmanSample {
            source: DeadmanSource::Keyboard,
            held: true,
            sampled_at: now,
        },
    ];
    f.robot.received_at = now;
    let out = f.gate.tick(&TickInput {
        now,
        robot: Some(&f.robot),
        deadman: &samples,
        camera_frames: &f.frames,
        candidate: None,
        policy_error: None,
        requests: &[],
        teleop: None,
        scheduled: true,
        hold_refused: false,
        motion_refused: false,
        shaped: None,
    });
    assert!(is_hold(&out), "{out:?}");
}

#[test]
fn a_hold_never_masks_a_fault_on_the_other_arm() {
    let config = SafetyConfig {
        workspace: Workspace::Box {
            min_m: [-0.1, -0.1, 0.02],
            max_m: [0.0305, 0.1, 0.25],
        },
        ..SafetyConfig::default()
    };
    let mut f = Fixture::running(config);
    // psm1 steps just outside the workspace (a hold), psm2 is 20 mm off (a fault).
    f.fresh_candidate(0.0005);
    if let Some(c) = f.candidate.as_mut() {
        c.target.psm2.camera_from_tool.translation.vector.y += 0.02;
    }
    let out = f.tick();
    assert_eq!(out.state, GateState::Fault);
    assert!(matches!(
        f.fault(),
        Some(FaultReason::TargetFarFromMeasured {
            arm: ArmId::Psm2,
            ..
        })
    ));
}

#[test]
fn a_gap_in_targets_holds_only_after_the_chunk_age_limit() {
    let mut f = Fixture::running(SafetyConfig::default());
    // Stream for 1 s.
    for _ in 0..100 {
        f.fresh_candidate(0.0);
        assert!(matches!(f.tick().command, GateCommand::Servo(_)));
    }
    // Then chunk execution has nothing for a while (e.g. a chunk ran out): no motion, but
    // no hold until 500 ms have passed since the last target.
    f.candidate = None;
    let outs = f.ticks(60);
    let first_hold = outs.iter().position(is_hold).expect("holds eventually");
    assert_eq!(
        first_hold, 50,
        "waited from the last target sent, not from the resume"
    );
    assert!(
        outs[..first_hold]
            .iter()
            .all(|o| o.command == GateCommand::None)
    );
    assert!(
        matches!(f.hold_reason(), Some(HoldReason::NoFreshChunk { waited_s }) if waited_s > 0.5 && waited_s < 0.52)
    );
}

// --- Regression tests for the review of 2026-12 (SAFETY.md lists them by defect) ----------

/// Defect 1: the step limits were per command, whatever the time between commands, so a
/// loop that streamed 2–3× per period moved 2–3× faster than the limits meant.
#[test]
fn speed_is_capped_by_the_time_since_the_last_command() {
    let mut f = Fixture::running(SafetyConfig::default());
    // 0.8 mm in 6 ms is 0.13 m/s: within the 1 mm step, over the 0.1 m/s speed limit.
    f.fresh_candidate(0.0008);
    let out = f.tick_after(0.006);
    assert_eq!(out.state, GateState::Fault, "{out:?}");
    let Some(FaultReason::StepTooLarge {
        quantity: StepQuantity::Translation,
        limit,
        interval_s,
        ..
    }) = f.fault()
    else {
        panic!("{:?}", f.fault())
    };
    assert!((interval_s - 0.006).abs() < 1e-9, "{interval_s}");
    assert!((limit - 0.0006).abs() < 1e-9, "{limit}");
}

/// Defect 1 (`--rate-hz 1000`): at 1 kHz the same per-command step would be 1 m/s.
#[test]
fn a_faster_loop_does_not_move_faster() {
    let config = SafetyConfig {
        control_period_s: 0.001,
        ..SafetyConfig::default()
    };
    let mut f = Fixture::new(config);
    f.tick_after(0.001);
    f.requests.push(Request::Arm(policy()));
    f.tick_after(0.001);
    f.deadman = Some(true);
    assert_eq!(f.tick_after(0.001).state, GateState::Running);
    f.fresh_candidate(0.00005);
    assert!(matches!(f.tick_after(0.001).command, GateCommand::Servo(_)));
    // 0.5 mm per 1 ms tick is 0.5 m/s.
    f.fresh_candidate(0.0005);
    let out = f.tick_after(0.001);
    assert_eq!(out.state, GateState::Fault, "{out:?}");
}

/// Defect 1: a tick run early (the loop woke on a message) may hold but never streams, and
/// a scheduled tick that comes too soon after the last command streams nothing.
#[test]
fn at_most_one_motion_command_per_control_period() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.fresh_candidate(0.0001);
    f.early = true;
    assert_eq!(f.tick_after(0.002).command, GateCommand::None);
    assert_eq!(f.gate.state(), GateState::Running);
    f.fresh_candidate(0.0001);
    assert_eq!(f.tick_after(0.002).command, GateCommand::None, "too soon");
    f.fresh_candidate(0.0001);
    assert!(matches!(f.tick_after(0.006).command, GateCommand::Servo(_)));
    // An early tick on a release holds at once.
    f.deadman = Some(false);
    f.early = true;
    assert!(is_hold(&f.tick_after(0.001)));
}

/// Defect 1: samples from sources that are not configured are ignored, and logged once.
#[test]
fn unconfigured_sources_are_ignored_and_logged_once() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.extra_sources = vec![
        (DeadmanSource::OnScreen, false),
        (DeadmanSource::Gamepad, false),
    ];
    for _ in 0..20 {
        f.fresh_candidate(0.0003);
        assert!(matches!(f.tick().command, GateCommand::Servo(_)));
    }
    let ignored: Vec<_> = f
        .events
        .iter()
        .filter_map(|e| match e.kind {
            EventKind::DeadmanSourceIgnored { source } => Some(source),
            _ => None,
        })
        .collect();
    assert_eq!(
        ignored,
        vec![DeadmanSource::OnScreen, DeadmanSource::Gamepad]
    );
}

/// Defect 3: with ensembling the oldest chunk weighs most; the gate checked the newest.
#[test]
fn a_contributor_older_than_the_age_limit_holds() {
    let mut f = Fixture::running(SafetyConfig::default());
    for _ in 0..80 {
        f.fresh_candidate(0.0001);
        f.tick();
    }
    assert_eq!(f.gate.state(), GateState::Running);
    f.fresh_candidate(0.0001);
    if let Some(c) = f.candidate.as_mut() {
        // The newest contributor is fresh; the oldest was observed 0.6 s ago.
        c.oldest_observed_at = c.newest_observed_at.add_secs_f64(-0.6);
        c.contributing_chunks = 12;
    }
    let out = f.tick();
    assert_eq!(out.state, GateState::Holding);
    assert!(
        matches!(f.hold_reason(), Some(HoldReason::ChunkStale { age_s }) if age_s > 0.6),
        "{:?}",
        f.hold_reason()
    );
}

/// Defect 4: a heartbeat that comes back after a timeout is not a new press.
#[test]
fn a_heartbeat_that_comes_back_does_not_resume_motion() {
    let mut f = Fixture::running(SafetyConfig::default());
    // The input thread freezes for 150 ms while the surgeon keeps holding.
    f.deadman = None;
    f.ticks(15);
    assert_eq!(f.gate.state(), GateState::Holding);
    assert!(f.has_event(|e| matches!(
        e,
        EventKind::DeadmanAwaitingRelease {
            source: DeadmanSource::Keyboard
        }
    )));
    // It comes back, still held: no motion, however long.
    f.deadman = Some(true);
    for _ in 0..50 {
        f.fresh_candidate(0.0001);
        let out = f.tick();
        assert_eq!(out.state, GateState::Holding);
        assert!(!matches!(out.command, GateCommand::Servo(_)));
    }
    let snap = f.gate.snapshot(f.now());
    assert_eq!(snap.awaiting_release, vec![DeadmanSource::Keyboard]);
    assert!(!snap.deadman_held);
    // The operator's own release, then a press: running again.
    f.deadman = Some(false);
    f.tick();
    f.deadman = Some(true);
    assert_eq!(f.tick().state, GateState::Running);
}

/// Defect 4: a release delivered late, but sampled after the lost heartbeat, counts; one
/// sampled before it does not.
#[test]
fn only_a_release_after_the_lost_heartbeat_re_enables_the_source() {
    let mut f = Fixture::running(SafetyConfig::default());
    let last_held = f.now();
    f.deadman = None;
    f.ticks(15);
    // A release sampled before the last held sample (out of order): does not count.
    let now = f.now().add_secs_f64(TICK_S);
    let late_old_release = DeadmanSample {
        source: DeadmanSource::Keyboard,
        held: false,
        sampled_at: last_held.add_secs_f64(-0.005),
    };
    let held_now = DeadmanSample {
        held: true,
        sampled_at: now,
        ..late_old_release
    };
    let out = f.tick_samples(now, &[late_old_release, held_now]);
    assert_eq!(out.state, GateState::Holding);
    // A release delivered late but sampled after the lost heartbeat counts: then a press
    // resumes.
    let now = now.add_secs_f64(TICK_S);
    let late_release = DeadmanSample {
        sampled_at: now.add_secs_f64(-0.004),
        ..late_old_release
    };
    assert_eq!(
        f.tick_samples(now, &[late_release]).state,
        GateState::Holding
    );
    assert!(f.gate.snapshot(now).awaiting_release.is_empty());
    let now = now.add_secs_f64(TICK_S);
    let held_now = DeadmanSample {
        sampled_at: now,
        ..held_now
    };
    assert_eq!(f.tick_samples(now, &[held_now]).state, GateState::Running);
}

/// Defect 6: in Fault only acknowledge and stop are accepted; every refusal is logged.
#[test]
fn a_latched_fault_accepts_only_acknowledge_and_stop() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.requests.push(Request::EmergencyStop);
    assert_eq!(f.tick().state, GateState::Fault);
    f.deadman = Some(false);
    for command in [ArmCommand::Enable, ArmCommand::Home, ArmCommand::Disable] {
        f.requests.push(Request::ArmCommand {
            arm: ArmId::Psm1,
            command,
        });
    }
    f.requests.push(Request::Disarm);
    f.requests.push(Request::Arm(policy()));
    f.tick();
    assert!(f.gate.approved_commands().is_empty());
    assert_eq!(f.gate.state(), GateState::Fault);
    let refusals = f
        .events
        .iter()
        .filter(|e| matches!(&e.kind, EventKind::RequestIgnored { reason, .. } if reason.contains("fault is latched")))
        .count();
    assert_eq!(refusals, 5);
    f.requests.push(Request::AcknowledgeFault);
    assert_eq!(f.tick().state, GateState::Idle);
    f.requests.push(Request::ArmCommand {
        arm: ArmId::Psm2,
        command: ArmCommand::Home,
    });
    f.tick();
    assert_eq!(
        f.gate.approved_commands(),
        &[RobotCommand {
            arm: ArmId::Psm2,
            command: ArmCommand::Home
        }]
    );
    // Motion commands never pass as arm commands.
    f.requests.push(Request::ArmCommand {
        arm: ArmId::Psm2,
        command: ArmCommand::Hold,
    });
    f.tick();
    assert!(f.gate.approved_commands().is_empty());
}

/// Defect 7: each arm publishes on its own; a dead PSM2 topic must not go unnoticed.
#[test]
fn each_arm_s_own_measurement_must_be_fresh() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.psm2_alive = false;
    let mut ticks = 0;
    while f.gate.state() == GateState::Running {
        f.fresh_candidate(0.0001);
        f.tick();
        ticks += 1;
        assert!(
            ticks <= 11,
            "still running with PSM2 silent for {ticks} ticks"
        );
    }
    assert!(
        matches!(
            f.fault(),
            Some(FaultReason::ArmStateStale {
                arm: ArmId::Psm2,
                ..
            })
        ),
        "{:?}",
        f.fault()
    );
    // And arming is refused while it stays silent.
    f.requests.push(Request::AcknowledgeFault);
    f.tick();
    f.requests.push(Request::Arm(policy()));
    f.tick();
    assert_eq!(f.gate.state(), GateState::Idle);
    assert!(
        f.has_event(|e| matches!(e, EventKind::ArmRefused { reason } if reason.contains("PSM2")))
    );
}

/// Defect 8: the frames of one query may not be far apart.
#[test]
fn frames_captured_far_apart_hold() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.fresh_candidate(0.0001);
    if let Some(c) = f.candidate.as_mut() {
        c.max_frames_span_s = 0.08;
    }
    assert_eq!(f.tick().state, GateState::Holding);
    assert!(matches!(
        f.hold_reason(),
        Some(HoldReason::FrameSkew { span_s }) if (span_s - 0.08).abs() < 1e-12
    ));
}

/// Defect 9: a refused hold is retried every tick, and faults if never accepted.
#[test]
fn a_refused_hold_is_retried_every_tick_then_faults() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.refuse_holds = true;
    f.deadman = Some(false);
    let mut holds = 0;
    for _ in 0..24 {
        if is_hold(&f.tick()) {
            holds += 1;
        }
    }
    assert_eq!(holds, 24, "a hold every tick while refused");
    assert_eq!(f.gate.state(), GateState::Holding);
    f.ticks(3);
    assert!(
        matches!(f.fault(), Some(FaultReason::DidNotHold { ref detail, .. }) if detail.contains("refused")),
        "{:?}",
        f.fault()
    );
    assert!(f.has_event(|e| matches!(e, EventKind::HoldRetried { attempts: 1 })));
    // In Fault it keeps asking.
    assert!(is_hold(&f.tick()));
}

/// Defect 9: an accepted hold is checked against the measured state.
#[test]
fn an_arm_that_keeps_moving_after_a_hold_faults() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.deadman = Some(false);
    assert!(is_hold(&f.tick()));
    // Coasting that stops within the settle time is fine.
    f.drift_m = 0.0005;
    f.ticks(10);
    f.drift_m = 0.0;
    f.ticks(40);
    assert_eq!(f.gate.state(), GateState::Holding);
    // An arm that keeps going after settling is not holding.
    f.drift_m = 0.0002;
    let mut ticks = 0;
    while f.gate.state() == GateState::Holding {
        f.tick();
        ticks += 1;
        assert!(ticks < 20);
    }
    assert!(
        matches!(
            f.fault(),
            Some(FaultReason::DidNotHold {
                arm: ArmId::Psm1,
                ..
            })
        ),
        "{:?}",
        f.fault()
    );
}

/// Defect 10: stopping the loop always holds and logs it.
#[test]
fn shutdown_holds_and_logs_from_any_state() {
    let mut f = Fixture::running(SafetyConfig::default());
    let robot = f.robot.clone();
    let command = f.gate.shutdown(f.now(), Some(&robot));
    assert!(matches!(command, GateCommand::Hold(Some(_))));
    f.events.extend(f.gate.drain_events());
    assert!(f.has_event(|e| matches!(e, EventKind::Stopped)));
    assert!(f.has_event(|e| matches!(e, EventKind::Disarmed)));
    assert_eq!(f.gate.state(), GateState::Disconnected);
}

/// Defect 11: chunks name their policy; only the armed policy's run.
#[test]
fn chunks_of_another_policy_never_run() {
    let mut f = Fixture::running(SafetyConfig::default());
    let mut servos = 0;
    for _ in 0..60 {
        f.fresh_candidate(0.0001);
        if let Some(c) = f.candidate.as_mut() {
            c.policy = Some(PolicyId(0xB0B));
        }
        if matches!(f.tick().command, GateCommand::Servo(_)) {
            servos += 1;
        }
    }
    assert_eq!(servos, 0);
    assert!(matches!(
        f.hold_reason(),
        Some(HoldReason::NoFreshChunk { .. })
    ));
    let ignored = f
        .events
        .iter()
        .filter(|e| matches!(e.kind, EventKind::ChunkIgnored { .. }))
        .count();
    assert_eq!(ignored, 1, "logged once per episode");
}

fn teleop_goal(f: &Fixture, arm: ArmId, dx_m: f64) -> TeleopGoal {
    let mut t = ArmTarget::new(home_pose(arm), 0.2);
    t.camera_from_tool.translation.vector.x += dx_m;
    TeleopGoal {
        psm1: (arm == ArmId::Psm1).then_some(t),
        psm2: (arm == ArmId::Psm2).then_some(t),
        sampled_at: f.now().add_secs_f64(TICK_S),
    }
}

/// Teleoperation streams only through the gate: its own mode, the speed limit, one arm.
#[test]
fn teleoperation_streams_through_the_gate_within_the_limits() {
    let mut f = Fixture::new(SafetyConfig::default());
    f.tick();
    let start = f.robot.arms.psm1.measured_camera_from_tool;
    let psm2_start = f.robot.arms.psm2.measured_camera_from_tool;
    for i in 0..10 {
        f.teleop = Some(teleop_goal(&f, ArmId::Psm1, 0.02));
        let out = f.tick();
        assert_eq!(out.state, GateState::Teleop);
        let GateCommand::Teleop(t) = out.command else {
            panic!("tick {i}: {out:?}")
        };
        assert!(t.psm2.is_none(), "only the teleoperated arm moves");
        assert!(t.psm1.is_some());
    }
    let moved =
        crate::frames::translation_distance_m(&f.robot.arms.psm1.measured_camera_from_tool, &start);
    assert!((moved - 0.010).abs() < 1e-6, "10 ticks at 1 mm: {moved}");
    assert_eq!(f.robot.arms.psm2.measured_camera_from_tool, psm2_start);
    assert!(f.has_event(|e| matches!(e, EventKind::TeleopStarted)));
    // An early tick streams nothing.
    let mut goal = teleop_goal(&f, ArmId::Psm1, 0.02);
    goal.sampled_at = f.now().add_secs_f64(0.002);
    f.teleop = Some(goal);
    f.early = true;
    assert_eq!(f.tick_after(0.002).command, GateCommand::None);
    // The clutch released (goals stop): hold, back to Idle.
    f.teleop = None;
    let out = f.tick();
    assert!(is_hold(&out));
    assert_eq!(out.state, GateState::Idle);
    assert!(f.has_event(|e| matches!(e, EventKind::TeleopStopped)));
    // A stale goal moves nothing.
    let mut stale = teleop_goal(&f, ArmId::Psm1, 0.02);
    stale.sampled_at = f.now().add_secs_f64(-0.5);
    f.teleop = Some(stale);
    assert_eq!(f.tick().command, GateCommand::None);
    assert_eq!(f.gate.state(), GateState::Idle);
}

/// Teleoperation stops at the workspace boundary and is ignored while a policy is armed.
#[test]
fn teleoperation_respects_the_workspace_and_the_armed_policy() {
    let mut f = Fixture::new(SafetyConfig::default());
    f.tick();
    // PSM1 is at x = 30 mm; the workspace ends at 100 mm.
    for _ in 0..200 {
        f.teleop = Some(teleop_goal(&f, ArmId::Psm1, 0.2));
        f.tick();
    }
    let x = f.robot.arms.psm1.measured_camera_from_tool.translation.x;
    assert!(x <= 0.1 && x > 0.098, "{x}");
    assert!(f.has_event(
        |e| matches!(e, EventKind::LimitHit { limit, .. } if limit.contains("workspace"))
    ));
    f.teleop = None;
    f.tick();
    f.requests.push(Request::Arm(policy()));
    f.tick();
    assert_eq!(f.gate.state(), GateState::Armed);
    for _ in 0..5 {
        f.teleop = Some(teleop_goal(&f, ArmId::Psm2, 0.01));
        assert!(!matches!(f.tick().command, GateCommand::Teleop(_)));
    }
    let ignored = f
        .events
        .iter()
        .filter(
            |e| matches!(&e.kind, EventKind::RequestIgnored { request, .. } if request == "teleop"),
        )
        .count();
    assert_eq!(ignored, 1);
}

/// Defect 9, with no policy armed: a disarm's hold is proven over a window; afterwards the
/// arms are the operator's again (the dVRK's own master arms may move them).
#[test]
fn after_disarming_a_hold_is_checked_over_a_window_only() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.requests.push(Request::Disarm);
    assert!(is_hold(&f.tick()));
    assert_eq!(f.gate.state(), GateState::Idle);
    // Still moving 0.5 s after the hold: did not hold.
    f.ticks(30);
    f.drift_m = 0.0002;
    let mut ticks = 0;
    while f.gate.state() == GateState::Idle {
        f.tick();
        ticks += 1;
        assert!(ticks < 20);
    }
    assert!(matches!(f.fault(), Some(FaultReason::DidNotHold { .. })));
    // Again, but the arm moves only 2 s after the hold: the operator's motion, not a fault.
    let mut f = Fixture::running(SafetyConfig::default());
    f.requests.push(Request::Disarm);
    f.tick();
    f.ticks(200);
    f.drift_m = 0.0002;
    f.ticks(50);
    assert_eq!(f.gate.state(), GateState::Idle);
}

/// Defect 1 across an episode boundary (found by the randomized oracle): a disarm on an early
/// tick right after a servo, then teleoperation, must still wait out the period and start
/// within the speed limit for the real time since the last motion command.
#[test]
fn the_period_and_the_speed_limit_span_episodes() {
    let mut f = Fixture::running(SafetyConfig::default());
    f.fresh_candidate(0.0001);
    assert!(matches!(f.tick().command, GateCommand::Servo(_)));
    f.candidate = None;
    f.requests.push(Request::Disarm);
    f.early = true;
    f.tick_after(0.001);
    assert_eq!(f.gate.state(), GateState::Idle);
    let mut goal = teleop_goal(&f, ArmId::Psm1, 0.02);
    goal.sampled_at = f.now().add_secs_f64(0.002);
    f.teleop = Some(goal);
    // 3 ms after the last servo: too soon for any motion command.
    assert_eq!(f.tick_after(0.002).command, GateCommand::None);
    let before = f.robot.arms.psm1.measured_camera_from_tool;
    let mut goal = teleop_goal(&f, ArmId::Psm1, 0.02);
    goal.sampled_at = f.now().add_secs_f64(0.003);
    f.teleop = Some(goal);
    // 6 ms after it: allowed 0.6 mm, not a full period's 1 mm.
    let GateCommand::Teleop(t) = f.tick_after(0.003).command else {
        panic!("teleoperation streams")
    };
    let moved = crate::frames::translation_distance_m(
        &t.psm1.expect("PSM1 moves").camera_from_tool,
        &before,
    );
    assert!(moved <= 0.0006 + 1e-9, "{moved}");
}

/// Review finding: with two momentary sources, a taped-down one must be noticed, at arming
/// and at every resume (the AND of all sources alone never sees it).
#[test]
fn a_taped_down_source_is_noticed_at_arming_and_at_every_resume() {
    let config = SafetyConfig {
        deadman_sources: vec![DeadmanSource::FootPedal, DeadmanSource::Keyboard],
        ..SafetyConfig::default()
    };
    let mut f = Fixture::new(config);
    f.source = DeadmanSource::Keyboard;
    // The pedal is taped down; the keyboard is released.
    f.extra_sources = vec![(DeadmanSource::FootPedal, true)];
    f.tick();
    f.requests.push(Request::Arm(policy()));
    f.tick();
    assert_eq!(f.gate.state(), GateState::Idle);
    assert!(f.has_event(
        |e| matches!(e, EventKind::ArmRefused { reason } if reason.contains("foot pedal"))
    ));
    // Untaped: arms, and both pressed run.
    f.extra_sources = vec![(DeadmanSource::FootPedal, false)];
    f.tick();
    f.requests.push(Request::Arm(policy()));
    f.tick();
    assert_eq!(f.gate.state(), GateState::Armed);
    f.extra_sources = vec![(DeadmanSource::FootPedal, true)];
    f.deadman = Some(true);
    assert_eq!(f.tick().state, GateState::Running);
    // The keyboard is released and pressed again while the pedal stays down: no resume.
    f.deadman = Some(false);
    assert!(is_hold(&f.tick()));
    f.deadman = Some(true);
    for _ in 0..10 {
        f.fresh_candidate(0.0001);
        assert_eq!(f.tick().state, GateState::Holding);
    }
    // The pedal released and pressed too: running.
    f.extra_sources = vec![(DeadmanSource::FootPedal, false)];
    f.tick();
    f.extra_sources = vec![(DeadmanSource::FootPedal, true)];
    assert_eq!(f.tick().state, GateState::Running);
}

/// Found by the randomized oracle: a release stamped further ahead than the tolerance must
/// still beat a "held" stamped less far ahead (both from one input thread whose clock runs
/// ahead of the loop's).
#[test]
fn a_far_future_release_beats_a_near_future_press() {
    let mut f = Fixture::running(SafetyConfig::default());
    let now = f.now().add_secs_f64(TICK_S);
    let held = DeadmanSample {
        source: DeadmanSource::Keyboard,
        held: true,
        sampled_at: now.add_secs_f64(0.0015),
    };
    let released = DeadmanSample {
        held: false,
        sampled_at: now.add_secs_f64(0.003),
        ..held
    };
    let out = f.tick_samples(now, &[held, released]);
    assert!(is_hold(&out), "{out:?}");
}
