//! What the policy runtime's integration tests share: the shipped bundles, a bundle made for
//! OpenVINO, and running one test in a child process (ONNX Runtime's library is chosen once
//! per process).

#![allow(dead_code, clippy::unwrap_used, clippy::panic, clippy::print_stdout)]

use std::path::{Path, PathBuf};

/// A bundle under `policies/bundles/`.
pub fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("bundles")
        .join(name)
}

/// `act_tiny` as a bundle made for OpenVINO bf16, in `root/act_tiny_openvino`, parity
/// outputs included (the fp32 reference's, as `quantize.py` keeps them).
pub fn openvino_bundle(root: &Path) -> PathBuf {
    let source = shipped("act_tiny");
    let dir = root.join("act_tiny_openvino");
    std::fs::create_dir_all(dir.join("parity")).unwrap();
    std::fs::copy(source.join("act.onnx"), dir.join("act.onnx")).unwrap();
    for f in ["parity.json", "actions.f32"] {
        std::fs::copy(source.join("parity").join(f), dir.join("parity").join(f)).unwrap();
    }
    let manifest = std::fs::read_to_string(source.join("manifest.toml"))
        .unwrap()
        .replacen("name = \"act_tiny\"", "name = \"act_tiny_openvino\"", 1)
        .replacen(
            "[provenance]\n",
            "[provenance]\nderived_from = \"act_tiny\"\n",
            1,
        );
    std::fs::write(
        dir.join("manifest.toml"),
        format!("{manifest}\n[runtime]\nprovider = \"openvino_bf16\"\n"),
    )
    .unwrap();
    dir
}

/// Set in a child process: the order (indices into the bundles) it loads.
pub const ORDER_ENV: &str = "SRT_LOAD_ORDER";

/// Runs this test binary's `test` alone in a child process loading `order`: the library is
/// chosen once per process, so each order gets a process of its own (in one process every
/// order after the first would find the library already chosen).
pub fn in_child(test: &str, order: &[usize]) {
    let order_text: Vec<String> = order.iter().map(usize::to_string).collect();
    let out = std::process::Command::new(std::env::current_exe().unwrap())
        .args([test, "--exact", "--nocapture", "--test-threads=1"])
        .env(ORDER_ENV, order_text.join(","))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && stdout.contains("test result: ok. 1 passed"),
        "order {order:?} failed:\n{stdout}\n{stderr}"
    );
    println!("order {order:?}:\n{stdout}");
}

/// The order this process loads, if it is a child.
pub fn child_order() -> Option<Vec<usize>> {
    std::env::var(ORDER_ENV)
        .ok()
        .map(|s| s.split(',').map(|i| i.parse().unwrap()).collect())
}
