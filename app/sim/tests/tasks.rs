//! The tasks: the scripted experts succeed on randomized starts, the detectors are honest, task
//! files are checked.
//!
//! `SRT_SIM_SEEDS=N` sets the number of randomized starts per task (default 20; CI keeps the
//! default, which runs in well under a minute in release on two cores).
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::print_stdout,
    clippy::float_cmp,
    missing_docs
)]

use std::path::Path;
use std::time::Instant;

use nalgebra::Point3;
use srt_sim::error_model::ErrorPreset;
use srt_sim::robot::RobotConfig;
use srt_sim::scene::{MaterialKind, SceneError, VisualShape};
use srt_sim::simulator::{EpisodeOutcome, Simulator, run_episode};
use srt_sim::tasks::knot_tying::KnotTyingExpert;
use srt_sim::tasks::needle_handover::NeedleHandoverExpert;
use srt_sim::tasks::tissue_lift::TissueLiftExpert;
use srt_sim::tasks::{Expert, HoldStill, Task, TaskSpec, build_scene, expert_for};

const CONTROL_PERIOD_S: f64 = 0.01;

fn seeds() -> u64 {
    std::env::var("SRT_SIM_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20)
}

fn simulator(task: Task, preset: ErrorPreset, seed: u64) -> Simulator {
    let spec = TaskSpec::default_for(task).unwrap();
    Simulator::new(RobotConfig::with_preset(preset, seed), &spec, seed).unwrap()
}

fn episode(task: Task, preset: ErrorPreset, seed: u64, expert: &mut dyn Expert) -> EpisodeOutcome {
    let mut sim = simulator(task, preset, seed);
    let max = sim.spec().max_duration_s;
    run_episode(&mut sim, expert, CONTROL_PERIOD_S, max)
}

/// Runs the task's expert on `n` seeds; prints and returns the success rate.
fn success_rate(task: Task, preset: ErrorPreset, first_seed: u64, n: u64) -> f64 {
    let spec = TaskSpec::default_for(task).unwrap();
    let start = Instant::now();
    let mut sim_s = 0.0;
    let mut ok = 0;
    for seed in first_seed..first_seed + n {
        let mut expert = expert_for(&spec, seed);
        let out = episode(task, preset, seed, expert.as_mut());
        sim_s += out.duration_s;
        let limits: Vec<&String> = out
            .robot_messages
            .iter()
            .filter(|m| m.contains("limit"))
            .collect();
        if out.success {
            ok += 1;
        } else {
            println!(
                "{task} {} seed {seed}: failed in phase {:?} after {:.1} s: {}",
                preset.id(),
                out.final_phase,
                out.duration_s,
                out.final_detail
            );
        }
        assert!(
            limits.is_empty() || task == Task::KnotTying,
            "{task} seed {seed} ran into joint limits: {limits:?}"
        );
    }
    let wall = start.elapsed().as_secs_f64();
    let rate = f64::from(ok) / n as f64;
    println!(
        "{task} ({} preset): {ok}/{n} = {:.0} % succeeded; {:.1} s simulated in {:.1} s = {:.0}x real time",
        preset.id(),
        rate * 100.0,
        sim_s,
        wall,
        sim_s / wall
    );
    rate
}

#[test]
fn needle_handover_expert_succeeds_on_randomized_starts() {
    let rate = success_rate(Task::NeedleHandover, ErrorPreset::Realistic, 0, seeds());
    assert!(rate >= 0.9, "success rate {rate}");
}

#[test]
fn tissue_lift_expert_succeeds_on_randomized_starts() {
    let rate = success_rate(Task::TissueLift, ErrorPreset::Realistic, 0, seeds());
    assert!(rate >= 0.9, "success rate {rate}");
}

#[test]
fn experts_succeed_with_an_uncalibrated_robot() {
    let n = (seeds() / 2).max(4);
    for task in Task::ALL {
        let rate = success_rate(task, ErrorPreset::Uncalibrated, 100, n);
        assert!(rate >= 0.9, "{task}: success rate {rate}");
    }
}

/// The knot expert rehearses its wrap on a copy of the simulator and makes one that ties.
#[test]
fn knot_tying_expert_succeeds_on_randomized_starts() {
    let rate = success_rate(Task::KnotTying, ErrorPreset::Realistic, 0, seeds());
    assert!(rate >= 0.9, "success rate {rate}");
}

#[test]
fn holding_still_fails_every_task() {
    for task in Task::ALL {
        let mut still = HoldStill::new(3.0);
        let out = episode(task, ErrorPreset::Realistic, 7, &mut still);
        assert!(!out.success, "{task}: {}", out.final_detail);
        assert!(out.expert_finished);
    }
}

#[test]
fn tissue_lifted_below_the_threshold_is_not_a_success() {
    let spec = TaskSpec::default_for(Task::TissueLift).unwrap();
    let low = 0.5 * spec.success.lift_threshold_m;
    let mut expert = TissueLiftExpert::new(&spec, 3).with_lift(low);
    let out = episode(Task::TissueLift, ErrorPreset::Realistic, 3, &mut expert);
    assert!(!out.success, "{}", out.final_detail);
    // It was held at the corner, only not high enough.
    assert!(
        out.final_detail.contains("held by Some"),
        "{}",
        out.final_detail
    );
    assert!(
        out.final_detail.contains("0.0 mm from the corner"),
        "{}",
        out.final_detail
    );
    // The same demonstration with its full lift succeeds.
    let mut expert = TissueLiftExpert::new(&spec, 3);
    let out = episode(Task::TissueLift, ErrorPreset::Realistic, 3, &mut expert);
    assert!(out.success, "{}", out.final_detail);
}

#[test]
fn needle_held_by_both_arms_is_not_a_handover() {
    let spec = TaskSpec::default_for(Task::NeedleHandover).unwrap();
    let mut expert = NeedleHandoverExpert::new(&spec, 4).without_release();
    let out = episode(Task::NeedleHandover, ErrorPreset::Realistic, 4, &mut expert);
    assert!(!out.success, "{}", out.final_detail);
    assert!(
        out.final_detail.contains("held by [Psm1, Psm2]"),
        "{}",
        out.final_detail
    );
}

/// `n` points of the curve `f` on `[0, 1]`, jittered off exact degeneracies.
fn curve(n: usize, f: impl Fn(f64) -> Point3<f64>) -> Vec<Point3<f64>> {
    (0..n)
        .map(|i| {
            let t = i as f64 / (n - 1) as f64;
            let k = i as f64;
            f(t) + nalgebra::Vector3::new(
                (k * 12.9898).sin(),
                (k * 78.233).sin(),
                (k * 37.719).sin(),
            ) * 1e-6
        })
        .collect()
}

#[test]
fn knot_detector_needs_the_end_through_the_loop() {
    use std::f64::consts::TAU;
    let spec = TaskSpec::default_for(Task::KnotTying).unwrap();
    let mut scene = build_scene(&spec, 0);
    let n = scene.thread().unwrap().particle_count();
    let base = Point3::new(-0.02, 0.0, 0.006);
    // A loop with the end crossing over it, but not passed through: no knot.
    let curl = curve(n, |t| {
        let a = TAU * 1.2 * t;
        base + nalgebra::Vector3::new(
            0.03 * t + 0.006 * a.sin(),
            0.006 * (1.0 - a.cos()),
            0.001 * t,
        )
    });
    scene.set_thread_points(&curl).unwrap();
    let r = spec.success(&scene);
    assert!(!r.success, "{}", r.detail);
    assert!(r.detail.contains("determinant 1"), "{}", r.detail);
    // The same loop with the end passed through it (an opened trefoil, pulled long): a knot.
    let trefoil = curve(n, |t| {
        let s = 0.15 + (TAU - 0.3) * t;
        let p = nalgebra::Vector3::new(
            s.sin() + 2.0 * (2.0 * s).sin(),
            s.cos() - 2.0 * (2.0 * s).cos(),
            -(3.0 * s).sin(),
        );
        base + p * 0.003 + nalgebra::Vector3::new(0.0, 0.0, 0.012)
    });
    scene.set_thread_points(&trefoil).unwrap();
    let r = spec.success(&scene);
    assert!(r.success, "{}", r.detail);
    assert!(r.detail.contains("determinant 3"), "{}", r.detail);
}

#[test]
fn knot_expert_without_the_wrap_ties_nothing() {
    let spec = TaskSpec::default_for(Task::KnotTying).unwrap();
    let mut expert = KnotTyingExpert::new(&spec, 2).without_wrap();
    let out = episode(Task::KnotTying, ErrorPreset::Realistic, 2, &mut expert);
    assert!(!out.success, "{}", out.final_detail);
}

#[test]
fn every_project_task_file_loads_and_builds_deterministically() {
    for task in Task::ALL {
        let spec = TaskSpec::default_for(task).unwrap();
        assert_eq!(spec.task, task);
        assert_eq!(task.id().parse::<Task>().unwrap(), task);
        let a = build_scene(&spec, 11).visuals();
        let b = build_scene(&spec, 11).visuals();
        let c = build_scene(&spec, 12).visuals();
        assert_eq!(a, b, "{task}: same seed, same scene");
        assert_ne!(a, c, "{task}: another seed, another start");
        assert!(build_scene(&spec, 11).problem().is_none());
        let object = match task {
            Task::TissueLift => MaterialKind::Tissue,
            Task::NeedleHandover => MaterialKind::Needle,
            Task::KnotTying => MaterialKind::Thread,
        };
        assert!(a.iter().any(|v| v.material == object), "{task}");
    }
    assert!("suturing".parse::<Task>().is_err());
}

#[test]
fn visuals_include_the_instruments_after_a_step() {
    let mut sim = simulator(Task::NeedleHandover, ErrorPreset::Ideal, 1);
    sim.step();
    let visuals = sim.scene().visuals();
    let jaws = visuals
        .iter()
        .filter(|v| v.material == MaterialKind::ToolJaw)
        .count();
    assert_eq!(jaws, 4);
    assert!(
        visuals
            .iter()
            .any(|v| matches!(v.shape, VisualShape::NeedleArc { .. }))
    );
}

fn file_text(task: Task) -> String {
    std::fs::read_to_string(
        srt_sim::tasks::default_scene_dir()
            .unwrap()
            .join(format!("{}.toml", task.id())),
    )
    .unwrap()
}

#[test]
fn malformed_task_files_name_the_file_and_the_field() {
    let path = Path::new("assets/scenes/needle_handover.toml");
    let text = file_text(Task::NeedleHandover);
    // A wrong type.
    let bad_type = text.replacen("radius_m = 0.008", "radius_m = \"big\"", 1);
    assert_ne!(bad_type, text);
    let e = TaskSpec::parse(path, &bad_type).unwrap_err();
    assert!(matches!(e, SceneError::Parse { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(
        msg.starts_with("assets/scenes/needle_handover.toml: "),
        "{msg}"
    );
    assert!(msg.contains("radius_m"), "{msg}");
    assert!(msg.contains("line"), "{msg}");
    // An out-of-range value.
    let too_big = text.replacen("radius_m = 0.008", "radius_m = 0.5", 1);
    let e = TaskSpec::parse(path, &too_big).unwrap_err();
    assert_eq!(
        e.to_string(),
        "assets/scenes/needle_handover.toml: needle.radius_m: must be in [0.002, 0.03], got 0.5"
    );
    // An unknown field.
    let unknown = text.replacen("[needle]", "[needle]\nradius_mm = 8", 1);
    let msg = TaskSpec::parse(path, &unknown).unwrap_err().to_string();
    assert!(msg.contains("radius_mm"), "{msg}");
    // A start box off the pad.
    let off = file_text(Task::TissueLift).replacen(
        "half_extents_m = [0.008, 0.006]",
        "half_extents_m = [0.05, 0.006]",
        1,
    );
    let msg = TaskSpec::parse(Path::new("t.toml"), &off)
        .unwrap_err()
        .to_string();
    assert!(msg.starts_with("t.toml: start."), "{msg}");
    // A missing file.
    let msg = TaskSpec::load(Path::new("/nonexistent/knot.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        msg.starts_with("/nonexistent/knot.toml: cannot read"),
        "{msg}"
    );
}
