//! `srt-console repeatability`: the paper's repeatability experiment (Table 1) on the
//! simulated dVRK.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use srt_sim::dvrk_data::{DvrkData, default_data_dir};
use srt_sim::error_model::ErrorPreset;
use srt_sim::model::RobotModel;
use srt_sim::repeatability::{self, RepeatabilityConfig};

/// Options of `srt-console repeatability`.
#[derive(Debug, Args)]
pub struct RepeatabilityArgs {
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
    kinematics: Option<PathBuf>,
}

/// Runs the experiment and prints its report.
pub fn run(args: &RepeatabilityArgs) -> Result<()> {
    let dir = match &args.kinematics {
        Some(dir) => dir.clone(),
        None => default_data_dir()?,
    };
    let data = DvrkData::load(&dir)
        .with_context(|| format!("loading the dVRK kinematics from {}", dir.display()))?;
    let config = RepeatabilityConfig {
        preset: args.preset,
        seed: args.seed,
        robots: args.robots,
        ..RepeatabilityConfig::default()
    };
    let report = repeatability::run(&RobotModel::from_data(&data), &config)
        .context("running the repeatability experiment")?;
    let text = if args.json {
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
