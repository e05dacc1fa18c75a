//! The on-screen deadman: a large press-and-hold control. It reports held only while the
//! pointer is pressed on it, so letting go (or the pointer leaving the window) releases it.

use egui::{FontId, Response, Role, Sense, Stroke, StrokeKind, Ui, Vec2, WidgetInfo, vec2};

use crate::theme;

/// The accessible label of the hold button.
pub const HOLD_BUTTON_LABEL: &str = "Hold to run";

/// The press-and-hold widget.
#[must_use = "call .ui(ui) to draw the button"]
pub struct HoldButton<'a> {
    held: &'a mut bool,
    size: Vec2,
}

impl<'a> HoldButton<'a> {
    /// A hold button writing whether it is held into `held` every frame.
    pub fn new(held: &'a mut bool) -> Self {
        Self {
            held,
            size: vec2(220.0, 72.0),
        }
    }

    /// The button's size, points.
    pub fn size(mut self, size: Vec2) -> Self {
        self.size = size;
        self
    }

    /// Draws the button and updates `held`.
    pub fn ui(self, ui: &mut Ui) -> Response {
        let (rect, response) = ui.allocate_exact_size(self.size, Sense::click_and_drag());
        let held = response.is_pointer_button_down_on();
        *self.held = held;
        let enabled = ui.is_enabled();
        response
            .widget_info(|| WidgetInfo::selected(Role::Button, enabled, held, HOLD_BUTTON_LABEL));
        if ui.is_rect_visible(rect) {
            let painter = ui.painter();
            let (fill, stroke, title, subtitle, text) = if held {
                (
                    theme::state_colour(srt_core::safety::GateState::Running),
                    Stroke::new(2.0, theme::TEXT_STRONG),
                    "HELD",
                    "release to stop",
                    theme::TEXT_ON_DARK,
                )
            } else if response.hovered() && enabled {
                (
                    theme::BG_HOVER,
                    Stroke::new(2.0, theme::OK),
                    HOLD_BUTTON_LABEL,
                    "press and keep pressed",
                    theme::TEXT_STRONG,
                )
            } else {
                (
                    theme::BG_WIDGET,
                    Stroke::new(2.0, if enabled { theme::OK } else { theme::OUTLINE }),
                    HOLD_BUTTON_LABEL,
                    "press and keep pressed",
                    if enabled {
                        theme::TEXT
                    } else {
                        theme::TEXT_DIM
                    },
                )
            };
            painter.rect_filled(rect, 10.0, fill);
            painter.rect_stroke(rect, 10.0, stroke, StrokeKind::Inside);
            let title_font = FontId::proportional((rect.height() * 0.3).clamp(14.0, 24.0));
            painter.text(
                rect.center() - vec2(0.0, rect.height() * 0.12),
                egui::Align2::CENTER_CENTER,
                title,
                title_font,
                text,
            );
            painter.text(
                rect.center() + vec2(0.0, rect.height() * 0.22),
                egui::Align2::CENTER_CENTER,
                subtitle,
                FontId::proportional(12.0),
                theme::faded(text, 0.8),
            );
        }
        response
    }
}
