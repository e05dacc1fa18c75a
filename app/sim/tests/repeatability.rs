//! The paper's Table 1 pattern on the simulated robot: camera-centric replay error grows with
//! the set-up joint shift, relative replays stay flat near the repeatability floor.

// clippy.toml's test allowances cover `#[test]` bodies only, not helpers.
#![allow(clippy::unwrap_used)]

use srt_sim::dvrk_data::DvrkData;
use srt_sim::error_model::ErrorPreset;
use srt_sim::model::RobotModel;
use srt_sim::repeatability::{RepeatabilityConfig, RepeatabilityError, run};

const CAMERA: usize = 0;
const TOOL: usize = 1;
const HYBRID: usize = 2;

fn model() -> RobotModel {
    RobotModel::from_data(&DvrkData::load_default().unwrap())
}

#[test]
fn camera_centric_error_grows_with_the_shift_and_relative_stays_flat() {
    let report = run(&model(), &RepeatabilityConfig::default()).unwrap();
    println!("{}", report.table());
    let rmse: Vec<[f64; 3]> = report.results.iter().map(|r| r.rmse_mm).collect();
    assert_eq!(rmse.len(), 3);

    // Reference set-up: nothing moved, so the absolute replay is as good as the relative ones.
    assert!(rmse[0][CAMERA] < 0.3, "{rmse:?}");
    // Camera-centric grows with the shift and leaves the relative ones behind.
    assert!(rmse[1][CAMERA] > 3.0 * rmse[0][CAMERA].max(0.3), "{rmse:?}");
    assert!(rmse[2][CAMERA] > 1.1 * rmse[1][CAMERA], "{rmse:?}");
    for config in 1..3 {
        assert!(
            rmse[config][CAMERA] > 1.8 * rmse[config][TOOL].max(rmse[config][HYBRID]),
            "{rmse:?}"
        );
    }
    // Tool-centric and hybrid-relative stay near the floor (the paper: 0.7 to 0.9 mm) in every
    // set-up, and flat across them.
    for relative in [TOOL, HYBRID] {
        let values: Vec<f64> = rmse.iter().map(|r| r[relative]).collect();
        let (lo, hi) = values.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
            (lo.min(*v), hi.max(*v))
        });
        assert!(
            lo > 0.3 && hi < 1.5,
            "representation {relative}: {values:?}"
        );
        assert!(
            hi / lo < 1.4,
            "representation {relative} is not flat: {values:?}"
        );
    }
    // The absolute error that the relative representations sidestep (the spec: ~13 mm).
    assert!(report.mean_absolute_error_mm > 5.0 && report.mean_absolute_error_mm < 30.0);
}

#[test]
fn without_the_error_model_every_representation_tracks_exactly() {
    let config = RepeatabilityConfig {
        preset: ErrorPreset::Ideal,
        robots: 2,
        ..RepeatabilityConfig::default()
    };
    let report = run(&model(), &config).unwrap();
    for result in &report.results {
        for rmse in result.rmse_mm {
            assert!(rmse < 0.01, "{}: {:?}", result.name, result.rmse_mm);
        }
    }
}

#[test]
fn bad_parameters_are_refused_by_name() {
    let config = RepeatabilityConfig {
        duration_s: f64::NAN,
        ..RepeatabilityConfig::default()
    };
    let e = run(&model(), &config).unwrap_err();
    assert!(
        matches!(&e, RepeatabilityError::Config { field, .. } if field == "duration_s"),
        "{e}"
    );
    assert!(
        e.to_string().starts_with("duration_s must be positive"),
        "{e}"
    );
}
