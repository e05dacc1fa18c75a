//! SRT Console's screen: the egui console over the runtime. It renders snapshots of the
//! control loop, the cameras and inference, and sends requests; it holds no safety
//! authority and knows no particular backend.

mod app;

pub use app::{ConsoleApp, FrameTimes, PolicyEntry, PolicyEntrySource};
