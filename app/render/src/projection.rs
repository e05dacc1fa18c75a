//! The projection from an OpenCV pinhole camera to wgpu clip space.

use nalgebra::Matrix4;
use srt_core::camera::PinholeIntrinsics;

/// wgpu clip space from the OpenCV camera frame (x right, y down, z forward, metres) for
/// `intrinsics`, with reversed depth (1 at `near_m`, 0 at `far_m`) for precision.
///
/// Pixel convention: as in OpenCV, `PinholeIntrinsics::project` gives (0, 0) at the centre
/// of the top-left pixel, so pixel (i, j) covers [i − 0.5, i + 0.5] × [j − 0.5, j + 0.5];
/// wgpu's framebuffer has pixel centres at +0.5, hence the half-pixel shift. wgpu's NDC has
/// y up while OpenCV images have y down, hence the sign on the y row.
pub fn clip_from_camera(intrinsics: &PinholeIntrinsics, near_m: f64, far_m: f64) -> Matrix4<f64> {
    let w = f64::from(intrinsics.width_px);
    let h = f64::from(intrinsics.height_px);
    // framebuffer x = u + 0.5 = (ndc_x + 1) · w / 2, with u = fx·x/z + cx.
    let (sx, ox) = (
        2.0 * intrinsics.fx_px / w,
        2.0 * (intrinsics.cx_px + 0.5) / w - 1.0,
    );
    // framebuffer y = v + 0.5 = (1 − ndc_y) · h / 2, with v = fy·y/z + cy.
    let (sy, oy) = (
        -2.0 * intrinsics.fy_px / h,
        1.0 - 2.0 * (intrinsics.cy_px + 0.5) / h,
    );
    // Reversed z: depth = near·(far/z − 1)/(far − near), so 1 at near and 0 at far.
    let a = -near_m / (far_m - near_m);
    let b = near_m * far_m / (far_m - near_m);
    #[rustfmt::skip]
    let m = Matrix4::new(
        sx,  0.0, ox,  0.0,
        0.0, sy,  oy,  0.0,
        0.0, 0.0, a,   b,
        0.0, 0.0, 1.0, 0.0,
    );
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector4};

    #[test]
    fn matches_pinhole_projection_in_framebuffer_pixels() {
        let k = PinholeIntrinsics {
            fx_px: 300.0,
            fy_px: 280.0,
            cx_px: 150.3,
            cy_px: 90.7,
            width_px: 320,
            height_px: 200,
        };
        let clip = clip_from_camera(&k, 0.005, 1.0);
        for p in [
            Point3::new(0.01, -0.02, 0.1),
            Point3::new(-0.03, 0.01, 0.2),
            Point3::new(0.0, 0.0, 0.05),
        ] {
            let c = clip * Vector4::new(p.x, p.y, p.z, 1.0);
            let ndc = c.xyz() / c.w;
            let fb_x = (ndc.x + 1.0) * 0.5 * 320.0;
            let fb_y = (1.0 - ndc.y) * 0.5 * 200.0;
            let uv = k.project(&p).unwrap();
            assert!((fb_x - 0.5 - uv.x).abs() < 1e-9 && (fb_y - 0.5 - uv.y).abs() < 1e-9);
            assert!(ndc.z > 0.0 && ndc.z < 1.0);
        }
        let depth = |z: f64| {
            let c = clip * Vector4::new(0.0, 0.0, z, 1.0);
            c.z / c.w
        };
        assert!((depth(0.005) - 1.0).abs() < 1e-12);
        assert!(depth(1.0).abs() < 1e-12);
        assert!(depth(0.1) > depth(0.2), "reversed z: nearer is larger");
    }
}

/// `world_from_camera` for an OpenCV camera at `eye_world` looking at `target_world`, with
/// image "up" (−y) as close to `up_world` as possible. `None` when the eye is at the target
/// or looks along `up_world`.
pub fn look_at(
    eye_world: &nalgebra::Point3<f64>,
    target_world: &nalgebra::Point3<f64>,
    up_world: &nalgebra::Vector3<f64>,
) -> Option<srt_core::frames::Pose> {
    let z = (target_world - eye_world).try_normalize(1e-12)?;
    let x = z.cross(up_world).try_normalize(1e-12)?;
    // OpenCV: y points down in the image, i.e. away from `up_world`.
    let y = z.cross(&x);
    let rotation = nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]);
    Some(nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::from(eye_world.coords),
        nalgebra::UnitQuaternion::from_rotation_matrix(&rotation),
    ))
}

#[cfg(test)]
mod look_at_tests {
    use super::*;
    use nalgebra::{Point3, Vector3};

    #[test]
    fn look_at_puts_the_target_ahead_and_up_at_the_top() {
        let eye = Point3::new(0.1, -0.2, 0.3);
        let target = Point3::new(0.0, 0.0, 0.0);
        let pose = look_at(&eye, &target, &Vector3::z()).unwrap();
        let in_camera = pose.inverse() * target;
        assert!(in_camera.x.abs() < 1e-12 && in_camera.y.abs() < 1e-12 && in_camera.z > 0.0);
        // A point above the target appears above the image centre (y < 0).
        let above = pose.inverse() * Point3::new(0.0, 0.0, 0.05);
        assert!(above.y < 0.0);
        assert!(look_at(&eye, &eye, &Vector3::z()).is_none());
    }
}
