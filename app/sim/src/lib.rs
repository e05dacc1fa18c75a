//! The built-in dVRK simulator.
