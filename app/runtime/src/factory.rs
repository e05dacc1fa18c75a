//! Where a pipeline's robot comes from. The runtime knows no particular backend: the binary
//! registers a [`BackendFactory`] per kind it is built with (the simulator, the dVRK over
//! ROS 2, the replay of a session log), and the configuration's `console.backend` picks one.
//! A factory hands over the backend, its cameras and, where the backend has them, the
//! things only it can offer: an expert policy that reads the true scene and a probe of the
//! task's success on the live scene (the simulator's truth).

use std::fmt;
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use srt_core::backend::RobotBackend;
use srt_core::camera::CameraSource;
use srt_core::representation::ActionRepresentation;
use srt_core::time::Clock;
use thiserror::Error;

use crate::config::ConsoleConfig;
use crate::policy::{Policy, PolicyError};

/// Which kind of backend a console runs on (`console.backend`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BackendKind {
    /// The built-in dVRK simulator.
    #[default]
    Sim,
    /// The real dVRK over ROS 2 (CRTK topics).
    Dvrk,
    /// A recorded session log, replayed.
    Replay,
}

impl BackendKind {
    /// Every kind.
    pub const ALL: [BackendKind; 3] = [BackendKind::Sim, BackendKind::Dvrk, BackendKind::Replay];

    /// The configuration's spelling.
    pub fn id(self) -> &'static str {
        match self {
            BackendKind::Sim => "sim",
            BackendKind::Dvrk => "dvrk",
            BackendKind::Replay => "replay",
        }
    }
}

impl fmt::Display for BackendKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.id())
    }
}

/// A task's identifier (`needle_handover`): the scene, the default policy and the labels a
/// recording carries. Which ids exist is the backend's to say ([`BackendFactory::tasks`]).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct TaskId(pub String);

impl TaskId {
    /// The id as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl From<&str> for TaskId {
    fn from(id: &str) -> TaskId {
        TaskId(id.to_owned())
    }
}

impl fmt::Display for TaskId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// A task a backend offers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TaskInfo {
    /// Its id.
    pub id: TaskId,
    /// What the operator sees (`Needle handover`).
    pub label: String,
}

/// The task's success detector, read once.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TaskReport {
    /// Whether the task is done.
    pub success: bool,
    /// What the detector measured.
    pub detail: String,
}

/// A backend's own expert: a policy that emits chunks from what only the backend knows (the
/// simulator's scripted expert reads the true scene).
pub trait ExpertSource: Send + Sync {
    /// What the policy picker shows.
    fn label(&self) -> String;
    /// The expert in `representation`, ready to answer queries.
    fn load(&self, representation: ActionRepresentation) -> Result<Box<dyn Policy>, PolicyError>;
}

/// The task's success on the live scene, where the backend can tell (the simulator's truth;
/// a real robot cannot).
pub trait SceneProbe: Send + Sync {
    /// The detector on the scene as it is now; `None` if the backend could not tell in time.
    fn task_success(&self) -> Option<TaskReport>;
}

/// What a factory hands over for one task.
pub struct StartedBackend {
    /// The robot.
    pub backend: Box<dyn RobotBackend>,
    /// Its cameras (the four feeds, or those it has).
    pub cameras: Vec<Box<dyn CameraSource>>,
    /// Its expert policy, if it has one.
    pub expert: Option<Arc<dyn ExpertSource>>,
    /// Its probe of the live task, if it has one.
    pub scene: Option<Arc<dyn SceneProbe>>,
}

/// What a factory is asked for.
pub struct BackendRequest<'a> {
    /// The task.
    pub task: &'a TaskId,
    /// The whole console configuration (each factory reads its own section).
    pub config: &'a ConsoleConfig,
    /// The control clock.
    pub clock: Arc<dyn Clock>,
}

/// Why a backend did not start.
#[derive(Debug, Error)]
pub enum FactoryError {
    /// The configuration names a kind this console was not built with.
    #[error("`console.backend = \"{kind}\"`: this console has no {kind} backend (it has: {built})")]
    NotBuilt {
        /// The kind asked for.
        kind: BackendKind,
        /// The kinds it has, comma-separated.
        built: String,
    },
    /// The backend has no such task.
    #[error("the {kind} backend has no task `{task}` (it has: {known})")]
    UnknownTask {
        /// The backend.
        kind: BackendKind,
        /// The task asked for.
        task: TaskId,
        /// Its tasks, comma-separated.
        known: String,
    },
    /// The backend could not start.
    #[error("the {kind} backend did not start: {source}")]
    Start {
        /// The backend.
        kind: BackendKind,
        /// Why.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

/// Makes a backend of one kind.
pub trait BackendFactory: Send + Sync {
    /// Its kind.
    fn kind(&self) -> BackendKind;
    /// Whether its robot is simulated: nothing physical moves. Only then may the headless
    /// runner hold a simulated deadman (it presses again by itself after every hold). A
    /// backend that does not say so is treated as a real robot.
    fn is_simulated(&self) -> bool {
        false
    }
    /// The tasks it offers, in the order the screen lists them.
    fn tasks(&self) -> Vec<TaskInfo>;
    /// Starts the backend for `request.task`.
    fn start(&self, request: &BackendRequest<'_>) -> Result<StartedBackend, FactoryError>;

    /// The task, checked against [`BackendFactory::tasks`].
    fn check_task(&self, task: &TaskId) -> Result<(), FactoryError> {
        let tasks = self.tasks();
        if tasks.iter().any(|t| &t.id == task) {
            return Ok(());
        }
        Err(FactoryError::UnknownTask {
            kind: self.kind(),
            task: task.clone(),
            known: tasks
                .iter()
                .map(|t| t.id.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        })
    }
}

/// The factories a console was built with, one per kind.
#[derive(Clone, Default)]
pub struct Backends {
    factories: Vec<Arc<dyn BackendFactory>>,
}

impl Backends {
    /// No backend yet.
    pub fn new() -> Backends {
        Backends::default()
    }

    /// Adds (or replaces) the factory of its kind.
    #[must_use]
    pub fn with(mut self, factory: Arc<dyn BackendFactory>) -> Backends {
        self.factories.retain(|f| f.kind() != factory.kind());
        self.factories.push(factory);
        self
    }

    /// The factory of `kind`.
    pub fn get(&self, kind: BackendKind) -> Result<Arc<dyn BackendFactory>, FactoryError> {
        self.factories
            .iter()
            .find(|f| f.kind() == kind)
            .cloned()
            .ok_or_else(|| FactoryError::NotBuilt {
                kind,
                built: self
                    .factories
                    .iter()
                    .map(|f| f.kind().id())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }
}
