//! The full-width banner that says, in the state's colour, what the supervised autonomy is
//! doing and why; in Fault it carries the "Acknowledge fault" button.

use egui::{
    Align, Button, Frame, Label, Layout, Margin, Response, RichText, Role, Ui, WidgetInfo, vec2,
};
use srt_core::safety::{GateSnapshot, GateState};

use crate::theme;

/// The state banner widget.
#[must_use = "call .ui(ui) to draw the banner"]
pub struct StateBanner<'a> {
    snapshot: &'a GateSnapshot,
    acknowledge: Option<&'a mut bool>,
}

impl<'a> StateBanner<'a> {
    /// A banner for the gate's `snapshot`.
    pub fn new(snapshot: &'a GateSnapshot) -> Self {
        Self {
            snapshot,
            acknowledge: None,
        }
    }

    /// Set to `true` when the operator presses "Acknowledge fault" (shown only in Fault and
    /// only with a sink). Never set to `false`: the caller clears it once sent.
    pub fn acknowledge(mut self, acknowledge: &'a mut bool) -> Self {
        self.acknowledge = Some(acknowledge);
        self
    }

    /// The AccessKit label of the banner for `state`, e.g. "State: Running".
    pub fn accessible_label(state: GateState) -> String {
        format!("State: {}", state.label())
    }

    /// What the banner says under the state: the reason, or what the state means.
    fn detail(&self) -> (String, bool) {
        let s = self.snapshot;
        match s.state {
            GateState::Disconnected => ("No fresh robot state".to_owned(), false),
            GateState::Idle => ("No policy armed".to_owned(), false),
            GateState::Armed => ("Hold the deadman to run the policy".to_owned(), false),
            GateState::Running => ("Policy driving the arms".to_owned(), false),
            GateState::Holding => match &s.hold_reason {
                Some(reason) => (capitalised(&reason.to_string()), true),
                None => ("Holding the current pose".to_owned(), false),
            },
            GateState::Fault => match &s.fault {
                Some(reason) => (capitalised(&reason.to_string()), true),
                None => ("Fault latched".to_owned(), true),
            },
            GateState::Teleop => (
                "Teleoperation: the clutch moves the arm, through the gate's limits".to_owned(),
                false,
            ),
        }
    }

    /// Draws the banner.
    pub fn ui(self, ui: &mut Ui) -> Response {
        let state = self.snapshot.state;
        let fill = theme::state_colour(state);
        let text = theme::state_text_colour(state);
        let secondary = theme::faded(text, 0.82);
        let (detail, is_reason) = self.detail();
        let policy = self
            .snapshot
            .policy
            .as_ref()
            .map(|p| format!("Policy  {}  ·  {}", p.name, p.representation.label()));
        let Self {
            snapshot: _,
            acknowledge,
        } = self;
        let inner = Frame::new()
            .fill(fill)
            .corner_radius(6)
            .inner_margin(Margin::symmetric(18, 12))
            .show(ui, |ui| {
                ui.set_min_width(ui.available_width());
                ui.set_min_height(52.0);
                ui.with_layout(Layout::right_to_left(Align::Center), |ui| {
                    if state == GateState::Fault
                        && let Some(acknowledge) = acknowledge
                    {
                        let button = Button::new(
                            RichText::new("Acknowledge fault")
                                .size(15.0)
                                .strong()
                                .color(theme::TEXT_ON_LIGHT),
                        )
                        .fill(theme::TEXT_ON_DARK)
                        .min_size(vec2(170.0, 36.0));
                        if ui.add(button).clicked() {
                            *acknowledge = true;
                        }
                    }
                    ui.with_layout(Layout::left_to_right(Align::Center), |ui| {
                        ui.vertical(|ui| {
                            ui.set_width(150.0);
                            ui.label(RichText::new("STATE").size(11.0).strong().color(secondary));
                            ui.label(RichText::new(state.label()).size(28.0).strong().color(text));
                        });
                        ui.add_space(8.0);
                        ui.vertical(|ui| {
                            let detail = RichText::new(detail).size(16.0).color(text);
                            let detail = if is_reason { detail.strong() } else { detail };
                            ui.add(Label::new(detail).wrap());
                            if let Some(policy) = policy {
                                ui.add(
                                    Label::new(RichText::new(policy).size(13.0).color(secondary))
                                        .wrap(),
                                );
                            }
                        });
                    });
                });
            });
        let label = Self::accessible_label(state);
        inner
            .response
            .widget_info(|| WidgetInfo::labeled(Role::Banner, true, &label));
        inner.response
    }
}

/// `text` with its first letter in upper case (reasons are written lower-case for logs).
fn capitalised(text: &str) -> String {
    let mut chars = text.chars();
    match chars.next() {
        Some(first) => first.to_uppercase().chain(chars).collect(),
        None => String::new(),
    }
}
