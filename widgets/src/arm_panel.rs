//! One arm at a glance: operating state, measured pose and jaw, errors and warnings, and the
//! Enable and Home buttons.

use egui::{Align, Button, Frame, Grid, Layout, Margin, Response, RichText, Ui};
use srt_core::backend::{ArmState, OperatingState};
use srt_core::frames::ArmId;

use crate::theme;

/// What the operator asked an arm to do from its panel. The control loop decides whether
/// and when it happens.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmAction {
    /// Enable (power) the arm.
    Enable(ArmId),
    /// Home the arm.
    Home(ArmId),
}

/// The arm panel widget.
#[must_use = "call .ui(ui) to draw the panel"]
pub struct ArmPanel<'a> {
    arm: ArmId,
    state: Option<&'a ArmState>,
    age_s: Option<f64>,
    stale_after_s: f64,
    actions: Option<&'a mut Vec<ArmAction>>,
}

impl<'a> ArmPanel<'a> {
    /// A panel for `arm`, showing `state` (`None`: nothing received from the robot).
    pub fn new(arm: ArmId, state: Option<&'a ArmState>) -> Self {
        Self {
            arm,
            state,
            age_s: None,
            stale_after_s: 0.1,
            actions: None,
        }
    }

    /// How old the state is, seconds (shown, in warning colour once stale).
    pub fn age_s(mut self, age_s: Option<f64>) -> Self {
        self.age_s = age_s;
        self
    }

    /// States older than this are flagged stale, seconds.
    pub fn stale_after_s(mut self, stale_after_s: f64) -> Self {
        self.stale_after_s = stale_after_s;
        self
    }

    /// Where the Enable and Home buttons push what the operator asked for. Without a sink
    /// the buttons are not shown.
    pub fn actions(mut self, actions: &'a mut Vec<ArmAction>) -> Self {
        self.actions = Some(actions);
        self
    }

    /// Draws the panel.
    pub fn ui(self, ui: &mut Ui) -> Response {
        let Self {
            arm,
            state,
            age_s,
            stale_after_s,
            actions,
        } = self;
        Frame::new()
            .fill(theme::BG_RAISED)
            .stroke(egui::Stroke::new(1.0, theme::OUTLINE))
            .corner_radius(6)
            .inner_margin(Margin::same(12))
            .show(ui, |ui| {
                ui.set_min_width(ui.available_width());
                header(ui, arm, age_s, stale_after_s);
                ui.add_space(4.0);
                match state {
                    Some(state) => body(ui, arm, state),
                    None => {
                        ui.label(RichText::new("no state").color(theme::WARNING).size(15.0));
                        ui.label(
                            RichText::new("nothing received from the robot for this arm")
                                .color(theme::TEXT_DIM)
                                .small(),
                        );
                    }
                }
                if let Some(actions) = actions {
                    ui.add_space(6.0);
                    buttons(ui, arm, state.is_some(), actions);
                }
            })
            .response
    }
}

fn header(ui: &mut Ui, arm: ArmId, age_s: Option<f64>, stale_after_s: f64) {
    ui.horizontal(|ui| {
        ui.label(
            RichText::new(arm.dvrk_name())
                .size(18.0)
                .strong()
                .color(theme::arm_base_colour(arm)),
        );
        if let Some(age_s) = age_s {
            ui.with_layout(Layout::right_to_left(Align::Center), |ui| {
                let stale = !(age_s <= stale_after_s);
                let colour = if stale {
                    theme::WARNING
                } else {
                    theme::TEXT_DIM
                };
                let text = if stale {
                    format!("STALE  {:.0} ms old", age_s * 1e3)
                } else {
                    format!("{:.0} ms old", age_s * 1e3)
                };
                ui.label(RichText::new(text).monospace().color(colour));
            });
        }
    });
}

fn operating_state_text(state: OperatingState) -> &'static str {
    match state {
        OperatingState::Disabled => "Disabled",
        OperatingState::Enabled => "Enabled",
        OperatingState::Paused => "Paused",
        OperatingState::Fault => "Fault",
    }
}

fn body(ui: &mut Ui, arm: ArmId, state: &ArmState) {
    ui.horizontal(|ui| {
        ui.label(
            RichText::new(operating_state_text(state.operating_state))
                .strong()
                .color(theme::operating_state_colour(state.operating_state)),
        );
        ui.label(RichText::new("·").color(theme::TEXT_DIM));
        let (homed, homed_colour) = if state.is_homed {
            ("homed", theme::OK)
        } else {
            ("not homed", theme::WARNING)
        };
        ui.label(RichText::new(homed).color(homed_colour));
        ui.label(RichText::new("·").color(theme::TEXT_DIM));
        let (busy, busy_colour) = if state.is_busy {
            ("busy", theme::WARNING)
        } else {
            ("not busy", theme::TEXT_DIM)
        };
        ui.label(RichText::new(busy).color(busy_colour));
    });
    ui.add_space(4.0);

    let pose = &state.measured_camera_from_tool;
    let p_mm = pose.translation.vector * 1e3;
    let (roll, pitch, yaw) = pose.rotation.euler_angles();
    Grid::new(("arm_panel_pose", arm))
        .num_columns(4)
        .spacing([8.0, 2.0])
        .min_row_height(20.0)
        .show(ui, |ui| {
            let caption = |ui: &mut Ui, text: &str| {
                ui.label(RichText::new(text).color(theme::TEXT_DIM));
            };
            let value = |ui: &mut Ui, axis: &str, v: f64| {
                ui.horizontal(|ui| {
                    ui.spacing_mut().item_spacing.x = 4.0;
                    // A fixed-width tag keeps the numbers of a column aligned.
                    ui.allocate_ui_with_layout(
                        egui::vec2(28.0, 18.0),
                        Layout::right_to_left(Align::Center),
                        |ui| {
                            ui.set_min_width(28.0);
                            ui.label(RichText::new(axis).small().color(theme::TEXT_DIM));
                        },
                    );
                    ui.label(
                        RichText::new(format!("{v:>6.1}"))
                            .monospace()
                            .color(theme::TEXT_STRONG),
                    );
                });
            };
            caption(ui, "Position mm");
            for (axis, v) in [("x", p_mm.x), ("y", p_mm.y), ("z", p_mm.z)] {
                value(ui, axis, v);
            }
            ui.end_row();
            caption(ui, "Rotation °");
            for (axis, v) in [("roll", roll), ("pitch", pitch), ("yaw", yaw)] {
                value(ui, axis, v.to_degrees());
            }
            ui.end_row();
            caption(ui, "Jaw °");
            value(ui, "", state.measured_jaw_rad.to_degrees());
            ui.end_row();
        });

    if !state.errors.is_empty() || !state.warnings.is_empty() {
        ui.add_space(6.0);
        ui.separator();
    }
    for error in &state.errors {
        ui.label(
            RichText::new(format!("Error: {error}"))
                .color(theme::ERROR)
                .strong(),
        );
    }
    for warning in &state.warnings {
        ui.label(RichText::new(format!("Warning: {warning}")).color(theme::WARNING));
    }
}

fn buttons(ui: &mut Ui, arm: ArmId, has_state: bool, actions: &mut Vec<ArmAction>) {
    ui.horizontal(|ui| {
        let no_state = "no state from the robot for this arm";
        let enable = ui
            .add_enabled(
                has_state,
                Button::new(format!("Enable {}", arm.dvrk_name())).min_size(egui::vec2(0.0, 28.0)),
            )
            .on_disabled_hover_text(no_state);
        if enable.clicked() {
            actions.push(ArmAction::Enable(arm));
        }
        let home = ui
            .add_enabled(
                has_state,
                Button::new(format!("Home {}", arm.dvrk_name())).min_size(egui::vec2(0.0, 28.0)),
            )
            .on_disabled_hover_text(no_state);
        if home.clicked() {
            actions.push(ArmAction::Home(arm));
        }
    });
}
