//! The console's screen driven like an operator would, through AccessKit: the real
//! simulator, real rendering (`egui_kittest` on wgpu), the real control loop on its thread.
//!
//! One flow per test process would triple the scene builds, so the whole operator story is
//! one test: pick the representation, arm, hold the deadman and see Running and motion;
//! release and see Holding with no further motion commands; press again and see motion
//! resume from the current pose; stop (a fault), acknowledge it, and return to Idle. It also
//! renders the main screen (into `screenshots/console/main.png` with `UPDATE_SNAPSHOTS=1`) and checks that the feeds and
//! the predicted chunks are on it.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use egui::Key;
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use srt_core::frames::{ArmId, translation_distance_m};
use srt_core::safety::GateState;
use srt_core::time::{Clock, MonotonicClock};
use srt_runtime::config::ConsoleConfig;
use srt_runtime::factory::TaskId;
use srt_runtime::messages::{ControlSnapshot, SentCommand};
use srt_screen::ConsoleApp;
use srt_widgets::StateBanner;

/// The two flows run one at a time: each runs a real-time simulator, renderer and control
/// loop, and two at once on a 2-core machine starve each other's deadlines.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn snapshot(harness: &Harness<'_, ConsoleApp>) -> Arc<ControlSnapshot> {
    harness.state().pipeline().unwrap().control.snapshot()
}

/// Steps the GUI (real time passes; the threads run) until `done`, or fails saying what it
/// waited for.
fn step_until(
    harness: &mut Harness<'_, ConsoleApp>,
    what: &str,
    timeout_s: f64,
    mut done: impl FnMut(&Harness<'_, ConsoleApp>) -> bool,
) {
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < timeout_s {
        harness.step();
        if done(harness) {
            // One more frame, drawn with what made the condition true (a status read from
            // the threads may have changed after the last frame was drawn).
            harness.step();
            return;
        }
        std::thread::sleep(Duration::from_millis(15));
    }
    let s = snapshot(harness);
    panic!(
        "timed out after {timeout_s} s waiting for {what}; state {:?}, hold {:?}, fault {:?}, inference {:?}",
        s.gate.state,
        s.gate.hold_reason,
        s.gate.fault,
        harness
            .state()
            .pipeline()
            .unwrap()
            .inference
            .status()
            .waiting_for
    );
}

fn shows_state(harness: &Harness<'_, ConsoleApp>, state: GateState) -> bool {
    harness
        .query_by_label(&StateBanner::accessible_label(state))
        .is_some()
}

fn pick(harness: &mut Harness<'_, ConsoleApp>, picker: &str, option: &str) {
    harness.get_by_label(picker).click();
    harness.step();
    harness.step();
    harness.get_by_label(option).click();
    harness.step();
    harness.step();
}

#[test]
fn operator_flow_arm_run_hold_resume_fault_acknowledge() {
    let _serial = ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let mut config = ConsoleConfig::default();
    config.console.task = TaskId::from("tissue_lift");
    config.cameras.scale = 0.25;
    config.deadman.sources = vec![srt_core::safety::DeadmanSource::Keyboard];
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let log_tmp = tempfile::Builder::new()
        .prefix("srt-ui-")
        .tempdir()
        .unwrap();
    let log_dir = log_tmp.path().to_path_buf();
    let app = ConsoleApp::launch(
        config,
        clock,
        Arc::new(srt_console::sim::SimFactory),
        Some(&log_dir),
        &[],
    )
    .unwrap();
    let log_path = app.log().path().unwrap().to_path_buf();
    let mut harness = Harness::builder()
        .with_size(egui::vec2(1600.0, 1000.0))
        .build_ui_state(|ui, app: &mut ConsoleApp| app.ui(ui), app);

    // The robot comes up, the scripted policy loads, the feeds arrive.
    step_until(&mut harness, "Idle", 20.0, |h| {
        shows_state(h, GateState::Idle)
    });
    pick(&mut harness, "Action representation", "Tool-centric");
    step_until(
        &mut harness,
        "the tool-centric policy and all four feeds",
        60.0,
        |h| {
            let p = h.state().pipeline().unwrap();
            let loaded = p.inference.status().loaded;
            loaded.is_some_and(|l| {
                l.info.representation == srt_core::representation::ActionRepresentation::ToolCentric
            }) && p.control.camera_times.all().len() == 4
        },
    );

    harness.get_by_label("ARM").click();
    step_until(&mut harness, "Armed", 5.0, |h| {
        shows_state(h, GateState::Armed)
    });
    // Armed, not held: the policy is previewed, nothing moves.
    let armed = snapshot(&harness);
    assert_eq!(
        armed.servo_commands, 0,
        "nothing is sent before the deadman"
    );

    // Hold the space bar: Running, and the robot moves.
    harness.key_down(Key::Space);
    step_until(&mut harness, "Running", 5.0, |h| {
        shows_state(h, GateState::Running)
    });
    let start = snapshot(&harness).robot.clone().unwrap().measured_poses();
    step_until(&mut harness, "the tools to move 2 mm", 20.0, |h| {
        let s = snapshot(h);
        let now = s.robot.as_ref().unwrap().measured_poses();
        ArmId::ALL
            .iter()
            .any(|a| translation_distance_m(start.get(*a), now.get(*a)) > 0.002)
    });
    assert!(snapshot(&harness).servo_commands > 10);
    assert!(
        harness
            .query_all_by_label_contains("task not done")
            .next()
            .is_some(),
        "the task detector's verdict is on screen"
    );

    // Release: Holding, and no motion command after the hold.
    harness.key_up(Key::Space);
    step_until(&mut harness, "Holding", 2.0, |h| {
        shows_state(h, GateState::Holding)
    });
    let held = snapshot(&harness);
    assert!(
        harness
            .query_all_by_label_contains("Deadman released")
            .next()
            .is_some(),
        "the banner says why it holds"
    );
    let servo_at_release = held.servo_commands;
    let until = Instant::now() + Duration::from_millis(600);
    while Instant::now() < until {
        harness.step();
        std::thread::sleep(Duration::from_millis(15));
    }
    let later = snapshot(&harness);
    assert_eq!(later.gate.state, GateState::Holding);
    assert_eq!(
        later.servo_commands, servo_at_release,
        "no motion command while holding"
    );

    // Press again: motion resumes from the CURRENT pose (the first target sent is the
    // measured pose, then the blend into the fresh chunk).
    harness.key_down(Key::Space);
    step_until(&mut harness, "Running again", 5.0, |h| {
        shows_state(h, GateState::Running)
    });
    let mut first_resumed = None;
    step_until(&mut harness, "the first command after resuming", 5.0, |h| {
        let s = snapshot(h);
        if let (SentCommand::Servo(target), Some(robot)) = (s.last_sent, s.robot.as_ref())
            && s.servo_commands > servo_at_release
        {
            first_resumed = Some(ArmId::ALL.map(|a| {
                translation_distance_m(
                    &target.get(a).camera_from_tool,
                    &robot.arms.get(a).measured_camera_from_tool,
                )
            }));
            return true;
        }
        false
    });
    for d in first_resumed.unwrap() {
        assert!(
            d < 0.002,
            "resumed {:.2} mm from the measured pose",
            d * 1e3
        );
    }

    // A screenshot of the running console.
    // Keep stepping (a GUI that stops drawing stops sending the deadman heartbeat, and the
    // robot holds by itself).
    let until = Instant::now() + Duration::from_millis(400);
    while Instant::now() < until {
        harness.step();
        std::thread::sleep(Duration::from_millis(15));
    }
    let s = snapshot(&harness);
    assert_eq!(
        s.gate.state,
        GateState::Running,
        "{:?} {:?}",
        s.gate.fault,
        s.gate.hold_reason
    );
    let image = harness.render().unwrap();
    // The committed picture is refreshed on request only, so a test run leaves the tree clean.
    let out = if std::env::var_os("UPDATE_SNAPSHOTS").is_some() {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../screenshots/console/main.png")
    } else {
        // One file, overwritten by each run, to look at.
        std::env::temp_dir().join("srt-console-main.png")
    };
    image.save(&out).unwrap();
    assert_screen_has_feeds_and_chunks(&image);

    // Stop: a latched fault with its reason; acknowledge; Idle.
    harness.key_up(Key::Space);
    harness.get_by_label("STOP").click();
    step_until(&mut harness, "Fault", 2.0, |h| {
        shows_state(h, GateState::Fault)
    });
    assert!(
        harness
            .query_all_by_label_contains("Operator stop")
            .next()
            .is_some()
    );
    harness.get_by_label("Acknowledge fault").click_accesskit();
    step_until(&mut harness, "Idle after acknowledging", 2.0, |h| {
        shows_state(h, GateState::Idle)
    });

    // The session log on disk has the story.
    drop(harness);
    std::thread::sleep(Duration::from_millis(200));
    let text = std::fs::read_to_string(&log_path).unwrap();
    for needle in [
        "\"armed\"",
        "deadman_pressed",
        "deadman_released",
        "\"resumed\"",
        "operator_stop",
        "fault_acknowledged",
    ] {
        assert!(text.contains(needle), "session log lacks {needle}");
    }
}

/// The feeds are images (many distinct colours in the centre of the screen) and the chunk
/// overlays are drawn in both arms' colours.
fn assert_screen_has_feeds_and_chunks(image: &image::RgbaImage) {
    let (w, h) = image.dimensions();
    let mut colours = std::collections::HashSet::new();
    let mut psm1 = 0;
    let mut psm2 = 0;
    let c1 = srt_widgets::theme::arm_colour(ArmId::Psm1, 0.5);
    let c2 = srt_widgets::theme::arm_colour(ArmId::Psm2, 0.5);
    let near = |p: &[u8; 4], c: egui::Color32| {
        (i32::from(p[0]) - i32::from(c.r())).abs() < 40
            && (i32::from(p[1]) - i32::from(c.g())).abs() < 40
            && (i32::from(p[2]) - i32::from(c.b())).abs() < 40
    };
    for y in (h / 6..h * 5 / 6).step_by(2) {
        for x in (w / 5..w * 4 / 5).step_by(2) {
            let p = image.get_pixel(x, y).0;
            colours.insert([p[0] / 8, p[1] / 8, p[2] / 8]);
            if near(&p, c1) {
                psm1 += 1;
            }
            if near(&p, c2) {
                psm2 += 1;
            }
        }
    }
    assert!(
        colours.len() > 200,
        "the feeds look blank ({} colours)",
        colours.len()
    );
    assert!(
        psm1 > 20 && psm2 > 20,
        "chunk overlays missing: {psm1} PSM1, {psm2} PSM2 pixels"
    );
}

/// Trained bundles, a rejected bundle, teleoperation and the task picker, through the
/// screen: a bundle shows its manifest and locks its representation, runs previews with
/// live latency once armed; a malformed bundle is refused with the field named and cannot be
/// armed; the clutch moves a tool in Idle and nothing moves without it; a new task rebuilds
/// the scene.
#[test]
fn bundles_rejections_teleoperation_and_task_switch() {
    let _serial = ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    // A copy of the tiny ACT bundle with a representation no policy has.
    let broken_tmp = tempfile::Builder::new()
        .prefix("srt-ui-bundles-")
        .tempdir()
        .unwrap();
    let broken = broken_tmp.path().to_path_buf();
    let broken_bundle = broken.join("broken_act");
    std::fs::create_dir_all(&broken_bundle).unwrap();
    std::fs::copy(
        root.join("policies/bundles/act_tiny/act.onnx"),
        broken_bundle.join("act.onnx"),
    )
    .unwrap();
    let manifest = std::fs::read_to_string(root.join("policies/bundles/act_tiny/manifest.toml"))
        .unwrap()
        .replace(
            "representation = \"hybrid_relative\"",
            "representation = \"polar\"",
        );
    std::fs::write(broken_bundle.join("manifest.toml"), manifest).unwrap();

    let mut config = ConsoleConfig::default();
    config.console.task = TaskId::from("tissue_lift");
    config.cameras.scale = 0.25;
    config.policies.dirs = vec![root.join("policies/bundles")];
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let app = ConsoleApp::launch(
        config,
        clock,
        Arc::new(srt_console::sim::SimFactory),
        None,
        &[],
    )
    .unwrap();
    let mut harness = Harness::builder()
        .with_size(egui::vec2(1600.0, 1000.0))
        .build_ui_state(|ui, app: &mut ConsoleApp| app.ui(ui), app);
    step_until(&mut harness, "Idle and four feeds", 30.0, |h| {
        shows_state(h, GateState::Idle)
            && h.state()
                .pipeline()
                .unwrap()
                .control
                .camera_times
                .all()
                .len()
                == 4
    });

    // The gamepad thread runs (no pad on this machine) and the screen says so.
    assert!(
        harness
            .query_all_by_label_contains("gamepad: no gamepad connected")
            .next()
            .is_some()
    );

    // Teleoperation: hold the clutch (C) and D: PSM1 moves right in the camera frame.
    let before = snapshot(&harness).robot.clone().unwrap().measured_poses();
    harness.key_down(Key::C);
    harness.key_down(Key::D);
    let until = Instant::now() + Duration::from_millis(500);
    while Instant::now() < until {
        harness.step();
        std::thread::sleep(Duration::from_millis(15));
    }
    harness.key_up(Key::D);
    harness.key_up(Key::C);
    step_until(&mut harness, "teleop to stop", 2.0, |h| {
        !snapshot(h).teleop_active
    });
    let after = snapshot(&harness).robot.clone().unwrap().measured_poses();
    let dx_m = after.psm1.translation.x - before.psm1.translation.x;
    assert!(dx_m > 0.003, "PSM1 moved {:.2} mm right", dx_m * 1e3);
    assert!(
        translation_distance_m(&after.psm2, &before.psm2) < 0.0005,
        "the other arm stayed"
    );
    // Without the clutch the keys move nothing.
    harness.key_down(Key::D);
    for _ in 0..10 {
        harness.step();
        std::thread::sleep(Duration::from_millis(15));
        assert!(
            !snapshot(&harness).teleop_active,
            "moved without the clutch"
        );
    }
    harness.key_up(Key::D);

    // The trained bundle: its manifest on the card, its representation fixed.
    pick(&mut harness, "Policy", "Bundle: act_tiny");
    step_until(&mut harness, "act_tiny to load", 60.0, |h| {
        let s = h.state().pipeline().unwrap().inference.status();
        s.loaded.is_some_and(|l| l.info.name == "act_tiny") || s.rejected.is_some()
    });
    let status = harness.state().pipeline().unwrap().inference.status();
    assert!(status.rejected.is_none(), "{:?}", status.rejected);
    assert!(
        harness
            .query_all_by_label_contains("fixed by bundle `act_tiny`")
            .next()
            .is_some(),
        "the representation lock says why"
    );
    assert!(
        harness
            .query_all_by_label_contains("knot_tying")
            .next()
            .is_some()
    );
    assert!(
        harness
            .query_all_by_label_contains("trained for knot_tying, but the scene is tissue_lift")
            .next()
            .is_some()
    );
    harness.get_by_label("ARM").click();
    step_until(&mut harness, "Armed with act_tiny", 5.0, |h| {
        shows_state(h, GateState::Armed)
    });
    step_until(&mut harness, "preview queries with latency", 20.0, |h| {
        h.state()
            .pipeline()
            .unwrap()
            .inference
            .status()
            .latency
            .queries
            >= 3
    });
    assert_eq!(
        snapshot(&harness).servo_commands,
        0,
        "previews never move the robot"
    );
    harness.get_by_label("DISARM").click();
    step_until(&mut harness, "Idle after disarming", 5.0, |h| {
        shows_state(h, GateState::Idle)
    });

    // The malformed bundle, opened from its directory: refused with the field named; ARM
    // does nothing.
    assert!(harness.query_by_label("Bundle: broken_act").is_none());
    harness.get_by_label("Bundle directory").focus();
    harness.step();
    harness
        .get_by_label("Bundle directory")
        .type_text(broken.to_str().unwrap());
    harness.step();
    harness.get_by_label("Open bundles").click();
    harness.step();
    harness.step();
    assert!(
        harness
            .query_all_by_label_contains("1 bundle(s) added")
            .next()
            .is_some()
    );
    pick(&mut harness, "Policy", "Bundle: broken_act");
    step_until(&mut harness, "the broken bundle's verdict", 30.0, |h| {
        h.state()
            .pipeline()
            .unwrap()
            .inference
            .status()
            .rejected
            .is_some()
    });
    let reason = harness
        .state()
        .pipeline()
        .unwrap()
        .inference
        .status()
        .rejected
        .unwrap()
        .1;
    assert!(
        reason.contains("polar") && reason.contains("manifest.toml"),
        "{reason}"
    );
    assert!(
        harness
            .query_all_by_label_contains("Rejected")
            .next()
            .is_some()
    );
    harness.get_by_label("ARM").click();
    for _ in 0..10 {
        harness.step();
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        shows_state(&harness, GateState::Idle),
        "a rejected bundle was armed"
    );

    // The task picker rebuilds the scene.
    pick(&mut harness, "Task", "Knot tying");
    step_until(&mut harness, "the knot scene", 60.0, |h| {
        h.state()
            .pipeline()
            .is_some_and(|p| p.task.as_str() == "knot_tying")
            && shows_state(h, GateState::Idle)
    });
}
