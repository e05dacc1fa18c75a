//! ACT temporal ensembling: weighted averages of every prediction made for one time step.
//!
//! Weights are `w_i = exp(−k·i)` with `i = 0` the OLDEST prediction (as in ACT's reference
//! code, so older predictions weigh slightly more and the motion stays smooth). Positions and
//! jaws average linearly; rotations average on SO(3) as a weighted quaternion sum with every
//! quaternion sign-aligned to the oldest one, then normalised.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::frames::{ArmTarget, pose_from_parts};

/// ACT's default ensembling coefficient.
pub const DEFAULT_ENSEMBLE_K: f64 = 0.01;

/// Accumulates weighted predictions for one arm at one time step, oldest first.
#[derive(Debug, Clone, Copy)]
pub struct ArmAverager {
    weight_sum: f64,
    position_sum: Vector3<f64>,
    quaternion_sum: Quaternion<f64>,
    jaw_sum: f64,
    reference: Option<Quaternion<f64>>,
}

impl Default for ArmAverager {
    fn default() -> Self {
        Self {
            weight_sum: 0.0,
            position_sum: Vector3::zeros(),
            quaternion_sum: Quaternion::new(0.0, 0.0, 0.0, 0.0),
            jaw_sum: 0.0,
            reference: None,
        }
    }
}

impl ArmAverager {
    /// Adds one prediction with `weight` (the first one added is the sign reference).
    pub fn add(&mut self, prediction: &ArmTarget, weight: f64) {
        let q = *prediction.camera_from_tool.rotation.quaternion();
        let reference = *self.reference.get_or_insert(q);
        // q and −q are the same rotation; summing them unaligned would cancel.
        let aligned = if q.dot(&reference) < 0.0 { -q } else { q };
        self.weight_sum += weight;
        self.position_sum += prediction.camera_from_tool.translation.vector * weight;
        self.quaternion_sum += aligned * weight;
        self.jaw_sum += prediction.jaw_rad * weight;
    }

    /// The weighted average, or `None` if nothing (or only zero weight) was added or the
    /// quaternions cancelled out (only possible with non-aligned input, which `add` prevents).
    pub fn average(&self) -> Option<ArmTarget> {
        if !(self.weight_sum > 0.0) {
            return None;
        }
        let rotation = UnitQuaternion::try_new(self.quaternion_sum, 1e-12)?;
        Some(ArmTarget::new(
            pose_from_parts(self.position_sum / self.weight_sum, rotation),
            self.jaw_sum / self.weight_sum,
        ))
    }
}

/// The weight of the `i`-th oldest prediction.
pub fn ensemble_weight(i: usize, k: f64) -> f64 {
    (-k * i as f64).exp()
}

/// The ensembled target from predictions for one time step, ordered oldest first.
pub fn ensemble_arm(predictions_oldest_first: &[ArmTarget], k: f64) -> Option<ArmTarget> {
    let mut averager = ArmAverager::default();
    for (i, p) in predictions_oldest_first.iter().enumerate() {
        averager.add(p, ensemble_weight(i, k));
    }
    averager.average()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::rotation_distance_rad;
    use nalgebra::Unit;
    use proptest::prelude::*;

    fn target(x: f64, angle_z: f64, jaw: f64) -> ArmTarget {
        ArmTarget::new(
            pose_from_parts(
                Vector3::new(x, 0.0, 0.0),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle_z),
            ),
            jaw,
        )
    }

    #[test]
    fn hand_computed_three_predictions() {
        // k = 0.5: weights 1, e^-0.5, e^-1 (oldest first).
        let k = 0.5;
        let preds = [
            target(0.0, 0.0, 0.0),
            target(0.03, 0.2, 0.3),
            target(0.06, 0.4, 0.9),
        ];
        let w = [1.0, (-0.5f64).exp(), (-1.0f64).exp()];
        let wsum: f64 = w.iter().sum();
        let avg = ensemble_arm(&preds, k).unwrap();
        let expected_x = (0.0 * w[0] + 0.03 * w[1] + 0.06 * w[2]) / wsum;
        let expected_jaw = (0.0 * w[0] + 0.3 * w[1] + 0.9 * w[2]) / wsum;
        // Rotations about one axis: the normalised weighted quaternion sum has the angle
        // 2·atan2(Σ w sin(θ/2), Σ w cos(θ/2)).
        let s: f64 = w
            .iter()
            .zip([0.0f64, 0.2, 0.4])
            .map(|(w, a)| w * (a / 2.0).sin())
            .sum();
        let c: f64 = w
            .iter()
            .zip([0.0f64, 0.2, 0.4])
            .map(|(w, a)| w * (a / 2.0).cos())
            .sum();
        let expected_angle = 2.0 * s.atan2(c);
        assert!((avg.camera_from_tool.translation.x - expected_x).abs() < 1e-15);
        assert!((avg.jaw_rad - expected_jaw).abs() < 1e-15);
        let got = avg.camera_from_tool.rotation;
        assert!(
            (got.angle() - expected_angle).abs() < 1e-12,
            "{} vs {}",
            got.angle(),
            expected_angle
        );
        assert!((got.axis().unwrap().z - 1.0).abs() < 1e-12);
        // Numerically: (0.03·0.606531 + 0.06·0.367879) / 1.974410 = 0.0203953
        assert!((expected_x - 0.020_395_3).abs() < 1e-7, "{expected_x}");
    }

    #[test]
    fn older_predictions_weigh_more() {
        let avg = ensemble_arm(&[target(0.0, 0.0, 0.0), target(1.0, 0.0, 0.0)], 1.0).unwrap();
        assert!(avg.camera_from_tool.translation.x < 0.5);
        assert!(
            (avg.camera_from_tool.translation.x - (-1.0f64).exp() / (1.0 + (-1.0f64).exp())).abs()
                < 1e-15
        );
    }

    #[test]
    fn empty_input_has_no_average() {
        assert!(ensemble_arm(&[], DEFAULT_ENSEMBLE_K).is_none());
    }

    #[test]
    fn antipodal_quaternions_of_one_rotation_average_to_it() {
        let q = UnitQuaternion::from_axis_angle(
            &Unit::new_normalize(Vector3::new(1.0, 2.0, -0.5)),
            2.5,
        );
        let plus = ArmTarget::new(pose_from_parts(Vector3::zeros(), q), 0.0);
        let minus = ArmTarget::new(
            pose_from_parts(
                Vector3::zeros(),
                UnitQuaternion::new_unchecked(-q.into_inner()),
            ),
            0.0,
        );
        // Unaligned, these two would sum to zero; the average must be q itself.
        let avg = ensemble_arm(&[plus, minus, minus, plus], 0.0).unwrap();
        assert!(rotation_distance_rad(&avg.camera_from_tool, &plus.camera_from_tool) < 1e-12);
        // Near ±q: small perturbations either side of the hemisphere boundary.
        let near = |angle: f64, flip: bool| {
            let r = q * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), angle);
            let r = if flip {
                UnitQuaternion::new_unchecked(-r.into_inner())
            } else {
                r
            };
            ArmTarget::new(pose_from_parts(Vector3::zeros(), r), 0.0)
        };
        let avg = ensemble_arm(&[near(0.01, false), near(-0.01, true)], 0.0).unwrap();
        assert!(rotation_distance_rad(&avg.camera_from_tool, &plus.camera_from_tool) < 1e-9);
    }

    proptest! {
        #[test]
        fn identical_predictions_average_to_themselves(
            x in -0.1..0.1f64, y in -0.1..0.1f64, z in 0.0..0.2f64,
            ax in -1.0..1.0f64, ay in -1.0..1.0f64, az in -1.0..1.0f64, angle in -3.1..3.1f64,
            jaw in -0.7..1.4f64, n in 1usize..100, flips in prop::collection::vec(any::<bool>(), 100),
        ) {
            let axis = Vector3::new(ax, ay, az);
            prop_assume!(axis.norm() > 1e-3);
            let q = UnitQuaternion::from_axis_angle(&Unit::new_normalize(axis), angle);
            let preds: Vec<ArmTarget> = (0..n).map(|i| {
                let r = if flips[i] { UnitQuaternion::new_unchecked(-q.into_inner()) } else { q };
                ArmTarget::new(pose_from_parts(Vector3::new(x, y, z), r), jaw)
            }).collect();
            let avg = ensemble_arm(&preds, DEFAULT_ENSEMBLE_K).unwrap();
            prop_assert!((avg.camera_from_tool.translation.vector - Vector3::new(x, y, z)).norm() < 1e-12);
            prop_assert!(rotation_distance_rad(&avg.camera_from_tool, &preds[0].camera_from_tool) < 1e-9);
            prop_assert!((avg.jaw_rad - jaw).abs() < 1e-12);
        }
    }
}
