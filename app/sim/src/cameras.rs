//! The simulator's four cameras: a stereo endoscope at the ECM tip and a wrist camera on each
//! PSM's shaft. Poses for rendering come from the TRUE robot; the extrinsics handed to the
//! console (`endoscope_from_camera`) come from the REPORTED kinematics, which is all a real
//! console could compute.

use nalgebra::{Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use srt_core::camera::{CameraId, PerCamera, PinholeIntrinsics};
use srt_core::frames::{ArmId, Pose};

use crate::robot::SimRobot;

/// Resolutions, fields of view and the wrist camera mount.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraRigConfig {
    /// Endoscope image size (width, height), pixels. The paper's: 1280×1024.
    pub endoscope_px: (u32, u32),
    /// Wrist camera image size (width, height), pixels. The paper's: 640×480.
    pub wrist_px: (u32, u32),
    /// Endoscope horizontal field of view, degrees.
    pub endoscope_hfov_deg: f64,
    /// Wrist camera horizontal field of view, degrees.
    pub wrist_hfov_deg: f64,
    /// How far behind the wrist, along the shaft, the wrist camera sits, metres.
    pub wrist_mount_back_m: f64,
    /// How far from the shaft axis the wrist camera sits, metres.
    pub wrist_mount_radial_m: f64,
    /// Where the wrist camera looks: this far ahead of the wrist along the shaft, metres.
    pub wrist_look_ahead_m: f64,
}

impl Default for CameraRigConfig {
    fn default() -> Self {
        CameraRigConfig {
            endoscope_px: (1280, 1024),
            wrist_px: (640, 480),
            endoscope_hfov_deg: 65.0,
            wrist_hfov_deg: 60.0,
            wrist_mount_back_m: 0.035,
            wrist_mount_radial_m: 0.020,
            wrist_look_ahead_m: 0.020,
        }
    }
}

impl CameraRigConfig {
    /// Every camera at one square resolution (e.g. the policies' 224×224).
    pub fn all_at(width_px: u32, height_px: u32) -> CameraRigConfig {
        CameraRigConfig {
            endoscope_px: (width_px, height_px),
            wrist_px: (width_px, height_px),
            ..CameraRigConfig::default()
        }
    }

    /// Checks sizes and angles, naming the first bad field.
    pub fn validate(&self) -> Result<(), String> {
        for (name, (w, h)) in [
            ("endoscope_px", self.endoscope_px),
            ("wrist_px", self.wrist_px),
        ] {
            if w == 0 || h == 0 || w > 8192 || h > 8192 {
                return Err(format!(
                    "{name} must be between 1 and 8192 pixels per side, got {w}×{h}"
                ));
            }
        }
        for (name, fov) in [
            ("endoscope_hfov_deg", self.endoscope_hfov_deg),
            ("wrist_hfov_deg", self.wrist_hfov_deg),
        ] {
            if !(fov > 1.0 && fov < 170.0) {
                return Err(format!("{name} must be in (1, 170) degrees, got {fov}"));
            }
        }
        for (name, v) in [
            ("wrist_mount_back_m", self.wrist_mount_back_m),
            ("wrist_mount_radial_m", self.wrist_mount_radial_m),
            ("wrist_look_ahead_m", self.wrist_look_ahead_m),
        ] {
            if !(0.0..0.5).contains(&v) {
                return Err(format!("{name} must be in [0, 0.5) m, got {v}"));
            }
        }
        Ok(())
    }

    /// Intrinsics of one camera: square pixels, principal point at the image centre (pixel
    /// centres at integer coordinates, as OpenCV has them).
    pub fn intrinsics(&self, camera: CameraId) -> PinholeIntrinsics {
        let ((w, h), hfov_deg) = match camera {
            CameraId::EndoscopeLeft | CameraId::EndoscopeRight => {
                (self.endoscope_px, self.endoscope_hfov_deg)
            }
            CameraId::WristPsm1 | CameraId::WristPsm2 => (self.wrist_px, self.wrist_hfov_deg),
        };
        let f = 0.5 * f64::from(w) / (0.5 * hfov_deg.to_radians()).tan();
        PinholeIntrinsics {
            fx_px: f,
            fy_px: f,
            cx_px: 0.5 * f64::from(w) - 0.5,
            cy_px: 0.5 * f64::from(h) - 0.5,
            width_px: w,
            height_px: h,
        }
    }

    /// The wrist camera in its shaft frame: behind the wrist and off the axis, looking at a
    /// point just ahead of the wrist, its image "up" pointing away from the shaft.
    pub fn shaft_from_wrist_camera(&self) -> Pose {
        let eye = Point3::new(self.wrist_mount_radial_m, 0.0, -self.wrist_mount_back_m);
        let target = Point3::new(0.0, 0.0, self.wrist_look_ahead_m);
        let forward = (target - eye).normalize();
        // OpenCV: y points down the image; "down" is toward the shaft axis (−x here).
        let down_hint = -Vector3::x();
        let right = down_hint.cross(&forward).normalize();
        let down = forward.cross(&right);
        let rotation = Rotation3::from_basis_unchecked(&[right, down, forward]);
        Pose::from_parts(
            Translation3::from(eye.coords),
            UnitQuaternion::from_rotation_matrix(&rotation),
        )
    }
}

/// One camera's pose and intrinsics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraView {
    /// Which camera.
    pub camera: CameraId,
    /// TRUE pose in the world (what rendering uses).
    pub world_from_camera: Pose,
    /// Pose in the left endoscope frame, from the REPORTED kinematics (what the console
    /// uses to project overlays).
    pub endoscope_from_camera: Pose,
    /// Intrinsics at the configured resolution.
    pub intrinsics: PinholeIntrinsics,
}

/// All four cameras of `robot`.
pub fn camera_views(robot: &SimRobot, rig: &CameraRigConfig) -> PerCamera<CameraView> {
    let world_from_left = robot.true_world_from_camera();
    let left_from_right = robot.model().left_from_right_camera();
    let shaft_from_camera = rig.shaft_from_wrist_camera();
    PerCamera::from_fn(|camera| {
        let (world_from_camera, endoscope_from_camera) = match camera {
            CameraId::EndoscopeLeft => (world_from_left, Pose::identity()),
            CameraId::EndoscopeRight => (world_from_left * left_from_right, left_from_right),
            CameraId::WristPsm1 | CameraId::WristPsm2 => {
                let arm = if camera == CameraId::WristPsm1 {
                    ArmId::Psm1
                } else {
                    ArmId::Psm2
                };
                (
                    robot.true_world_from_shaft(arm) * shaft_from_camera,
                    robot.measured_camera_from_shaft(arm) * shaft_from_camera,
                )
            }
        };
        CameraView {
            camera,
            world_from_camera,
            endoscope_from_camera,
            intrinsics: rig.intrinsics(camera),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dvrk_data::DvrkData;
    use crate::error_model::ErrorPreset;
    use crate::model::RobotModel;
    use crate::robot::RobotConfig;

    fn robot(preset: ErrorPreset) -> SimRobot {
        let model = RobotModel::from_data(&DvrkData::load_default().unwrap());
        let mut r = SimRobot::new(model, RobotConfig::with_preset(preset, 5)).unwrap();
        r.enable_and_home();
        r
    }

    fn project(view: &CameraView, world: Point3<f64>) -> Option<nalgebra::Point2<f64>> {
        view.intrinsics
            .project(&(view.world_from_camera.inverse() * world))
    }

    #[test]
    fn both_tools_are_in_both_endoscope_images_and_each_in_its_wrist_image() {
        let r = robot(ErrorPreset::Realistic);
        let rig = CameraRigConfig::default();
        let views = camera_views(&r, &rig);
        for arm in ArmId::ALL {
            // A point 5 mm along the jaws from the hinge.
            let jaw = r.true_world_from_tool(arm) * Point3::new(0.0, 0.0, 0.005);
            for view in [CameraId::EndoscopeLeft, CameraId::EndoscopeRight].map(|c| &views[c]) {
                let px = project(view, jaw).unwrap();
                let (w, h) = rig.endoscope_px;
                assert!(
                    px.x > 0.0 && px.x < f64::from(w) && px.y > 0.0 && px.y < f64::from(h),
                    "{arm} at {px} in {:?}",
                    view.camera
                );
            }
            let wrist = &views[match arm {
                ArmId::Psm1 => CameraId::WristPsm1,
                ArmId::Psm2 => CameraId::WristPsm2,
            }];
            let px = project(wrist, jaw).unwrap();
            let (w, h) = rig.wrist_px;
            // Near the middle of its own wrist image.
            assert!(
                (px.x - f64::from(w) / 2.0).abs() < f64::from(w) / 4.0,
                "{px}"
            );
            assert!(
                (px.y - f64::from(h) / 2.0).abs() < f64::from(h) / 3.0,
                "{px}"
            );
        }
        // PSM1 on the right of the left image, PSM2 on the left.
        let p1 = project(
            &views[CameraId::EndoscopeLeft],
            r.true_world_from_tool(ArmId::Psm1) * Point3::origin(),
        )
        .unwrap();
        let p2 = project(
            &views[CameraId::EndoscopeLeft],
            r.true_world_from_tool(ArmId::Psm2) * Point3::origin(),
        )
        .unwrap();
        assert!(p1.x > p2.x);
    }

    #[test]
    fn stereo_disparity_is_positive_and_matches_the_baseline() {
        let r = robot(ErrorPreset::Ideal);
        let views = camera_views(&r, &CameraRigConfig::default());
        let p = r.true_world_from_tool(ArmId::Psm1) * Point3::origin();
        let depth = (views[CameraId::EndoscopeLeft].world_from_camera.inverse() * p).z;
        let left = project(&views[CameraId::EndoscopeLeft], p).unwrap();
        let right = project(&views[CameraId::EndoscopeRight], p).unwrap();
        let expected = views[CameraId::EndoscopeLeft].intrinsics.fx_px * 0.005 / depth;
        assert!(
            (left.x - right.x - expected).abs() < 1e-6,
            "{} vs {expected}",
            left.x - right.x
        );
        assert!((left.y - right.y).abs() < 1e-9);
    }

    #[test]
    fn reported_extrinsics_of_the_wrist_cameras_are_off_by_the_kinematic_error_only() {
        let ideal = robot(ErrorPreset::Ideal);
        let views = camera_views(&ideal, &CameraRigConfig::default());
        for view in views.values() {
            let truth = ideal.true_world_from_camera().inverse() * view.world_from_camera;
            assert!(
                (truth.translation.vector - view.endoscope_from_camera.translation.vector).norm()
                    < 1e-9
            );
        }
        let real = robot(ErrorPreset::Realistic);
        let views = camera_views(&real, &CameraRigConfig::default());
        let truth =
            real.true_world_from_camera().inverse() * views[CameraId::WristPsm1].world_from_camera;
        let error = (truth.translation.vector
            - views[CameraId::WristPsm1]
                .endoscope_from_camera
                .translation
                .vector)
            .norm();
        assert!(error > 1e-4 && error < 0.05, "{error}");
    }

    #[test]
    fn bad_rigs_name_the_field() {
        let rig = CameraRigConfig {
            wrist_px: (0, 480),
            ..CameraRigConfig::default()
        };
        assert!(rig.validate().unwrap_err().starts_with("wrist_px"));
        let rig = CameraRigConfig {
            endoscope_hfov_deg: f64::NAN,
            ..CameraRigConfig::default()
        };
        assert!(
            rig.validate()
                .unwrap_err()
                .starts_with("endoscope_hfov_deg")
        );
    }
}
