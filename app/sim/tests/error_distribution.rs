//! The realistic preset reproduces the spec's Monte-Carlo: a mean absolute tool-in-camera
//! error of about 13 mm, a 95th percentile of about 28 mm, rare cases near 5 cm.

#![allow(clippy::unwrap_used)]

use srt_core::frames::{ArmId, translation_distance_m};
use srt_sim::dvrk_data::DvrkData;
use srt_sim::error_model::ErrorPreset;
use srt_sim::model::RobotModel;
use srt_sim::robot::{RobotConfig, SimRobot};

fn errors_mm(preset: ErrorPreset, robots: u64) -> Vec<f64> {
    let model = RobotModel::from_data(&DvrkData::load_default().unwrap());
    let mut errors = Vec::new();
    for seed in 0..robots {
        let robot =
            SimRobot::new(model.clone(), RobotConfig::with_preset(preset, 1000 + seed)).unwrap();
        for arm in ArmId::ALL {
            errors.push(
                1e3 * translation_distance_m(
                    &robot.measured_camera_from_tool(arm),
                    &robot.true_camera_from_tool(arm),
                ),
            );
        }
    }
    errors.sort_by(f64::total_cmp);
    errors
}

#[test]
fn realistic_absolute_error_matches_the_spec_monte_carlo() {
    let e = errors_mm(ErrorPreset::Realistic, 500);
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    let p95 = e[(0.95 * e.len() as f64) as usize];
    let max = e[e.len() - 1];
    println!("mean {mean:.1} mm, p95 {p95:.1} mm, max {max:.1} mm");
    assert!((9.0..18.0).contains(&mean), "mean {mean}");
    assert!((18.0..38.0).contains(&p95), "p95 {p95}");
    assert!(max < 80.0, "max {max}");
}

#[test]
fn uncalibrated_is_worse_and_ideal_is_exact() {
    let realistic = errors_mm(ErrorPreset::Realistic, 200);
    let uncalibrated = errors_mm(ErrorPreset::Uncalibrated, 200);
    let ideal = errors_mm(ErrorPreset::Ideal, 5);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(
        mean(&uncalibrated) > mean(&realistic),
        "{} vs {}",
        mean(&uncalibrated),
        mean(&realistic)
    );
    assert!(ideal.iter().all(|e| *e < 1e-9));
}
