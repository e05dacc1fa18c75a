//! Gate states, the reasons behind holds and faults, operator requests, and the event log.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::backend::ArmCommand;
use crate::camera::CameraId;
use crate::execution::PolicyId;
use crate::frames::ArmId;
use crate::representation::ActionRepresentation;
use crate::safety::config::DeadmanSource;
use crate::time::Timestamp;

/// The supervised-autonomy state, owned by the control loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GateState {
    /// No fresh robot state.
    Disconnected,
    /// Connected, no policy armed.
    Idle,
    /// Policy loaded and checks passed; waiting for the deadman.
    Armed,
    /// Deadman held: policy targets are streamed.
    Running,
    /// Holding the pose; a release and a new press resumes.
    Holding,
    /// Latched after a hard failure; only an acknowledgement leaves it.
    Fault,
    /// No policy armed; the operator teleoperates an arm (fresh clutch goals), every step
    /// through the same checks as a policy's. A stale goal holds and returns to Idle.
    Teleop,
}

impl GateState {
    /// Every state, in the order the spec introduces them.
    pub const ALL: [GateState; 7] = [
        GateState::Disconnected,
        GateState::Idle,
        GateState::Armed,
        GateState::Running,
        GateState::Holding,
        GateState::Fault,
        GateState::Teleop,
    ];

    /// A policy is armed: Armed, Running or Holding.
    pub const fn policy_engaged(self) -> bool {
        matches!(
            self,
            GateState::Armed | GateState::Running | GateState::Holding
        )
    }

    /// The banner text.
    pub const fn label(self) -> &'static str {
        match self {
            GateState::Disconnected => "Disconnected",
            GateState::Idle => "Idle",
            GateState::Armed => "Armed",
            GateState::Running => "Running",
            GateState::Holding => "Holding",
            GateState::Fault => "Fault",
            GateState::Teleop => "Teleop",
        }
    }
}

impl fmt::Display for GateState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.label())
    }
}

/// What the armed policy is, for checks and the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyInfo {
    /// The bundle's or scripted policy's name.
    pub name: String,
    /// Its identity (a content hash): only chunks carrying it are executed once armed.
    pub id: PolicyId,
    /// The representation its chunks are decoded with.
    pub representation: ActionRepresentation,
    /// The cameras it reads; each must deliver fresh frames while running.
    pub cameras: Vec<CameraId>,
}

/// Something the operator (through the UI) asks the control loop to do.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "request", rename_all = "snake_case")]
pub enum Request {
    /// Arm this policy (from Idle).
    Arm(PolicyInfo),
    /// Disarm (from Armed, Running or Holding).
    Disarm,
    /// Acknowledge a latched fault (from Fault, back to Idle).
    AcknowledgeFault,
    /// Stop now: latch a fault and hold.
    EmergencyStop,
    /// Enable, disable or home one arm: passed to the backend only in Idle or Disconnected.
    ArmCommand {
        /// The arm.
        arm: ArmId,
        /// [`ArmCommand::Enable`], [`ArmCommand::Disable`] or [`ArmCommand::Home`]; motion
        /// commands are refused (motion goes through the gate's own checks).
        command: ArmCommand,
    },
}

impl Request {
    /// A short name for logs.
    pub const fn name(&self) -> &'static str {
        match self {
            Request::Arm(_) => "arm",
            Request::Disarm => "disarm",
            Request::AcknowledgeFault => "acknowledge",
            Request::EmergencyStop => "emergency stop",
            Request::ArmCommand { command, .. } => command.name(),
        }
    }
}

/// Why the gate is holding. Every hold needs a release and a new press to resume.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum HoldReason {
    /// The deadman was released (or its heartbeat went stale).
    DeadmanReleased,
    /// A camera the policy uses has no fresh frame.
    FramesStale {
        /// The camera.
        camera: CameraId,
        /// Age of its newest frame, seconds (`None`: never seen).
        age_s: Option<f64>,
    },
    /// The newest chunk's observation is older than the limit.
    ChunkStale {
        /// Its age, seconds.
        age_s: f64,
    },
    /// No chunk observed after the last resume arrived in time.
    NoFreshChunk {
        /// How long the gate waited, seconds.
        waited_s: f64,
    },
    /// The chunk was decoded against a pose not measured when its frames were taken.
    AnchorSkew {
        /// `|anchor time − capture time|`, seconds.
        skew_s: f64,
    },
    /// The backend refused a motion command: the arm is not where it was told to go.
    CommandRefused,
    /// The frames one query saw were captured too far apart.
    FrameSkew {
        /// Newest capture minus oldest, seconds.
        span_s: f64,
    },
    /// A target left the workspace.
    Workspace {
        /// The arm.
        arm: ArmId,
        /// The target position, metres, camera frame.
        position_m: [f64; 3],
    },
}

impl fmt::Display for HoldReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            HoldReason::DeadmanReleased => write!(f, "deadman released"),
            HoldReason::FramesStale {
                camera,
                age_s: Some(age),
            } => {
                write!(
                    f,
                    "camera {} stale ({:.0} ms old)",
                    camera.label(),
                    age * 1e3
                )
            }
            HoldReason::FramesStale {
                camera,
                age_s: None,
            } => {
                write!(f, "camera {} has delivered no frame", camera.label())
            }
            HoldReason::ChunkStale { age_s } => {
                write!(f, "newest chunk is {:.0} ms old", age_s * 1e3)
            }
            HoldReason::NoFreshChunk { waited_s } => {
                write!(f, "no fresh chunk after {:.0} ms", waited_s * 1e3)
            }
            HoldReason::AnchorSkew { skew_s } => write!(
                f,
                "chunk anchor pose measured {:.0} ms away from its frames",
                skew_s * 1e3
            ),
            HoldReason::CommandRefused => write!(f, "the robot refused a motion command"),
            HoldReason::FrameSkew { span_s } => write!(
                f,
                "the policy's frames were captured {:.0} ms apart",
                span_s * 1e3
            ),
            HoldReason::Workspace { arm, position_m } => write!(
                f,
                "{arm} target ({:.1}, {:.1}, {:.1}) mm is outside the workspace",
                position_m[0] * 1e3,
                position_m[1] * 1e3,
                position_m[2] * 1e3
            ),
        }
    }
}

/// Which per-step quantity exceeded its limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StepQuantity {
    /// Tool-tip translation, metres.
    Translation,
    /// Tool rotation, radians.
    Rotation,
    /// Jaw angle, radians.
    Jaw,
}

/// Why the gate latched a fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum FaultReason {
    /// Robot state stopped arriving.
    BackendStale {
        /// Age of the newest state, seconds (`None`: none at all).
        age_s: Option<f64>,
    },
    /// One arm's own measurement stopped arriving (each arm publishes on its own).
    ArmStateStale {
        /// The arm.
        arm: ArmId,
        /// Age of its newest measurement, seconds.
        age_s: f64,
    },
    /// A hold was sent but the arm did not stop, or the backend kept refusing the hold.
    DidNotHold {
        /// The arm.
        arm: ArmId,
        /// What was seen.
        detail: String,
    },
    /// An arm is not enabled, not homed, busy, or reports an error.
    ArmNotReady {
        /// The arm.
        arm: ArmId,
        /// What is wrong.
        detail: String,
    },
    /// A policy target has a NaN or infinity.
    NonFiniteTarget {
        /// The arm.
        arm: ArmId,
    },
    /// A target far from the measured pose (a fault, never a clamp).
    TargetFarFromMeasured {
        /// The arm.
        arm: ArmId,
        /// Translation from the measured tool, metres.
        translation_m: f64,
        /// Rotation from the measured tool, radians.
        rotation_rad: f64,
    },
    /// A change between consecutive commands above what the speed and step limits allow
    /// for the time between them.
    StepTooLarge {
        /// The arm.
        arm: ArmId,
        /// The quantity.
        quantity: StepQuantity,
        /// The change (metres or radians).
        value: f64,
        /// What was allowed (same unit).
        limit: f64,
        /// The time since the last command sent, seconds.
        interval_s: f64,
    },
    /// The policy produced output that could not be used (NaN, bad rotation, …).
    PolicyOutputInvalid {
        /// What the pipeline reported.
        detail: String,
    },
    /// The operator pressed the stop control.
    OperatorStop,
}

impl fmt::Display for FaultReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FaultReason::BackendStale { age_s: Some(a) } => {
                write!(
                    f,
                    "robot state is {:.0} ms old: backend disconnected?",
                    a * 1e3
                )
            }
            FaultReason::BackendStale { age_s: None } => write!(f, "no robot state received"),
            FaultReason::ArmStateStale { arm, age_s } => write!(
                f,
                "{arm}'s measurement is {:.0} ms old: its topic stalled?",
                age_s * 1e3
            ),
            FaultReason::DidNotHold { arm, detail } => write!(f, "{arm} did not hold: {detail}"),
            FaultReason::ArmNotReady { arm, detail } => write!(f, "{arm} not ready: {detail}"),
            FaultReason::NonFiniteTarget { arm } => {
                write!(f, "policy target for {arm} is not finite (NaN or infinity)")
            }
            FaultReason::TargetFarFromMeasured {
                arm,
                translation_m,
                rotation_rad,
            } => write!(
                f,
                "{arm} target is {:.1} mm / {:.1}° from the measured pose",
                translation_m * 1e3,
                rotation_rad.to_degrees()
            ),
            FaultReason::StepTooLarge {
                arm,
                quantity,
                value,
                limit,
                interval_s,
            } => {
                let ms = interval_s * 1e3;
                match quantity {
                    StepQuantity::Translation => write!(
                        f,
                        "{arm} moved {:.2} mm in {ms:.1} ms; the speed and step limits allow {:.2} mm",
                        value * 1e3,
                        limit * 1e3
                    ),
                    StepQuantity::Rotation => write!(
                        f,
                        "{arm} rotated {:.2}° in {ms:.1} ms; the limits allow {:.2}°",
                        value.to_degrees(),
                        limit.to_degrees()
                    ),
                    StepQuantity::Jaw => write!(
                        f,
                        "{arm} jaw moved {value:.3} rad in {ms:.1} ms; the limits allow {limit:.3} rad"
                    ),
                }
            }
            FaultReason::PolicyOutputInvalid { detail } => {
                write!(f, "policy output invalid: {detail}")
            }
            FaultReason::OperatorStop => write!(f, "operator stop"),
        }
    }
}

/// What happened.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum EventKind {
    /// The state changed.
    StateChanged {
        /// Before.
        from: GateState,
        /// After.
        to: GateState,
    },
    /// A policy was armed.
    Armed {
        /// Its name.
        policy: String,
        /// Its identity.
        id: PolicyId,
        /// Its representation.
        representation: ActionRepresentation,
    },
    /// Arming was refused.
    ArmRefused {
        /// Why.
        reason: String,
    },
    /// The policy was disarmed.
    Disarmed,
    /// The deadman became held.
    DeadmanPressed,
    /// The deadman became released.
    DeadmanReleased {
        /// Released because a source's heartbeat went stale rather than by a release sample.
        timed_out: bool,
        /// The sources not freshly held at that moment.
        sources: Vec<DeadmanSource>,
    },
    /// Motion resumed from the current pose; stale chunks were discarded.
    Resumed,
    /// The gate started holding.
    Hold {
        /// Why.
        reason: HoldReason,
    },
    /// A fault was latched.
    Fault {
        /// Why.
        reason: FaultReason,
    },
    /// The operator acknowledged a fault.
    FaultAcknowledged,
    /// A request that does not apply in the current state.
    RequestIgnored {
        /// Which request.
        request: String,
        /// Why.
        reason: String,
    },
    /// Samples from a deadman source that is not configured arrived; they are ignored
    /// (logged once per source).
    DeadmanSourceIgnored {
        /// The source.
        source: DeadmanSource,
    },
    /// A source's heartbeat was lost while held: it counts as held again only after the
    /// operator releases it and presses again.
    DeadmanAwaitingRelease {
        /// The source.
        source: DeadmanSource,
    },
    /// The backend refused a hold; it is sent again every tick until accepted.
    HoldRetried {
        /// How many times it has been refused.
        attempts: u32,
    },
    /// A holding arm moved after settling (logged in Fault, where it cannot fault again).
    HoldDrift {
        /// The arm.
        arm: ArmId,
        /// How far it moved, metres.
        moved_m: f64,
    },
    /// Teleoperation began (from Idle).
    TeleopStarted,
    /// Teleoperation ended: its goals went stale; the arms hold.
    TeleopStopped,
    /// A chunk that may not run was left out (another policy's, for example).
    ChunkIgnored {
        /// Why.
        reason: String,
    },
    /// An arm command was passed to the backend.
    ArmCommandSent {
        /// The arm.
        arm: ArmId,
        /// The command's name.
        command: String,
    },
    /// The control loop stopped (a task switch or shutdown); the arms were told to hold.
    Stopped,
    /// A target was clipped to a limit (logged when clipping starts).
    LimitHit {
        /// The arm.
        arm: ArmId,
        /// Which limit.
        limit: String,
        /// The value asked for.
        requested: f64,
        /// The value sent.
        clipped_to: f64,
    },
}

/// One timestamped entry of the session log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SafetyEvent {
    /// When, on the control loop's clock.
    pub at: Timestamp,
    /// What.
    pub kind: EventKind,
}

impl fmt::Display for SafetyEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "[{:>10.3} s] ", self.at.as_secs_f64())?;
        match &self.kind {
            EventKind::StateChanged { from, to } => write!(f, "state {from} → {to}"),
            EventKind::Armed {
                policy,
                id,
                representation,
            } => write!(
                f,
                "armed policy `{policy}` ({representation}), id {}",
                id.short()
            ),
            EventKind::ArmRefused { reason } => write!(f, "arm refused: {reason}"),
            EventKind::Disarmed => write!(f, "disarmed"),
            EventKind::DeadmanPressed => write!(f, "deadman pressed"),
            EventKind::DeadmanReleased { timed_out, sources } => {
                let names: Vec<_> = sources.iter().map(|s| s.label()).collect();
                if *timed_out {
                    write!(f, "deadman heartbeat lost ({})", names.join(", "))
                } else {
                    write!(f, "deadman released ({})", names.join(", "))
                }
            }
            EventKind::Resumed => write!(f, "resumed from the current pose"),
            EventKind::Hold { reason } => write!(f, "holding: {reason}"),
            EventKind::Fault { reason } => write!(f, "FAULT: {reason}"),
            EventKind::FaultAcknowledged => write!(f, "fault acknowledged"),
            EventKind::RequestIgnored { request, reason } => {
                write!(f, "request `{request}` ignored: {reason}")
            }
            EventKind::DeadmanSourceIgnored { source } => write!(
                f,
                "deadman samples from {} ignored: not a configured source",
                source.label()
            ),
            EventKind::DeadmanAwaitingRelease { source } => write!(
                f,
                "{} heartbeat lost: release it and press again to resume",
                source.label()
            ),
            EventKind::HoldRetried { attempts } => {
                write!(f, "hold refused by the backend ({attempts}×); retrying")
            }
            EventKind::HoldDrift { arm, moved_m } => {
                write!(f, "{arm} moved {:.1} mm while holding", moved_m * 1e3)
            }
            EventKind::TeleopStarted => write!(f, "teleoperation started"),
            EventKind::TeleopStopped => write!(f, "teleoperation stopped; holding"),
            EventKind::ChunkIgnored { reason } => write!(f, "chunk ignored: {reason}"),
            EventKind::ArmCommandSent { arm, command } => write!(f, "{arm}: {command} sent"),
            EventKind::Stopped => write!(f, "control loop stopped; arms told to hold"),
            EventKind::LimitHit {
                arm,
                limit,
                requested,
                clipped_to,
            } => write!(
                f,
                "{arm} {limit} limit: {requested:.3} clipped to {clipped_to:.3}"
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::GateState;

    /// Armed, Running and Holding are the states in which a policy is engaged (and DISARM
    /// applies); the rule is spelled out here once, independently of the method.
    #[test]
    fn a_policy_is_engaged_exactly_while_armed_running_or_holding() {
        let engaged: Vec<GateState> = GateState::ALL
            .into_iter()
            .filter(|s| s.policy_engaged())
            .collect();
        assert_eq!(
            engaged,
            [GateState::Armed, GateState::Running, GateState::Holding]
        );
    }
}
