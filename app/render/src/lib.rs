//! Headless wgpu renderer for the simulator's cameras.
