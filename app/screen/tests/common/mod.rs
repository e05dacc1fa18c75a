//! Hand-built screen models for the screen's tests: fixed times, synthetic feed images, no
//! pipeline. Each state the console can be in is a small change to [`idle_with_policy`].

#![allow(dead_code, clippy::unwrap_used)]

use std::path::PathBuf;
use std::sync::Arc;

use egui::{ColorImage, TextureHandle, TextureOptions};
use egui_kittest::{Harness, SnapshotOptions};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use srt_core::backend::{ArmState, RobotState};
use srt_core::camera::{CameraId, PinholeIntrinsics};
use srt_core::execution::{ExecutedTarget, ExecutionMode, PolicyId};
use srt_core::frames::{ArmId, ArmTarget, Bimanual, BimanualTarget, Pose};
use srt_core::representation::ActionRepresentation;
use srt_core::safety::{
    DeadmanSource, EventKind, FaultReason, GateSnapshot, GateState, HoldReason, PolicyInfo,
    SafetyEvent, StepQuantity,
};
use srt_core::time::Timestamp;
use srt_runtime::factory::{TaskId, TaskInfo, TaskReport};
use srt_runtime::messages::{
    ControlSnapshot, DisplayChunk, InferenceStatus, Latency, PolicySource, QueryPurpose,
    SentCommand, TickStats,
};
use srt_runtime::policy::PolicyDescription;
use srt_screen::{
    FeedModel, PolicyEntry, PolicyEntrySource, ScreenModel, UiCommand, ViewState, views,
};
use srt_widgets::{FeedImage, FeedLayers, FeedProjection, theme};

/// The console's clock at every test frame, seconds.
pub const NOW_S: f64 = 312.5;
/// Native size of the synthetic feeds, pixels.
pub const WIDTH_PX: u32 = 640;
/// Native size of the synthetic feeds, pixels.
pub const HEIGHT_PX: u32 = 512;

pub fn now() -> Timestamp {
    Timestamp::from_secs_f64(NOW_S)
}

fn ago(s: f64) -> Timestamp {
    Timestamp::from_secs_f64(NOW_S - s)
}

pub fn intrinsics() -> PinholeIntrinsics {
    PinholeIntrinsics {
        fx_px: 620.0,
        fy_px: 620.0,
        cx_px: 320.0,
        cy_px: 256.0,
        width_px: WIDTH_PX,
        height_px: HEIGHT_PX,
    }
}

/// A procedural stand-in for each camera's image: tissue tones with soft folds and a
/// vignette, a little different per camera; deterministic.
pub fn synthetic_image(camera: CameraId) -> ColorImage {
    let (w, h) = (WIDTH_PX as usize, HEIGHT_PX as usize);
    let (phase, tint): (f32, f32) = match camera {
        CameraId::EndoscopeLeft => (0.0, 0.0),
        CameraId::EndoscopeRight => (0.35, 0.0),
        CameraId::WristPsm1 => (1.7, 18.0),
        CameraId::WristPsm2 => (2.9, -12.0),
    };
    let mut rgb = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            let u = x as f32 / w as f32;
            let v = y as f32 / h as f32;
            let du = u - 0.5;
            let dv = v - 0.5;
            let vignette = (1.0 - 1.6 * (du * du + dv * dv)).clamp(0.0, 1.0);
            let folds = 0.5 + 0.5 * ((u * 9.0 + v * 4.0 + phase).sin() * (v * 7.0 - u * 3.0).cos());
            let light = vignette * (0.55 + 0.35 * folds);
            let r = 70.0 + 150.0 * light;
            let g = 30.0 + 70.0 * light + 10.0 * v + tint.max(0.0);
            let b = 32.0 + 60.0 * light - tint.min(0.0);
            rgb.extend([r as u8, g as u8, b as u8]);
        }
    }
    ColorImage::from_rgb([w, h], &rgb)
}

fn pose(x: f64, y: f64, z: f64, rotation: UnitQuaternion<f64>) -> Pose {
    Isometry3::from_parts(Translation3::new(x, y, z), rotation)
}

fn tool_rotation(arm: ArmId) -> UnitQuaternion<f64> {
    let sign = match arm {
        ArmId::Psm1 => 1.0,
        ArmId::Psm2 => -1.0,
    };
    UnitQuaternion::from_axis_angle(&Vector3::y_axis(), sign * 0.6)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -0.5)
}

/// The measured tool poses, in the left endoscope's frame.
pub fn tools() -> Bimanual<Pose> {
    Bimanual::new(
        pose(0.022, -0.004, 0.095, tool_rotation(ArmId::Psm1)),
        pose(-0.024, -0.002, 0.1, tool_rotation(ArmId::Psm2)),
    )
}

pub fn robot() -> RobotState {
    let tools = tools();
    RobotState {
        arms: Bimanual::new(
            ArmState::ready(tools.psm1, 0.35, ago(0.004)),
            ArmState::ready(tools.psm2, 0.12, ago(0.004)),
        ),
        received_at: ago(0.004),
        operator_present: None,
    }
}

/// A chunk of `n` targets from the measured poses, curving towards the centre of the view,
/// observed `age_s` ago (older ones start a little lower, as if the tools had moved on).
pub fn chunk(n: usize, age_s: f64) -> DisplayChunk {
    let tools = tools();
    let shift = age_s * 0.004;
    let targets: Vec<BimanualTarget> = (0..n)
        .map(|i| {
            let s = i as f64 / (n - 1) as f64;
            let step = |arm: ArmId, sign: f64, bend: f64| {
                let p = tools.get(arm).translation.vector;
                ArmTarget::new(
                    pose(
                        p.x + sign * 0.014 * s,
                        p.y + shift + 0.010 * s - (bend - shift) * (s * std::f64::consts::PI).sin(),
                        p.z + 0.006 * s,
                        tool_rotation(arm),
                    ),
                    0.3,
                )
            };
            Bimanual::new(
                step(ArmId::Psm1, -1.0, 0.006),
                step(ArmId::Psm2, 1.0, 0.004),
            )
        })
        .collect();
    DisplayChunk {
        targets: targets.into(),
        observed_at: ago(age_s),
        purpose: QueryPurpose::Execute,
    }
}

pub fn gate(state: GateState, policy: Option<&PolicyInfo>) -> GateSnapshot {
    GateSnapshot {
        state,
        hold_reason: None,
        fault: None,
        policy: policy.map(|p| Arc::new(p.clone())),
        deadman_held: state == GateState::Running,
        deadman_sources: vec![
            (DeadmanSource::Keyboard, state == GateState::Running),
            (DeadmanSource::OnScreen, false),
        ],
        awaiting_release: vec![],
    }
}

pub fn control(gate: GateSnapshot) -> ControlSnapshot {
    let mut stats = TickStats {
        ticks: 93_750,
        overruns: 2,
        realtime: Err("real-time priority refused (no CAP_SYS_NICE)".to_owned()),
        ..TickStats::default()
    };
    stats
        .recent_lateness_s
        .extend((0..100).map(|i| f64::from(i % 7) * 1e-5));
    ControlSnapshot {
        at: ago(0.002),
        gate,
        robot: Some(robot()),
        backend: "simulator".into(),
        backend_error: None,
        executing: None,
        chunks: vec![],
        running_time_s: 0.0,
        execution: ExecutionMode::default(),
        last_sent: SentCommand::Nothing,
        servo_commands: 0,
        hold_commands: 1,
        teleop_active: false,
        stats,
        dropped_events: 0,
    }
}

pub fn scripted_policy() -> PolicyDescription {
    PolicyDescription {
        info: PolicyInfo {
            name: "scripted tissue lift".into(),
            id: PolicyId(0x51),
            representation: ActionRepresentation::HybridRelative,
            cameras: vec![CameraId::EndoscopeLeft, CameraId::WristPsm1],
        },
        kind: "scripted expert".into(),
        task: "tissue_lift".into(),
        representation_fixed: false,
        chunk_len: 30,
        fps: 30.0,
        provenance: vec![("Source".into(), "the simulator's true scene".into())],
        execution: ExecutionMode::default(),
    }
}

pub fn act_tiny() -> PolicyDescription {
    PolicyDescription {
        info: PolicyInfo {
            name: "act_tiny".into(),
            id: PolicyId(0xAC7),
            representation: ActionRepresentation::HybridRelative,
            cameras: vec![CameraId::EndoscopeLeft],
        },
        kind: "ACT".into(),
        task: "knot_tying".into(),
        representation_fixed: true,
        chunk_len: 20,
        fps: 30.0,
        provenance: vec![("Dataset".into(), "knot_tying_sim (40 episodes)".into())],
        execution: ExecutionMode::default(),
    }
}

pub fn bundle_dir(name: &str) -> PathBuf {
    PathBuf::from(format!("/data/bundles/{name}"))
}

pub fn policies() -> Vec<PolicyEntry> {
    vec![
        PolicyEntry {
            label: "Scripted expert (tissue lift)".into(),
            source: PolicyEntrySource::Scripted,
        },
        PolicyEntry {
            label: "Bundle: act_tiny".into(),
            source: PolicyEntrySource::Bundle(bundle_dir("act_tiny")),
        },
        PolicyEntry {
            label: "Bundle: broken_act".into(),
            source: PolicyEntrySource::Bundle(bundle_dir("broken_act")),
        },
    ]
}

pub fn tasks() -> Vec<TaskInfo> {
    [
        ("tissue_lift", "Tissue lift"),
        ("needle_handover", "Needle handover"),
        ("knot_tying", "Knot tying"),
    ]
    .into_iter()
    .map(|(id, label)| TaskInfo {
        id: TaskId::from(id),
        label: label.into(),
    })
    .collect()
}

fn event(at_s: f64, kind: EventKind) -> SafetyEvent {
    SafetyEvent {
        at: Timestamp::from_secs_f64(at_s),
        kind,
    }
}

/// A session's first events: the robot came up and went Idle.
pub fn startup_events() -> Vec<SafetyEvent> {
    vec![
        event(
            0.4,
            EventKind::StateChanged {
                from: GateState::Disconnected,
                to: GateState::Idle,
            },
        ),
        event(
            2.1,
            EventKind::RequestIgnored {
                request: "arm".into(),
                reason: "no policy loaded".into(),
            },
        ),
    ]
}

/// Arming, running, and what follows.
pub fn run_events() -> Vec<SafetyEvent> {
    let mut events = startup_events();
    events.extend([
        event(
            290.0,
            EventKind::Armed {
                policy: "scripted tissue lift".into(),
                id: PolicyId(0x51),
                representation: ActionRepresentation::HybridRelative,
            },
        ),
        event(
            290.0,
            EventKind::StateChanged {
                from: GateState::Idle,
                to: GateState::Armed,
            },
        ),
        event(295.2, EventKind::DeadmanPressed),
        event(
            295.2,
            EventKind::StateChanged {
                from: GateState::Armed,
                to: GateState::Running,
            },
        ),
    ]);
    events
}

/// Idle on the tissue lift, the scripted expert selected and loaded, four live feeds.
pub fn idle_with_policy() -> ScreenModel<'static> {
    let policy = scripted_policy();
    let inference = InferenceStatus {
        loaded: Some(policy),
        loaded_source: Some(PolicySource::Scripted {
            representation: ActionRepresentation::HybridRelative,
        }),
        phase: Some("approach".into()),
        ..InferenceStatus::default()
    };
    let feeds = CameraId::ALL.map(|camera| FeedModel {
        // Filled in with the synthetic texture on the first frame (see `Screen`).
        image: None,
        age_s: Some(0.021),
        fps: 29.9,
        error: None,
        projection: projection(camera),
    });
    ScreenModel {
        now: now(),
        control: Some(Arc::new(control(gate(GateState::Idle, None)))),
        inference,
        feeds,
        events: Vec::leak(startup_events()),
        tasks: tasks(),
        task: TaskId::from("tissue_lift"),
        switching_task: false,
        startup_error: None,
        policies: policies(),
        policy_index: 0,
        representation: ActionRepresentation::HybridRelative,
        open_result: None,
        layers: FeedLayers::default(),
        teleop_arm: ArmId::Psm1,
        teleop_engaged: false,
        gamepad: Ok("no gamepad connected".into()),
        message_error: None,
        log_path: Some(PathBuf::from("/var/log/srt/session-1767225600.jsonl")),
        record: None,
        stale_after_s: 0.2,
    }
}

/// Where action-frame points land in each camera: the endoscope's two eyes (5 mm apart);
/// the wrist cameras' frames carry no pose, so nothing is drawn over them.
fn projection(camera: CameraId) -> Option<FeedProjection> {
    let camera_from_action = match camera {
        CameraId::EndoscopeLeft => Pose::identity(),
        CameraId::EndoscopeRight => Isometry3::translation(-0.005, 0.0, 0.0),
        CameraId::WristPsm1 | CameraId::WristPsm2 => return None,
    };
    Some(FeedProjection {
        intrinsics: intrinsics(),
        camera_from_action,
    })
}

/// Running: the deadman held, chunks streaming, the newest one executing.
pub fn running() -> ScreenModel<'static> {
    let mut model = idle_with_policy();
    let policy = scripted_policy();
    let latest = chunk(30, 0.06);
    let mut snapshot = control(gate(GateState::Running, Some(&policy.info)));
    snapshot.executing = Some(ExecutedTarget {
        target: latest.targets[4],
        newest_observed_at: latest.observed_at,
        oldest_observed_at: ago(0.3),
        max_anchor_skew_s: 0.002,
        max_frames_span_s: 0.004,
        policy: Some(policy.info.id),
        newest_inferred_at: ago(0.02),
        newest_sequence: 541,
        contributing_chunks: 3,
    });
    snapshot.servo_commands = 17_120;
    snapshot.running_time_s = 17.3;
    snapshot.last_sent = SentCommand::Servo(latest.targets[4]);
    model.control = Some(Arc::new(snapshot));
    model.inference.ghosts = [0.3, 0.8, 1.4].into_iter().map(|a| chunk(30, a)).collect();
    model.inference.latest = Some(latest);
    model.inference.latency = Latency {
        median_ms: 18.4,
        p95_ms: 27.9,
        last_ms: 17.2,
        queries: 512,
    };
    model.inference.phase = Some("grasp".into());
    model.inference.task_report = Some(TaskReport {
        success: false,
        detail: "flap lifted 4.1 mm of 10 mm".into(),
    });
    model.events = Vec::leak(run_events());
    model
}

/// Holding: the deadman was released while Running.
pub fn holding() -> ScreenModel<'static> {
    let mut model = running();
    let policy = scripted_policy();
    let mut gate = gate(GateState::Holding, Some(&policy.info));
    gate.hold_reason = Some(HoldReason::DeadmanReleased);
    gate.deadman_held = false;
    let mut snapshot = control(gate);
    snapshot.servo_commands = 17_120;
    snapshot.hold_commands = 2;
    snapshot.last_sent = SentCommand::Hold;
    model.control = Some(Arc::new(snapshot));
    let mut events = run_events();
    events.extend([
        event(
            312.1,
            EventKind::DeadmanReleased {
                timed_out: false,
                sources: vec![DeadmanSource::Keyboard],
            },
        ),
        event(
            312.1,
            EventKind::Hold {
                reason: HoldReason::DeadmanReleased,
            },
        ),
    ]);
    model.events = Vec::leak(events);
    model
}

/// Fault: the gate latched a step that was too large.
pub fn fault() -> ScreenModel<'static> {
    let mut model = running();
    let reason = FaultReason::StepTooLarge {
        arm: ArmId::Psm2,
        quantity: StepQuantity::Translation,
        value: 0.0042,
        limit: 0.002,
        interval_s: 0.01,
    };
    let mut gate = gate(GateState::Fault, None);
    gate.fault = Some(reason.clone());
    let mut snapshot = control(gate);
    snapshot.servo_commands = 17_120;
    snapshot.hold_commands = 3;
    model.control = Some(Arc::new(snapshot));
    model.inference.latest = None;
    model.inference.ghosts.clear();
    let mut events = run_events();
    events.extend([
        event(312.3, EventKind::Fault { reason }),
        event(
            312.3,
            EventKind::StateChanged {
                from: GateState::Running,
                to: GateState::Fault,
            },
        ),
    ]);
    model.events = Vec::leak(events);
    model
}

/// Idle: `act_tiny` is loaded; the broken bundle, selected after it, was rejected.
pub fn rejected_with_old_loaded() -> ScreenModel<'static> {
    let mut model = idle_with_policy();
    model.policy_index = 2;
    model.open_result = Some(Ok(1));
    model.inference = InferenceStatus {
        loaded: Some(act_tiny()),
        loaded_source: Some(PolicySource::Bundle {
            dir: bundle_dir("act_tiny"),
        }),
        rejected: Some((
            PolicySource::Bundle {
                dir: bundle_dir("broken_act"),
            },
            "manifest.toml: representation `polar` is not one of camera_centric, \
             tool_centric, hybrid_relative"
                .into(),
        )),
        latency: Latency {
            median_ms: 9.8,
            p95_ms: 14.1,
            last_ms: 9.1,
            queries: 36,
        },
        ..InferenceStatus::default()
    };
    model
}

/// Idle, but the cameras are not delivering: one disconnected, the others not started.
pub fn no_camera_signal() -> ScreenModel<'static> {
    let mut model = idle_with_policy();
    for (i, feed) in model.feeds.iter_mut().enumerate() {
        feed.age_s = None;
        feed.fps = 0.0;
        feed.error = (i == 0).then(|| "camera EndoscopeLeft stopped: device unplugged".into());
    }
    model.inference.waiting_for = Some("waiting for frames from Endoscope left".into());
    model
}

/// A harness drawing the whole screen from a model, like the console's window does.
pub struct Screen {
    /// The model drawn every frame.
    pub model: ScreenModel<'static>,
    /// Which feeds have a (synthetic) image.
    pub signal: [bool; 4],
    /// What the views keep.
    pub view: ViewState,
    /// Every command the views produced, in order.
    pub commands: Vec<UiCommand>,
    /// The commands of the last frame only.
    pub last_frame: Vec<UiCommand>,
    textures: Vec<TextureHandle>,
}

impl Screen {
    pub fn new(model: ScreenModel<'static>) -> Screen {
        let signal = model.feeds.each_ref().map(|f| f.age_s.is_some());
        Screen {
            model,
            signal,
            view: ViewState::default(),
            commands: Vec::new(),
            last_frame: Vec::new(),
            textures: Vec::new(),
        }
    }

    fn frame(&mut self, ui: &mut egui::Ui) {
        if self.textures.is_empty() {
            self.textures = CameraId::ALL
                .into_iter()
                .map(|c| {
                    ui.ctx().load_texture(
                        c.feature_name(),
                        synthetic_image(c),
                        TextureOptions::LINEAR,
                    )
                })
                .collect();
            for ((feed, texture), signal) in self
                .model
                .feeds
                .iter_mut()
                .zip(&self.textures)
                .zip(self.signal)
            {
                feed.image = signal.then(|| FeedImage {
                    texture: texture.id(),
                    size_px: [WIDTH_PX, HEIGHT_PX],
                });
            }
        }
        self.last_frame = views::screen(&self.model, &mut self.view, ui);
        self.commands.extend(self.last_frame.iter().cloned());
    }

    /// The commands so far other than the every-frame on-screen deadman heartbeat.
    pub fn requests(&self) -> Vec<UiCommand> {
        self.commands
            .iter()
            .filter(|c| !matches!(c, UiCommand::OnScreenDeadman { .. }))
            .cloned()
            .collect()
    }
}

/// Where the baselines live, relative to the test's working directory (`app/screen/`).
pub const OUTPUT: &str = "../../screenshots/screen";

/// A harness of `size` points drawing `model` as the whole screen.
pub fn harness(size: [f32; 2], model: ScreenModel<'static>) -> Harness<'static, Screen> {
    Harness::builder()
        .with_size(size)
        .with_options(SnapshotOptions::new().output_path(OUTPUT))
        // The feeds' grid and the panels settle their sizes over a few frames.
        .with_max_steps(12)
        .with_context_setup(theme::apply)
        .build_ui_state(
            |ui, screen: &mut Screen| screen.frame(ui),
            Screen::new(model),
        )
}
