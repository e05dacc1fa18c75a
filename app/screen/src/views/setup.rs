//! The setup panel: task, policy (and opening bundle directories), action representation,
//! the loaded policy's card and verdicts, teleoperation, overlay layers and the control
//! loop's timing.

use std::path::PathBuf;

use egui::Ui;
use srt_core::frames::ArmId;
use srt_core::representation::ActionRepresentation;
use srt_widgets::{LatencyStats, Picker, PolicyCard, PolicySummary, theme};

use super::capitalised;
use crate::command::UiCommand;
use crate::model::{ScreenModel, ViewState, task_switch_allowed};

/// Width of the pickers' labels, points, so that they line up.
const LABEL_WIDTH: f32 = 140.0;

/// A picker in this panel: labels in one column, the drop-down as wide as the panel allows.
fn picker<'a>(
    ui: &Ui,
    label: &'a str,
    options: &'a [String],
    selected: &'a mut usize,
) -> Picker<'a> {
    let spacing = ui.spacing().item_spacing.x;
    let width = (ui.available_width() - LABEL_WIDTH - 2.0 * spacing).clamp(110.0, 240.0);
    Picker::new(label, options, selected)
        .label_width(LABEL_WIDTH)
        .width(width)
}

/// Draws the setup panel.
pub fn show(model: &ScreenModel<'_>, view: &mut ViewState, ui: &mut Ui, out: &mut Vec<UiCommand>) {
    let state = model.state();
    let engaged = state.policy_engaged();
    ui.heading("Setup");
    // Which robot this is, always in view: a playback or a simulation is never mistaken
    // for the real arms, nor they for it.
    if let Some(s) = &model.control {
        ui.label(
            egui::RichText::new(format!("Robot: {}", s.backend))
                .strong()
                .color(theme::TEXT_STRONG),
        );
    }
    let labels: Vec<String> = model.tasks.iter().map(|t| t.label.clone()).collect();
    let mut task_index = model
        .tasks
        .iter()
        .position(|t| t.id == model.task)
        .unwrap_or(0);
    let lock_task = if !task_switch_allowed(state) {
        Some("the task changes only in Idle: disarm, acknowledge or let go of the clutch")
    } else if model.switching_task {
        Some("building the scene…")
    } else {
        None
    };
    picker(ui, "Task", &labels, &mut task_index)
        .locked(lock_task)
        .ui(ui);
    if lock_task.is_none()
        && let Some(task) = model.tasks.get(task_index)
        && task.id != model.task
    {
        out.push(UiCommand::SelectTask(task.id.clone()));
    }

    ui.add_space(4.0);
    let labels: Vec<String> = model.policies.iter().map(|p| p.label.clone()).collect();
    let mut index = model.policy_index;
    picker(ui, "Policy", &labels, &mut index)
        .locked(engaged.then_some("disarm to change the policy"))
        .ui(ui);
    if index != model.policy_index {
        out.push(UiCommand::SelectPolicy(index));
    }
    if !engaged {
        ui.horizontal(|ui| {
            ui.add(
                egui::TextEdit::singleline(&mut view.open_dir)
                    .hint_text("a directory of bundles")
                    .desired_width(170.0),
            )
            .widget_info(|| {
                egui::WidgetInfo::labeled(egui::Role::TextInput, true, "Bundle directory")
            });
            if ui.button("Open bundles").clicked() {
                out.push(UiCommand::OpenBundles(PathBuf::from(view.open_dir.trim())));
            }
        });
        match &model.open_result {
            Some(Ok(n)) => {
                ui.small(format!("{n} bundle(s) added to the list"));
            }
            Some(Err(e)) => {
                ui.colored_label(theme::ERROR, e);
            }
            None => {}
        }
    }

    representation(model, ui, out);
    ui.add_space(8.0);
    policy_verdicts(model, ui);

    ui.add_space(8.0);
    ui.heading("Teleoperation");
    let arm_labels = vec!["PSM1".to_owned(), "PSM2".to_owned()];
    let mut arm_index = ArmId::ALL
        .iter()
        .position(|a| *a == model.teleop_arm)
        .unwrap_or(0);
    picker(ui, "Teleop arm", &arm_labels, &mut arm_index)
        .locked(engaged.then_some("teleoperation only while no policy is armed"))
        .ui(ui);
    if let Some(arm) = ArmId::ALL.get(arm_index)
        && *arm != model.teleop_arm
    {
        out.push(UiCommand::SelectTeleopArm(*arm));
    }
    ui.small("Hold C (clutch): W/A/S/D in the image, R/F in/out, E/Q open/close the jaw, 1/2 pick the arm. Or drag on a feed with the right button.");
    ui.small(
        "Gamepad: hold L1 (clutch), left stick in the image, right stick in/out, A/B open/close the jaw.",
    );
    match &model.gamepad {
        Ok(summary) => {
            ui.small(format!("gamepad: {summary}"));
        }
        Err(e) => {
            ui.colored_label(theme::WARNING, format!("gamepad: {e}"));
        }
    }
    if model.teleop_engaged {
        ui.colored_label(
            theme::OK,
            format!("clutch engaged: moving {}", model.teleop_arm),
        );
    }

    ui.add_space(8.0);
    ui.heading("Overlays");
    let mut layers = model.layers;
    ui.checkbox(&mut layers.predicted, "Predicted chunks");
    ui.checkbox(&mut layers.executing, "Executing target");
    ui.checkbox(&mut layers.tool_axes, "Tool axes");
    ui.checkbox(&mut layers.ghosts, "Chunk history");
    if layers != model.layers {
        out.push(UiCommand::SetLayers(layers));
    }

    control_loop(model, ui);
    if let Some(path) = &model.log_path {
        ui.small(format!("session log: {}", path.display()));
    }
}

/// The action representation picker: locked by a trained bundle (its outputs mean
/// something only in the representation it was trained in) or while a policy is engaged.
fn representation(model: &ScreenModel<'_>, ui: &mut Ui, out: &mut Vec<UiCommand>) {
    let engaged = model.state().policy_engaged();
    let fixed = model
        .inference
        .loaded
        .as_ref()
        .filter(|d| d.representation_fixed);
    let rep_labels: Vec<String> = ActionRepresentation::ALL
        .iter()
        .map(|r| capitalised(r.label()))
        .collect();
    let fixed_by = fixed.map(|d| {
        format!(
            "fixed by bundle `{}`: a trained policy's outputs only mean something in the representation it was trained in",
            d.info.name
        )
    });
    let shown = fixed.map_or(model.representation, |d| d.info.representation);
    let mut rep_index = ActionRepresentation::ALL
        .iter()
        .position(|r| *r == shown)
        .unwrap_or(0);
    let lock_reason =
        fixed_by.or_else(|| engaged.then(|| "disarm to change the representation".to_owned()));
    picker(ui, "Action representation", &rep_labels, &mut rep_index)
        .locked(lock_reason.as_deref())
        .ui(ui);
    if lock_reason.is_none()
        && let Some(r) = ActionRepresentation::ALL.get(rep_index)
        && *r != model.representation
    {
        out.push(UiCommand::SelectRepresentation(*r));
    }
}

/// The loaded policy's card, and what inference says about it and the last load.
fn policy_verdicts(model: &ScreenModel<'_>, ui: &mut Ui) {
    let status = &model.inference;
    if let Some(loaded) = &status.loaded {
        let summary = PolicySummary {
            name: loaded.info.name.clone(),
            kind: loaded.kind.clone(),
            task: loaded.task.clone(),
            representation: loaded.info.representation,
            cameras: loaded
                .info
                .cameras
                .iter()
                .map(|c| c.label().to_owned())
                .collect(),
            chunk_len: loaded.chunk_len,
            fps: loaded.fps,
            provenance: loaded.provenance.clone(),
            rejected: None,
        };
        let latency = (status.latency.queries > 0).then_some(LatencyStats {
            median_ms: status.latency.median_ms,
            p95_ms: status.latency.p95_ms,
            queries: status.latency.queries,
        });
        PolicyCard::new(&summary).latency(latency).ui(ui);
        if loaded.task != model.task.as_str() {
            ui.colored_label(
                theme::WARNING,
                format!(
                    "trained for {}, but the scene is {}",
                    loaded.task, model.task
                ),
            );
        }
        if let Some(phase) = &status.phase {
            ui.label(format!("expert phase: {phase}"));
        }
        if let Some(report) = &status.task_report {
            let (colour, verdict) = if report.success {
                (theme::OK, "task done")
            } else {
                (theme::TEXT_DIM, "task not done")
            };
            ui.colored_label(colour, format!("{verdict}: {}", report.detail));
        }
    }
    if let Some((source, reason)) = &status.rejected {
        let still = status.loaded.as_ref().map_or_else(String::new, |d| {
            format!("\n`{}` is still loaded", d.info.name)
        });
        ui.colored_label(
            theme::ERROR,
            format!(
                "Rejected, cannot be armed: {}\n{reason}{still}",
                source.label()
            ),
        );
    }
    if let Some(what) = &status.loading {
        ui.label(format!("Loading {what}…"));
    }
    if let Some(why) = &status.waiting_for {
        ui.colored_label(theme::WARNING, why);
    }
}

/// The control loop's timing and the backend's health.
fn control_loop(model: &ScreenModel<'_>, ui: &mut Ui) {
    let Some(s) = &model.control else { return };
    ui.add_space(8.0);
    ui.heading("Control loop");
    let p99 = s.stats.lateness_quantile_s(0.99);
    ui.label(format!(
        "{} ticks, p99 lateness {:.2} ms, {} overruns",
        s.stats.ticks,
        p99 * 1e3,
        s.stats.overruns
    ));
    ui.label(format!(
        "{} servo, {} hold commands; {} chunk(s) queued",
        s.servo_commands,
        s.hold_commands,
        s.chunks.len()
    ));
    match &s.stats.realtime {
        Ok(()) => {
            ui.small("real-time priority: on");
        }
        Err(e) => {
            ui.colored_label(theme::WARNING, e);
        }
    }
    if let Some(e) = &s.backend_error {
        ui.colored_label(theme::ERROR, e);
    }
}
