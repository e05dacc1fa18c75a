//! `srt-console`: the operator console for supervised surgical autonomy on the dVRK.
//!
//! With no subcommand it opens the console on the built-in simulator (`--headless` runs the
//! same pipeline without a window); subcommands run the console's headless tools.

use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use srt_sim::dvrk_data::{DvrkData, default_data_dir};
use srt_sim::error_model::ErrorPreset;
use srt_sim::model::RobotModel;
use srt_sim::repeatability::{self, RepeatabilityConfig};

mod console_cmd;
mod render_cmd;

/// SRT Console: record, label, and run imitation-learning policies on the dVRK under
/// supervision. With no subcommand, opens the console on the built-in simulator.
#[derive(Debug, Parser)]
#[command(name = "srt-console", version, about)]
struct Cli {
    /// What to run (default: the console).
    #[command(subcommand)]
    command: Option<Command>,
    /// The console's options.
    #[command(flatten)]
    console: console_cmd::ConsoleArgs,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Renders each task's scene from each of the four cameras to PNG files (what a policy
    /// sees), e.g. into `screenshots/sim/`.
    Render(render_cmd::RenderArgs),
    /// The paper's repeatability experiment (Table 1) on the simulated dVRK: record an
    /// infinity sign in the reference set-up, move the set-up joints, replay it in each
    /// action representation, and print the tracking RMSE of the true tool tips (mm).
    Repeatability {
        /// Print the report as JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Joint measurement error preset: ideal, realistic or uncalibrated.
        #[arg(long, default_value = "realistic")]
        preset: ErrorPreset,
        /// Seed of the first simulated robot's errors.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// How many simulated robots to average over.
        #[arg(long, default_value_t = 10)]
        robots: usize,
        /// Directory with the dVRK's kinematic files (PSM.json, LND.json, ECM.json,
        /// suj-simulated.json).
        #[arg(long)]
        kinematics: Option<std::path::PathBuf>,
    },
}

fn run(cli: Cli) -> Result<()> {
    let Some(command) = cli.command else {
        return console_cmd::run(&cli.console);
    };
    match command {
        Command::Render(args) => render_cmd::run(&args),
        Command::Repeatability {
            json,
            preset,
            seed,
            robots,
            kinematics,
        } => {
            let dir = kinematics.unwrap_or_else(default_data_dir);
            let data = DvrkData::load(&dir)
                .with_context(|| format!("loading the dVRK kinematics from {}", dir.display()))?;
            let config = RepeatabilityConfig {
                preset,
                seed,
                robots,
                ..RepeatabilityConfig::default()
            };
            let report = repeatability::run(&RobotModel::from_data(&data), &config)
                .map_err(anyhow::Error::msg)
                .context("running the repeatability experiment")?;
            let text = if json {
                serde_json::to_string_pretty(&report)?
            } else {
                report.table()
            };
            #[allow(clippy::print_stdout)] // the command's output
            {
                println!("{text}");
            }
            Ok(())
        }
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
