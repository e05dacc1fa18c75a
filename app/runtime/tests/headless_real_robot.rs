//! The headless runner holds a simulated deadman that presses again by itself after every
//! hold: on a backend that does not say it is simulated it refuses, before starting it.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};

use srt_core::representation::ActionRepresentation;
use srt_core::time::{Clock, MonotonicClock};
use srt_runtime::config::ConsoleConfig;
use srt_runtime::factory::{
    BackendFactory, BackendKind, BackendRequest, FactoryError, StartedBackend, TaskId, TaskInfo,
};
use srt_runtime::headless::{HeadlessError, HeadlessOptions, run};
use srt_runtime::messages::PolicySource;
use srt_runtime::pipeline::PipelineSettings;
use srt_runtime::session_log::SessionLog;

/// A real robot's factory (it does not claim to be simulated); records whether it started.
struct RealRobot {
    started: AtomicBool,
}

impl BackendFactory for RealRobot {
    fn kind(&self) -> BackendKind {
        BackendKind::Dvrk
    }
    fn tasks(&self) -> Vec<TaskInfo> {
        vec![TaskInfo {
            id: TaskId::from("tissue_lift"),
            label: "Tissue lift".to_owned(),
        }]
    }
    fn start(&self, _request: &BackendRequest<'_>) -> Result<StartedBackend, FactoryError> {
        self.started.store(true, Ordering::SeqCst);
        panic!("the headless runner started a real robot");
    }
}

#[test]
fn headless_refuses_a_backend_that_is_not_simulated_without_starting_it() {
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let (events, _rx) = mpsc::sync_channel(16);
    let factory = Arc::new(RealRobot {
        started: AtomicBool::new(false),
    });
    let settings = PipelineSettings {
        config: ConsoleConfig::default(),
        clock: clock.clone(),
        events,
        factory: factory.clone(),
    };
    let log = SessionLog::start(None, clock).unwrap();
    let result = run(
        &settings,
        &log,
        &TaskId::from("tissue_lift"),
        &HeadlessOptions {
            policy: PolicySource::Scripted {
                representation: ActionRepresentation::HybridRelative,
            },
            duration_s: 1.0,
            hold_s: 0.5,
        },
    );
    match result {
        Err(e @ HeadlessError::NotSimulated(_)) => {
            let text = e.to_string();
            assert!(text.contains("the `dvrk` backend is not one"), "{text}");
        }
        other => panic!("not refused: {:?}", other.err()),
    }
    assert!(!factory.started.load(Ordering::SeqCst));
}
