//! The whole dVRK's geometry: set-up joints, ECM with its stereo endoscope, two PSMs.
//!
//! The same model serves both truths: fed TRUE joint values it says where things are; fed
//! REPORTED joint values it says what the robot believes (`measured_cp`).

use nalgebra::{Translation3, UnitQuaternion, Vector3};
use srt_core::frames::{ArmId, Bimanual, Pose};

use crate::dvrk_data::{DvrkData, SujArmData};
use crate::kinematics::{DhChain, PsmKinematics};

/// One arm's set-up joints: `world_from_rcm(q) = world_from_suj_base · DH(q) · suj_tip_from_rcm`.
#[derive(Debug, Clone)]
pub struct SujChain {
    /// Base of the set-up joints in the world.
    pub world_from_suj_base: Pose,
    /// The six set-up joints (the first is the prismatic column).
    pub chain: DhChain,
    /// Set-up joints' tip to the arm's remote centre of motion.
    pub suj_tip_from_rcm: Pose,
    /// The reference configuration (`simulated_position` in the dVRK's file).
    pub reference_q: [f64; 6],
}

impl SujChain {
    fn from_data(data: &SujArmData) -> SujChain {
        let mut reference_q = [0.0; 6];
        for (dst, src) in reference_q.iter_mut().zip(&data.simulated_position) {
            *dst = *src;
        }
        SujChain {
            world_from_suj_base: data.world_from_suj_base,
            chain: data.chain.clone(),
            suj_tip_from_rcm: data.suj_tip_from_rcm,
            reference_q,
        }
    }

    /// Where the arm's remote centre of motion is, for set-up joint values `q`.
    pub fn world_from_rcm(&self, q: &[f64; 6]) -> Pose {
        self.world_from_suj_base * self.chain.forward(q) * self.suj_tip_from_rcm
    }
}

/// Default stereo baseline of the simulated endoscope, metres (the Classic scope's is ~5 mm).
pub const DEFAULT_STEREO_BASELINE_M: f64 = 0.005;

/// The dVRK's geometry.
#[derive(Debug, Clone)]
pub struct RobotModel {
    /// PSM + large needle driver (both PSMs).
    pub psm: PsmKinematics,
    /// Jaw range of the tool, radians.
    pub jaw_limits_rad: (f64, f64),
    /// The ECM's four joints.
    pub ecm: DhChain,
    /// ECM tip to the endoscope frame of the dVRK (straight scope).
    pub ecm_tip_from_scope: Pose,
    /// The ECM's set-up joints.
    pub suj_ecm: SujChain,
    /// The PSMs' set-up joints.
    pub suj_psm: Bimanual<SujChain>,
    /// Distance between the left and right camera centres, metres.
    pub stereo_baseline_m: f64,
}

impl RobotModel {
    /// The model from the dVRK's files.
    pub fn from_data(data: &DvrkData) -> RobotModel {
        RobotModel {
            psm: PsmKinematics {
                chain: data.psm.chain.clone(),
                wrist_from_tooltip: data.psm.wrist_from_tooltip,
            },
            jaw_limits_rad: data.psm.jaw_limits_rad,
            ecm: data.ecm.chain.clone(),
            ecm_tip_from_scope: data.ecm.tip_from_scope,
            suj_ecm: SujChain::from_data(&data.suj_ecm),
            suj_psm: Bimanual::new(
                SujChain::from_data(&data.suj_psm[0]),
                SujChain::from_data(&data.suj_psm[1]),
            ),
            stereo_baseline_m: DEFAULT_STEREO_BASELINE_M,
        }
    }

    /// The dVRK endoscope frame (`ECM/measured_cp`'s frame) in the world.
    pub fn world_from_scope(&self, q_suj_ecm: &[f64; 6], q_ecm: &[f64; 4]) -> Pose {
        self.suj_ecm.world_from_rcm(q_suj_ecm) * self.ecm.forward(q_ecm) * self.ecm_tip_from_scope
    }

    /// The LEFT camera's optical frame (OpenCV: x right, y down, z forward) in the world.
    ///
    /// The dVRK's endoscope frame has its y axis pointing up the image (and x to the left),
    /// so the optical frame is that frame turned by π about its z axis; PSM1 then appears on
    /// the right of the image, as on the surgeon's console. The left camera sits half a
    /// baseline to the left of the scope's axis. This frame is the action frame `c`.
    pub fn world_from_left_camera(&self, q_suj_ecm: &[f64; 6], q_ecm: &[f64; 4]) -> Pose {
        self.world_from_scope(q_suj_ecm, q_ecm)
            * scope_from_optical()
            * Pose::translation(-0.5 * self.stereo_baseline_m, 0.0, 0.0)
    }

    /// The right camera in the left camera's frame (`endoscope_from_camera` of the right image).
    pub fn left_from_right_camera(&self) -> Pose {
        Pose::translation(self.stereo_baseline_m, 0.0, 0.0)
    }

    /// The tool frame of `arm` in the world.
    pub fn world_from_tool(&self, arm: ArmId, q_suj: &[f64; 6], q_psm: &[f64; 6]) -> Pose {
        self.suj_psm.get(arm).world_from_rcm(q_suj) * self.psm.forward(q_psm)
    }
}

/// The dVRK endoscope frame to the OpenCV optical frame: π about z.
pub fn scope_from_optical() -> Pose {
    Pose::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    fn model() -> RobotModel {
        RobotModel::from_data(&DvrkData::load_default().unwrap())
    }

    #[test]
    fn the_reference_set_up_looks_down_at_both_tools_with_psm1_on_the_right() {
        let m = model();
        let q_ecm = [0.0, 0.0, 0.06, 0.0];
        let world_from_camera = m.world_from_left_camera(&m.suj_ecm.reference_q, &q_ecm);
        let camera_from_world = world_from_camera.inverse();
        // World up appears toward the top of the image (negative optical y).
        let up = camera_from_world.rotation * Vector3::z();
        assert!(up.y < -0.5, "world up in the camera: {up}");
        let q_psm = [0.0, 0.0, 0.16, 0.0, 0.0, 0.0];
        for arm in ArmId::ALL {
            let tool = m.world_from_tool(arm, &m.suj_psm.get(arm).reference_q, &q_psm);
            let in_camera = camera_from_world * Point3::from(tool.translation.vector);
            assert!(in_camera.z > 0.05, "{arm} is {} m in front", in_camera.z);
            match arm {
                ArmId::Psm1 => assert!(in_camera.x > 0.0, "PSM1 at x = {}", in_camera.x),
                ArmId::Psm2 => assert!(in_camera.x < 0.0, "PSM2 at x = {}", in_camera.x),
            }
        }
    }

    #[test]
    fn the_stereo_pair_is_a_baseline_apart_along_optical_x() {
        let m = model();
        let q_ecm = [0.1, -0.1, 0.05, 0.2];
        let left = m.world_from_left_camera(&m.suj_ecm.reference_q, &q_ecm);
        let right = left * m.left_from_right_camera();
        let scope = m.world_from_scope(&m.suj_ecm.reference_q, &q_ecm);
        let mid = (left.translation.vector + right.translation.vector) * 0.5;
        assert!((mid - scope.translation.vector).norm() < 1e-12);
        assert!(
            ((right.translation.vector - left.translation.vector).norm() - 0.005).abs() < 1e-12
        );
    }
}
