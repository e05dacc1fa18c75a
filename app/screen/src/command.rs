//! What the operator asked for on the screen. The views only produce these;
//! [`crate::ConsoleApp::apply`] is the one place that acts on them (and re-checks the rules
//! against the pipeline's state at that moment).

use std::path::PathBuf;

use srt_core::backend::ArmCommand;
use srt_core::frames::ArmId;
use srt_core::representation::ActionRepresentation;
use srt_runtime::factory::TaskId;
use srt_widgets::FeedLayers;

/// One request from the screen.
#[derive(Debug, Clone, PartialEq)]
pub enum UiCommand {
    /// Arm the selected policy (only if it is the loaded one, from Idle).
    Arm,
    /// Disarm.
    Disarm,
    /// Emergency stop: latch a fault and hold.
    Stop,
    /// Acknowledge the latched fault.
    AcknowledgeFault,
    /// Enable or home an arm (the gate refuses it unless Idle).
    ArmCommand {
        /// The arm.
        arm: ArmId,
        /// What to do.
        command: ArmCommand,
    },
    /// Select entry `index` of the policy picker.
    SelectPolicy(usize),
    /// Switch to another task (only in Idle or Disconnected).
    SelectTask(TaskId),
    /// Add the bundles found in a directory to the policy picker.
    OpenBundles(PathBuf),
    /// The representation of the scripted expert.
    SelectRepresentation(ActionRepresentation),
    /// Which overlay layers the feeds draw.
    SetLayers(FeedLayers),
    /// The arm teleoperation moves.
    SelectTeleopArm(ArmId),
    /// The on-screen deadman this frame (sent every frame the control is drawn).
    OnScreenDeadman {
        /// Pressed and kept pressed.
        held: bool,
    },
    /// A right-button drag on a feed this frame, points (teleoperation in the image plane).
    FeedDrag {
        /// The drag, points (x right, y down).
        delta_points: egui::Vec2,
    },
}
