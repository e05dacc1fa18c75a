//! What a policy is, where it came from, and how fast it answers: the card shown before
//! arming. A rejected bundle says why, and that it cannot be armed.

use egui::{Frame, Grid, Label, Margin, Response, RichText, Stroke, Ui};
use srt_core::representation::ActionRepresentation;

use crate::theme;

/// A policy as the card shows it (built by the console from a bundle or scripted policy).
#[derive(Debug, Clone, PartialEq)]
pub struct PolicySummary {
    /// The bundle's or scripted policy's name.
    pub name: String,
    /// What kind of policy it is (e.g. "ACT", "diffusion", "scripted").
    pub kind: String,
    /// The task it was trained for.
    pub task: String,
    /// The action representation its chunks are decoded with.
    pub representation: ActionRepresentation,
    /// The cameras it reads.
    pub cameras: Vec<String>,
    /// Steps per chunk.
    pub chunk_len: usize,
    /// Control rate the chunk steps are spaced at, Hz.
    pub fps: f64,
    /// Where it came from: (key, value) pairs such as dataset, commit, training date.
    pub provenance: Vec<(String, String)>,
    /// Why the console refused the bundle, if it did.
    pub rejected: Option<String>,
}

impl PolicySummary {
    /// How far ahead one chunk reaches, seconds (`None` without a positive rate).
    pub fn horizon_s(&self) -> Option<f64> {
        (self.fps > 0.0).then(|| self.chunk_len as f64 / self.fps)
    }
}

/// Live inference latency, measured by the caller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatencyStats {
    /// Median query latency, milliseconds.
    pub median_ms: f64,
    /// 95th-percentile query latency, milliseconds.
    pub p95_ms: f64,
    /// Number of queries measured.
    pub queries: u64,
}

/// The policy card widget.
#[must_use = "call .ui(ui) to draw the card"]
pub struct PolicyCard<'a> {
    summary: &'a PolicySummary,
    latency: Option<LatencyStats>,
}

impl<'a> PolicyCard<'a> {
    /// A card for `summary`.
    pub fn new(summary: &'a PolicySummary) -> Self {
        Self {
            summary,
            latency: None,
        }
    }

    /// Live latency, if queries have been measured.
    pub fn latency(mut self, latency: Option<LatencyStats>) -> Self {
        self.latency = latency;
        self
    }

    /// Draws the card.
    pub fn ui(self, ui: &mut Ui) -> Response {
        let s = self.summary;
        let border = if s.rejected.is_some() {
            theme::ERROR
        } else {
            theme::OUTLINE
        };
        Frame::new()
            .fill(theme::BG_RAISED)
            .stroke(Stroke::new(1.0, border))
            .corner_radius(6)
            .inner_margin(Margin::same(12))
            .show(ui, |ui| {
                ui.set_min_width(ui.available_width());
                ui.label(
                    RichText::new(&s.name)
                        .size(17.0)
                        .strong()
                        .color(theme::TEXT_STRONG),
                );
                ui.label(
                    RichText::new(format!("{}  ·  {}", s.kind, s.task)).color(theme::TEXT_DIM),
                );
                if let Some(reason) = &s.rejected {
                    ui.add_space(4.0);
                    ui.label(
                        RichText::new("Rejected: cannot be armed")
                            .strong()
                            .color(theme::ERROR),
                    );
                    ui.add(Label::new(RichText::new(reason).color(theme::ERROR)).wrap());
                }
                ui.add_space(6.0);
                Grid::new(("policy_card", &s.name))
                    .num_columns(2)
                    .spacing([16.0, 3.0])
                    .min_row_height(20.0)
                    .show(ui, |ui| {
                        row(ui, "Representation", s.representation.label(), theme::TEXT);
                        let cameras = if s.cameras.is_empty() {
                            "none".to_owned()
                        } else {
                            s.cameras.join(", ")
                        };
                        row(ui, "Cameras", &cameras, theme::TEXT);
                        let chunk = match s.horizon_s() {
                            Some(h) => {
                                format!("{} steps at {:.0} Hz ({:.2} s)", s.chunk_len, s.fps, h)
                            }
                            None => format!("{} steps", s.chunk_len),
                        };
                        row(ui, "Chunk", &chunk, theme::TEXT);
                        match self.latency {
                            Some(l) => {
                                // A p95 longer than a chunk's horizon means the arms would
                                // run out of targets before the next chunk arrives.
                                let slow = s.horizon_s().is_some_and(|h| l.p95_ms > h * 1e3);
                                let colour = if slow { theme::WARNING } else { theme::TEXT };
                                let text = format!(
                                    "median {:.1} ms  ·  p95 {:.1} ms  ({} queries)",
                                    l.median_ms, l.p95_ms, l.queries
                                );
                                row(ui, "Latency", &text, colour);
                            }
                            None => row(ui, "Latency", "not measured yet", theme::TEXT_DIM),
                        }
                        for (key, value) in &s.provenance {
                            row(ui, key, value, theme::TEXT_DIM);
                        }
                    });
            })
            .response
    }
}

fn row(ui: &mut Ui, key: &str, value: &str, colour: egui::Color32) {
    ui.label(RichText::new(key).color(theme::TEXT_DIM));
    ui.add(Label::new(RichText::new(value).color(colour)).wrap());
    ui.end_row();
}
