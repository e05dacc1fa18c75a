//! Grasp attachments: a particle pulled onto a moving world point by a stiff XPBD constraint.
//!
//! When a jaw closes on the thread or the pad, the simulator attaches the grasped particle to
//! a point fixed in the jaw frame and moves that point every step. The constraint is compliant
//! (not a teleport), so the rest of the body follows through its own constraints and a
//! grasp that pulls against a jammed knot stretches instead of exploding.

use nalgebra::Point3;

use crate::XpbdError;

/// The caller's name for an attachment (for example one per jaw).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct AttachmentId(pub u32);

/// One attachment: `particle` is pulled toward a target moving from `from` to `to` over the
/// step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Attachment {
    pub id: AttachmentId,
    pub particle: usize,
    pub from: Point3<f64>,
    pub to: Point3<f64>,
}

/// The attachments of one body, kept sorted by id so they are solved in a fixed order.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Attachments {
    pub list: Vec<Attachment>,
}

impl Attachments {
    /// Adds or replaces attachment `id`. A new attachment's target starts where the
    /// particle is now, so a grasp a few millimetres off pulls the particle in over one step.
    pub fn attach(
        &mut self,
        id: AttachmentId,
        particle: usize,
        particle_now: Point3<f64>,
        target: Point3<f64>,
    ) -> Result<(), XpbdError> {
        check_point(&target, "attachment target")?;
        let new = Attachment {
            id,
            particle,
            from: particle_now,
            to: target,
        };
        match self.list.binary_search_by_key(&id, |a| a.id) {
            Ok(i) => self.list[i] = new,
            Err(i) => self.list.insert(i, new),
        }
        Ok(())
    }

    /// Moves attachment `id`'s target to `target` (reached at the end of the next step).
    pub fn move_to(&mut self, id: AttachmentId, target: Point3<f64>) -> Result<(), XpbdError> {
        check_point(&target, "attachment target")?;
        let i = self
            .list
            .binary_search_by_key(&id, |a| a.id)
            .map_err(|_| XpbdError::UnknownAttachment(id.0))?;
        self.list[i].to = target;
        Ok(())
    }

    /// Removes attachment `id`; returns whether it existed.
    pub fn detach(&mut self, id: AttachmentId) -> bool {
        match self.list.binary_search_by_key(&id, |a| a.id) {
            Ok(i) => {
                self.list.remove(i);
                true
            }
            Err(_) => false,
        }
    }

    /// The particle and current target of attachment `id`.
    pub fn get(&self, id: AttachmentId) -> Option<(usize, Point3<f64>)> {
        self.list
            .binary_search_by_key(&id, |a| a.id)
            .ok()
            .map(|i| (self.list[i].particle, self.list[i].to))
    }

    /// Called after a step: the next step starts from where this one's targets ended.
    pub fn end_step(&mut self) {
        for a in &mut self.list {
            a.from = a.to;
        }
    }
}

pub(crate) fn check_point(p: &Point3<f64>, what: &'static str) -> Result<(), XpbdError> {
    if p.coords.iter().all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(XpbdError::NonFinite(what))
    }
}
