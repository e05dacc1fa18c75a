//! `srt-console replay LOG`: replays a control record through the control loop on a manual
//! clock and prints whether it sent the same commands, bit for bit, or where it first did
//! not (exit status 1). An incomplete record (no end line, or a last tick cut) is exit
//! status 1 too, unless `--allow-incomplete`.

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
    /// Exit 0 for an incomplete record whose ticks all replay identically (no end line, or
    /// a last tick that cannot be read); without it that is exit status 1.
    #[arg(long)]
    pub allow_incomplete: bool,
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
    if !report.complete() && !args.allow_incomplete {
        bail!(
            "{} is incomplete: what is there replays identically, but the session did not end in it (--allow-incomplete accepts that)",
            args.log.display()
        );
    }
    Ok(())
}
