//! The real `srt-console` binary, headless: it starts the simulator, loads the scripted
//! policy, arms it, holds a simulated deadman, moves the robot, holds on release, and
//! writes its session log. This is the smoke test that proves the executable runs.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;
use std::sync::{Mutex, MutexGuard, PoisonError};

/// One console at a time: each renders four simulated cameras, and two or three at once on a
/// 2-core machine starve each other's cameras (every press then holds on stale frames).
static ONE_CONSOLE: Mutex<()> = Mutex::new(());

fn one_console() -> MutexGuard<'static, ()> {
    ONE_CONSOLE.lock().unwrap_or_else(PoisonError::into_inner)
}

/// A temporary directory for one test, removed when the test ends.
fn temp_dir(prefix: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(prefix).tempdir().unwrap()
}

#[test]
fn the_binary_runs_the_console_headless_and_the_robot_moves() {
    let _one = one_console();
    let tmp = temp_dir("srt-headless-");
    let dir = tmp.path();
    let out = Command::new(env!("CARGO_BIN_EXE_srt-console"))
        .args([
            "--headless",
            "--duration-s",
            "8",
            "--hold-s",
            "6",
            "--task",
            "tissue_lift",
        ])
        .arg("--log-dir")
        .arg(dir)
        .env("NODEVICE_SELECT", "1")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let report: serde_json::Value = serde_json::from_str(&stdout)
        .unwrap_or_else(|e| panic!("no report ({e}): {stdout}\nstderr: {stderr}"));
    assert_eq!(report["reached_running"], true, "{report}");
    // The run must succeed: a fault (stale robot state, a step limit, anything) fails the
    // test, with the gate's reason.
    assert!(
        report["fault"].is_null(),
        "the run faulted: {}\nreport: {report}\nstderr: {stderr}",
        report["fault"]
    );
    assert!(
        out.status.success(),
        "exit {:?}\nreport: {report}\nstderr: {stderr}",
        out.status
    );
    assert!(report["servo_commands"].as_u64().unwrap() > 100, "{report}");
    let moved =
        report["psm1_moved_mm"].as_f64().unwrap() + report["psm2_moved_mm"].as_f64().unwrap();
    assert!(moved > 1.0, "the tools moved {moved} mm: {report}");
    let states: Vec<&str> = report["states"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap())
        .collect();
    assert_eq!(
        states.last(),
        Some(&"Holding"),
        "released at the end: {states:?}"
    );
    let log = report["session_log"].as_str().unwrap();
    let text = std::fs::read_to_string(log).unwrap();
    assert!(text.contains("deadman_released"), "{text}");
}

#[test]
fn a_bad_flag_or_config_is_a_clear_error_not_a_panic() {
    let out = Command::new(env!("CARGO_BIN_EXE_srt-console"))
        .args(["--headless", "--deadman", "telepathy"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("telepathy"), "{err}");
    let tmp = temp_dir("srt-badcfg-");
    let dir = tmp.path();
    let cfg = dir.join("console.toml");
    std::fs::write(&cfg, "[control]\nrate_hz = 3\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_srt-console"))
        .arg("--headless")
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("control.rate_hz") && !err.contains("panicked"),
        "{err}"
    );
}

/// The paper's result, in the console itself: on a robot whose absolute kinematics are off
/// (the `uncalibrated` preset), the scripted policy lifts the tissue in the tool-centric
/// representation and misses it in the camera-centric one, on the same scene. Success is
/// the task's detector on the live simulator at the end of the run (`live_task_success`),
/// not the scripted expert's predicted rollout (`task_done`), and camera-centric must
/// actually run (reach Running and stream servo commands) and miss, not fault early.
#[test]
fn camera_centric_fails_and_tool_centric_succeeds_on_the_same_scene() {
    let _one = one_console();
    let tmp = temp_dir("srt-reps-");
    let dir = tmp.path();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let sim = std::fs::read_to_string(root.join("assets/config/simulator.toml"))
        .unwrap()
        .replace("preset = \"realistic\"", "preset = \"uncalibrated\"");
    assert!(sim.contains("\"uncalibrated\""));
    std::fs::write(dir.join("simulator.toml"), sim).unwrap();
    // Both representations under the same limits. The deviation limit is raised from 10 mm
    // to the console's maximum, 30 mm: camera-centric's absolute targets are 10-22 mm off on
    // this robot, and at the default the gate faults them at once (checked at the end).
    // The per-command step limits allow about four periods of motion at the (unchanged)
    // speed limits instead of one (rotation and jaw at the console's ceilings, 0.1 and
    // 0.2 rad): this test compares representations over 40 s, and on a shared
    // 2-core machine a tick 30 ms late (hypervisor steal) during the expert's jaw closing
    // otherwise faults on the one-period step (seen in CI: "PSM2 jaw moved 0.076 rad in
    // 40.0 ms; the limits allow 0.050 rad"). The step limits have their own tests.
    std::fs::write(
        dir.join("console.toml"),
        format!(
            "[console]\nsimulator_config = {:?}\n[cameras]\nscale = 0.25\n\
             [safety]\nmax_deviation_translation_m = 0.03\nmax_step_translation_m = 0.004\n\
             max_step_rotation_rad = 0.1\nmax_step_jaw_rad = 0.2\n",
            dir.join("simulator.toml")
        ),
    )
    .unwrap();
    std::fs::write(
        dir.join("default_limits.toml"),
        format!(
            "[console]\nsimulator_config = {:?}\n[cameras]\nscale = 0.25\n",
            dir.join("simulator.toml")
        ),
    )
    .unwrap();
    let launch = |representation: &str, config: &str, duration_s: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_srt-console"))
            .args([
                "--headless",
                "--task",
                "tissue_lift",
                "--duration-s",
                duration_s,
            ])
            .args(["--hold-s", duration_s, "--representation", representation])
            .arg("--config")
            .arg(dir.join(config))
            .arg("--log-dir")
            .arg(dir.join(format!("{representation}-{config}")))
            .env("NODEVICE_SELECT", "1")
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        let report: serde_json::Value = serde_json::from_str(&stdout)
            .unwrap_or_else(|e| panic!("{representation}: no report ({e}): {stdout}\n{stderr}"));
        (report, stderr)
    };
    let run = |representation: &str| -> serde_json::Value {
        let (mut report, mut stderr) = launch(representation, "console.toml", "40");
        // A 40 s run of the simulator, its cameras, inference and the loop on a shared
        // 2-core machine: a stall of the whole VM (hypervisor steal) can age the simulator's
        // state past 100 ms. That fault, and only that one, earns one more try; it is
        // printed, and the second run must be clean.
        let stalled = |r: &serde_json::Value| {
            r["fault"]
                .as_str()
                .is_some_and(|f| f.starts_with("robot state is") && f.contains("ms old"))
        };
        if stalled(&report) {
            eprintln!(
                "{representation}: the simulator stalled ({}); running it once more",
                report["fault"]
            );
            (report, stderr) = launch(representation, "console.toml", "40");
        }
        assert_eq!(
            report["reached_running"], true,
            "{representation}: never ran: {report}\n{stderr}"
        );
        assert!(
            report["fault"].is_null(),
            "{representation}: faulted: {}\nreport: {report}\nstderr: {stderr}",
            report["fault"]
        );
        // 5 s of servo commands at 100 Hz at least: the policy ran, it did not stop early.
        let servos = report["servo_commands"].as_u64().unwrap_or(0);
        assert!(
            servos > 500,
            "{representation}: only {servos} servo commands: {report}"
        );
        report
    };
    let relative = run("tool_centric");
    assert_eq!(
        relative["live_task_success"], true,
        "tool-centric, the live scene's detector: {relative}"
    );
    let absolute = run("camera_centric");
    assert_eq!(
        absolute["live_task_success"], false,
        "camera-centric, the live scene's detector: {absolute}"
    );
    // At the default 10 mm deviation limit the gate refuses camera-centric's first targets:
    // a target far from the measured pose is a fault, never blended in.
    let (refused, stderr) = launch("camera_centric", "default_limits.toml", "8");
    let fault = refused["fault"].as_str().unwrap_or_default();
    assert!(
        fault.contains("from the measured pose"),
        "camera-centric at the default limits: {refused}\n{stderr}"
    );
    assert!(
        refused["psm1_moved_mm"].as_f64().unwrap_or(1e9) < 1.0
            && refused["psm2_moved_mm"].as_f64().unwrap_or(1e9) < 1.0,
        "{refused}"
    );
}
