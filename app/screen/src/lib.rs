//! SRT Console's screen: the egui console over the runtime. It renders snapshots of the
//! control loop, the cameras and inference, and sends requests; it holds no safety
//! authority and knows no particular backend.
//!
//! Each frame [`ConsoleApp`] builds a [`ScreenModel`] (plain data) from the pipeline; the
//! [`views`] draw it and return [`UiCommand`]s, which [`ConsoleApp::apply`] acts on in one
//! place. The views never touch the pipeline, so the whole screen renders from a model
//! built by hand (the snapshot tests do).

mod app;
pub mod command;
pub mod model;
pub mod views;

pub use app::{ConsoleApp, FrameTimes};
pub use command::UiCommand;
pub use model::{FeedModel, PolicyEntry, PolicyEntrySource, ScreenModel, ViewState};
