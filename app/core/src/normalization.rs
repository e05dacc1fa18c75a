//! Action normalisation statistics, computed on ENCODED actions (after the representation
//! transform) so training and inference agree.
//!
//! Following the paper's follow-up code: position and jaw entries are z-scored with a floor on
//! the standard deviation; the six rotation entries stay raw (they are unit-scale already and
//! Gram–Schmidt needs their geometry).

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::frames::{Bimanual, BimanualTarget, Pose};
use crate::representation::{
    ACTION_DIM, ARM_DIM, ActionRepresentation, ActionVector, JAW_OFFSET, ROTATION_OFFSET,
    encode_action,
};

/// The follow-up code's floor on the position standard deviation.
pub const DEFAULT_STD_FLOOR: f64 = 0.01;

/// Why statistics could not be computed or used.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum StatsError {
    /// No actions to compute statistics from.
    #[error("cannot compute action statistics from zero actions")]
    Empty,
    /// An input action has a NaN or infinite entry.
    #[error("action {action} has a non-finite entry at index {index} ({value})")]
    NonFiniteInput {
        /// Index of the action in the input sequence.
        action: usize,
        /// Entry index, 0..20.
        index: usize,
        /// The entry.
        value: f64,
    },
    /// A mean or std entry is NaN or infinite.
    #[error("statistics field `{field}` has a non-finite entry at index {index} ({value})")]
    NonFinite {
        /// `mean` or `std`.
        field: &'static str,
        /// Entry index, 0..20.
        index: usize,
        /// The entry.
        value: f64,
    },
    /// A normalised entry has a std that is zero or negative.
    #[error("statistics field `std` entry {index} is {value}, but normalised entries need std > 0")]
    NonPositiveStd {
        /// Entry index, 0..20.
        index: usize,
        /// The entry.
        value: f64,
    },
    /// An episode whose setpoint and measurement series differ in length.
    #[error("episode {episode} has {setpoints} setpoints but {measured} measured poses")]
    LengthMismatch {
        /// Index of the episode.
        episode: usize,
        /// Number of setpoints.
        setpoints: usize,
        /// Number of measured poses.
        measured: usize,
    },
    /// A floor that is not a positive finite number.
    #[error("std floor must be positive and finite, got {0}")]
    BadFloor(f64),
}

/// Per-entry mean and standard deviation of encoded actions, and which entries are normalised.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionStats {
    /// Mean of each entry over the training set.
    pub mean: [f64; ACTION_DIM],
    /// Standard deviation of each entry (floored for normalised entries).
    pub std: [f64; ACTION_DIM],
    /// Whether each entry is z-scored; rotation entries are not.
    pub normalized: [bool; ACTION_DIM],
}

/// Which entries the method z-scores: position and jaw, not the 6D rotation.
pub fn default_normalized_mask() -> [bool; ACTION_DIM] {
    let mut mask = [true; ACTION_DIM];
    for arm in 0..ACTION_DIM / ARM_DIM {
        for i in ROTATION_OFFSET..JAW_OFFSET {
            mask[arm * ARM_DIM + i] = false;
        }
    }
    mask
}

impl ActionStats {
    /// Statistics over every step of every encoded chunk, population std (as numpy's default),
    /// floored at `std_floor` for normalised entries.
    pub fn compute<'a>(
        actions: impl IntoIterator<Item = &'a ActionVector>,
        std_floor: f64,
    ) -> Result<Self, StatsError> {
        if !(std_floor.is_finite() && std_floor > 0.0) {
            return Err(StatsError::BadFloor(std_floor));
        }
        // Welford: one pass, numerically stable, no buffering of the whole data set.
        let mut count = 0usize;
        let mut mean = [0.0; ACTION_DIM];
        let mut m2 = [0.0; ACTION_DIM];
        for (action_index, action) in actions.into_iter().enumerate() {
            if let Some((index, &value)) = action.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(StatsError::NonFiniteInput {
                    action: action_index,
                    index,
                    value,
                });
            }
            count += 1;
            let n = count as f64;
            for i in 0..ACTION_DIM {
                let delta = action[i] - mean[i];
                mean[i] += delta / n;
                m2[i] += delta * (action[i] - mean[i]);
            }
        }
        if count == 0 {
            return Err(StatsError::Empty);
        }
        let normalized = default_normalized_mask();
        let mut std = [1.0; ACTION_DIM];
        for i in 0..ACTION_DIM {
            let raw = (m2[i] / count as f64).sqrt();
            std[i] = if normalized[i] {
                raw.max(std_floor)
            } else {
                raw
            };
        }
        Ok(Self {
            mean,
            std,
            normalized,
        })
    }

    /// Statistics exactly as training sees its actions: for every frame `t` of every episode,
    /// the chunk of the next `chunk_len` setpoints (fewer at the episode's end, padding
    /// excluded) encoded against the pose measured at `t`.
    ///
    /// Each episode is `(setpoints, measured)`, one entry per frame.
    pub fn from_episodes<'a>(
        representation: ActionRepresentation,
        episodes: impl IntoIterator<Item = (&'a [BimanualTarget], &'a [Bimanual<Pose>])>,
        chunk_len: usize,
        std_floor: f64,
    ) -> Result<Self, StatsError> {
        let mut encoded = Vec::new();
        for (episode, (setpoints, measured)) in episodes.into_iter().enumerate() {
            if setpoints.len() != measured.len() {
                return Err(StatsError::LengthMismatch {
                    episode,
                    setpoints: setpoints.len(),
                    measured: measured.len(),
                });
            }
            for (t, anchor) in measured.iter().enumerate() {
                let end = (t + chunk_len).min(setpoints.len());
                encoded.extend(
                    setpoints[t..end]
                        .iter()
                        .map(|target| encode_action(representation, anchor, target)),
                );
            }
        }
        Self::compute(encoded.iter(), std_floor)
    }

    /// Identity statistics: nothing is changed by normalisation.
    pub fn identity() -> Self {
        Self {
            mean: [0.0; ACTION_DIM],
            std: [1.0; ACTION_DIM],
            normalized: [false; ACTION_DIM],
        }
    }

    /// Checks that the statistics can be applied and inverted (finite, positive std where
    /// used). Bundles are validated with this at load time.
    pub fn validate(&self) -> Result<(), StatsError> {
        for (field, values) in [("mean", &self.mean), ("std", &self.std)] {
            if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(StatsError::NonFinite {
                    field,
                    index,
                    value,
                });
            }
        }
        for i in 0..ACTION_DIM {
            if self.normalized[i] && self.std[i] <= 0.0 {
                return Err(StatsError::NonPositiveStd {
                    index: i,
                    value: self.std[i],
                });
            }
        }
        Ok(())
    }

    /// `(v − mean) / std` on normalised entries.
    pub fn normalize(&self, action: &ActionVector) -> ActionVector {
        let mut out = *action;
        for i in 0..ACTION_DIM {
            if self.normalized[i] {
                out[i] = (action[i] - self.mean[i]) / self.std[i];
            }
        }
        out
    }

    /// `v · std + mean` on normalised entries: the inverse of [`Self::normalize`].
    pub fn denormalize(&self, action: &ActionVector) -> ActionVector {
        let mut out = *action;
        for i in 0..ACTION_DIM {
            if self.normalized[i] {
                out[i] = action[i] * self.std[i] + self.mean[i];
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn computes_population_stats_with_floor_and_raw_rotation() {
        let mut a = [0.0; ACTION_DIM];
        let mut b = [0.0; ACTION_DIM];
        a[0] = 1.0;
        b[0] = 3.0; // mean 2, std 1
        a[1] = 0.5;
        b[1] = 0.5; // constant: std floored
        a[3] = 0.2;
        b[3] = 0.4; // rotation entry: raw
        let stats = ActionStats::compute([&a, &b], 0.01).unwrap();
        assert!((stats.mean[0] - 2.0).abs() < 1e-15);
        assert!((stats.std[0] - 1.0).abs() < 1e-15);
        assert!((stats.std[1] - 0.01).abs() < 1e-15);
        assert!(!stats.normalized[3] && (stats.std[3] - 0.1).abs() < 1e-15);
        let n = stats.normalize(&b);
        assert!((n[0] - 1.0).abs() < 1e-15);
        assert!((n[3] - 0.4).abs() < 1e-15, "rotation left raw");
        assert_eq!(
            default_normalized_mask().iter().filter(|m| **m).count(),
            8,
            "3 position + 1 jaw per arm"
        );
    }

    #[test]
    fn bad_inputs_are_named() {
        assert_eq!(ActionStats::compute([], 0.01), Err(StatsError::Empty));
        let mut a = [0.0; ACTION_DIM];
        a[7] = f64::NAN;
        assert!(matches!(
            ActionStats::compute([&[0.0; ACTION_DIM], &a], 0.01),
            Err(StatsError::NonFiniteInput {
                action: 1,
                index: 7,
                ..
            })
        ));
        assert!(matches!(
            ActionStats::compute([&[0.0; ACTION_DIM]], 0.0),
            Err(StatsError::BadFloor(_))
        ));
        let mut s = ActionStats::identity();
        s.normalized[4] = true;
        s.std[4] = 0.0;
        assert!(matches!(
            s.validate(),
            Err(StatsError::NonPositiveStd { index: 4, .. })
        ));
        let mut s = ActionStats::identity();
        s.mean[19] = f64::INFINITY;
        let err = s.validate().unwrap_err();
        assert!(err.to_string().contains("`mean`") && err.to_string().contains("19"));
    }

    #[test]
    #[allow(
        clippy::needless_range_loop,
        reason = "indices spell out the definition"
    )]
    fn episode_statistics_encode_every_chunk_against_its_own_anchor() {
        use crate::frames::{ArmTarget, pose_from_parts};
        use nalgebra::{UnitQuaternion, Vector3};
        let pose = |x: f64| pose_from_parts(Vector3::new(x, 0.0, 0.1), UnitQuaternion::identity());
        let setpoints: Vec<BimanualTarget> = (0..5)
            .map(|i| {
                let x = 0.01 * f64::from(i);
                Bimanual::new(ArmTarget::new(pose(x), 0.1), ArmTarget::new(pose(-x), 0.2))
            })
            .collect();
        // Measured lags the setpoint by 1 mm.
        let measured: Vec<Bimanual<Pose>> = setpoints
            .iter()
            .map(|t| t.map(|_, a| pose(a.camera_from_tool.translation.x - 0.001)))
            .collect();
        let rep = ActionRepresentation::HybridRelative;
        let stats =
            ActionStats::from_episodes(rep, [(&setpoints[..], &measured[..])], 3, 1e-3).unwrap();
        // By hand: chunks [0,1,2], [1,2,3], [2,3,4], [3,4], [4] against anchors 0..4.
        let mut by_hand = vec![];
        for t in 0..5 {
            for s in t..(t + 3).min(5) {
                by_hand.push(encode_action(rep, &measured[t], &setpoints[s]));
            }
        }
        assert_eq!(by_hand.len(), 12);
        assert_eq!(stats, ActionStats::compute(by_hand.iter(), 1e-3).unwrap());
        // psm1 x deltas: 0.001 + 0.01·{0,1,2, 0,1,2, 0,1,2, 0,1, 0} → mean 0.001 + 0.01·10/12.
        assert!(
            (stats.mean[0] - (0.001 + 0.1 / 12.0)).abs() < 1e-12,
            "{}",
            stats.mean[0]
        );
        let err = ActionStats::from_episodes(rep, [(&setpoints[..], &measured[..4])], 3, 1e-3)
            .unwrap_err();
        assert!(matches!(
            err,
            StatsError::LengthMismatch {
                episode: 0,
                setpoints: 5,
                measured: 4
            }
        ));
    }

    proptest! {
        #[test]
        fn normalisation_inverts(
            data in prop::collection::vec(prop::array::uniform20(-1.0..1.0f64), 1..50),
            probe in prop::array::uniform20(-2.0..2.0f64),
        ) {
            let stats = ActionStats::compute(data.iter(), DEFAULT_STD_FLOOR).unwrap();
            stats.validate().unwrap();
            let back = stats.denormalize(&stats.normalize(&probe));
            for i in 0..ACTION_DIM {
                prop_assert!((back[i] - probe[i]).abs() < 1e-9);
            }
            // Normalised data has mean ~0 on entries whose std was not floored.
            let normalized: Vec<_> = data.iter().map(|d| stats.normalize(d)).collect();
            for i in 0..ACTION_DIM {
                if stats.normalized[i] && stats.std[i] > DEFAULT_STD_FLOOR {
                    let m: f64 = normalized.iter().map(|v| v[i]).sum::<f64>() / data.len() as f64;
                    prop_assert!(m.abs() < 1e-9);
                }
            }
        }
    }
}
