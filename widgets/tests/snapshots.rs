//! Snapshot images of the widgets, compared against the baselines in `screenshots/widgets/`
//! (create or update them with `UPDATE_SNAPSHOTS=1`; a missing baseline fails the test).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use egui::{ColorImage, TextureHandle, TextureOptions, Ui};
use egui_kittest::{Harness, SnapshotOptions};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use srt_core::backend::{ArmState, OperatingState};
use srt_core::camera::{CameraId, PinholeIntrinsics};
use srt_core::frames::{ArmId, ArmTarget, Bimanual, Pose};
use srt_core::representation::ActionRepresentation;
use srt_core::safety::{
    DeadmanSource, EventKind, FaultReason, GateSnapshot, GateState, HoldReason, PolicyInfo,
    SafetyEvent, StepQuantity,
};
use srt_core::time::Timestamp;
use srt_widgets::{
    ArmAction, ArmControls, ArmPanel, CameraFeed, ChunkPath, DeadmanIndicator, EventLog, FeedImage,
    FeedOverlay, FeedProjection, HoldButton, LatencySparkline, LatencyStats, Picker, PolicyCard,
    PolicySummary, StateBanner, theme,
};

/// Where the baselines live, relative to the test's working directory (`widgets/`).
const OUTPUT: &str = "../screenshots/widgets";

/// A harness in the console's theme whose panel fills the whole snapshot.
fn harness<'a>(size: [f32; 2], mut app: impl FnMut(&mut Ui) + 'a) -> Harness<'a> {
    Harness::builder()
        .with_size(size)
        .with_options(SnapshotOptions::new().output_path(OUTPUT))
        .with_context_setup(theme::apply)
        .build_ui(move |ui| {
            ui.set_min_size(ui.available_size());
            app(ui);
        })
}

const WIDTH_PX: u32 = 640;
const HEIGHT_PX: u32 = 512;

fn intrinsics() -> PinholeIntrinsics {
    PinholeIntrinsics {
        fx_px: 620.0,
        fy_px: 620.0,
        cx_px: 320.0,
        cy_px: 256.0,
        width_px: WIDTH_PX,
        height_px: HEIGHT_PX,
    }
}

/// A procedural stand-in for an endoscope image: warm tissue tones with soft folds and a
/// vignette, deterministic.
fn synthetic_image() -> ColorImage {
    let (w, h) = (WIDTH_PX as usize, HEIGHT_PX as usize);
    let mut rgb = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            let u = x as f32 / w as f32;
            let v = y as f32 / h as f32;
            let du = u - 0.5;
            let dv = v - 0.5;
            let vignette = (1.0 - 1.6 * (du * du + dv * dv)).clamp(0.0, 1.0);
            let folds = 0.5 + 0.5 * ((u * 9.0 + v * 4.0).sin() * (v * 7.0 - u * 3.0).cos());
            let light = vignette * (0.55 + 0.35 * folds);
            let r = 70.0 + 150.0 * light;
            let g = 30.0 + 70.0 * light + 10.0 * v;
            let b = 32.0 + 60.0 * light;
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

/// A chunk of `n` steps from `start`, curving towards the centre of the view.
fn chunk(arm: ArmId, start: Point3<f64>, n: usize, age_s: f64, bend: f64) -> ChunkPath {
    let sign = match arm {
        ArmId::Psm1 => -1.0,
        ArmId::Psm2 => 1.0,
    };
    let camera_from_tool = (0..n)
        .map(|i| {
            let s = i as f64 / (n - 1) as f64;
            pose(
                start.x + sign * 0.014 * s,
                start.y + 0.010 * s - bend * (s * std::f64::consts::PI).sin(),
                start.z + 0.006 * s,
                tool_rotation(arm),
            )
        })
        .collect();
    ChunkPath {
        arm,
        camera_from_tool,
        age_s,
    }
}

fn tools() -> Bimanual<Pose> {
    Bimanual::new(
        pose(0.022, -0.004, 0.095, tool_rotation(ArmId::Psm1)),
        pose(-0.024, -0.002, 0.1, tool_rotation(ArmId::Psm2)),
    )
}

#[test]
fn camera_feed_with_overlays() {
    let tools = tools();
    let start = |arm: ArmId| Point3::from(tools.get(arm).translation.vector);
    let predicted = vec![
        chunk(ArmId::Psm1, start(ArmId::Psm1), 20, 0.05, 0.006),
        chunk(ArmId::Psm2, start(ArmId::Psm2), 20, 0.05, 0.004),
    ];
    let ghosts: Vec<ChunkPath> = [0.3, 0.8, 1.4]
        .iter()
        .flat_map(|&age_s| {
            let shift = age_s * 0.004;
            [ArmId::Psm1, ArmId::Psm2].map(|arm| {
                let s = start(arm);
                chunk(
                    arm,
                    Point3::new(s.x, s.y + shift, s.z),
                    20,
                    age_s,
                    0.006 - shift,
                )
            })
        })
        .collect();
    let executing = Bimanual::new(
        ArmTarget::new(predicted[0].camera_from_tool[3], 0.3),
        ArmTarget::new(predicted[1].camera_from_tool[3], 0.2),
    );
    let image = synthetic_image();
    let mut texture: Option<TextureHandle> = None;
    let mut harness = harness([760.0, 640.0], |ui| {
        let tex = texture.get_or_insert_with(|| {
            ui.ctx()
                .load_texture("endoscope", image.clone(), TextureOptions::LINEAR)
        });
        CameraFeed::new(
            CameraId::EndoscopeLeft,
            Some(FeedImage {
                texture: tex.id(),
                size_px: [WIDTH_PX, HEIGHT_PX],
            }),
        )
        .timing(Some(0.034), 29.8)
        .projection(FeedProjection {
            intrinsics: intrinsics(),
            camera_from_action: Pose::identity(),
        })
        .overlay(FeedOverlay {
            predicted: &predicted,
            ghosts: &ghosts,
            executing: Some(&executing),
            tools: Some(&tools),
        })
        .ui(ui);
    });
    harness.run();
    harness.snapshot("camera_feed_overlays");
}

#[test]
fn camera_feed_without_signal_and_stale() {
    let image = synthetic_image();
    let mut texture: Option<TextureHandle> = None;
    let mut harness = harness([760.0, 300.0], |ui| {
        let tex = texture.get_or_insert_with(|| {
            ui.ctx()
                .load_texture("wrist", image.clone(), TextureOptions::LINEAR)
        });
        ui.columns(2, |cols| {
            CameraFeed::new(CameraId::WristPsm1, None)
                .no_signal_reason("camera disconnected")
                .ui(&mut cols[0]);
            CameraFeed::new(
                CameraId::WristPsm2,
                Some(FeedImage {
                    texture: tex.id(),
                    size_px: [WIDTH_PX, HEIGHT_PX],
                }),
            )
            .timing(Some(0.412), 2.1)
            .ui(&mut cols[1]);
        });
    });
    harness.run();
    harness.snapshot("camera_feed_no_signal_and_stale");
}

/// Four narrow feeds (a small window lays them out in a row): each header still names its
/// camera, shortened where the full name does not fit, and a stale one still says STALE.
#[test]
fn camera_feeds_narrow_headers() {
    let image = synthetic_image();
    let mut texture: Option<TextureHandle> = None;
    let mut harness = harness([640.0, 170.0], |ui| {
        let tex = texture.get_or_insert_with(|| {
            ui.ctx()
                .load_texture("narrow", image.clone(), TextureOptions::LINEAR)
        });
        ui.columns(4, |cols| {
            for ((col, camera), age_s) in cols
                .iter_mut()
                .zip(CameraId::ALL)
                .zip([0.021, 0.021, 0.412, 0.021])
            {
                CameraFeed::new(
                    camera,
                    Some(FeedImage {
                        texture: tex.id(),
                        size_px: [WIDTH_PX, HEIGHT_PX],
                    }),
                )
                .timing(Some(age_s), 29.9)
                .size(egui::vec2(150.0, 160.0))
                .ui(col);
            }
        });
    });
    harness.run();
    harness.snapshot("camera_feeds_narrow_headers");
}

#[test]
fn arm_panels() {
    let mut psm1 = ArmState::ready(
        pose(0.0123, -0.0045, 0.0951, tool_rotation(ArmId::Psm1)),
        0.35,
        Timestamp::ZERO,
    );
    psm1.warnings = vec!["joint 5 near its limit (clipped 0.8°)".into()];
    let mut psm2 = ArmState::ready(
        pose(-0.0187, 0.0021, 0.1013, tool_rotation(ArmId::Psm2)),
        0.0,
        Timestamp::ZERO,
    );
    psm2.operating_state = OperatingState::Fault;
    psm2.is_homed = false;
    psm2.errors = vec!["encoder/potentiometer mismatch on joint 3".into()];
    psm2.warnings = vec!["tool not engaged".into()];
    let mut actions: Vec<ArmAction> = Vec::new();
    let mut harness = harness([400.0, 720.0], |ui| {
        ArmPanel::new(ArmId::Psm1, Some(&psm1))
            .age_s(Some(0.004))
            .actions(&mut actions)
            .ui(ui);
        ui.add_space(8.0);
        ArmPanel::new(ArmId::Psm2, Some(&psm2))
            .age_s(Some(0.250))
            .actions(&mut actions)
            .ui(ui);
        ui.add_space(8.0);
        ArmPanel::new(ArmId::Psm1, None).ui(ui);
    });
    harness.run();
    harness.snapshot("arm_panels");
}

fn policy_info() -> PolicyInfo {
    PolicyInfo {
        name: "needle_pickup_act_v3".into(),
        id: srt_core::execution::PolicyId(0x5EED),
        representation: ActionRepresentation::HybridRelative,
        cameras: vec![CameraId::EndoscopeLeft, CameraId::WristPsm1],
    }
}

fn banner_snapshot(state: GateState) -> GateSnapshot {
    GateSnapshot {
        state,
        hold_reason: None,
        fault: None,
        policy: Some(std::sync::Arc::new(policy_info())),
        deadman_held: state == GateState::Running,
        deadman_sources: vec![],
        awaiting_release: vec![],
    }
}

fn banner(name: &str, snap: &GateSnapshot) {
    let mut ack = false;
    let mut harness = harness([960.0, 104.0], |ui| {
        StateBanner::new(snap).acknowledge(&mut ack).ui(ui);
    });
    harness.run();
    harness.snapshot(name);
}

#[test]
fn banner_running() {
    banner("banner_running", &banner_snapshot(GateState::Running));
}

#[test]
fn banner_holding() {
    let mut snap = banner_snapshot(GateState::Holding);
    snap.hold_reason = Some(HoldReason::FramesStale {
        camera: CameraId::WristPsm1,
        age_s: Some(0.184),
    });
    banner("banner_holding", &snap);
}

#[test]
fn banner_fault() {
    let mut snap = banner_snapshot(GateState::Fault);
    snap.fault = Some(FaultReason::StepTooLarge {
        arm: ArmId::Psm2,
        quantity: StepQuantity::Translation,
        value: 0.0042,
        limit: 0.002,
        interval_s: 0.01,
    });
    banner("banner_fault", &snap);
}

#[test]
fn deadman_indicator() {
    let released = [
        (DeadmanSource::FootPedal, false),
        (DeadmanSource::OnScreen, false),
        (DeadmanSource::Keyboard, false),
    ];
    let held = [
        (DeadmanSource::FootPedal, true),
        (DeadmanSource::OnScreen, false),
        (DeadmanSource::Keyboard, true),
    ];
    let mut harness = harness([640.0, 170.0], |ui| {
        DeadmanIndicator::new(&released, false).ui(ui);
        DeadmanIndicator::new(&held, true).ui(ui);
        DeadmanIndicator::new(&[], false).ui(ui);
    });
    harness.run();
    harness.snapshot("deadman_indicator");
}

#[test]
fn controls_and_pickers() {
    let policies: Vec<String> = vec!["needle_pickup_act_v3".into(), "tissue_lift_dp".into()];
    let representations: Vec<String> = ActionRepresentation::ALL
        .iter()
        .map(|r| r.label().to_owned())
        .collect();
    let mut policy = 0;
    let mut representation = 2;
    let mut held = false;
    let mut harness = harness([640.0, 330.0], |ui| {
        Picker::new("Policy", &policies, &mut policy)
            .label_width(110.0)
            .ui(ui);
        Picker::new("Representation", &representations, &mut representation)
            .label_width(110.0)
            .locked(Some(
                "fixed by bundle needle_pickup_act_v3: a trained policy only works in the \
                 representation it was trained in",
            ))
            .ui(ui);
        ui.add_space(8.0);
        ui.label("Idle, policy selectable:");
        ArmControls::new(GateState::Idle).ui(ui);
        ui.label("Running:");
        ArmControls::new(GateState::Running).ui(ui);
        ui.add_space(8.0);
        HoldButton::new(&mut held).ui(ui);
    });
    harness.run();
    harness.snapshot("controls_and_pickers");
}

#[test]
fn policy_cards() {
    let good = PolicySummary {
        name: "needle_pickup_act_v3".into(),
        kind: "ACT".into(),
        task: "needle pickup".into(),
        representation: ActionRepresentation::HybridRelative,
        cameras: vec![
            "Endoscope left".into(),
            "Wrist PSM1".into(),
            "Wrist PSM2".into(),
        ],
        chunk_len: 60,
        fps: 30.0,
        provenance: vec![
            (
                "Dataset".into(),
                "needle_pickup_2025_03 (412 episodes)".into(),
            ),
            ("Trained".into(), "2025-04-02, commit 4ea984e".into()),
        ],
        rejected: None,
    };
    let rejected = PolicySummary {
        name: "knot_tying_dp_old".into(),
        kind: "diffusion".into(),
        task: "knot tying".into(),
        representation: ActionRepresentation::CameraCentric,
        cameras: vec!["Endoscope left".into()],
        chunk_len: 16,
        fps: 30.0,
        provenance: vec![],
        rejected: Some("manifest declares 18 action numbers; this console expects 20".into()),
    };
    let mut harness = harness([520.0, 560.0], |ui| {
        PolicyCard::new(&good)
            .latency(Some(LatencyStats {
                median_ms: 41.3,
                p95_ms: 58.9,
                queries: 1284,
            }))
            .ui(ui);
        ui.horizontal(|ui| {
            ui.add_space(12.0);
            ui.label("Latency, last 60 queries");
            let samples: Vec<f64> = (0..60)
                .map(|i| {
                    let i = f64::from(i);
                    42.0 + 6.0 * (i * 0.7).sin() + if i > 50.0 { 30.0 } else { 0.0 }
                })
                .collect();
            LatencySparkline::new(&samples).budget_ms(Some(66.7)).ui(ui);
        });
        ui.add_space(8.0);
        PolicyCard::new(&rejected).ui(ui);
    });
    harness.run();
    harness.snapshot("policy_cards");
}

#[test]
fn event_log() {
    let at = |s: f64| Timestamp::from_secs_f64(s);
    let events = vec![
        SafetyEvent {
            at: at(12.002),
            kind: EventKind::Armed {
                policy: "needle_pickup_act_v3".into(),
                id: srt_core::execution::PolicyId(0x5EED),
                representation: ActionRepresentation::HybridRelative,
            },
        },
        SafetyEvent {
            at: at(12.002),
            kind: EventKind::StateChanged {
                from: GateState::Idle,
                to: GateState::Armed,
            },
        },
        SafetyEvent {
            at: at(14.51),
            kind: EventKind::DeadmanPressed,
        },
        SafetyEvent {
            at: at(14.51),
            kind: EventKind::StateChanged {
                from: GateState::Armed,
                to: GateState::Running,
            },
        },
        SafetyEvent {
            at: at(17.25),
            kind: EventKind::LimitHit {
                arm: ArmId::Psm1,
                limit: "jaw".into(),
                requested: 1.2,
                clipped_to: 1.05,
            },
        },
        SafetyEvent {
            at: at(19.031),
            kind: EventKind::Hold {
                reason: HoldReason::DeadmanReleased,
            },
        },
        SafetyEvent {
            at: at(23.7),
            kind: EventKind::Fault {
                reason: FaultReason::TargetFarFromMeasured {
                    arm: ArmId::Psm2,
                    translation_m: 0.0123,
                    rotation_rad: 0.21,
                },
            },
        },
        SafetyEvent {
            at: at(31.0),
            kind: EventKind::FaultAcknowledged,
        },
    ];
    let mut filter = String::new();
    let mut harness = harness([640.0, 260.0], |ui| {
        EventLog::new(&events)
            .filter(&mut filter)
            .height(190.0)
            .ui(ui);
    });
    harness.run();
    harness.snapshot("event_log");
}
