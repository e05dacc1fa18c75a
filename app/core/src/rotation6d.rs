//! The "6D" rotation encoding: the first two columns of a rotation matrix, decoded by
//! Gram–Schmidt (Zhou et al., used by the paper's policies).

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use thiserror::Error;

/// Norms below this are treated as degenerate. Policy outputs have unit-scale columns, so a
/// column this short carries no direction and must not be silently "fixed".
pub const DEGENERATE_NORM: f64 = 1e-6;

/// Why six numbers could not be turned into a rotation.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Rotation6dError {
    /// A NaN or infinity among the six numbers.
    #[error("6D rotation has a non-finite entry at index {index} (value {value})")]
    NonFinite {
        /// Index of the offending entry, 0..6 (`r11, r21, r31, r12, r22, r32`).
        index: usize,
        /// The entry itself.
        value: f64,
    },
    /// The first column is (nearly) zero.
    #[error("6D rotation's first column has norm {norm:.3e}, below {DEGENERATE_NORM:e}")]
    DegenerateFirstColumn {
        /// Norm of the first column.
        norm: f64,
    },
    /// The second column is (nearly) parallel to the first, or zero.
    #[error(
        "6D rotation's second column, orthogonalised against the first, has norm {norm:.3e}, below {DEGENERATE_NORM:e} (the columns are parallel or the second is zero)"
    )]
    DegenerateSecondColumn {
        /// Norm of the orthogonalised second column.
        norm: f64,
    },
}

/// The first two columns of a rotation matrix, column 1 then column 2:
/// `[r11, r21, r31, r12, r22, r32]`.
pub fn encode(rotation: &UnitQuaternion<f64>) -> [f64; 6] {
    let m = rotation.to_rotation_matrix();
    let m = m.matrix();
    [
        m[(0, 0)],
        m[(1, 0)],
        m[(2, 0)],
        m[(0, 1)],
        m[(1, 1)],
        m[(2, 1)],
    ]
}

/// Gram–Schmidt: `b1 = n(c1)`, `b2 = n(c2 − (b1·c2) b1)`, `b3 = b1 × b2`, `R = [b1 b2 b3]`.
/// The result is orthonormal with determinant +1 by construction.
pub fn decode_matrix(six: &[f64; 6]) -> Result<Matrix3<f64>, Rotation6dError> {
    if let Some((index, &value)) = six.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(Rotation6dError::NonFinite { index, value });
    }
    let c1 = Vector3::new(six[0], six[1], six[2]);
    let c2 = Vector3::new(six[3], six[4], six[5]);
    let n1 = c1.norm();
    if n1 < DEGENERATE_NORM {
        return Err(Rotation6dError::DegenerateFirstColumn { norm: n1 });
    }
    let b1 = c1 / n1;
    let c2_perp = c2 - b1 * b1.dot(&c2);
    let n2 = c2_perp.norm();
    // Relative as well as absolute: a long c2 almost parallel to c1 leaves a perpendicular
    // part that is mostly rounding error.
    if n2 < DEGENERATE_NORM || n2 < DEGENERATE_NORM * c2.norm() {
        return Err(Rotation6dError::DegenerateSecondColumn { norm: n2 });
    }
    let b2 = c2_perp / n2;
    let b3 = b1.cross(&b2);
    Ok(Matrix3::from_columns(&[b1, b2, b3]))
}

/// [`decode_matrix`] as a unit quaternion.
pub fn decode(six: &[f64; 6]) -> Result<UnitQuaternion<f64>, Rotation6dError> {
    let m = decode_matrix(six)?;
    Ok(UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix_unchecked(m),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn finite() -> impl Strategy<Value = f64> {
        -10.0..10.0f64
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        #[test]
        fn rotation_round_trips_through_6d(ax in -1.0..1.0f64, ay in -1.0..1.0f64, az in -1.0..1.0f64, angle in -std::f64::consts::PI..std::f64::consts::PI) {
            let axis = Vector3::new(ax, ay, az);
            prop_assume!(axis.norm() > 1e-3);
            let q = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle);
            let back = decode(&encode(&q)).unwrap();
            prop_assert!(q.angle_to(&back) < 1e-9);
            let m_back = decode_matrix(&encode(&q)).unwrap();
            prop_assert!((m_back - q.to_rotation_matrix().matrix()).abs().max() < 1e-12);
        }

        #[test]
        fn gram_schmidt_output_is_orthonormal_with_det_one(six in prop::array::uniform6(finite())) {
            match decode_matrix(&six) {
                Ok(m) => {
                    prop_assert!((m.transpose() * m - Matrix3::identity()).abs().max() < 1e-9);
                    prop_assert!((m.determinant() - 1.0).abs() < 1e-9);
                    // Decoding is idempotent: re-encoding the result gives the same rotation.
                    let again = decode_matrix(&[m[(0,0)], m[(1,0)], m[(2,0)], m[(0,1)], m[(1,1)], m[(2,1)]]).unwrap();
                    prop_assert!((again - m).abs().max() < 1e-9);
                    // The first column keeps its direction.
                    let c1 = Vector3::new(six[0], six[1], six[2]).normalize();
                    prop_assert!((m.column(0) - c1).norm() < 1e-9);
                }
                Err(Rotation6dError::DegenerateFirstColumn { norm }) => prop_assert!(norm < DEGENERATE_NORM),
                Err(Rotation6dError::DegenerateSecondColumn { .. }) => {}
                Err(e) => prop_assert!(false, "unexpected error {e}"),
            }
        }
    }

    #[test]
    fn degenerate_and_non_finite_inputs_are_errors_not_identity() {
        assert!(matches!(
            decode(&[0.0; 6]),
            Err(Rotation6dError::DegenerateFirstColumn { .. })
        ));
        assert!(matches!(
            decode(&[1.0, 0.0, 0.0, 2.0, 0.0, 0.0]),
            Err(Rotation6dError::DegenerateSecondColumn { .. })
        ));
        assert!(matches!(
            decode(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            Err(Rotation6dError::DegenerateSecondColumn { .. })
        ));
        assert!(matches!(
            decode(&[1.0, 0.0, f64::NAN, 0.0, 1.0, 0.0]),
            Err(Rotation6dError::NonFinite { index: 2, .. })
        ));
        let err = decode(&[1.0, 0.0, 0.0, 0.0, f64::INFINITY, 0.0]).unwrap_err();
        assert!(matches!(err, Rotation6dError::NonFinite { index: 4, .. }));
        assert!(err.to_string().contains("index 4"));
    }

    #[test]
    fn non_orthogonal_columns_are_orthogonalised() {
        // c2 leans towards c1; Gram–Schmidt keeps c1's direction and the c1–c2 plane.
        let m = decode_matrix(&[2.0, 0.0, 0.0, 1.0, 3.0, 0.0]).unwrap();
        assert!((m - Matrix3::identity()).abs().max() < 1e-12);
    }
}
