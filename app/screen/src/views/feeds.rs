//! The four camera feeds in a 2×2 grid, with the predicted chunks, the executing target and
//! the tools drawn over them. A right-button drag on a feed is teleoperation in its image.

use egui::{Ui, vec2};
use srt_core::backend::RobotState;
use srt_core::camera::CameraId;
use srt_core::frames::{ArmId, Bimanual, Pose};
use srt_runtime::messages::DisplayChunk;
use srt_widgets::{CameraFeed, ChunkPath, FeedOverlay};

use crate::command::UiCommand;
use crate::model::ScreenModel;

/// Space between feeds, points.
const SPACING: f32 = 8.0;
/// A feed's header and legend lines, points (the image gets the rest of its cell).
const FEED_CHROME_HEIGHT: f32 = 46.0;

/// The feeds' width : height (the first feed with an image; 5 : 4 before any arrives).
fn feed_aspect(model: &ScreenModel<'_>) -> f32 {
    model
        .feeds
        .iter()
        .find_map(|f| f.image)
        .filter(|i| i.size_px[0] > 0 && i.size_px[1] > 0)
        .map_or(1.25, |i| i.size_px[0] as f32 / i.size_px[1] as f32)
}

/// How many columns the four feeds take (4, 2 or 1: a wide, short area lays them out in a
/// row) and the size of each cell, choosing the layout that shows the largest images.
pub fn feed_grid(available: egui::Vec2, aspect: f32) -> (usize, egui::Vec2) {
    let mut best = (2, vec2(64.0, 48.0), -1.0);
    for columns in [2_usize, 4, 1] {
        let rows = 4 / columns;
        let cell = vec2(
            ((available.x - SPACING * (columns - 1) as f32) / columns as f32).max(64.0),
            ((available.y - SPACING * (rows - 1) as f32) / rows as f32).max(48.0),
        );
        let image_h = (cell.y - FEED_CHROME_HEIGHT).max(0.0);
        let image_w = cell.x.min(image_h * aspect);
        let area = image_w * image_w / aspect;
        // Ties go to the 2×2 grid (tried first): it is the layout operators know.
        if area > best.2 * 1.05 {
            best = (columns, cell, area);
        }
    }
    (best.0, best.1)
}

/// Draws the feeds.
pub fn show(model: &ScreenModel<'_>, ui: &mut Ui, out: &mut Vec<UiCommand>) {
    let now = model.now;
    let paths = |chunk: &DisplayChunk| -> Vec<ChunkPath> {
        ArmId::ALL
            .into_iter()
            .map(|arm| ChunkPath {
                arm,
                camera_from_tool: chunk
                    .targets
                    .iter()
                    .map(|t| t.get(arm).camera_from_tool)
                    .collect(),
                age_s: now.seconds_since(chunk.observed_at).max(0.0),
            })
            .collect()
    };
    let status = &model.inference;
    let predicted: Vec<ChunkPath> = status.latest.as_ref().map(&paths).unwrap_or_default();
    let ghosts: Vec<ChunkPath> = status.ghosts.iter().flat_map(&paths).collect();
    let snapshot = model.control.as_deref();
    let executing = snapshot.and_then(|s| s.executing.map(|e| e.target));
    let tools: Option<Bimanual<Pose>> = snapshot
        .and_then(|s| s.robot.as_ref())
        .map(RobotState::measured_poses);
    let (columns, cell) = feed_grid(ui.available_size(), feed_aspect(model));
    let mut drag = egui::Vec2::ZERO;
    egui::Grid::new("feeds")
        .spacing(vec2(SPACING, SPACING))
        .show(ui, |ui| {
            for (i, (camera, feed)) in CameraId::ALL.into_iter().zip(&model.feeds).enumerate() {
                let reason = feed
                    .error
                    .as_deref()
                    .unwrap_or("waiting for the first frame");
                let mut widget = CameraFeed::new(camera, feed.image)
                    .no_signal_reason(reason)
                    .timing(feed.age_s, feed.fps)
                    .stale_after_s(model.stale_after_s)
                    .layers(model.layers)
                    .size(cell)
                    .overlay(FeedOverlay {
                        predicted: &predicted,
                        ghosts: &ghosts,
                        executing: executing.as_ref(),
                        tools: tools.as_ref(),
                    });
                if let Some(projection) = feed.projection {
                    widget = widget.projection(projection);
                }
                let response = widget.ui(ui);
                if response.dragged_by(egui::PointerButton::Secondary) {
                    drag += response.drag_delta();
                }
                if i % columns == columns - 1 {
                    ui.end_row();
                }
            }
        });
    if drag != egui::Vec2::ZERO {
        out.push(UiCommand::FeedDrag { delta_points: drag });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_large_area_keeps_the_two_by_two_grid() {
        let (columns, cell) = feed_grid(vec2(900.0, 600.0), 1.25);
        assert_eq!(columns, 2);
        assert_eq!(cell, vec2(446.0, 296.0));
    }

    #[test]
    fn a_wide_short_area_puts_the_feeds_in_a_row() {
        // 2×2 would leave images 54 points tall; a row gives them 160.
        let (columns, cell) = feed_grid(vec2(900.0, 208.0), 1.25);
        assert_eq!(columns, 4);
        assert!((cell.y - 208.0).abs() < 1e-3, "{cell:?}");
    }

    #[test]
    fn a_tall_narrow_area_stacks_them() {
        let (columns, _) = feed_grid(vec2(220.0, 1400.0), 1.25);
        assert_eq!(columns, 1);
    }
}
