//! One running console pipeline: a backend for a task (from the factory the configuration
//! names), the camera thread, the control loop and inference, wired together. Changing the
//! task builds a new pipeline (the scene, the default policy and the labels all follow it).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use srt_core::execution::ExecutionMode;
use srt_core::safety::SafetyEvent;
use srt_core::time::Clock;
use srt_policy::runtime::{Provider, RuntimeOptions};
use thiserror::Error;

use crate::cameras::{self, CameraThread, Feeds};
use crate::config::ConsoleConfig;
use crate::control::{self, ControlConfig, ControlHandles, ControlLoop, ControlThread};
use crate::factory::{
    BackendFactory, BackendRequest, ExpertSource, FactoryError, SceneProbe, StartedBackend, TaskId,
};
use crate::inference::{InferenceContext, InferenceThread};
use crate::record::{DEFAULT_CAPACITY, RecordError, RecordSummary, Recorder};

/// Why a pipeline did not start.
#[derive(Debug, Error)]
pub enum PipelineError {
    /// The backend.
    #[error(transparent)]
    Factory(#[from] FactoryError),
    /// The control configuration.
    #[error(transparent)]
    Control(#[from] control::ControlConfigError),
    /// The control record could not be opened.
    #[error(transparent)]
    Record(#[from] RecordError),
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
    /// Where the robot comes from (the factory of `config.console.backend`).
    pub factory: Arc<dyn BackendFactory>,
}

/// A running pipeline.
pub struct Pipeline {
    /// The task.
    pub task: TaskId,
    /// The control loop's handles.
    pub control: ControlHandles,
    /// The camera feeds.
    pub feeds: Arc<Feeds>,
    /// Inference.
    pub inference: InferenceThread,
    /// The backend's expert policy, if it has one.
    pub expert: Option<Arc<dyn ExpertSource>>,
    /// The backend's probe of the live task, if it has one.
    pub scene: Option<Arc<dyn SceneProbe>>,
    // `Drop` calls `stop`: the control loop first (it holds the arms, then drops the backend
    // and so stops it), then inference, then the cameras.
    control_thread: ControlThread,
    camera_thread: CameraThread,
    /// The control record's writer, until the loop has stopped.
    recorder: Option<Recorder>,
    record_path: Option<PathBuf>,
    record_summary: Option<Result<RecordSummary, String>>,
}

/// A new control record's file in `dir`: `control-<unix time>.jsonl`, next to the session
/// log of the same run.
pub fn new_record_path(dir: &Path) -> PathBuf {
    let unix_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let mut path = dir.join(format!("control-{unix_s}.jsonl"));
    let mut n = 1;
    while path.exists() {
        path = dir.join(format!("control-{unix_s}-{n}.jsonl"));
        n += 1;
    }
    path
}

/// The runtime options the configuration names.
pub fn runtime_options(config: &ConsoleConfig) -> RuntimeOptions {
    RuntimeOptions {
        library: config.policies.onnxruntime.clone(),
        provider: Provider::from_id(&config.policies.provider).unwrap_or(Provider::Cpu),
        bundle_provider: config.policies.bundle_provider,
        intra_threads: config.policies.threads,
        // The console runs only bundles that prove themselves on this machine.
        check_parity: true,
    }
}

/// The control loop's settings from the console configuration.
pub fn control_config(config: &ConsoleConfig) -> ControlConfig {
    ControlConfig {
        period_s: 1.0 / config.control.rate_hz,
        safety: config.safety_config(),
        execution: ExecutionMode::default(),
        resume_ramp_s: config.control.resume_ramp_s,
        preview_period_s: config.control.preview_period_s,
        realtime: config.control.realtime,
        ..ControlConfig::default()
    }
}

impl Pipeline {
    /// Starts the settings' backend for `task`, and the threads around it.
    pub fn start(settings: &PipelineSettings, task: &TaskId) -> Result<Pipeline, PipelineError> {
        settings.factory.check_task(task)?;
        let started = settings.factory.start(&BackendRequest {
            task,
            config: &settings.config,
            clock: Arc::clone(&settings.clock),
        })?;
        Pipeline::start_on(settings, task.clone(), started)
    }

    /// Starts the threads around a backend already started.
    pub fn start_on(
        settings: &PipelineSettings,
        task: TaskId,
        started: StartedBackend,
    ) -> Result<Pipeline, PipelineError> {
        let config = &settings.config;
        let control_config = control_config(config);
        let StartedBackend {
            backend,
            cameras: sources,
            expert,
            scene,
        } = started;
        let (mut control_loop, control) =
            ControlLoop::new(backend, control_config.clone(), settings.events.clone())?;
        let recorder = if config.console.record && !config.console.log_dir.as_os_str().is_empty() {
            let mut header = control_loop.record_header();
            header.task = Some(task.to_string());
            let path = new_record_path(&config.console.log_dir);
            let (recorder, sink) = Recorder::create(&path, &header, DEFAULT_CAPACITY)?;
            control_loop.record_into(sink);
            Some(recorder)
        } else {
            None
        };
        let record_path = recorder
            .as_ref()
            .and_then(|r| r.path().map(Path::to_path_buf));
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
            expert: expert.clone(),
            seed: config.console.seed,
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
            expert,
            scene,
            control_thread,
            camera_thread,
            recorder,
            record_path,
            record_summary: None,
        })
    }

    /// The control record's file, if recording (`[console] record`).
    pub fn record_path(&self) -> Option<&Path> {
        self.record_path.as_deref()
    }

    /// How the control record is going (`None` if not recording, or once stopped): ticks
    /// dropped and the writer's failure, which the screen shows.
    pub fn record_health(&self) -> Option<crate::record::RecordHealth> {
        self.recorder.as_ref().map(Recorder::health)
    }

    /// What the control record's writer wrote, once the pipeline has stopped.
    pub fn record_summary(&self) -> Option<&Result<RecordSummary, String>> {
        self.record_summary.as_ref()
    }

    /// Stops every thread: the control loop first (its last act is a hold of both arms,
    /// logged), so that waiting out an inference query never keeps the robot moving.
    pub fn stop(&mut self) {
        self.control_thread.stop();
        // The loop is gone (its last entry, the shutdown's holds, is in): the writer ends.
        if let Some(recorder) = self.recorder.take() {
            self.record_summary = Some(recorder.finish().map_err(|e| e.to_string()));
        }
        self.inference.stop();
        self.camera_thread.stop();
    }
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        self.stop();
    }
}
