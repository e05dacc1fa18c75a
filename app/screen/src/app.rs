//! The operator's screen. It renders snapshots of the control loop, the cameras and
//! inference, and sends requests; it holds no safety authority. The deadman sources it owns
//! (the space bar and the on-screen hold control) are sent as heartbeats every frame, so a
//! frozen GUI stops motion by itself.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc::{self, Receiver, TryRecvError};

use egui::{ColorImage, TextureHandle, TextureOptions, Ui};
use srt_core::camera::CameraId;
use srt_core::frames::ArmId;
use srt_core::representation::ActionRepresentation;
use srt_core::safety::{DeadmanSample, DeadmanSource, GateState, Request, SafetyEvent};
use srt_core::time::Timestamp;
use srt_widgets::{FeedImage, FeedLayers, FeedProjection, theme};

use srt_runtime::bus::lock;
use srt_runtime::control::ControlHandles;
use srt_runtime::factory::{TaskId, TaskInfo};
use srt_runtime::gamepad::{GamepadConfig, GamepadThread};
use srt_runtime::messages::{ControlMessage, ControlSnapshot, InferenceStatus, PolicySource};
use srt_runtime::pipeline::{Pipeline, PipelineSettings};
use srt_runtime::policy::find_bundles;
use srt_runtime::session_log::SessionLog;
use srt_runtime::teleop::{Teleop, TeleopInput, TeleopSpeeds};

use crate::command::UiCommand;
use crate::model::{
    FeedModel, PolicyEntry, PolicyEntrySource, ScreenModel, ViewState, arm_readiness,
    selected_source, task_switch_allowed, teleop_allowed,
};
use crate::views;

/// GUI timing, for the frame-time benchmark.
#[derive(Debug, Clone, Default)]
pub struct FrameTimes {
    /// Recent `ui` durations, seconds (up to 1000).
    pub recent_s: std::collections::VecDeque<f64>,
}

/// The console's screen and what it owns.
pub struct ConsoleApp {
    settings: PipelineSettings,
    log: SessionLog,
    pipeline: Option<Pipeline>,
    switching: Option<Receiver<Result<Pipeline, String>>>,
    /// The tasks the backend offers.
    tasks: Vec<TaskInfo>,
    startup_error: Option<String>,
    task: TaskId,
    representation: ActionRepresentation,
    policies: Vec<PolicyEntry>,
    /// What the last "Open bundles" found.
    open_result: Option<Result<usize, String>>,
    policy_index: usize,
    /// What was last asked of inference, to reload only on a change.
    requested: Option<PolicySource>,
    textures: [Option<(TextureHandle, u64)>; 4],
    layers: FeedLayers,
    /// The on-screen deadman, as the last drawn frame found it.
    on_screen_held: bool,
    teleop_arm: ArmId,
    teleop: Teleop,
    teleop_speeds: TeleopSpeeds,
    /// A right-drag on a feed this frame, points (teleoperation in the image plane).
    drag_points: egui::Vec2,
    /// What only the views keep (text being typed).
    view: ViewState,
    message_error: Option<String>,
    /// GUI frame durations.
    pub frame_times: FrameTimes,
    /// Whether the theme has been applied to the context.
    themed: bool,
    /// The gamepad (deadman source and teleoperation input), or why there is none.
    gamepad: Result<GamepadThread, String>,
    /// Where the gamepad's deadman samples go: the current pipeline's control loop.
    gamepad_sink: Arc<std::sync::Mutex<Option<ControlHandles>>>,
    /// Frames older than this show as stale (the gate's freshness limit), seconds.
    stale_after_s: f64,
}

impl ConsoleApp {
    /// A console over `pipeline` (already started for `task`), logging to `log`.
    pub fn new(
        settings: PipelineSettings,
        log: SessionLog,
        pipeline: Result<Pipeline, String>,
        task: TaskId,
        extra_policy_dirs: &[PathBuf],
    ) -> ConsoleApp {
        let mut dirs = settings.config.policies.dirs.clone();
        dirs.extend(extra_policy_dirs.iter().cloned());
        let mut policies = Vec::new();
        if let Some(expert) = pipeline.as_ref().ok().and_then(|p| p.expert.as_ref()) {
            policies.push(PolicyEntry {
                label: expert.label(),
                source: PolicyEntrySource::Scripted,
            });
        }
        policies.extend(find_bundles(&dirs).into_iter().map(bundle_entry));
        let tasks = settings.factory.tasks();
        let (pipeline, startup_error) = match pipeline {
            Ok(p) => (Some(p), None),
            Err(e) => (None, Some(e)),
        };
        log.note(format!("console started on task {task}"));
        let settings_stale_after_s = settings.config.safety_config().max_frame_age_s;
        let gamepad_sink = Arc::new(std::sync::Mutex::new(
            pipeline.as_ref().map(|p| p.control.clone()),
        ));
        let gamepad = start_gamepad(&settings, &gamepad_sink);
        match &gamepad {
            Ok(_) => log.note("gamepad input started"),
            Err(e) => log.note(format!("no gamepad input: {e}")),
        }
        ConsoleApp {
            representation: settings.config.console.representation,
            settings,
            log,
            pipeline,
            switching: None,
            tasks,
            startup_error,
            task,
            policies,
            policy_index: 0,
            open_result: None,
            requested: None,
            textures: Default::default(),
            layers: FeedLayers::default(),
            on_screen_held: false,
            teleop_arm: ArmId::Psm1,
            teleop: Teleop::default(),
            teleop_speeds: TeleopSpeeds::default(),
            drag_points: egui::Vec2::ZERO,
            view: ViewState::default(),
            message_error: None,
            frame_times: FrameTimes::default(),
            themed: false,
            stale_after_s: settings_stale_after_s,
            gamepad,
            gamepad_sink,
        }
    }

    /// Starts everything for `config`: the session log and the control record (in `log_dir`, or memory only and no record), the
    /// simulator pipeline for `config.console.task`, and the screen over them. A pipeline that
    /// fails to start is shown on the screen, not returned.
    pub fn launch(
        config: srt_runtime::config::ConsoleConfig,
        clock: Arc<dyn srt_core::time::Clock>,
        factory: Arc<dyn srt_runtime::factory::BackendFactory>,
        log_dir: Option<&std::path::Path>,
        extra_policy_dirs: &[PathBuf],
    ) -> Result<ConsoleApp, srt_runtime::session_log::LogError> {
        let log = SessionLog::start(log_dir, Arc::clone(&clock))?;
        // The control record goes next to the session log, or nowhere when there is none
        // (not into the configured directory behind the caller's back).
        let mut config = config;
        config.console.log_dir = log_dir
            .map(std::path::Path::to_path_buf)
            .unwrap_or_default();
        let task = config.console.task.clone();
        let settings = PipelineSettings {
            config,
            clock,
            events: log.event_sender(),
            factory,
        };
        let pipeline = Pipeline::start(&settings, &task).map_err(|e| e.to_string());
        Ok(ConsoleApp::new(
            settings,
            log,
            pipeline,
            task,
            extra_policy_dirs,
        ))
    }

    /// The running pipeline, if any.
    pub fn pipeline(&self) -> Option<&Pipeline> {
        self.pipeline.as_ref()
    }

    /// The session log.
    pub fn log(&self) -> &SessionLog {
        &self.log
    }

    /// Selects the policy entry whose label contains `text` (for command-line choices).
    pub fn select_policy(&mut self, text: &str) -> bool {
        match self.policies.iter().position(|p| p.label.contains(text)) {
            Some(i) => {
                self.policy_index = i;
                true
            }
            None => false,
        }
    }

    /// Adds the bundles found in `dir` (itself a bundle, or a directory of them) to the policy
    /// list; returns how many were new.
    fn add_bundles(&mut self, dir: &std::path::Path) -> Result<usize, String> {
        let found = find_bundles(&[dir.to_path_buf()]);
        if found.is_empty() {
            return Err(format!(
                "no bundle (a directory with {}) in {}",
                srt_policy::manifest::MANIFEST_FILE,
                dir.display()
            ));
        }
        let mut added = 0;
        for bundle in found {
            let known = self
                .policies
                .iter()
                .any(|p| p.source == PolicyEntrySource::Bundle(bundle.clone()));
            if !known {
                self.policies.push(bundle_entry(bundle));
                added += 1;
            }
        }
        self.log
            .note(format!("opened {}: {added} new bundle(s)", dir.display()));
        Ok(added)
    }

    fn send(&mut self, message: ControlMessage) {
        if let Some(p) = &self.pipeline
            && let Err(e) = p.control.send(message)
        {
            self.message_error = Some(e.to_string());
        }
    }

    /// The console's clock (the control loop's).
    pub fn clock(&self) -> &Arc<dyn srt_core::time::Clock> {
        &self.settings.clock
    }

    fn now(&self) -> Timestamp {
        self.settings.clock.now()
    }

    fn selected_source(&self) -> PolicySource {
        selected_source(&self.policies, self.policy_index, self.representation)
    }

    /// The gate's state now (Disconnected without a pipeline).
    fn gate_state(&self) -> GateState {
        self.pipeline
            .as_ref()
            .map_or(GateState::Disconnected, |p| p.control.snapshot().gate.state)
    }

    /// Loads the selected policy into inference when the selection changed.
    fn sync_policy(&mut self, engaged: bool) {
        if engaged {
            return;
        }
        let wanted = self.selected_source();
        if self.requested.as_ref() != Some(&wanted)
            && let Some(p) = &self.pipeline
        {
            self.log.note(format!("loading policy {wanted:?}"));
            p.inference.load(wanted.clone());
            self.requested = Some(wanted);
        }
    }

    fn switch_task(&mut self, task: TaskId) {
        if self.switching.is_some() || task == self.task {
            return;
        }
        self.log.note(format!("switching task to {task}"));
        let (tx, rx) = mpsc::sync_channel(1);
        let settings = self.settings.clone();
        // Building a scene takes a moment; the old pipeline keeps running meanwhile.
        let spawned = std::thread::Builder::new()
            .name("srt-task-switch".to_owned())
            .spawn({
                let task = task.clone();
                move || {
                    let result = Pipeline::start(&settings, &task).map_err(|e| format!("{e}"));
                    let _ = tx.send(result);
                }
            });
        match spawned {
            Ok(_) => {
                self.switching = Some(rx);
                self.task = task;
            }
            Err(e) => self.startup_error = Some(format!("cannot switch task: {e}")),
        }
    }

    /// Swaps in a pipeline built for a new task, only while the current one is Idle (or
    /// has no robot): a task switch never tears down a pipeline that is moving the robot.
    /// Stopping the old pipeline holds its arms and logs it (the control loop's last act).
    fn poll_switch(&mut self, state: GateState) {
        let Some(rx) = &self.switching else { return };
        match rx.try_recv() {
            Ok(Ok(pipeline)) => {
                if !task_switch_allowed(state) {
                    self.log.note(format!(
                        "task switch to {} cancelled: the console is {state}",
                        pipeline.task
                    ));
                    if let Some(p) = &self.pipeline {
                        self.task = p.task.clone();
                    }
                    let _ = std::thread::Builder::new()
                        .name("srt-pipeline-drop".to_owned())
                        .spawn(move || drop(pipeline));
                    self.switching = None;
                    return;
                }
                *lock(&self.gamepad_sink) = Some(pipeline.control.clone());
                if let Some(old) = self.pipeline.replace(pipeline) {
                    self.log.note(format!(
                        "stopping the {} pipeline (its arms hold)",
                        old.task
                    ));
                    // Joining the old threads may take a query's time: not on the GUI thread.
                    let _ = std::thread::Builder::new()
                        .name("srt-pipeline-drop".to_owned())
                        .spawn(move || drop(old));
                }
                self.textures = Default::default();
                self.requested = None;
                self.switching = None;
                self.startup_error = None;
            }
            Ok(Err(e)) => {
                self.startup_error = Some(e);
                self.switching = None;
            }
            Err(TryRecvError::Empty) => {}
            Err(TryRecvError::Disconnected) => self.switching = None,
        }
    }

    fn upload_textures(&mut self, ui: &Ui) {
        let Some(p) = &self.pipeline else { return };
        for (i, camera) in CameraId::ALL.into_iter().enumerate() {
            let Some(frame) = p.feeds.frame(camera) else {
                continue;
            };
            if self.textures[i]
                .as_ref()
                .is_some_and(|(_, seq)| *seq == frame.sequence)
            {
                continue;
            }
            let size = [frame.width_px as usize, frame.height_px as usize];
            let image = match frame.format {
                srt_core::camera::PixelFormat::Rgb8 => ColorImage::from_rgb(size, &frame.pixels),
                srt_core::camera::PixelFormat::Rgba8 => {
                    ColorImage::from_rgba_unmultiplied(size, &frame.pixels)
                }
            };
            match &mut self.textures[i] {
                Some((texture, seq)) => {
                    texture.set(image, TextureOptions::LINEAR);
                    *seq = frame.sequence;
                }
                None => {
                    let texture =
                        ui.ctx()
                            .load_texture(camera.feature_name(), image, TextureOptions::LINEAR);
                    self.textures[i] = Some((texture, frame.sequence));
                }
            }
        }
    }

    /// Draws one frame of the console: builds the [`ScreenModel`] from the pipeline, draws
    /// the views, then applies what they asked for and sends this screen's deadman
    /// heartbeats.
    pub fn ui(&mut self, ui: &mut Ui) {
        let started = std::time::Instant::now();
        if !self.themed {
            theme::apply(ui.ctx());
            self.themed = true;
        }
        // Live video: always draw the next frame.
        ui.ctx().request_repaint();
        self.upload_textures(ui);

        let control: Option<Arc<ControlSnapshot>> =
            self.pipeline.as_ref().map(|p| p.control.snapshot());
        let inference: InferenceStatus = self
            .pipeline
            .as_ref()
            .map(|p| p.inference.status())
            .unwrap_or_default();
        let state = control
            .as_ref()
            .map_or(GateState::Disconnected, |s| s.gate.state);
        self.poll_switch(state);
        self.sync_policy(state.policy_engaged());

        // The keyboard deadman: the space bar, unless a text field has the keyboard.
        let typing = ui.ctx().text_edit_focused();
        let space_held = !typing && ui.input(|i| i.key_down(egui::Key::Space));
        if !typing {
            // The space bar is the deadman, never a click on whichever button has focus.
            ui.input_mut(|i| i.consume_key(egui::Modifiers::NONE, egui::Key::Space));
        }

        // Drawn under the log's lock (no copy of thousands of events per frame); only the
        // log writer waits on it, never the control loop. Released before acting.
        let recent = self.log.recent();
        let commands = {
            let mut recent = lock(&recent);
            let model = self.model(control.clone(), inference, recent.events.make_contiguous());
            views::screen(&model, &mut self.view, ui)
        };
        // Only a hold control that was drawn, and pressed, this frame holds.
        self.on_screen_held = false;
        for command in commands {
            self.apply(command);
        }

        let now = self.now();
        self.teleoperate(ui, typing, state, control.as_deref(), now);

        // Heartbeats for the sources this screen owns, every frame, held or not.
        let samples = [
            DeadmanSample {
                source: DeadmanSource::Keyboard,
                held: space_held,
                sampled_at: now,
            },
            DeadmanSample {
                source: DeadmanSource::OnScreen,
                held: self.on_screen_held,
                sampled_at: now,
            },
        ];
        for sample in samples {
            self.send(ControlMessage::Deadman(sample));
        }
        let times = &mut self.frame_times.recent_s;
        if times.len() >= 1000 {
            times.pop_front();
        }
        times.push_back(started.elapsed().as_secs_f64());
    }

    /// This frame's model: the pipeline's snapshots and the screen's own selections.
    fn model<'e>(
        &self,
        control: Option<Arc<ControlSnapshot>>,
        inference: InferenceStatus,
        events: &'e [SafetyEvent],
    ) -> ScreenModel<'e> {
        let now = self.now();
        ScreenModel {
            now,
            control,
            inference,
            feeds: std::array::from_fn(|i| self.feed_model(i, now)),
            events,
            tasks: self.tasks.clone(),
            task: self.task.clone(),
            switching_task: self.switching.is_some(),
            startup_error: self.startup_error.clone(),
            policies: self.policies.clone(),
            policy_index: self.policy_index,
            representation: self.representation,
            open_result: self.open_result.clone(),
            layers: self.layers,
            teleop_arm: self.teleop_arm,
            teleop_engaged: self.teleop.engaged(),
            gamepad: match &self.gamepad {
                Ok(pad) => Ok(pad.state().summary()),
                Err(e) => Err(e.clone()),
            },
            message_error: self.message_error.clone(),
            log_path: self.log.path().map(std::path::Path::to_path_buf),
            record: self.pipeline.as_ref().and_then(Pipeline::record_health),
            stale_after_s: self.stale_after_s,
        }
    }

    /// Feed `index` of [`CameraId::ALL`]: its uploaded texture and its newest frame's facts.
    fn feed_model(&self, index: usize, now: Timestamp) -> FeedModel {
        let image = self.textures[index].as_ref().map(|(t, _)| FeedImage {
            texture: t.id(),
            size_px: [
                t.size()[0].try_into().unwrap_or(0),
                t.size()[1].try_into().unwrap_or(0),
            ],
        });
        let (Some(p), Some(camera)) = (&self.pipeline, CameraId::ALL.get(index)) else {
            return FeedModel {
                image,
                ..FeedModel::default()
            };
        };
        let feed = p.feeds.get(*camera);
        let frame = feed.frame.as_ref();
        FeedModel {
            image,
            age_s: frame.map(|f| now.seconds_since(f.captured_at)),
            fps: feed.fps,
            projection: frame.and_then(|f| match (f.intrinsics, f.endoscope_from_camera) {
                (Some(intrinsics), Some(endoscope_from_camera)) => Some(FeedProjection {
                    intrinsics,
                    camera_from_action: endoscope_from_camera.inverse(),
                }),
                _ => None,
            }),
            error: feed.error,
        }
    }

    /// Acts on one request from the screen: the one place where the screen changes the
    /// pipeline or its own selections. The rules are checked again against the pipeline's
    /// state now, not the frame that drew the control.
    pub fn apply(&mut self, command: UiCommand) {
        match command {
            UiCommand::Arm => self.arm(),
            UiCommand::Disarm => self.send(ControlMessage::Gate(Request::Disarm)),
            UiCommand::Stop => self.send(ControlMessage::Gate(Request::EmergencyStop)),
            UiCommand::AcknowledgeFault => {
                self.send(ControlMessage::Gate(Request::AcknowledgeFault));
            }
            UiCommand::ArmCommand { arm, command } => {
                self.send(ControlMessage::Arm { arm, command });
            }
            UiCommand::SelectPolicy(index) => {
                // The picker is locked while a policy is engaged: what is armed stays selected.
                if index < self.policies.len() && !self.gate_state().policy_engaged() {
                    self.policy_index = index;
                }
            }
            UiCommand::SelectTask(task) => {
                let state = self.gate_state();
                if task_switch_allowed(state) {
                    self.switch_task(task);
                } else {
                    self.log.note(format!(
                        "task switch to {task} refused: the console is {state}"
                    ));
                }
            }
            UiCommand::OpenBundles(dir) => self.open_result = Some(self.add_bundles(&dir)),
            UiCommand::SelectRepresentation(representation) => {
                if !self.gate_state().policy_engaged() {
                    self.representation = representation;
                }
            }
            UiCommand::SetLayers(layers) => self.layers = layers,
            UiCommand::SelectTeleopArm(arm) => self.teleop_arm = arm,
            UiCommand::OnScreenDeadman { held } => self.on_screen_held = held,
            UiCommand::FeedDrag { delta_points } => self.drag_points += delta_points,
        }
    }

    /// Arms the loaded policy, only if it is the selected one and the gate is Idle now.
    fn arm(&mut self) {
        if self.switching.is_some() {
            self.log
                .note(format!("ARM not sent: {}", crate::model::SWITCHING));
            return;
        }
        let Some(p) = &self.pipeline else { return };
        let state = p.control.snapshot().gate.state;
        let status = p.inference.status();
        let messages = match arm_readiness(state, &status, &self.selected_source()) {
            Ok(loaded) => [
                ControlMessage::SetExecution(loaded.execution),
                ControlMessage::Gate(Request::Arm(loaded.info.clone())),
            ],
            Err(why) => {
                self.log.note(format!("ARM not sent: {why}"));
                return;
            }
        };
        for message in messages {
            self.send(message);
        }
    }

    /// Keyboard and mouse teleoperation of the selected arm, only while no policy is armed:
    /// hold C (the clutch); W/S up/down and A/D left/right in the image, R/F in/out, E/Q
    /// open/close the jaw; or drag with the right button on a feed (dragging is the clutch).
    fn teleoperate(
        &mut self,
        ui: &Ui,
        typing: bool,
        state: GateState,
        snapshot: Option<&ControlSnapshot>,
        now: Timestamp,
    ) {
        use egui::Key;
        let drag = std::mem::take(&mut self.drag_points);
        let key = |k: Key| !typing && ui.input(|i| i.key_down(k));
        let axis = |plus: Key, minus: Key| {
            f64::from(u8::from(key(plus))) - f64::from(u8::from(key(minus)))
        };
        if !typing {
            if key(Key::Num1) {
                self.apply(UiCommand::SelectTeleopArm(ArmId::Psm1));
            } else if key(Key::Num2) {
                self.apply(UiCommand::SelectTeleopArm(ArmId::Psm2));
            }
        }
        let pad = self
            .gamepad
            .as_ref()
            .map(GamepadThread::state)
            .unwrap_or_default();
        let pad_on = pad.connected.is_some() && pad.clutch;
        let stick = |v: f32| if pad_on { f64::from(v) } else { 0.0 };
        let input = TeleopInput {
            clutch: teleop_allowed(state) && (key(Key::C) || drag != egui::Vec2::ZERO || pad_on),
            // Sticks: the left moves in the image (its y is up, the camera's y is down), the
            // right's vertical moves in and out.
            velocity: [
                axis(Key::D, Key::A) + stick(pad.left_stick[0]),
                axis(Key::S, Key::W) - stick(pad.left_stick[1]),
                axis(Key::R, Key::F) + stick(pad.right_stick[1]),
            ],
            displacement_m: [
                f64::from(drag.x) * self.teleop_speeds.drag_m_per_point,
                f64::from(drag.y) * self.teleop_speeds.drag_m_per_point,
                0.0,
            ],
            jaw: axis(Key::E, Key::Q) + f64::from(u8::from(pad_on && pad.jaw_open))
                - f64::from(u8::from(pad_on && pad.jaw_close)),
        };
        let robot = snapshot.and_then(|s| s.robot.as_ref());
        if let Some(goal) =
            self.teleop
                .update(self.teleop_arm, &input, &self.teleop_speeds, robot, now)
        {
            self.send(ControlMessage::Teleop(goal));
        }
    }
}

/// A picker entry for a bundle directory, named after it.
fn bundle_entry(dir: PathBuf) -> PolicyEntry {
    let name = dir
        .file_name()
        .map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into());
    PolicyEntry {
        label: format!("Bundle: {name}"),
        source: PolicyEntrySource::Bundle(dir),
    }
}

/// Starts the gamepad thread; its deadman samples go to whichever pipeline is current.
fn start_gamepad(
    settings: &PipelineSettings,
    sink: &Arc<std::sync::Mutex<Option<ControlHandles>>>,
) -> Result<GamepadThread, String> {
    let config = GamepadConfig::with_button_name(&settings.config.deadman.gamepad_button)
        .map_err(|e| e.to_string())?;
    let sink = Arc::clone(sink);
    GamepadThread::spawn(
        move |sample| {
            if let Some(handles) = lock(&sink).as_ref() {
                // A full queue drops one heartbeat; the next follows within a poll period.
                let _ = handles.send(ControlMessage::Deadman(sample));
            }
        },
        Arc::clone(&settings.clock),
        config,
    )
    .map_err(|e| e.to_string())
}
