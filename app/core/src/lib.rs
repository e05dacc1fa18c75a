//! SRT Console core: the exact math of the Surgical Robot Transformer method and the contracts
//! the rest of the console implements.
//!
//! - [`frames`]: poses named by frames, arm and bimanual targets;
//! - [`rotation6d`]: the 6D rotation encoding and Gram–Schmidt decoding;
//! - [`representation`]: camera-centric, tool-centric and hybrid-relative actions;
//! - [`normalization`]: action statistics over encoded chunks;
//! - [`execution`]: temporal ensembling, receding horizon, servo-rate interpolation;
//! - [`safety`]: the safety gate the control loop drives every tick;
//! - [`backend`] and [`camera`]: the traits robots and cameras implement;
//! - [`time`]: timestamps and the injected clock;
//! - [`assets`]: where the project's assets are;
//! - [`toml_file`]: the load/parse/validate shape of the project's TOML files;
//! - [`thread`]: named threads that run until asked to stop;
//! - [`png_file`]: the one PNG reader and writer.
//!
//! This crate depends on no GUI, ONNX or ROS crate; a test in `tests/` enforces that.

pub mod assets;
pub mod backend;
pub mod camera;
pub mod execution;
pub mod frames;
pub mod normalization;
pub mod png_file;
pub mod representation;
pub mod rotation6d;
pub mod safety;
pub mod thread;
pub mod time;
pub mod toml_file;
