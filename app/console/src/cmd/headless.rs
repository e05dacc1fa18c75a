//! `srt-console headless` (and `--headless`): the console's pipeline without a window. It
//! loads the policy, arms it, holds a simulated deadman and prints the runtime's report.

use std::path::Path;
use std::sync::Arc;

use anyhow::{Result, bail};
use srt_core::time::{Clock, MonotonicClock};
use srt_runtime::headless::{self, HeadlessOptions};
use srt_runtime::messages::PolicySource;
use srt_runtime::pipeline::PipelineSettings;
use srt_runtime::policy::find_bundles;
use srt_runtime::session_log::SessionLog;

use super::options::{ConsoleArgs, factory, load_config, resolve};

/// Runs the console headless and prints its report (JSON).
pub fn run(args: &ConsoleArgs) -> Result<()> {
    let config = load_config(args)?;
    let factory = factory(&config)?;
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let log_dir =
        (!config.console.log_dir.as_os_str().is_empty()).then(|| config.console.log_dir.clone());
    let log = SessionLog::start(log_dir.as_deref(), Arc::clone(&clock))?;
    log.note(format!(
        "settings: {}",
        serde_json::to_string(&config).unwrap_or_default()
    ));
    let policy = match args.policy.as_deref() {
        None | Some("scripted") => PolicySource::Scripted {
            representation: config.console.representation,
        },
        Some(dir) => {
            let dir = resolve(Path::new(dir));
            // The configured places and every `--policy-dir`, as the window lists them.
            let mut dirs = config.policies.dirs.clone();
            dirs.extend(args.policy_dirs.iter().cloned());
            PolicySource::Bundle {
                dir: find_bundles(&dirs)
                    .into_iter()
                    .find(|d| d.ends_with(&dir) || d.file_name() == dir.file_name())
                    .unwrap_or(dir),
            }
        }
    };
    let task = config.console.task.clone();
    let settings = PipelineSettings {
        config,
        clock,
        events: log.event_sender(),
        factory,
    };
    let report = headless::run(
        &settings,
        &log,
        &task,
        &HeadlessOptions {
            policy,
            duration_s: args.duration_s,
            hold_s: args.hold_s,
        },
    )?;
    #[allow(clippy::print_stdout)] // the command's report
    {
        println!("{}", serde_json::to_string_pretty(&report)?);
    }
    if let Some(fault) = &report.fault {
        bail!("the run ended in a fault: {fault}");
    }
    if !report.reached_running {
        bail!("the policy never ran (states: {:?})", report.states);
    }
    Ok(())
}
