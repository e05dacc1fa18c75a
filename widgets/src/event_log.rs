//! The session's safety events, newest at the bottom, coloured by kind so faults and holds
//! stand out, with an optional filter.

use egui::text::{LayoutJob, TextFormat};
use egui::{Frame, Label, Margin, Response, RichText, ScrollArea, Stroke, TextEdit, Ui};
use srt_core::safety::{EventKind, GateState, SafetyEvent};

use crate::theme;

/// The label (visible and accessible) of the filter field.
pub const FILTER_LABEL: &str = "Filter events";

/// The text colour of an event: faults red, holds blue, limit hits and refusals amber, the
/// rest neutral.
pub fn event_colour(kind: &EventKind) -> egui::Color32 {
    match kind {
        EventKind::Fault { .. } => theme::ERROR,
        EventKind::Hold { .. } => theme::INFO,
        EventKind::LimitHit { .. } | EventKind::ArmRefused { .. } => theme::WARNING,
        EventKind::StateChanged {
            to: GateState::Fault,
            ..
        } => theme::ERROR,
        _ => theme::TEXT,
    }
}

/// One log line as a layout: the time stamp dim, the message in its kind's colour.
fn line_job(ui: &Ui, line: &str, kind: &EventKind) -> LayoutJob {
    let font = egui::TextStyle::Monospace.resolve(ui.style());
    let (stamp, message) = match line.find("] ") {
        Some(i) => line.split_at(i + 2),
        None => ("", line),
    };
    let mut job = LayoutJob::default();
    job.append(
        stamp,
        0.0,
        TextFormat::simple(font.clone(), theme::TEXT_DIM),
    );
    job.append(message, 0.0, TextFormat::simple(font, event_colour(kind)));
    job
}

/// The event log widget.
#[must_use = "call .ui(ui) to draw the log"]
pub struct EventLog<'a> {
    events: &'a [SafetyEvent],
    filter: Option<&'a mut String>,
    height: f32,
}

impl<'a> EventLog<'a> {
    /// A log of `events`, oldest first.
    pub fn new(events: &'a [SafetyEvent]) -> Self {
        Self {
            events,
            filter: None,
            height: 200.0,
        }
    }

    /// Shows a filter field editing `filter`; only lines containing it (ignoring case) show.
    pub fn filter(mut self, filter: &'a mut String) -> Self {
        self.filter = Some(filter);
        self
    }

    /// The height of the scrolling list, points.
    pub fn height(mut self, height: f32) -> Self {
        self.height = height;
        self
    }

    /// Draws the log.
    pub fn ui(self, ui: &mut Ui) -> Response {
        let Self {
            events,
            filter,
            height,
        } = self;
        Frame::new()
            .fill(theme::BG_DEEP)
            .stroke(Stroke::new(1.0, theme::OUTLINE))
            .corner_radius(6)
            .inner_margin(Margin::same(8))
            .show(ui, |ui| {
                ui.set_min_width(ui.available_width());
                let needle = match filter {
                    Some(filter) => {
                        ui.horizontal(|ui| {
                            let name = ui.label(RichText::new(FILTER_LABEL).color(theme::TEXT_DIM));
                            ui.add(
                                TextEdit::singleline(filter)
                                    .hint_text("text a line must contain")
                                    .desired_width(f32::INFINITY),
                            )
                            .labelled_by(name.id);
                        });
                        ui.add_space(2.0);
                        filter.trim().to_lowercase()
                    }
                    None => String::new(),
                };
                ScrollArea::vertical()
                    .id_salt("event_log")
                    .max_height(height)
                    .min_scrolled_height(height)
                    .auto_shrink([false, false])
                    .stick_to_bottom(true)
                    .show(ui, |ui| {
                        let mut shown = 0usize;
                        for event in events {
                            let line = event.to_string();
                            if !needle.is_empty() && !line.to_lowercase().contains(&needle) {
                                continue;
                            }
                            shown += 1;
                            ui.add(Label::new(line_job(ui, &line, &event.kind)).wrap());
                        }
                        if shown == 0 {
                            let text = if events.is_empty() {
                                "no events yet"
                            } else {
                                "no event matches the filter"
                            };
                            ui.label(RichText::new(text).italics().color(theme::TEXT_DIM));
                        }
                    });
            })
            .response
    }
}
