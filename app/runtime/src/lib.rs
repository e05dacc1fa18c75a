//! SRT Console's runtime: everything between the robot and the screen, with no GUI and no
//! particular backend. The backend and its cameras come from a [`factory`] the binary
//! registers; the screen reads snapshots and sends [`messages`]. Threads, each named:
//!
//! - [`control`]: the control loop (`srt-control`), the only authority over motion;
//! - [`cameras`]: the camera thread (`srt-cameras`);
//! - [`inference`]: the policy thread (`srt-inference`, loading on `srt-policy-load`), over
//!   any [`policy::Policy`];
//! - [`session_log`]: the session log writer (`srt-session-log`);
//! - [`record`]: the control record's writer (`srt-control-record`), replayed by [`replay`];
//! - [`tap`]: where recorders subscribe to states, commands and frames;
//! - [`gamepad`]: the gamepad (`srt-gamepad`), a deadman source and teleoperation input;
//! - [`pipeline`]: one task's backend, cameras, control loop and inference, wired;
//! - [`headless`]: the console without a window.

pub mod bus;
pub mod cameras;
pub mod config;
pub mod control;
pub mod factory;
pub mod gamepad;
pub mod headless;
pub mod inference;
pub mod messages;
pub mod pipeline;
pub mod policy;
pub mod record;
pub mod replay;
pub mod session_log;
pub mod tap;
pub mod teleop;
