//! Simulation plus rendering of all four cameras, per camera frame: the simulation advances
//! by one frame period (at its fixed 1 ms step) and then the four cameras are rendered.
//!
//! - `frame_224`: all four cameras at 224×224 with 1/60 s of simulation (goal ≥ 60 Hz, i.e.
//!   under 16.7 ms per iteration);
//! - `frame_default`: endoscope 1280×1024, wrist 640×480, with 1/30 s of simulation (goal
//!   ≥ 30 Hz, under 33.3 ms);
//! - the same split into simulation only and rendering only.

#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use srt_core::time::Timestamp;
use srt_sim::cameras::{CameraRigConfig, camera_views};
use srt_sim::render::SimRenderer;
use srt_sim::robot::RobotConfig;
use srt_sim::simulator::Simulator;
use srt_sim::tasks::{Task, TaskSpec};

fn render(renderer: &mut SimRenderer, sim: &Simulator, rig: &CameraRigConfig) -> usize {
    let robot = sim.robot();
    let frames = renderer
        .render(
            &sim.scene().visuals(),
            &robot.world_from_workspace(),
            camera_views(robot, rig).as_slice(),
            Timestamp::from_secs_f64(sim.time_s()),
            0,
        )
        .unwrap();
    frames.len()
}

fn bench(c: &mut Criterion) {
    let mut renderer = SimRenderer::new(Default::default()).unwrap();
    eprintln!("renderer: {}", renderer.adapter_description());
    let cases = [
        ("frame_224", CameraRigConfig::all_at(224, 224), 60.0),
        ("frame_default", CameraRigConfig::default(), 30.0),
    ];
    for task in [Task::NeedleHandover, Task::TissueLift, Task::KnotTying] {
        let Ok(spec) = TaskSpec::default_for(task) else {
            continue;
        };
        let mut sim = Simulator::new(RobotConfig::default(), &spec, 1).unwrap();
        let mut group = c.benchmark_group(format!("sim_{}", task.id()));
        group.sample_size(10);
        for (name, rig, fps) in &cases {
            let steps = (1.0 / (fps * sim.robot().config().step_s)).round() as usize;
            group.bench_function(*name, |b| {
                b.iter(|| {
                    for _ in 0..steps {
                        sim.step();
                    }
                    render(&mut renderer, &sim, rig)
                });
            });
            group.bench_function(format!("{name}_sim_only"), |b| {
                b.iter(|| {
                    for _ in 0..steps {
                        sim.step();
                    }
                });
            });
            group.bench_function(format!("{name}_render_only"), |b| {
                b.iter(|| render(&mut renderer, &sim, rig));
            });
        }
        group.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
