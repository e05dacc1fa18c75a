//! The views only produce [`UiCommand`]s: clicks on the whole screen, drawn from hand-built
//! models, found through AccessKit, and the commands they give (or, where the state locks a
//! control, do not give).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

mod common;

use common::{Screen, fault, harness, idle_with_policy, running};
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use srt_core::backend::ArmCommand;
use srt_core::frames::ArmId;
use srt_core::representation::ActionRepresentation;
use srt_screen::UiCommand;

const SIZE: [f32; 2] = [1600.0, 1000.0];

fn pick(harness: &mut Harness<'_, Screen>, picker: &str, option: &str) {
    harness.get_by_label(picker).click();
    harness.step();
    harness.step();
    harness.get_by_label(option).click();
    harness.step();
    harness.step();
}

#[test]
fn idle_arm_stop_and_arm_commands_are_requested() {
    let mut harness = harness(SIZE, idle_with_policy());
    harness.run();
    assert!(harness.state().requests().is_empty(), "no request unasked");
    harness.get_by_label("ARM").click();
    harness.step();
    harness.get_by_label("Home PSM2").click();
    harness.step();
    harness.get_by_label("STOP").click();
    harness.step();
    assert_eq!(
        harness.state().requests(),
        vec![
            UiCommand::Arm,
            UiCommand::ArmCommand {
                arm: ArmId::Psm2,
                command: ArmCommand::Home
            },
            UiCommand::Stop
        ]
    );
}

#[test]
fn idle_pickers_select_a_policy_and_a_representation() {
    let mut harness = harness(SIZE, idle_with_policy());
    harness.run();
    pick(&mut harness, "Policy", "Bundle: broken_act");
    let requests = harness.state().requests();
    assert_eq!(requests, vec![UiCommand::SelectPolicy(2)], "{requests:?}");
}

#[test]
fn the_scripted_expert_takes_a_representation_in_idle() {
    let mut model = idle_with_policy();
    model.policy_index = 0;
    model.inference.loaded = Some(common::scripted_policy());
    let mut harness = harness(SIZE, model);
    harness.run();
    pick(&mut harness, "Action representation", "Tool-centric");
    assert_eq!(
        harness.state().requests(),
        vec![UiCommand::SelectRepresentation(
            ActionRepresentation::ToolCentric
        )]
    );
}

#[test]
fn running_disarm_is_requested_and_arm_is_locked() {
    let mut harness = harness(SIZE, running());
    harness.run();
    harness.get_by_label("ARM").click();
    harness.step();
    harness.get_by_label("Policy").click();
    harness.step();
    harness.step();
    assert!(
        harness.query_by_label("Bundle: broken_act").is_none(),
        "the policy picker stays shut while a policy runs"
    );
    harness.get_by_label("DISARM").click();
    harness.step();
    assert_eq!(harness.state().requests(), vec![UiCommand::Disarm]);
}

#[test]
fn a_latched_fault_is_acknowledged() {
    let mut harness = harness(SIZE, fault());
    harness.run();
    harness.get_by_label("Acknowledge fault").click_accesskit();
    harness.step();
    assert!(
        harness
            .state()
            .requests()
            .contains(&UiCommand::AcknowledgeFault),
        "{:?}",
        harness.state().requests()
    );
}

#[test]
fn arm_is_locked_while_a_task_switch_builds_its_scene() {
    let mut model = idle_with_policy();
    model.switching_task = true;
    assert_eq!(
        model.arm_readiness().err().as_deref(),
        Some(srt_screen::model::SWITCHING)
    );
    let mut harness = harness(SIZE, model);
    harness.run();
    harness.get_by_label("ARM").click();
    harness.step();
    assert!(
        !harness.state().requests().contains(&UiCommand::Arm),
        "{:?}",
        harness.state().requests()
    );
}
