//! The safety gate: a pure state machine the control loop drives once per tick.
//!
//! It owns the supervised-autonomy state and decides, every tick, whether a policy target
//! may reach the robot. It reads no clock, spawns nothing and blocks on nothing: time, robot
//! state, deadman samples, frame times, the candidate target and the operator's requests all
//! arrive in [`TickInput`]; the decision leaves in [`TickOutput`].

use crate::backend::RobotState;
use crate::camera::CameraId;
use crate::execution::ExecutedTarget;
use crate::frames::{
    ArmId, ArmTarget, Bimanual, BimanualTarget, pose_is_finite, rotation_distance_rad,
    translation_distance_m,
};
use crate::safety::config::{ConfigError, DeadmanSource, SafetyConfig};
use crate::safety::events::{
    EventKind, FaultReason, GateState, HoldReason, PolicyInfo, Request, SafetyEvent, StepQuantity,
};
use crate::time::Timestamp;

/// Samples stamped this far in the future are accepted (clock granularity between threads);
/// anything later is treated as not fresh.
const FUTURE_TOLERANCE_S: f64 = 0.002;

/// One reading of one deadman source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeadmanSample {
    /// Which source.
    pub source: DeadmanSource,
    /// Whether it was held.
    pub held: bool,
    /// When it was sampled, on the control loop's clock.
    pub sampled_at: Timestamp,
}

/// Everything the gate needs for one tick.
#[derive(Debug, Clone, Copy)]
pub struct TickInput<'a> {
    /// Now, from the injected clock.
    pub now: Timestamp,
    /// The newest robot state, if any has ever arrived.
    pub robot: Option<&'a RobotState>,
    /// Deadman samples that arrived since the last tick (any order).
    pub deadman: &'a [DeadmanSample],
    /// Newest capture time of each camera.
    pub camera_frames: &'a [(CameraId, Timestamp)],
    /// The target chunk execution proposes for now, if any.
    pub candidate: Option<&'a ExecutedTarget>,
    /// A failure the policy pipeline reported since the last tick (NaN output, decode error).
    pub policy_error: Option<&'a str>,
    /// Operator requests, in the order they were made.
    pub requests: &'a [Request],
}

/// What the control loop must send this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GateCommand {
    /// Send nothing: the arms keep their last goal.
    None,
    /// Stream these targets (`servo_cp` + jaw).
    Servo(BimanualTarget),
    /// Hold: the measured pose at this tick where known (the backend may send its own
    /// `hold` instead).
    Hold(Option<BimanualTarget>),
}

/// The gate's decision for one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOutput {
    /// The state after this tick.
    pub state: GateState,
    /// What to send.
    pub command: GateCommand,
    /// Discard every queued chunk and re-query the policy: motion (re)starts from the
    /// current pose. The control loop calls
    /// [`ChunkExecutor::reset_since`](crate::execution::ChunkExecutor::reset_since)`(now)`.
    pub reset_execution: bool,
}

/// What the UI shows about the gate.
#[derive(Debug, Clone, PartialEq)]
pub struct GateSnapshot {
    /// The state.
    pub state: GateState,
    /// Why it is holding, in Holding.
    pub hold_reason: Option<HoldReason>,
    /// The latched fault, in Fault.
    pub fault: Option<FaultReason>,
    /// The armed policy.
    pub policy: Option<PolicyInfo>,
    /// Whether the deadman counts as held now.
    pub deadman_held: bool,
    /// Each configured source and whether it is freshly held.
    pub deadman_sources: Vec<(DeadmanSource, bool)>,
}

/// The supervised-autonomy state machine of `shared/spec/safety.md`.
#[derive(Debug, Clone)]
pub struct SafetyGate {
    config: SafetyConfig,
    state: GateState,
    hold_reason: Option<HoldReason>,
    fault: Option<FaultReason>,
    policy: Option<PolicyInfo>,
    /// Newest sample per source, indexed like [`DeadmanSource::ALL`].
    deadman_last: [Option<(bool, Timestamp)>; DeadmanSource::ALL.len()],
    deadman_held: bool,
    /// A release has been seen since the gate last started holding.
    release_seen: bool,
    /// When the current Running episode began; chunks observed earlier are stale.
    running_since: Option<Timestamp>,
    /// The last target sent in this Running episode (the step limits' reference).
    last_sent: Option<BimanualTarget>,
    /// When `last_sent` was sent.
    last_sent_at: Option<Timestamp>,
    jaw_clipping: Bimanual<bool>,
    events: Vec<SafetyEvent>,
}

fn source_index(source: DeadmanSource) -> usize {
    DeadmanSource::ALL
        .iter()
        .position(|s| *s == source)
        .unwrap_or(0)
}

impl SafetyGate {
    /// A gate with validated limits, starting Disconnected.
    pub fn new(config: SafetyConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        Ok(Self {
            config,
            state: GateState::Disconnected,
            hold_reason: None,
            fault: None,
            policy: None,
            deadman_last: [None; DeadmanSource::ALL.len()],
            deadman_held: false,
            release_seen: true,
            running_since: None,
            last_sent: None,
            last_sent_at: None,
            jaw_clipping: Bimanual::default(),
            events: Vec::with_capacity(64),
        })
    }

    /// The limits in force.
    pub fn config(&self) -> &SafetyConfig {
        &self.config
    }

    /// The current state.
    pub fn state(&self) -> GateState {
        self.state
    }

    /// Takes the events logged since the last call, oldest first.
    pub fn drain_events(&mut self) -> std::vec::Drain<'_, SafetyEvent> {
        self.events.drain(..)
    }

    /// What the UI shows.
    pub fn snapshot(&self, now: Timestamp) -> GateSnapshot {
        GateSnapshot {
            state: self.state,
            hold_reason: self.hold_reason.clone(),
            fault: self.fault.clone(),
            policy: self.policy.clone(),
            deadman_held: self.deadman_held,
            deadman_sources: self
                .config
                .deadman_sources
                .iter()
                .map(|s| (*s, self.source_fresh_held(*s, now)))
                .collect(),
        }
    }

    fn log(&mut self, at: Timestamp, kind: EventKind) {
        self.events.push(SafetyEvent { at, kind });
    }

    fn set_state(&mut self, now: Timestamp, to: GateState) {
        if self.state != to {
            let from = self.state;
            self.state = to;
            self.log(now, EventKind::StateChanged { from, to });
        }
        if to != GateState::Holding {
            self.hold_reason = None;
        }
        if to != GateState::Running {
            self.running_since = None;
            self.last_sent = None;
            self.last_sent_at = None;
            self.jaw_clipping = Bimanual::default();
        }
    }

    fn source_fresh_held(&self, source: DeadmanSource, now: Timestamp) -> bool {
        match self.deadman_last[source_index(source)] {
            Some((true, at)) => {
                let age_s = now.seconds_since(at);
                age_s >= -FUTURE_TOLERANCE_S && age_s <= self.config.deadman_timeout_s
            }
            _ => false,
        }
    }

    /// Folds new samples in and evaluates the heartbeat. Returns whether it is held.
    fn update_deadman(&mut self, input: &TickInput<'_>) -> bool {
        let operator_present =
            input
                .robot
                .and_then(|r| r.operator_present)
                .map(|(held, sampled_at)| DeadmanSample {
                    source: DeadmanSource::OperatorPresent,
                    held,
                    sampled_at,
                });
        let now = input.now;
        for sample in input.deadman.iter().copied().chain(operator_present) {
            // Refused, not kept: stored, a sample stamped ahead of the clock would count as a
            // fresh press once the clock caught up, hiding any release sent in between.
            if sample.sampled_at.seconds_since(now) > FUTURE_TOLERANCE_S {
                continue;
            }
            let slot = &mut self.deadman_last[source_index(sample.source)];
            // Newest sample wins, whatever order the channel delivered them in; on a tie,
            // "released" wins.
            let replaces = match *slot {
                None => true,
                Some((held, at)) => {
                    sample.sampled_at > at || (sample.sampled_at == at && held && !sample.held)
                }
            };
            if replaces {
                *slot = Some((sample.held, sample.sampled_at));
            }
        }
        let held = self
            .config
            .deadman_sources
            .iter()
            .all(|s| self.source_fresh_held(*s, now));
        if held != self.deadman_held {
            if held {
                self.log(now, EventKind::DeadmanPressed);
            } else {
                let sources: Vec<_> = self
                    .config
                    .deadman_sources
                    .iter()
                    .copied()
                    .filter(|s| !self.source_fresh_held(*s, now))
                    .collect();
                // Released by timeout if every missing source's last word was "held".
                let timed_out = sources
                    .iter()
                    .all(|s| matches!(self.deadman_last[source_index(*s)], Some((true, _))));
                self.log(now, EventKind::DeadmanReleased { timed_out, sources });
            }
            self.deadman_held = held;
        }
        if !held {
            self.release_seen = true;
        }
        held
    }

    /// Age of the newest robot state, or `None` if there is none.
    fn state_age_s(&self, input: &TickInput<'_>) -> Option<f64> {
        input.robot.map(|r| input.now.seconds_since(r.received_at))
    }

    fn robot_fresh(&self, input: &TickInput<'_>) -> bool {
        self.state_age_s(input)
            .is_some_and(|a| a >= -FUTURE_TOLERANCE_S && a <= self.config.max_state_age_s)
    }

    /// The first arm problem, in action-vector order.
    fn arm_problem(robot: &RobotState) -> Option<FaultReason> {
        for (arm, s) in robot.arms.iter() {
            let detail = if let Some(e) = s.errors.first() {
                format!("error reported: {e}")
            } else if s.operating_state != crate::backend::OperatingState::Enabled {
                format!("operating state is {:?}", s.operating_state)
            } else if !s.is_homed {
                "not homed".to_owned()
            } else if s.is_busy {
                "busy (homing or moving on its own)".to_owned()
            } else if !(pose_is_finite(&s.measured_camera_from_tool)
                && s.measured_jaw_rad.is_finite())
            {
                "measured pose is not finite".to_owned()
            } else {
                continue;
            };
            return Some(FaultReason::ArmNotReady { arm, detail });
        }
        None
    }

    fn measured_target(robot: Option<&RobotState>) -> Option<BimanualTarget> {
        let robot = robot?;
        let t = robot
            .arms
            .as_ref()
            .map(|_, a| ArmTarget::new(a.measured_camera_from_tool, a.measured_jaw_rad));
        t.is_finite().then_some(t)
    }

    fn enter_fault(&mut self, input: &TickInput<'_>, reason: FaultReason) -> GateCommand {
        self.log(
            input.now,
            EventKind::Fault {
                reason: reason.clone(),
            },
        );
        self.fault = Some(reason);
        self.set_state(input.now, GateState::Fault);
        GateCommand::Hold(Self::measured_target(input.robot))
    }

    fn enter_holding(&mut self, input: &TickInput<'_>, reason: HoldReason) -> GateCommand {
        self.log(
            input.now,
            EventKind::Hold {
                reason: reason.clone(),
            },
        );
        self.hold_reason = Some(reason);
        self.release_seen = !self.deadman_held;
        self.set_state(input.now, GateState::Holding);
        GateCommand::Hold(Self::measured_target(input.robot))
    }

    fn handle_request(
        &mut self,
        input: &TickInput<'_>,
        request: &Request,
        deadman_held: bool,
        command: &mut GateCommand,
    ) {
        let now = input.now;
        let ignored = |gate: &mut Self, reason: String| {
            gate.log(
                now,
                EventKind::RequestIgnored {
                    request: request.name().to_owned(),
                    reason,
                },
            );
        };
        match request {
            Request::Arm(info) => {
                if self.state != GateState::Idle {
                    return ignored(
                        self,
                        format!("arming needs Idle; the state is {}", self.state),
                    );
                }
                let refusal = if !self.robot_fresh(input) {
                    Some("robot state is not arriving".to_owned())
                } else if let Some(problem) = input.robot.and_then(Self::arm_problem) {
                    Some(problem.to_string())
                } else if deadman_held {
                    Some("the deadman is held; release it before arming".to_owned())
                } else if info.cameras.is_empty() {
                    Some(format!("policy `{}` lists no cameras", info.name))
                } else {
                    None
                };
                if let Some(reason) = refusal {
                    self.log(now, EventKind::ArmRefused { reason });
                    return;
                }
                self.log(
                    now,
                    EventKind::Armed {
                        policy: info.name.clone(),
                        representation: info.representation,
                    },
                );
                self.policy = Some(info.clone());
                self.set_state(now, GateState::Armed);
            }
            Request::Disarm => match self.state {
                GateState::Armed | GateState::Running | GateState::Holding => {
                    if self.state == GateState::Running {
                        *command = GateCommand::Hold(Self::measured_target(input.robot));
                    }
                    self.policy = None;
                    self.log(now, EventKind::Disarmed);
                    self.set_state(now, GateState::Idle);
                }
                GateState::Fault => {
                    self.policy = None;
                    self.log(now, EventKind::Disarmed);
                }
                GateState::Idle | GateState::Disconnected => {
                    ignored(self, format!("nothing is armed ({})", self.state));
                }
            },
            Request::AcknowledgeFault => {
                if self.state == GateState::Fault {
                    self.fault = None;
                    self.policy = None;
                    self.log(now, EventKind::FaultAcknowledged);
                    let to = if self.robot_fresh(input) {
                        GateState::Idle
                    } else {
                        GateState::Disconnected
                    };
                    self.set_state(now, to);
                } else {
                    ignored(self, format!("there is no fault ({})", self.state));
                }
            }
            Request::EmergencyStop => {
                *command = self.enter_fault(input, FaultReason::OperatorStop);
            }
        }
    }

    /// One control tick: every rule of `shared/spec/safety.md`, in order.
    pub fn tick(&mut self, input: &TickInput<'_>) -> TickOutput {
        let now = input.now;
        let deadman_held = self.update_deadman(input);
        let mut command = GateCommand::None;
        let mut reset_execution = false;

        for request in input.requests {
            self.handle_request(input, request, deadman_held, &mut command);
        }

        let engaged = matches!(
            self.state,
            GateState::Armed | GateState::Running | GateState::Holding
        );
        // Hard failures first: they latch from any engaged state.
        if engaged {
            if let Some(detail) = input.policy_error {
                command = self.enter_fault(
                    input,
                    FaultReason::PolicyOutputInvalid {
                        detail: detail.to_owned(),
                    },
                );
            } else if !self.robot_fresh(input) {
                command = self.enter_fault(
                    input,
                    FaultReason::BackendStale {
                        age_s: self.state_age_s(input),
                    },
                );
            } else if let Some(problem) = input.robot.and_then(Self::arm_problem) {
                command = self.enter_fault(input, problem);
            }
        }

        match self.state {
            GateState::Disconnected => {
                if self.robot_fresh(input) {
                    self.set_state(now, GateState::Idle);
                }
            }
            GateState::Idle => {
                if !self.robot_fresh(input) {
                    self.set_state(now, GateState::Disconnected);
                }
            }
            GateState::Armed | GateState::Holding => {
                let may_start =
                    deadman_held && (self.state == GateState::Armed || self.release_seen);
                if may_start {
                    // Resume from the CURRENT pose: discard stale targets, re-query. This
                    // tick's candidate predates the reset, so nothing moves until a fresh one.
                    self.set_state(now, GateState::Running);
                    self.running_since = Some(now);
                    self.last_sent = None;
                    self.last_sent_at = None;
                    self.release_seen = false;
                    self.log(now, EventKind::Resumed);
                    reset_execution = true;
                }
            }
            GateState::Running => {
                command = if deadman_held {
                    self.running_tick(input)
                } else {
                    self.enter_holding(input, HoldReason::DeadmanReleased)
                };
            }
            GateState::Fault => {}
        }

        TickOutput {
            state: self.state,
            command,
            reset_execution,
        }
    }

    /// The checks a Running tick applies to the candidate target.
    fn running_tick(&mut self, input: &TickInput<'_>) -> GateCommand {
        let now = input.now;
        let running_since = self.running_since.unwrap_or(now);
        let Some(robot) = input.robot else {
            return self.enter_fault(input, FaultReason::BackendStale { age_s: None });
        };

        // Observation freshness: every camera the policy reads (no allocation per tick).
        let max_frame_age_s = self.config.max_frame_age_s;
        let stale_camera = self.policy.as_ref().and_then(|policy| {
            policy.cameras.iter().find_map(|&camera| {
                let newest = input
                    .camera_frames
                    .iter()
                    .filter(|(c, _)| *c == camera)
                    .map(|(_, t)| *t)
                    .max();
                let age_s = newest.map(|t| now.seconds_since(t));
                let fresh = age_s.is_some_and(|a| a >= -FUTURE_TOLERANCE_S && a <= max_frame_age_s);
                (!fresh).then_some((camera, age_s))
            })
        });
        if let Some((camera, age_s)) = stale_camera {
            return self.enter_holding(input, HoldReason::FramesStale { camera, age_s });
        }

        // Inference freshness, and only chunks observed after the resume.
        let candidate = input
            .candidate
            .filter(|c| c.oldest_observed_at >= running_since);
        let Some(candidate) = candidate else {
            // Measured from the last target sent (or the resume), not from the resume alone.
            let waited_s = now.seconds_since(self.last_sent_at.unwrap_or(running_since));
            if waited_s > self.config.max_chunk_age_s {
                return self.enter_holding(input, HoldReason::NoFreshChunk { waited_s });
            }
            return GateCommand::None;
        };
        let age_s = now.seconds_since(candidate.newest_observed_at);
        if !(age_s >= -FUTURE_TOLERANCE_S && age_s <= self.config.max_chunk_age_s) {
            return self.enter_holding(input, HoldReason::ChunkStale { age_s });
        }
        let skew_s = candidate
            .newest_anchor_measured_at
            .seconds_since(candidate.newest_observed_at)
            .abs();
        if skew_s > self.config.max_anchor_skew_s {
            return self.enter_holding(input, HoldReason::AnchorSkew { skew_s });
        }

        let mut target = candidate.target;
        for arm in ArmId::ALL {
            if !target.get(arm).is_finite() {
                return self.enter_fault(input, FaultReason::NonFiniteTarget { arm });
            }
        }

        // Jaw range: clip (as the arm itself would), and log when clipping starts.
        let [jaw_min, jaw_max] = self.config.jaw_range_rad;
        for arm in ArmId::ALL {
            let requested = target.get(arm).jaw_rad;
            let clipping = requested < jaw_min || requested > jaw_max;
            let clipped = requested.clamp(jaw_min, jaw_max);
            if clipping && !*self.jaw_clipping.get(arm) {
                self.log(
                    now,
                    EventKind::LimitHit {
                        arm,
                        limit: "jaw range".to_owned(),
                        requested,
                        clipped_to: clipped,
                    },
                );
            }
            *self.jaw_clipping.get_mut(arm) = clipping;
            target.get_mut(arm).jaw_rad = clipped;
        }

        // Hard checks for both arms before any soft one, so a hold never masks a fault.
        let reference = self
            .last_sent
            .or_else(|| Self::measured_target(Some(robot)));
        for arm in ArmId::ALL {
            let t = target.get(arm);
            let measured = &robot.arms.get(arm).measured_camera_from_tool;
            let translation_m = translation_distance_m(&t.camera_from_tool, measured);
            let rotation_rad = rotation_distance_rad(&t.camera_from_tool, measured);
            if translation_m > self.config.max_deviation_translation_m
                || rotation_rad > self.config.max_deviation_rotation_rad
            {
                return self.enter_fault(
                    input,
                    FaultReason::TargetFarFromMeasured {
                        arm,
                        translation_m,
                        rotation_rad,
                    },
                );
            }
            if let Some(reference) = reference {
                let r = reference.get(arm);
                let steps = [
                    (
                        StepQuantity::Translation,
                        translation_distance_m(&t.camera_from_tool, &r.camera_from_tool),
                        self.config.max_step_translation_m,
                    ),
                    (
                        StepQuantity::Rotation,
                        rotation_distance_rad(&t.camera_from_tool, &r.camera_from_tool),
                        self.config.max_step_rotation_rad,
                    ),
                    (
                        StepQuantity::Jaw,
                        (t.jaw_rad - r.jaw_rad).abs(),
                        self.config.max_step_jaw_rad,
                    ),
                ];
                for (quantity, value, limit) in steps {
                    if value > limit {
                        return self.enter_fault(
                            input,
                            FaultReason::StepTooLarge {
                                arm,
                                quantity,
                                value,
                                limit,
                            },
                        );
                    }
                }
            }
        }
        for arm in ArmId::ALL {
            let p = target.get(arm).camera_from_tool.translation.vector;
            if !self.config.workspace.contains(&p.into()) {
                return self.enter_holding(
                    input,
                    HoldReason::Workspace {
                        arm,
                        position_m: [p.x, p.y, p.z],
                    },
                );
            }
        }

        self.last_sent = Some(target);
        self.last_sent_at = Some(now);
        GateCommand::Servo(target)
    }
}
