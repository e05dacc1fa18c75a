//! The tasks: experts succeed, detectors are honest.
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::print_stdout,
    missing_docs
)]

use srt_sim::error_model::ErrorPreset;
use srt_sim::robot::RobotConfig;
use srt_sim::simulator::{Simulator, run_episode};
use srt_sim::tasks::{Task, TaskSpec, expert_for};

#[test]
#[ignore]
fn explore() {
    let task: Task = std::env::var("TASK")
        .unwrap_or("needle_handover".into())
        .parse()
        .unwrap();
    let n: u64 = std::env::var("N")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    let spec = TaskSpec::default_for(task).unwrap();
    for seed in 0..n {
        let mut sim = Simulator::new(
            RobotConfig::with_preset(ErrorPreset::Realistic, seed),
            &spec,
            seed,
        )
        .unwrap();
        let mut expert = expert_for(&spec, seed);
        let t0 = std::time::Instant::now();
        let out = run_episode(&mut sim, expert.as_mut(), 0.01, spec.max_duration_s);
        println!(
            "seed {seed}: {} {:.1}s sim in {:.1}s wall, phase {}, {} | msgs {:?}",
            out.success,
            out.duration_s,
            t0.elapsed().as_secs_f64(),
            out.final_phase,
            out.final_detail,
            out.robot_messages.iter().take(3).collect::<Vec<_>>()
        );
    }
}

#[test]
#[ignore]
fn trace() {
    use srt_core::backend::{ArmCommand, RobotCommand};
    use srt_core::frames::ArmId;
    let task: Task = std::env::var("TASK")
        .unwrap_or("needle_handover".into())
        .parse()
        .unwrap();
    let seed: u64 = std::env::var("SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let spec = TaskSpec::default_for(task).unwrap();
    let mut sim = Simulator::new(
        RobotConfig::with_preset(ErrorPreset::Realistic, seed),
        &spec,
        seed,
    )
    .unwrap();
    let mut expert = expert_for(&spec, seed);
    let mut last_phase = "";
    let mut k = 0;
    while sim.time_s() < spec.max_duration_s && !expert.finished() {
        let t = expert.act(&sim.observation());
        for (arm, target) in t.iter() {
            let _ = sim.robot_mut().command(RobotCommand {
                arm,
                command: ArmCommand::ServoCp {
                    camera_from_tool: target.camera_from_tool,
                    jaw_rad: target.jaw_rad,
                },
            });
        }
        for _ in 0..10 {
            sim.step();
        }
        k += 1;
        if expert.phase() != last_phase || k % 20 == 0 {
            last_phase = expert.phase();
            let s = sim.scene();
            let mut line = format!("{:6.2} {:28}", sim.time_s(), expert.phase());
            for arm in ArmId::ALL {
                let p = s.instrument_pose(arm).unwrap();
                let o = p.workspace_from_tool.translation.vector * 1e3;
                line += &format!(
                    " | {arm} o=({:6.1},{:6.1},{:6.1}) jaw {:5.2} held {:?}",
                    o.x,
                    o.y,
                    o.z,
                    p.jaw_rad,
                    s.held_by(arm)
                );
            }
            if let Some((_, n)) = s.needle() {
                let c = n.translation.vector * 1e3;
                line += &format!(" | needle ({:5.1},{:5.1},{:5.1})", c.x, c.y, c.z);
            }
            println!("{line}");
        }
    }
    println!("{:?}", sim.success());
}
