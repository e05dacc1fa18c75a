//! The simulator as a [`RobotBackend`]: a named thread steps the simulation in real time at
//! its fixed step and publishes the robot state at 100 Hz; commands reach it through a
//! bounded queue. Nothing here blocks the caller beyond a short mutex hold to copy the
//! latest state.
//!
//! For headless data generation, step the simulation directly instead (as fast as possible,
//! and fully deterministic); this wrapper is for the GUI.
//!
//! A task simulation can also hand out copies of itself ([`SnapshotHandle`]): a
//! [`SnapshotHandle::request`] is answered at the next state publication with a clone of the
//! [`Simulator`] stamped like that state, which a scripted policy
//! ([`crate::scripted_policy`]) queries on another thread. The simulation thread only pays
//! for the clone.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use srt_core::backend::{BackendError, RobotBackend, RobotCommand, RobotState};
use srt_core::camera::{CameraError, CameraFrame, CameraId, CameraSource, PerCamera};
use srt_core::thread::StoppableThread;
use srt_core::time::{Clock, Timestamp};
use srt_render::RendererOptions;

use crate::cameras::{CameraRigConfig, camera_views};
use crate::render::{RenderInput, SimRenderer};
use crate::robot::SimRobot;
use crate::simulator::Simulator;

/// What the backend thread steps: the robot alone, or the robot with its scene.
pub trait SimulationCore: Send + 'static {
    /// Advances one fixed step.
    fn step(&mut self);
    /// The fixed step, seconds.
    fn step_s(&self) -> f64;
    /// Executes one command (refusals are also reported in the next state's arm errors).
    fn command(&mut self, command: RobotCommand) -> Result<(), BackendError>;
    /// The robot state, stamped `measured_at`.
    fn state(&mut self, measured_at: Timestamp) -> RobotState;
    /// What the cameras would see now, if this core has a scene to show.
    fn render_input(&self) -> Option<RenderInput> {
        None
    }
    /// A copy of the whole simulation (it steps exactly as this one would), if this core is
    /// one.
    fn snapshot(&self) -> Option<Simulator> {
        None
    }
}

impl SimulationCore for SimRobot {
    fn step(&mut self) {
        SimRobot::step(self);
    }
    fn step_s(&self) -> f64 {
        self.config().step_s
    }
    fn command(&mut self, command: RobotCommand) -> Result<(), BackendError> {
        SimRobot::command(self, command)
    }
    fn state(&mut self, measured_at: Timestamp) -> RobotState {
        SimRobot::state(self, measured_at)
    }
}

/// A task simulation (robot + scene) seen by the camera rig: what the GUI runs.
pub struct TaskSimulation {
    /// The robot and its scene.
    pub simulator: Simulator,
    /// The cameras.
    pub rig: CameraRigConfig,
}

impl SimulationCore for TaskSimulation {
    fn step(&mut self) {
        self.simulator.step();
    }
    fn step_s(&self) -> f64 {
        self.simulator.robot().config().step_s
    }
    fn command(&mut self, command: RobotCommand) -> Result<(), BackendError> {
        self.simulator.robot_mut().command(command)
    }
    fn state(&mut self, measured_at: Timestamp) -> RobotState {
        self.simulator.robot_mut().state(measured_at)
    }
    fn render_input(&self) -> Option<RenderInput> {
        let robot = self.simulator.robot();
        Some(RenderInput {
            visuals: self.simulator.scene().visuals(),
            world_from_workspace: robot.world_from_workspace(),
            views: camera_views(robot, &self.rig),
        })
    }
    fn snapshot(&self) -> Option<Simulator> {
        Some(self.simulator.clone())
    }
}

/// Settings of the real-time backend.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimBackendConfig {
    /// How often the state is published, seconds (the dVRK publishes at 100 Hz).
    pub state_period_s: f64,
    /// Capacity of the command queue.
    pub command_capacity: usize,
    /// If the simulation falls further behind the clock than this, it skips ahead (and
    /// counts an overrun) rather than racing to catch up, seconds.
    pub max_lag_s: f64,
    /// Camera frame rate, frames per second; 0 renders no cameras.
    pub camera_fps: f64,
    /// Renderer settings for the cameras.
    pub renderer: RendererOptions,
}

impl Default for SimBackendConfig {
    fn default() -> Self {
        SimBackendConfig {
            state_period_s: 0.01,
            command_capacity: 256,
            max_lag_s: 0.25,
            camera_fps: 30.0,
            renderer: RendererOptions::default(),
        }
    }
}

struct Shared {
    latest: Mutex<Option<RobotState>>,
    /// The newest scene capture waiting for the renderer, with its capture time.
    render_input: Mutex<Option<(RenderInput, Timestamp)>>,
    /// The newest rendered frame of each camera.
    frames: PerCamera<Mutex<Option<CameraFrame>>>,
    /// Why the cameras stopped, if they did.
    cameras_ended: Mutex<Option<String>>,
    /// Why the thread ended, if it ended on its own.
    ended: Mutex<Option<String>>,
    overruns: AtomicU64,
    /// Whether a snapshot is wanted at the next state publication.
    snapshot_requested: AtomicBool,
    /// The newest snapshot, stamped like the state published with it.
    snapshot: Mutex<Option<(Simulator, Timestamp)>>,
}

/// Asks the simulation thread for copies of the simulation, from any thread: cloneable and
/// `Send`, obtainable before the backend is boxed as a [`RobotBackend`]. Never blocks beyond
/// a short mutex hold.
#[derive(Clone)]
pub struct SnapshotHandle {
    shared: Arc<Shared>,
}

impl SnapshotHandle {
    /// Asks for a snapshot at the next state publication (at most one state period away).
    /// Requests made before it is taken merge into one.
    pub fn request(&self) {
        self.shared
            .snapshot_requested
            .store(true, Ordering::Release);
    }

    /// The newest snapshot, if one arrived since the last take, with the console-clock time
    /// of its instant: the same stamp as the state published with it (its `received_at`), so
    /// the state's measured poses are the snapshot's. A simulation without a scene (a bare
    /// robot) never answers.
    pub fn take(&self) -> Option<(Simulator, Timestamp)> {
        lock(&self.shared.snapshot).take()
    }
}

impl std::fmt::Debug for SnapshotHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SnapshotHandle")
            .field(
                "requested",
                &self.shared.snapshot_requested.load(Ordering::Relaxed),
            )
            .finish_non_exhaustive()
    }
}

/// The simulator behind the [`RobotBackend`] trait, stepping in real time on its own thread.
pub struct SimBackend {
    shared: Arc<Shared>,
    commands: SyncSender<RobotCommand>,
    thread: StoppableThread,
    render_thread: Option<StoppableThread>,
}

/// One simulated camera, reading the render thread's newest frame.
pub struct SimCamera {
    camera: CameraId,
    shared: Arc<Shared>,
}

impl CameraSource for SimCamera {
    fn camera(&self) -> CameraId {
        self.camera
    }

    fn latest(&mut self) -> Result<Option<CameraFrame>, CameraError> {
        if let Some(reason) = lock(&self.shared.cameras_ended).clone() {
            return Err(CameraError::Stopped {
                camera: self.camera,
                reason,
            });
        }
        Ok(lock(&self.shared.frames[self.camera]).take())
    }
}

impl SimBackend {
    /// Starts the thread `srt-sim` stepping `core` against `clock`.
    pub fn start<C: SimulationCore>(
        core: C,
        clock: Arc<dyn Clock>,
        config: SimBackendConfig,
    ) -> Result<SimBackend, BackendError> {
        let (commands, receiver) = mpsc::sync_channel(config.command_capacity.max(1));
        let shared = Arc::new(Shared {
            latest: Mutex::new(None),
            render_input: Mutex::new(None),
            frames: PerCamera::default(),
            cameras_ended: Mutex::new(None),
            ended: Mutex::new(None),
            overruns: AtomicU64::new(0),
            snapshot_requested: AtomicBool::new(false),
            snapshot: Mutex::new(None),
        });
        let render_thread = if config.camera_fps > 0.0 && core.render_input().is_some() {
            let render_shared = Arc::clone(&shared);
            let options = config.renderer;
            Some(
                StoppableThread::spawn("srt-sim-render", move |stop| {
                    render_loop(options, &render_shared, stop);
                })
                .map_err(|e| BackendError::Disconnected {
                    backend: "simulator".to_owned(),
                    reason: format!("cannot start the camera thread: {e}"),
                })?,
            )
        } else {
            *lock(&shared.cameras_ended) = Some("this simulation renders no cameras".to_owned());
            None
        };
        let thread_shared = Arc::clone(&shared);
        let thread = StoppableThread::spawn("srt-sim", move |stop| {
            run(core, &*clock, &receiver, &thread_shared, config, stop);
        })
        .map_err(|e| BackendError::Disconnected {
            backend: "simulator".to_owned(),
            reason: format!("cannot start the simulator thread: {e}"),
        })?;
        Ok(SimBackend {
            shared,
            commands,
            thread,
            render_thread,
        })
    }

    /// The four cameras, in [`CameraId::ALL`] order.
    pub fn cameras(&self) -> Vec<SimCamera> {
        CameraId::ALL
            .into_iter()
            .map(|camera| SimCamera {
                camera,
                shared: Arc::clone(&self.shared),
            })
            .collect()
    }

    /// A handle that requests and takes snapshots from any thread (see [`SnapshotHandle`]).
    pub fn snapshot_handle(&self) -> SnapshotHandle {
        SnapshotHandle {
            shared: Arc::clone(&self.shared),
        }
    }

    /// Asks for a snapshot at the next state publication; see [`SnapshotHandle::request`].
    pub fn request_snapshot(&self) {
        self.snapshot_handle().request();
    }

    /// The newest snapshot and its stamp; see [`SnapshotHandle::take`].
    pub fn take_snapshot(&self) -> Option<(Simulator, Timestamp)> {
        self.snapshot_handle().take()
    }

    /// How many times the simulation fell too far behind the clock and skipped ahead.
    pub fn overruns(&self) -> u64 {
        self.shared.overruns.load(Ordering::Relaxed)
    }

    /// Stops the simulation thread, as if the robot had been switched off; afterwards
    /// `latest_state` reports a disconnection.
    pub fn stop(&mut self) {
        // Both wind down together, as one switch-off.
        self.thread.request_stop();
        if let Some(thread) = &self.render_thread {
            thread.request_stop();
        }
        if self.thread.stop() {
            *lock(&self.shared.ended) = Some("the simulator thread panicked".to_owned());
        }
        if let Some(thread) = &mut self.render_thread
            && thread.stop()
        {
            *lock(&self.shared.cameras_ended) = Some("the camera thread panicked".to_owned());
        }
    }
}

impl Drop for SimBackend {
    fn drop(&mut self) {
        self.stop();
    }
}

fn lock<T>(mutex: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // A panic while holding the lock cannot leave a state copy half-written.
    mutex.lock().unwrap_or_else(PoisonError::into_inner)
}

fn run<C: SimulationCore>(
    mut core: C,
    clock: &dyn Clock,
    commands: &Receiver<RobotCommand>,
    shared: &Shared,
    config: SimBackendConfig,
    stop: &AtomicBool,
) {
    let step_s = core.step_s();
    let start = clock.now();
    let mut sim_time_s = 0.0;
    let mut next_publish_s = 0.0;
    let camera_period_s = if config.camera_fps > 0.0 {
        1.0 / config.camera_fps
    } else {
        f64::INFINITY
    };
    let mut next_capture_s = 0.0;
    while !stop.load(Ordering::Relaxed) {
        while let Ok(command) = commands.try_recv() {
            // A refusal is already on the arm's error list for the next state.
            let _ = core.command(command);
        }
        let now_s = clock.now().seconds_since(start);
        if now_s - sim_time_s > config.max_lag_s {
            shared.overruns.fetch_add(1, Ordering::Relaxed);
            sim_time_s = now_s - step_s;
        }
        while sim_time_s + step_s <= now_s {
            core.step();
            sim_time_s += step_s;
            if sim_time_s + 1e-9 >= next_publish_s {
                let stamp = start.add_secs_f64(sim_time_s);
                let state = core.state(stamp);
                *lock(&shared.latest) = Some(state);
                next_publish_s = sim_time_s + config.state_period_s;
                // With the state, so that the snapshot's measured poses are the state's.
                if shared.snapshot_requested.swap(false, Ordering::AcqRel)
                    && let Some(simulator) = core.snapshot()
                {
                    *lock(&shared.snapshot) = Some((simulator, stamp));
                }
            }
            if sim_time_s + 1e-9 >= next_capture_s {
                // Only the capture is taken here; rendering happens on its own thread.
                if let Some(input) = core.render_input() {
                    *lock(&shared.render_input) = Some((input, start.add_secs_f64(sim_time_s)));
                }
                next_capture_s = sim_time_s + camera_period_s;
            }
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    *lock(&shared.ended) = Some("the simulator was stopped".to_owned());
}

fn render_loop(options: RendererOptions, shared: &Shared, stop: &AtomicBool) {
    let mut renderer = match SimRenderer::new(options) {
        Ok(r) => r,
        Err(e) => {
            *lock(&shared.cameras_ended) = Some(format!("cannot render the cameras: {e}"));
            return;
        }
    };
    let mut sequence = 0;
    while !stop.load(Ordering::Relaxed) {
        let Some((input, captured_at)) = lock(&shared.render_input).take() else {
            std::thread::sleep(Duration::from_millis(1));
            continue;
        };
        match renderer.render(
            &input.visuals,
            &input.world_from_workspace,
            input.views.as_slice(),
            captured_at,
            sequence,
        ) {
            Ok(frames) => {
                for frame in frames {
                    let camera = frame.camera;
                    *lock(&shared.frames[camera]) = Some(frame);
                }
                sequence += 1;
            }
            Err(e) => {
                *lock(&shared.cameras_ended) = Some(format!("rendering failed: {e}"));
                return;
            }
        }
    }
}

impl RobotBackend for SimBackend {
    fn name(&self) -> &str {
        "simulator"
    }

    fn latest_state(&mut self) -> Result<Option<RobotState>, BackendError> {
        if let Some(reason) = lock(&self.shared.ended).clone() {
            return Err(BackendError::Disconnected {
                backend: "simulator".to_owned(),
                reason,
            });
        }
        Ok(lock(&self.shared.latest).take())
    }

    fn send(&mut self, command: RobotCommand) -> Result<(), BackendError> {
        self.commands.try_send(command).map_err(|e| match e {
            TrySendError::Full(c) => BackendError::Refused {
                arm: c.arm,
                command: c.command.name(),
                reason: "the simulator's command queue is full (it is not keeping up)".to_owned(),
            },
            TrySendError::Disconnected(_) => BackendError::Disconnected {
                backend: "simulator".to_owned(),
                reason: "the simulator thread has ended".to_owned(),
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dvrk_data::DvrkData;
    use crate::error_model::ErrorPreset;
    use crate::model::RobotModel;
    use crate::robot::RobotConfig;
    use srt_core::backend::{ArmCommand, OperatingState};
    use srt_core::frames::{ArmId, Pose, translation_distance_m};
    use srt_core::time::ManualClock;

    fn robot() -> SimRobot {
        let model = RobotModel::from_data(&DvrkData::load_default().unwrap());
        SimRobot::new(model, RobotConfig::with_preset(ErrorPreset::Ideal, 1)).unwrap()
    }

    /// Advances the manual clock in small increments, giving the thread time to follow, until
    /// `done` holds for a fresh state (or a wall-clock timeout).
    fn advance_until(
        backend: &mut SimBackend,
        clock: &ManualClock,
        mut done: impl FnMut(&RobotState) -> bool,
    ) -> RobotState {
        for _ in 0..2000 {
            clock.advance_s(0.01);
            std::thread::sleep(Duration::from_millis(2));
            if let Some(state) = backend.latest_state().unwrap()
                && done(&state)
            {
                return state;
            }
        }
        panic!("condition not reached");
    }

    #[test]
    fn enable_home_and_servo_through_the_thread() {
        let clock = Arc::new(ManualClock::new(Timestamp::from_nanos(1_000_000_000)));
        let mut backend =
            SimBackend::start(robot(), clock.clone(), SimBackendConfig::default()).unwrap();
        let first = advance_until(&mut backend, &clock, |_| true);
        assert_eq!(first.arms.psm1.operating_state, OperatingState::Disabled);
        assert!(first.received_at >= Timestamp::from_nanos(1_000_000_000));

        for arm in ArmId::ALL {
            backend
                .send(RobotCommand {
                    arm,
                    command: ArmCommand::Enable,
                })
                .unwrap();
            backend
                .send(RobotCommand {
                    arm,
                    command: ArmCommand::Home,
                })
                .unwrap();
        }
        let homed = advance_until(&mut backend, &clock, |s| {
            s.arms.iter().all(|(_, a)| a.is_homed && !a.is_busy)
        });
        let start = homed.arms.psm2.measured_camera_from_tool;
        let target = Pose::translation(0.0, 0.01, 0.0) * start;
        backend
            .send(RobotCommand {
                arm: ArmId::Psm2,
                command: ArmCommand::ServoCp {
                    camera_from_tool: target,
                    jaw_rad: 0.1,
                },
            })
            .unwrap();
        let moved = advance_until(&mut backend, &clock, |s| {
            translation_distance_m(&s.arms.psm2.measured_camera_from_tool, &target) < 1e-6
        });
        assert!(moved.received_at > homed.received_at);
    }

    #[test]
    fn refusals_show_up_in_the_state_and_a_stopped_simulator_is_a_disconnection() {
        let clock = Arc::new(ManualClock::new(Timestamp::from_nanos(0)));
        let mut backend =
            SimBackend::start(robot(), clock.clone(), SimBackendConfig::default()).unwrap();
        let state = advance_until(&mut backend, &clock, |_| true);
        backend
            .send(RobotCommand {
                arm: ArmId::Psm1,
                command: ArmCommand::ServoCp {
                    camera_from_tool: state.arms.psm1.measured_camera_from_tool,
                    jaw_rad: 0.0,
                },
            })
            .unwrap();
        let refused = advance_until(&mut backend, &clock, |s| !s.arms.psm1.errors.is_empty());
        assert!(refused.arms.psm1.errors[0].contains("servo_cp refused: arm is disabled"));

        backend.stop();
        let e = backend.latest_state().unwrap_err();
        assert!(matches!(e, BackendError::Disconnected { .. }), "{e}");
        let e = backend
            .send(RobotCommand {
                arm: ArmId::Psm1,
                command: ArmCommand::Enable,
            })
            .unwrap_err();
        assert!(matches!(e, BackendError::Disconnected { .. }), "{e}");
    }

    fn tissue_simulation() -> TaskSimulation {
        let spec = crate::tasks::TaskSpec::default_for(crate::tasks::Task::TissueLift).unwrap();
        TaskSimulation {
            simulator: Simulator::new(RobotConfig::with_preset(ErrorPreset::Ideal, 2), &spec, 2)
                .unwrap(),
            rig: CameraRigConfig::default(),
        }
    }

    fn no_cameras() -> SimBackendConfig {
        SimBackendConfig {
            camera_fps: 0.0,
            ..SimBackendConfig::default()
        }
    }

    /// Advances the clock in steps shorter than a state period until a snapshot arrives;
    /// afterwards the clock stands still, so no later state can be published.
    fn advance_until_snapshot(
        handle: &SnapshotHandle,
        clock: &ManualClock,
    ) -> (Simulator, Timestamp) {
        for _ in 0..2000 {
            clock.advance_s(0.002);
            for _ in 0..50 {
                if let Some(snapshot) = handle.take() {
                    return snapshot;
                }
                std::thread::sleep(Duration::from_micros(200));
            }
        }
        panic!("no snapshot arrived");
    }

    #[test]
    fn a_requested_snapshot_arrives_stamped_like_its_state() {
        fn send_and_clone<T: Send + Sync + Clone + 'static>(_: &T) {}
        let clock = Arc::new(ManualClock::new(Timestamp::from_nanos(0)));
        let mut backend =
            SimBackend::start(tissue_simulation(), clock.clone(), no_cameras()).unwrap();
        let handle = backend.snapshot_handle();
        send_and_clone(&handle);
        advance_until(&mut backend, &clock, |s| s.received_at.as_secs_f64() > 0.1);
        assert!(backend.take_snapshot().is_none(), "nothing was requested");

        // Requested and taken on another thread, as the console's inference thread does.
        let requester = handle.clone();
        let asked = std::thread::spawn(move || requester.request());
        asked.join().unwrap();
        let (snapshot, stamp) = advance_until_snapshot(&handle, &clock);
        let state = backend
            .latest_state()
            .unwrap()
            .expect("the snapshot's state");
        assert_eq!(state.received_at, stamp);
        for arm in ArmId::ALL {
            let measured = snapshot.robot().measured_camera_from_tool(arm);
            let published = state.arms.get(arm).measured_camera_from_tool;
            assert!(
                translation_distance_m(&measured, &published) < 1e-12,
                "{arm}"
            );
        }
        // One request, one answer.
        clock.advance_s(0.05);
        std::thread::sleep(Duration::from_millis(50));
        assert!(handle.take().is_none());

        // A later request is answered later.
        backend.request_snapshot();
        let (later, later_stamp) = advance_until_snapshot(&handle, &clock);
        // Stamps are the console's clock at the snapshot's simulated instant.
        let simulated = later.time_s() - snapshot.time_s();
        let stamped = later_stamp.as_secs_f64() - stamp.as_secs_f64();
        assert!(simulated > 0.0, "{simulated}");
        assert!(
            (simulated - stamped).abs() < 1e-6,
            "simulated {simulated} s apart, stamped {stamped} s apart"
        );
    }

    #[test]
    fn a_bare_robot_makes_no_snapshots() {
        let clock = Arc::new(ManualClock::new(Timestamp::from_nanos(0)));
        let mut backend = SimBackend::start(robot(), clock.clone(), no_cameras()).unwrap();
        backend.request_snapshot();
        advance_until(&mut backend, &clock, |s| s.received_at.as_secs_f64() > 0.1);
        assert!(backend.take_snapshot().is_none());
    }

    #[test]
    fn a_clock_jump_is_skipped_not_raced_and_counted() {
        let clock = Arc::new(ManualClock::new(Timestamp::from_nanos(0)));
        let mut backend =
            SimBackend::start(robot(), clock.clone(), SimBackendConfig::default()).unwrap();
        advance_until(&mut backend, &clock, |_| true);
        clock.advance_s(10.0);
        let state = advance_until(&mut backend, &clock, |s| s.received_at.as_secs_f64() > 10.0);
        assert!(state.received_at.as_secs_f64() < 10.5);
        assert!(backend.overruns() >= 1);
    }
}
