//! Small XPBD solvers for the simulator's deformables and a topological knot check.
//!
//! - [`rope`]: the suture thread, a chain of particles with stretch, bending, self-collision
//!   (segment against segment, through a uniform grid), anchors and grasp attachments.
//! - [`tissue`]: the tissue pad, a particle grid with structural, shear and bending
//!   constraints, pinned edges and attachments.
//! - [`collide`]: the kinematic shapes (plane, sphere, capsule, box) both collide with, with
//!   Coulomb friction and moving surfaces.
//! - [`knot`]: closes an open chain at infinity and computes the knot determinant.
//!
//! Both solvers are XPBD (Macklin, Müller, Chentanez 2016) with compliance, one iteration per
//! substep and many substeps ("Small Steps in Physics Simulation", Macklin et al. 2019). They
//! use `f64` throughout, no threads and no hash maps, so a step is bit-for-bit repeatable.
//! Units are SI: metres, seconds, kilograms, newtons.

#[macro_use]
mod body;
pub mod attach;
pub mod collide;
mod error;
pub mod knot;
pub mod rope;
mod solver;
pub mod tissue;

pub use attach::AttachmentId;
pub use collide::{Collider, Surface};
pub use error::XpbdError;
pub use knot::{KnotReport, knot_report};
pub use rope::{Rope, RopeParams};
pub use tissue::{PadEdge, TissuePad, TissueParams};
