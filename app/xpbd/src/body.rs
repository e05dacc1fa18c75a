//! The particle-body methods the rope and the tissue share: anchors, grasp attachments and
//! the nearest particle. Both keep their particles in a field `p` (`solver::Particles`); a
//! macro writes the delegating methods once (a trait would expose the crate-private
//! `Particles` in a public interface).

/// Writes the shared particle-body methods into an `impl` block of a type with a field
/// `p: Particles`.
macro_rules! particle_body_methods {
    () => {
        /// Pins `particle` to the kinematic point `world` (it moves there over the next step,
        /// then follows later calls), or frees it with `None`.
        pub fn set_anchor(
            &mut self,
            particle: usize,
            world: Option<Point3<f64>>,
        ) -> Result<(), XpbdError> {
            self.p.set_anchor(particle, world)
        }

        /// Grasps `particle`: a stiff attachment pulls it to `world_target`, reached by the
        /// end of the next step. Replaces an attachment with the same id.
        pub fn attach(
            &mut self,
            id: AttachmentId,
            particle: usize,
            world_target: Point3<f64>,
        ) -> Result<(), XpbdError> {
            self.p.check_index(particle)?;
            let now = self.p.x[particle];
            self.p.attachments.attach(id, particle, now, world_target)
        }

        /// Moves attachment `id`'s target; the particle follows over the next step.
        pub fn move_attachment(
            &mut self,
            id: AttachmentId,
            world_target: Point3<f64>,
        ) -> Result<(), XpbdError> {
            self.p.attachments.move_to(id, world_target)
        }

        /// Releases attachment `id`; returns whether there was one.
        pub fn detach(&mut self, id: AttachmentId) -> bool {
            self.p.attachments.detach(id)
        }

        /// The particle and target of attachment `id`.
        pub fn attachment(&self, id: AttachmentId) -> Option<(usize, Point3<f64>)> {
            self.p.attachments.get(id)
        }

        /// The particle nearest `p` and its distance, m.
        pub fn nearest_particle(&self, p: Point3<f64>) -> (usize, f64) {
            self.p.nearest(&p)
        }
    };
}
