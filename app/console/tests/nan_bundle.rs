//! The real `srt-console` binary, headless, on a valid bundle whose network outputs NaN: the
//! bundle loads and arms, the deadman takes the gate to Running, the first chunk is NaN,
//! and the safety gate faults with a reason that says so. Nothing panics and no servo
//! command is sent.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// The action head's bias of `act_tiny/act.onnx`, as stored: 20 little-endian f32, 0 except
/// 1 at the rotation columns' diagonal (indices 3, 7, 13, 17).
fn head_bias_bytes() -> Vec<u8> {
    let mut bias = [0.0_f32; 20];
    for i in [3, 7, 13, 17] {
        bias[i] = 1.0;
    }
    bias.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// `act_tiny` copied to `<dir>/act_nan`, renamed, with its action head's bias set to NaN:
/// a bundle that passes every load-time check and outputs NaN on every query.
fn nan_bundle(dir: &Path) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let source = root.join("policies/bundles/act_tiny");
    let bundle = dir.join("act_nan");
    std::fs::create_dir_all(&bundle).unwrap();
    let manifest = std::fs::read_to_string(source.join("manifest.toml")).unwrap();
    assert_eq!(
        manifest.matches("name = \"act_tiny\"").count(),
        1,
        "{manifest}"
    );
    std::fs::write(
        bundle.join("manifest.toml"),
        manifest.replace("name = \"act_tiny\"", "name = \"act_nan\""),
    )
    .unwrap();
    let mut onnx = std::fs::read(source.join("act.onnx")).unwrap();
    let pattern = head_bias_bytes();
    let places: Vec<usize> = onnx
        .windows(pattern.len())
        .enumerate()
        .filter(|(_, w)| *w == pattern.as_slice())
        .map(|(i, _)| i)
        .collect();
    assert_eq!(
        places.len(),
        1,
        "the action head's bias must occur exactly once in act_tiny/act.onnx (was it \
         re-exported?): found at {places:?}"
    );
    let nan: Vec<u8> = (0..20).flat_map(|_| f32::NAN.to_le_bytes()).collect();
    onnx[places[0]..places[0] + pattern.len()].copy_from_slice(&nan);
    std::fs::write(bundle.join("act.onnx"), onnx).unwrap();
    bundle
}

#[test]
fn a_nan_output_while_running_faults_the_gate_and_the_fault_says_why() {
    let tmp = tempfile::Builder::new()
        .prefix("srt-nan-bundle-")
        .tempdir()
        .unwrap();
    let dir = tmp.path();
    let bundles = dir.join("bundles");
    nan_bundle(&bundles);
    // No previews while Armed: the first query is the Running one, so the NaN arrives while
    // the policy is driving the arms. Small cameras keep the 2-core machine responsive.
    std::fs::write(
        dir.join("console.toml"),
        "[control]\npreview_period_s = 0.0\n[cameras]\nscale = 0.25\n",
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_srt-console"))
        .args(["--headless", "--task", "knot_tying", "--policy", "act_nan"])
        .args(["--duration-s", "30", "--hold-s", "29"])
        .arg("--policy-dir")
        .arg(&bundles)
        .arg("--config")
        .arg(dir.join("console.toml"))
        .arg("--log-dir")
        .arg(dir.join("log"))
        .env("NODEVICE_SELECT", "1")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    let report: serde_json::Value = serde_json::from_str(&stdout)
        .unwrap_or_else(|e| panic!("no report ({e}): {stdout}\nstderr: {stderr}"));
    assert_eq!(report["policy"], "act_nan", "{report}");
    assert!(!out.status.success(), "a fault is a failed run: {report}");
    assert!(stderr.contains("the run ended in a fault"), "{stderr}");

    let fault = report["fault"]
        .as_str()
        .unwrap_or_else(|| panic!("{report}"));
    println!("fault: {fault}");
    assert!(
        fault.starts_with("policy output invalid: ")
            && fault.contains("step 0, entry 0 is NaN")
            && fault.contains("not a number the robot can be sent"),
        "{fault}"
    );
    // The report's states are the gate's own record (its state changes), so a Running of
    // a single tick (the NaN chunk can come back within 10 ms) is in them.
    let states: Vec<&str> = report["states"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap())
        .collect();
    assert_eq!(
        states,
        ["Disconnected", "Idle", "Armed", "Running", "Fault"],
        "{report}"
    );
    assert_eq!(report["reached_running"], true, "{report}");

    // No chunk was ever executed: the gate never servoed, it held on the fault, and the
    // tools stayed where they were.
    assert_eq!(report["servo_commands"], 0, "{report}");
    assert!(report["hold_commands"].as_u64().unwrap() >= 1, "{report}");
    let moved =
        report["psm1_moved_mm"].as_f64().unwrap() + report["psm2_moved_mm"].as_f64().unwrap();
    assert!(moved < 0.5, "the tools moved {moved} mm: {report}");

    // The session log has the fault, with its reason, latched from Running (entered with
    // the deadman held).
    let log = std::fs::read_to_string(report["session_log"].as_str().unwrap()).unwrap();
    let events: Vec<serde_json::Value> = log
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let faults: Vec<&serde_json::Value> = events
        .iter()
        .filter(|e| e["kind"]["event"] == "fault")
        .collect();
    assert_eq!(faults.len(), 1, "{log}");
    let reason = &faults[0]["kind"]["reason"];
    assert_eq!(reason["reason"], "policy_output_invalid", "{log}");
    assert!(
        reason["detail"]
            .as_str()
            .unwrap()
            .contains("step 0, entry 0 is NaN"),
        "{log}"
    );
    assert!(
        events.iter().any(|e| e["kind"]["event"] == "state_changed"
            && e["kind"]["from"] == "running"
            && e["kind"]["to"] == "fault"),
        "the fault must be latched while Running: {log}"
    );
    assert!(
        events.iter().any(|e| e["kind"]["event"] == "state_changed"
            && e["kind"]["from"] == "armed"
            && e["kind"]["to"] == "running"),
        "{log}"
    );
}
