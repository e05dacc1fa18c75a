//! The built-in dVRK simulator: the embedded default backend.
//!
//! It keeps the one physical fact the method exists for: the robot's absolute kinematics are
//! wrong (set-up joints read by potentiometers) while its relative motion is right. TRUE
//! joints move the tools, objects and images; REPORTED joints produce `measured_cp`; commands
//! go through the reported kinematics.

pub mod arm;
pub mod backend;
pub mod cameras;
pub mod config;
pub mod dvrk_data;
pub mod error_model;
pub mod kinematics;
pub mod model;
pub mod render;
pub mod repeatability;
pub mod robot;
pub mod scene;
pub mod scripted_policy;
pub mod simulator;
pub mod tasks;
