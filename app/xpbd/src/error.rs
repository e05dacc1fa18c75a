//! The crate's one error type.

use thiserror::Error;

/// What was wrong with an input. Every message names the offending value.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum XpbdError {
    /// A rope (or a knot check) was given too few points.
    #[error("{what} needs at least {min} points, got {got}")]
    TooFewPoints {
        /// What was being built ("rope", "knot check").
        what: &'static str,
        /// The least number of points it accepts.
        min: usize,
        /// How many it got.
        got: usize,
    },
    /// A point was NaN or infinite.
    #[error("non-finite point at index {0}")]
    NonFinitePoint(usize),
    /// The polyline has no length to resample (all points coincide).
    #[error("polyline has zero length")]
    ZeroLength,
    /// A tissue grid with fewer than two particles along a side.
    #[error("grid {nx}x{ny} too small (needs at least 2x2)")]
    GridTooSmall {
        /// Particles along the pad's local x.
        nx: usize,
        /// Particles along the pad's local y.
        ny: usize,
    },
    /// More particles than the solver accepts (a tiny radius for a long polyline, a huge grid).
    #[error("{what} would have {count} particles, more than the limit {limit}")]
    TooManyParticles {
        /// What was being built.
        what: &'static str,
        /// How many particles it would have had.
        count: usize,
        /// The limit.
        limit: usize,
    },
    /// A scalar parameter outside its range (NaN included).
    #[error("{name} must be {requirement}, got {value}")]
    InvalidParameter {
        /// The parameter's name, with its unit.
        name: &'static str,
        /// What it must be ("finite and > 0").
        requirement: &'static str,
        /// The value given.
        value: f64,
    },
    /// A vector or point argument that was NaN or infinite.
    #[error("non-finite {0}")]
    NonFinite(&'static str),
    /// A slice of the wrong length (for example positions for a rope of another size).
    #[error("{what} needs {expected} values, got {got}")]
    WrongCount {
        /// What was being set.
        what: &'static str,
        /// How many it needs.
        expected: usize,
        /// How many it got.
        got: usize,
    },
    /// A particle index past the end.
    #[error("particle index {index} out of range (have {count} particles)")]
    ParticleOutOfRange {
        /// The index given.
        index: usize,
        /// How many particles there are.
        count: usize,
    },
    /// `move_attachment` named an attachment that does not exist.
    #[error("no attachment with id {0}")]
    UnknownAttachment(u32),
    /// A collider with a non-finite or out-of-range field.
    #[error("collider {index}: {reason}")]
    InvalidCollider {
        /// Its index in the slice passed to `step`.
        index: usize,
        /// What was wrong.
        reason: String,
    },
    /// Every projection direction of the knot check was degenerate (the curve touches itself).
    #[error("knot check: all {0} projection directions were degenerate")]
    DegenerateProjection(usize),
}
