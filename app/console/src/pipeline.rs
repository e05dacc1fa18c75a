//! One running console pipeline: the simulator backend for a task, the camera thread, the
//! control loop and inference, wired together. Changing the task builds a new pipeline (the
//! scene, the default policy and the labels all follow the task).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use srt_core::backend::RobotBackend;
use srt_core::camera::CameraSource;
use srt_core::execution::ExecutionMode;
use srt_core::safety::SafetyEvent;
use srt_core::time::Clock;
use srt_policy::runtime::{Provider, RuntimeOptions};
use srt_sim::backend::{SimBackend, SimBackendConfig, SnapshotHandle, TaskSimulation};
use srt_sim::cameras::CameraRigConfig;
use srt_sim::config::{SimConfig, default_config_path};
use srt_sim::simulator::Simulator;
use srt_sim::tasks::{Task, TaskSpec};
use thiserror::Error;

use crate::cameras::{self, CameraThread, Feeds};
use crate::config::ConsoleConfig;
use crate::control::{self, ControlConfig, ControlHandles, ControlLoop, ControlThread};
use crate::inference::{InferenceContext, InferenceThread};

/// Why a pipeline did not start.
#[derive(Debug, Error)]
pub enum PipelineError {
    /// The simulator's configuration.
    #[error(transparent)]
    SimConfig(#[from] srt_sim::config::ConfigError),
    /// The task's scene.
    #[error("the {task} scene: {reason}")]
    Scene {
        /// The task.
        task: Task,
        /// Why.
        reason: String,
    },
    /// The backend.
    #[error(transparent)]
    Backend(#[from] srt_core::backend::BackendError),
    /// The control configuration.
    #[error(transparent)]
    Control(#[from] control::ControlConfigError),
    /// A thread could not start.
    #[error("cannot start the {what} thread: {source}")]
    Thread {
        /// Which.
        what: &'static str,
        /// Why.
        source: std::io::Error,
    },
}

/// Everything a pipeline needs that does not change with the task.
#[derive(Clone)]
pub struct PipelineSettings {
    /// The console configuration.
    pub config: ConsoleConfig,
    /// The control clock.
    pub clock: Arc<dyn Clock>,
    /// Where the control loop's events go.
    pub events: std::sync::mpsc::SyncSender<SafetyEvent>,
}

/// A running pipeline.
pub struct Pipeline {
    /// The task.
    pub task: Task,
    /// The control loop's handles.
    pub control: ControlHandles,
    /// The camera feeds.
    pub feeds: Arc<Feeds>,
    /// Inference.
    pub inference: InferenceThread,
    /// The simulator's snapshots.
    pub snapshots: Option<SnapshotHandle>,
    // `Drop` calls `stop`: the control loop first (it holds the arms, then drops the backend
    // and so stops the simulator), then inference, then the cameras.
    control_thread: ControlThread,
    camera_thread: CameraThread,
}

fn simulator_config(config: &ConsoleConfig) -> Result<SimConfig, PipelineError> {
    let path = if config.console.simulator_config.as_os_str().is_empty() {
        default_config_path()
    } else {
        config.console.simulator_config.clone()
    };
    let mut sim = SimConfig::load(&path)?;
    let scale = config.cameras.scale;
    let scaled = |(w, h): (u32, u32)| {
        (
            ((f64::from(w) * scale).round() as u32).max(16),
            ((f64::from(h) * scale).round() as u32).max(16),
        )
    };
    sim.cameras = CameraRigConfig {
        endoscope_px: scaled(sim.cameras.endoscope_px),
        wrist_px: scaled(sim.cameras.wrist_px),
        ..sim.cameras
    };
    Ok(sim)
}

/// The runtime options the configuration names.
pub fn runtime_options(config: &ConsoleConfig) -> RuntimeOptions {
    RuntimeOptions {
        library: config.policies.onnxruntime.clone(),
        provider: Provider::from_id(&config.policies.provider).unwrap_or(Provider::Cpu),
        bundle_provider: true,
        intra_threads: config.policies.threads,
    }
}

impl Pipeline {
    /// Builds and starts the pipeline for `task` on the simulator.
    pub fn start_simulator(
        settings: &PipelineSettings,
        task: Task,
    ) -> Result<Pipeline, PipelineError> {
        let config = &settings.config;
        let sim_config = simulator_config(config)?;
        let spec = TaskSpec::default_for(task).map_err(|e| PipelineError::Scene {
            task,
            reason: e.to_string(),
        })?;
        let simulator = Simulator::new(sim_config.robot.robot_config(), &spec, config.console.seed)
            .map_err(|e| PipelineError::Scene {
                task,
                reason: e.to_string(),
            })?;
        let backend = SimBackend::start(
            TaskSimulation {
                simulator,
                rig: sim_config.cameras,
            },
            Arc::clone(&settings.clock),
            SimBackendConfig {
                camera_fps: config.cameras.fps,
                ..SimBackendConfig::default()
            },
        )?;
        let snapshots = backend.snapshot_handle();
        let sources: Vec<Box<dyn CameraSource>> = backend
            .cameras()
            .into_iter()
            .map(|c| Box::new(c) as Box<dyn CameraSource>)
            .collect();
        Pipeline::start(settings, task, Box::new(backend), sources, Some(snapshots))
    }

    /// Starts the threads around a backend and its cameras.
    pub fn start(
        settings: &PipelineSettings,
        task: Task,
        backend: Box<dyn RobotBackend>,
        sources: Vec<Box<dyn CameraSource>>,
        snapshots: Option<SnapshotHandle>,
    ) -> Result<Pipeline, PipelineError> {
        let config = &settings.config;
        let control_config = ControlConfig {
            period_s: 1.0 / config.control.rate_hz,
            safety: config.safety_config(),
            execution: ExecutionMode::default(),
            resume_ramp_s: config.control.resume_ramp_s,
            preview_period_s: config.control.preview_period_s,
            realtime: config.control.realtime,
            ..ControlConfig::default()
        };
        let (control_loop, control) =
            ControlLoop::new(backend, control_config.clone(), settings.events.clone())?;
        let feeds = Arc::new(Feeds::default());
        let camera_thread = cameras::spawn(
            sources,
            Arc::clone(&feeds),
            Arc::clone(&control.camera_times),
            Arc::clone(&settings.clock),
            Duration::from_millis(2),
        )
        .map_err(|source| PipelineError::Thread {
            what: "camera",
            source,
        })?;
        let control_thread =
            control::spawn(control_loop, Arc::clone(&settings.clock)).map_err(|source| {
                PipelineError::Thread {
                    what: "control",
                    source,
                }
            })?;
        let inference = InferenceThread::spawn(InferenceContext {
            control: control.clone(),
            feeds: Arc::clone(&feeds),
            snapshots: snapshots.clone(),
            task,
            seed: config.console.seed,
            scripted_execute_steps: config.control.scripted_execute_steps,
            runtime: runtime_options(config),
            ddim_steps: config.policies.ddim_steps,
            clock: Arc::clone(&settings.clock),
            max_frame_skew_s: control_config.safety.max_frame_skew_s,
            max_chunk_age_s: control_config.safety.max_chunk_age_s,
        })
        .map_err(|source| PipelineError::Thread {
            what: "inference",
            source,
        })?;
        Ok(Pipeline {
            task,
            control,
            feeds,
            inference,
            snapshots,
            control_thread,
            camera_thread,
        })
    }

    /// Stops every thread: the control loop first (its last act is a hold of both arms,
    /// logged), so that waiting out an inference query never keeps the robot moving.
    pub fn stop(&mut self) {
        self.control_thread.stop();
        self.inference.stop();
        self.camera_thread.stop();
    }
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Bundle directories under the configured places: every subdirectory with a
/// `manifest.toml`, sorted by path.
pub fn find_bundles(dirs: &[PathBuf]) -> Vec<PathBuf> {
    let mut found = Vec::new();
    for dir in dirs {
        if dir.join(srt_policy::manifest::MANIFEST_FILE).is_file() {
            found.push(dir.clone());
            continue;
        }
        let Ok(entries) = std::fs::read_dir(dir) else {
            continue;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.join(srt_policy::manifest::MANIFEST_FILE).is_file() {
                found.push(path);
            }
        }
    }
    found.sort();
    found.dedup();
    found
}
