//! Headless demonstration generation speed, as a multiple of real time: the scripted expert
//! drives each task at 100 Hz, the simulation steps as fast as it can; with and without
//! rendering the four cameras at 224×224 and 30 fps (as recording a dataset would).
//!
//! `cargo bench -p srt-sim --bench demo_speed` prints, per task, the median over episodes of
//! simulated seconds per wall-clock second, and the success count. (Arguments criterion
//! passes to every bench are ignored.)

#![allow(
    missing_docs,
    clippy::unwrap_used,
    clippy::print_stdout,
    clippy::expect_used
)]

use std::time::Instant;

use srt_core::time::Timestamp;
use srt_sim::cameras::{CameraRigConfig, camera_views};
use srt_sim::render::SimRenderer;
use srt_sim::robot::RobotConfig;
use srt_sim::simulator::{Simulator, run_episode};
use srt_sim::tasks::{Task, TaskSpec, expert_for};

const EPISODES: u64 = 3;
const MAX_DURATION_S: f64 = 60.0;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let mut renderer = SimRenderer::new(Default::default()).unwrap();
    let rig = CameraRigConfig::all_at(224, 224);
    println!("demo generation speed (× real time), median of {EPISODES} episodes per task");
    println!(
        "{:<18} {:>12} {:>18} {:>10}",
        "task", "headless", "with 4×224² @30fps", "success"
    );
    for task in Task::ALL {
        let Ok(spec) = TaskSpec::default_for(task) else {
            println!("{:<18} (no scene file yet)", task.id());
            continue;
        };
        let mut plain = Vec::new();
        let mut rendered = Vec::new();
        let mut successes = 0;
        for seed in 0..EPISODES {
            let mut sim = Simulator::new(RobotConfig::default(), &spec, 100 + seed).unwrap();
            let mut expert = expert_for(&spec, 100 + seed);
            let t = Instant::now();
            let outcome = run_episode(&mut sim, expert.as_mut(), 0.01, MAX_DURATION_S);
            plain.push(outcome.duration_s / t.elapsed().as_secs_f64());
            successes += usize::from(outcome.success);

            // The same episode again, rendering every 1/30 s of simulated time.
            let mut sim = Simulator::new(RobotConfig::default(), &spec, 100 + seed).unwrap();
            let mut expert = expert_for(&spec, 100 + seed);
            let t = Instant::now();
            let mut simulated_s = 0.0;
            while simulated_s < outcome.duration_s {
                let slice = run_episode(&mut sim, expert.as_mut(), 0.01, 1.0 / 30.0);
                simulated_s += slice.duration_s;
                let robot = sim.robot();
                renderer
                    .render(
                        &sim.scene().visuals(),
                        &robot.world_from_workspace(),
                        camera_views(robot, &rig).as_slice(),
                        Timestamp::from_secs_f64(sim.time_s()),
                        0,
                    )
                    .unwrap();
                if slice.expert_finished || slice.duration_s <= 0.0 {
                    break;
                }
            }
            rendered.push(simulated_s / t.elapsed().as_secs_f64());
        }
        println!(
            "{:<18} {:>11.1}× {:>17.1}× {:>7}/{EPISODES}",
            task.id(),
            median(plain),
            median(rendered),
            successes
        );
    }
}
