//! Whether the deadman counts as held, and which configured source is held, as lit pills.

use egui::{
    FontId, Frame, Margin, Response, RichText, Role, Sense, Stroke, StrokeKind, Ui, WidgetInfo,
    vec2,
};
use srt_core::safety::DeadmanSource;

use crate::theme;

/// The deadman indicator widget.
#[must_use = "call .ui(ui) to draw the indicator"]
pub struct DeadmanIndicator<'a> {
    sources: &'a [(DeadmanSource, bool)],
    held: bool,
}

impl<'a> DeadmanIndicator<'a> {
    /// Each configured source with whether it is freshly held, and whether the deadman as a
    /// whole counts as held (as the gate reports them).
    pub fn new(sources: &'a [(DeadmanSource, bool)], held: bool) -> Self {
        Self { sources, held }
    }

    /// The AccessKit label of the overall indicator: "Deadman held" or "Deadman released".
    pub const fn accessible_label(held: bool) -> &'static str {
        if held {
            "Deadman held"
        } else {
            "Deadman released"
        }
    }

    /// Draws the indicator.
    pub fn ui(self, ui: &mut Ui) -> Response {
        Frame::new()
            .fill(theme::BG_RAISED)
            .stroke(Stroke::new(1.0, theme::OUTLINE))
            .corner_radius(6)
            .inner_margin(Margin::symmetric(12, 8))
            .show(ui, |ui| {
                ui.horizontal(|ui| {
                    let (text, fill, colour) = if self.held {
                        ("DEADMAN HELD", theme::OK, theme::TEXT_ON_LIGHT)
                    } else {
                        ("DEADMAN RELEASED", theme::BG_WIDGET, theme::TEXT)
                    };
                    pill(
                        ui,
                        text,
                        fill,
                        colour,
                        16.0,
                        Self::accessible_label(self.held),
                    );
                    ui.add_space(10.0);
                    if self.sources.is_empty() {
                        ui.label(
                            RichText::new("no deadman source configured").color(theme::WARNING),
                        );
                    }
                    for &(source, held) in self.sources {
                        let (fill, colour) = if held {
                            (theme::OK, theme::TEXT_ON_LIGHT)
                        } else {
                            (theme::TRANSPARENT, theme::TEXT_DIM)
                        };
                        let label = format!(
                            "{}: {}",
                            source.label(),
                            if held { "held" } else { "released" }
                        );
                        pill(ui, source.label(), fill, colour, 13.0, &label);
                    }
                });
            })
            .response
    }
}

/// A rounded pill with `text`; outlined when its fill is transparent.
fn pill(
    ui: &mut Ui,
    text: &str,
    fill: egui::Color32,
    colour: egui::Color32,
    size: f32,
    accessible: &str,
) -> Response {
    let galley = ui
        .painter()
        .layout_no_wrap(text.to_owned(), FontId::proportional(size), colour);
    let pad = vec2(size * 0.8, size * 0.4);
    let desired = galley.size() + 2.0 * pad;
    let (rect, response) = ui.allocate_exact_size(desired, Sense::hover());
    response.widget_info(|| WidgetInfo::labeled(Role::Label, true, accessible));
    if ui.is_rect_visible(rect) {
        let painter = ui.painter();
        let radius = rect.height() / 2.0;
        painter.rect_filled(rect, radius, fill);
        if fill == theme::TRANSPARENT {
            painter.rect_stroke(
                rect,
                radius,
                Stroke::new(1.0, theme::OUTLINE),
                StrokeKind::Inside,
            );
        }
        painter.galley(rect.center() - galley.size() / 2.0, galley, colour);
    }
    response
}
