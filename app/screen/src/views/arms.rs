//! The arms panel: each arm's measured state, with Enable and Home.

use egui::Ui;
use srt_core::backend::ArmCommand;
use srt_core::frames::ArmId;
use srt_widgets::{ArmAction, ArmPanel};

use crate::command::UiCommand;
use crate::model::ScreenModel;

/// Draws both arms' panels.
pub fn show(model: &ScreenModel<'_>, ui: &mut Ui, out: &mut Vec<UiCommand>) {
    let mut actions = Vec::new();
    let robot = model.control.as_ref().and_then(|s| s.robot.as_ref());
    for arm in ArmId::ALL {
        let state = robot.map(|r| r.arms.get(arm));
        let age_s = state.map(|a| model.now.seconds_since(a.measured_at));
        ArmPanel::new(arm, state)
            .age_s(age_s)
            .actions(&mut actions)
            .ui(ui);
        ui.add_space(8.0);
    }
    out.extend(actions.into_iter().map(|action| match action {
        ArmAction::Enable(arm) => UiCommand::ArmCommand {
            arm,
            command: ArmCommand::Enable,
        },
        ArmAction::Home(arm) => UiCommand::ArmCommand {
            arm,
            command: ArmCommand::Home,
        },
    }));
}
