//! The real binary's command line.

use std::process::Command;

fn console() -> Command {
    Command::new(env!("CARGO_BIN_EXE_srt-console"))
}

#[test]
fn repeatability_prints_the_table() {
    let out = console()
        .args(["repeatability", "--robots", "2"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    for needle in [
        "camera-centric",
        "tool-centric",
        "hybrid-relative",
        "Ref config",
        "(paper 0.6)",
    ] {
        assert!(text.contains(needle), "{needle} missing:\n{text}");
    }
}

#[test]
fn repeatability_json_has_three_setups_of_three_representations() {
    let out = console()
        .args([
            "repeatability",
            "--json",
            "--robots",
            "1",
            "--preset",
            "ideal",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let results = report["results"].as_array().unwrap();
    assert_eq!(results.len(), 3);
    for result in results {
        let rmse = result["rmse_mm"].as_array().unwrap();
        assert_eq!(rmse.len(), 3);
        // Ideal kinematics: every replay tracks exactly.
        assert!(rmse.iter().all(|v| v.as_f64().unwrap() < 0.01), "{result}");
    }
    assert_eq!(report["representations"][2], "hybrid_relative");
}

#[test]
fn bad_input_is_a_clear_error() {
    let out = console()
        .args(["repeatability", "--preset", "perfect"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("unknown error preset \"perfect\""), "{err}");

    let dir = std::env::temp_dir().join(format!("srt-bad-kinematics-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let real = srt_sim::dvrk_data::default_data_dir().unwrap();
    for f in ["LND.json", "ECM.json", "suj-simulated.json"] {
        std::fs::copy(real.join(f), dir.join(f)).unwrap();
    }
    std::fs::write(
        dir.join("PSM.json"),
        "{ \"DH\": { \"joints\": [ { \"alpha\": 0 } ] } }",
    )
    .unwrap();
    let out = console()
        .args(["repeatability", "--kinematics"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("PSM.json: DH.joints[0].type"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn render_writes_four_camera_images_per_task() {
    let dir = std::env::temp_dir().join(format!("srt-render-{}", std::process::id()));
    let out = console()
        .args(["render", "--task", "needle_handover", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for (camera, size) in [
        ("endoscope_left", (1280, 1024)),
        ("endoscope_right", (1280, 1024)),
        ("wrist_psm1", (640, 480)),
        ("wrist_psm2", (640, 480)),
    ] {
        let path = dir.join(format!("needle_handover_{camera}.png"));
        let image = srt_core::png_file::read(&path).unwrap();
        assert_eq!(
            (image.width_px, image.height_px),
            size,
            "{}",
            path.display()
        );
        assert_eq!(image.format, srt_core::camera::PixelFormat::Rgb8);
    }
    let out = console()
        .args(["render", "--task", "juggling"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("juggling"));
    std::fs::remove_dir_all(&dir).unwrap();
}
