//! The console's colours, in one place.
//!
//! Every widget takes its colours from here so that the whole console reads as one calm,
//! dark, clinical tool and a state or an arm always has the same colour wherever it appears.
//! No other file constructs a colour from numbers.

use egui::{Color32, FontFamily, FontId, Stroke, TextStyle, Theme, Visuals};
use srt_core::backend::OperatingState;
use srt_core::frames::ArmId;
use srt_core::safety::GateState;

/// The deepest background: image letterbox bars, the event log, text fields.
pub const BG_DEEP: Color32 = Color32::from_rgb(12, 14, 17);
/// Panel and window background.
pub const BG_PANEL: Color32 = Color32::from_rgb(23, 26, 30);
/// A raised surface inside a panel (cards, pills at rest).
pub const BG_RAISED: Color32 = Color32::from_rgb(32, 36, 42);
/// An interactive control at rest.
pub const BG_WIDGET: Color32 = Color32::from_rgb(44, 49, 57);
/// An interactive control under the pointer.
pub const BG_HOVER: Color32 = Color32::from_rgb(56, 63, 73);
/// An interactive control being pressed.
pub const BG_ACTIVE: Color32 = Color32::from_rgb(68, 77, 89);
/// Thin separators and outlines.
pub const OUTLINE: Color32 = Color32::from_rgb(60, 66, 75);

/// Body text.
pub const TEXT: Color32 = Color32::from_rgb(214, 219, 225);
/// Headings and values that matter most.
pub const TEXT_STRONG: Color32 = Color32::from_rgb(244, 246, 248);
/// Captions, units and secondary information.
pub const TEXT_DIM: Color32 = Color32::from_rgb(140, 149, 160);
/// Text drawn on a light or saturated fill (the amber Armed banner, a lit pill).
pub const TEXT_ON_LIGHT: Color32 = Color32::from_rgb(20, 22, 26);
/// Text drawn on a dark saturated fill (green, blue, red banners).
pub const TEXT_ON_DARK: Color32 = Color32::from_rgb(248, 249, 250);

/// Something needs attention but nothing is wrong yet: stale frames, warnings, limit hits.
pub const WARNING: Color32 = Color32::from_rgb(232, 172, 64);
/// Something is wrong: errors, rejected bundles, faults in text.
pub const ERROR: Color32 = Color32::from_rgb(235, 96, 86);
/// Something is as it should be: homed, enabled, held.
pub const OK: Color32 = Color32::from_rgb(96, 190, 128);
/// Holds in the log and in text (the Holding blue, lightened for text on dark).
pub const INFO: Color32 = Color32::from_rgb(110, 160, 230);

/// The emergency stop's fill: a deeper red than the Fault banner so it never reads as a state.
pub const STOP_FILL: Color32 = Color32::from_rgb(168, 28, 28);

/// The tool's x axis (reddish), y axis (greenish) and z axis (bluish), as in every 3D tool.
pub const AXIS_X: Color32 = Color32::from_rgb(236, 84, 84);
/// The tool's y axis.
pub const AXIS_Y: Color32 = Color32::from_rgb(96, 210, 110);
/// The tool's z axis.
pub const AXIS_Z: Color32 = Color32::from_rgb(86, 146, 246);

/// A dark halo drawn under overlays so they stay readable on any image.
pub const OVERLAY_HALO: Color32 = Color32::from_black_alpha(150);
/// The translucent strip behind text drawn over an image.
pub const OVERLAY_STRIP: Color32 = Color32::from_black_alpha(170);

/// Opacity of the youngest ghost chunk; older ghosts fade further (see [`ghost_alpha`]).
pub const GHOST_ALPHA: f32 = 0.55;
/// Age at which a ghost chunk has faded out completely, seconds.
pub const GHOST_FADE_S: f64 = 2.0;

/// State colours, in the order of [`GateState`].
const DISCONNECTED: Color32 = Color32::from_rgb(52, 56, 62);
const IDLE: Color32 = Color32::from_rgb(98, 106, 117);
const ARMED: Color32 = Color32::from_rgb(222, 156, 44);
const RUNNING: Color32 = Color32::from_rgb(36, 140, 82);
const HOLDING: Color32 = Color32::from_rgb(44, 104, 186);
/// The operator moves an arm by hand: teal, apart from a policy's green.
const TELEOP: Color32 = Color32::from_rgb(24, 128, 140);
const FAULT: Color32 = Color32::from_rgb(190, 44, 40);

/// PSM1's warm family along a chunk: yellow, orange, red.
const PSM1_STOPS: [Color32; 3] = [
    Color32::from_rgb(252, 220, 80),
    Color32::from_rgb(246, 144, 44),
    Color32::from_rgb(226, 62, 52),
];
/// PSM2's cool family along a chunk: cyan, blue, violet.
const PSM2_STOPS: [Color32; 3] = [
    Color32::from_rgb(80, 226, 236),
    Color32::from_rgb(66, 136, 244),
    Color32::from_rgb(156, 96, 236),
];

/// The fill that stands for a gate state, wherever the state is shown.
pub const fn state_colour(state: GateState) -> Color32 {
    match state {
        GateState::Disconnected => DISCONNECTED,
        GateState::Idle => IDLE,
        GateState::Armed => ARMED,
        GateState::Running => RUNNING,
        GateState::Holding => HOLDING,
        GateState::Fault => FAULT,
        GateState::Teleop => TELEOP,
    }
}

/// The text colour that reads on [`state_colour`] (dark on amber, light elsewhere).
pub const fn state_text_colour(state: GateState) -> Color32 {
    match state {
        GateState::Armed => TEXT_ON_LIGHT,
        _ => TEXT_ON_DARK,
    }
}

/// The text colour of an arm's CRTK operating state: enabled reads as fine, paused as
/// attention, fault as error, disabled as inactive.
pub const fn operating_state_colour(state: OperatingState) -> Color32 {
    match state {
        OperatingState::Disabled => TEXT_DIM,
        OperatingState::Enabled => OK,
        OperatingState::Paused => WARNING,
        OperatingState::Fault => ERROR,
    }
}

/// An arm's colour at position `t` along a chunk's horizon (`0` = first step, `1` = last):
/// PSM1 runs yellow → orange → red, PSM2 cyan → blue → violet, so the two arms never share
/// a hue and the direction of travel is visible.
pub fn arm_colour(arm: ArmId, t: f32) -> Color32 {
    let stops = match arm {
        ArmId::Psm1 => &PSM1_STOPS,
        ArmId::Psm2 => &PSM2_STOPS,
    };
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let scaled = t * 2.0;
    // `scaled` is in [0, 2], so the index is 0 or 1.
    let i = if scaled >= 1.0 { 1 } else { 0 };
    lerp(stops[i], stops[i + 1], scaled - i as f32)
}

/// The arm's representative colour (the middle of its family), for names and legends.
pub fn arm_base_colour(arm: ArmId) -> Color32 {
    arm_colour(arm, 0.5)
}

/// Opacity of a ghost chunk `age_s` old: [`GHOST_ALPHA`] when fresh, fading linearly to zero
/// at [`GHOST_FADE_S`].
pub fn ghost_alpha(age_s: f64) -> f32 {
    if !age_s.is_finite() {
        return 0.0;
    }
    let remaining = (1.0 - age_s.max(0.0) / GHOST_FADE_S).clamp(0.0, 1.0);
    GHOST_ALPHA * remaining as f32
}

/// `colour` at `opacity` (0 transparent, 1 unchanged), premultiplied as egui expects.
pub fn faded(colour: Color32, opacity: f32) -> Color32 {
    colour.gamma_multiply(opacity.clamp(0.0, 1.0))
}

/// A fully transparent colour, for fills that must not show.
pub const TRANSPARENT: Color32 = Color32::TRANSPARENT;
/// The tint that draws a camera image unchanged.
pub const IMAGE_TINT: Color32 = Color32::WHITE;

fn lerp(a: Color32, b: Color32, t: f32) -> Color32 {
    let mix = |x: u8, y: u8| -> u8 {
        let v = f32::from(x) + (f32::from(y) - f32::from(x)) * t;
        v.round().clamp(0.0, 255.0) as u8
    };
    Color32::from_rgb(mix(a.r(), b.r()), mix(a.g(), b.g()), mix(a.b(), b.b()))
}

/// Sets the console's dark visuals, text sizes and spacing on `ctx`. Call once at start-up
/// (and in tests, before the first frame).
pub fn apply(ctx: &egui::Context) {
    ctx.set_theme(Theme::Dark);
    ctx.style_mut_of(Theme::Dark, |style| {
        style.visuals = visuals();
        style.text_styles = [
            (
                TextStyle::Small,
                FontId::new(11.5, FontFamily::Proportional),
            ),
            (TextStyle::Body, FontId::new(14.0, FontFamily::Proportional)),
            (
                TextStyle::Button,
                FontId::new(14.0, FontFamily::Proportional),
            ),
            (
                TextStyle::Heading,
                FontId::new(20.0, FontFamily::Proportional),
            ),
            (
                TextStyle::Monospace,
                FontId::new(13.0, FontFamily::Monospace),
            ),
        ]
        .into();
        style.spacing.item_spacing = egui::vec2(8.0, 6.0);
        style.spacing.button_padding = egui::vec2(10.0, 5.0);
        style.spacing.interact_size = egui::vec2(40.0, 26.0);
        style.spacing.combo_width = 220.0;
    });
}

/// The console's [`Visuals`]: egui's dark theme with the palette above.
pub fn visuals() -> Visuals {
    let mut v = Visuals::dark();
    v.override_text_color = None;
    v.panel_fill = BG_PANEL;
    v.window_fill = BG_PANEL;
    v.window_stroke = Stroke::new(1.0, OUTLINE);
    v.extreme_bg_color = BG_DEEP;
    v.faint_bg_color = BG_RAISED;
    v.code_bg_color = BG_RAISED;
    v.warn_fg_color = WARNING;
    v.error_fg_color = ERROR;
    v.hyperlink_color = INFO;
    v.selection.bg_fill = HOLDING;
    v.selection.stroke = Stroke::new(1.0, TEXT_STRONG);

    // Fill, outline and text of each interaction state.
    let style = |w: &mut egui::style::WidgetVisuals, fill, outline: Stroke, text: Stroke| {
        w.bg_fill = fill;
        w.weak_bg_fill = fill;
        w.bg_stroke = outline;
        w.fg_stroke = text;
    };
    let w = &mut v.widgets;
    style(
        &mut w.noninteractive,
        BG_PANEL,
        Stroke::new(1.0, OUTLINE),
        Stroke::new(1.0, TEXT),
    );
    style(
        &mut w.inactive,
        BG_WIDGET,
        Stroke::new(1.0, OUTLINE),
        Stroke::new(1.0, TEXT),
    );
    style(
        &mut w.hovered,
        BG_HOVER,
        Stroke::new(1.0, TEXT_DIM),
        Stroke::new(1.5, TEXT_STRONG),
    );
    style(
        &mut w.active,
        BG_ACTIVE,
        Stroke::new(1.0, TEXT),
        Stroke::new(2.0, TEXT_STRONG),
    );
    style(
        &mut w.open,
        BG_WIDGET,
        Stroke::new(1.0, TEXT_DIM),
        Stroke::new(1.0, TEXT_STRONG),
    );
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arm_families_span_their_stops_and_never_meet() {
        assert_eq!(arm_colour(ArmId::Psm1, 0.0), PSM1_STOPS[0]);
        assert_eq!(arm_colour(ArmId::Psm1, 0.5), PSM1_STOPS[1]);
        assert_eq!(arm_colour(ArmId::Psm1, 1.0), PSM1_STOPS[2]);
        assert_eq!(arm_colour(ArmId::Psm2, 1.0), PSM2_STOPS[2]);
        assert_eq!(arm_colour(ArmId::Psm2, f32::NAN), PSM2_STOPS[0]);
        for i in 0..=10 {
            let t = i as f32 / 10.0;
            let warm = arm_colour(ArmId::Psm1, t);
            let cool = arm_colour(ArmId::Psm2, t);
            // Warm colours are red-dominant, cool ones blue-dominant, all along the horizon.
            assert!(warm.r() > warm.b(), "{t}: {warm:?}");
            assert!(cool.b() > cool.r(), "{t}: {cool:?}");
        }
    }

    #[test]
    fn ghosts_fade_with_age() {
        assert!((ghost_alpha(0.0) - GHOST_ALPHA).abs() < 1e-6);
        assert!(ghost_alpha(1.0) < ghost_alpha(0.5));
        assert!(ghost_alpha(GHOST_FADE_S).abs() < 1e-6);
        assert!(ghost_alpha(f64::NAN).abs() < 1e-6);
    }

    #[test]
    fn every_state_has_its_own_colour() {
        let states = GateState::ALL;
        for (i, a) in states.iter().enumerate() {
            for b in &states[i + 1..] {
                assert_ne!(state_colour(*a), state_colour(*b));
            }
        }
    }
}
