//! The project's one PNG reader and writer: 8-bit RGB or RGBA images, as camera frames,
//! rendered images and snapshots are. Every error names the file.

use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};

use crate::camera::PixelFormat;

/// Reading or writing a PNG file failed.
#[derive(Debug, thiserror::Error)]
pub enum PngError {
    /// The file could not be opened or created.
    #[error("{}: {source}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The pixels do not fill the stated size.
    #[error(
        "{}: {len} bytes of pixels for {width_px}×{height_px} {format:?} (expected {expected})",
        file.display()
    )]
    Size {
        /// The file.
        file: PathBuf,
        /// Image width, pixels.
        width_px: u32,
        /// Image height, pixels.
        height_px: u32,
        /// The pixel layout.
        format: PixelFormat,
        /// Bytes given.
        len: usize,
        /// Bytes the size needs.
        expected: usize,
    },
    /// The PNG encoder or decoder failed (a corrupt or truncated file, say).
    #[error("{}: {message}", file.display())]
    Codec {
        /// The file.
        file: PathBuf,
        /// The codec's message.
        message: String,
    },
    /// The file is a PNG, but not 8-bit RGB or RGBA.
    #[error("{}: {found} is not 8-bit RGB or RGBA", file.display())]
    Unsupported {
        /// The file.
        file: PathBuf,
        /// Its colour type and bit depth.
        found: String,
    },
}

/// A decoded 8-bit image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PngImage {
    /// Width, pixels.
    pub width_px: u32,
    /// Height, pixels.
    pub height_px: u32,
    /// RGB or RGBA.
    pub format: PixelFormat,
    /// Row-major pixels, no padding.
    pub pixels: Vec<u8>,
}

/// Writes `pixels` (row-major, no padding, in `format`) to `path`.
pub fn write(
    path: &Path,
    width_px: u32,
    height_px: u32,
    format: PixelFormat,
    pixels: &[u8],
) -> Result<(), PngError> {
    let expected = width_px as usize * height_px as usize * format.bytes_per_pixel();
    if pixels.len() != expected {
        return Err(PngError::Size {
            file: path.to_path_buf(),
            width_px,
            height_px,
            format,
            len: pixels.len(),
            expected,
        });
    }
    let file = File::create(path).map_err(|source| PngError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    let mut encoder = png::Encoder::new(BufWriter::new(file), width_px, height_px);
    encoder.set_color(match format {
        PixelFormat::Rgb8 => png::ColorType::Rgb,
        PixelFormat::Rgba8 => png::ColorType::Rgba,
    });
    encoder.set_depth(png::BitDepth::Eight);
    let codec = |e: png::EncodingError| PngError::Codec {
        file: path.to_path_buf(),
        message: e.to_string(),
    };
    let mut writer = encoder.write_header().map_err(codec)?;
    writer.write_image_data(pixels).map_err(codec)?;
    writer.finish().map_err(codec)
}

/// Reads an 8-bit RGB or RGBA PNG.
pub fn read(path: &Path) -> Result<PngImage, PngError> {
    let file = File::open(path).map_err(|source| PngError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    let codec = |e: png::DecodingError| PngError::Codec {
        file: path.to_path_buf(),
        message: e.to_string(),
    };
    let mut reader = png::Decoder::new(BufReader::new(file))
        .read_info()
        .map_err(codec)?;
    let size = reader.output_buffer_size().ok_or_else(|| PngError::Codec {
        file: path.to_path_buf(),
        message: "image too large to decode".into(),
    })?;
    let mut pixels = vec![0; size];
    let info = reader.next_frame(&mut pixels).map_err(codec)?;
    pixels.truncate(info.buffer_size());
    let format = match (info.color_type, info.bit_depth) {
        (png::ColorType::Rgb, png::BitDepth::Eight) => PixelFormat::Rgb8,
        (png::ColorType::Rgba, png::BitDepth::Eight) => PixelFormat::Rgba8,
        (color, depth) => {
            return Err(PngError::Unsupported {
                file: path.to_path_buf(),
                found: format!("{color:?} at {depth:?}"),
            });
        }
    };
    Ok(PngImage {
        width_px: info.width,
        height_px: info.height,
        format,
        pixels,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    #[test]
    fn rgb_and_rgba_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        for format in [PixelFormat::Rgb8, PixelFormat::Rgba8] {
            let n = 3 * 2 * format.bytes_per_pixel();
            let pixels: Vec<u8> = (0..n).map(|i| (i * 37 % 251) as u8).collect();
            let path = dir.path().join(format!("{format:?}.png"));
            write(&path, 3, 2, format, &pixels).unwrap();
            let image = read(&path).unwrap();
            assert_eq!(
                image,
                PngImage {
                    width_px: 3,
                    height_px: 2,
                    format,
                    pixels
                }
            );
        }
    }

    #[test]
    fn errors_name_the_file_and_what_is_wrong() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("short.png");
        let e = write(&path, 4, 4, PixelFormat::Rgb8, &[0; 10]).unwrap_err();
        assert!(matches!(e, PngError::Size { expected: 48, .. }), "{e}");
        assert!(e.to_string().contains("short.png"), "{e}");

        let bogus = dir.path().join("bogus.png");
        std::fs::write(&bogus, b"not a png").unwrap();
        let e = read(&bogus).unwrap_err();
        assert!(matches!(e, PngError::Codec { .. }), "{e}");
        assert!(e.to_string().contains("bogus.png"), "{e}");

        let e = read(&dir.path().join("missing.png")).unwrap_err();
        assert!(matches!(e, PngError::Io { .. }), "{e}");
    }
}
