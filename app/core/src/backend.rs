//! The one trait through which the console reaches a robot: the built-in simulator, the real
//! dVRK over ROS 2 (CRTK topics), or a replay of recorded episodes.
//!
//! The vocabulary follows CRTK as the dVRK publishes it: an operating state (`DISABLED`,
//! `ENABLED`, `PAUSED`, `FAULT`) plus `is_homed` and `is_busy`; `measured_cp` is already
//! `camera_from_tool` when the set-up joints are in the chain.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::frames::{ArmId, ArmTarget, Bimanual, BimanualTarget, Pose};
use crate::time::Timestamp;

/// CRTK operating state of one arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum OperatingState {
    /// Powered off or not enabled: commands are dropped.
    #[default]
    Disabled,
    /// Powered and accepting commands (if homed).
    Enabled,
    /// Enabled but paused: commands are dropped until resumed.
    Paused,
    /// The arm itself reports a fault.
    Fault,
}

/// One arm's state as the backend last reported it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmState {
    /// Measured tool pose in the camera frame (`PSMx/measured_cp`).
    pub measured_camera_from_tool: Pose,
    /// Measured jaw angle, radians.
    pub measured_jaw_rad: f64,
    /// The last setpoint the arm's controller is tracking, if the backend reports it.
    pub setpoint_camera_from_tool: Option<Pose>,
    /// CRTK operating state.
    pub operating_state: OperatingState,
    /// Whether the arm is homed.
    pub is_homed: bool,
    /// Whether the arm is executing a trajectory of its own (homing, `move_*`).
    pub is_busy: bool,
    /// When the arm's measurement was taken, on the console's clock.
    pub measured_at: Timestamp,
    /// Errors reported since the last poll (e.g. `PSMx/error`); non-empty means unhealthy.
    pub errors: Vec<String>,
    /// Warnings reported since the last poll (e.g. joint-limit clips).
    pub warnings: Vec<String>,
}

impl ArmState {
    /// An enabled, homed, idle arm with no errors, measured at the given pose and jaw.
    pub fn ready(
        measured_camera_from_tool: Pose,
        measured_jaw_rad: f64,
        measured_at: Timestamp,
    ) -> Self {
        Self {
            measured_camera_from_tool,
            measured_jaw_rad,
            setpoint_camera_from_tool: None,
            operating_state: OperatingState::Enabled,
            is_homed: true,
            is_busy: false,
            measured_at,
            errors: vec![],
            warnings: vec![],
        }
    }

    /// Whether the arm accepts motion commands: enabled, homed, not busy, no error.
    pub fn is_ready(&self) -> bool {
        self.operating_state == OperatingState::Enabled
            && self.is_homed
            && !self.is_busy
            && self.errors.is_empty()
    }
}

/// A snapshot of the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotState {
    /// Both arms.
    pub arms: Bimanual<ArmState>,
    /// When this snapshot was received, on the console's clock.
    pub received_at: Timestamp,
    /// The robot's own operator-present signal or foot pedal, where it has one (a deadman
    /// source on the real robot), with the time it was last sampled.
    pub operator_present: Option<(bool, Timestamp)>,
}

impl RobotState {
    /// Both arms' measured poses: the anchor for decoding relative chunks.
    pub fn measured_poses(&self) -> Bimanual<Pose> {
        self.arms.as_ref().map(|_, a| a.measured_camera_from_tool)
    }

    /// Both arms' measured poses and jaws, as targets (a hold's pose, a blend's start).
    pub fn measured_targets(&self) -> BimanualTarget {
        self.arms
            .as_ref()
            .map(|_, a| ArmTarget::new(a.measured_camera_from_tool, a.measured_jaw_rad))
    }
}

/// What one arm is told to do.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "command", rename_all = "snake_case")]
pub enum ArmCommand {
    /// Stream a Cartesian goal reachable within one servo tick (`servo_cp` + `jaw/servo_jp`).
    ServoCp {
        /// Tool pose in the camera frame.
        camera_from_tool: Pose,
        /// Jaw angle, radians.
        jaw_rad: f64,
    },
    /// Hold the current pose (`hold`).
    Hold,
    /// Enable the arm (`state_command: enable`).
    Enable,
    /// Disable the arm (`state_command: disable`).
    Disable,
    /// Home the arm (`state_command: home`).
    Home,
}

/// A command addressed to one arm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotCommand {
    /// The arm addressed.
    pub arm: ArmId,
    /// What it is told.
    pub command: ArmCommand,
}

/// Why a backend could not do what it was asked.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum BackendError {
    /// The robot (or its middleware) is unreachable.
    #[error("robot backend `{backend}` is disconnected: {reason}")]
    Disconnected {
        /// Backend name.
        backend: String,
        /// What was observed.
        reason: String,
    },
    /// The arm refused the command (not enabled, not homed, limits, NaN, …).
    #[error("{arm} refused {command}: {reason}")]
    Refused {
        /// The arm addressed.
        arm: ArmId,
        /// Which command.
        command: &'static str,
        /// Why.
        reason: String,
    },
    /// A message from the robot could not be understood.
    #[error("malformed message on `{topic}`: {reason}")]
    Malformed {
        /// Where it came from.
        topic: String,
        /// What was wrong.
        reason: String,
    },
}

impl ArmCommand {
    /// A short name for logs and errors.
    pub const fn name(&self) -> &'static str {
        match self {
            ArmCommand::ServoCp { .. } => "servo_cp",
            ArmCommand::Hold => "hold",
            ArmCommand::Enable => "enable",
            ArmCommand::Disable => "disable",
            ArmCommand::Home => "home",
        }
    }
}

/// A robot the control loop can drive. Implementations must not block: `latest_state`
/// returns what has arrived, and `send` enqueues.
pub trait RobotBackend: Send {
    /// A short name for logs (`simulator`, `dvrk-ros2`, `replay`).
    fn name(&self) -> &str;

    /// The newest state received, or `None` if nothing has arrived yet. An error means the
    /// backend knows it is disconnected.
    fn latest_state(&mut self) -> Result<Option<RobotState>, BackendError>;

    /// Sends one command.
    fn send(&mut self, command: RobotCommand) -> Result<(), BackendError>;
}
