//! `srt-console run` (and no subcommand): the console's window.

use std::sync::Arc;
use std::time::Instant;

use anyhow::{Result, bail};
use srt_core::time::{Clock, MonotonicClock};
use srt_screen::ConsoleApp;

use super::options::{ConsoleArgs, factory, load_config};

/// Opens the console's window.
pub fn run(args: &ConsoleArgs) -> Result<()> {
    let config = load_config(args)?;
    let factory = factory(&config)?;
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let log_dir =
        (!config.console.log_dir.as_os_str().is_empty()).then(|| config.console.log_dir.clone());
    let settings_text = serde_json::to_string(&config).unwrap_or_default();
    let mut app = ConsoleApp::launch(
        config,
        clock,
        factory,
        log_dir.as_deref(),
        &args.policy_dirs,
    )?;
    app.log().note(format!("settings: {settings_text}"));
    if let Some(p) = &args.policy
        && p != "scripted"
        && !app.select_policy(p)
    {
        bail!("no policy matching {p:?} among the bundles found");
    }
    let frames_left = args.frames;
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("SRT Console")
            .with_inner_size([1600.0, 1000.0]),
        ..Default::default()
    };
    eframe::run_native(
        "SRT Console",
        options,
        Box::new(move |_cc| {
            Ok(Box::new(FrameLimited {
                app,
                frames_left,
                starts: Vec::new(),
            }))
        }),
    )
    .map_err(|e| anyhow::anyhow!("the window failed: {e}"))?;
    Ok(())
}

/// The app, closing itself after a number of frames when asked to.
struct FrameLimited {
    app: ConsoleApp,
    frames_left: Option<u64>,
    /// When each frame started: the real frame time (ui, tessellation, rendering,
    /// presentation) is the interval between them.
    starts: Vec<Instant>,
}

impl eframe::App for FrameLimited {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.starts.push(Instant::now());
        self.app.ui(ui);
        if let Some(n) = self.frames_left.as_mut() {
            if *n == 0 {
                self.report_frames();
                self.frames_left = None;
                ui.ctx().send_viewport_cmd(egui::ViewportCommand::Close);
            } else {
                *n -= 1;
            }
        }
    }
}

impl FrameLimited {
    /// Prints the frame times of a `--frames` run (the first 10 frames warm up).
    fn report_frames(&self) {
        use srt_runtime::bus::quantile;
        let intervals_ms: Vec<f64> = self
            .starts
            .windows(2)
            .skip(10)
            .map(|w| (w[1] - w[0]).as_secs_f64() * 1e3)
            .collect();
        let ui_ms: Vec<f64> = self
            .app
            .frame_times
            .recent_s
            .iter()
            .map(|s| s * 1e3)
            .collect();
        let report = serde_json::json!({
            "frames": intervals_ms.len(),
            "frame_p50_ms": quantile(intervals_ms.iter().copied(), 0.5),
            "frame_p95_ms": quantile(intervals_ms.iter().copied(), 0.95),
            "ui_p50_ms": quantile(ui_ms.iter().copied(), 0.5),
            "ui_p95_ms": quantile(ui_ms.iter().copied(), 0.95),
        });
        #[allow(clippy::print_stdout)] // the run's report
        {
            println!("{report}");
        }
    }
}
