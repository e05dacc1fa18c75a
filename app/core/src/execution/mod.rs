//! Chunk execution: from decoded chunks of absolute targets to one target per servo tick.
//!
//! A policy predicts `C` targets at its own step rate (e.g. 10–30 Hz) against the pose measured
//! when its frames were captured; the robot is commanded at the control rate (100 Hz by
//! default). [`ChunkExecutor`] bridges the two, either by ACT temporal ensembling or by a
//! receding horizon, and interpolates between policy steps (linear position and jaw, slerp
//! rotation). Time always comes from the caller, never from a clock of its own.

pub mod ensemble;
mod executor;

pub use executor::{
    ChunkExecutor, ExecutedTarget, ExecutionError, ExecutionMode, PolicyId, TimedChunk,
    TimingError, check_timing,
};
