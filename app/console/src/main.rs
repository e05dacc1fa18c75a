//! `srt-console`: the operator console for supervised surgical autonomy on the dVRK.
//!
//! A thin shell: each subcommand lives in a file of its own under `cmd/`, built on the
//! runtime (`srt-runtime`) and the screen (`srt-screen`); this crate's library wires in the
//! backends it is built with (the simulator).

use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

mod cmd;

/// SRT Console: record, label, and run imitation-learning policies on the dVRK under
/// supervision. With no subcommand, opens the console (on the built-in simulator by
/// default).
#[derive(Debug, Parser)]
#[command(name = "srt-console", version, about)]
struct Cli {
    /// What to run (default: the console's window).
    #[command(subcommand)]
    command: Option<Command>,
    /// The console's options.
    #[command(flatten)]
    console: cmd::options::ConsoleArgs,
    /// The asset directory (config, scenes, kinematics); default: `SRT_ASSETS`, then
    /// `assets/` next to the binary, then the source tree it was built from.
    #[arg(long, global = true, value_name = "DIR")]
    assets: Option<std::path::PathBuf>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Opens the console's window (the default).
    Run(cmd::options::ConsoleArgs),
    /// Runs the console without a window: loads the policy, arms it, holds a simulated
    /// deadman, and prints a report (JSON).
    Headless(cmd::options::ConsoleArgs),
    /// Renders each task's scene from each of the four cameras to PNG files (what a policy
    /// sees), e.g. into `screenshots/sim/`.
    Render(cmd::render::RenderArgs),
    /// The paper's repeatability experiment (Table 1) on the simulated dVRK: record an
    /// infinity sign in the reference set-up, move the set-up joints, replay it in each
    /// action representation, and print the tracking RMSE of the true tool tips (mm).
    Repeatability(cmd::repeatability::RepeatabilityArgs),
    /// Replays a control record (`sessions/control-….jsonl`) through the control loop and
    /// prints "identical: N ticks, M commands" or the first tick where the commands differ
    /// (exit status 1).
    Replay(cmd::replay::ReplayArgs),
}

fn run(cli: Cli) -> Result<()> {
    if let Some(dir) = &cli.assets {
        srt_core::assets::set_flag(dir.clone())?;
        // A named directory that is not there is an error now, not at the first asset.
        srt_core::assets::asset_root()?;
    }
    match cli.command {
        None if cli.console.headless => cmd::headless::run(&cli.console),
        None => cmd::run::run(&cli.console),
        Some(Command::Run(args)) if args.headless => cmd::headless::run(&args),
        Some(Command::Run(args)) => cmd::run::run(&args),
        Some(Command::Headless(args)) => cmd::headless::run(&args),
        Some(Command::Render(args)) => cmd::render::run(&args),
        Some(Command::Repeatability(args)) => cmd::repeatability::run(&args),
        Some(Command::Replay(args)) => cmd::replay::run(&args),
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("srt-console: {e:#}");
            ExitCode::FAILURE
        }
    }
}
