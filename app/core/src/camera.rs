//! Cameras: the four feeds a policy sees, with capture timestamps and, where known, the
//! geometry needed to project predicted chunks onto them.

use std::sync::Arc;

use nalgebra::{Point2, Point3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::frames::Pose;
use crate::time::Timestamp;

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
