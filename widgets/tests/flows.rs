//! AccessKit flows: every control is found by its label, and pressing it does what it says.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use egui::{Event, Modifiers, PointerButton};
use egui_kittest::Harness;
use egui_kittest::kittest::{NodeT as _, Queryable as _};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use srt_core::backend::ArmState;
use srt_core::frames::ArmId;
use srt_core::representation::ActionRepresentation;
use srt_core::safety::{FaultReason, GateSnapshot, GateState, HoldReason};
use srt_core::time::Timestamp;
use srt_widgets::{
    ArmAction, ArmControls, ArmPanel, ArmRequest, HOLD_BUTTON_LABEL, HoldButton, Picker,
    StateBanner, theme,
};

const ALL_STATES: [GateState; 7] = GateState::ALL;

fn ready_arm() -> ArmState {
    ArmState::ready(
        Isometry3::from_parts(
            Translation3::new(0.01, -0.005, 0.1),
            UnitQuaternion::identity(),
        ),
        0.3,
        Timestamp::ZERO,
    )
}

fn snapshot(state: GateState) -> GateSnapshot {
    GateSnapshot {
        state,
        hold_reason: (state == GateState::Holding).then_some(HoldReason::DeadmanReleased),
        fault: (state == GateState::Fault).then_some(FaultReason::OperatorStop),
        policy: None,
        deadman_held: false,
        deadman_sources: vec![],
        awaiting_release: vec![],
    }
}

#[test]
fn enable_and_home_push_the_arms_actions() {
    let psm1 = ready_arm();
    let psm2 = ready_arm();
    let mut harness = Harness::builder()
        .with_size([420.0, 600.0])
        .with_context_setup(theme::apply)
        .build_ui_state(
            |ui, actions: &mut Vec<ArmAction>| {
                ArmPanel::new(ArmId::Psm1, Some(&psm1))
                    .actions(actions)
                    .ui(ui);
                ArmPanel::new(ArmId::Psm2, Some(&psm2))
                    .actions(actions)
                    .ui(ui);
            },
            Vec::new(),
        );
    harness.run();
    harness.get_by_label("Enable PSM1").click();
    harness.run();
    assert_eq!(harness.state(), &vec![ArmAction::Enable(ArmId::Psm1)]);
    harness.get_by_label("Home PSM2").click();
    harness.run();
    harness.get_by_label("Enable PSM2").click();
    harness.run();
    harness.get_by_label("Home PSM1").click();
    harness.run();
    assert_eq!(
        harness.state(),
        &vec![
            ArmAction::Enable(ArmId::Psm1),
            ArmAction::Home(ArmId::Psm2),
            ArmAction::Enable(ArmId::Psm2),
            ArmAction::Home(ArmId::Psm1),
        ]
    );
}

#[test]
fn an_arm_without_state_says_so_and_cannot_be_commanded() {
    let mut harness = Harness::builder()
        .with_size([420.0, 300.0])
        .with_context_setup(theme::apply)
        .build_ui_state(
            |ui, actions: &mut Vec<ArmAction>| {
                ArmPanel::new(ArmId::Psm2, None).actions(actions).ui(ui);
            },
            Vec::new(),
        );
    harness.run();
    assert!(harness.query_by_label("no state").is_some());
    let enable = harness.get_by_label("Enable PSM2");
    assert!(enable.accesskit_node().is_disabled());
    enable.click();
    harness.run();
    assert!(harness.state().is_empty());
}

#[test]
fn acknowledge_exists_only_in_fault_and_sets_the_flag() {
    for state in ALL_STATES {
        let snap = snapshot(state);
        let mut harness = Harness::builder()
            .with_size([900.0, 120.0])
            .with_context_setup(theme::apply)
            .build_ui_state(
                |ui, ack: &mut bool| {
                    StateBanner::new(&snap).acknowledge(ack).ui(ui);
                },
                false,
            );
        harness.run();
        let label = StateBanner::accessible_label(state);
        assert!(
            harness.query_by_label(&label).is_some(),
            "banner labelled {label:?}"
        );
        let ack = harness.query_by_label("Acknowledge fault");
        assert_eq!(ack.is_some(), state == GateState::Fault, "{state:?}");
        if let Some(ack) = ack {
            ack.click();
            harness.run();
            assert!(*harness.state());
        }
    }
}

#[test]
fn banner_reads_state_and_reason() {
    let mut snap = snapshot(GateState::Holding);
    snap.policy = Some(std::sync::Arc::new(srt_core::safety::PolicyInfo {
        name: "needle_pickup_act".into(),
        id: srt_core::execution::PolicyId(0x5EED),
        representation: ActionRepresentation::HybridRelative,
        cameras: vec![],
    }));
    let mut harness = Harness::builder()
        .with_size([900.0, 120.0])
        .with_context_setup(theme::apply)
        .build_ui(|ui| {
            StateBanner::new(&snap).ui(ui);
        });
    harness.run();
    assert!(harness.query_by_label("State: Holding").is_some());
    assert!(harness.query_by_label("Deadman released").is_some());
    assert!(
        harness
            .query_by_label_contains("needle_pickup_act")
            .is_some()
    );
    // No sink, no button, even in Fault.
    let fault = snapshot(GateState::Fault);
    let mut harness = Harness::builder().with_size([900.0, 120.0]).build_ui(|ui| {
        StateBanner::new(&fault).ui(ui);
    });
    harness.run();
    assert!(harness.query_by_label("Acknowledge fault").is_none());
}

fn controls_harness(
    state: GateState,
    arm_enabled: Result<(), String>,
) -> Harness<'static, Option<ArmRequest>> {
    Harness::builder()
        .with_size([500.0, 80.0])
        .with_context_setup(theme::apply)
        .build_ui_state(
            move |ui, request: &mut Option<ArmRequest>| {
                ArmControls::new(state)
                    .arm_enabled(arm_enabled.clone())
                    .request(request)
                    .ui(ui);
            },
            None,
        )
}

#[test]
fn arm_is_enabled_only_in_idle_with_a_policy() {
    for state in ALL_STATES {
        let mut harness = controls_harness(state, Ok(()));
        harness.run();
        let disabled =
            |h: &Harness<'_, _>, label: &str| h.get_by_label(label).accesskit_node().is_disabled();
        assert_eq!(
            disabled(&harness, "ARM"),
            state != GateState::Idle,
            "{state:?}"
        );
        assert_eq!(
            disabled(&harness, "DISARM"),
            !matches!(
                state,
                GateState::Armed | GateState::Running | GateState::Holding
            ),
            "{state:?}"
        );
        assert_eq!(
            disabled(&harness, "STOP"),
            state == GateState::Disconnected,
            "{state:?}"
        );
        // Pressing a disabled ARM asks for nothing.
        harness.get_by_label("ARM").click();
        harness.run();
        assert_eq!(
            *harness.state(),
            (state == GateState::Idle).then_some(ArmRequest::Arm),
            "{state:?}"
        );
    }

    let mut harness = controls_harness(GateState::Idle, Err("no policy selected".into()));
    harness.run();
    assert!(harness.get_by_label("ARM").accesskit_node().is_disabled());
    harness.get_by_label("ARM").click();
    harness.run();
    assert_eq!(*harness.state(), None);

    let mut harness = controls_harness(GateState::Running, Ok(()));
    harness.run();
    harness.get_by_label("DISARM").click();
    harness.run();
    assert_eq!(*harness.state(), Some(ArmRequest::Disarm));
    harness.get_by_label("STOP").click();
    harness.run();
    assert_eq!(*harness.state(), Some(ArmRequest::Stop));
}

#[test]
fn arm_disabled_reason_names_the_state_or_the_policy() {
    let reason = ArmControls::new(GateState::Running).arm_disabled_reason();
    assert!(reason.unwrap().contains("Running"));
    let reason = ArmControls::new(GateState::Idle)
        .arm_enabled(Err("bundle rejected".into()))
        .arm_disabled_reason();
    assert_eq!(reason.as_deref(), Some("bundle rejected"));
    assert!(
        ArmControls::new(GateState::Idle)
            .arm_disabled_reason()
            .is_none()
    );
}

fn pointer(harness: &Harness<'_, bool>, pressed: bool) {
    let centre = harness.get_by_label(HOLD_BUTTON_LABEL).rect().center();
    harness.event(Event::PointerMoved(centre));
    harness.event(Event::PointerButton {
        pos: centre,
        button: PointerButton::Primary,
        pressed,
        modifiers: Modifiers::default(),
    });
}

#[test]
fn hold_button_is_held_while_pressed_across_frames() {
    let mut harness = Harness::builder()
        .with_size([300.0, 120.0])
        .with_context_setup(theme::apply)
        .build_ui_state(
            |ui, held: &mut bool| {
                HoldButton::new(held).ui(ui);
            },
            false,
        );
    harness.run();
    assert!(!*harness.state());
    pointer(&harness, true);
    harness.run();
    assert!(*harness.state(), "held once pressed");
    for frame in 0..10 {
        harness.step();
        assert!(*harness.state(), "still held at frame {frame}");
    }
    let node = harness.get_by_label(HOLD_BUTTON_LABEL);
    assert_eq!(
        node.accesskit_node().toggled(),
        Some(egui::accesskit::Toggled::True),
        "AccessKit reports it pressed"
    );
    pointer(&harness, false);
    harness.run();
    assert!(!*harness.state(), "released");
    harness.step();
    assert!(!*harness.state(), "stays released");
}

fn representations() -> Vec<String> {
    ActionRepresentation::ALL
        .iter()
        .map(|r| r.label().to_owned())
        .collect()
}

#[test]
fn picker_changes_the_selection_when_unlocked() {
    let options = representations();
    let mut harness = Harness::builder()
        .with_size([500.0, 300.0])
        .with_context_setup(theme::apply)
        .build_ui_state(
            |ui, selected: &mut usize| {
                Picker::new("Representation", &options, selected).ui(ui);
            },
            0,
        );
    harness.run();
    harness.get_by_label("Representation").click();
    harness.run();
    harness.get_by_label("tool-centric").click();
    harness.run();
    assert_eq!(*harness.state(), 1);
}

#[test]
fn a_locked_picker_cannot_change_the_selection() {
    let options = representations();
    let reason = "fixed by bundle needle_pickup_act: a trained policy only works in the \
                  representation it was trained in";
    let mut harness = Harness::builder()
        .with_size([500.0, 300.0])
        .with_context_setup(theme::apply)
        .build_ui_state(
            |ui, selected: &mut usize| {
                Picker::new("Representation", &options, selected)
                    .locked(Some(reason))
                    .ui(ui);
            },
            2,
        );
    harness.run();
    let picker = harness.get_by_label("Representation");
    assert!(picker.accesskit_node().is_disabled());
    picker.click();
    harness.run();
    // The drop-down did not open: the other choices are nowhere.
    assert!(harness.query_by_label("camera-centric").is_none());
    assert!(harness.query_by_label("tool-centric").is_none());
    assert_eq!(*harness.state(), 2);
    assert!(
        harness
            .query_by_label_contains("fixed by bundle needle_pickup_act")
            .is_some()
    );
}

#[test]
fn feeds_deadman_pills_and_sparkline_are_named() {
    use srt_core::camera::CameraId;
    use srt_core::safety::DeadmanSource;
    use srt_widgets::{CameraFeed, DeadmanIndicator, LatencySparkline};
    let sources = [
        (DeadmanSource::FootPedal, true),
        (DeadmanSource::Keyboard, false),
    ];
    let samples = [40.0, 41.5, f64::NAN];
    let mut harness = Harness::builder()
        .with_size([640.0, 400.0])
        .with_context_setup(theme::apply)
        .build_ui(|ui| {
            DeadmanIndicator::new(&sources, true).ui(ui);
            LatencySparkline::new(&samples).ui(ui);
            CameraFeed::new(CameraId::EndoscopeLeft, None)
                .size(egui::vec2(300.0, 200.0))
                .ui(ui);
        });
    harness.run();
    assert!(harness.query_by_label("Feed endoscope left").is_some());
    assert!(harness.query_by_label("Deadman held").is_some());
    assert!(harness.query_by_label("foot pedal: held").is_some());
    assert!(harness.query_by_label("keyboard: released").is_some());
    assert!(harness.query_by_label("Latency 41.5 ms").is_some());
}

#[test]
fn the_event_log_filter_hides_lines_that_do_not_match() {
    use srt_core::safety::{EventKind, SafetyEvent};
    use srt_widgets::EventLog;
    let events = vec![
        SafetyEvent {
            at: Timestamp::from_secs_f64(1.0),
            kind: EventKind::DeadmanPressed,
        },
        SafetyEvent {
            at: Timestamp::from_secs_f64(2.0),
            kind: EventKind::Fault {
                reason: FaultReason::OperatorStop,
            },
        },
    ];
    let mut harness = Harness::builder()
        .with_size([640.0, 300.0])
        .with_context_setup(theme::apply)
        .build_ui_state(
            |ui, filter: &mut String| {
                EventLog::new(&events).filter(filter).ui(ui);
            },
            String::new(),
        );
    harness.run();
    assert!(harness.query_by_label_contains("deadman pressed").is_some());
    assert!(
        harness
            .query_by_label_contains("FAULT: operator stop")
            .is_some()
    );
    harness
        .get_by_label(srt_widgets::event_log::FILTER_LABEL)
        .focus();
    harness.run();
    harness
        .get_by_label(srt_widgets::event_log::FILTER_LABEL)
        .type_text("fault");
    harness.run();
    assert_eq!(harness.state(), "fault");
    assert!(harness.query_by_label_contains("deadman pressed").is_none());
    assert!(
        harness
            .query_by_label_contains("FAULT: operator stop")
            .is_some()
    );
}
