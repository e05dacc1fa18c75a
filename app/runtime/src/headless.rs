//! The console without a window: load a policy, arm it, hold a simulated deadman for a
//! while, and report what happened. `srt-console --headless` prints the report; evaluation
//! builds on the same runner.

use std::time::{Duration, Instant};

use serde::Serialize;
use srt_core::frames::{ArmId, translation_distance_m};
use srt_core::safety::{DeadmanSample, EventKind, GateState, HoldReason, Request};
use thiserror::Error;

use crate::bus::lock;
use crate::factory::TaskId;
use crate::messages::{ControlMessage, NotListening, PolicySource};
use crate::pipeline::{Pipeline, PipelineError, PipelineSettings};
use crate::session_log::SessionLog;

/// How a headless run goes.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadlessOptions {
    /// The policy to load and arm.
    pub policy: PolicySource,
    /// How long to run, seconds.
    pub duration_s: f64,
    /// How long the simulated deadman is held after arming, seconds.
    pub hold_s: f64,
}

/// Why a headless run could not report.
#[derive(Debug, Error)]
pub enum HeadlessError {
    /// A setting out of range.
    #[error("{0}")]
    Options(String),
    /// The pipeline did not start.
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    /// The policy did not load.
    #[error("the policy was rejected: {0}")]
    Rejected(String),
    /// Something did not happen in time.
    #[error("{0}")]
    Timeout(&'static str),
    /// The control loop stopped listening.
    #[error(transparent)]
    Control(#[from] NotListening),
    /// The backend is not a simulation: a simulated deadman never drives a robot.
    #[error(
        "the headless runner holds a simulated deadman, so it runs only on a simulated robot; \
the `{0}` backend is not one (use backend = \"sim\")"
    )]
    NotSimulated(String),
}

/// What a headless run reports.
#[derive(Debug, Clone, Serialize)]
pub struct HeadlessReport {
    /// The task.
    pub task: String,
    /// The policy's name.
    pub policy: String,
    /// Its representation.
    pub representation: String,
    /// The gate's states in order.
    pub states: Vec<String>,
    /// Whether it ever ran.
    pub reached_running: bool,
    /// The fault it ended in, if any.
    pub fault: Option<String>,
    /// Servo commands sent.
    pub servo_commands: u64,
    /// Hold commands sent.
    pub hold_commands: u64,
    /// How far PSM1 moved, millimetres.
    pub psm1_moved_mm: f64,
    /// How far PSM2 moved, millimetres.
    pub psm2_moved_mm: f64,
    /// Median query latency, milliseconds.
    pub inference_median_ms: f64,
    /// 95th percentile query latency, milliseconds.
    pub inference_p95_ms: f64,
    /// Queries answered.
    pub queries: u64,
    /// Control ticks run.
    pub control_ticks: u64,
    /// The control loop's lateness p99, milliseconds.
    pub control_p99_lateness_ms: f64,
    /// An expert's newest rollout, through the task's detector: a prediction of what
    /// executing its newest chunk (often a preview) would achieve, not the live scene.
    pub task_detail: Option<String>,
    /// The same prediction's verdict.
    pub task_done: Option<bool>,
    /// The task's detector on the live scene at the end of the run, where the backend can
    /// tell; `None`: it cannot, or did not in time.
    pub live_task_success: Option<bool>,
    /// What that detector measured.
    pub live_task_detail: Option<String>,
    /// The session log's file.
    pub session_log: Option<String>,
    /// The control record's file (complete once the run has returned), for
    /// `srt-console replay`.
    pub control_record: Option<String>,
}

fn wait_for<T>(timeout: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if let Some(v) = f() {
            return Some(v);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    None
}

/// The gate's states in order, from the state changes in the session log's recent events
/// (starting from the first change's `from`).
fn logged_states(log: &SessionLog) -> Vec<GateState> {
    let recent = log.recent();
    let recent = lock(&recent);
    let mut states = Vec::new();
    for e in &recent.events {
        if let EventKind::StateChanged { from, to } = &e.kind {
            if states.is_empty() {
                states.push(*from);
            }
            states.push(*to);
        }
    }
    states
}

/// Runs `task` headless on the settings' backend; `log` must be the log the settings'
/// events go to.
pub fn run(
    settings: &PipelineSettings,
    log: &SessionLog,
    task: &TaskId,
    options: &HeadlessOptions,
) -> Result<HeadlessReport, HeadlessError> {
    if !(options.duration_s > 0.0 && options.duration_s < 3600.0) {
        return Err(HeadlessError::Options(format!(
            "--duration-s must be in (0, 3600) s, got {}",
            options.duration_s
        )));
    }
    if !settings.factory.is_simulated() {
        return Err(HeadlessError::NotSimulated(
            settings.factory.kind().to_string(),
        ));
    }
    let mut pipeline = Pipeline::start(settings, task)?;
    pipeline.inference.load(options.policy.clone());
    let loaded = wait_for(Duration::from_secs(60), || {
        let s = pipeline.inference.status();
        if s.loading.is_some() {
            return None;
        }
        Some(
            s.loaded
                .ok_or_else(|| s.rejected.map(|(_, r)| r).unwrap_or_default()),
        )
    })
    .ok_or(HeadlessError::Timeout(
        "the policy did not load within 60 s",
    ))?
    .map_err(HeadlessError::Rejected)?;
    wait_for(Duration::from_secs(10), || {
        (pipeline.control.snapshot().gate.state == GateState::Idle).then_some(())
    })
    .ok_or(HeadlessError::Timeout(
        "the robot did not come up (no Idle within 10 s)",
    ))?;
    wait_for(Duration::from_secs(30), || {
        let times = pipeline.control.camera_times.all();
        loaded
            .info
            .cameras
            .iter()
            .all(|c| times.iter().any(|(t, _)| t == c))
            .then_some(())
    })
    .ok_or(HeadlessError::Timeout(
        "the cameras delivered no frames within 30 s",
    ))?;
    let start_poses = pipeline
        .control
        .snapshot()
        .robot
        .as_ref()
        .map(srt_core::backend::RobotState::measured_poses);
    let send = |m: ControlMessage| pipeline.control.send(m);
    send(ControlMessage::SetExecution(loaded.execution))?;
    send(ControlMessage::Gate(Request::Arm(loaded.info.clone())))?;
    let mut states = vec![];
    let started = Instant::now();
    let sources = settings.config.deadman.sources.clone();
    let mut reached_running = false;
    while started.elapsed().as_secs_f64() < options.duration_s {
        let s = pipeline.control.snapshot();
        let state = s.gate.state;
        if states.last() != Some(&state) {
            states.push(state);
        }
        reached_running |= state == GateState::Running;
        if state == GateState::Fault {
            break;
        }
        // The simulated deadman: held from arming for `hold_s`, every configured source.
        // A hold for any other reason (a stale frame under load) needs a release and a new
        // press, as an operator would give. So does a heartbeat this thread failed to keep
        // (starved for 100 ms): the gate waits for the release and the new press it would
        // need from a surgeon.
        let repress = (state == GateState::Holding
            && !matches!(s.gate.hold_reason, Some(HoldReason::DeadmanReleased))
            && s.gate.deadman_held)
            || !s.gate.awaiting_release.is_empty();
        let held = state != GateState::Idle
            && started.elapsed().as_secs_f64() < options.hold_s
            && !repress;
        let now = settings.clock.now();
        for source in &sources {
            send(ControlMessage::Deadman(DeadmanSample {
                source: *source,
                held,
                sampled_at: now,
            }))?;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let s = pipeline.control.snapshot();
    // The gate's own record of its states: sampling every 20 ms misses a state that lasts a
    // tick (a chunk that faults within 10 ms of Running). Its events reach the log's
    // thread through a channel, so wait for the final state to arrive there.
    let logged = wait_for(Duration::from_millis(500), || {
        let logged = logged_states(log);
        (logged.last() == Some(&s.gate.state)).then_some(logged)
    })
    .unwrap_or_else(|| logged_states(log));
    if logged.len() > 1 {
        states = logged;
    }
    reached_running |= states.contains(&GateState::Running);
    let status = pipeline.inference.status();
    let moved = |arm: ArmId| -> f64 {
        match (&start_poses, &s.robot) {
            (Some(a), Some(b)) => {
                translation_distance_m(a.get(arm), &b.arms.get(arm).measured_camera_from_tool) * 1e3
            }
            _ => 0.0,
        }
    };
    let p99 = s.stats.lateness_quantile_s(0.99);
    // Inference first: an expert's queries and the probe may share the backend's snapshots.
    pipeline.inference.stop();
    let live = pipeline.scene.as_ref().and_then(|p| p.task_success());
    let report = HeadlessReport {
        task: task.to_string(),
        policy: loaded.info.name.clone(),
        representation: loaded.info.representation.id().to_owned(),
        states: states.iter().map(|s| s.label().to_owned()).collect(),
        reached_running,
        fault: s.gate.fault.as_ref().map(ToString::to_string),
        servo_commands: s.servo_commands,
        hold_commands: s.hold_commands,
        psm1_moved_mm: moved(ArmId::Psm1),
        psm2_moved_mm: moved(ArmId::Psm2),
        inference_median_ms: status.latency.median_ms,
        inference_p95_ms: status.latency.p95_ms,
        queries: status.latency.queries,
        control_ticks: s.stats.ticks,
        control_p99_lateness_ms: p99 * 1e3,
        task_detail: status.task_report.as_ref().map(|r| r.detail.clone()),
        task_done: status.task_report.as_ref().map(|r| r.success),
        live_task_success: live.as_ref().map(|r| r.success),
        live_task_detail: live.map(|r| r.detail),
        session_log: log.path().map(|p| p.display().to_string()),
        control_record: pipeline.record_path().map(|p| p.display().to_string()),
    };
    drop(pipeline);
    Ok(report)
}
