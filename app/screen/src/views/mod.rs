//! The console's panels, each a pure function of a [`ScreenModel`]: they draw it and push
//! what the operator asked for as [`UiCommand`]s, and never touch the pipeline.

pub mod arms;
pub mod feeds;
pub mod log;
pub mod setup;
pub mod top_bar;

use egui::Ui;

use crate::command::UiCommand;
use crate::model::{ScreenModel, ViewState};

/// Default width of the setup panel (left), points.
pub const SETUP_WIDTH: f32 = 340.0;
/// Default width of the arms panel (right), points.
pub const ARMS_WIDTH: f32 = 260.0;
/// Height of the event log's list, points (a narrow window's is half).
pub const LOG_HEIGHT: f32 = 190.0;

/// Below this window width, points, the arms go under the setup (one side panel), so the
/// feeds keep room to be seen.
pub const NARROW_WIDTH: f32 = 1200.0;

/// Draws the whole console screen from `model`; returns what the operator asked for.
pub fn screen(model: &ScreenModel<'_>, view: &mut ViewState, ui: &mut Ui) -> Vec<UiCommand> {
    let mut commands = Vec::new();
    let out = &mut commands;
    let narrow = ui.available_width() < NARROW_WIDTH;
    egui::Panel::top("banner").show(ui, |ui| top_bar::show(model, ui, out));
    egui::Panel::left("setup")
        .resizable(true)
        .default_size(SETUP_WIDTH)
        .show(ui, |ui| {
            egui::ScrollArea::vertical().show(ui, |ui| {
                setup::show(model, view, ui, out);
                if narrow {
                    ui.add_space(8.0);
                    ui.heading("Arms");
                    arms::show(model, ui, out);
                }
            });
        });
    if !narrow {
        egui::Panel::right("arms")
            .resizable(true)
            .default_size(ARMS_WIDTH)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| arms::show(model, ui, out));
            });
    }
    let log_height = if narrow { LOG_HEIGHT * 0.5 } else { LOG_HEIGHT };
    egui::Panel::bottom("log").show(ui, |ui| log::show(model, view, ui, log_height));
    egui::CentralPanel::default().show(ui, |ui| feeds::show(model, ui, out));
    commands
}

/// `text` with its first letter in upper case.
pub(crate) fn capitalised(text: &str) -> String {
    let mut chars = text.chars();
    chars.next().map_or_else(String::new, |first| {
        first.to_uppercase().chain(chars).collect()
    })
}
