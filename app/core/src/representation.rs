//! The paper's three action representations, and the 20-number action layout.
//!
//! Each element of a chunk is encoded against the SAME anchor: the tool pose measured when the
//! observation was taken (`g_t`, a `camera_from_tool`). See
//! `shared/spec/action-representations.md`.
//!
//! | representation | position | rotation |
//! |---|---|---|
//! | camera-centric | `p̂` | `R̂` |
//! | tool-centric | `R_tᵀ (p̂ − p_t)` | `R_tᵀ R̂` |
//! | hybrid-relative | `p̂ − p_t` | `R_tᵀ R̂` |
//!
//! Per arm: `[x, y, z, r11, r21, r31, r12, r22, r32, jaw]`; both arms: `psm1` then `psm2`.

use std::str::FromStr;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::frames::{
    ArmId, ArmTarget, Bimanual, BimanualTarget, Pose, pose_from_parts, pose_is_finite,
};
use crate::rotation6d::{self, Rotation6dError};

/// Numbers per arm in an action vector.
pub const ARM_DIM: usize = 10;
/// Numbers per bimanual action.
pub const ACTION_DIM: usize = 2 * ARM_DIM;
/// Offset of the position block within an arm's ten numbers.
pub const POSITION_OFFSET: usize = 0;
/// Offset of the 6D rotation block within an arm's ten numbers.
pub const ROTATION_OFFSET: usize = 3;
/// Offset of the jaw within an arm's ten numbers.
pub const JAW_OFFSET: usize = 9;

/// One arm's encoded action.
pub type ArmVector = [f64; ARM_DIM];
/// One encoded bimanual action.
pub type ActionVector = [f64; ACTION_DIM];

/// How a policy's actions relate to the robot's pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionRepresentation {
    /// Absolute poses in the camera frame (the baseline the paper shows failing).
    CameraCentric,
    /// Poses relative to the current tool frame: `g_t⁻¹ ĝ`.
    ToolCentric,
    /// Translation relative to the current tool position in camera axes, rotation relative to
    /// the current tool orientation.
    HybridRelative,
}

impl ActionRepresentation {
    /// All three, in the paper's order.
    pub const ALL: [ActionRepresentation; 3] = [
        ActionRepresentation::CameraCentric,
        ActionRepresentation::ToolCentric,
        ActionRepresentation::HybridRelative,
    ];

    /// The stable identifier used in bundles and configs (`camera_centric`, …).
    pub const fn id(self) -> &'static str {
        match self {
            ActionRepresentation::CameraCentric => "camera_centric",
            ActionRepresentation::ToolCentric => "tool_centric",
            ActionRepresentation::HybridRelative => "hybrid_relative",
        }
    }

    /// A human-readable name.
    pub const fn label(self) -> &'static str {
        match self {
            ActionRepresentation::CameraCentric => "camera-centric",
            ActionRepresentation::ToolCentric => "tool-centric",
            ActionRepresentation::HybridRelative => "hybrid-relative",
        }
    }

    /// Whether the encoding depends on the anchor pose (and so is immune to a constant error
    /// in the set-up joints).
    pub const fn is_relative(self) -> bool {
        !matches!(self, ActionRepresentation::CameraCentric)
    }
}

impl std::fmt::Display for ActionRepresentation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

/// An unknown representation name.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error(
    "unknown action representation {0:?}; expected one of camera_centric, tool_centric, hybrid_relative"
)]
pub struct UnknownRepresentation(pub String);

impl FromStr for ActionRepresentation {
    type Err = UnknownRepresentation;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let normalised = s.trim().to_ascii_lowercase().replace('-', "_");
        Self::ALL
            .into_iter()
            .find(|r| r.id() == normalised)
            .ok_or_else(|| UnknownRepresentation(s.to_owned()))
    }
}

/// What was wrong with an encoded action, without its location.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ActionErrorKind {
    /// A position or jaw entry is NaN or infinite.
    #[error("entry {index} is not finite ({value})")]
    NonFinite {
        /// Index within the arm's ten numbers.
        index: usize,
        /// The entry.
        value: f64,
    },
    /// The six rotation numbers do not define a rotation.
    #[error(transparent)]
    Rotation(#[from] Rotation6dError),
    /// The anchor pose itself is not finite.
    #[error("anchor pose is not finite")]
    NonFiniteAnchor,
}

/// An encoded action that could not be decoded, with where it was.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("cannot decode chunk step {step}, arm {arm}: {kind}")]
pub struct DecodeError {
    /// Index of the step within its chunk.
    pub step: usize,
    /// The arm whose numbers were wrong.
    pub arm: ArmId,
    /// What was wrong.
    pub kind: ActionErrorKind,
}

/// Encodes one arm's target against the anchor `camera_from_tool` at observation time.
pub fn encode_arm(
    representation: ActionRepresentation,
    anchor_camera_from_tool: &Pose,
    target: &ArmTarget,
) -> ArmVector {
    let anchor_rotation_inv = anchor_camera_from_tool.rotation.inverse();
    let target_position = target.camera_from_tool.translation.vector;
    let anchor_position = anchor_camera_from_tool.translation.vector;
    let (position, rotation) = match representation {
        ActionRepresentation::CameraCentric => (target_position, target.camera_from_tool.rotation),
        ActionRepresentation::ToolCentric => (
            anchor_rotation_inv * (target_position - anchor_position),
            anchor_rotation_inv * target.camera_from_tool.rotation,
        ),
        ActionRepresentation::HybridRelative => (
            target_position - anchor_position,
            anchor_rotation_inv * target.camera_from_tool.rotation,
        ),
    };
    let six = rotation6d::encode(&rotation);
    [
        position.x,
        position.y,
        position.z,
        six[0],
        six[1],
        six[2],
        six[3],
        six[4],
        six[5],
        target.jaw_rad,
    ]
}

/// Decodes one arm's ten numbers back to an absolute target, anchored at the pose measured at
/// observation time. The exact inverse of [`encode_arm`]; the jaw is not clipped here (the
/// safety gate owns the jaw range).
pub fn decode_arm(
    representation: ActionRepresentation,
    anchor_camera_from_tool: &Pose,
    encoded: &ArmVector,
) -> Result<ArmTarget, ActionErrorKind> {
    for index in [0, 1, 2, JAW_OFFSET] {
        if !encoded[index].is_finite() {
            return Err(ActionErrorKind::NonFinite {
                index,
                value: encoded[index],
            });
        }
    }
    let mut six = [0.0; 6];
    six.copy_from_slice(&encoded[ROTATION_OFFSET..ROTATION_OFFSET + 6]);
    let rotation = rotation6d::decode(&six).map_err(|e| match e {
        // Report the index within the arm's ten numbers, not within the six.
        Rotation6dError::NonFinite { index, value } => ActionErrorKind::NonFinite {
            index: index + ROTATION_OFFSET,
            value,
        },
        other => ActionErrorKind::Rotation(other),
    })?;
    let position = Vector3::new(encoded[0], encoded[1], encoded[2]);
    if representation.is_relative() && !pose_is_finite(anchor_camera_from_tool) {
        return Err(ActionErrorKind::NonFiniteAnchor);
    }
    let camera_from_tool = match representation {
        ActionRepresentation::CameraCentric => pose_from_parts(position, rotation),
        ActionRepresentation::ToolCentric => {
            anchor_camera_from_tool * pose_from_parts(position, rotation)
        }
        ActionRepresentation::HybridRelative => pose_from_parts(
            anchor_camera_from_tool.translation.vector + position,
            anchor_camera_from_tool.rotation * rotation,
        ),
    };
    Ok(ArmTarget::new(camera_from_tool, encoded[JAW_OFFSET]))
}

/// Encodes a bimanual target into the 20-number layout.
pub fn encode_action(
    representation: ActionRepresentation,
    anchor: &Bimanual<Pose>,
    target: &BimanualTarget,
) -> ActionVector {
    let mut out = [0.0; ACTION_DIM];
    for arm in ArmId::ALL {
        let v = encode_arm(representation, anchor.get(arm), target.get(arm));
        out[arm.index() * ARM_DIM..(arm.index() + 1) * ARM_DIM].copy_from_slice(&v);
    }
    out
}

/// One arm's ten numbers out of a 20-number action.
pub fn arm_slice(action: &ActionVector, arm: ArmId) -> ArmVector {
    let mut v = [0.0; ARM_DIM];
    v.copy_from_slice(&action[arm.index() * ARM_DIM..(arm.index() + 1) * ARM_DIM]);
    v
}

/// Decodes a 20-number action; `step` only labels errors.
pub fn decode_action(
    representation: ActionRepresentation,
    anchor: &Bimanual<Pose>,
    encoded: &ActionVector,
    step: usize,
) -> Result<BimanualTarget, DecodeError> {
    let decode = |arm: ArmId| {
        decode_arm(representation, anchor.get(arm), &arm_slice(encoded, arm))
            .map_err(|kind| DecodeError { step, arm, kind })
    };
    Ok(Bimanual::new(decode(ArmId::Psm1)?, decode(ArmId::Psm2)?))
}

/// Encodes a chunk of absolute targets against one anchor, appending to `out` (cleared first)
/// so a caller can reuse its buffer.
pub fn encode_chunk_into(
    representation: ActionRepresentation,
    anchor: &Bimanual<Pose>,
    chunk: &[BimanualTarget],
    out: &mut Vec<ActionVector>,
) {
    out.clear();
    out.extend(
        chunk
            .iter()
            .map(|t| encode_action(representation, anchor, t)),
    );
}

/// Encodes a chunk of absolute targets against one anchor.
pub fn encode_chunk(
    representation: ActionRepresentation,
    anchor: &Bimanual<Pose>,
    chunk: &[BimanualTarget],
) -> Vec<ActionVector> {
    let mut out = Vec::with_capacity(chunk.len());
    encode_chunk_into(representation, anchor, chunk, &mut out);
    out
}

/// Decodes an encoded chunk into `out` (cleared first). On error `out` holds the steps
/// decoded before the bad one; callers must discard it.
pub fn decode_chunk_into(
    representation: ActionRepresentation,
    anchor: &Bimanual<Pose>,
    encoded: &[ActionVector],
    out: &mut Vec<BimanualTarget>,
) -> Result<(), DecodeError> {
    out.clear();
    out.reserve(encoded.len());
    for (step, action) in encoded.iter().enumerate() {
        out.push(decode_action(representation, anchor, action, step)?);
    }
    Ok(())
}

/// Decodes an encoded chunk back to absolute targets.
pub fn decode_chunk(
    representation: ActionRepresentation,
    anchor: &Bimanual<Pose>,
    encoded: &[ActionVector],
) -> Result<Vec<BimanualTarget>, DecodeError> {
    let mut out = Vec::with_capacity(encoded.len());
    decode_chunk_into(representation, anchor, encoded, &mut out)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::{rotation_distance_rad, translation_distance_m};
    use nalgebra::{Translation3, Unit, UnitQuaternion};
    use proptest::prelude::*;

    fn arb_rotation() -> impl Strategy<Value = UnitQuaternion<f64>> {
        (
            -1.0..1.0f64,
            -1.0..1.0f64,
            -1.0..1.0f64,
            -std::f64::consts::PI..std::f64::consts::PI,
        )
            .prop_filter_map("axis too short", |(x, y, z, a)| {
                let axis = Vector3::new(x, y, z);
                (axis.norm() > 1e-3)
                    .then(|| UnitQuaternion::from_axis_angle(&Unit::new_normalize(axis), a))
            })
    }

    fn arb_pose(range_m: f64) -> impl Strategy<Value = Pose> {
        (
            -range_m..range_m,
            -range_m..range_m,
            -range_m..range_m,
            arb_rotation(),
        )
            .prop_map(|(x, y, z, r)| pose_from_parts(Vector3::new(x, y, z), r))
    }

    fn arb_target() -> impl Strategy<Value = ArmTarget> {
        (arb_pose(0.2), -0.698..1.396f64).prop_map(|(p, j)| ArmTarget::new(p, j))
    }

    fn arb_bimanual_target() -> impl Strategy<Value = BimanualTarget> {
        (arb_target(), arb_target()).prop_map(|(a, b)| Bimanual::new(a, b))
    }

    fn arb_anchor() -> impl Strategy<Value = Bimanual<Pose>> {
        (arb_pose(0.2), arb_pose(0.2)).prop_map(|(a, b)| Bimanual::new(a, b))
    }

    fn assert_targets_close(
        a: &BimanualTarget,
        b: &BimanualTarget,
        tol: f64,
    ) -> Result<(), TestCaseError> {
        for arm in ArmId::ALL {
            let (x, y) = (a.get(arm), b.get(arm));
            prop_assert!(translation_distance_m(&x.camera_from_tool, &y.camera_from_tool) < tol);
            prop_assert!(rotation_distance_rad(&x.camera_from_tool, &y.camera_from_tool) < tol);
            prop_assert!((x.jaw_rad - y.jaw_rad).abs() < tol);
        }
        Ok(())
    }

    fn assert_vectors_close(
        a: &ActionVector,
        b: &ActionVector,
        tol: f64,
    ) -> Result<(), TestCaseError> {
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            prop_assert!((x - y).abs() <= tol, "entry {i}: {x} vs {y}");
        }
        Ok(())
    }

    /// A rigid error applied on the left, as a wrong set-up-joint reading does.
    fn apply_left(error: &Pose, target: &BimanualTarget) -> BimanualTarget {
        target.map(|_, t| ArmTarget::new(error * t.camera_from_tool, t.jaw_rad))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(1000))]

        #[test]
        fn decode_inverts_encode_for_every_representation(
            anchor in arb_anchor(),
            chunk in prop::collection::vec(arb_bimanual_target(), 1..12),
        ) {
            for rep in ActionRepresentation::ALL {
                let encoded = encode_chunk(rep, &anchor, &chunk);
                let decoded = decode_chunk(rep, &anchor, &encoded).unwrap();
                prop_assert_eq!(decoded.len(), chunk.len());
                for (d, c) in decoded.iter().zip(&chunk) {
                    assert_targets_close(d, c, 1e-9)?;
                }
                // And encode(decode(v)) == v for vectors that came from real poses.
                let re = encode_chunk(rep, &anchor, &decoded);
                for (a, b) in re.iter().zip(&encoded) {
                    assert_vectors_close(a, b, 1e-9)?;
                }
            }
        }

        #[test]
        fn tool_centric_is_invariant_to_a_rigid_left_error(
            anchor in arb_anchor(), target in arb_bimanual_target(), error in arb_pose(0.05),
        ) {
            let rep = ActionRepresentation::ToolCentric;
            let shifted_anchor = anchor.map(|_, a| error * a);
            let before = encode_action(rep, &anchor, &target);
            let after = encode_action(rep, &shifted_anchor, &apply_left(&error, &target));
            assert_vectors_close(&before, &after, 1e-9)?;
        }

        #[test]
        fn hybrid_rotation_is_invariant_and_position_is_invariant_to_pure_translation(
            anchor in arb_anchor(), target in arb_bimanual_target(), error in arb_pose(0.05),
        ) {
            let rep = ActionRepresentation::HybridRelative;
            let before = encode_action(rep, &anchor, &target);
            let after = encode_action(rep, &anchor.map(|_, a| error * a), &apply_left(&error, &target));
            for arm in ArmId::ALL {
                let (b, a) = (arm_slice(&before, arm), arm_slice(&after, arm));
                for i in ROTATION_OFFSET..ARM_DIM {
                    prop_assert!((a[i] - b[i]).abs() < 1e-9);
                }
                // With rotation in the error, the position part rotates by the error's rotation.
                let rotated = error.rotation * Vector3::new(b[0], b[1], b[2]);
                prop_assert!((rotated - Vector3::new(a[0], a[1], a[2])).norm() < 1e-9);
            }
            let translation_only = Pose::from_parts(Translation3::from(error.translation.vector), UnitQuaternion::identity());
            let after_t = encode_action(rep, &anchor.map(|_, a| translation_only * a), &apply_left(&translation_only, &target));
            assert_vectors_close(&before, &after_t, 1e-9)?;
        }

        #[test]
        fn camera_centric_changes_by_the_error_itself(
            anchor in arb_anchor(), target in arb_bimanual_target(), error in arb_pose(0.05),
        ) {
            let rep = ActionRepresentation::CameraCentric;
            let shifted = apply_left(&error, &target);
            let after = encode_action(rep, &anchor.map(|_, a| error * a), &shifted);
            // Decoding what was encoded under the error gives E·ĝ, not ĝ.
            let decoded = decode_action(rep, &anchor, &after, 0).unwrap();
            assert_targets_close(&decoded, &shifted, 1e-9)?;
            // Camera-centric ignores the anchor entirely.
            assert_vectors_close(&encode_action(rep, &anchor, &target), &encode_action(rep, &Bimanual::new(Pose::identity(), Pose::identity()), &target), 0.0)?;
        }
    }

    #[test]
    fn identity_anchor_makes_all_three_agree() {
        let target = Bimanual::new(
            ArmTarget::new(
                pose_from_parts(
                    Vector3::new(0.01, 0.02, 0.1),
                    UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
                ),
                0.4,
            ),
            ArmTarget::new(
                pose_from_parts(Vector3::new(-0.01, 0.0, 0.12), UnitQuaternion::identity()),
                -0.2,
            ),
        );
        let anchor = Bimanual::new(Pose::identity(), Pose::identity());
        let cc = encode_action(ActionRepresentation::CameraCentric, &anchor, &target);
        for rep in [
            ActionRepresentation::ToolCentric,
            ActionRepresentation::HybridRelative,
        ] {
            let v = encode_action(rep, &anchor, &target);
            for (a, b) in v.iter().zip(&cc) {
                assert!((a - b).abs() < 1e-15);
            }
        }
        assert!((cc[0] - 0.01).abs() < 1e-15 && (cc[19] + 0.2).abs() < 1e-15);
        // psm2 identity rotation: columns (1,0,0) and (0,1,0).
        assert_eq!(&cc[13..19], &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
    }

    #[test]
    fn bad_numbers_are_located_errors() {
        let anchor = Bimanual::new(Pose::identity(), Pose::identity());
        let good = encode_action(
            ActionRepresentation::ToolCentric,
            &anchor,
            &Bimanual::new(
                ArmTarget::new(Pose::identity(), 0.0),
                ArmTarget::new(Pose::identity(), 0.0),
            ),
        );
        let mut chunk = vec![good; 5];
        chunk[3][ARM_DIM + 1] = f64::NAN;
        let err = decode_chunk(ActionRepresentation::ToolCentric, &anchor, &chunk).unwrap_err();
        assert_eq!((err.step, err.arm), (3, ArmId::Psm2));
        assert!(matches!(
            err.kind,
            ActionErrorKind::NonFinite { index: 1, .. }
        ));
        assert!(err.to_string().contains("step 3, arm PSM2"), "{err}");

        let mut chunk = vec![good; 2];
        chunk[1][5] = f64::INFINITY;
        let err = decode_chunk(ActionRepresentation::HybridRelative, &anchor, &chunk).unwrap_err();
        assert!(
            matches!(err.kind, ActionErrorKind::NonFinite { index: 5, .. }),
            "{err:?}"
        );

        let mut chunk = vec![good; 1];
        chunk[0][3..9].copy_from_slice(&[0.0; 6]);
        let err = decode_chunk(ActionRepresentation::CameraCentric, &anchor, &chunk).unwrap_err();
        assert!(matches!(
            err.kind,
            ActionErrorKind::Rotation(Rotation6dError::DegenerateFirstColumn { .. })
        ));

        let mut bad_anchor = anchor;
        bad_anchor.psm1.translation.vector.x = f64::NAN;
        let err =
            decode_chunk(ActionRepresentation::ToolCentric, &bad_anchor, &[good]).unwrap_err();
        assert_eq!(err.kind, ActionErrorKind::NonFiniteAnchor);
    }

    #[test]
    fn representation_names_parse() {
        for rep in ActionRepresentation::ALL {
            assert_eq!(rep.id().parse::<ActionRepresentation>().unwrap(), rep);
            assert_eq!(rep.label().parse::<ActionRepresentation>().unwrap(), rep);
            let json = serde_json::to_string(&rep).unwrap();
            assert_eq!(json, format!("\"{}\"", rep.id()));
        }
        let err = "camera".parse::<ActionRepresentation>().unwrap_err();
        assert!(err.to_string().contains("\"camera\""));
    }
}
