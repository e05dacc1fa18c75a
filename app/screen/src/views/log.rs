//! The event log at the bottom, with its filter.

use egui::Ui;
use srt_widgets::{EventLog, theme};

use crate::model::{ScreenModel, ViewState};

/// Draws the recent safety events, the list `height` points tall.
pub fn show(model: &ScreenModel<'_>, view: &mut ViewState, ui: &mut Ui, height: f32) {
    if let Some(s) = &model.control
        && s.dropped_events > 0
    {
        ui.colored_label(
            theme::WARNING,
            format!(
                "{} events not logged (the log fell behind)",
                s.dropped_events
            ),
        );
    }
    if let Some(record) = &model.record {
        if let Some(e) = &record.error {
            ui.colored_label(
                theme::ERROR,
                format!("control record STOPPED (nothing more is recorded): {e}"),
            );
        } else if record.dropped > 0 {
            ui.colored_label(
                theme::WARNING,
                format!(
                    "{} control ticks not recorded (the record writer fell behind)",
                    record.dropped
                ),
            );
        }
    }
    EventLog::new(model.events)
        .filter(&mut view.event_filter)
        .height(height)
        .ui(ui);
}
