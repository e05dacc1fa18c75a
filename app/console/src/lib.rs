//! SRT Console: the operator console for supervised surgical autonomy on the dVRK.
//!
//! The binary (`srt-console`) is a thin shell over this library, so that the end-to-end and
//! UI tests drive the same code. Threads, each named, and what joins them:
//!
//! - [`control`]: the control loop (`srt-control`), the only authority over motion;
//! - [`cameras`]: the camera thread (`srt-cameras`);
//! - [`inference`]: the policy thread (`srt-inference`);
//! - [`session_log`]: the session log writer (`srt-session-log`);
//! - [`pipeline`]: one task's backend, cameras, control loop and inference, wired;
//! - [`gui`]: the operator's screen, which renders snapshots and sends requests.

pub mod bus;
pub mod cameras;
pub mod config;
pub mod control;
pub mod gamepad;
pub mod gui;
pub mod inference;
pub mod pipeline;
pub mod session_log;
pub mod teleop;
