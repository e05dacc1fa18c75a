//! The safety gate of `shared/spec/safety.md`: states, the deadman heartbeat, every check a
//! target passes before it reaches the backend, fault latching and acknowledgement, and the
//! event log.
//!
//! It lives on the control loop. The UI only sends [`Request`]s and reads
//! [`GateSnapshot`]s; it holds no safety authority.

pub mod config;
pub mod events;
mod gate;

pub use config::{ConfigError, DeadmanSource, SafetyConfig, Workspace};
pub use events::{
    EventKind, FaultReason, GateState, HoldReason, PolicyInfo, Request, SafetyEvent, StepQuantity,
};
pub use gate::{DeadmanSample, GateCommand, GateSnapshot, SafetyGate, TickInput, TickOutput};

#[cfg(test)]
mod tests;
