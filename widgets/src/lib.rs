//! Reusable egui widgets for SRT Console. They depend on egui and `srt-core` only, do no I/O,
//! start no threads and read no clock (ages and times are passed in); colours come from
//! [`theme`].
//!
//! Every widget is a builder: `Widget::new(..).option(..).ui(ui) -> egui::Response`. Widgets
//! with buttons take a `&mut` sink for what the operator asked for and hold no authority:
//! the control loop decides. Every control carries an AccessKit label.

pub mod arm_controls;
pub mod arm_panel;
pub mod camera_feed;
pub mod deadman_indicator;
pub mod event_log;
pub mod hold_button;
pub mod latency_sparkline;
pub mod picker;
pub mod policy_card;
pub mod state_banner;
pub mod theme;

pub use arm_controls::{ArmControls, ArmRequest};
pub use arm_panel::{ArmAction, ArmPanel};
pub use camera_feed::{
    CameraFeed, ChunkPath, FeedImage, FeedLayers, FeedOverlay, FeedProjection, fit_native_aspect,
    project_to_rect,
};
pub use deadman_indicator::DeadmanIndicator;
pub use event_log::{EventLog, event_colour};
pub use hold_button::{HOLD_BUTTON_LABEL, HoldButton};
pub use latency_sparkline::LatencySparkline;
pub use picker::Picker;
pub use policy_card::{LatencyStats, PolicyCard, PolicySummary};
pub use state_banner::StateBanner;
