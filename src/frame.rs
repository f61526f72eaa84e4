//! A frame as it leaves the camera or a recording: raw bytes in the camera's own pixel format
//! (GREY, YUYV, MJPEG, RGB24), with its sequence number and capture time, and the decoding of
//! those bytes to the grey image that recipes work on.

use image::GrayImage;
use serde::{Deserialize, Serialize};

/// Pixel formats the daemon can capture, record and decode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum PixelFormat {
    /// 8-bit luminance, one byte per pixel.
    Grey,
    /// 4:2:2 packed Y0 U Y1 V; the grey image is the Y plane.
    Yuyv,
    /// Motion JPEG: one baseline JPEG per frame, often without Huffman tables.
    Mjpeg,
    /// 8-bit R G B, used for image files.
    Rgb24,
}

impl PixelFormat {
    /// The V4L2 four-character code.
    pub fn fourcc(self) -> [u8; 4] {
        match self {
            PixelFormat::Grey => *b"GREY",
            PixelFormat::Yuyv => *b"YUYV",
            PixelFormat::Mjpeg => *b"MJPG",
            PixelFormat::Rgb24 => *b"RGB3",
        }
    }

    pub fn from_fourcc(code: [u8; 4]) -> Option<PixelFormat> {
        match &code {
            b"GREY" => Some(PixelFormat::Grey),
            b"YUYV" => Some(PixelFormat::Yuyv),
            b"MJPG" | b"JPEG" => Some(PixelFormat::Mjpeg),
            b"RGB3" => Some(PixelFormat::Rgb24),
            _ => None,
        }
    }
}

/// One captured frame, still in the camera's pixel format.
#[derive(Debug, Clone)]
pub struct RawFrame {
    /// Sequence number given by the source, increasing by one per captured frame.
    pub seq: u64,
    /// Capture time in microseconds (CLOCK_MONOTONIC for live capture, as recorded for replay).
    pub timestamp_us: u64,
    pub format: PixelFormat,
    pub width: u32,
    pub height: u32,
    /// Exactly the bytes the driver filled (`bytesused`), never the whole mapped buffer.
    pub data: Vec<u8>,
}

/// Why a frame's bytes could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("{format:?} frame of {width}x{height} needs {expected} bytes, got {got}")]
    WrongSize {
        format: PixelFormat,
        width: u32,
        height: u32,
        expected: usize,
        got: usize,
    },
    #[error("MJPEG frame is corrupt: {0}")]
    BadJpeg(String),
    #[error("zero-size frame")]
    Empty,
}

impl RawFrame {
    /// Decodes the frame to a grey image.
    pub fn to_gray(&self) -> Result<GrayImage, FrameError> {
        let mut out = GrayImage::new(0, 0);
        self.to_gray_into(&mut out)?;
        Ok(out)
    }

    /// Decodes the frame into `out`, reusing its allocation when the size is unchanged.
    pub fn to_gray_into(&self, out: &mut GrayImage) -> Result<(), FrameError> {
        let (w, h) = (self.width as usize, self.height as usize);
        if w == 0 || h == 0 {
            return Err(FrameError::Empty);
        }
        let check = |expected: usize| {
            if self.data.len() < expected {
                Err(FrameError::WrongSize {
                    format: self.format,
                    width: self.width,
                    height: self.height,
                    expected,
                    got: self.data.len(),
                })
            } else {
                Ok(())
            }
        };
        match self.format {
            PixelFormat::Grey => {
                check(w * h)?;
                resize(out, self.width, self.height);
                out.as_mut().copy_from_slice(&self.data[..w * h]);
            }
            PixelFormat::Yuyv => {
                check(w * h * 2)?;
                resize(out, self.width, self.height);
                for (dst, src) in out.as_mut().iter_mut().zip(self.data.chunks_exact(2)) {
                    *dst = src[0];
                }
            }
            PixelFormat::Rgb24 => {
                check(w * h * 3)?;
                resize(out, self.width, self.height);
                for (dst, px) in out.as_mut().iter_mut().zip(self.data.chunks_exact(3)) {
                    *dst = rgb_to_luma(px[0], px[1], px[2]);
                }
            }
            PixelFormat::Mjpeg => {
                let img = image::load_from_memory_with_format(&self.data, image::ImageFormat::Jpeg)
                    .map_err(|e| FrameError::BadJpeg(e.to_string()))?
                    .into_luma8();
                *out = img;
            }
        }
        Ok(())
    }
}

/// ITU-R BT.601 luma, the weights cameras and OpenCV use for RGB → grey.
pub fn rgb_to_luma(r: u8, g: u8, b: u8) -> u8 {
    ((r as u32 * 299 + g as u32 * 587 + b as u32 * 114 + 500) / 1000) as u8
}

fn resize(img: &mut GrayImage, width: u32, height: u32) {
    if img.dimensions() != (width, height) {
        *img = GrayImage::new(width, height);
    }
}
