//! The scripted expert as a chunking policy: representations agree where the kinematics are
//! right, chunks are smooth and anchored at the measured pose, and closed loop (the way the
//! console runs it) the relative representations succeed where camera-centric misses.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::print_stdout,
    clippy::float_cmp,
    missing_docs
)]

use std::time::Instant;

use srt_core::backend::{ArmCommand, RobotCommand};
use srt_core::frames::{
    ArmId, BimanualTarget, Pose, rotation_distance_rad, translation_distance_m,
};
use srt_core::representation::ActionRepresentation;
use srt_sim::error_model::ErrorPreset;
use srt_sim::robot::RobotConfig;
use srt_sim::scripted_policy::{
    ScriptedChunk, ScriptedPolicy, ScriptedPolicyConfig, ScriptedPolicyError,
};
use srt_sim::simulator::Simulator;
use srt_sim::tasks::{Task, TaskSpec};

/// Targets executed per chunk before the next query (the console's receding horizon).
const EXECUTE: usize = 20;
const RELATIVE: [ActionRepresentation; 2] = [
    ActionRepresentation::ToolCentric,
    ActionRepresentation::HybridRelative,
];

fn spec(task: Task) -> TaskSpec {
    TaskSpec::default_for(task).unwrap()
}

fn simulator(task: Task, preset: ErrorPreset, seed: u64) -> Simulator {
    Simulator::new(RobotConfig::with_preset(preset, seed), &spec(task), seed).unwrap()
}

fn policy(task: Task, seed: u64, representation: ActionRepresentation) -> ScriptedPolicy {
    ScriptedPolicy::new(
        &spec(task),
        seed,
        representation,
        ScriptedPolicyConfig::default(),
    )
    .unwrap()
}

fn measured(sim: &Simulator, arm: ArmId) -> Pose {
    sim.robot().measured_camera_from_tool(arm)
}

/// Sends one bimanual target as `servo_cp` and steps one policy step.
fn execute(sim: &mut Simulator, target: &BimanualTarget, step_s: f64) {
    for (arm, t) in target.iter() {
        let _ = sim.robot_mut().command(RobotCommand {
            arm,
            command: ArmCommand::ServoCp {
                camera_from_tool: t.camera_from_tool,
                jaw_rad: t.jaw_rad,
            },
        });
    }
    let n = (step_s / sim.robot().config().step_s).round() as usize;
    for _ in 0..n {
        sim.step();
    }
}

/// The largest step between two consecutive targets: position (m), rotation (rad), jaw (rad).
fn step_between(previous: &BimanualTarget, next: &BimanualTarget) -> (f64, f64, f64) {
    ArmId::ALL.iter().fold((0.0, 0.0, 0.0), |(p, r, j), arm| {
        let (a, b) = (previous.get(*arm), next.get(*arm));
        (
            p.max(translation_distance_m(
                &a.camera_from_tool,
                &b.camera_from_tool,
            )),
            r.max(rotation_distance_rad(
                &a.camera_from_tool,
                &b.camera_from_tool,
            )),
            j.max((a.jaw_rad - b.jaw_rad).abs()),
        )
    })
}

/// Asserts a step within `(position m, rotation rad, jaw rad)` limits.
fn assert_step_within(step: (f64, f64, f64), limits: (f64, f64, f64), context: &str) {
    assert!(
        step.0 < limits.0 && step.1 < limits.1 && step.2 < limits.2,
        "{context}: step of {:.3} mm, {:.4} rad, jaw {:.4} rad",
        step.0 * 1e3,
        step.1,
        step.2
    );
}

/// The console's safety-gate limits per 10 ms tick: 1 mm, 0.02 rad, jaw 0.05 rad.
const GATE: (f64, f64, f64) = (1e-3, 0.02, 0.05);
/// Between chunks (a re-anchoring), twice the gate: see
/// [`relative_chunks_start_at_the_measured_pose_and_are_smooth`].
const SEAM: (f64, f64, f64) = (2e-3, 0.04, 0.05);

/// What one closed-loop run did.
#[derive(Debug)]
struct Run {
    success: bool,
    detail: String,
    final_phase: &'static str,
    /// TRUE tool position error against the expert's desired pose, at the first step of the
    /// grip phase (the tool sits at its grasp pose), worst arm, m.
    grasp_error_m: Option<f64>,
    /// Largest distance of an executed target from the measured pose when it was sent, m.
    max_target_offset_m: f64,
    /// Largest step between consecutive executed targets of one chunk.
    max_step: (f64, f64, f64),
    /// Largest step from a chunk's last executed target to the next chunk's first.
    max_seam: (f64, f64, f64),
    queries: usize,
    query_ms: f64,
    max_query_ms: f64,
    simulated_s: f64,
}

/// Runs the policy the way the console does: query on a fresh snapshot, execute the first
/// [`EXECUTE`] targets on the real simulator, advance the policy time, again; until the
/// expert is done, `stop` says so, or `max_s` of policy time.
fn closed_loop(
    task: Task,
    preset: ErrorPreset,
    seed: u64,
    representation: ActionRepresentation,
    max_s: f64,
    check_smoothness: bool,
    stop: impl Fn(&Run) -> bool,
) -> Run {
    let mut real = simulator(task, preset, seed);
    let mut policy = policy(task, seed, representation);
    let step_s = policy.step_s();
    let mut tau = 0.0;
    let mut run = Run {
        success: false,
        detail: String::new(),
        final_phase: "start",
        grasp_error_m: None,
        max_target_offset_m: 0.0,
        max_step: (0.0, 0.0, 0.0),
        max_seam: (0.0, 0.0, 0.0),
        queries: 0,
        query_ms: 0.0,
        max_query_ms: 0.0,
        simulated_s: 0.0,
    };
    let mut previous: Option<BimanualTarget> = None;
    let mut done = false;
    while tau < max_s && !done && !stop(&run) {
        let snapshot = real.clone();
        let t0 = Instant::now();
        let chunk = policy.query(&snapshot, tau).unwrap();
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        run.query_ms += ms;
        run.max_query_ms = run.max_query_ms.max(ms);
        run.queries += 1;
        for arm in ArmId::ALL {
            let d = translation_distance_m(
                &chunk.targets[0].get(arm).camera_from_tool,
                &measured(&real, arm),
            );
            if check_smoothness {
                assert!(
                    d < 3e-3,
                    "{task} {representation} τ = {tau:.2}: first target {:.2} mm from the measured pose",
                    d * 1e3
                );
            }
        }
        for k in 0..EXECUTE {
            let target = &chunk.targets[k];
            for arm in ArmId::ALL {
                let offset = translation_distance_m(
                    &target.get(arm).camera_from_tool,
                    &measured(&real, arm),
                );
                run.max_target_offset_m = run.max_target_offset_m.max(offset);
            }
            if let Some(p) = &previous {
                let step = step_between(p, target);
                let (max, limits) = if k == 0 {
                    (&mut run.max_seam, SEAM)
                } else {
                    (&mut run.max_step, GATE)
                };
                *max = (max.0.max(step.0), max.1.max(step.1), max.2.max(step.2));
                if check_smoothness {
                    let context = format!("{task} {representation} τ = {tau:.2} + {k}");
                    assert_step_within(step, limits, &context);
                }
            }
            execute(&mut real, target, step_s);
            previous = Some(*target);
            run.simulated_s += step_s;
            if run.grasp_error_m.is_none() && chunk.phases[k] == "grip" {
                let error = ArmId::ALL
                    .iter()
                    .map(|arm| {
                        translation_distance_m(
                            &real.robot().true_camera_from_tool(*arm),
                            &chunk.desired[k].get(*arm).camera_from_tool,
                        )
                    })
                    .fold(0.0, f64::max);
                run.grasp_error_m = Some(error);
            }
            run.final_phase = chunk.phases[k];
            if chunk.finished_at == Some(k) {
                done = true;
                break;
            }
        }
        tau += EXECUTE as f64 * step_s;
    }
    let report = real.success();
    run.success = report.success;
    run.detail = report.detail;
    run
}

fn print_run(task: Task, preset: ErrorPreset, seed: u64, r: ActionRepresentation, run: &Run) {
    println!(
        "{task} {} seed {seed} {r}: success {} ({}), phase {:?}, grasp error {}, farthest target {:.1} mm, largest step {:.2} mm {:.4} rad jaw {:.3} rad, at a seam {:.2} mm {:.4} rad jaw {:.3} rad; {} queries, {:.1} ms each (longest {:.0} ms); {:.1} s simulated",
        preset.id(),
        run.success,
        run.detail,
        run.final_phase,
        run.grasp_error_m
            .map_or("-".to_owned(), |e| format!("{:.2} mm", e * 1e3)),
        run.max_target_offset_m * 1e3,
        run.max_step.0 * 1e3,
        run.max_step.1,
        run.max_step.2,
        run.max_seam.0 * 1e3,
        run.max_seam.1,
        run.max_seam.2,
        run.queries,
        run.query_ms / run.queries.max(1) as f64,
        run.max_query_ms,
        run.simulated_s,
    );
}

fn max_target_difference_m(a: &ScriptedChunk, b: &ScriptedChunk) -> f64 {
    a.targets
        .iter()
        .zip(&b.targets)
        .flat_map(|(x, y)| {
            ArmId::ALL.map(|arm| {
                translation_distance_m(&x.get(arm).camera_from_tool, &y.get(arm).camera_from_tool)
                    .max(rotation_distance_rad(
                        &x.get(arm).camera_from_tool,
                        &y.get(arm).camera_from_tool,
                    ))
                    .max((x.get(arm).jaw_rad - y.get(arm).jaw_rad).abs())
            })
        })
        .fold(0.0, f64::max)
}

/// (1) REPORTED = TRUE: all three representations decode to the same chunk.
#[test]
fn with_exact_kinematics_every_representation_gives_the_same_chunk() {
    for task in [Task::TissueLift, Task::NeedleHandover] {
        let mut real = simulator(task, ErrorPreset::Ideal, 4);
        let mut policy = policy(task, 4, ActionRepresentation::ToolCentric);
        let step_s = policy.step_s();
        // Get moving first, so that the chunks are not all at rest.
        let mut tau = 0.0;
        for _ in 0..5 {
            let chunk = policy.query(&real, tau).unwrap();
            for target in &chunk.targets[..EXECUTE] {
                execute(&mut real, target, step_s);
            }
            tau += EXECUTE as f64 * step_s;
        }
        let chunks: Vec<ScriptedChunk> = ActionRepresentation::ALL
            .iter()
            .map(|r| {
                policy.set_representation(*r);
                assert_eq!(policy.representation(), *r);
                policy.query(&real, tau).unwrap()
            })
            .collect();
        let first = &chunks[0].targets;
        let travel = translation_distance_m(
            &first[0].psm1.camera_from_tool,
            &first[first.len() - 1].psm1.camera_from_tool,
        )
        .max(translation_distance_m(
            &first[0].psm2.camera_from_tool,
            &first[first.len() - 1].psm2.camera_from_tool,
        ));
        assert!(travel > 1e-3, "{task}: the chunk moves {travel} m");
        for c in &chunks[1..] {
            let d = max_target_difference_m(&chunks[0], c);
            assert!(d < 1e-9, "{task}: representations differ by {d}");
        }
        // The encodings do differ: camera-centric is absolute, the others relative.
        assert!((chunks[0].encoded[0][0] - chunks[1].encoded[0][0]).abs() > 1e-3);
    }
}

/// (2) Chunks start at the measured pose and move within the safety gate's limits
/// (realistic preset, relative representations). Across the seam between two chunks the
/// step may be larger, up to 1.5 mm and 0.03 rad here (seed 5): the new anchor takes up the
/// backlash the robot accumulated while executing the previous chunk (measured on the motor
/// side, TRUE on the link side), a correction a per-tick controller spreads over ticks and a
/// chunk defers to its next anchor. Without backlash the seams are as smooth as the chunks
/// (0.22 mm, 0.014 rad). The console should blend chunks (temporal ensembling) or rate-limit
/// rather than fault on such a step.
#[test]
fn relative_chunks_start_at_the_measured_pose_and_are_smooth() {
    for task in [Task::TissueLift, Task::NeedleHandover] {
        for r in RELATIVE {
            let run = closed_loop(task, ErrorPreset::Realistic, 5, r, 6.0, true, |_| false);
            print_run(task, ErrorPreset::Realistic, 5, r, &run);
            assert!(
                run.max_target_offset_m < 3e-3,
                "{task} {r}: a target {:.2} mm from the measured pose",
                run.max_target_offset_m * 1e3
            );
        }
    }
}

/// (3) Closed loop with an uncalibrated robot: the relative representations grasp where the
/// expert meant and succeed; camera-centric misses the grasp point by the kinematic error.
#[test]
fn with_an_uncalibrated_robot_relative_actions_succeed_and_camera_centric_misses() {
    let preset = ErrorPreset::Uncalibrated;
    for task in [Task::TissueLift, Task::NeedleHandover] {
        let max_s = spec(task).max_duration_s;
        for seed in [0, 1] {
            for r in RELATIVE {
                let run = closed_loop(task, preset, seed, r, max_s, false, |_| false);
                print_run(task, preset, seed, r, &run);
                assert!(run.success, "{task} seed {seed} {r}: {}", run.detail);
                let e = run.grasp_error_m.expect("a grip phase");
                assert!(e < 1e-3, "{task} seed {seed} {r}: grasp error {e}");
            }
            // Camera-centric: only as far as its first grip (the retries take long).
            let r = ActionRepresentation::CameraCentric;
            let run = closed_loop(task, preset, seed, r, max_s, false, |run| {
                run.grasp_error_m.is_some()
            });
            print_run(task, preset, seed, r, &run);
            let e = run.grasp_error_m.expect("a grip phase");
            assert!(
                e > 3e-3,
                "{task} seed {seed} camera-centric: grasp error {e}"
            );
            assert!(
                run.max_target_offset_m > 3e-3,
                "camera-centric targets sit off the measured pose"
            );
        }
    }
}

/// Camera-centric to the end: the expert retries its missed grasp and gives up.
#[test]
#[ignore = "slow: runs camera-centric through every retry"]
fn camera_centric_fails_the_tissue_lift_with_an_uncalibrated_robot() {
    let task = Task::TissueLift;
    let max_s = spec(task).max_duration_s;
    for seed in [0, 1] {
        let r = ActionRepresentation::CameraCentric;
        let run = closed_loop(
            task,
            ErrorPreset::Uncalibrated,
            seed,
            r,
            max_s,
            false,
            |_| false,
        );
        print_run(task, ErrorPreset::Uncalibrated, seed, r, &run);
        assert!(!run.success, "{}", run.detail);
    }
}

/// (4) A pause (the robot holds for 3 s) changes nothing: the chunk at the same policy time
/// starts where the robot is.
#[test]
fn a_pause_does_not_make_the_next_chunk_jump() {
    let task = Task::TissueLift;
    let mut real = simulator(task, ErrorPreset::Realistic, 6);
    let mut policy = policy(task, 6, ActionRepresentation::ToolCentric);
    let step_s = policy.step_s();
    let mut tau = 0.0;
    for _ in 0..8 {
        let chunk = policy.query(&real, tau).unwrap();
        for target in &chunk.targets[..EXECUTE] {
            execute(&mut real, target, step_s);
        }
        tau += EXECUTE as f64 * step_s;
    }
    // Pause while the expert is moving.
    let moving = |chunk: &ScriptedChunk| {
        ArmId::ALL
            .map(|arm| {
                translation_distance_m(
                    &chunk.targets[0].get(arm).camera_from_tool,
                    &chunk.targets[EXECUTE].get(arm).camera_from_tool,
                )
            })
            .into_iter()
            .fold(0.0, f64::max)
    };
    let mut before = policy.query(&real, tau).unwrap();
    while moving(&before) < 2e-3 {
        for target in &before.targets[..EXECUTE] {
            execute(&mut real, target, step_s);
        }
        tau += EXECUTE as f64 * step_s;
        assert!(tau < 10.0, "the expert never moves");
        before = policy.query(&real, tau).unwrap();
    }
    println!("pausing at τ = {tau:.2} s, phase {:?}", before.phase);
    // Hold: no commands for 3 s; the robot stays at its last goal.
    for _ in 0..(3.0 / real.robot().config().step_s).round() as usize {
        real.step();
    }
    let after = policy.query(&real, tau).unwrap();
    for arm in ArmId::ALL {
        let first = after.targets[0].get(arm);
        let d = translation_distance_m(&first.camera_from_tool, &measured(&real, arm));
        assert!(d < 3e-3, "{arm}: {:.2} mm from the measured pose", d * 1e3);
        let same = translation_distance_m(
            &first.camera_from_tool,
            &before.targets[0].get(arm).camera_from_tool,
        );
        assert!(
            same < 1e-3,
            "{arm}: moved {:.2} mm by the pause",
            same * 1e3
        );
    }
    assert_eq!(after.phase, before.phase);
    // Going on from there still finishes the task.
    let mut chunk = after;
    for _ in 0..200 {
        let mut done = false;
        for (k, target) in chunk.targets[..EXECUTE].iter().enumerate() {
            execute(&mut real, target, step_s);
            if chunk.finished_at == Some(k) {
                done = true;
                break;
            }
        }
        if done {
            break;
        }
        tau += EXECUTE as f64 * step_s;
        chunk = policy.query(&real, tau).unwrap();
    }
    assert!(real.success().success, "{}", real.success().detail);
}

/// A reset starts the demonstration over; a policy time before every checkpoint does too.
#[test]
fn reset_and_rewound_time_start_a_fresh_expert() {
    let task = Task::TissueLift;
    let real = simulator(task, ErrorPreset::Realistic, 8);
    let mut policy = policy(task, 8, ActionRepresentation::HybridRelative);
    let first = policy.query(&real, 0.0).unwrap();
    let later = policy.query(&real, 0.3).unwrap();
    let again = policy.query(&real, 0.3).unwrap();
    assert!(max_target_difference_m(&later, &again) < 1e-12);
    let rewound = policy.query(&real, 0.0).unwrap();
    assert!(max_target_difference_m(&first, &rewound) < 1e-12);
    policy.reset();
    let fresh = policy.query(&real, 0.0).unwrap();
    assert!(max_target_difference_m(&first, &fresh) < 1e-12);
    assert_eq!(first.targets.len(), policy.chunk_len());
    assert_eq!(first.encoded.len(), policy.chunk_len());
}

/// (5) A snapshot of another task is refused, naming both.
#[test]
fn a_snapshot_of_another_task_is_refused() {
    let mut policy = policy(Task::TissueLift, 0, ActionRepresentation::ToolCentric);
    let other = simulator(Task::NeedleHandover, ErrorPreset::Realistic, 0);
    let e = policy.query(&other, 0.0).unwrap_err();
    assert!(matches!(e, ScriptedPolicyError::WrongTask { .. }), "{e}");
    let text = e.to_string();
    assert!(
        text.contains("tissue_lift") && text.contains("needle_handover"),
        "{text}"
    );
    let real = simulator(Task::TissueLift, ErrorPreset::Realistic, 0);
    let e = policy.query(&real, f64::NAN).unwrap_err();
    assert!(matches!(e, ScriptedPolicyError::NonFiniteTime(_)), "{e}");
    let mut odd = ScriptedPolicy::new(
        &spec(Task::TissueLift),
        0,
        ActionRepresentation::ToolCentric,
        ScriptedPolicyConfig {
            chunk_len: 10,
            step_s: 0.0105,
        },
    )
    .unwrap();
    let e = odd.query(&real, 0.0).unwrap_err();
    assert!(matches!(e, ScriptedPolicyError::StepMismatch { .. }), "{e}");
}

/// What a snapshot and a query cost, per task, at the start and 3 s into the demonstration
/// (printed; the console's inference thread waits for them).
#[test]
fn snapshot_and_query_cost() {
    for task in Task::ALL {
        let mut real = simulator(task, ErrorPreset::Realistic, 3);
        let mut policy = policy(task, 3, ActionRepresentation::ToolCentric);
        let step_s = policy.step_s();
        let mut tau = 0.0;
        for at_s in [0.0, 3.0] {
            while tau < at_s - 1e-9 {
                let chunk = policy.query(&real, tau).unwrap();
                for target in &chunk.targets[..EXECUTE] {
                    execute(&mut real, target, step_s);
                }
                tau += EXECUTE as f64 * step_s;
            }
            let n: u32 = 200;
            let t0 = Instant::now();
            let mut steps = 0;
            for _ in 0..n {
                let copy = std::hint::black_box(real.clone());
                steps += copy.steps();
            }
            let clone_us = t0.elapsed().as_secs_f64() * 1e6 / f64::from(n);
            assert_eq!(steps, u64::from(n) * real.steps());
            let q: u32 = 5;
            let t0 = Instant::now();
            let mut phase = "";
            for _ in 0..q {
                let chunk = policy.query(&real, tau).unwrap();
                assert_eq!(chunk.targets.len(), policy.chunk_len());
                phase = chunk.phase;
            }
            let query_ms = t0.elapsed().as_secs_f64() * 1e3 / f64::from(q);
            println!(
                "{task} at {at_s} s ({phase}): snapshot clone {clone_us:.1} µs; query ({} x {} s rollout) {query_ms:.1} ms",
                policy.chunk_len(),
                policy.step_s()
            );
        }
    }
}

/// The knot, closed loop (the expert rehearses its wrap inside some queries: seconds each).
#[test]
#[ignore = "slow: the knot expert rehearses inside queries"]
fn knot_tying_closed_loop() {
    let task = Task::KnotTying;
    let max_s = spec(task).max_duration_s;
    for r in ActionRepresentation::ALL {
        let run = closed_loop(task, ErrorPreset::Realistic, 0, r, max_s, false, |_| false);
        print_run(task, ErrorPreset::Realistic, 0, r, &run);
        if r.is_relative() {
            assert!(run.success, "{r}: {}", run.detail);
        }
    }
}
