//! A small line chart of recent inference latencies against the budget they must stay under,
//! so a slowing policy is seen before it starves the arms.

use egui::{Align2, FontId, Response, Role, Sense, Stroke, Ui, Vec2, WidgetInfo, pos2, vec2};

use crate::theme;

/// The latency sparkline widget.
#[must_use = "call .ui(ui) to draw the sparkline"]
pub struct LatencySparkline<'a> {
    samples_ms: &'a [f64],
    budget_ms: Option<f64>,
    size: Vec2,
}

impl<'a> LatencySparkline<'a> {
    /// A sparkline of `samples_ms`, oldest first (non-finite samples are skipped).
    pub fn new(samples_ms: &'a [f64]) -> Self {
        Self {
            samples_ms,
            budget_ms: None,
            size: vec2(240.0, 48.0),
        }
    }

    /// The latency the policy must stay under (e.g. a chunk's horizon), drawn as a line;
    /// samples above it are drawn in warning colour.
    pub fn budget_ms(mut self, budget_ms: Option<f64>) -> Self {
        self.budget_ms = budget_ms.filter(|b| b.is_finite() && *b > 0.0);
        self
    }

    /// The chart's size, points.
    pub fn size(mut self, size: Vec2) -> Self {
        self.size = size;
        self
    }

    /// Draws the sparkline.
    pub fn ui(self, ui: &mut Ui) -> Response {
        let (rect, response) = ui.allocate_exact_size(self.size, Sense::hover());
        let latest = self
            .samples_ms
            .iter()
            .rev()
            .copied()
            .find(|v| v.is_finite());
        let value = match latest {
            Some(ms) => format!("{ms:.1} ms"),
            None => "not measured".to_owned(),
        };
        let label = format!("Latency {value}");
        response.widget_info(|| WidgetInfo::labeled(Role::Image, true, &label));
        if !ui.is_rect_visible(rect) {
            return response;
        }
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 4.0, theme::BG_DEEP);
        // The newest value sits in its own column at the right, never over the line.
        let text_width = 64.0;
        let plot = egui::Rect::from_min_max(rect.min, pos2(rect.max.x - text_width, rect.max.y))
            .shrink2(vec2(6.0, 6.0));
        let samples: Vec<f64> = self
            .samples_ms
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .collect();
        let max_sample = samples.iter().copied().fold(0.0_f64, f64::max);
        let top_ms = (max_sample.max(self.budget_ms.unwrap_or(0.0)) * 1.15).max(1.0);
        let y_of = |ms: f64| plot.max.y - (ms / top_ms).clamp(0.0, 1.0) as f32 * plot.height();
        if let Some(budget) = self.budget_ms {
            let y = y_of(budget);
            painter.hline(
                plot.x_range(),
                y,
                Stroke::new(1.0, theme::faded(theme::WARNING, 0.6)),
            );
        }
        let n = samples.len();
        if n >= 2 {
            let x_of = |i: usize| plot.min.x + plot.width() * i as f32 / (n - 1) as f32;
            for i in 1..n {
                let over = self
                    .budget_ms
                    .is_some_and(|b| samples[i] > b || samples[i - 1] > b);
                let colour = if over { theme::WARNING } else { theme::INFO };
                painter.line_segment(
                    [
                        pos2(x_of(i - 1), y_of(samples[i - 1])),
                        pos2(x_of(i), y_of(samples[i])),
                    ],
                    Stroke::new(1.5, colour),
                );
            }
        }
        let over = match (latest, self.budget_ms) {
            (Some(ms), Some(budget)) => ms > budget,
            _ => false,
        };
        painter.text(
            pos2(rect.max.x - 8.0, rect.center().y),
            Align2::RIGHT_CENTER,
            value,
            FontId::proportional(12.5),
            if over { theme::WARNING } else { theme::TEXT },
        );
        response
    }
}
