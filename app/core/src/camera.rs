//! Cameras: the four feeds a policy sees, with capture timestamps and, where known, the
//! geometry needed to project predicted chunks onto them.

use std::sync::Arc;

use nalgebra::{Point2, Point3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::frames::Pose;
use crate::time::Timestamp;

/// One value per camera, indexed by [`CameraId`] and iterated in [`CameraId::ALL`] order:
/// what an array of four indexed by hand would be, without the indices.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct PerCamera<T>([T; CameraId::ALL.len()]);

impl<T> PerCamera<T> {
    /// Each camera's value from `f`, called in [`CameraId::ALL`] order.
    pub fn from_fn(mut f: impl FnMut(CameraId) -> T) -> PerCamera<T> {
        PerCamera(CameraId::ALL.map(&mut f))
    }

    /// The values as an array in [`CameraId::ALL`] order.
    pub const fn from_array(values: [T; CameraId::ALL.len()]) -> PerCamera<T> {
        PerCamera(values)
    }

    /// Every camera with its value, in [`CameraId::ALL`] order.
    pub fn iter(&self) -> impl Iterator<Item = (CameraId, &T)> {
        CameraId::ALL.into_iter().zip(&self.0)
    }

    /// Every camera with its value, mutably, in [`CameraId::ALL`] order.
    pub fn iter_mut(&mut self) -> impl Iterator<Item = (CameraId, &mut T)> {
        CameraId::ALL.into_iter().zip(&mut self.0)
    }

    /// The values alone, in [`CameraId::ALL`] order.
    pub fn values(&self) -> impl Iterator<Item = &T> {
        self.0.iter()
    }

    /// The values as a slice in [`CameraId::ALL`] order (for APIs taking any set of cameras).
    pub fn as_slice(&self) -> &[T] {
        &self.0
    }

    /// Each value mapped through `f`, which also gets the camera.
    pub fn map<U>(self, mut f: impl FnMut(CameraId, T) -> U) -> PerCamera<U> {
        // `map` visits the values in order, so the i-th is `CameraId::ALL[i]`.
        let mut i = 0;
        PerCamera(self.0.map(|value| {
            let camera = CameraId::ALL[i];
            i += 1;
            f(camera, value)
        }))
    }
}

impl<T> std::ops::Index<CameraId> for PerCamera<T> {
    type Output = T;

    fn index(&self, camera: CameraId) -> &T {
        &self.0[camera.index()]
    }
}

impl<T> std::ops::IndexMut<CameraId> for PerCamera<T> {
    fn index_mut(&mut self, camera: CameraId) -> &mut T {
        &mut self.0[camera.index()]
    }
}

impl<T> IntoIterator for PerCamera<T> {
    type Item = (CameraId, T);
    type IntoIter = std::iter::Zip<
        std::array::IntoIter<CameraId, { CameraId::ALL.len() }>,
        std::array::IntoIter<T, { CameraId::ALL.len() }>,
    >;

    fn into_iter(self) -> Self::IntoIter {
        CameraId::ALL.into_iter().zip(self.0)
    }
}

/// The paper's four cameras.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraId {
    /// Left image of the stereo endoscope (the action frame `c` is this camera's frame).
    EndoscopeLeft,
    /// Right image of the stereo endoscope.
    EndoscopeRight,
    /// Wrist camera on PSM1's tool shaft.
    WristPsm1,
    /// Wrist camera on PSM2's tool shaft.
    WristPsm2,
}

impl CameraId {
    /// All four, in the order the paper's policies take them.
    pub const ALL: [CameraId; 4] = [
        CameraId::EndoscopeLeft,
        CameraId::EndoscopeRight,
        CameraId::WristPsm1,
        CameraId::WristPsm2,
    ];

    /// This camera's position in [`CameraId::ALL`].
    pub const fn index(self) -> usize {
        match self {
            CameraId::EndoscopeLeft => 0,
            CameraId::EndoscopeRight => 1,
            CameraId::WristPsm1 => 2,
            CameraId::WristPsm2 => 3,
        }
    }

    /// The LeRobot dataset feature name (`observation.images.endoscope.left`, …).
    pub const fn feature_name(self) -> &'static str {
        match self {
            CameraId::EndoscopeLeft => "observation.images.endoscope.left",
            CameraId::EndoscopeRight => "observation.images.endoscope.right",
            CameraId::WristPsm1 => "observation.images.wrist.psm1",
            CameraId::WristPsm2 => "observation.images.wrist.psm2",
        }
    }

    /// The camera with this dataset feature name.
    pub fn from_feature_name(name: &str) -> Option<CameraId> {
        Self::ALL.into_iter().find(|c| c.feature_name() == name)
    }

    /// A human-readable label.
    pub const fn label(self) -> &'static str {
        match self {
            CameraId::EndoscopeLeft => "Endoscope left",
            CameraId::EndoscopeRight => "Endoscope right",
            CameraId::WristPsm1 => "Wrist PSM1",
            CameraId::WristPsm2 => "Wrist PSM2",
        }
    }

    /// A short name for narrow places, still telling the four apart.
    pub const fn short_label(self) -> &'static str {
        match self {
            CameraId::EndoscopeLeft => "Endo L",
            CameraId::EndoscopeRight => "Endo R",
            CameraId::WristPsm1 => "Wrist 1",
            CameraId::WristPsm2 => "Wrist 2",
        }
    }
}

/// Pinhole intrinsics in pixels (OpenCV convention: x right, y down, z forward).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PinholeIntrinsics {
    /// Focal length along x, pixels.
    pub fx_px: f64,
    /// Focal length along y, pixels.
    pub fy_px: f64,
    /// Principal point x, pixels.
    pub cx_px: f64,
    /// Principal point y, pixels.
    pub cy_px: f64,
    /// Image width the intrinsics refer to, pixels.
    pub width_px: u32,
    /// Image height the intrinsics refer to, pixels.
    pub height_px: u32,
}

impl PinholeIntrinsics {
    /// Projects a point given in this camera's frame to pixel coordinates, or `None` if it
    /// is behind the camera (or too close to the image plane to project stably).
    pub fn project(&self, point_in_camera: &Point3<f64>) -> Option<Point2<f64>> {
        if !(point_in_camera.z > 1e-6) {
            return None;
        }
        Some(Point2::new(
            self.fx_px * point_in_camera.x / point_in_camera.z + self.cx_px,
            self.fy_px * point_in_camera.y / point_in_camera.z + self.cy_px,
        ))
    }

    /// These intrinsics for the same camera resized to `width_px × height_px`.
    pub fn scaled_to(&self, width_px: u32, height_px: u32) -> PinholeIntrinsics {
        let sx = f64::from(width_px) / f64::from(self.width_px.max(1));
        let sy = f64::from(height_px) / f64::from(self.height_px.max(1));
        PinholeIntrinsics {
            fx_px: self.fx_px * sx,
            fy_px: self.fy_px * sy,
            cx_px: self.cx_px * sx,
            cy_px: self.cy_px * sy,
            width_px,
            height_px,
        }
    }
}

/// Pixel layout of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PixelFormat {
    /// 8-bit RGB, row-major, no padding.
    Rgb8,
    /// 8-bit RGBA, row-major, no padding.
    Rgba8,
}

impl PixelFormat {
    /// Bytes per pixel.
    pub const fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Rgb8 => 3,
            PixelFormat::Rgba8 => 4,
        }
    }
}

/// One captured image.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFrame {
    /// Which camera.
    pub camera: CameraId,
    /// Capture time on the console's clock (the observation time of any chunk computed
    /// from it).
    pub captured_at: Timestamp,
    /// Frame counter of this camera, increasing by one per frame (gaps mean drops).
    pub sequence: u64,
    /// Width, pixels.
    pub width_px: u32,
    /// Height, pixels.
    pub height_px: u32,
    /// Pixel layout of `pixels`.
    pub format: PixelFormat,
    /// Pixel data, shared so that the GUI, the recorder and inference read one copy.
    pub pixels: Arc<[u8]>,
    /// Intrinsics, where known.
    pub intrinsics: Option<PinholeIntrinsics>,
    /// This camera's pose in the action frame (the left endoscope camera) at capture time,
    /// where known. For the left endoscope it is the identity.
    pub endoscope_from_camera: Option<Pose>,
}

/// Why a camera frame could not be had or trusted.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CameraError {
    /// The camera stopped delivering or was unplugged.
    #[error("camera {camera:?} stopped: {reason}")]
    Stopped {
        /// Which camera.
        camera: CameraId,
        /// What was observed.
        reason: String,
    },
    /// A frame whose pixel buffer does not match its stated size and format.
    #[error(
        "camera {camera:?} frame {sequence} has {actual} bytes, expected {expected} for {width_px}×{height_px} {format:?}"
    )]
    BadFrameSize {
        /// Which camera.
        camera: CameraId,
        /// The frame's sequence number.
        sequence: u64,
        /// Bytes present.
        actual: usize,
        /// Bytes expected.
        expected: usize,
        /// Stated width.
        width_px: u32,
        /// Stated height.
        height_px: u32,
        /// Stated format.
        format: PixelFormat,
    },
}

impl CameraFrame {
    /// Checks that the pixel buffer matches the stated size and format.
    pub fn validate(&self) -> Result<(), CameraError> {
        let expected =
            self.width_px as usize * self.height_px as usize * self.format.bytes_per_pixel();
        if self.pixels.len() == expected {
            Ok(())
        } else {
            Err(CameraError::BadFrameSize {
                camera: self.camera,
                sequence: self.sequence,
                actual: self.pixels.len(),
                expected,
                width_px: self.width_px,
                height_px: self.height_px,
                format: self.format,
            })
        }
    }
}

/// A source of frames for one camera. Implementations must not block: `latest` returns the
/// newest frame that has arrived, if any newer than the last call.
pub trait CameraSource: Send {
    /// Which camera this is.
    fn camera(&self) -> CameraId;

    /// The newest frame since the last call, `Ok(None)` if none arrived.
    fn latest(&mut self) -> Result<Option<CameraFrame>, CameraError>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_index_is_the_position_in_all() {
        for (i, camera) in CameraId::ALL.into_iter().enumerate() {
            assert_eq!(camera.index(), i, "{camera:?}");
        }
    }

    #[test]
    fn per_camera_indexes_iterates_and_maps_by_camera() {
        let mut names = PerCamera::from_fn(CameraId::label);
        assert_eq!(names[CameraId::WristPsm1], "Wrist PSM1");
        names[CameraId::EndoscopeRight] = "right";
        let seen: Vec<(CameraId, &str)> = names.iter().map(|(c, n)| (c, *n)).collect();
        assert_eq!(
            seen,
            [
                (CameraId::EndoscopeLeft, "Endoscope left"),
                (CameraId::EndoscopeRight, "right"),
                (CameraId::WristPsm1, "Wrist PSM1"),
                (CameraId::WristPsm2, "Wrist PSM2"),
            ]
        );
        let lengths = names.map(|camera, name| (camera, name.len()));
        for (camera, (inner, len)) in lengths {
            assert_eq!(camera, inner);
            assert_eq!(len, lengths[camera].1);
        }
        let mut counts = PerCamera::<u32>::default();
        for (_, n) in counts.iter_mut() {
            *n += 1;
        }
        counts[CameraId::WristPsm2] += 1;
        assert_eq!(counts, PerCamera::from_array([1, 1, 1, 2]));
        assert_eq!(counts.values().sum::<u32>(), 5);
        assert_eq!(counts.as_slice(), &[1, 1, 1, 2]);
    }

    #[test]
    fn projection_follows_the_pinhole_model() {
        let k = PinholeIntrinsics {
            fx_px: 1000.0,
            fy_px: 900.0,
            cx_px: 640.0,
            cy_px: 512.0,
            width_px: 1280,
            height_px: 1024,
        };
        let p = k.project(&Point3::new(0.01, -0.02, 0.1)).unwrap();
        assert!((p.x - 740.0).abs() < 1e-9 && (p.y - 332.0).abs() < 1e-9);
        assert!(k.project(&Point3::new(0.0, 0.0, -0.1)).is_none());
        assert!(k.project(&Point3::new(0.0, 0.0, f64::NAN)).is_none());
        let small = k.scaled_to(224, 224);
        let q = small.project(&Point3::new(0.01, -0.02, 0.1)).unwrap();
        assert!((q.x - 740.0 * 224.0 / 1280.0).abs() < 1e-9);
        assert!((q.y - 332.0 * 224.0 / 1024.0).abs() < 1e-9);
    }

    #[test]
    fn feature_names_round_trip_and_frames_validate() {
        for c in CameraId::ALL {
            assert_eq!(CameraId::from_feature_name(c.feature_name()), Some(c));
        }
        assert_eq!(CameraId::from_feature_name("observation.images.top"), None);
        let mut frame = CameraFrame {
            camera: CameraId::WristPsm2,
            captured_at: Timestamp::ZERO,
            sequence: 7,
            width_px: 4,
            height_px: 2,
            format: PixelFormat::Rgb8,
            pixels: vec![0u8; 24].into(),
            intrinsics: None,
            endoscope_from_camera: None,
        };
        assert!(frame.validate().is_ok());
        frame.pixels = vec![0u8; 23].into();
        let err = frame.validate().unwrap_err();
        assert!(err.to_string().contains("23 bytes, expected 24"), "{err}");
    }
}
