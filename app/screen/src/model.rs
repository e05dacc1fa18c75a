//! What the screen shows, as plain data: [`ScreenModel`] is built once per frame from the
//! pipeline (or by hand in a test), and the views draw it without reaching into any thread.
//! The rules the views and [`crate::ConsoleApp::apply`] share ([`arm_readiness`],
//! [`task_switch_allowed`]) are pure functions of it.

use std::path::PathBuf;
use std::sync::Arc;

use srt_core::frames::ArmId;
use srt_core::representation::ActionRepresentation;
use srt_core::safety::{GateState, SafetyEvent};
use srt_core::time::Timestamp;
use srt_runtime::factory::{TaskId, TaskInfo};
use srt_runtime::messages::{ControlSnapshot, InferenceStatus, PolicySource};
use srt_runtime::policy::PolicyDescription;
use srt_runtime::record::RecordHealth;
use srt_widgets::{FeedImage, FeedLayers, FeedProjection};

/// One entry of the policy picker.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyEntry {
    /// Shown in the picker.
    pub label: String,
    /// What loading it means.
    pub source: PolicyEntrySource,
}

/// Where a picker entry comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum PolicyEntrySource {
    /// The scripted expert of the current task.
    Scripted,
    /// A bundle directory.
    Bundle(PathBuf),
}

/// One camera feed as drawn: the uploaded image (if any) and what is known about its frames.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FeedModel {
    /// The newest uploaded frame, or `None` for the no-signal placeholder.
    pub image: Option<FeedImage>,
    /// Age of the newest frame at [`ScreenModel::now`], seconds.
    pub age_s: Option<f64>,
    /// Frames per second.
    pub fps: f64,
    /// Why the camera stopped or its frames were refused.
    pub error: Option<String>,
    /// How action-frame overlays reach this camera's pixels, where the frame says.
    pub projection: Option<FeedProjection>,
}

/// Everything one frame of the console draws. Built by [`crate::ConsoleApp`] from the
/// pipeline's snapshots, or by hand in tests; the views read nothing else.
#[derive(Debug, Clone)]
pub struct ScreenModel<'a> {
    /// The console's clock at this frame (ages are measured against it).
    pub now: Timestamp,
    /// The control loop's newest snapshot; `None` while no pipeline runs.
    pub control: Option<Arc<ControlSnapshot>>,
    /// Inference's status.
    pub inference: InferenceStatus,
    /// The feeds, in [`srt_core::camera::CameraId::ALL`] order.
    pub feeds: [FeedModel; 4],
    /// Recent safety events, oldest first (borrowed: the log holds thousands).
    pub events: &'a [SafetyEvent],
    /// The tasks the backend offers.
    pub tasks: Vec<TaskInfo>,
    /// The current task (or the one being built).
    pub task: TaskId,
    /// A task switch is building its scene.
    pub switching_task: bool,
    /// Why the pipeline did not start, or a task switch failed.
    pub startup_error: Option<String>,
    /// The policy picker's entries.
    pub policies: Vec<PolicyEntry>,
    /// The selected entry of `policies`.
    pub policy_index: usize,
    /// The representation chosen for the scripted expert.
    pub representation: ActionRepresentation,
    /// What the last "Open bundles" found: how many new bundles, or why none.
    pub open_result: Option<Result<usize, String>>,
    /// The feeds' overlay layers.
    pub layers: FeedLayers,
    /// The arm teleoperation moves.
    pub teleop_arm: ArmId,
    /// The teleoperation clutch is engaged.
    pub teleop_engaged: bool,
    /// The gamepad's one-line state, or why there is no gamepad input.
    pub gamepad: Result<String, String>,
    /// The last message the control loop did not take.
    pub message_error: Option<String>,
    /// The session log's file, if it writes one.
    pub log_path: Option<PathBuf>,
    /// The control record, while one is written: its file, drops and the writer's failure.
    pub record: Option<RecordHealth>,
    /// Frames older than this show as stale, seconds.
    pub stale_after_s: f64,
}

impl ScreenModel<'_> {
    /// The gate's state (Disconnected without a pipeline).
    pub fn state(&self) -> GateState {
        self.control
            .as_ref()
            .map_or(GateState::Disconnected, |s| s.gate.state)
    }

    /// The policy source the picker's selection stands for.
    pub fn selected_source(&self) -> PolicySource {
        selected_source(&self.policies, self.policy_index, self.representation)
    }

    /// Whether ARM may be pressed, or why not.
    pub fn arm_readiness(&self) -> Result<&PolicyDescription, String> {
        if self.switching_task {
            return Err(SWITCHING.to_owned());
        }
        arm_readiness(self.state(), &self.inference, &self.selected_source())
    }
}

/// What the screen keeps between frames that is only the views' business: text being typed.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ViewState {
    /// The event log's filter.
    pub event_filter: String,
    /// The directory typed into "Open bundles".
    pub open_dir: String,
}

/// The policy source that entry `index` of `policies` stands for (the scripted expert in
/// `representation` when the entry is the expert or there is none).
pub fn selected_source(
    policies: &[PolicyEntry],
    index: usize,
    representation: ActionRepresentation,
) -> PolicySource {
    match policies.get(index).map(|p| &p.source) {
        Some(PolicyEntrySource::Bundle(dir)) => PolicySource::Bundle { dir: dir.clone() },
        _ => PolicySource::Scripted { representation },
    }
}

/// Why ARM is refused while a task switch builds its scene: the running pipeline is the old
/// task's, the picker already names the new one.
pub const SWITCHING: &str = "a task switch is building its scene: arm once it is done";

/// Whether ARM may be pressed in `state`, and with which policy: only the loaded policy,
/// and only when it is the selected one (a selection that never loaded, or was rejected,
/// must never arm whatever happens to be loaded).
pub fn arm_readiness<'s>(
    state: GateState,
    status: &'s InferenceStatus,
    selected: &PolicySource,
) -> Result<&'s PolicyDescription, String> {
    if state != GateState::Idle {
        return Err(format!("arming needs Idle; the state is {state}"));
    }
    if let Some((_, reason)) = status
        .rejected
        .as_ref()
        .filter(|(source, _)| source == selected)
    {
        return Err(format!("the selected policy was rejected: {reason}"));
    }
    if status.loading.is_some() {
        return Err("the policy is still loading".to_owned());
    }
    let Some(loaded) = &status.loaded else {
        return Err("no policy is loaded".to_owned());
    };
    if status.loaded_source.as_ref() != Some(selected) {
        return Err("the selected policy is not the loaded one".to_owned());
    }
    Ok(loaded)
}

/// Tasks change only where nothing moves: Idle, or no robot at all.
pub fn task_switch_allowed(state: GateState) -> bool {
    matches!(state, GateState::Idle | GateState::Disconnected)
}

/// Teleoperation (the clutch) works only where no policy is engaged and no fault latched.
pub fn teleop_allowed(state: GateState) -> bool {
    matches!(state, GateState::Idle | GateState::Teleop)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use srt_core::camera::CameraId;
    use srt_core::execution::{ExecutionMode, PolicyId};
    use srt_core::safety::PolicyInfo;

    /// Defect 10: a task switch tears a pipeline down, so it is allowed only where nothing
    /// moves (the pipeline built meanwhile is dropped if the console left Idle).
    #[test]
    fn tasks_switch_only_where_nothing_moves() {
        for state in GateState::ALL {
            let allowed = matches!(state, GateState::Idle | GateState::Disconnected);
            assert_eq!(task_switch_allowed(state), allowed, "{state}");
        }
    }

    #[test]
    fn teleoperation_only_from_idle_or_teleop() {
        for state in GateState::ALL {
            let allowed = matches!(state, GateState::Idle | GateState::Teleop);
            assert_eq!(teleop_allowed(state), allowed, "{state}");
        }
    }

    fn description(name: &str) -> PolicyDescription {
        PolicyDescription {
            info: PolicyInfo {
                name: name.into(),
                id: PolicyId(7),
                representation: ActionRepresentation::HybridRelative,
                cameras: vec![CameraId::EndoscopeLeft],
            },
            kind: "ACT".into(),
            task: "tissue_lift".into(),
            representation_fixed: true,
            chunk_len: 20,
            fps: 30.0,
            provenance: vec![],
            execution: ExecutionMode::default(),
        }
    }

    fn bundle(name: &str) -> PolicySource {
        PolicySource::Bundle {
            dir: PathBuf::from(format!("/bundles/{name}")),
        }
    }

    fn loaded(name: &str) -> InferenceStatus {
        InferenceStatus {
            loaded: Some(description(name)),
            loaded_source: Some(bundle(name)),
            ..InferenceStatus::default()
        }
    }

    #[test]
    fn arming_needs_idle_and_the_selected_policy_loaded() {
        let status = loaded("a");
        assert_eq!(
            arm_readiness(GateState::Idle, &status, &bundle("a"))
                .unwrap()
                .info
                .name,
            "a"
        );
        for state in GateState::ALL {
            if state != GateState::Idle {
                let why = arm_readiness(state, &status, &bundle("a")).unwrap_err();
                assert!(why.contains("needs Idle"), "{state}: {why}");
            }
        }
        // Another selection than the loaded one never arms the loaded one.
        let why = arm_readiness(GateState::Idle, &status, &bundle("b")).unwrap_err();
        assert_eq!(why, "the selected policy is not the loaded one");
        let why =
            arm_readiness(GateState::Idle, &InferenceStatus::default(), &bundle("a")).unwrap_err();
        assert_eq!(why, "no policy is loaded");
    }

    #[test]
    fn a_rejected_or_loading_selection_cannot_be_armed() {
        let mut status = loaded("a");
        status.rejected = Some((bundle("b"), "manifest.toml: unknown representation".into()));
        let why = arm_readiness(GateState::Idle, &status, &bundle("b")).unwrap_err();
        assert!(why.contains("rejected: manifest.toml"), "{why}");
        // The rejection is of another policy: the loaded one still arms.
        assert!(arm_readiness(GateState::Idle, &status, &bundle("a")).is_ok());
        status.loading = Some("/bundles/a".into());
        let why = arm_readiness(GateState::Idle, &status, &bundle("a")).unwrap_err();
        assert_eq!(why, "the policy is still loading");
    }

    #[test]
    fn the_selection_maps_to_its_source() {
        let policies = vec![
            PolicyEntry {
                label: "Scripted expert".into(),
                source: PolicyEntrySource::Scripted,
            },
            PolicyEntry {
                label: "Bundle: a".into(),
                source: PolicyEntrySource::Bundle(PathBuf::from("/bundles/a")),
            },
        ];
        let rep = ActionRepresentation::ToolCentric;
        assert_eq!(
            selected_source(&policies, 0, rep),
            PolicySource::Scripted {
                representation: rep
            }
        );
        assert_eq!(selected_source(&policies, 1, rep), bundle("a"));
        // Out of range (an empty list): the scripted expert, which is never loaded then.
        assert_eq!(
            selected_source(&[], 3, rep),
            PolicySource::Scripted {
                representation: rep
            }
        );
    }
}
