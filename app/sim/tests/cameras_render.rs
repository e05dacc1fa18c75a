//! The simulator's cameras end to end: robot → camera poses → renderer → frames. What a
//! camera's intrinsics and extrinsics say is where a thing is, is where it is drawn.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::sync::Arc;
use std::time::Duration;

use nalgebra::Point3;
use srt_core::backend::RobotBackend;
use srt_core::camera::{CameraFrame, CameraId, CameraSource};
use srt_core::frames::ArmId;
use srt_core::time::{ManualClock, Timestamp};
use srt_sim::backend::{SimBackend, SimBackendConfig, TaskSimulation};
use srt_sim::cameras::{CameraRigConfig, camera_views};
use srt_sim::error_model::ErrorPreset;
use srt_sim::render::SimRenderer;
use srt_sim::robot::RobotConfig;
use srt_sim::simulator::Simulator;
use srt_sim::tasks::{Task, TaskSpec};

fn simulator(preset: ErrorPreset) -> Simulator {
    let spec = TaskSpec::default_for(Task::NeedleHandover).unwrap();
    Simulator::new(RobotConfig::with_preset(preset, 2), &spec, 1).unwrap()
}

fn render(sim: &Simulator, rig: &CameraRigConfig) -> Vec<CameraFrame> {
    let mut renderer = SimRenderer::new(Default::default()).unwrap();
    let robot = sim.robot();
    renderer
        .render(
            &sim.scene().visuals(),
            &robot.world_from_workspace(),
            camera_views(robot, rig).as_slice(),
            Timestamp::from_nanos(0),
            0,
        )
        .unwrap()
}

fn pixel(frame: &CameraFrame, x: f64, y: f64) -> [i32; 3] {
    let (x, y) = (x.round() as usize, y.round() as usize);
    let at = (y * frame.width_px as usize + x) * 3;
    [0, 1, 2].map(|c| i32::from(frame.pixels[at + c]))
}

#[test]
fn tools_and_pad_are_drawn_where_the_cameras_project_them() {
    let sim = simulator(ErrorPreset::Realistic);
    let rig = CameraRigConfig::all_at(320, 256);
    let frames = render(&sim, &rig);
    let views = camera_views(sim.robot(), &rig);
    assert_eq!(frames.len(), 4);
    let world_from_workspace = sim.robot().world_from_workspace();
    for (frame, view) in frames.iter().zip(views.values()).take(2) {
        assert_eq!((frame.width_px, frame.height_px), (320, 256));
        let camera_from_world = view.world_from_camera.inverse();
        // A point on each shaft, 1.5 cm behind the wrist: grey metal.
        for arm in ArmId::ALL {
            let shaft = sim.robot().true_world_from_shaft(arm) * Point3::new(0.0, 0.0, -0.015);
            let px = view
                .intrinsics
                .project(&(camera_from_world * shaft))
                .unwrap();
            let [r, g, b] = pixel(frame, px.x, px.y);
            assert!(
                (r - b).abs() < 30 && (r - g).abs() < 30,
                "{:?} {arm} shaft at {px}: {r},{g},{b}",
                frame.camera
            );
        }
        // The pad's centre, 2 cm ahead of the needle-free middle: pink.
        let pad_top = sim.scene().pad_top_m();
        let pad = world_from_workspace * Point3::new(0.0, -0.02, pad_top);
        let px = view.intrinsics.project(&(camera_from_world * pad)).unwrap();
        let [r, _, b] = pixel(frame, px.x, px.y);
        assert!(r > b + 20, "{:?} pad at {px}: r {r} b {b}", frame.camera);
    }
    // The wrist images are not blank.
    for frame in &frames[2..] {
        let n = frame.pixels.len() as f64;
        let mean = frame.pixels.iter().map(|v| f64::from(*v)).sum::<f64>() / n;
        let var = frame
            .pixels
            .iter()
            .map(|v| (f64::from(*v) - mean).powi(2))
            .sum::<f64>()
            / n;
        assert!(var.sqrt() > 15.0, "{:?} is nearly uniform", frame.camera);
    }
}

#[test]
fn rendering_is_deterministic() {
    let sim = simulator(ErrorPreset::Realistic);
    let rig = CameraRigConfig::all_at(224, 224);
    let a = render(&sim, &rig);
    let b = render(&sim, &rig);
    for (x, y) in a.iter().zip(&b) {
        assert!(
            x.pixels == y.pixels,
            "{:?} differs between two renders",
            x.camera
        );
    }
}

#[test]
fn the_backend_streams_frames_from_all_four_cameras() {
    let clock = Arc::new(ManualClock::new(Timestamp::from_nanos(5_000_000_000)));
    let core = TaskSimulation {
        simulator: simulator(ErrorPreset::Realistic),
        rig: CameraRigConfig::all_at(224, 224),
    };
    let mut backend = SimBackend::start(core, clock.clone(), SimBackendConfig::default()).unwrap();
    let mut cameras = backend.cameras();
    let mut got: Vec<Option<CameraFrame>> = vec![None; 4];
    for _ in 0..3000 {
        clock.advance_s(0.005);
        std::thread::sleep(Duration::from_millis(2));
        for (slot, camera) in got.iter_mut().zip(&mut cameras) {
            if let Some(frame) = camera.latest().unwrap() {
                *slot = Some(frame);
            }
        }
        let _ = backend.latest_state().unwrap();
        if got
            .iter()
            .all(|f| f.as_ref().is_some_and(|f| f.sequence >= 2))
        {
            break;
        }
    }
    for (frame, id) in got.iter().zip(CameraId::ALL) {
        let frame = frame
            .as_ref()
            .unwrap_or_else(|| panic!("no frames from {id:?}"));
        assert_eq!(frame.camera, id);
        frame.validate().unwrap();
        assert!(frame.captured_at >= Timestamp::from_nanos(5_000_000_000));
        assert!(frame.intrinsics.is_some() && frame.endoscope_from_camera.is_some());
    }
}
