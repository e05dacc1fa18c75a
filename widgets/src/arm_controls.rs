//! ARM, DISARM and STOP: the operator's requests to the safety gate. Each button is enabled
//! only in the states where the gate would accept it, and says why when it is not.

use egui::{Button, Response, RichText, Ui, vec2};
use srt_core::safety::GateState;

use crate::theme;

/// What the operator asked the gate to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmRequest {
    /// Arm the selected policy (from Idle).
    Arm,
    /// Disarm (from Armed, Running or Holding).
    Disarm,
    /// Emergency stop: latch a fault and hold.
    Stop,
}

/// The ARM / DISARM / STOP controls.
#[must_use = "call .ui(ui) to draw the controls"]
pub struct ArmControls<'a> {
    state: GateState,
    arm_enabled: Result<(), String>,
    request: Option<&'a mut Option<ArmRequest>>,
}

impl<'a> ArmControls<'a> {
    /// Controls for a gate in `state`.
    pub fn new(state: GateState) -> Self {
        Self {
            state,
            arm_enabled: Ok(()),
            request: None,
        }
    }

    /// Whether a policy can be armed (`Err` says why not; shown on the disabled ARM button).
    pub fn arm_enabled(mut self, arm_enabled: Result<(), String>) -> Self {
        self.arm_enabled = arm_enabled;
        self
    }

    /// Where the pressed button's request is written (left untouched if none is pressed).
    pub fn request(mut self, request: &'a mut Option<ArmRequest>) -> Self {
        self.request = Some(request);
        self
    }

    /// Why ARM is disabled, or `None` when it is enabled.
    pub fn arm_disabled_reason(&self) -> Option<String> {
        if self.state != GateState::Idle {
            return Some(format!(
                "ARM needs the Idle state (now {})",
                self.state.label()
            ));
        }
        self.arm_enabled.as_ref().err().cloned()
    }

    /// Draws the controls.
    pub fn ui(self, ui: &mut Ui) -> Response {
        let arm_reason = self.arm_disabled_reason();
        let disarm_ok = self.state.policy_engaged();
        let stop_ok = self.state != GateState::Disconnected;
        let state = self.state;
        let mut pressed = None;
        let size = vec2(110.0, 40.0);
        let response = ui
            .horizontal(|ui| {
                let arm = ui
                    .add_enabled(
                        arm_reason.is_none(),
                        Button::new(RichText::new("ARM").size(16.0).strong()).min_size(size),
                    )
                    .on_disabled_hover_text(arm_reason.as_deref().unwrap_or_default());
                if arm.clicked() {
                    pressed = Some(ArmRequest::Arm);
                }
                let disarm = ui
                    .add_enabled(
                        disarm_ok,
                        Button::new(RichText::new("DISARM").size(16.0).strong()).min_size(size),
                    )
                    .on_disabled_hover_text(format!(
                        "DISARM needs Armed, Running or Holding (now {})",
                        state.label()
                    ));
                if disarm.clicked() {
                    pressed = Some(ArmRequest::Disarm);
                }
                ui.add_space(16.0);
                let stop_fill = if stop_ok {
                    theme::STOP_FILL
                } else {
                    theme::BG_WIDGET
                };
                let stop = ui
                    .add_enabled(
                        stop_ok,
                        Button::new(
                            RichText::new("STOP")
                                .size(16.0)
                                .strong()
                                .color(theme::TEXT_ON_DARK),
                        )
                        .fill(stop_fill)
                        .min_size(size),
                    )
                    .on_hover_text("Emergency stop: latch a fault and hold the arms")
                    .on_disabled_hover_text("no robot connected");
                if stop.clicked() {
                    pressed = Some(ArmRequest::Stop);
                }
            })
            .response;
        if let (Some(pressed), Some(request)) = (pressed, self.request) {
            *request = Some(pressed);
        }
        response
    }
}
