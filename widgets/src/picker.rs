//! A labelled drop-down over a list of names. When a choice is fixed by something else (a
//! trained bundle fixes its action representation) it is shown locked, with the reason.

use egui::{ComboBox, Label, Response, RichText, Ui};

use crate::theme;

/// The picker widget.
#[must_use = "call .ui(ui) to draw the picker"]
pub struct Picker<'a> {
    label: &'a str,
    options: &'a [String],
    selected: &'a mut usize,
    locked: Option<&'a str>,
    width: f32,
    label_width: Option<f32>,
}

impl<'a> Picker<'a> {
    /// A picker named `label` (also its AccessKit label) choosing among `options` by index.
    pub fn new(label: &'a str, options: &'a [String], selected: &'a mut usize) -> Self {
        Self {
            label,
            options,
            selected,
            locked: None,
            width: 240.0,
            label_width: None,
        }
    }

    /// Locks the picker on its current choice, showing `reason` (`None`: unlocked).
    pub fn locked(mut self, reason: Option<&'a str>) -> Self {
        self.locked = reason;
        self
    }

    /// Width of the drop-down, points.
    pub fn width(mut self, width: f32) -> Self {
        self.width = width;
        self
    }

    /// Width reserved for the label, points, so that pickers stacked in a column line up.
    pub fn label_width(mut self, label_width: f32) -> Self {
        self.label_width = Some(label_width);
        self
    }

    /// Draws the picker; the response is marked changed when the selection changed.
    pub fn ui(self, ui: &mut Ui) -> Response {
        let Self {
            label,
            options,
            selected,
            locked,
            width,
            label_width,
        } = self;
        let current = options
            .get(*selected)
            .map_or("none available", String::as_str);
        let enabled = locked.is_none() && !options.is_empty();
        let mut changed = false;
        let inner = ui.vertical(|ui| {
            let mut combo_response = None;
            ui.horizontal(|ui| {
                let name_text = RichText::new(label).color(theme::TEXT_DIM);
                let name = match label_width {
                    Some(w) => {
                        ui.allocate_ui_with_layout(
                            egui::vec2(w, ui.spacing().interact_size.y),
                            egui::Layout::left_to_right(egui::Align::Center),
                            |ui| {
                                ui.set_min_width(w);
                                ui.label(name_text)
                            },
                        )
                        .inner
                    }
                    None => ui.label(name_text),
                };
                let response = ui
                    .add_enabled_ui(enabled, |ui| {
                        ComboBox::from_id_salt(("picker", label))
                            .width(width)
                            .selected_text(current)
                            .show_ui(ui, |ui| {
                                for (i, option) in options.iter().enumerate() {
                                    if ui.selectable_label(i == *selected, option).clicked()
                                        && i != *selected
                                    {
                                        *selected = i;
                                        changed = true;
                                    }
                                }
                            })
                            .response
                    })
                    .inner
                    .labelled_by(name.id);
                let response = match locked {
                    Some(reason) => response.on_disabled_hover_text(reason),
                    None => response,
                };
                combo_response = Some(response);
            });
            if let Some(reason) = locked {
                ui.add(
                    Label::new(
                        RichText::new(format!("Locked: {reason}"))
                            .small()
                            .color(theme::WARNING),
                    )
                    .wrap(),
                );
            }
            combo_response
        });
        let mut response = inner.inner.unwrap_or(inner.response);
        if changed {
            response.mark_changed();
        }
        response
    }
}
