//! One camera image, letterboxed at its native aspect ratio, with what the policy predicts
//! and what the robot executes drawn over it.
//!
//! Overlay inputs are in the action frame (the left endoscope camera's optical frame, metres);
//! the feed maps them into its own camera with `camera_from_action` and the camera's pinhole
//! intrinsics, then from native pixels to the on-screen image rectangle.

use egui::{
    Align2, FontId, Pos2, Rect, Response, Role, Sense, Stroke, TextureId, Ui, Vec2, WidgetInfo,
    pos2, vec2,
};
use nalgebra::Point3;
use srt_core::camera::{CameraId, PinholeIntrinsics};
use srt_core::frames::{ArmId, Bimanual, BimanualTarget, Pose};

use crate::theme;

/// Height of the header line above the image, points.
const HEADER_HEIGHT: f32 = 24.0;
/// Height of the legend line below the image, points.
const FOOTER_HEIGHT: f32 = 22.0;
/// Length of each drawn tool axis, metres.
pub const TOOL_AXIS_LENGTH_M: f64 = 0.005;

/// Which overlay layers a feed draws; each can be switched off by the operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FeedLayers {
    /// The newest predicted chunk per arm.
    pub predicted: bool,
    /// The target each arm is executing now.
    pub executing: bool,
    /// The measured tool pose as short x/y/z axes.
    pub tool_axes: bool,
    /// Older chunks, faded by age.
    pub ghosts: bool,
}

impl Default for FeedLayers {
    fn default() -> Self {
        Self {
            predicted: true,
            executing: true,
            tool_axes: true,
            ghosts: true,
        }
    }
}

/// One arm's chunk of predicted tool poses, for drawing.
#[derive(Debug, Clone, PartialEq)]
pub struct ChunkPath {
    /// The arm the chunk drives.
    pub arm: ArmId,
    /// Tool poses in the action frame, first step first.
    pub camera_from_tool: Vec<Pose>,
    /// Age of the chunk's observation, seconds (ghosts fade with it).
    pub age_s: f64,
}

/// What a feed draws over the image. Everything is in the action frame.
#[derive(Debug, Clone, Copy, Default)]
pub struct FeedOverlay<'a> {
    /// The newest chunk per arm.
    pub predicted: &'a [ChunkPath],
    /// Older chunks, drawn faded by their age.
    pub ghosts: &'a [ChunkPath],
    /// The target each arm is executing now.
    pub executing: Option<&'a BimanualTarget>,
    /// The measured tool poses.
    pub tools: Option<&'a Bimanual<Pose>>,
}

/// A camera image already uploaded to egui.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FeedImage {
    /// The texture holding the frame.
    pub texture: TextureId,
    /// The frame's native size, pixels `[width, height]`.
    pub size_px: [u32; 2],
}

/// How action-frame points reach this camera's pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeedProjection {
    /// The camera's intrinsics in native pixels.
    pub intrinsics: PinholeIntrinsics,
    /// `p_camera = camera_from_action * p_action` (this camera's pose in the action frame,
    /// inverted; the identity for the left endoscope).
    pub camera_from_action: Pose,
}

/// Projects a point in the action frame onto the screen rectangle `image_rect` that shows
/// the camera's full native image, or `None` if it lies behind the camera (or does not
/// project to a finite position).
pub fn project_to_rect(
    projection: &FeedProjection,
    point_in_action: &Point3<f64>,
    image_rect: Rect,
) -> Option<Pos2> {
    let k = &projection.intrinsics;
    let point_in_camera = projection.camera_from_action * point_in_action;
    let px = k.project(&point_in_camera)?;
    let sx = f64::from(image_rect.width()) / f64::from(k.width_px.max(1));
    let sy = f64::from(image_rect.height()) / f64::from(k.height_px.max(1));
    let x = f64::from(image_rect.min.x) + px.x * sx;
    let y = f64::from(image_rect.min.y) + px.y * sy;
    (x.is_finite() && y.is_finite()).then(|| pos2(x as f32, y as f32))
}

/// The largest rectangle of aspect `width_px : height_px` centred in `available`
/// (letterboxed or pillarboxed).
pub fn fit_native_aspect(available: Rect, width_px: u32, height_px: u32) -> Rect {
    if width_px == 0 || height_px == 0 || available.width() <= 0.0 || available.height() <= 0.0 {
        return Rect::from_center_size(available.center(), Vec2::ZERO);
    }
    let aspect = width_px as f32 / height_px as f32;
    let mut size = vec2(available.width(), available.width() / aspect);
    if size.y > available.height() {
        size = vec2(available.height() * aspect, available.height());
    }
    Rect::from_center_size(available.center(), size)
}

/// The camera feed widget. See the module docs.
#[must_use = "call .ui(ui) to draw the feed"]
pub struct CameraFeed<'a> {
    camera: CameraId,
    image: Option<FeedImage>,
    no_signal_reason: &'a str,
    age_s: Option<f64>,
    fps: f64,
    stale_after_s: f64,
    projection: Option<FeedProjection>,
    overlay: FeedOverlay<'a>,
    layers: FeedLayers,
    size: Option<Vec2>,
}

impl<'a> CameraFeed<'a> {
    /// A feed for `camera` showing `image`, or a "no signal" placeholder if `None`.
    pub fn new(camera: CameraId, image: Option<FeedImage>) -> Self {
        Self {
            camera,
            image,
            no_signal_reason: "no frame received",
            age_s: None,
            fps: 0.0,
            stale_after_s: 0.1,
            projection: None,
            overlay: FeedOverlay::default(),
            layers: FeedLayers::default(),
            size: None,
        }
    }

    /// Why there is no image (shown in the placeholder).
    pub fn no_signal_reason(mut self, reason: &'a str) -> Self {
        self.no_signal_reason = reason;
        self
    }

    /// The newest frame's age (`None`: never received) and the measured frame rate.
    pub fn timing(mut self, age_s: Option<f64>, fps: f64) -> Self {
        self.age_s = age_s;
        self.fps = fps;
        self
    }

    /// Frames older than this are flagged stale (warning colour), seconds.
    pub fn stale_after_s(mut self, stale_after_s: f64) -> Self {
        self.stale_after_s = stale_after_s;
        self
    }

    /// The camera geometry; without it no overlay is drawn.
    pub fn projection(mut self, projection: FeedProjection) -> Self {
        self.projection = Some(projection);
        self
    }

    /// What to draw over the image.
    pub fn overlay(mut self, overlay: FeedOverlay<'a>) -> Self {
        self.overlay = overlay;
        self
    }

    /// Which overlay layers to draw.
    pub fn layers(mut self, layers: FeedLayers) -> Self {
        self.layers = layers;
        self
    }

    /// The widget's size, points (default: all the space available).
    pub fn size(mut self, size: Vec2) -> Self {
        self.size = Some(size);
        self
    }

    /// The AccessKit label of a feed for `camera`, e.g. "Feed endoscope left".
    pub fn accessible_label(camera: CameraId) -> String {
        format!("Feed {}", camera.label().to_lowercase())
    }

    fn is_stale(&self) -> bool {
        self.age_s.is_none_or(|a| !(a <= self.stale_after_s))
    }

    /// Draws the feed.
    pub fn ui(self, ui: &mut Ui) -> Response {
        let size = self.size.unwrap_or_else(|| ui.available_size());
        let (rect, response) = ui.allocate_exact_size(size, Sense::drag());
        let label = Self::accessible_label(self.camera);
        response.widget_info(|| WidgetInfo::labeled(Role::Image, true, &label));
        if !ui.is_rect_visible(rect) {
            return response;
        }
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 4.0, theme::BG_DEEP);

        let header = Rect::from_min_size(rect.min, vec2(rect.width(), HEADER_HEIGHT));
        let with_legend = self.projection.is_some() && self.image.is_some();
        let footer_height = if with_legend { FOOTER_HEIGHT } else { 0.0 };
        let body = Rect::from_min_max(
            pos2(rect.min.x, header.max.y),
            pos2(rect.max.x, rect.max.y - footer_height),
        )
        .shrink(2.0);
        self.paint_header(ui, header);
        if with_legend {
            let footer = Rect::from_min_max(pos2(rect.min.x, rect.max.y - FOOTER_HEIGHT), rect.max);
            paint_legend(&ui.painter_at(footer), footer, self.layers);
        }

        match self.image {
            Some(image) => {
                let image_rect = fit_native_aspect(body, image.size_px[0], image.size_px[1]);
                painter.image(
                    image.texture,
                    image_rect,
                    Rect::from_min_max(pos2(0.0, 0.0), pos2(1.0, 1.0)),
                    theme::IMAGE_TINT,
                );
                if let Some(projection) = &self.projection {
                    let overlay_painter = ui.painter_at(image_rect);
                    self.paint_overlay(&overlay_painter, projection, image_rect);
                }
                if self.is_stale() {
                    painter.rect_stroke(
                        image_rect,
                        0.0,
                        Stroke::new(2.0, theme::WARNING),
                        egui::StrokeKind::Inside,
                    );
                }
            }
            None => {
                painter.rect_filled(body, 2.0, theme::BG_PANEL);
                painter.text(
                    body.center() - vec2(0.0, 10.0),
                    Align2::CENTER_CENTER,
                    "NO SIGNAL",
                    FontId::proportional(18.0),
                    theme::TEXT_DIM,
                );
                // Wrapped to the feed's width (a narrow feed still shows all of the reason, a
                // few lines at most).
                let mut job = egui::text::LayoutJob::simple(
                    self.no_signal_reason.to_owned(),
                    FontId::proportional(13.0),
                    theme::TEXT_DIM,
                    (body.width() - 12.0).max(20.0),
                );
                job.halign = egui::Align::Center;
                job.wrap.max_rows = 4;
                let reason = painter.layout_job(job);
                painter.galley(
                    pos2(body.center().x, body.center().y + 6.0),
                    reason,
                    theme::TEXT_DIM,
                );
            }
        }
        response
    }

    fn paint_header(&self, ui: &Ui, header: Rect) {
        let painter = ui.painter_at(header);
        painter.rect_filled(
            header,
            egui::CornerRadius {
                nw: 4,
                ne: 4,
                sw: 0,
                se: 0,
            },
            theme::BG_RAISED,
        );
        let mid_y = header.center().y;
        let stale = self.is_stale();
        let colour = if stale {
            theme::WARNING
        } else {
            theme::TEXT_DIM
        };
        // Longest first; a narrow feed gets the shortest that fits beside the camera's
        // name, and "STALE" is never dropped.
        let timings: Vec<String> = match self.age_s {
            Some(age_s) if stale => vec![
                format!("STALE  {:.0} ms old", age_s * 1e3),
                format!("STALE {:.0} ms", age_s * 1e3),
                "STALE".to_owned(),
            ],
            Some(age_s) => vec![
                format!("frame {:.0} ms old  ·  {:.1} fps", age_s * 1e3, self.fps),
                format!("{:.0} ms · {:.0} fps", age_s * 1e3, self.fps),
                format!("{:.0} ms", age_s * 1e3),
            ],
            // "NO SIGNAL" fills the feed: a narrow header may drop this for the name.
            None => vec!["no frame".to_owned(), String::new()],
        };
        let inner_width = header.width() - 20.0;
        let gap = 8.0;
        let name_font = FontId::proportional(14.0);
        let layout_name = |name: &str| {
            painter.layout_no_wrap(name.to_owned(), name_font.clone(), theme::TEXT_STRONG)
        };
        let layout_timing = |text: &str| {
            painter.layout_no_wrap(text.to_owned(), FontId::proportional(13.0), colour)
        };
        // The camera's full name with the longest timing that fits; else its short name
        // (still telling the four apart) with the longest that fits; else the short name
        // elided beside the shortest timing.
        let mut chosen = None;
        'names: for name in [self.camera.label(), self.camera.short_label()] {
            let label = layout_name(name);
            for text in &timings {
                let timing = layout_timing(text);
                if label.size().x + gap + timing.size().x <= inner_width {
                    chosen = Some((label, timing));
                    break 'names;
                }
            }
        }
        let (label, timing) = chosen.unwrap_or_else(|| {
            let shortest = timings.last().map_or("", String::as_str);
            let timing = layout_timing(shortest);
            let room = (inner_width - gap - timing.size().x).max(0.0);
            let mut job = egui::text::LayoutJob::simple_singleline(
                self.camera.short_label().to_owned(),
                name_font.clone(),
                theme::TEXT_STRONG,
            );
            job.wrap = egui::text::TextWrapping::truncate_at_width(room);
            (painter.layout_job(job), timing)
        });
        painter.galley(
            pos2(header.min.x + 10.0, mid_y - label.size().y / 2.0),
            label,
            theme::TEXT_STRONG,
        );
        painter.galley(
            pos2(
                header.max.x - 10.0 - timing.size().x,
                mid_y - timing.size().y / 2.0,
            ),
            timing,
            colour,
        );
    }

    fn paint_overlay(&self, painter: &egui::Painter, projection: &FeedProjection, rect: Rect) {
        let to_screen = |p: &Point3<f64>| project_to_rect(projection, p, rect);
        if self.layers.ghosts {
            for chunk in self.overlay.ghosts {
                let alpha = theme::ghost_alpha(chunk.age_s);
                if alpha > 0.0 {
                    paint_chunk(painter, chunk, &to_screen, alpha, false);
                }
            }
        }
        if self.layers.predicted {
            for chunk in self.overlay.predicted {
                paint_chunk(painter, chunk, &to_screen, 1.0, true);
            }
        }
        if self.layers.executing
            && let Some(targets) = self.overlay.executing
        {
            for (arm, target) in targets.iter() {
                let origin = Point3::from(target.camera_from_tool.translation.vector);
                if let Some(centre) = to_screen(&origin) {
                    paint_target_marker(painter, centre, theme::arm_colour(arm, 0.0));
                }
            }
        }
        if self.layers.tool_axes
            && let Some(tools) = self.overlay.tools
        {
            for (arm, camera_from_tool) in tools.iter() {
                paint_tool_axes(painter, arm, camera_from_tool, &to_screen);
            }
        }
    }
}

/// Draws one chunk as a polyline coloured along its horizon; `None` points break the line.
fn paint_chunk(
    painter: &egui::Painter,
    chunk: &ChunkPath,
    to_screen: &impl Fn(&Point3<f64>) -> Option<Pos2>,
    opacity: f32,
    dots: bool,
) {
    let n = chunk.camera_from_tool.len();
    let t_of = |i: usize| {
        if n > 1 {
            i as f32 / (n - 1) as f32
        } else {
            0.0
        }
    };
    let points: Vec<Option<Pos2>> = chunk
        .camera_from_tool
        .iter()
        .map(|pose| to_screen(&Point3::from(pose.translation.vector)))
        .collect();
    let width = if dots { 2.5 } else { 2.0 };
    // Halo first, so the coloured line stays legible on bright tissue.
    if opacity >= 1.0 {
        for pair in points.windows(2) {
            if let [Some(a), Some(b)] = pair {
                painter.line_segment([*a, *b], Stroke::new(width + 2.5, theme::OVERLAY_HALO));
            }
        }
    }
    for (i, pair) in points.windows(2).enumerate() {
        if let [Some(a), Some(b)] = pair {
            let colour = theme::arm_colour(chunk.arm, 0.5 * (t_of(i) + t_of(i + 1)));
            painter.line_segment([*a, *b], Stroke::new(width, theme::faded(colour, opacity)));
        }
    }
    if dots {
        for (i, p) in points.iter().enumerate() {
            if let Some(p) = p {
                let radius = if i == 0 { 4.0 } else { 2.5 };
                painter.circle_filled(*p, radius + 1.0, theme::OVERLAY_HALO);
                painter.circle_filled(*p, radius, theme::arm_colour(chunk.arm, t_of(i)));
            }
        }
    }
}

/// A ring with a crosshair: where the arm is being sent now.
fn paint_target_marker(painter: &egui::Painter, centre: Pos2, colour: egui::Color32) {
    let r = 8.0;
    painter.circle_stroke(centre, r, Stroke::new(4.0, theme::OVERLAY_HALO));
    painter.circle_stroke(centre, r, Stroke::new(2.0, colour));
    for dir in [vec2(1.0, 0.0), vec2(0.0, 1.0)] {
        for sign in [-1.0, 1.0] {
            let a = centre + dir * sign * (r - 3.0);
            let b = centre + dir * sign * (r + 5.0);
            painter.line_segment([a, b], Stroke::new(3.5, theme::OVERLAY_HALO));
            painter.line_segment([a, b], Stroke::new(1.5, colour));
        }
    }
}

/// The tool frame's x, y and z axes, [`TOOL_AXIS_LENGTH_M`] long, on a dot of the arm's colour.
fn paint_tool_axes(
    painter: &egui::Painter,
    arm: ArmId,
    camera_from_tool: &Pose,
    to_screen: &impl Fn(&Point3<f64>) -> Option<Pos2>,
) {
    let Some(origin) = to_screen(&(camera_from_tool * Point3::origin())) else {
        return;
    };
    let l = TOOL_AXIS_LENGTH_M;
    let axes = [
        (Point3::new(l, 0.0, 0.0), theme::AXIS_X),
        (Point3::new(0.0, l, 0.0), theme::AXIS_Y),
        (Point3::new(0.0, 0.0, l), theme::AXIS_Z),
    ];
    for (tip, colour) in axes {
        if let Some(end) = to_screen(&(camera_from_tool * tip)) {
            painter.line_segment([origin, end], Stroke::new(4.5, theme::OVERLAY_HALO));
            painter.line_segment([origin, end], Stroke::new(2.5, colour));
        }
    }
    painter.circle_filled(origin, 4.0, theme::OVERLAY_HALO);
    painter.circle_filled(origin, 3.0, theme::arm_base_colour(arm));
}

/// The legend under the image: which colour is which arm, and what each mark means. Items
/// that do not fit are left out rather than overlapped.
fn paint_legend(painter: &egui::Painter, footer: Rect, layers: FeedLayers) {
    let font = FontId::proportional(12.0);
    let y = footer.center().y;
    let mut x = footer.min.x + 10.0;
    let gap = 16.0;
    let text = |x: &mut f32, s: &str, colour: egui::Color32| -> bool {
        let galley = painter.layout_no_wrap(s.to_owned(), font.clone(), colour);
        if *x + galley.size().x > footer.max.x - 8.0 {
            return false;
        }
        painter.galley(pos2(*x, y - galley.size().y / 2.0), galley.clone(), colour);
        *x += galley.size().x;
        true
    };
    let swatch_w = 22.0;
    let fits = |x: f32| x + swatch_w + 60.0 < footer.max.x;
    let swatch = |x: &mut f32, arm: Option<ArmId>, opacity: f32| {
        let steps = 6;
        for i in 0..steps {
            let t0 = i as f32 / steps as f32;
            let t1 = (i + 1) as f32 / steps as f32;
            let colour = match arm {
                Some(arm) => theme::arm_colour(arm, 0.5 * (t0 + t1)),
                None => theme::TEXT,
            };
            painter.line_segment(
                [pos2(*x + swatch_w * t0, y), pos2(*x + swatch_w * t1, y)],
                Stroke::new(3.0, theme::faded(colour, opacity)),
            );
        }
        *x += swatch_w + 5.0;
    };
    if layers.predicted {
        for arm in ArmId::ALL {
            if !fits(x) {
                return;
            }
            swatch(&mut x, Some(arm), 1.0);
            if !text(&mut x, arm.dvrk_name(), theme::TEXT) {
                return;
            }
            x += gap;
        }
        if !text(&mut x, "chunk, first to last step", theme::TEXT_DIM) {
            return;
        }
        x += gap + 4.0;
    }
    if layers.executing && fits(x) {
        painter.circle_stroke(pos2(x + 6.0, y), 5.0, Stroke::new(1.5, theme::TEXT));
        x += 17.0;
        if !text(&mut x, "executing", theme::TEXT_DIM) {
            return;
        }
        x += gap;
    }
    if layers.tool_axes && fits(x) {
        for (i, colour) in [theme::AXIS_X, theme::AXIS_Y, theme::AXIS_Z]
            .into_iter()
            .enumerate()
        {
            let x0 = x + i as f32 * 7.0;
            painter.line_segment(
                [pos2(x0, y + 5.0), pos2(x0 + 4.0, y - 5.0)],
                Stroke::new(2.0, colour),
            );
        }
        x += 26.0;
        if !text(&mut x, "tool x y z", theme::TEXT_DIM) {
            return;
        }
        x += gap;
    }
    if layers.ghosts && fits(x) {
        swatch(&mut x, None, theme::GHOST_ALPHA);
        text(&mut x, "older chunks", theme::TEXT_DIM);
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::float_cmp)]

    use super::*;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

    fn intrinsics() -> PinholeIntrinsics {
        PinholeIntrinsics {
            fx_px: 800.0,
            fy_px: 800.0,
            cx_px: 320.0,
            cy_px: 240.0,
            width_px: 640,
            height_px: 480,
        }
    }

    fn identity_projection() -> FeedProjection {
        FeedProjection {
            intrinsics: intrinsics(),
            camera_from_action: Pose::identity(),
        }
    }

    #[test]
    fn a_point_on_the_optical_axis_lands_on_the_scaled_principal_point() {
        let rect = Rect::from_min_size(pos2(100.0, 50.0), vec2(320.0, 240.0));
        let p =
            project_to_rect(&identity_projection(), &Point3::new(0.0, 0.0, 0.08), rect).unwrap();
        // Principal point (320, 240) of 640×480 at half scale, offset by the rect's corner.
        assert!((p.x - 260.0).abs() < 1e-4, "{p:?}");
        assert!((p.y - 170.0).abs() < 1e-4, "{p:?}");
    }

    #[test]
    fn off_axis_points_scale_with_the_displayed_size() {
        let rect = Rect::from_min_size(pos2(0.0, 0.0), vec2(1280.0, 960.0));
        // x = 0.01 m at z = 0.1 m: 80 px right of the principal point natively, 160 at 2×.
        let p = project_to_rect(
            &identity_projection(),
            &Point3::new(0.01, -0.005, 0.1),
            rect,
        )
        .unwrap();
        assert!((p.x - (640.0 + 160.0)).abs() < 1e-3, "{p:?}");
        assert!((p.y - (480.0 - 80.0)).abs() < 1e-3, "{p:?}");
    }

    #[test]
    fn points_behind_the_camera_are_dropped() {
        let rect = Rect::from_min_size(Pos2::ZERO, vec2(640.0, 480.0));
        let proj = identity_projection();
        assert!(project_to_rect(&proj, &Point3::new(0.0, 0.0, -0.05), rect).is_none());
        assert!(project_to_rect(&proj, &Point3::new(0.01, 0.0, 0.0), rect).is_none());
        assert!(project_to_rect(&proj, &Point3::new(f64::NAN, 0.0, 0.1), rect).is_none());
    }

    #[test]
    fn camera_from_action_moves_points_into_this_camera() {
        // A camera 5 mm to the right of the action frame's origin (a stereo baseline): a
        // point straight ahead of the action frame appears left of this camera's centre.
        let action_from_camera = Isometry3::from_parts(
            Translation3::new(0.005, 0.0, 0.0),
            UnitQuaternion::identity(),
        );
        let proj = FeedProjection {
            intrinsics: intrinsics(),
            camera_from_action: action_from_camera.inverse(),
        };
        let rect = Rect::from_min_size(Pos2::ZERO, vec2(640.0, 480.0));
        let p = project_to_rect(&proj, &Point3::new(0.0, 0.0, 0.1), rect).unwrap();
        assert!((p.x - (320.0 - 40.0)).abs() < 1e-3, "{p:?}");
        // Turned half a turn about y, the point is behind this camera.
        let turned = FeedProjection {
            intrinsics: intrinsics(),
            camera_from_action: Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI),
            ),
        };
        assert!(project_to_rect(&turned, &Point3::new(0.0, 0.0, 0.1), rect).is_none());
    }

    #[test]
    fn images_keep_their_native_aspect() {
        let wide = Rect::from_min_size(Pos2::ZERO, vec2(800.0, 300.0));
        let r = fit_native_aspect(wide, 640, 480);
        assert!((r.width() / r.height() - 4.0 / 3.0).abs() < 1e-4);
        assert_eq!(r.height(), 300.0);
        assert_eq!(r.center(), wide.center());
        let tall = Rect::from_min_size(Pos2::ZERO, vec2(300.0, 800.0));
        let r = fit_native_aspect(tall, 640, 480);
        assert_eq!(r.width(), 300.0);
        assert!((r.height() - 225.0).abs() < 1e-4);
        assert_eq!(fit_native_aspect(tall, 0, 480).size(), Vec2::ZERO);
    }
}
