//! The safety gate of `SAFETY.md`: states, the deadman heartbeat, every check a
//! target passes before it reaches the backend, fault latching and acknowledgement, and the
//! event log.
//!
//! It lives on the control loop. The UI only sends [`Request`]s and reads
//! [`GateSnapshot`]s; it holds no safety authority.

pub mod config;
pub mod events;
mod gate;
pub mod motion;

pub use config::{ConfigError, DeadmanSource, SafetyConfig, StepAllowance, Workspace};
pub use events::{
    EventKind, FaultReason, GateState, HoldReason, PolicyInfo, Request, SafetyEvent, StepQuantity,
};
pub use gate::{
    DeadmanSample, GateCommand, GateSnapshot, SafetyGate, TeleopGoal, TickInput, TickOutput,
};
pub use motion::{ResumeRamp, limit_step};

#[cfg(test)]
mod tests;
