//! The console's own options (`run`, `headless`, or no subcommand): the configuration file
//! and the flags on top of it.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::Args;
use srt_core::representation::ActionRepresentation;
use srt_core::safety::DeadmanSource;
use srt_runtime::config::{ConsoleConfig, default_config_path};
use srt_runtime::factory::{BackendFactory, TaskId};

/// Options of the console (`run`, `headless`, or no subcommand).
#[derive(Debug, Clone, Args)]
pub struct ConsoleArgs {
    /// Console configuration file (default: assets/config/console.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Task: `tissue_lift`, `needle_handover` or `knot_tying` on the simulator (the backend
    /// says which exist).
    #[arg(long)]
    pub task: Option<String>,
    /// Seed of the scene's randomized start.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Representation of the scripted policy: `camera_centric`, `tool_centric`, `hybrid_relative`.
    #[arg(long)]
    pub representation: Option<ActionRepresentation>,
    /// Policy to select: `scripted`, or a bundle directory.
    #[arg(long)]
    pub policy: Option<String>,
    /// More directories to list bundles from (repeatable); headless, `--policy NAME` picks
    /// a bundle directory called NAME among them.
    #[arg(long = "policy-dir")]
    pub policy_dirs: Vec<PathBuf>,
    /// Deadman sources, comma-separated: keyboard, `on_screen`, gamepad, `foot_pedal`,
    /// `operator_present`. Every one listed must be held.
    #[arg(long, value_delimiter = ',', value_parser = parse_source)]
    pub deadman: Option<Vec<DeadmanSource>>,
    /// Session log directory (empty: no file).
    #[arg(long)]
    pub log_dir: Option<PathBuf>,
    /// Scale of the simulated cameras' resolution (1: the paper's).
    #[arg(long)]
    pub camera_scale: Option<f64>,
    /// Control-loop rate, hertz.
    #[arg(long)]
    pub rate_hz: Option<f64>,
    /// ONNX Runtime's shared library.
    #[arg(long)]
    pub onnxruntime: Option<PathBuf>,
    /// Run without a window: load the policy, arm it, hold a simulated deadman, report.
    #[arg(long)]
    pub headless: bool,
    /// Headless: how long to run, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub duration_s: f64,
    /// Headless: how long the simulated deadman is held after arming, seconds.
    #[arg(long, default_value_t = 5.0)]
    pub hold_s: f64,
    /// Window: close after this many frames and print their frame times (JSON), for smoke
    /// tests, screenshots and measuring the real window.
    #[arg(long)]
    pub frames: Option<u64>,
}

fn parse_source(text: &str) -> Result<DeadmanSource, String> {
    serde_json::from_value(serde_json::Value::String(text.to_owned())).map_err(|_| {
        format!(
            "unknown deadman source {text:?}; expected keyboard, on_screen, gamepad, foot_pedal or operator_present"
        )
    })
}

/// Project-relative defaults resolve against the project root when the working directory
/// is elsewhere.
pub fn resolve(path: &Path) -> PathBuf {
    if path.is_absolute() || path.exists() {
        return path.to_path_buf();
    }
    let root = srt_core::assets::source_tree_dir();
    let candidate = root.join(path);
    if candidate.exists() {
        candidate
    } else {
        path.to_path_buf()
    }
}

/// The configuration file with the flags on top, checked (the task against the backend).
pub fn load_config(args: &ConsoleArgs) -> Result<ConsoleConfig> {
    let path = match &args.config {
        Some(path) => path.clone(),
        None => default_config_path()?,
    };
    let mut config = ConsoleConfig::load(&path)?;
    let c = &mut config;
    if let Some(t) = &args.task {
        c.console.task = TaskId(t.clone());
    }
    if let Some(s) = args.seed {
        c.console.seed = s;
    }
    if let Some(r) = args.representation {
        c.console.representation = r;
    }
    if let Some(d) = &args.deadman {
        c.deadman.sources.clone_from(d);
    }
    if let Some(d) = &args.log_dir {
        c.console.log_dir.clone_from(d);
    }
    if let Some(s) = args.camera_scale {
        c.cameras.scale = s;
    }
    if let Some(r) = args.rate_hz {
        c.control.rate_hz = r;
    }
    if let Some(o) = &args.onnxruntime {
        c.policies.onnxruntime = Some(o.clone());
    }
    c.policies.dirs = c.policies.dirs.iter().map(|d| resolve(d)).collect();
    config
        .validate(Path::new("command-line flags"))
        .context("checking the settings")?;
    Ok(config)
}

/// The factory of the configured backend, with the configured task checked against it.
pub fn factory(config: &ConsoleConfig) -> Result<Arc<dyn BackendFactory>> {
    let factory = srt_console::backends()
        .get(config.console.backend)
        .context("checking `console.backend`")?;
    factory
        .check_task(&config.console.task)
        .context("checking `console.task`")?;
    Ok(factory)
}
