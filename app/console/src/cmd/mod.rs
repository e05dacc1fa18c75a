//! The subcommands, one file each.

pub mod headless;
pub mod options;
pub mod render;
pub mod repeatability;
pub mod replay;
pub mod run;
