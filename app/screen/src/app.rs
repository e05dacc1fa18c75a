//! The operator's screen. It renders snapshots of the control loop, the cameras and
//! inference, and sends requests; it holds no safety authority. The deadman sources it owns
//! (the space bar and the on-screen hold control) are sent as heartbeats every frame, so a
//! frozen GUI stops motion by itself.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc::{self, Receiver, TryRecvError};

use egui::{ColorImage, TextureHandle, TextureOptions, Ui, vec2};
use srt_core::backend::ArmCommand;
use srt_core::camera::CameraId;
use srt_core::frames::{ArmId, Bimanual, Pose};
use srt_core::representation::ActionRepresentation;
use srt_core::safety::{DeadmanSample, DeadmanSource, GateState, Request};
use srt_core::time::Timestamp;
use srt_widgets::{
    ArmAction, ArmControls, ArmPanel, ArmRequest, CameraFeed, ChunkPath, DeadmanIndicator,
    EventLog, FeedImage, FeedLayers, FeedOverlay, FeedProjection, HoldButton, LatencyStats, Picker,
    PolicyCard, PolicySummary, StateBanner, theme,
};

use srt_runtime::bus::lock;
use srt_runtime::control::ControlHandles;
use srt_runtime::factory::{TaskId, TaskInfo};
use srt_runtime::gamepad::{GamepadConfig, GamepadThread};
use srt_runtime::messages::{
    ControlMessage, ControlSnapshot, DisplayChunk, InferenceStatus, PolicySource,
};
use srt_runtime::pipeline::{Pipeline, PipelineSettings};
use srt_runtime::policy::find_bundles;
use srt_runtime::session_log::SessionLog;
use srt_runtime::teleop::{Teleop, TeleopInput, TeleopSpeeds};

/// One entry of the policy picker.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyEntry {
    /// Shown in the picker.
    pub label: String,
    /// What loading it means.
    pub source: PolicyEntrySource,
}

/// Where a picker entry comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum PolicyEntrySource {
    /// The scripted expert of the current task.
    Scripted,
    /// A bundle directory.
    Bundle(PathBuf),
}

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
    /// The directory typed into "Open bundles", and what adding it found.
    open_dir: String,
    open_result: Option<Result<usize, String>>,
    policy_index: usize,
    /// What was last asked of inference, to reload only on a change.
    requested: Option<PolicySource>,
    textures: [Option<(TextureHandle, u64)>; 4],
    layers: FeedLayers,
    on_screen_held: bool,
    teleop_arm: ArmId,
    teleop: Teleop,
    teleop_speeds: TeleopSpeeds,
    /// A right-drag on a feed this frame, points (teleoperation in the image plane).
    drag_points: egui::Vec2,
    event_filter: String,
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
            open_dir: String::new(),
            open_result: None,
            requested: None,
            textures: Default::default(),
            layers: FeedLayers::default(),
            on_screen_held: false,
            teleop_arm: ArmId::Psm1,
            teleop: Teleop::default(),
            teleop_speeds: TeleopSpeeds::default(),
            drag_points: egui::Vec2::ZERO,
            event_filter: String::new(),
            message_error: None,
            frame_times: FrameTimes::default(),
            themed: false,
            stale_after_s: settings_stale_after_s,
            gamepad,
            gamepad_sink,
        }
    }

    /// Starts everything for `config`: the session log (in `log_dir`, or memory only), the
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
        match self.policies.get(self.policy_index).map(|p| &p.source) {
            Some(PolicyEntrySource::Bundle(dir)) => PolicySource::Bundle { dir: dir.clone() },
            _ => PolicySource::Scripted {
                representation: self.representation,
            },
        }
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

    /// Draws one frame of the console.
    pub fn ui(&mut self, ui: &mut Ui) {
        let started = std::time::Instant::now();
        if !self.themed {
            theme::apply(ui.ctx());
            self.themed = true;
        }
        // Live video: always draw the next frame.
        ui.ctx().request_repaint();
        self.upload_textures(ui);

        let snapshot: Option<Arc<ControlSnapshot>> =
            self.pipeline.as_ref().map(|p| p.control.snapshot());
        let status: InferenceStatus = self
            .pipeline
            .as_ref()
            .map(|p| p.inference.status())
            .unwrap_or_default();
        let state = snapshot
            .as_ref()
            .map_or(GateState::Disconnected, |s| s.gate.state);
        self.poll_switch(state);
        let engaged = state.policy_engaged();
        self.sync_policy(engaged);

        // The keyboard deadman: the space bar, unless a text field has the keyboard.
        let typing = ui.ctx().text_edit_focused();
        let space_held = !typing && ui.input(|i| i.key_down(egui::Key::Space));
        if !typing {
            // The space bar is the deadman, never a click on whichever button has focus.
            ui.input_mut(|i| i.consume_key(egui::Modifiers::NONE, egui::Key::Space));
        }

        egui::Panel::top("banner").show(ui, |ui| self.top_bar(ui, snapshot.as_deref(), &status));
        egui::Panel::left("setup")
            .resizable(true)
            .default_size(300.0)
            .show(ui, |ui| {
                self.setup_panel(ui, engaged, snapshot.as_deref(), &status);
            });
        egui::Panel::right("arms")
            .resizable(true)
            .default_size(260.0)
            .show(ui, |ui| self.arms_panel(ui, snapshot.as_deref()));
        egui::Panel::bottom("log")
            .resizable(true)
            .default_size(150.0)
            .show(ui, |ui| self.log_panel(ui, snapshot.as_deref()));
        egui::CentralPanel::default().show(ui, |ui| {
            self.feeds(ui, snapshot.as_deref(), &status);
        });

        let now = self.now();
        self.teleoperate(ui, typing, state, snapshot.as_deref(), now);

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
                self.teleop_arm = ArmId::Psm1;
            } else if key(Key::Num2) {
                self.teleop_arm = ArmId::Psm2;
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
            clutch: matches!(state, GateState::Idle | GateState::Teleop)
                && (key(Key::C) || drag != egui::Vec2::ZERO || pad_on),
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

    fn top_bar(
        &mut self,
        ui: &mut Ui,
        snapshot: Option<&ControlSnapshot>,
        status: &InferenceStatus,
    ) {
        let Some(snapshot) = snapshot else {
            ui.heading(
                self.startup_error
                    .as_deref()
                    .unwrap_or("Starting the simulator…"),
            );
            return;
        };
        let mut acknowledge = false;
        StateBanner::new(&snapshot.gate)
            .acknowledge(&mut acknowledge)
            .ui(ui);
        if acknowledge {
            self.send(ControlMessage::Gate(Request::AcknowledgeFault));
        }
        let selected = self.selected_source();
        ui.horizontal(|ui| {
            let arm_enabled = if snapshot.gate.state != GateState::Idle {
                Err(format!(
                    "arming needs Idle; the state is {}",
                    snapshot.gate.state
                ))
            } else if let Some((_, reason)) = status
                .rejected
                .as_ref()
                .filter(|(source, _)| *source == selected)
            {
                Err(format!("the selected policy was rejected: {reason}"))
            } else if status.loading.is_some() {
                Err("the policy is still loading".to_owned())
            } else if status.loaded.is_none() {
                Err("no policy is loaded".to_owned())
            } else if status.loaded_source.as_ref() != Some(&selected) {
                // A selection that never loaded: arming must never arm another policy.
                Err("the selected policy is not the loaded one".to_owned())
            } else {
                Ok(())
            };
            let mut request = None;
            ArmControls::new(snapshot.gate.state)
                .arm_enabled(arm_enabled)
                .request(&mut request)
                .ui(ui);
            match request {
                Some(ArmRequest::Arm) => {
                    if let Some(loaded) = &status.loaded {
                        self.send(ControlMessage::SetExecution(loaded.execution));
                        self.send(ControlMessage::Gate(Request::Arm(loaded.info.clone())));
                    }
                }
                Some(ArmRequest::Disarm) => self.send(ControlMessage::Gate(Request::Disarm)),
                Some(ArmRequest::Stop) => self.send(ControlMessage::Gate(Request::EmergencyStop)),
                None => {}
            }
            ui.separator();
            DeadmanIndicator::new(&snapshot.gate.deadman_sources, snapshot.gate.deadman_held)
                .ui(ui);
            if !snapshot.gate.awaiting_release.is_empty() {
                let names: Vec<&str> = snapshot
                    .gate
                    .awaiting_release
                    .iter()
                    .map(|s| s.label())
                    .collect();
                // A lost heartbeat never resumes by itself: say what the surgeon must do.
                ui.colored_label(
                    theme::WARNING,
                    format!(
                        "heartbeat lost ({}): release and press again",
                        names.join(", ")
                    ),
                );
            }
            ui.separator();
            HoldButton::new(&mut self.on_screen_held)
                .size(vec2(180.0, 44.0))
                .ui(ui);
            if let Some(e) = &self.message_error {
                ui.colored_label(theme::ERROR, e);
            }
        });
    }

    fn setup_panel(
        &mut self,
        ui: &mut Ui,
        engaged: bool,
        snapshot: Option<&ControlSnapshot>,
        status: &InferenceStatus,
    ) {
        ui.heading("Setup");
        let labels: Vec<String> = self.tasks.iter().map(|t| t.label.clone()).collect();
        let mut task_index = self
            .tasks
            .iter()
            .position(|t| t.id == self.task)
            .unwrap_or(0);
        let state = snapshot.map_or(GateState::Disconnected, |s| s.gate.state);
        let lock_task = if !task_switch_allowed(state) {
            Some("the task changes only in Idle: disarm, acknowledge or let go of the clutch")
        } else if self.switching.is_some() {
            Some("building the scene…")
        } else {
            None
        };
        Picker::new("Task", &labels, &mut task_index)
            .locked(lock_task)
            .ui(ui);
        if let Some(task) = self.tasks.get(task_index).map(|t| t.id.clone())
            && task != self.task
            && task_switch_allowed(state)
        {
            self.switch_task(task);
        }

        ui.add_space(4.0);
        let labels: Vec<String> = self.policies.iter().map(|p| p.label.clone()).collect();
        let mut index = self.policy_index;
        Picker::new("Policy", &labels, &mut index)
            .locked(engaged.then_some("disarm to change the policy"))
            .ui(ui);
        self.policy_index = index;
        if !engaged {
            ui.horizontal(|ui| {
                ui.add(
                    egui::TextEdit::singleline(&mut self.open_dir)
                        .hint_text("a directory of bundles")
                        .desired_width(170.0),
                )
                .widget_info(|| {
                    egui::WidgetInfo::labeled(egui::Role::TextInput, true, "Bundle directory")
                });
                if ui.button("Open bundles").clicked() {
                    self.open_result = Some(self.add_bundles(&PathBuf::from(self.open_dir.trim())));
                }
            });
            match &self.open_result {
                Some(Ok(n)) => {
                    ui.small(format!("{n} bundle(s) added to the list"));
                }
                Some(Err(e)) => {
                    ui.colored_label(theme::ERROR, e);
                }
                None => {}
            }
        }

        let rep_labels: Vec<String> = ActionRepresentation::ALL
            .iter()
            .map(|r| capitalised(r.label()))
            .collect();
        let fixed_by = status
            .loaded
            .as_ref()
            .filter(|d| d.representation_fixed)
            .map(|d| {
                format!(
                    "fixed by bundle `{}`: a trained policy's outputs only mean something in the representation it was trained in",
                    d.info.name
                )
            });
        let shown = status
            .loaded
            .as_ref()
            .filter(|d| d.representation_fixed)
            .map_or(self.representation, |d| d.info.representation);
        let mut rep_index = ActionRepresentation::ALL
            .iter()
            .position(|r| *r == shown)
            .unwrap_or(0);
        let lock_reason =
            fixed_by.or_else(|| engaged.then(|| "disarm to change the representation".to_owned()));
        Picker::new("Action representation", &rep_labels, &mut rep_index)
            .locked(lock_reason.as_deref())
            .ui(ui);
        if lock_reason.is_none()
            && let Some(r) = ActionRepresentation::ALL.get(rep_index)
        {
            self.representation = *r;
        }

        ui.add_space(8.0);
        if let Some(loaded) = &status.loaded {
            let summary = PolicySummary {
                name: loaded.info.name.clone(),
                kind: loaded.kind.clone(),
                task: loaded.task.clone(),
                representation: loaded.info.representation,
                cameras: loaded
                    .info
                    .cameras
                    .iter()
                    .map(|c| c.label().to_owned())
                    .collect(),
                chunk_len: loaded.chunk_len,
                fps: loaded.fps,
                provenance: loaded.provenance.clone(),
                rejected: None,
            };
            let latency = (status.latency.queries > 0).then_some(LatencyStats {
                median_ms: status.latency.median_ms,
                p95_ms: status.latency.p95_ms,
                queries: status.latency.queries,
            });
            PolicyCard::new(&summary).latency(latency).ui(ui);
            if loaded.task != self.task.as_str() {
                ui.colored_label(
                    theme::WARNING,
                    format!(
                        "trained for {}, but the scene is {}",
                        loaded.task, self.task
                    ),
                );
            }
            if let Some(phase) = &status.phase {
                ui.label(format!("expert phase: {phase}"));
            }
            if let Some(report) = &status.task_report {
                let (colour, verdict) = if report.success {
                    (theme::OK, "task done")
                } else {
                    (theme::TEXT_DIM, "task not done")
                };
                ui.colored_label(colour, format!("{verdict}: {}", report.detail));
            }
        }
        if let Some((source, reason)) = &status.rejected {
            let still = status.loaded.as_ref().map_or_else(String::new, |d| {
                format!("\n`{}` is still loaded", d.info.name)
            });
            ui.colored_label(
                theme::ERROR,
                format!(
                    "Rejected, cannot be armed: {}\n{reason}{still}",
                    source.label()
                ),
            );
        }
        if let Some(what) = &status.loading {
            ui.label(format!("Loading {what}…"));
        }
        if let Some(why) = &status.waiting_for {
            ui.colored_label(theme::WARNING, why);
        }

        ui.add_space(8.0);
        ui.heading("Teleoperation");
        let arm_labels = vec!["PSM1".to_owned(), "PSM2".to_owned()];
        let mut arm_index = ArmId::ALL
            .iter()
            .position(|a| *a == self.teleop_arm)
            .unwrap_or(0);
        Picker::new("Teleop arm", &arm_labels, &mut arm_index)
            .locked(engaged.then_some("teleoperation only while no policy is armed"))
            .ui(ui);
        if let Some(arm) = ArmId::ALL.get(arm_index) {
            self.teleop_arm = *arm;
        }
        ui.small("Hold C (clutch): W/A/S/D in the image, R/F in/out, E/Q open/close the jaw, 1/2 pick the arm. Or drag on a feed with the right button.");
        ui.small(
            "Gamepad: hold L1 (clutch), left stick in the image, right stick in/out, A/B open/close the jaw.",
        );
        match &self.gamepad {
            Ok(pad) => {
                ui.small(format!("gamepad: {}", pad.state().summary()));
            }
            Err(e) => {
                ui.colored_label(theme::WARNING, format!("gamepad: {e}"));
            }
        }
        if self.teleop.engaged() {
            ui.colored_label(
                theme::OK,
                format!("clutch engaged: moving {}", self.teleop_arm),
            );
        }

        ui.add_space(8.0);
        ui.heading("Overlays");
        ui.checkbox(&mut self.layers.predicted, "Predicted chunks");
        ui.checkbox(&mut self.layers.executing, "Executing target");
        ui.checkbox(&mut self.layers.tool_axes, "Tool axes");
        ui.checkbox(&mut self.layers.ghosts, "Chunk history");

        if let Some(s) = snapshot {
            ui.add_space(8.0);
            ui.heading("Control loop");
            let p99 = s.stats.lateness_quantile_s(0.99);
            ui.label(format!(
                "{} ticks, p99 lateness {:.2} ms, {} overruns",
                s.stats.ticks,
                p99 * 1e3,
                s.stats.overruns
            ));
            ui.label(format!(
                "{} servo, {} hold commands; {} chunk(s) queued",
                s.servo_commands,
                s.hold_commands,
                s.chunks.len()
            ));
            match &s.stats.realtime {
                Ok(()) => {
                    ui.small("real-time priority: on");
                }
                Err(e) => {
                    ui.colored_label(theme::WARNING, e);
                }
            }
            if let Some(e) = &s.backend_error {
                ui.colored_label(theme::ERROR, e);
            }
        }
        if let Some(path) = self.log.path() {
            ui.small(format!("session log: {}", path.display()));
        }
    }

    fn arms_panel(&mut self, ui: &mut Ui, snapshot: Option<&ControlSnapshot>) {
        let mut actions = Vec::new();
        let now = self.now();
        for arm in ArmId::ALL {
            let state = snapshot
                .and_then(|s| s.robot.as_ref())
                .map(|r| r.arms.get(arm));
            let age_s = state.map(|a| now.seconds_since(a.measured_at));
            ArmPanel::new(arm, state)
                .age_s(age_s)
                .actions(&mut actions)
                .ui(ui);
            ui.add_space(8.0);
        }
        for action in actions {
            let (arm, command) = match action {
                ArmAction::Enable(arm) => (arm, ArmCommand::Enable),
                ArmAction::Home(arm) => (arm, ArmCommand::Home),
            };
            self.send(ControlMessage::Arm { arm, command });
        }
    }

    fn log_panel(&mut self, ui: &mut Ui, snapshot: Option<&ControlSnapshot>) {
        if let Some(s) = snapshot
            && s.dropped_events > 0
        {
            ui.colored_label(
                theme::WARNING,
                format!(
                    "{} events not logged (the log fell behind)",
                    s.dropped_events
                ),
            );
        }
        // Drawn under the log's lock (no copy of thousands of events per frame); only the
        // log writer waits on it, never the control loop.
        let recent = self.log.recent();
        let mut recent = lock(&recent);
        EventLog::new(recent.events.make_contiguous())
            .filter(&mut self.event_filter)
            .ui(ui);
    }

    fn feeds(&mut self, ui: &mut Ui, snapshot: Option<&ControlSnapshot>, status: &InferenceStatus) {
        let now = self.now();
        let paths = |chunk: &DisplayChunk| -> Vec<ChunkPath> {
            ArmId::ALL
                .into_iter()
                .map(|arm| ChunkPath {
                    arm,
                    camera_from_tool: chunk
                        .targets
                        .iter()
                        .map(|t| t.get(arm).camera_from_tool)
                        .collect(),
                    age_s: now.seconds_since(chunk.observed_at).max(0.0),
                })
                .collect()
        };
        let predicted: Vec<ChunkPath> = status.latest.as_ref().map(&paths).unwrap_or_default();
        let ghosts: Vec<ChunkPath> = status.ghosts.iter().flat_map(&paths).collect();
        let executing = snapshot.and_then(|s| s.executing.map(|e| e.target));
        let tools: Option<Bimanual<Pose>> = snapshot
            .and_then(|s| s.robot.as_ref())
            .map(srt_core::backend::RobotState::measured_poses);
        let available = ui.available_size();
        let cell = vec2(
            (available.x - 8.0).max(64.0) / 2.0,
            (available.y - 8.0).max(48.0) / 2.0,
        );
        let feeds_state: Vec<_> = CameraId::ALL
            .into_iter()
            .map(|c| {
                self.pipeline
                    .as_ref()
                    .map(|p| p.feeds.get(c))
                    .unwrap_or_default()
            })
            .collect();
        egui::Grid::new("feeds")
            .spacing(vec2(8.0, 8.0))
            .show(ui, |ui| {
                for (i, camera) in CameraId::ALL.into_iter().enumerate() {
                    let feed = &feeds_state[i];
                    let image = self.textures[i].as_ref().map(|(t, _)| FeedImage {
                        texture: t.id(),
                        size_px: [
                            t.size()[0].try_into().unwrap_or(0),
                            t.size()[1].try_into().unwrap_or(0),
                        ],
                    });
                    let age_s = feed
                        .frame
                        .as_ref()
                        .map(|f| now.seconds_since(f.captured_at));
                    let reason = feed
                        .error
                        .clone()
                        .unwrap_or_else(|| "waiting for the first frame".to_owned());
                    let mut widget = CameraFeed::new(camera, image)
                        .no_signal_reason(&reason)
                        .timing(age_s, feed.fps)
                        .stale_after_s(self.stale_after_s)
                        .layers(self.layers)
                        .size(cell)
                        .overlay(FeedOverlay {
                            predicted: &predicted,
                            ghosts: &ghosts,
                            executing: executing.as_ref(),
                            tools: tools.as_ref(),
                        });
                    if let Some(frame) = &feed.frame
                        && let (Some(intrinsics), Some(endoscope_from_camera)) =
                            (frame.intrinsics, frame.endoscope_from_camera)
                    {
                        widget = widget.projection(FeedProjection {
                            intrinsics,
                            camera_from_action: endoscope_from_camera.inverse(),
                        });
                    }
                    let response = widget.ui(ui);
                    if response.dragged_by(egui::PointerButton::Secondary) {
                        self.drag_points += response.drag_delta();
                    }
                    if i % 2 == 1 {
                        ui.end_row();
                    }
                }
            });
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

fn capitalised(text: &str) -> String {
    let mut chars = text.chars();
    chars.next().map_or_else(String::new, |first| {
        first.to_uppercase().chain(chars).collect()
    })
}

/// Tasks change only where nothing moves: Idle, or no robot at all.
fn task_switch_allowed(state: GateState) -> bool {
    matches!(state, GateState::Idle | GateState::Disconnected)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Defect 10: a task switch tears a pipeline down, so it is allowed only where nothing
    /// moves (the pipeline built meanwhile is dropped if the console left Idle).
    #[test]
    fn tasks_switch_only_where_nothing_moves() {
        for state in GateState::ALL {
            let allowed = matches!(state, GateState::Idle | GateState::Disconnected);
            assert_eq!(task_switch_allowed(state), allowed, "{state}");
        }
    }
}
