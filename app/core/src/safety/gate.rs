//! The safety gate: a pure state machine the control loop drives once per tick.
//!
//! It owns the supervised-autonomy state and decides, every tick, whether a target (a
//! policy's or the operator's teleoperation) may reach the robot, and which arm commands may
//! pass. It reads no clock, spawns nothing, blocks on nothing and allocates nothing in a
//! steady Running tick: time, robot state, deadman samples, frame times, the candidate
//! target, teleoperation goals and the operator's requests all arrive in [`TickInput`]; the
//! decision leaves in [`TickOutput`] and [`SafetyGate::approved_commands`]. `SAFETY.md` at
//! the project root states every rule and names its test.

use std::sync::Arc;

use nalgebra::Vector3;

use crate::backend::{ArmCommand, RobotCommand, RobotState};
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
use crate::safety::motion::limit_step;
use crate::time::Timestamp;

/// Samples stamped this far in the future are accepted (clock granularity between threads);
/// anything later is treated as not fresh.
const FUTURE_TOLERANCE_S: f64 = 0.002;

/// A scheduled tick closer than this fraction of a period to the last command sent streams
/// nothing (a loop ticking too fast must not stream faster than the control rate).
const MIN_INTERVAL_FRACTION: f64 = 0.5;

/// Outside a policy's engagement (and Fault), how long after settling a hold is still
/// checked for drift, seconds.
const IDLE_HOLD_WATCH_S: f64 = 1.0;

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

/// Where teleoperation wants the tools, sampled by the operator's input; the clutch is a
/// heartbeat, so a goal older than the teleop timeout moves nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeleopGoal {
    /// PSM1's goal, absolute in the camera frame; `None` leaves the arm alone.
    pub psm1: Option<ArmTarget>,
    /// PSM2's goal.
    pub psm2: Option<ArmTarget>,
    /// When it was sampled, on the control clock.
    pub sampled_at: Timestamp,
}

impl TeleopGoal {
    /// The goal of `arm`.
    pub fn get(&self, arm: ArmId) -> Option<ArmTarget> {
        match arm {
            ArmId::Psm1 => self.psm1,
            ArmId::Psm2 => self.psm2,
        }
    }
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
    /// The newest teleoperation goal, if any.
    pub teleop: Option<&'a TeleopGoal>,
    /// Whether this is the loop's scheduled tick for this period. A tick run early, on an
    /// urgent message (a release, a stop), may hold but never streams motion.
    pub scheduled: bool,
    /// The backend refused the hold the gate asked for last tick (for either arm).
    pub hold_refused: bool,
    /// The backend refused last tick's motion command (servo or teleoperation) for either
    /// arm: the step reference is no longer where the arm was told to go.
    pub motion_refused: bool,
    /// The target the control loop would send in place of the candidate's own (the resume
    /// blend shapes it). The candidate's own target still passes the finite, deviation and
    /// workspace checks, so shaping can never turn a far or wild target into motion; the
    /// step and speed checks apply to what is sent.
    pub shaped: Option<&'a BimanualTarget>,
}

/// What the control loop must send this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GateCommand {
    /// Send nothing: the arms keep their last goal.
    None,
    /// Stream these policy targets (`servo_cp` + jaw) to both arms.
    Servo(BimanualTarget),
    /// Stream teleoperation targets to the arms that have one.
    Teleop(Bimanual<Option<ArmTarget>>),
    /// Hold: the measured pose at this tick where known (the backend may send its own
    /// `hold` instead). Retried every tick until the backend accepts it.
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
    /// The armed policy (shared: publishing a snapshot every tick copies a pointer).
    pub policy: Option<Arc<PolicyInfo>>,
    /// Whether the deadman counts as held now.
    pub deadman_held: bool,
    /// Each configured source and whether it is freshly held.
    pub deadman_sources: Vec<(DeadmanSource, bool)>,
    /// Sources whose heartbeat was lost while held: each must be released and pressed again.
    pub awaiting_release: Vec<DeadmanSource>,
}

impl GateSnapshot {
    fn empty() -> GateSnapshot {
        GateSnapshot {
            state: GateState::Disconnected,
            hold_reason: None,
            fault: None,
            policy: None,
            deadman_held: false,
            deadman_sources: Vec::new(),
            awaiting_release: Vec::new(),
        }
    }
}

/// A hold sent and not yet proven: accepted by the backend, then the arms stopped.
#[derive(Debug, Clone, Copy)]
struct HoldWatch {
    sent_at: Timestamp,
    accepted: bool,
    refusals: u32,
    /// Each arm's measured position once the settle time passed.
    settled_m: Option<Bimanual<Vector3<f64>>>,
    drift_logged: bool,
}

/// The supervised-autonomy state machine of `SAFETY.md`.
#[derive(Debug, Clone)]
pub struct SafetyGate {
    config: SafetyConfig,
    state: GateState,
    hold_reason: Option<HoldReason>,
    fault: Option<FaultReason>,
    policy: Option<Arc<PolicyInfo>>,
    /// Newest sample per source, indexed like [`DeadmanSource::ALL`].
    deadman_last: [Option<(bool, Timestamp)>; DeadmanSource::ALL.len()],
    /// Per source: the held sample whose heartbeat was lost; the source counts as held again
    /// only after a release sampled later than it.
    awaiting_release: [Option<Timestamp>; DeadmanSource::ALL.len()],
    /// Per source: samples from it were ignored (not configured) and that was logged.
    ignored_logged: [bool; DeadmanSource::ALL.len()],
    deadman_held: bool,
    /// Per source: released (not freshly held) at some tick since the gate last started
    /// holding (or armed). Every momentary source must be, to resume.
    released_since_hold: [bool; DeadmanSource::ALL.len()],
    /// When the current Running episode began; chunks observed earlier are stale.
    running_since: Option<Timestamp>,
    /// The last target sent in this Running or Teleop episode (the step limits' reference).
    last_sent: Option<Bimanual<Option<ArmTarget>>>,
    /// When `last_sent` was sent.
    last_sent_at: Option<Timestamp>,
    /// When the last motion command of any episode was sent.
    last_motion_at: Option<Timestamp>,
    /// A chunk was ignored in this Running episode and that was logged.
    chunk_ignored_logged: bool,
    /// Teleop goals were ignored in this state and that was logged.
    teleop_ignored_logged: bool,
    /// Per arm: the teleop goal was refused at the workspace boundary and that was logged.
    teleop_limit_logged: Bimanual<bool>,
    jaw_clipping: Bimanual<bool>,
    hold: Option<HoldWatch>,
    /// The last tick's command was a hold.
    hold_sent_last_tick: bool,
    approved: Vec<RobotCommand>,
    events: Vec<SafetyEvent>,
}

fn source_index(source: DeadmanSource) -> usize {
    DeadmanSource::ALL
        .iter()
        .position(|s| *s == source)
        .unwrap_or(0)
}

fn fresh(age_s: f64, limit_s: f64) -> bool {
    age_s >= -FUTURE_TOLERANCE_S && age_s <= limit_s
}

/// Why a target may not be sent.
enum Refusal {
    Fault(FaultReason),
    Hold(HoldReason),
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
            awaiting_release: [None; DeadmanSource::ALL.len()],
            ignored_logged: [false; DeadmanSource::ALL.len()],
            deadman_held: false,
            released_since_hold: [true; DeadmanSource::ALL.len()],
            running_since: None,
            last_sent: None,
            last_sent_at: None,
            last_motion_at: None,
            chunk_ignored_logged: false,
            teleop_ignored_logged: false,
            teleop_limit_logged: Bimanual::default(),
            jaw_clipping: Bimanual::default(),
            hold: None,
            hold_sent_last_tick: false,
            approved: Vec::with_capacity(8),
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

    /// The armed policy.
    pub fn policy(&self) -> Option<&PolicyInfo> {
        self.policy.as_deref()
    }

    /// Takes the events logged since the last call, oldest first.
    pub fn drain_events(&mut self) -> std::vec::Drain<'_, SafetyEvent> {
        self.events.drain(..)
    }

    /// The arm commands (enable, disable, home) this tick approved, for the control loop to
    /// send; emptied at the start of every tick.
    pub fn approved_commands(&self) -> &[RobotCommand] {
        &self.approved
    }

    /// What the UI shows.
    pub fn snapshot(&self, now: Timestamp) -> GateSnapshot {
        let mut snapshot = GateSnapshot::empty();
        self.write_snapshot(now, &mut snapshot);
        snapshot
    }

    /// Writes what the UI shows into `out`, reusing its buffers: no allocation once they
    /// have grown to size and the policy is unchanged (the control loop publishes every tick).
    pub fn write_snapshot(&self, now: Timestamp, out: &mut GateSnapshot) {
        out.state = self.state;
        if out.hold_reason != self.hold_reason {
            out.hold_reason.clone_from(&self.hold_reason);
        }
        if out.fault != self.fault {
            out.fault.clone_from(&self.fault);
        }
        let same_policy = match (&out.policy, &self.policy) {
            (Some(a), Some(b)) => Arc::ptr_eq(a, b),
            (None, None) => true,
            _ => false,
        };
        if !same_policy {
            out.policy.clone_from(&self.policy);
        }
        out.deadman_held = self.deadman_held;
        out.deadman_sources.clear();
        out.awaiting_release.clear();
        for s in &self.config.deadman_sources {
            out.deadman_sources
                .push((*s, self.source_fresh_held(*s, now)));
            if self.awaiting_release[source_index(*s)].is_some() {
                out.awaiting_release.push(*s);
            }
        }
    }

    fn log(&mut self, at: Timestamp, kind: EventKind) {
        self.events.push(SafetyEvent { at, kind });
    }

    fn set_state(&mut self, now: Timestamp, to: GateState) {
        if self.state != to {
            let from = self.state;
            self.state = to;
            self.teleop_ignored_logged = false;
            self.log(now, EventKind::StateChanged { from, to });
        }
        if to != GateState::Holding {
            self.hold_reason = None;
        }
        if to != GateState::Running && to != GateState::Teleop {
            self.running_since = None;
            self.last_sent = None;
            self.last_sent_at = None;
            self.chunk_ignored_logged = false;
            self.jaw_clipping = Bimanual::default();
            self.teleop_limit_logged = Bimanual::default();
        }
    }

    fn configured(&self, source: DeadmanSource) -> bool {
        self.config.deadman_sources.contains(&source)
    }

    fn source_fresh_held(&self, source: DeadmanSource, now: Timestamp) -> bool {
        let i = source_index(source);
        match self.deadman_last[i] {
            Some((true, at)) => {
                self.awaiting_release[i].is_none()
                    && fresh(now.seconds_since(at), self.config.deadman_timeout_s)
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
        // The presence sensor is the robot's to report (in its state): a message claiming
        // it (from the GUI, a script, a headless runner) never counts.
        let messages = input
            .deadman
            .iter()
            .copied()
            .filter(|s| s.source != DeadmanSource::OperatorPresent);
        for sample in messages.chain(operator_present) {
            let i = source_index(sample.source);
            if !self.configured(sample.source) {
                // The GUI and the gamepad beat every source they own; only the configured
                // ones may wake the loop or count.
                if !self.ignored_logged[i] {
                    self.ignored_logged[i] = true;
                    self.log(
                        now,
                        EventKind::DeadmanSourceIgnored {
                            source: sample.source,
                        },
                    );
                }
                continue;
            }
            // A "held" stamped ahead of the clock is refused, not kept: stored, it would count
            // as a fresh press once the clock caught up, hiding any release sent in between.
            // A release is never thrown away: stamped ahead, it counts from now.
            let mut sample = sample;
            if sample.sampled_at.seconds_since(now) > FUTURE_TOLERANCE_S {
                if sample.held {
                    continue;
                }
                // No earlier than the newest stored sample, so it replaces that one (a tie
                // is a release).
                let stored_at = self.deadman_last[i].map_or(now, |(_, at)| at);
                sample.sampled_at = now.max(stored_at);
            }
            // The operator's own release, after the held sample whose heartbeat was lost.
            if !sample.held
                && self.awaiting_release[i].is_some_and(|lost_at| sample.sampled_at > lost_at)
            {
                self.awaiting_release[i] = None;
            }
            let slot = &mut self.deadman_last[i];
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
        // A heartbeat lost while held never comes back by itself: a source whose newest word
        // is a stale "held" must see a release, then a press.
        for k in 0..self.config.deadman_sources.len() {
            let source = self.config.deadman_sources[k];
            let i = source_index(source);
            if let Some((true, at)) = self.deadman_last[i]
                && self.awaiting_release[i].is_none()
                && now.seconds_since(at) > self.config.deadman_timeout_s
            {
                self.awaiting_release[i] = Some(at);
                self.log(now, EventKind::DeadmanAwaitingRelease { source });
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
        for k in 0..self.config.deadman_sources.len() {
            let source = self.config.deadman_sources[k];
            if !self.source_fresh_held(source, now) {
                self.released_since_hold[source_index(source)] = true;
            }
        }
        held
    }

    /// A source the operator presses and releases (a presence sensor is not one: the
    /// surgeon stays seated between presses).
    fn momentary(source: DeadmanSource) -> bool {
        source != DeadmanSource::OperatorPresent
    }

    /// Every configured momentary source was released since the gate last held: a
    /// taped-down pedal beside a pressed key never counts as a new press.
    fn all_released_since_hold(&self) -> bool {
        self.config
            .deadman_sources
            .iter()
            .filter(|s| Self::momentary(**s))
            .all(|s| self.released_since_hold[source_index(*s)])
    }

    /// The first configured momentary source that is held now.
    fn held_momentary_source(&self, now: Timestamp) -> Option<DeadmanSource> {
        self.config
            .deadman_sources
            .iter()
            .copied()
            .find(|s| Self::momentary(*s) && self.source_fresh_held(*s, now))
    }

    /// Age of the newest robot state, or `None` if there is none.
    fn state_age_s(&self, input: &TickInput<'_>) -> Option<f64> {
        input.robot.map(|r| input.now.seconds_since(r.received_at))
    }

    fn robot_fresh(&self, input: &TickInput<'_>) -> bool {
        self.state_age_s(input)
            .is_some_and(|a| fresh(a, self.config.max_state_age_s))
    }

    /// The first arm whose own measurement is stale (each arm publishes on its own).
    fn stale_arm(&self, input: &TickInput<'_>) -> Option<FaultReason> {
        let robot = input.robot?;
        robot.arms.iter().find_map(|(arm, a)| {
            let age_s = input.now.seconds_since(a.measured_at);
            (!fresh(age_s, self.config.max_state_age_s))
                .then_some(FaultReason::ArmStateStale { arm, age_s })
        })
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

    /// The hard failure of the robot itself, if any: no fresh state, an arm's own
    /// measurement stale, an arm not ready.
    fn robot_failure(&self, input: &TickInput<'_>) -> Option<FaultReason> {
        if !self.robot_fresh(input) {
            return Some(FaultReason::BackendStale {
                age_s: self.state_age_s(input),
            });
        }
        self.stale_arm(input)
            .or_else(|| input.robot.and_then(Self::arm_problem))
    }

    fn measured_target(robot: Option<&RobotState>) -> Option<BimanualTarget> {
        robot
            .map(RobotState::measured_targets)
            .filter(BimanualTarget::is_finite)
    }

    fn hold_command(&self, input: &TickInput<'_>) -> GateCommand {
        GateCommand::Hold(Self::measured_target(input.robot))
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
        self.hold_command(input)
    }

    fn enter_holding(&mut self, input: &TickInput<'_>, reason: HoldReason) -> GateCommand {
        self.log(
            input.now,
            EventKind::Hold {
                reason: reason.clone(),
            },
        );
        self.hold_reason = Some(reason);
        // Every momentary source held now must be released again before a resume.
        for k in 0..self.config.deadman_sources.len() {
            let source = self.config.deadman_sources[k];
            self.released_since_hold[source_index(source)] =
                !self.source_fresh_held(source, input.now);
        }
        self.set_state(input.now, GateState::Holding);
        self.hold_command(input)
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
        // A latched fault accepts only its acknowledgement and the stop.
        if self.state == GateState::Fault
            && !matches!(request, Request::AcknowledgeFault | Request::EmergencyStop)
        {
            return ignored(
                self,
                "a fault is latched: only acknowledge and stop are accepted".to_owned(),
            );
        }
        match request {
            Request::Arm(info) => {
                if self.state != GateState::Idle {
                    return ignored(
                        self,
                        format!("arming needs Idle; the state is {}", self.state),
                    );
                }
                let refusal = if let Some(problem) = self.robot_failure(input) {
                    Some(problem.to_string())
                } else if let Some(source) = self.held_momentary_source(now) {
                    Some(format!(
                        "the {} is held; release every deadman source before arming",
                        source.label()
                    ))
                } else if deadman_held {
                    Some("the deadman is held; release it before arming".to_owned())
                } else if !self.approved.is_empty() {
                    Some(
                        "an arm command (enable, home) was just sent; arm once the arm is ready"
                            .to_owned(),
                    )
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
                        id: info.id,
                        representation: info.representation,
                    },
                );
                self.policy = Some(Arc::new(info.clone()));
                // A fresh start: a hold watched from before belongs to the operator's time.
                self.hold = None;
                self.released_since_hold = [true; DeadmanSource::ALL.len()];
                self.set_state(now, GateState::Armed);
            }
            Request::Disarm => {
                if self.state.policy_engaged() {
                    if self.state == GateState::Running {
                        *command = self.hold_command(input);
                    }
                    self.policy = None;
                    self.log(now, EventKind::Disarmed);
                    self.set_state(now, GateState::Idle);
                } else {
                    ignored(self, format!("nothing is armed ({})", self.state));
                }
            }
            Request::AcknowledgeFault => {
                if self.state == GateState::Fault {
                    self.fault = None;
                    self.policy = None;
                    // The operator has seen the fault: a hold still unproven is not a new one.
                    self.hold = None;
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
                if self.state == GateState::Fault {
                    // The latched reason is the one the operator must see; hold again.
                    self.log(
                        now,
                        EventKind::RequestIgnored {
                            request: request.name().to_owned(),
                            reason: "a fault is already latched (its reason is kept); holding"
                                .to_owned(),
                        },
                    );
                    *command = self.hold_command(input);
                } else {
                    *command = self.enter_fault(input, FaultReason::OperatorStop);
                }
            }
            Request::ArmCommand { arm, command: c } => {
                if !matches!(self.state, GateState::Idle | GateState::Disconnected) {
                    return ignored(
                        self,
                        format!(
                            "{arm} takes enable, disable and home only in Idle; the state is {}",
                            self.state
                        ),
                    );
                }
                if !matches!(
                    c,
                    ArmCommand::Enable | ArmCommand::Disable | ArmCommand::Home
                ) {
                    return ignored(self, "motion goes through the gate's checks".to_owned());
                }
                self.approved.push(RobotCommand {
                    arm: *arm,
                    command: *c,
                });
                // The arm is expected to move (homing): the hold no longer applies.
                self.hold = None;
                self.log(
                    now,
                    EventKind::ArmCommandSent {
                        arm: *arm,
                        command: c.name().to_owned(),
                    },
                );
            }
        }
    }

    /// One control tick: every rule of `SAFETY.md`, in order.
    pub fn tick(&mut self, input: &TickInput<'_>) -> TickOutput {
        let now = input.now;
        self.approved.clear();
        let deadman_held = self.update_deadman(input);
        let mut command = GateCommand::None;
        let mut reset_execution = false;
        let resend_hold = self.review_last_hold(input);
        let before = (self.last_sent, self.last_sent_at);

        for request in input.requests {
            self.handle_request(input, request, deadman_held, &mut command);
        }

        // Hard failures first: they latch from any engaged state (and teleoperation).
        if self.state.policy_engaged() || self.state == GateState::Teleop {
            if let Some(detail) = input.policy_error.filter(|_| self.state.policy_engaged()) {
                command = self.enter_fault(
                    input,
                    FaultReason::PolicyOutputInvalid {
                        detail: detail.to_owned(),
                    },
                );
            } else if let Some(problem) = self.robot_failure(input) {
                command = self.enter_fault(input, problem);
            }
        }

        // A motion command the backend refused: the arm is not where the gate believes it
        // sent it, so the step reference is gone; hold.
        if input.motion_refused && command == GateCommand::None {
            match self.state {
                GateState::Running => {
                    command = self.enter_holding(input, HoldReason::CommandRefused);
                }
                GateState::Teleop => {
                    self.log(now, EventKind::TeleopStopped);
                    self.set_state(now, GateState::Idle);
                    command = self.hold_command(input);
                }
                _ => {}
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
                } else if command == GateCommand::None
                    && let Some(goal) = self.fresh_teleop(input)
                {
                    if let Some(problem) = self.robot_failure(input) {
                        self.note_teleop_ignored(now, || problem.to_string());
                    } else {
                        self.log(now, EventKind::TeleopStarted);
                        self.set_state(now, GateState::Teleop);
                        command = self.teleop_tick(input, &goal);
                    }
                }
            }
            GateState::Teleop => {
                command = match self.fresh_teleop(input) {
                    Some(goal) => self.teleop_tick(input, &goal),
                    None => {
                        self.log(now, EventKind::TeleopStopped);
                        self.set_state(now, GateState::Idle);
                        self.hold_command(input)
                    }
                };
            }
            GateState::Armed | GateState::Holding => {
                let may_start = deadman_held
                    && (self.state == GateState::Armed || self.all_released_since_hold());
                if may_start {
                    // Resume from the CURRENT pose: discard stale targets, re-query. This
                    // tick's candidate predates the reset, so nothing moves until a fresh one.
                    self.set_state(now, GateState::Running);
                    self.running_since = Some(now);
                    self.last_sent = None;
                    self.last_sent_at = None;
                    self.released_since_hold = [false; DeadmanSource::ALL.len()];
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

        if input.teleop.is_some() && !matches!(self.state, GateState::Idle | GateState::Teleop) {
            let state = self.state;
            self.note_teleop_ignored(now, || {
                format!("teleoperation only from Idle; the state is {state}")
            });
        }

        // At most one motion command per control period, whatever woke the loop.
        if matches!(command, GateCommand::Servo(_) | GateCommand::Teleop(_)) {
            let too_soon = self.last_motion_at.is_some_and(|t| {
                now.seconds_since(t) < MIN_INTERVAL_FRACTION * self.config.control_period_s
            });
            if !input.scheduled || too_soon {
                command = GateCommand::None;
                (self.last_sent, self.last_sent_at) = before;
            }
        }

        match command {
            GateCommand::Hold(_) => self.watch_new_hold(now),
            GateCommand::Servo(_) | GateCommand::Teleop(_) => {
                self.hold = None;
                self.last_motion_at = Some(now);
            }
            GateCommand::None => {
                if resend_hold && !matches!(self.state, GateState::Running | GateState::Teleop) {
                    command = self.hold_command(input);
                }
            }
        }
        if let Some(refused) = self.hold_refused_too_long(input) {
            command = refused;
        } else if matches!(command, GateCommand::None) {
            command = self.check_hold_stopped(input);
        }
        self.hold_sent_last_tick = matches!(command, GateCommand::Hold(_));

        TickOutput {
            state: self.state,
            command,
            reset_execution,
        }
    }

    /// The control loop stops (a task switch, shutdown): the arms are told to hold and the
    /// stop is logged, whatever the state. The gate is Disconnected afterwards.
    pub fn shutdown(&mut self, now: Timestamp, robot: Option<&RobotState>) -> GateCommand {
        if self.state.policy_engaged() {
            self.policy = None;
            self.log(now, EventKind::Disarmed);
        }
        self.log(now, EventKind::Stopped);
        self.set_state(now, GateState::Disconnected);
        GateCommand::Hold(Self::measured_target(robot))
    }

    // --- holds: retried until accepted, then checked against the measured state ---------

    /// Folds in whether last tick's hold was accepted; `true` when it must be sent again.
    fn review_last_hold(&mut self, input: &TickInput<'_>) -> bool {
        let Some(watch) = self.hold.as_mut() else {
            return false;
        };
        if !self.hold_sent_last_tick {
            return false;
        }
        if input.hold_refused {
            watch.refusals += 1;
            watch.accepted = false;
            let attempts = watch.refusals;
            // Logged on the 1st, 2nd, 4th, 8th… refusal: retried every tick, never spammed.
            if attempts.is_power_of_two() {
                self.log(input.now, EventKind::HoldRetried { attempts });
            }
            true
        } else {
            watch.accepted = true;
            false
        }
    }

    fn watch_new_hold(&mut self, now: Timestamp) {
        match self.hold.as_mut() {
            // A retry keeps the watch's clock: the limit counts from the first hold.
            Some(w) if !w.accepted => {}
            _ => {
                self.hold = Some(HoldWatch {
                    sent_at: now,
                    accepted: false,
                    refusals: 0,
                    settled_m: None,
                    drift_logged: false,
                });
            }
        }
    }

    /// A hold the backend still refuses after the settle time: "did not hold" (outside Fault;
    /// in Fault it is simply retried).
    fn hold_refused_too_long(&mut self, input: &TickInput<'_>) -> Option<GateCommand> {
        let watch = self.hold?;
        let waited_s = input.now.seconds_since(watch.sent_at);
        if watch.accepted || waited_s < self.config.hold_settle_s || self.state == GateState::Fault
        {
            return None;
        }
        let detail = format!(
            "the backend refused the hold {} times over {:.0} ms",
            watch.refusals,
            waited_s * 1e3
        );
        let command = self.enter_fault(
            input,
            FaultReason::DidNotHold {
                arm: ArmId::Psm1,
                detail,
            },
        );
        // Still refused: in Fault it keeps being retried every tick.
        self.hold = Some(HoldWatch {
            sent_at: input.now,
            ..watch
        });
        Some(command)
    }

    /// After the settle time, an arm still moving is "did not hold" (a fault; in Fault, a log
    /// entry). With no policy armed the check lasts a window only (the operator's arms).
    fn check_hold_stopped(&mut self, input: &TickInput<'_>) -> GateCommand {
        let Some(watch) = self.hold else {
            return GateCommand::None;
        };
        let now = input.now;
        let since_s = now.seconds_since(watch.sent_at);
        if since_s < self.config.hold_settle_s {
            return GateCommand::None;
        }
        if !watch.accepted {
            return GateCommand::None;
        }
        // With no policy armed the arms are the operator's again (on the dVRK, its own
        // master arms may move them): the hold is proven over a window, not forever.
        if !self.state.policy_engaged()
            && self.state != GateState::Fault
            && since_s > self.config.hold_settle_s + IDLE_HOLD_WATCH_S
        {
            self.hold = None;
            return GateCommand::None;
        }
        let Some(robot) = input.robot.filter(|_| self.robot_fresh(input)) else {
            return GateCommand::None;
        };
        let measured = robot
            .arms
            .as_ref()
            .map(|_, a| a.measured_camera_from_tool.translation.vector);
        let Some(settled) = watch.settled_m else {
            if let Some(w) = self.hold.as_mut() {
                w.settled_m = Some(measured);
            }
            return GateCommand::None;
        };
        for arm in ArmId::ALL {
            let moved_m = (measured.get(arm) - settled.get(arm)).norm();
            if moved_m > self.config.hold_drift_m {
                if self.state == GateState::Fault {
                    // Latched already: the arms may be moved by hand to recover (the dVRK's
                    // clutch button, an instrument removed): logged once, never fought.
                    if !watch.drift_logged {
                        self.log(now, EventKind::HoldDrift { arm, moved_m });
                        if let Some(w) = self.hold.as_mut() {
                            w.drift_logged = true;
                        }
                    }
                    return GateCommand::None;
                }
                self.hold = None;
                let command = self.enter_fault(
                    input,
                    FaultReason::DidNotHold {
                        arm,
                        detail: format!(
                            "it moved {:.1} mm after the hold settled ({:.1} mm allowed)",
                            moved_m * 1e3,
                            self.config.hold_drift_m * 1e3
                        ),
                    },
                );
                // Watched like any other hold: retried while the backend refuses it.
                self.watch_new_hold(now);
                return command;
            }
        }
        GateCommand::None
    }

    /// The interval an episode's first command is allowed for: one period, or less when the
    /// last motion command (of an earlier episode) went out less than a period ago.
    fn first_interval_s(&self, now: Timestamp) -> f64 {
        let period = self.config.control_period_s;
        self.last_motion_at
            .map_or(period, |t| now.seconds_since(t).min(period))
    }

    // --- teleoperation --------------------------------------------------------------------

    fn fresh_teleop(&self, input: &TickInput<'_>) -> Option<TeleopGoal> {
        let goal = input.teleop?;
        let has_goal = goal.psm1.is_some() || goal.psm2.is_some();
        (has_goal
            && fresh(
                input.now.seconds_since(goal.sampled_at),
                self.config.teleop_timeout_s,
            ))
        .then_some(*goal)
    }

    /// Logs once per state that teleop goals are ignored; `reason` is only formatted then
    /// (no allocation on the ticks after).
    fn note_teleop_ignored(&mut self, now: Timestamp, reason: impl FnOnce() -> String) {
        if !self.teleop_ignored_logged {
            self.teleop_ignored_logged = true;
            self.log(
                now,
                EventKind::RequestIgnored {
                    request: "teleop".to_owned(),
                    reason: reason(),
                },
            );
        }
    }

    /// One teleoperation tick: each arm with a goal steps toward it within the limits, and
    /// the stepped target passes the same checks a policy's does.
    fn teleop_tick(&mut self, input: &TickInput<'_>, goal: &TeleopGoal) -> GateCommand {
        let now = input.now;
        let Some(robot) = input.robot else {
            return self.enter_fault(input, FaultReason::BackendStale { age_s: None });
        };
        let interval_s = self
            .last_sent_at
            .map_or_else(|| self.first_interval_s(now), |t| now.seconds_since(t));
        let mut targets: Bimanual<Option<ArmTarget>> = Bimanual::default();
        for arm in ArmId::ALL {
            let Some(wanted) = goal.get(arm) else {
                continue;
            };
            if !wanted.is_finite() {
                self.note_teleop_ignored(now, || format!("{arm}'s goal is not finite"));
                continue;
            }
            let state = robot.arms.get(arm);
            let measured = ArmTarget::new(state.measured_camera_from_tool, state.measured_jaw_rad);
            let reference = self.last_sent.and_then(|l| *l.get(arm)).unwrap_or(measured);
            let stepped = limit_step(&reference, &wanted, &self.config, interval_s);
            let position = stepped.camera_from_tool.translation.vector;
            if !self.config.workspace.contains(&position.into()) {
                if !*self.teleop_limit_logged.get(arm) {
                    *self.teleop_limit_logged.get_mut(arm) = true;
                    self.log(
                        now,
                        EventKind::LimitHit {
                            arm,
                            limit: "workspace (teleoperation stops at its boundary)".to_owned(),
                            requested: position.norm(),
                            clipped_to: reference.camera_from_tool.translation.vector.norm(),
                        },
                    );
                }
                continue;
            }
            *self.teleop_limit_logged.get_mut(arm) = false;
            if let Err(refusal) = self.check_arm(arm, &stepped, Some(&reference), interval_s, robot)
            {
                return match refusal {
                    Refusal::Fault(reason) => self.enter_fault(input, reason),
                    // Workspace is handled above; any other hold stops teleoperation.
                    Refusal::Hold(_) => {
                        self.log(now, EventKind::TeleopStopped);
                        self.set_state(now, GateState::Idle);
                        self.hold_command(input)
                    }
                };
            }
            *targets.get_mut(arm) = Some(stepped);
        }
        if targets.psm1.is_none() && targets.psm2.is_none() {
            return GateCommand::None;
        }
        let mut last = self.last_sent.unwrap_or_default();
        for arm in ArmId::ALL {
            if let Some(t) = targets.get(arm) {
                *last.get_mut(arm) = Some(*t);
            }
        }
        self.last_sent = Some(last);
        self.last_sent_at = Some(now);
        GateCommand::Teleop(targets)
    }

    // --- the checks every target passes ---------------------------------------------------

    /// Finite, near the measured pose, within the speed and step limits of `reference` for
    /// `interval_s`, inside the workspace. The jaw is clipped before this is called.
    fn check_arm(
        &self,
        arm: ArmId,
        t: &ArmTarget,
        reference: Option<&ArmTarget>,
        interval_s: f64,
        robot: &RobotState,
    ) -> Result<(), Refusal> {
        if !t.is_finite() {
            return Err(Refusal::Fault(FaultReason::NonFiniteTarget { arm }));
        }
        let measured = &robot.arms.get(arm).measured_camera_from_tool;
        let translation_m = translation_distance_m(&t.camera_from_tool, measured);
        let rotation_rad = rotation_distance_rad(&t.camera_from_tool, measured);
        if translation_m > self.config.max_deviation_translation_m
            || rotation_rad > self.config.max_deviation_rotation_rad
        {
            return Err(Refusal::Fault(FaultReason::TargetFarFromMeasured {
                arm,
                translation_m,
                rotation_rad,
            }));
        }
        if let Some(r) = reference {
            let allowed = self.config.allowed_step(interval_s);
            let steps = [
                (
                    StepQuantity::Translation,
                    translation_distance_m(&t.camera_from_tool, &r.camera_from_tool),
                    allowed.translation_m,
                ),
                (
                    StepQuantity::Rotation,
                    rotation_distance_rad(&t.camera_from_tool, &r.camera_from_tool),
                    allowed.rotation_rad,
                ),
                (
                    StepQuantity::Jaw,
                    (t.jaw_rad - r.jaw_rad).abs(),
                    allowed.jaw_rad,
                ),
            ];
            for (quantity, value, limit) in steps {
                // A target identical to the reference is always allowed (zero interval).
                if value > limit && value > 1e-12 {
                    return Err(Refusal::Fault(FaultReason::StepTooLarge {
                        arm,
                        quantity,
                        value,
                        limit,
                        interval_s,
                    }));
                }
            }
        }
        let p = t.camera_from_tool.translation.vector;
        if !self.config.workspace.contains(&p.into()) {
            return Err(Refusal::Hold(HoldReason::Workspace {
                arm,
                position_m: [p.x, p.y, p.z],
            }));
        }
        Ok(())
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
                let is_fresh = age_s.is_some_and(|a| fresh(a, max_frame_age_s));
                (!is_fresh).then_some((camera, age_s))
            })
        });
        if let Some((camera, age_s)) = stale_camera {
            return self.enter_holding(input, HoldReason::FramesStale { camera, age_s });
        }

        // Only chunks observed after the resume, and only the armed policy's.
        let armed = self.policy.as_ref().map(|p| p.id);
        let mut candidate = input
            .candidate
            .filter(|c| c.oldest_observed_at >= running_since);
        if let Some(c) = candidate
            && (armed.is_none() || c.policy != armed)
        {
            if !self.chunk_ignored_logged {
                self.chunk_ignored_logged = true;
                let reason = match (c.policy, armed) {
                    (Some(from), Some(armed)) => {
                        format!("made by policy {from}; the armed policy is {armed}")
                    }
                    (None, _) => "its contributors come from different policies".to_owned(),
                    (_, None) => "no policy is armed".to_owned(),
                };
                self.log(now, EventKind::ChunkIgnored { reason });
            }
            candidate = None;
        }
        let Some(candidate) = candidate else {
            // Measured from the last target sent (or the resume), not from the resume alone.
            let waited_s = now.seconds_since(self.last_sent_at.unwrap_or(running_since));
            if waited_s > self.config.max_chunk_age_s {
                return self.enter_holding(input, HoldReason::NoFreshChunk { waited_s });
            }
            return GateCommand::None;
        };
        // Inference freshness of EVERY contributor: the oldest weighs most in an ensemble.
        let age_s = now.seconds_since(candidate.oldest_observed_at);
        let newest_age_s = now.seconds_since(candidate.newest_observed_at);
        if !(fresh(age_s, self.config.max_chunk_age_s) && newest_age_s >= -FUTURE_TOLERANCE_S) {
            return self.enter_holding(input, HoldReason::ChunkStale { age_s });
        }
        if candidate.max_anchor_skew_s > self.config.max_anchor_skew_s
            || !candidate.max_anchor_skew_s.is_finite()
        {
            return self.enter_holding(
                input,
                HoldReason::AnchorSkew {
                    skew_s: candidate.max_anchor_skew_s,
                },
            );
        }
        if candidate.max_frames_span_s > self.config.max_frame_skew_s
            || !candidate.max_frames_span_s.is_finite()
        {
            return self.enter_holding(
                input,
                HoldReason::FrameSkew {
                    span_s: candidate.max_frames_span_s,
                },
            );
        }

        // The policy's own target, and what would be sent (the resume blend's shaping).
        let mut raw = candidate.target;
        let mut target = input.shaped.copied().unwrap_or(raw);
        for arm in ArmId::ALL {
            if !(raw.get(arm).is_finite() && target.get(arm).is_finite()) {
                return self.enter_fault(input, FaultReason::NonFiniteTarget { arm });
            }
        }

        // Jaw range: clip (as the arm itself would), and log when clipping starts.
        let [jaw_min, jaw_max] = self.config.jaw_range_rad;
        for arm in ArmId::ALL {
            let requested = raw.get(arm).jaw_rad;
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
            raw.get_mut(arm).jaw_rad = clipped;
            let sent = target.get_mut(arm);
            sent.jaw_rad = sent.jaw_rad.clamp(jaw_min, jaw_max);
        }

        // Hard checks for both arms before any soft one, so a hold never masks a fault.
        let (reference, interval_s) = match (self.last_sent, self.last_sent_at) {
            (Some(l), Some(at)) => (
                l.psm1.zip(l.psm2).map(|(a, b)| Bimanual::new(a, b)),
                now.seconds_since(at),
            ),
            _ => (
                Self::measured_target(Some(robot)),
                self.first_interval_s(now),
            ),
        };
        let mut soft: Option<HoldReason> = None;
        for arm in ArmId::ALL {
            let r = reference.as_ref().map(|r| r.get(arm));
            // The policy's own target: finite, near the measured pose, inside the workspace
            // (shaping can never turn a far target into motion); what is sent: all of that,
            // and within the speed and step limits.
            let checks = [
                self.check_arm(arm, raw.get(arm), None, interval_s, robot),
                self.check_arm(arm, target.get(arm), r, interval_s, robot),
            ];
            for check in checks {
                match check {
                    Ok(()) => {}
                    Err(Refusal::Fault(reason)) => return self.enter_fault(input, reason),
                    Err(Refusal::Hold(reason)) => {
                        soft.get_or_insert(reason);
                    }
                }
            }
        }
        if let Some(reason) = soft {
            return self.enter_holding(input, reason);
        }

        self.last_sent = Some(target.map(|_, t| Some(t)));
        self.last_sent_at = Some(now);
        GateCommand::Servo(target)
    }
}
