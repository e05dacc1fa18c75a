//! `srt-console render`: each task's scene from each camera, as PNG files.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use srt_core::camera::CameraFrame;
use srt_core::png_file;
use srt_core::time::Timestamp;
use srt_sim::cameras::camera_views;
use srt_sim::config::{SimConfig, default_config_path};
use srt_sim::render::SimRenderer;
use srt_sim::simulator::{Simulator, run_episode};
use srt_sim::tasks::{Task, TaskSpec, expert_for};

/// Options of `srt-console render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Directory for the PNG files (`<task>_<camera>.png`).
    #[arg(long, default_value = "screenshots/sim")]
    out: PathBuf,
    /// Which task: `tissue_lift`, `needle_handover`, `knot_tying`, or `all`.
    #[arg(long, default_value = "all")]
    task: String,
    /// Seed of the randomized start state.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Run the task's scripted expert this long first, seconds (0: the start state).
    #[arg(long, default_value_t = 0.0)]
    at_s: f64,
    /// Simulator configuration file (robot, cameras).
    #[arg(long)]
    config: Option<PathBuf>,
}

/// The camera's short name: `endoscope_left`, `wrist_psm1`, ….
fn camera_name(frame: &CameraFrame) -> String {
    frame
        .camera
        .feature_name()
        .trim_start_matches("observation.images.")
        .replace('.', "_")
}

fn write_png(path: &Path, frame: &CameraFrame) -> Result<()> {
    Ok(png_file::write(
        path,
        frame.width_px,
        frame.height_px,
        frame.format,
        &frame.pixels,
    )?)
}

/// Runs the command.
pub fn run(args: &RenderArgs) -> Result<()> {
    let config_path = match &args.config {
        Some(path) => path.clone(),
        None => default_config_path()?,
    };
    let config = SimConfig::load(&config_path)?;
    let tasks: Vec<Task> = if args.task == "all" {
        Task::ALL.to_vec()
    } else {
        vec![args.task.parse().map_err(anyhow::Error::msg)?]
    };
    if !(args.at_s >= 0.0 && args.at_s < 600.0) {
        anyhow::bail!("--at-s must be in [0, 600) s, got {}", args.at_s);
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut renderer = SimRenderer::new(Default::default()).context("starting the renderer")?;
    for task in tasks {
        let spec = TaskSpec::default_for(task)?;
        let mut sim = Simulator::new(config.robot.robot_config(), &spec, args.seed)
            .with_context(|| format!("building the {} scene", task.id()))?;
        if args.at_s > 0.0 {
            let mut expert = expert_for(&spec, args.seed);
            run_episode(&mut sim, expert.as_mut(), 0.01, args.at_s);
        }
        let robot = sim.robot();
        let frames = renderer.render(
            &sim.scene().visuals(),
            &robot.world_from_workspace(),
            camera_views(robot, &config.cameras).as_slice(),
            Timestamp::from_secs_f64(sim.time_s()),
            0,
        )?;
        for frame in &frames {
            let path = args
                .out
                .join(format!("{}_{}.png", task.id(), camera_name(frame)));
            write_png(&path, frame)?;
            #[allow(clippy::print_stdout)] // the command reports what it wrote
            {
                println!("{}", path.display());
            }
        }
    }
    Ok(())
}
