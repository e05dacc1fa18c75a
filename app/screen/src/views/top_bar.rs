//! The top bar: the state banner, ARM / DISARM / STOP, the deadman sources and the
//! on-screen hold control.

use egui::{Ui, vec2};
use srt_widgets::{ArmControls, ArmRequest, DeadmanIndicator, HoldButton, StateBanner, theme};

use crate::command::UiCommand;
use crate::model::ScreenModel;

/// Below this width, points, the hold control goes on a second line.
const ONE_LINE_WIDTH: f32 = 1040.0;

/// The height the state banner is offered, points: its own minimum (a longer reason still
/// grows it).
const BANNER_MAX_HEIGHT: f32 = 76.0;

/// Draws the top bar. The on-screen deadman's state goes out as a command every frame it
/// is drawn, held or not (the control loop counts its heartbeats).
pub fn show(model: &ScreenModel<'_>, ui: &mut Ui, out: &mut Vec<UiCommand>) {
    let Some(snapshot) = model.control.as_deref() else {
        ui.heading(
            model
                .startup_error
                .as_deref()
                .unwrap_or("Starting the backend…"),
        );
        return;
    };
    let mut acknowledge = false;
    // The banner centres itself in the height it is given; give it only what it needs, or
    // a short window's first frame makes it as tall as the window allows.
    ui.allocate_ui(vec2(ui.available_width(), BANNER_MAX_HEIGHT), |ui| {
        StateBanner::new(&snapshot.gate)
            .acknowledge(&mut acknowledge)
            .ui(ui);
    });
    if acknowledge {
        out.push(UiCommand::AcknowledgeFault);
    }
    // A narrow window puts the hold control on a line of its own, never off screen.
    let one_line = ui.available_width() >= ONE_LINE_WIDTH;
    ui.horizontal(|ui| {
        let mut request = None;
        ArmControls::new(snapshot.gate.state)
            .arm_enabled(model.arm_readiness().map(|_| ()))
            .request(&mut request)
            .ui(ui);
        match request {
            Some(ArmRequest::Arm) => out.push(UiCommand::Arm),
            Some(ArmRequest::Disarm) => out.push(UiCommand::Disarm),
            Some(ArmRequest::Stop) => out.push(UiCommand::Stop),
            None => {}
        }
        ui.separator();
        DeadmanIndicator::new(&snapshot.gate.deadman_sources, snapshot.gate.deadman_held).ui(ui);
        if !snapshot.gate.awaiting_release.is_empty() {
            let names: Vec<&str> = snapshot
                .gate
                .awaiting_release
                .iter()
                .map(|s| s.label())
                .collect();
            // A lost heartbeat never resumes by itself: say what the surgeon must do.
            ui.colored_label(
                theme::WARNING,
                format!(
                    "heartbeat lost ({}): release and press again",
                    names.join(", ")
                ),
            );
        }
        if one_line {
            ui.separator();
            hold_control(model, ui, out);
        }
    });
    if !one_line {
        ui.horizontal(|ui| hold_control(model, ui, out));
    }
}

/// The on-screen deadman and the last message the control loop did not take.
fn hold_control(model: &ScreenModel<'_>, ui: &mut Ui, out: &mut Vec<UiCommand>) {
    let mut held = false;
    HoldButton::new(&mut held).size(vec2(180.0, 44.0)).ui(ui);
    out.push(UiCommand::OnScreenDeadman { held });
    if let Some(e) = &model.message_error {
        ui.colored_label(theme::ERROR, e);
    }
}
