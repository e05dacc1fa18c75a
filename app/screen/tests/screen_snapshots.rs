//! Snapshot images of the whole console screen, drawn from hand-built models (no pipeline:
//! fixed times, synthetic feeds), compared against the baselines in `screenshots/screen/`
//! (create or update them with `UPDATE_SNAPSHOTS=1`; a missing baseline fails the test).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

mod common;

use common::{
    fault, harness, holding, idle_with_policy, no_camera_signal, rejected_with_old_loaded, running,
};
use srt_screen::ScreenModel;

/// The console's usual window, points.
const FULL: [f32; 2] = [1600.0, 1000.0];
/// A small window (a laptop with the console beside other windows), points.
const SMALL: [f32; 2] = [900.0, 560.0];

fn snapshot(name: &str, size: [f32; 2], model: ScreenModel<'static>) {
    let mut harness = harness(size, model);
    harness.run();
    harness.snapshot(name);
}

#[test]
fn idle_with_a_policy_loaded() {
    snapshot("idle_policy_loaded", FULL, idle_with_policy());
}

#[test]
fn running_with_predicted_chunks_on_the_feeds() {
    snapshot("running_chunks", FULL, running());
}

#[test]
fn holding_after_the_deadman_is_released() {
    snapshot("holding_deadman_released", FULL, holding());
}

#[test]
fn fault_with_its_banner() {
    snapshot("fault_banner", FULL, fault());
}

#[test]
fn rejected_policy_with_the_old_one_still_loaded() {
    snapshot(
        "rejected_old_still_loaded",
        FULL,
        rejected_with_old_loaded(),
    );
}

#[test]
fn no_camera_signal_on_the_feeds() {
    snapshot("no_camera_signal", FULL, no_camera_signal());
}

#[test]
fn running_in_a_small_window() {
    snapshot("running_small", SMALL, running());
}

#[test]
fn no_camera_signal_in_a_small_window() {
    snapshot("no_camera_signal_small", SMALL, no_camera_signal());
}
