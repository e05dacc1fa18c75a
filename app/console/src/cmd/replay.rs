//! `srt-console replay LOG`: replays a control record through the control loop on a manual
//! clock and prints whether it sent the same commands, bit for bit, or where it first did
//! not (exit status 1).

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;
use srt_runtime::record::Record;
use srt_runtime::replay::replay;

/// `replay`'s arguments.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The control record (`sessions/control-<unix time>.jsonl`).
    pub log: PathBuf,
}

/// Replays the record and prints the verdict.
pub fn run(args: &ReplayArgs) -> Result<()> {
    let record = Record::read(&args.log)?;
    let report = replay(&record)?;
    #[allow(clippy::print_stdout)] // the command's verdict
    {
        println!("{report}");
    }
    if report.divergence.is_some() {
        bail!("the replay of {} diverged", args.log.display());
    }
    Ok(())
}
