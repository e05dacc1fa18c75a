//! A copy of the simulator steps exactly as the original, which is what lets an expert
//! rehearse a move before it makes it (the knot expert rehearses its wrap).
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::float_cmp,
    missing_docs
)]

use srt_core::frames::ArmId;
use srt_sim::error_model::ErrorPreset;
use srt_sim::robot::RobotConfig;
use srt_sim::simulator::{Simulator, run_episode};
use srt_sim::tasks::knot_tying::KnotTyingExpert;
use srt_sim::tasks::needle_handover::NeedleHandoverExpert;
use srt_sim::tasks::{Expert, Task, TaskSpec, rehearse};

const CONTROL_PERIOD_S: f64 = 0.01;

fn simulator(task: Task, seed: u64) -> Simulator {
    let spec = TaskSpec::default_for(task).unwrap();
    Simulator::new(
        RobotConfig::with_preset(ErrorPreset::Realistic, seed),
        &spec,
        seed,
    )
    .unwrap()
}

/// Every number the state is judged by, as bits: tool poses, jaw angles, the needle's pose,
/// the thread's particles.
fn state_bits(sim: &Simulator) -> Vec<u64> {
    let mut out = Vec::new();
    let tools = sim.tool_states();
    for arm in ArmId::ALL {
        let t = tools.get(arm);
        out.extend(
            t.workspace_from_tool
                .translation
                .vector
                .iter()
                .map(|v| v.to_bits()),
        );
        out.extend(
            t.workspace_from_tool
                .rotation
                .coords
                .iter()
                .map(|v| v.to_bits()),
        );
        out.push(t.jaw_rad.to_bits());
        out.push(u64::from(sim.scene().held_by(arm).is_some()));
    }
    if let Some((_, p)) = sim.scene().needle() {
        out.extend(p.translation.vector.iter().map(|v| v.to_bits()));
        out.extend(p.rotation.coords.iter().map(|v| v.to_bits()));
    }
    if let Some(rope) = sim.scene().thread() {
        for p in rope.positions() {
            out.extend(p.coords.iter().map(|v| v.to_bits()));
        }
    }
    out.push(sim.time_s().to_bits());
    out
}

/// Runs `expert` for `first_s`, copies the simulator and the expert, runs both on for
/// `then_s`, and returns both end states.
fn original_and_copy<E: Expert + Clone>(
    task: Task,
    seed: u64,
    mut expert: E,
    first_s: f64,
    then_s: f64,
) -> (Vec<u64>, Vec<u64>) {
    let mut sim = simulator(task, seed);
    run_episode(&mut sim, &mut expert, CONTROL_PERIOD_S, first_s);
    let mut copy = sim.clone();
    let mut expert_copy = expert.clone();
    run_episode(&mut sim, &mut expert, CONTROL_PERIOD_S, then_s);
    run_episode(&mut copy, &mut expert_copy, CONTROL_PERIOD_S, then_s);
    (state_bits(&sim), state_bits(&copy))
}

#[test]
fn a_copy_of_the_simulator_steps_bit_for_bit_as_the_original() {
    let spec = TaskSpec::default_for(Task::NeedleHandover).unwrap();
    // Copied while the needle lies in contact with the pad; the copy then grasps it (a rapier
    // joint) and lifts it.
    let (a, b) = original_and_copy(
        Task::NeedleHandover,
        4,
        NeedleHandoverExpert::new(&spec, 4),
        3.0,
        6.0,
    );
    assert_eq!(a, b, "needle scene");
    // Copied with the thread lying on the pad; both then grip it, lift it and begin the wrap.
    let spec = TaskSpec::default_for(Task::KnotTying).unwrap();
    let (a, b) = original_and_copy(
        Task::KnotTying,
        4,
        KnotTyingExpert::new(&spec, 4).without_rehearsal(),
        2.0,
        10.0,
    );
    assert_eq!(a, b, "thread scene");
}

#[test]
fn a_rehearsal_leaves_the_simulator_as_it_was_and_predicts_the_run() {
    let spec = TaskSpec::default_for(Task::NeedleHandover).unwrap();
    let mut sim = simulator(Task::NeedleHandover, 6);
    let mut expert = NeedleHandoverExpert::new(&spec, 6);
    run_episode(&mut sim, &mut expert, CONTROL_PERIOD_S, 2.0);
    let before = state_bits(&sim);
    let mut trial = expert.clone();
    let predicted = rehearse(&sim, &mut trial, CONTROL_PERIOD_S, 4.0);
    assert_eq!(
        state_bits(&sim),
        before,
        "the rehearsal moved the real simulator"
    );
    assert!(predicted.duration_s >= 4.0 - 1e-9, "{predicted:?}");
    let real = run_episode(&mut sim, &mut expert, CONTROL_PERIOD_S, 4.0);
    assert_eq!(predicted.final_phase, real.final_phase);
    assert_eq!(predicted.final_detail, real.final_detail);
    assert_eq!(predicted.steps, real.steps);
}
