//! The built-in simulator, wired into the runtime: its [`BackendFactory`], its scripted
//! expert as a [`Policy`], and its probe of the live task. Only this crate depends on both
//! the runtime and the simulator.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use srt_core::camera::{CameraId, CameraSource};
use srt_core::execution::{ExecutionMode, PolicyId, TimedChunk};
use srt_core::frames::Bimanual;
use srt_core::representation::ActionRepresentation;
use srt_core::safety::PolicyInfo;
use srt_runtime::config::ConsoleConfig;
use srt_runtime::factory::{
    BackendFactory, BackendKind, BackendRequest, ExpertSource, FactoryError, SceneProbe,
    StartedBackend, TaskId, TaskInfo, TaskReport,
};
use srt_runtime::policy::{
    ExpertNotes, Outcome, Policy, PolicyDescription, PolicyError, QueryInput,
};
use srt_sim::backend::{SimBackend, SimBackendConfig, SnapshotHandle, TaskSimulation};
use srt_sim::cameras::CameraRigConfig;
use srt_sim::config::{SimConfig, default_config_path};
use srt_sim::scripted_policy::{ScriptedPolicy, ScriptedPolicyConfig};
use srt_sim::simulator::Simulator;
use srt_sim::tasks::{Task, TaskSpec};

/// The simulator as a backend kind.
#[derive(Debug, Clone, Copy, Default)]
pub struct SimFactory;

fn start_error(e: impl std::error::Error + Send + Sync + 'static) -> FactoryError {
    FactoryError::Start {
        kind: BackendKind::Sim,
        source: Box::new(e),
    }
}

/// A message as a start error's source.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct Reason(String);

/// The simulator's own configuration, with the console's camera scale applied.
pub fn simulator_config(config: &ConsoleConfig) -> Result<SimConfig, srt_sim::config::ConfigError> {
    let path: PathBuf = if config.console.simulator_config.as_os_str().is_empty() {
        default_config_path()?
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

/// The simulator's task for a runtime task id.
pub fn sim_task(task: &TaskId) -> Result<Task, FactoryError> {
    SimFactory.check_task(task)?;
    task.as_str()
        .parse::<Task>()
        .map_err(|e| start_error(Reason(e)))
}

impl BackendFactory for SimFactory {
    fn kind(&self) -> BackendKind {
        BackendKind::Sim
    }

    fn is_simulated(&self) -> bool {
        true
    }

    fn tasks(&self) -> Vec<TaskInfo> {
        Task::ALL
            .iter()
            .map(|t| TaskInfo {
                id: TaskId::from(t.id()),
                label: t.label().to_owned(),
            })
            .collect()
    }

    fn start(&self, request: &BackendRequest<'_>) -> Result<StartedBackend, FactoryError> {
        let config = request.config;
        let task = sim_task(request.task)?;
        let sim_config = simulator_config(config).map_err(start_error)?;
        let spec = TaskSpec::default_for(task)
            .map_err(|e| start_error(Reason(format!("the {task} scene: {e}"))))?;
        let simulator = Simulator::new(sim_config.robot.robot_config(), &spec, config.console.seed)
            .map_err(|e| start_error(Reason(format!("the {task} scene: {e}"))))?;
        let backend = SimBackend::start(
            TaskSimulation {
                simulator,
                rig: sim_config.cameras,
            },
            Arc::clone(&request.clock),
            SimBackendConfig {
                camera_fps: config.cameras.fps,
                ..SimBackendConfig::default()
            },
        )
        .map_err(start_error)?;
        let snapshots = backend.snapshot_handle();
        let cameras: Vec<Box<dyn CameraSource>> = backend
            .cameras()
            .into_iter()
            .map(|c| Box::new(c) as Box<dyn CameraSource>)
            .collect();
        Ok(StartedBackend {
            backend: Box::new(backend),
            cameras,
            expert: Some(Arc::new(SimExpert {
                task,
                seed: config.console.seed,
                execute_steps: config.control.scripted_execute_steps,
                snapshots: snapshots.clone(),
            })),
            scene: Some(Arc::new(SimScene { snapshots })),
        })
    }
}

/// The simulator's scripted expert, for one task.
struct SimExpert {
    task: Task,
    seed: u64,
    execute_steps: usize,
    snapshots: SnapshotHandle,
}

impl ExpertSource for SimExpert {
    fn label(&self) -> String {
        "Scripted expert (simulator)".to_owned()
    }

    fn load(&self, representation: ActionRepresentation) -> Result<Box<dyn Policy>, PolicyError> {
        let spec =
            TaskSpec::default_for(self.task).map_err(|e| PolicyError::Expert(Box::new(e)))?;
        let policy = ScriptedPolicy::new(
            &spec,
            self.seed,
            representation,
            ScriptedPolicyConfig::default(),
        )
        .map_err(|e| PolicyError::Expert(Box::new(e)))?;
        let id = PolicyId::of(&[
            b"scripted expert",
            self.task.id().as_bytes(),
            &self.seed.to_le_bytes(),
            representation.to_string().as_bytes(),
        ]);
        let description = PolicyDescription {
            info: PolicyInfo {
                name: format!("scripted {} expert", self.task.id()),
                id,
                representation,
                cameras: CameraId::ALL.to_vec(),
            },
            kind: "scripted expert".to_owned(),
            task: self.task.id().to_owned(),
            representation_fixed: false,
            chunk_len: policy.chunk_len(),
            fps: 1.0 / policy.step_s(),
            provenance: vec![
                ("source".to_owned(), "srt-sim scripted expert".to_owned()),
                ("seed".to_owned(), self.seed.to_string()),
                (
                    "sees".to_owned(),
                    "the TRUE scene; decodes against the measured pose".to_owned(),
                ),
            ],
            // Ensembling smooths the hand-over between chunks decoded against different
            // anchors (backlash moves the reported pose against the true one).
            execution: if self.execute_steps > 0 {
                ExecutionMode::RecedingHorizon {
                    execute_steps: self.execute_steps,
                }
            } else {
                ExecutionMode::default()
            },
        };
        Ok(Box::new(ScriptedExpert {
            policy: Box::new(policy),
            description,
            snapshots: self.snapshots.clone(),
        }))
    }
}

/// The scripted expert as a policy: each query rolls out on a fresh snapshot of the
/// simulator (the TRUE scene, as images show it).
struct ScriptedExpert {
    policy: Box<ScriptedPolicy>,
    description: PolicyDescription,
    snapshots: SnapshotHandle,
}

/// A snapshot of the simulator, asked for now, within `timeout_ms`.
fn fresh_snapshot(
    snapshots: &SnapshotHandle,
    timeout_ms: u32,
) -> Option<(Simulator, srt_core::time::Timestamp)> {
    snapshots.request();
    for _ in 0..timeout_ms {
        if let Some(s) = snapshots.take() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    None
}

impl Policy for ScriptedExpert {
    fn description(&self) -> &PolicyDescription {
        &self.description
    }

    fn query(&mut self, input: &QueryInput<'_>) -> Outcome {
        let request = input.request;
        if request.restart && request.running_time_s <= 0.0 {
            self.policy.reset();
        }
        let Some((sim, measured_at)) = fresh_snapshot(&self.snapshots, 200) else {
            return Outcome::Waiting("the simulator sent no snapshot within 200 ms".to_owned());
        };
        match self.policy.query(&sim, request.running_time_s) {
            Ok(chunk) => Outcome::Chunk(
                TimedChunk {
                    targets: chunk.targets.into(),
                    observed_at: measured_at,
                    anchor_measured_at: Bimanual::new(measured_at, measured_at),
                    // One snapshot of the simulator: no frames to be apart.
                    frames_span_s: 0.0,
                    policy: self.description.info.id,
                    inferred_at: input.clock.now(),
                    step_s: self.policy.step_s(),
                    sequence: input.sequence,
                },
                Some(ExpertNotes {
                    phase: chunk.phase.to_owned(),
                    predicted: TaskReport {
                        success: chunk.success.success,
                        detail: chunk.success.detail,
                    },
                }),
            ),
            Err(e) => Outcome::Failed(PolicyError::Expert(Box::new(e))),
        }
    }
}

/// The task's detector on the live simulation.
struct SimScene {
    snapshots: SnapshotHandle,
}

impl SceneProbe for SimScene {
    fn task_success(&self) -> Option<TaskReport> {
        // One requested earlier (by the expert) may be waiting: take it, then ask anew.
        let _ = self.snapshots.take();
        let (sim, _) = fresh_snapshot(&self.snapshots, 1000)?;
        let report = sim.success();
        Some(TaskReport {
            success: report.success,
            detail: report.detail,
        })
    }
}
